"""``anchorcov view``: a results directory's runs as one self-contained, offline HTML page.

:func:`export_view` picks the scenario's finished tasks (all of them, or those of
``method``, ``seed`` and ``point``), reads each through :mod:`anchorcov.experiments.reading`
(a damaged directory is refused there), turns it into a track (:func:`.data.task_track`) and
writes the page (:func:`.page.page_html`) atomically. Every refusal is one line naming what is
wrong and what is allowed (:class:`~anchorcov.errors.ResultsError`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ResultsError
from .data import FORMAT, method_styles, page_path_default, task_track
from .page import page_html

if TYPE_CHECKING:
    from ..experiments.reading import Results

__all__ = ["MAX_PAGE_VALUES", "export_view"]

#: The most per-state values one page may carry (float64: 8 bytes each, 2 GB at most): beyond
#: that a browser tab runs out of memory decoding it; pick fewer tasks.
MAX_PAGE_VALUES = 250_000_000


def _listing(values: Sequence[object], most: int = 12) -> str:
    shown = [str(v) for v in values]
    if len(shown) > most:
        shown = [*shown[: most - 2], "…", shown[-1]]
    return ", ".join(shown) or "none"


def _scenario_name(results: Results, root: Path, scenario: str | None) -> str:
    """The scenario to show: the one named, else the directory's only one."""
    held = [name for name in results.scenarios if results.get(name) is not None]
    if scenario is None:
        if len(held) == 1:
            return held[0]
        if not held:
            raise ResultsError(f"{root}: no finished task of any scenario; run `anchorcov sweep`")
        raise ResultsError(
            f"SCENARIO: {root} holds several scenarios; allowed: one of {_listing(held)}"
        )
    if scenario not in held:
        raise ResultsError(
            f"SCENARIO: {root} holds no finished task of scenario {scenario!r}; allowed: "
            f"{_listing(held)}"
        )
    return scenario


def export_view(
    results_dir: Path | str,
    scenario: str | None = None,
    *,
    method: str | None = None,
    seed: int | None = None,
    point: int | None = None,
    output: Path | str | None = None,
) -> Path:
    """Write the viewer page of ``scenario``'s finished tasks in ``results_dir`` (only those of
    ``method``, ``seed`` and sweep ``point`` where given) to ``output`` (default
    ``RESULTS_DIR/<scenario>/view.html``); returns its path. ``scenario`` may be left out when
    the directory holds one. Raises :class:`ResultsError` (one line) for a directory without
    results, a damaged one, or a selection that names nothing there."""
    from ..experiments.reading import load_results
    from ..experiments.results import atomic_write_bytes

    root = Path(results_dir)
    try:
        results = load_results(root)
    except FileNotFoundError:
        raise ResultsError(
            f"{root}: no manifest.json; allowed: a directory written by `anchorcov sweep` or "
            "`anchorcov reproduce`"
        ) from None
    name = _scenario_name(results, root, scenario)
    found = results.scenarios[name]
    where = f"{root / name}"
    tasks = [t for t in found.tasks if t.has_series]
    if point is not None:
        points = sorted({t.point for t in tasks})
        if point not in points:
            raise ResultsError(
                f"--point: {where} holds no finished task of sweep point {point}; allowed: "
                f"{_listing(points)}"
            )
        tasks = [t for t in tasks if t.point == point]
    if method is not None:
        methods = found.run_methods(point)
        if method not in methods:
            raise ResultsError(
                f"--method: {where} holds no finished task of method {method!r}"
                f"{'' if point is None else f' at point {point}'}; allowed: {_listing(methods)}"
            )
        tasks = [t for t in tasks if t.method == method]
    if seed is not None:
        seeds = sorted({t.seed for t in tasks})
        if seed not in seeds:
            raise ResultsError(
                f"--seed: {where} holds no finished task of seed {seed} for that selection; "
                f"allowed: {_listing(seeds)}"
            )
        tasks = [t for t in tasks if t.seed == seed]
    values = 0
    for t in tasks:
        spec = found.point(t.point)
        states = int(t.summary.get("steps", spec.get("steps", 0))) + 1
        values += states * (7 * spec.robot_count + 8)
    if values > MAX_PAGE_VALUES:
        raise ResultsError(
            f"{where}: {len(tasks)} tasks would make a page of ~{values * 8 / 2**20:,.0f} MB of "
            f"data; allowed: at most {MAX_PAGE_VALUES * 8 / 2**20:,.0f} MB: choose --method, "
            "--seed or --point"
        )
    out = Path(output) if output is not None else page_path_default(root, name)
    if out.is_dir():
        raise ResultsError(f"-o: {out} is a directory; allowed: an .html file to write")
    if not out.parent.is_dir():
        raise ResultsError(f"-o: no directory {out.parent}; allowed: a file in an existing one")
    order = {m: k for k, m in enumerate(found.run_methods())}
    tasks.sort(key=lambda t: (t.point, order.get(t.method, len(order)), t.seed))
    tracks = []
    scenarios = {}
    for t in tasks:
        spec = found.point(t.point)
        if t.point not in scenarios:
            scenarios[t.point] = spec.scenario()
        tracks.append(task_track(t, scenarios[t.point], spec.label))
    methods = [m for m in found.run_methods() if any(t.method == m for t in tasks)]
    data = {
        "format": FORMAT,
        "mode": "static",
        "scenario": name,
        "source": str(root),
        "methods": methods,
        "points": [
            {"index": p.index, "label": p.label or "base"}
            for p in found.points
            if any(t.point == p.index for t in tasks)
        ],
        "styles": method_styles(methods),
        "tracks": tracks,
    }
    text = page_html(data, f"anchorcov view · {name}")
    try:
        atomic_write_bytes(out, text.encode("utf-8"))
    except OSError as exc:
        raise ResultsError(f"-o: cannot write {out}: {exc.strerror or exc}") from None
    return out

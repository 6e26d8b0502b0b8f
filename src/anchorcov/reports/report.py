"""``REPORT.md`` and a standalone ``REPORT.html`` from a results directory.

The report holds, per scenario, what it is (team, workspace, sensing, consensus, network,
density, run length, sweep), its methods and seeds, every figure and a table of final metrics
(method × sweep point, mean ± sample standard deviation over trials). Where the paper's
experiments ran, the section "The paper's claims, measured" recomputes from the stored summaries
what the paper states in section "Experiments and Results" (a claim is listed when one of the
experiments it rests on ran; results of your own scenarios alone get no such section):

1. AOC's final cost is comparable to CVT's (Figs. 3, 4, Theorem 1);
2. without consensus the cost is worse (same figures);
3. the regret rises with the anchor noise σ_AP (Fig. 9);
4. the cost falls as the team grows (Fig. 8);
5. R(T) grows like √T (Theorem 2), which paper-notes §7 expects not to hold with noise re-drawn each
   step: the exponent is measured, not assumed.

Each claim gets "holds" or "does not hold", with its numbers and its source (a sweep point
without the methods a claim compares says so). Where the filtered anchor estimate (``aoc-kf``)
ran on ``noise`` or ``dynamic-anchor``, or the ``drift`` sweep ran, the section "Beyond the
paper" (:mod:`.beyond`) follows, with the figures of :mod:`.figures.beyond`. The HTML
is converted here from the Markdown this module writes (headings, paragraphs, lists, tables,
images), with every image embedded as a base64 data URI, so the file travels alone.
"""

from __future__ import annotations

import base64
import html
import math
import re
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np

from ..experiments.reading import FinishedTask, PointSpec, Results, ScenarioResults, load_results
from ._numbers import pm as _pm
from ._numbers import values as _values
from .beyond import beyond_section
from .figures import (
    FILTER_TAG,
    PAPER_FIGURES,
    FigureFile,
    draw_figures,
    growth_method,
    method_label,
    noise_growth,
)
from .summary import scenario_summary

__all__ = ["COMPARABLE_PERCENT", "EXPONENT_TOLERANCE", "markdown_to_html", "write_report"]

# "Comparable to GPS-based coverage" (claim 1) is read as: AOC's mean final cost within this many
# percent of CVT's. The paper gives no number; the threshold is stated beside every verdict.
COMPARABLE_PERCENT = 5.0
# Claim 5 holds where the fitted exponent of R(T) is at most ½ plus this.
EXPONENT_TOLERANCE = 0.05
# Claim 3: a positive Spearman correlation significant at this level.
SIGNIFICANCE = 0.05

_COLUMNS = (
    "method",
    "point",
    "final H",
    "H*",
    "final r",
    "R(T)",
    "steps to convergence",
    "consensus rounds",
    "agreed radius (m)",
    "agreed angle (°)",
    "radius error (m)",
    "n trials",
)


# --- numbers ----------------------------------------------------------------------------------


def _pm_angle(values: np.ndarray) -> str:
    """Circular mean ± std of deviations from it, in degrees (179° and −179° are close)."""
    v = np.radians(np.asarray(values, dtype=np.float64))
    v = v[np.isfinite(v)]
    if v.size == 0:
        return "—"
    mean = math.atan2(np.sin(v).mean(), np.cos(v).mean())
    dev = np.degrees(np.angle(np.exp(1j * (v - mean))))
    if v.size == 1:
        return f"{math.degrees(mean):.4g}"
    return f"{math.degrees(mean):.4g} ± {float(np.std(dev, ddof=1)):.2g}"


def _convergence(tasks: Sequence[FinishedTask]) -> str:
    """Steps to convergence over the trials that converged, and how many did."""
    steps = _values(tasks, "converged_step")
    if not tasks:
        return "—"
    text = _pm(steps, 3) if steps.size else "never"
    return f"{text} ({steps.size}/{len(tasks)})"


def _percent(value: float) -> str:
    return f"{value:+.2f} %"


def _paired(
    data: ScenarioResults, point: int, a: str, b: str, key: str = "final_cost"
) -> tuple[np.ndarray, np.ndarray]:
    """Values of ``key`` for methods ``a`` and ``b`` on the seeds both finished (same start)."""
    va = {t.seed: t.value(key) for t in data.tasks_for(a, point)}
    vb = {t.seed: t.value(key) for t in data.tasks_for(b, point)}
    seeds = sorted(s for s in set(va) & set(vb) if math.isfinite(va[s]) and math.isfinite(vb[s]))
    return np.array([va[s] for s in seeds]), np.array([vb[s] for s in seeds])


def _relative(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray]:
    """100 · (mean a / mean b − 1) and the per-trial paired percentages."""
    return 100.0 * (a.mean() / b.mean() - 1.0), 100.0 * (a / b - 1.0)


def _spread(per_trial: np.ndarray) -> str:
    if per_trial.size < 2:
        return f"n = {per_trial.size}"
    return (
        f"paired per trial {_percent(float(per_trial.mean()))} ± "
        f"{float(per_trial.std(ddof=1)):.2f} %, n = {per_trial.size}"
    )


# --- the claims -------------------------------------------------------------------------------


class _Context:
    """Where each claim's numbers come from: figures and tables by scenario."""

    def __init__(self, results: Results, figures: Sequence[FigureFile]) -> None:
        self.results = results
        # The paper's claims cite the paper's figures, not the filtered anchor's.
        self.figures = [f for f in figures if FILTER_TAG not in f.name]

    def figure(self, scenario: str, suffix: str = "") -> str:
        names = [f.name for f in self.figures if f.scenario == scenario]
        names = [n for n in names if n.endswith(suffix)] or names
        return ", ".join(f"figure `{n}`" for n in names) or "no figure"

    def coverage_figure(self, data: ScenarioResults, point: int) -> str:
        """The coverage figure of one sweep point (one per point when there are several)."""
        suffix = f"_p{point}_coverage" if len(data.points) > 1 else "_coverage"
        return self.figure(data.name, suffix)

    @staticmethod
    def table(scenario: str) -> str:
        return f'table "{scenario}"'


def _place(data: ScenarioResults, point: PointSpec) -> str:
    """How a claim names a sweep point: the scenario, plus the label when there are several."""
    return f"{data.name} ({point.label})" if len(data.points) > 1 else data.name


def _coverage_points(
    ctx: _Context, parts: list[str]
) -> Iterator[tuple[ScenarioResults, PointSpec, str]]:
    """``(data, point, how a claim names it)`` for every sweep point of ``small`` and ``large``
    with a finished task (claims 1 and 2); a scenario not run is noted in ``parts``."""
    for name in ("small", "large"):
        data = ctx.results.get(name)
        if data is None:
            parts.append(f"{name}: not run")
            continue
        for point in data.run_points():
            yield data, point, _place(data, point)


def _claim_cost_vs_cvt(ctx: _Context) -> str:
    parts: list[str] = []
    verdicts: list[bool] = []
    for data, point, where in _coverage_points(ctx, parts):
        aoc, cvt = _paired(data, point.index, "aoc", "cvt")
        if aoc.size == 0:
            parts.append(f"{where}: not run (needs finished aoc and cvt trials of one seed)")
            continue
        rel, per = _relative(aoc, cvt)
        fig = ctx.coverage_figure(data, point.index)
        holds = abs(rel) <= COMPARABLE_PERCENT
        verdicts.append(holds)
        parts.append(
            f"{where}: {'holds' if holds else 'does not hold'}: AOC's mean final H "
            f"{aoc.mean():.4g} is {_percent(rel)} relative to CVT's {cvt.mean():.4g} "
            f"({_spread(per)}; {fig}, {ctx.table(data.name)})"
        )
    return (
        f"**(1) AOC's final cost is comparable to CVT's (within {COMPARABLE_PERCENT:g} %; "
        f"Figs. 3, 4).** {_overall(verdicts)}. " + "; ".join(parts) + "."
    )


def _claim_no_consensus(ctx: _Context) -> str:
    parts: list[str] = []
    verdicts: list[bool] = []
    for data, point, where in _coverage_points(ctx, parts):
        nc_c, cvt = _paired(data, point.index, "aoc-nc", "cvt")
        nc_a, aoc = _paired(data, point.index, "aoc-nc", "aoc")
        if nc_a.size == 0:
            parts.append(f"{where}: not run (needs finished aoc-nc and aoc trials of one seed)")
            continue
        rel_a, per_a = _relative(nc_a, aoc)
        fig = ctx.coverage_figure(data, point.index)
        holds = bool(nc_a.mean() > aoc.mean())
        verdicts.append(holds)
        worse = int(np.sum(nc_a > aoc))
        vs_cvt = (
            f"{_percent(_relative(nc_c, cvt)[0])} relative to CVT's {cvt.mean():.4g} "
            f"({_spread(_relative(nc_c, cvt)[1])})"
            if nc_c.size
            else "CVT not run"
        )
        parts.append(
            f"{where}: {'holds' if holds else 'does not hold'}: AOC without consensus has "
            f"mean final H {nc_a.mean():.4g}, {_percent(rel_a)} relative to AOC's "
            f"{aoc.mean():.4g} ({_spread(per_a)}; higher in {worse}/{nc_a.size} trials) and "
            f"{vs_cvt} ({fig}, {ctx.table(data.name)})"
        )
    return (
        "**(2) Without consensus the cost is higher than with it (Figs. 3, "
        f"4).** {_overall(verdicts)}. " + "; ".join(parts) + "."
    )


def _claim_noise(ctx: _Context) -> str:
    head = "**(3) The regret rises with the anchor noise σ_AP (Fig. 9).**"
    data = ctx.results.get("noise")
    method = growth_method(data) if data is not None else None
    if data is None or method is None:
        return f"{head} not run."
    sigma, regret, means = [], [], []
    for point in sorted(data.run_points(), key=lambda p: p.anchor_sigma):
        values = _values(data.tasks_for(method, point.index), "final_regret")
        sigma += [point.anchor_sigma] * values.size
        regret += values.tolist()
        if values.size:
            means.append(f"σ_AP = {point.anchor_sigma:.3g} m: {_pm(values)}")
    if len(set(sigma)) < 2:
        return f"{head} not run (needs finished trials at two or more σ_AP)."
    from scipy import stats  # here, not at import: most of a second that plot and animate skip

    rho, p = stats.spearmanr(sigma, regret)
    rho, p = float(rho), float(p)
    holds = math.isfinite(rho) and rho > 0 and p < SIGNIFICANCE
    return (
        f"{head} {'Holds' if holds else 'Does not hold'}: Spearman ρ = {rho:.3f} "
        f"(p = {p:.3g}, n = {len(regret)} trials of {method_label(method)}; criterion ρ > 0 "
        f"with p < {SIGNIFICANCE:g}) between σ_AP and the final regret r(T), whose mean ± std "
        f"per σ_AP is {'; '.join(means)} ({ctx.figure('noise', '_regret')}, "
        f"{ctx.table('noise')})."
    )


def _claim_scalability(ctx: _Context) -> str:
    head = "**(4) The cost falls as the number of robots N grows (Fig. 8).**"
    data = ctx.results.get("scalability")
    method = growth_method(data) if data is not None else None
    if data is None or method is None:
        return f"{head} not run."
    rows = []
    for point in sorted(data.run_points(), key=lambda p: p.robot_count):
        tasks = data.tasks_for(method, point.index)
        h, r = _values(tasks, "final_cost"), _values(tasks, "cumulative_regret")
        if h.size:
            rows.append(
                (
                    point.robot_count,
                    float(h.mean()),
                    _pm(h),
                    float(r.mean()) if r.size else math.nan,
                )
            )
    if len(rows) < 2:
        return f"{head} not run (needs finished trials at two or more N)."
    h_means = np.array([r[1] for r in rows])
    r_means = np.array([r[3] for r in rows])
    falls = bool(np.all(np.diff(h_means) < 0))
    r_falls = bool(np.all(np.diff(r_means) < 0))
    per_n = "; ".join(f"N = {n}: {text}" for n, _, text, _ in rows)
    return (
        f"{head} {'Holds' if falls else 'Does not hold'}: the mean final H of "
        f"{method_label(method)} is {'strictly decreasing' if falls else 'not monotone'} in N "
        f"({per_n}); R(T) is {'also decreasing' if r_falls else 'not monotone'} in N "
        f"({ctx.figure('scalability', '_vs_n')}, {ctx.table('scalability')})."
    )


def _claim_growth(ctx: _Context) -> str:
    head = (
        "**(5) R(T) grows no faster than √T (Theorem 2; exponent ≤ "
        f"{0.5 + EXPONENT_TOLERANCE:g} counts as holding, paper-notes §7).**"
    )
    data = ctx.results.get("noise")
    method = growth_method(data) if data is not None else None
    if data is None or method is None:
        return f"{head} not run."
    growth = noise_growth(data, method)
    if not growth:
        return f"{head} not run (no finished trials with σ_AP > 0)."
    parts, verdicts = [], []
    for g in growth:
        per = np.array([f.exponent for f in g.trials])
        holds = math.isfinite(g.fit.exponent) and g.fit.exponent <= 0.5 + EXPONENT_TOLERANCE
        verdicts.append(holds)
        parts.append(
            f"σ_AP = {g.sigma:.3g} m: exponent {g.fit.exponent:.3f} of the trial-mean R(T) "
            f"(per trial {_pm(per, 3)})"
        )
    return (
        f"{head} {_overall(verdicts)}: least squares on log R against log T over the second half "
        f"of the run, {method_label(method)}: " + "; ".join(parts) + " "
        f"({ctx.figure('noise', '_growth')})."
    )


def _overall(verdicts: Sequence[bool]) -> str:
    if not verdicts:
        return "Not run"
    if all(verdicts):
        return "Holds"
    if not any(verdicts):
        return "Does not hold"
    return f"Does not hold everywhere (holds in {sum(verdicts)} of {len(verdicts)})"


# Each claim with the paper's experiments (shipped scenario names) its numbers come from.
CLAIMS: tuple[tuple[Callable[[_Context], str], tuple[str, ...]], ...] = (
    (_claim_cost_vs_cvt, ("small", "large")),
    (_claim_no_consensus, ("small", "large")),
    (_claim_noise, ("noise",)),
    (_claim_scalability, ("scalability",)),
    (_claim_growth, ("noise",)),
)


def _claims_section(ctx: _Context) -> list[str]:
    """The paper's claims that the directory's experiments measure, one line each, and one line
    naming the experiments the others need; nothing when none of them ran."""
    ran = [
        (k, claim)
        for k, (claim, needs) in enumerate(CLAIMS, start=1)
        if any(ctx.results.get(name) is not None for name in needs)
    ]
    if not ran:
        return []
    lines = ["## The paper's claims, measured", "", *(f"- {claim(ctx)}" for _, claim in ran)]
    shown = {k for k, _ in ran}
    missing = [(k, needs) for k, (_, needs) in enumerate(CLAIMS, start=1) if k not in shown]
    if missing:
        needed = list(dict.fromkeys(name for _, needs in missing for name in needs))
        lines += [
            "",
            f"Claims {', '.join(f'({k})' for k, _ in missing)} rest on "
            f"{', '.join(f'`{n}`' for n in needed)}, not in this directory "
            f"(`anchorcov reproduce --only {' '.join(needed)}` runs them).",
        ]
    return [*lines, ""]


# --- the document -----------------------------------------------------------------------------


def _table(data: ScenarioResults) -> list[str]:
    lines = ["| " + " | ".join(_COLUMNS) + " |", "|" + "---|" * len(_COLUMNS)]
    for method in data.run_methods():
        for point in data.points:
            tasks = data.tasks_for(method, point.index)
            if not tasks:
                continue
            cells = [
                method_label(method),
                point.label or str(point.index),
                _pm(_values(tasks, "final_cost")),
                _pm(_values(tasks, "optimal_cost")),
                _pm(_values(tasks, "final_regret")),
                _pm(_values(tasks, "cumulative_regret")),
                _convergence(tasks),
                _pm(_values(tasks, "consensus_rounds"), 3),
                _pm(_values(tasks, "agreed_radius")),
                _pm_angle(_values(tasks, "agreed_angle_deg")),
                _pm(_values(tasks, "radius_error"), 3),
                str(len(tasks)),
            ]
            lines.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
    return lines


def _boundary_section(results: Results) -> list[str]:
    """Radius error (agreed r − r*) beside the final regret, per scenario and method."""
    lines = [
        "## Boundary agreement versus localisation error",
        "",
        "The radius error is the team's mean final radius minus r*; the spread is the largest "
        "minus the smallest final radius (0 once the team agrees). Consensus drives the radii to "
        "the inverse-variance weighted mean of the initial proposals, not to r* (the proposals "
        "are drawn around r* and truncated at radius_min), so AOC's radius error measures how "
        "far the agreed boundary is from the nominal one; regret that remains where the radius "
        "error is near 0 comes from anchor localisation noise. CVT uses r* exactly.",
        "",
        "| scenario | method | point | radius error (m) | radius spread max − min (m) "
        "| consensus target − r* (m) | final r | n trials |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, data in results.scenarios.items():
        if not data.tasks:
            continue
        r_star = float((data.config.get("workspace") or {}).get("radius", math.nan))
        for method in data.run_methods():
            for point in data.points:
                tasks = data.tasks_for(method, point.index)
                if not tasks:
                    continue
                target = _values(tasks, "target_radius") - float(
                    point.get("workspace.radius", r_star)
                )
                lines.append(
                    f"| {name} | {method_label(method)} | {point.label or point.index} | "
                    f"{_pm(_values(tasks, 'radius_error'), 3)} | "
                    f"{_pm(_values(tasks, 'consensus_error'), 3)} | {_pm(target, 3)} | "
                    f"{_pm(_values(tasks, 'final_regret'))} | {len(tasks)} |"
                )
    return lines


def _safety_section(results: Results) -> list[str]:
    """How close the robots came and how often they touched, per scenario, method and point,
    over the tasks that record it (tasks written before the safety keys are left out); no
    section when none does."""
    rows = []
    for name, data in results.scenarios.items():
        for method in data.run_methods():
            for point in data.points:
                tasks = [
                    t
                    for t in data.tasks_for(method, point.index)
                    if isinstance(t.summary.get("collisions"), int)
                ]
                if not tasks:
                    continue
                closest = _values(tasks, "min_distance")
                radius = _values(tasks, "collision_radius")
                rows.append(
                    f"| {name} | {method_label(method)} | {point.label or point.index} | "
                    f"{', '.join(sorted({f'{r:g}' for r in radius})) or '—'} | "
                    f"{_pm(closest, 3)} | "
                    f"{f'{closest.min():.3g}' if closest.size else '—'} | "
                    f"{_pm(_values(tasks, 'collisions'), 3)} | "
                    f"{sum(t.value('collisions') > 0 for t in tasks)}/{len(tasks)} |"
                )
    if not rows:
        return []
    return [
        "## Safety: how close the robots came",
        "",
        "From true positions at every state: the smallest distance between two robots over a run, "
        "and its collisions, the contact episodes of pairs closer than twice the body radius ρ "
        "(a pair counts once per contact, however long it lasts; docs/results.md). The coverage "
        "law itself keeps no distance: each robot heads for its cell's centroid, and a density "
        "that packs the optimum tighter than 2ρ makes robots touch, unless `safety.enabled` "
        "filters every command through a barrier certificate (docs/safety.md).",
        "",
        "| scenario | method | point | body radius ρ (m) | min distance (m) | smallest (m) "
        "| collisions | runs with a collision |",
        "|---|---|---|---|---|---|---|---|",
        *rows,
        "",
    ]


def _markdown(results: Results, figures: Sequence[FigureFile], root: Path) -> str:
    ctx = _Context(results, figures)
    finished = sum(len(s.tasks) for s in results.scenarios.values())
    expected = sum(s.expected_tasks for s in results.scenarios.values())
    version = results.manifest.get("package_version", "unknown")
    lines = [
        f"# anchorcov results: {root.name}",
        "",
        f"anchorcov {version}; {finished} of {expected} tasks finished. Values are mean ± sample "
        "standard deviation over trials (seeds). H is the locational cost (the paper's eq. "
        "(2), with the ½) on true positions, the true density and the nominal "
        "workspace; H* is the best global CVT cost found; r = H − H*; R(T) = Σ r(t) per control "
        "step (eq. (17)). Steps to convergence count the trials that converged.",
        "",
    ]
    if not results.scenarios:
        return "\n".join([*lines, "This directory records no scenario yet."])
    lines += _claims_section(ctx)
    lines += beyond_section(results, figures)
    if finished:
        lines += [*_boundary_section(results), ""]
        lines += _safety_section(results)
    lines += ["## Experiments", ""]
    for name, data in results.scenarios.items():
        lines += [f"### {name}", ""]
        description = str(data.config.get("description", "")).strip()
        if description:
            lines += [description, ""]
        lines += [*(f"- {line}" for line in scenario_summary(data)), ""]
        if not data.tasks:
            if name in PAPER_FIGURES:
                lines += [f"Not run: no finished task of {name} in this directory.", ""]
            else:
                lines += [
                    f"No finished task yet (0 of {data.expected_tasks}): the same sweep into "
                    "this directory runs them.",
                    "",
                ]
            continue
        lines += [
            f"{len(data.tasks)} of {data.expected_tasks} tasks finished (methods: "
            f"{', '.join(method_label(m) for m in data.methods)}; seeds: "
            f"{', '.join(map(str, data.seeds))}; {len(data.points)} sweep point(s)).",
            "",
        ]
        # The filtered anchor's figures are shown in "Beyond the paper".
        for fig in (f for f in figures if f.scenario == name and FILTER_TAG not in f.name):
            path = _report_image(fig)
            if path is not None:
                rel = path.relative_to(root).as_posix()
                # Brackets would end the alt text early: the caption keeps its meaning in ().
                alt = f"{fig.name}: {fig.caption}".replace("[", "(").replace("]", ")")
                lines += [f"![{alt}]({rel})", ""]
        lines += [*_table(data), ""]
    return "\n".join(lines)


def _report_image(fig: FigureFile) -> Path | None:
    """The file the report shows: the PNG when there is one, else the SVG."""
    for ext in (".png", ".svg"):
        for p in fig.paths:
            if p.suffix == ext:
                return p
    return None


def write_report(
    results_dir: Path | str,
    figures: Sequence[FigureFile] | None = None,
    scenarios: Sequence[str] | None = None,
) -> tuple[Path, Path]:
    """Write ``REPORT.md`` and ``REPORT.html`` into ``results_dir`` and return their paths.

    ``figures``: already drawn figures (from :func:`~anchorcov.reports.figures.draw_figures`);
    by default the PNG figures are (re)drawn first, so the report never shows stale images.
    ``scenarios``: report on these only (names in the directory; default every one).
    """
    root = Path(results_dir)
    results = load_results(root)
    if scenarios is not None:
        kept = {n: d for n, d in results.scenarios.items() if n in scenarios}
        results = Results(results.root, results.manifest, kept)
    if figures is None:
        figures = draw_figures(root, ("png",), results=results)
    figures = [f for f in figures if f.scenario in results.scenarios]
    text = _markdown(results, figures, root)
    md_path, html_path = root / "REPORT.md", root / "REPORT.html"
    md_path.write_text(text + "\n", encoding="utf-8")
    html_path.write_text(
        markdown_to_html(text, root, title=f"anchorcov results: {root.name}"), encoding="utf-8"
    )
    return md_path, html_path


# --- a Markdown subset to HTML ----------------------------------------------------------------

_IMAGE = re.compile(r"!\[(?P<alt>[^\]]*)\]\((?P<src>[^)\s]+)\)")
_MIME = {".png": "image/png", ".svg": "image/svg+xml", ".jpg": "image/jpeg", ".gif": "image/gif"}
_STYLE = (
    "body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;line-height:1.45}"
    "table{border-collapse:collapse;font-size:0.85em;margin:1em 0}"
    "th,td{border:1px solid #bbb;padding:0.25em 0.5em;text-align:left}"
    "th{background:#eee}img{max-width:100%}figure{margin:1em 0}"
    "figcaption{font-size:0.9em;color:#444}code{background:#f4f4f4;padding:0 0.2em}"
)


def _inline(text: str) -> str:
    """Escape HTML, then ``**bold**``, ``*em*`` and `` `code` ``."""
    out = html.escape(text, quote=True)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    out = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", out)
    return re.sub(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])", r"<em>\1</em>", out)


def _data_uri(path: Path) -> str:
    mime = _MIME.get(path.suffix.lower())
    if mime is None:
        raise ValueError(f"report: image {path.name}: unsupported type; allowed: png, svg")
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _row(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def markdown_to_html(text: str, base_dir: Path | str, title: str = "report") -> str:
    """A standalone HTML page from the Markdown subset this module writes.

    Handles ATX headings, paragraphs, ``- `` lists, pipe tables and images on a line of their own
    (``![alt](relative/path)``, embedded as base64 data URIs read from ``base_dir``); text is
    escaped, so nothing in the data can inject markup.
    """
    base = Path(base_dir)
    lines = text.splitlines()
    out: list[str] = []
    para: list[str] = []
    i = 0

    def flush() -> None:
        if para:
            out.append(f"<p>{_inline(' '.join(para))}</p>")
            para.clear()

    while i < len(lines):
        line = lines[i].rstrip()
        stripped = line.strip()
        heading = re.match(r"(#{1,6})\s+(.*)", stripped)
        image = _IMAGE.fullmatch(stripped)
        if not stripped:
            flush()
        elif heading:
            flush()
            level = len(heading.group(1))
            out.append(f"<h{level}>{_inline(heading.group(2))}</h{level}>")
        elif image:
            flush()
            src = base / image["src"]
            alt = html.escape(image["alt"], quote=True)
            out.append(
                f'<figure><img src="{_data_uri(src)}" alt="{alt}">'
                f"<figcaption>{_inline(image['alt'])}</figcaption></figure>"
            )
        elif stripped.startswith("- "):
            flush()
            items = []
            while i < len(lines) and lines[i].strip().startswith("- "):
                items.append(f"<li>{_inline(lines[i].strip()[2:])}</li>")
                i += 1
            out.append("<ul>" + "".join(items) + "</ul>")
            continue
        elif stripped.startswith("|"):
            flush()
            rows = []
            while i < len(lines) and lines[i].strip().startswith("|"):
                rows.append(_row(lines[i]))
                i += 1
            header, body = rows[0], rows[1:]
            if body and all(re.fullmatch(r":?-{3,}:?", c) for c in body[0]):
                body = body[1:]
            head = "".join(f"<th>{_inline(c)}</th>" for c in header)
            trs = "".join(
                "<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in body
            )
            out.append(f"<table><thead><tr>{head}</tr></thead><tbody>{trs}</tbody></table>")
            continue
        else:
            para.append(stripped)
        i += 1
    flush()
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head>\n<body>\n"
        + "\n".join(out)
        + "\n</body></html>\n"
    )

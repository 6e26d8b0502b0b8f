"""Reading a results directory back, verified: which tasks are finished, which are damaged, why.

:mod:`anchorcov.experiments.results` writes the files and states the contract (a task's marker
seals its summary, identity, configuration hash and the SHA-256 of its parquet; the manifest
seals itself). Here they are checked: :func:`check_task` one task, :func:`check_recorded` every
task a manifest entry names (what a sweep, ``summary.csv``, the figures and the report use),
:func:`adopt_unrecorded` whether the markers of a scenario the manifest does not record (it was
deleted) may be adopted by a sweep, and :func:`verify_results` a whole directory, for
``anchorcov verify``. A check never raises for what a file holds: a damaged file is a
:class:`TaskCheck` that says why.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._files import read_regular
from .results import (
    FORMAT,
    MARKER_CHECKSUM,
    MARKER_KEYS,
    MAX_RESULT_BYTES,
    METHOD_ORDER,
    ResultsDir,
    ResultsError,
    ResultsFileError,
    is_json,
    parse_json,
    seal_problem,
    summary_csv_bytes,
    task_id,
)

__all__ = [
    "DAMAGED",
    "OK",
    "UNFINISHED",
    "TaskCheck",
    "VerifyReport",
    "adopt_unrecorded",
    "check_recorded",
    "check_task",
    "damaged_message",
    "recorded_tasks",
    "verify_results",
]

OK = "ok"
UNFINISHED = "unfinished"  # no marker: never finished, or a crash before the marker was written
DAMAGED = "damaged"


@dataclass(frozen=True)
class TaskCheck:
    """What one task's files say: ``ok`` (verified), ``unfinished`` or ``damaged`` (``problem``
    says why, ``path`` names the file at fault)."""

    scenario: str
    method: str
    point: int
    seed: int
    status: str
    problem: str = ""
    path: Path | None = None
    # The verified summary (the marker without its integrity keys); only when ok.
    summary: dict[str, Any] | None = field(default=None, repr=False, compare=False)
    # The configuration hash the marker records, whenever the marker itself verifies (also
    # when its parquet is damaged or the hash is not the one expected).
    config_hash: str | None = None

    @property
    def task_id(self) -> str:
        return task_id(self.scenario, self.method, self.point, self.seed)

    @property
    def ok(self) -> bool:
        return self.status == OK

    @property
    def damaged(self) -> bool:
        return self.status == DAMAGED


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _os_problem(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def _marker_problem(data: Any, scenario: str, method: str, point: int, seed: int) -> str | None:
    """Why a parsed marker does not verify as the marker of this task; None when it does."""
    if not is_json(data):
        return "marker is not JSON"
    if not isinstance(data, dict):
        return "marker is not a JSON object"
    if MARKER_CHECKSUM not in data:
        if "task_id" in data and "results_format" not in data:
            return "written without checksums (results format 1)"
        return "marker has no checksum"
    problem = seal_problem(data, MARKER_CHECKSUM)
    if problem is not None:
        return f"marker {problem}"
    if not _is_int(data.get("results_format")) or data["results_format"] != FORMAT:
        return f"marker of results format {data.get('results_format')!r}, not {FORMAT}"
    expected = (scenario, method, point, seed, task_id(scenario, method, point, seed))
    found = tuple(data.get(k) for k in ("scenario", "method", "point", "seed", "task_id"))
    if found != expected or not (_is_int(data["point"]) and _is_int(data["seed"])):
        return f"marker names another task ({data.get('task_id')!r})"
    if not (
        isinstance(data.get("config_hash"), str)
        and isinstance(data.get("parquet_sha256"), str)
        and _is_int(data.get("parquet_size"))
    ):
        return "marker lacks its config_hash or parquet checksum"
    return None


def check_task(
    results: ResultsDir,
    scenario: str,
    method: str,
    point: int,
    seed: int,
    config_hash: str | None = None,
) -> TaskCheck:
    """Check one task's marker and parquet; with ``config_hash``, also that the task was made
    with that configuration (its sweep point's :func:`~anchorcov.experiments.scenario_hash`)."""
    table, marker = results.task_paths(scenario, method, point, seed)

    def check(status: str, problem: str = "", path: Path | None = None, **kw: Any) -> TaskCheck:
        return TaskCheck(scenario, method, point, seed, status, problem, path, **kw)

    if not os.path.lexists(marker):
        return check(UNFINISHED)
    try:
        raw = read_regular(marker, MAX_RESULT_BYTES)
    except OSError as exc:
        return check(DAMAGED, f"cannot read its marker: {_os_problem(exc)}", marker)
    data = parse_json(raw)
    problem = _marker_problem(data, scenario, method, point, seed)
    if problem is not None:
        return check(DAMAGED, problem, marker)
    recorded = str(data["config_hash"])
    if config_hash is not None and recorded != config_hash:
        return check(
            DAMAGED,
            f"made with another configuration (hash {recorded[:12]}, now {config_hash[:12]})",
            marker,
            config_hash=recorded,
        )
    try:
        blob = read_regular(table, MAX_RESULT_BYTES)
    except FileNotFoundError:
        return check(DAMAGED, "parquet missing", table, config_hash=recorded)
    except OSError as exc:
        problem = f"cannot read its parquet: {_os_problem(exc)}"
        return check(DAMAGED, problem, table, config_hash=recorded)
    if len(blob) != data["parquet_size"]:
        problem = (
            f"parquet truncated or replaced ({len(blob)} bytes, {data['parquet_size']} written)"
        )
        return check(DAMAGED, problem, table, config_hash=recorded)
    if hashlib.sha256(blob).hexdigest() != data["parquet_sha256"]:
        return check(DAMAGED, "parquet checksum mismatch", table, config_hash=recorded)
    summary = {k: v for k, v in data.items() if k not in MARKER_KEYS}
    return check(OK, summary=summary, config_hash=recorded)


def _method_rank(method: str) -> tuple[int, str]:
    return (METHOD_ORDER.index(method) if method in METHOD_ORDER else len(METHOD_ORDER), method)


def recorded_tasks(entry: Mapping[str, Any]) -> list[tuple[str, int, int, str]]:
    """``(method, point, seed, point hash)`` of every task a manifest entry names, in the
    order of ``summary.csv``: by point, method (the paper's order), seed."""
    points = sorted(entry["points"], key=lambda p: p["index"])
    methods = sorted(dict.fromkeys(entry["methods"]), key=_method_rank)
    seeds = sorted(set(entry["seeds"]))
    return [(m, p["index"], s, p["hash"]) for p in points for m in methods for s in seeds]


def check_recorded(results: ResultsDir, name: str, entry: Mapping[str, Any]) -> list[TaskCheck]:
    """:func:`check_task` for every task the manifest's entry of scenario ``name`` names, each
    against its point's recorded hash."""
    return [
        check_task(results, name, method, point, seed, digest)
        for method, point, seed, digest in recorded_tasks(entry)
    ]


def adopt_unrecorded(results: ResultsDir, name: str, hashes: Mapping[int, str]) -> set[int]:
    """The seeds of scenario ``name``'s markers that a sweep with point hashes ``hashes`` may
    adopt when the manifest records nothing of ``name`` (it was deleted, or damaged and then
    deleted): those whose marker verifies and whose configuration is the sweep's.

    A marker that verifies but was made with another configuration is a result of another
    experiment: the directory is refused (ResultsError), as it would be with its manifest.
    Markers that do not verify establish nothing; the sweep recomputes them.
    """
    seeds: set[int] = set()
    for method, point, seed in results.marker_names(name):
        found = check_task(results, name, method, point, seed)
        if found.config_hash is None:
            continue
        now = hashes.get(point)
        if found.config_hash != now:
            hint = f"now {now[:12]}" if now is not None else "no such point now"
            raise ResultsError(
                f"{results.root / name} holds results of scenario {name!r} made with another "
                f"configuration ({found.task_id}: hash {found.config_hash[:12]}, {hint}) and "
                f"{results.manifest_path.name} records none; use another --out DIR for this "
                "one, or rerun the original configuration"
            )
        seeds.add(seed)
    return seeds


def damaged_message(root: Path, damaged: Sequence[TaskCheck]) -> str:
    """One line for a reader (figures, report) that refuses a directory with damaged tasks."""
    first = damaged[0]
    more = (
        f" ({len(damaged)} damaged tasks in all; `anchorcov verify {root}` lists them)"
        if len(damaged) > 1
        else ""
    )
    return f"{first.path}: {first.problem}; rerun the same sweep into {root} to recompute it{more}"


# --- a whole directory ----------------------------------------------------------------------------


@dataclass(frozen=True)
class VerifyReport:
    """What :func:`verify_results` found: the manifest's problem (empty when it verifies), every
    task checked, problems of the ``summary.csv`` files and files that are no recorded task."""

    root: Path
    manifest_problem: str = ""
    tasks: tuple[TaskCheck, ...] = ()
    summary_problems: tuple[str, ...] = ()
    strays: tuple[Path, ...] = ()

    @property
    def damaged(self) -> list[TaskCheck]:
        return [t for t in self.tasks if t.damaged]

    @property
    def ok(self) -> bool:
        """Nothing damaged: the manifest, every finished task and every summary.csv verify."""
        return not (self.manifest_problem or self.damaged or self.summary_problems)

    @property
    def exit_code(self) -> int:
        """0 when everything verifies, 1 when something is damaged."""
        return 0 if self.ok else 1

    def lines(self) -> list[str]:
        """The report for a terminal: one line per problem, then a verdict."""
        out = [self.manifest_problem] if self.manifest_problem else []
        out += [f"{t.task_id}: damaged: {t.problem} ({t.path})" for t in self.damaged]
        out += list(self.summary_problems)
        out += [f"{p}: not a task the manifest records (left alone)" for p in self.strays]
        counts = {s: sum(t.status == s for t in self.tasks) for s in (OK, DAMAGED, UNFINISHED)}
        verdict = (
            f"{self.root}: {counts[OK]} task(s) verified, {counts[DAMAGED]} damaged, "
            f"{counts[UNFINISHED]} unfinished"
        )
        if not self.ok:
            verdict += "; rerun the same sweep into it to recompute what is damaged"
        return [*out, verdict]


def _task_files(results: ResultsDir, name: str, entry: Mapping[str, Any]) -> set[Path]:
    files: set[Path] = set()
    for method, point, seed, _ in recorded_tasks(entry):
        files.update(results.task_paths(name, method, point, seed))
    return files


def _strays(results: ResultsDir, manifest: Mapping[str, Any]) -> list[Path]:
    strays: list[Path] = []
    scenarios = manifest["scenarios"]
    for tasks in sorted(results.root.glob("*/tasks")):
        name = tasks.parent.name
        if name not in scenarios:
            strays.append(tasks.parent)
            continue
        known = _task_files(results, name, scenarios[name])
        strays += sorted(p for p in tasks.rglob("*") if not p.is_dir() and p not in known)
    return strays


def _summary_problem(results: ResultsDir, name: str, checks: Sequence[TaskCheck]) -> str | None:
    rows = [c.summary for c in checks if c.ok and c.summary is not None]
    path = results.root / name / "summary.csv"
    try:
        found = read_regular(path, MAX_RESULT_BYTES)
    except FileNotFoundError:
        found = None
    except OSError as exc:
        return f"{path}: cannot read: {_os_problem(exc)}"
    if found is None:
        return f"{path}: missing; rerun the same sweep to rebuild it" if rows else None
    if found != summary_csv_bytes(rows):
        return (
            f"{path}: does not match the verified tasks (edited, damaged or stale); "
            "rerun the same sweep to rebuild it"
        )
    return None


def verify_results(root: Path | str) -> VerifyReport:
    """Check every file of a results directory: the manifest, every task it records (against
    its point's configuration hash), each ``summary.csv`` against the verified tasks; files in
    the task folders that are no recorded task are listed as strays (no damage).

    Without a usable manifest (missing or damaged) every file named like a task's marker is
    checked on its own (its configuration cannot be established). Raises ResultsError (one
    line) when ``root`` is no results directory or its manifest cannot be read at all.
    """
    folder = Path(root)
    results = ResultsDir(folder)
    if not folder.is_dir():
        raise ResultsError(f"{folder}: not a directory; allowed: a directory written by a sweep")
    try:
        manifest = results.read_manifest()
        problem = ""
    except ResultsFileError as exc:
        if not exc.damaged:
            raise
        manifest, problem = None, str(exc)
    if manifest is None:
        names = sorted(p.parent.name for p in folder.glob("*/tasks") if p.is_dir())
        found = [(n, *m) for n in names for m in results.marker_names(n)]
        if not problem and not found:
            raise ResultsError(
                f"{folder}: no manifest.json; allowed: a directory written by a sweep"
            )
        problem = problem or (
            f"{results.manifest_path} is missing; rerun the same sweep to rebuild it from the "
            "task files"
        )
        checks = tuple(check_task(results, *task) for task in found)
        return VerifyReport(folder, problem, checks)
    if manifest["format"] != FORMAT:
        problem = (
            f"{results.manifest_path}: results format {manifest['format']}, written without "
            f"checksums; rerun the same sweep into {folder} to recompute its tasks"
        )
    tasks: list[TaskCheck] = []
    summaries: list[str] = []
    for name, entry in manifest["scenarios"].items():
        checks = check_recorded(results, name, entry)
        tasks += checks
        summary = _summary_problem(results, name, checks)
        if summary is not None:
            summaries.append(summary)
    return VerifyReport(
        folder, problem, tuple(tasks), tuple(summaries), tuple(_strays(results, manifest))
    )

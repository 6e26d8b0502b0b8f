"""Reading a results directory: what :mod:`anchorcov.experiments.results` writes, verified.

:func:`load_results` reads ``manifest.json`` and every finished task it records, each checked by
:mod:`anchorcov.experiments.verify` first (a damaged directory is refused: figures of damaged
results would look right), into a :class:`Results`: per scenario a :class:`ScenarioResults`
with its sweep points (:class:`PointSpec`, the resolved configuration of each) and its
:class:`FinishedTask` records, whose per-state tables are read from their parquet files on
first use. The figures and the report (:mod:`anchorcov.reports`) draw and measure from these.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from ..geometry.polygon import FloatArray
from .config import ConfigError, Scenario, parse_override, scenario_from_dict
from .results import FORMAT as RESULTS_FORMAT
from .results import LIST_COLUMNS, SCALAR_COLUMNS, ResultsDir, ResultsFileError
from .verify import check_recorded, damaged_message

__all__ = [
    "PAPER_ORDER",
    "FinishedTask",
    "PointSpec",
    "Results",
    "ScenarioResults",
    "apply_overrides",
    "load_results",
]

# The paper's panel order (Figs. 3, 4): the GPS baseline, then AOC without and
# with consensus; figures and report list a scenario's methods in it (summary.csv rows follow
# results.METHOD_ORDER instead).
PAPER_ORDER = ("cvt", "aoc-nc", "aoc")


def _set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    *parents, leaf = key.split(".")
    node = data
    for part in parents:
        child = node.get(part)
        if not isinstance(child, dict):
            child = node[part] = {}
        node = child
    node[leaf] = value


def apply_overrides(
    config: Mapping[str, Any], overrides: Iterable[Sequence[Any]]
) -> dict[str, Any]:
    """A copy of a resolved scenario dict with dotted ``[key, value]`` overrides set in it.

    A value stored as text (``"5"``) is read as a TOML value, exactly as ``--set key=5`` would
    be; text that is no TOML value (``"two words"``) stays text.
    """
    data = copy.deepcopy(dict(config))
    for key, value in overrides:
        if isinstance(value, str):
            try:
                _, value = parse_override(f"{key}={value}")
            except ConfigError:
                pass  # a plain string value: validation of the point's scenario judges it
        _set_dotted(data, str(key), value)
    return data


@dataclass(frozen=True, eq=False)
class PointSpec:
    """One sweep point of a scenario: its index, label, overrides and the resolved config."""

    index: int
    label: str
    overrides: tuple[tuple[str, Any], ...]
    config: dict[str, Any]

    def get(self, dotted: str, default: Any = None) -> Any:
        """A value of the point's config by dotted key (``"robots.count"``)."""
        node: Any = self.config
        for part in dotted.split("."):
            if not isinstance(node, Mapping) or part not in node:
                return default
            node = node[part]
        return node

    def scenario(self, **updates: Any) -> Scenario:
        """The validated :class:`Scenario` of this point; ``updates`` are dotted keys with ``__``
        for ``.`` (``metrics__restarts=0``)."""
        data = copy.deepcopy(self.config)
        for key, value in updates.items():
            _set_dotted(data, key.replace("__", "."), value)
        # Keep only the tables the scenario model knows: a manifest written by another package
        # version may carry report-only tables (plot settings) the model does not validate.
        known = {k: v for k, v in data.items() if k in Scenario.model_fields and k != "sweep"}
        return scenario_from_dict(known, source=f"manifest point {self.index}")

    @property
    def anchor_sigma(self) -> float:
        """σ_AP of the point (m; the mean when given per robot)."""
        sigma = self.get("sensors.anchor_sigma", 0.0)
        return float(np.mean(sigma)) if isinstance(sigma, list | tuple) else float(sigma)

    @property
    def robot_count(self) -> int:
        return int(self.get("robots.count", 0))


@dataclass(eq=False)
class FinishedTask:
    """The stored record of one finished, verified task: a (method, sweep point, seed) run with
    its summary and per-state table (unlike :class:`anchorcov.experiments.tasks.Task`, the unit
    of work a sweep runs, which holds the point's validated scenario)."""

    scenario: str
    method: str
    point: int
    seed: int
    summary: dict[str, Any]
    table: Path

    @property
    def has_series(self) -> bool:
        return self.table.is_file()

    @cached_property
    def series(self) -> dict[str, FloatArray]:
        """The per-step scalar columns (``step``, ``time``, ``cost``, …) as 1-D arrays."""
        names = set(pq.read_schema(self.table).names)
        wanted = [c for c in SCALAR_COLUMNS if c in names]
        table = pq.read_table(self.table, columns=wanted)
        return {c: table.column(c).to_numpy().astype(np.float64) for c in wanted}

    def robots(self) -> dict[str, FloatArray]:
        """The per-robot list columns (``x``, ``y``, ``radius``, ``angle``, ``heading``,
        ``centre_x``, ``centre_y``) the file has, as ``(T+1, N)``: tasks written before the
        headings and workspace centres were stored lack the last three."""
        names = set(pq.read_schema(self.table).names)
        wanted = [c for c in LIST_COLUMNS if c in names]
        table = pq.read_table(self.table, columns=wanted)
        return {c: np.asarray(table.column(c).to_pylist(), dtype=np.float64) for c in wanted}

    def value(self, key: str) -> float:
        """A numeric summary value (NaN when absent or null)."""
        v = self.summary.get(key)
        return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan


@dataclass(eq=False)
class ScenarioResults:
    """Everything the directory holds about one scenario."""

    name: str
    config: dict[str, Any]
    methods: list[str]
    seeds: list[int]
    points: list[PointSpec]
    tasks: list[FinishedTask] = field(default_factory=list)

    @property
    def expected_tasks(self) -> int:
        return len(self.methods) * len(self.points) * len(self.seeds)

    def point(self, index: int) -> PointSpec:
        for p in self.points:
            if p.index == index:
                return p
        raise KeyError(f"{self.name}: no sweep point {index}")

    def tasks_for(self, method: str | None = None, point: int | None = None) -> list[FinishedTask]:
        """Finished tasks, sorted by seed, optionally of one method and/or one sweep point."""
        found = [
            t
            for t in self.tasks
            if (method is None or t.method == method) and (point is None or t.point == point)
        ]
        return sorted(found, key=lambda t: (t.point, t.seed))

    def run_methods(self, point: int | None = None) -> list[str]:
        """Methods with at least one finished task, in the paper's order."""
        have = {t.method for t in self.tasks_for(point=point)}
        ordered = [m for m in PAPER_ORDER if m in have]
        return ordered + sorted(have - set(ordered))

    def run_points(self) -> list[PointSpec]:
        """Sweep points with at least one finished task."""
        have = {t.point for t in self.tasks}
        return [p for p in self.points if p.index in have]

    def first_seed(self, point: int, methods: Sequence[str]) -> int | None:
        """The smallest seed finished by every one of ``methods`` at ``point`` (else by any)."""
        sets = [{t.seed for t in self.tasks_for(m, point) if t.has_series} for m in methods]
        sets = [s for s in sets if s]
        if not sets:
            return None
        common = set.intersection(*sets)
        return min(common) if common else min(set.union(*sets))

    def task(self, method: str, point: int, seed: int) -> FinishedTask | None:
        for t in self.tasks_for(method, point):
            if t.seed == seed and t.has_series:
                return t
        return None

    @property
    def plot_frames(self) -> list[int] | None:
        frames = self.config.get("plot", {}).get("frames")
        return [int(f) for f in frames] if frames else None

    @property
    def own_frame_robots(self) -> list[int] | None:
        robots = self.config.get("plot", {}).get("own_frame_robots")
        return [int(r) for r in robots] if robots else None


@dataclass(eq=False)
class Results:
    """A results directory: its manifest and every scenario it names."""

    root: Path
    manifest: dict[str, Any]
    scenarios: dict[str, ScenarioResults]

    def get(self, name: str) -> ScenarioResults | None:
        """The scenario ``name`` if the directory has finished tasks of it, else ``None``."""
        s = self.scenarios.get(name)
        return s if s is not None and s.tasks else None


def _points(name: str, entry: Mapping[str, Any], config: dict[str, Any]) -> list[PointSpec]:
    raw = entry.get("points") or [{"index": 0, "label": "", "overrides": []}]
    points = []
    for p in raw:
        overrides = tuple((str(k), v) for k, v in p.get("overrides", []))
        points.append(
            PointSpec(
                index=int(p["index"]),
                label=str(p.get("label", "")),
                overrides=overrides,
                config=apply_overrides(config, overrides),
            )
        )
    return points


def load_results(results_dir: Path | str) -> Results:
    """Read ``manifest.json`` and every finished task it records, verified.

    Raises ``FileNotFoundError`` when the directory has no manifest, and
    :class:`~anchorcov.experiments.results.ResultsFileError` (one line naming the file; an
    ``OSError`` too) when the manifest or a finished task does not verify, or the directory is
    of results format 1 (no checksums): figures of damaged results would look right.
    """
    root = Path(results_dir)
    store = ResultsDir(root)
    manifest = store.read_manifest()
    if manifest is None:
        raise FileNotFoundError(f"{root}: no manifest.json; allowed: a sweep results directory")
    if manifest["format"] != RESULTS_FORMAT:
        raise ResultsFileError(
            f"{store.manifest_path}: results format {manifest['format']}, written without "
            f"checksums; rerun the same sweep into {root} to recompute its tasks",
            store.manifest_path,
        )
    scenarios: dict[str, ScenarioResults] = {}
    for name, entry in manifest["scenarios"].items():
        checks = check_recorded(store, name, entry)
        damaged = [c for c in checks if c.damaged]
        if damaged:
            raise ResultsFileError(damaged_message(root, damaged), damaged[0].path, damaged=True)
        config = dict(entry["config"])
        scenarios[name] = ScenarioResults(
            name=name,
            config=config,
            methods=list(entry["methods"]),
            seeds=list(entry["seeds"]),
            points=_points(name, entry, config),
            tasks=[
                FinishedTask(
                    scenario=name,
                    method=c.method,
                    point=c.point,
                    seed=c.seed,
                    summary=c.summary or {},
                    table=store.task_paths(name, c.method, c.point, c.seed)[0],
                )
                for c in checks
                if c.ok
            ],
        )
    return Results(root, manifest, scenarios)

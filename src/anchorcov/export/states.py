"""The states of one stored run, as a viewer draws them: picked from a results directory, with
the cells and squares of each state derived from the stored truth.

:func:`select_task` picks one finished task of a verified results directory
(:func:`~anchorcov.experiments.reading.load_results`, which refuses a damaged one) and refuses a
scenario, method, sweep point or seed the directory does not hold in one line naming those it
does. :func:`run_states` reads the task's per-state table (docs/results.md) into a
:class:`RunStates`: true positions, the true anchor, each robot's ``(r_i, θ_i)``, and, where
the table records them, each robot's true heading and the centre of its workspace (its anchor
estimate). The true Voronoi cells (eq. (1)) are computed here with the project's kernels on the
workspace the metrics are measured on, ``Q`` of eq. (5) about the true anchor
(:func:`~anchorcov.experiments.runner.truth_boundary`: the nominal ``(r*, θ*)`` or the agreed
one, paper-notes §12), the same cells the coverage cost ``H(t)`` (eq. (2)) integrates over.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow.parquet as pq

from ..errors import ResultsError
from ..experiments.reading import FinishedTask, PointSpec, Results, ScenarioResults
from ..experiments.results import SCALAR_COLUMNS
from ..experiments.results import task_id as results_task_id
from ..experiments.runner import truth_boundary
from ..geometry import Square, voronoi_cells
from ..geometry.polygon import FloatArray
from ..geometry.regions import square_geometry

__all__ = [
    "CENTRE_COLUMNS",
    "HEADING_COLUMN",
    "ExportError",
    "RunStates",
    "run_states",
    "select_task",
]

#: Per-robot columns of docs/results.md that tasks written before them lack: the centre of
#: robot i's workspace square in the world frame (its anchor estimate, m) and its true heading
#: ψ_i (rad). Tables without them are exported with the true anchor as every centre and
#: heading 0.
CENTRE_COLUMNS = ("centre_x", "centre_y")
HEADING_COLUMN = "heading"


class ExportError(ResultsError):
    """A run that cannot be exported as asked: a scenario, method, point or seed the results
    directory does not hold, or a missing extra. One line, naming what is allowed."""


def _listing(values: list[int] | list[str]) -> str:
    return ", ".join(str(v) for v in values) or "none"


def select_task(
    results: Results,
    scenario: str | None = None,
    method: str | None = None,
    point: int | None = None,
    seed: int | None = None,
) -> tuple[ScenarioResults, FinishedTask]:
    """The finished task of ``results`` that the arguments name.

    ``scenario`` may be left out when the directory holds one scenario, ``method`` when the
    scenario ran one; ``point`` defaults to the smallest sweep point with a finished task of
    the method, ``seed`` to the smallest finished seed there. Raises :class:`ExportError` (one
    line, listing what the directory holds) for anything it does not hold.
    """
    root = results.root
    held = [name for name in results.scenarios if results.get(name) is not None]
    if scenario is None:
        if len(held) != 1:
            raise ExportError(
                f"SCENARIO: {root} holds {len(held)} scenarios with finished tasks; name one: "
                f"{_listing(held)}"
            )
        scenario = held[0]
    data = results.get(scenario)
    if data is None:
        raise ExportError(
            f"SCENARIO: {root} holds no finished task of scenario {scenario!r}; allowed: "
            f"{_listing(held)}"
        )
    methods = data.run_methods()
    if method is None:
        if len(methods) != 1:
            raise ExportError(
                f"--method: {scenario} has tasks of {len(methods)} methods; name one: "
                f"{_listing(methods)}"
            )
        method = methods[0]
    if method not in methods:
        raise ExportError(
            f"--method: {scenario} has no finished task of method {method!r}; allowed: "
            f"{_listing(methods)}"
        )
    points = sorted({t.point for t in data.tasks_for(method)})
    if point is None:
        point = points[0]
    if point not in points:
        raise ExportError(
            f"--point: {scenario} has no finished {method} task at sweep point {point}; "
            f"allowed: {_listing(points)}"
        )
    seeds = [t.seed for t in data.tasks_for(method, point) if t.has_series]
    if seed is None and seeds:
        seed = seeds[0]
    task = None if seed is None else data.task(method, point, seed)
    if task is None:
        raise ExportError(
            f"--seed: {scenario} has no finished {method} task of seed {seed} at sweep point "
            f"{point}; allowed: {_listing(seeds)}"
        )
    return data, task


@dataclass(frozen=True, eq=False)
class RunStates:
    """The ``S = T + 1`` stored states of one task, in the world frame (m, rad, s).

    ``centres`` is the centre of each robot's own workspace square (the table's
    ``centre_x``/``centre_y``, else the true anchor: ``centres_recorded`` says which);
    ``headings`` each robot's true heading ψ_i (the table's ``heading``, else 0:
    ``headings_recorded``). ``boundary`` is ``(r, θ)`` of the workspace ``Q`` truth is measured
    on; ``metrics`` holds the table's scalar columns (docs/results.md), ``time`` among them.
    """

    task: FinishedTask
    point: PointSpec
    positions: FloatArray  # (S, N, 2) true p_i
    headings: FloatArray  # (S, N) true ψ_i, or zeros
    headings_recorded: bool
    anchor: FloatArray  # (S, 2) the true anchor p_C
    radius: FloatArray  # (S, N) r_i
    angle: FloatArray  # (S, N) θ_i, in the common heading reference (the world's x axis)
    centres: FloatArray  # (S, N, 2) centre of robot i's square
    centres_recorded: bool
    boundary: tuple[float, float]  # (r, θ) of Q
    metrics: dict[str, FloatArray]

    @property
    def task_id(self) -> str:
        """``<scenario>/<method>/p<point>-s<seed>``."""
        t = self.task
        return results_task_id(t.scenario, t.method, t.point, t.seed)

    @property
    def unrecorded(self) -> list[str]:
        """What the table lacks and the export stands in for, one phrase each (empty when the
        table records headings and centres)."""
        return [
            what
            for what, recorded in (
                ("headings (poses and robot frames use heading 0)", self.headings_recorded),
                ("square centres (squares drawn about the true anchor)", self.centres_recorded),
            )
            if not recorded
        ]

    @property
    def count(self) -> int:
        """Number of states S = T + 1."""
        return int(self.positions.shape[0])

    @property
    def robots(self) -> int:
        """Number of robots N."""
        return int(self.positions.shape[1])

    @property
    def time(self) -> FloatArray:
        """``t · dt`` of each state (s)."""
        return self.metrics["time"]

    def workspace(self, k: int) -> Square:
        """``Q`` at state ``k``: the ``(r, θ)`` square of eq. (5) about the true anchor."""
        return Square(self.anchor[k], *self.boundary)

    def cells(self, k: int) -> list[FloatArray]:
        """The true Voronoi cells of state ``k``'s positions in :meth:`workspace` (eq. (1)),
        each ``(m, 2)`` counter-clockwise; ``(0, 2)`` for an empty cell."""
        return voronoi_cells(self.positions[k], self.workspace(k))

    def own_square(self, k: int, i: int) -> FloatArray | None:
        """The corners ``(4, 2)`` of robot ``i``'s own workspace at state ``k``: the square of
        half-width ``r_i`` rotated by ``θ_i`` about its centre (paper-notes §4); None where
        ``r_i`` is no positive radius (a failed consensus update can leave one)."""
        r = float(self.radius[k, i])
        if not (np.isfinite(r) and r > 0.0):
            return None
        # Square's own formula without its checks (a tenth of the time, for N squares a state):
        # the radius is checked above, centre and angle are stored truth.
        return square_geometry(self.centres[k, i], r, float(self.angle[k, i]))[0]


def _per_robot(table: dict[str, list[list[float]]], name: str) -> FloatArray:
    return np.asarray(table[name], dtype=np.float64)


def run_states(data: ScenarioResults, task: FinishedTask) -> RunStates:
    """Read ``task``'s per-state table into :class:`RunStates` (see the module docstring)."""
    names = set(pq.read_schema(task.table).names)
    extra = [c for c in (*CENTRE_COLUMNS, HEADING_COLUMN) if c in names]
    columns = ["x", "y", "radius", "angle", *extra]
    table = pq.read_table(task.table, columns=columns).to_pydict()
    positions = np.stack([_per_robot(table, "x"), _per_robot(table, "y")], axis=-1)
    series = task.series
    anchor = np.column_stack([series["anchor_x"], series["anchor_y"]])
    centres_recorded = all(c in names for c in CENTRE_COLUMNS)
    if centres_recorded:
        centres = np.stack([_per_robot(table, c) for c in CENTRE_COLUMNS], axis=-1)
    else:
        centres = np.repeat(anchor[:, None, :], positions.shape[1], axis=1)
    headings_recorded = HEADING_COLUMN in names
    headings = (
        _per_robot(table, HEADING_COLUMN)
        if headings_recorded
        else np.zeros(positions.shape[:2], dtype=np.float64)
    )
    point = data.point(task.point)
    return RunStates(
        task=task,
        point=point,
        positions=positions,
        headings=headings,
        headings_recorded=headings_recorded,
        anchor=anchor,
        radius=_per_robot(table, "radius"),
        angle=_per_robot(table, "angle"),
        centres=centres,
        centres_recorded=centres_recorded,
        boundary=truth_boundary(point, task.seed),
        metrics={c: series[c] for c in SCALAR_COLUMNS if c in series},
    )

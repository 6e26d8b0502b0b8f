"""What figures re-derive from the simulator: the workspace truth, and one task re-simulated.

The stored tables hold true positions and costs, not what each robot believed; figures that show
a robot's own frame or the density at a step re-run the task (:func:`record_run`, deterministic
from its seed) with an observer that keeps :class:`Snapshot` records. :func:`truth_boundary` is
the workspace the metrics are measured on, defined in :mod:`anchorcov.experiments.runner` (the
MCAP export draws it too) and re-exported here.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...experiments.config import Scenario, scenario_from_dict, scenario_to_dict
from ...experiments.reading import PointSpec
from ...experiments.runner import build_density, scenario_boundary, simulate, truth_boundary
from ...geometry import Square, voronoi_cells
from ...geometry.polygon import FloatArray

__all__ = [
    "OwnView",
    "Snapshot",
    "clamp_frames",
    "density_grid",
    "own_view",
    "record_run",
    "scenario_boundary",
    "truth_boundary",
    "truth_name",
]


def truth_name(point: PointSpec) -> str:
    """How figures call the workspace truth is measured on."""
    agreed = point.get("metrics.workspace", "nominal") == "agreed"
    return "agreed workspace" if agreed else "nominal workspace"


@dataclass(frozen=True)
class OwnView:
    """What robot ``robot`` knows at one step, in its own frame (``ⁱP``, ``ⁱQ``, its cells)."""

    robot: int
    points: FloatArray
    own: int
    ids: tuple[int, ...]
    workspace: Square
    cells: tuple[FloatArray, ...]
    centroid: FloatArray


@dataclass(frozen=True)
class Snapshot:
    """Truth at one step (world frame) and, when asked, some robots' own views."""

    step: int
    time: float
    positions: FloatArray
    headings: FloatArray
    anchor: FloatArray
    workspace: Square
    cells: tuple[FloatArray, ...]
    density: Any
    views: tuple[OwnView, ...] = ()


def own_view(agent: Any, robot: int) -> OwnView:
    """A robot's partition in its own frame: ``voronoi_cells(ⁱP, ⁱQ)`` (eq.
    (8)), as the robot itself computes it."""
    points, own, ids = agent.team_in_own_frame()
    region = agent.workspace()
    return OwnView(
        robot=robot,
        points=np.array(points, dtype=np.float64),
        own=int(own),
        ids=tuple(int(j) for j in ids),
        workspace=region,
        cells=tuple(np.array(c) for c in voronoi_cells(points, region)),
        centroid=np.array(agent.centroid, dtype=np.float64),
    )


def record_run(
    scenario: Scenario,
    method: str,
    seed: int,
    states: Callable[[int], bool],
    robots: Sequence[int] = (),
    final: bool = False,
) -> list[Snapshot]:
    """Re-simulate one task and keep a :class:`Snapshot` of every state ``t < T`` for which
    ``states(t)`` is true, with the own views of ``robots``; with ``final``, also the last state
    ``T`` (truth only: the robots do not act on it).

    The observer runs after the robots act and before the world moves, so at observer step ``k``
    the world is in state ``k`` and each agent's cell is the one it computed from that state.
    H* restarts are switched off: they only feed the metrics stream, never the robots, so the
    trajectory is the stored one and the re-run is cheaper.
    """
    data = scenario_to_dict(scenario)
    data.pop("sweep", None)  # a point's scenario has no sweep of its own
    data["metrics"] = {**data.get("metrics", {}), "restarts": 0}
    s = scenario_from_dict(data, source=f"re-simulation of {scenario.name}")
    snaps: list[Snapshot] = []

    def observer(step: int, world: Any, agents: Sequence[Any]) -> None:
        if not states(step):
            return
        region = world.nominal_workspace()
        positions = world.positions
        snaps.append(
            Snapshot(
                step=step,
                time=float(world.time),
                positions=positions,
                headings=np.array(world.poses[:, 2]),
                anchor=np.array(world.anchor),
                workspace=region,
                cells=tuple(np.array(c) for c in voronoi_cells(positions, region)),
                density=world.density,
                views=tuple(own_view(agents[i], i) for i in robots),
            )
        )

    result = simulate(s, method, seed, observer=observer)
    last = result.steps
    if final and not (snaps and snaps[-1].step == last):
        anchor = np.array(result.anchor[-1])
        region = Square(anchor, *scenario_boundary(s, seed))
        positions = np.array(result.positions[-1])
        time = last * s.dt
        snaps.append(
            Snapshot(
                step=last,
                time=time,
                positions=positions,
                headings=np.array(result.headings[-1]),
                anchor=anchor,
                workspace=region,
                cells=tuple(np.array(c) for c in voronoi_cells(positions, region)),
                density=build_density(s).at(time),
            )
        )
    return snaps


def density_grid(
    density: Any, lo: FloatArray, hi: FloatArray, resolution: int = 120
) -> tuple[FloatArray, tuple[float, float, float, float]]:
    """φ sampled on a ``resolution²`` grid over the box ``[lo, hi]`` (for shading only)."""
    xs = np.linspace(lo[0], hi[0], resolution)
    ys = np.linspace(lo[1], hi[1], resolution)
    gx, gy = np.meshgrid(xs, ys)
    values = np.asarray(density.value(np.stack([gx, gy], axis=-1)), dtype=np.float64)
    return values.reshape(gy.shape), (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))


def clamp_frames(
    frames: Sequence[int] | None, steps: int, count: int = 5, where: str = ""
) -> list[int]:
    """State indices to draw: ``plot.frames`` within ``0 … T``, else ``count`` evenly spaced
    states from the first to the last.

    A frame past T (after ``--set steps=…``, which the scenario accepts, since only figures draw
    frames) is left out with one warning line that names it (``where``, the scenario, first):
    the figure shows the states the run has, each panel at the step it names; with every frame
    past T the list is empty and the caller draws no frames figure."""
    if not frames:
        frames = np.linspace(0, steps, count).round().astype(int).tolist()
    past = [int(f) for f in frames if int(f) > steps]
    kept = sorted({max(int(f), 0) for f in frames if int(f) <= steps})
    if past:
        warnings.warn(
            (f"{where}: " if where else "")
            + f"plot.frames {', '.join(map(str, past))} past the run's last state {steps} "
            f"(steps = {steps}): "
            + ("left out of the frames figure" if kept else "no frames figure"),
            stacklevel=2,
        )
    return kept

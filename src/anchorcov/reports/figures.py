"""The paper's figures from a results directory (read by :mod:`anchorcov.experiments.reading`).

One figure family per scenario name (section "Experiments and Results" of the paper):

- ``small``, ``large`` (Figs. N4_0.1std, N6_0.1std): initial positions; final positions and exact
  cells of CVT, AOC without consensus and AOC in the global frame (first seed); r(t) mean ± std.
- ``orientation`` (Fig. N4_orientation): the initial global view and the partition as each robot
  of ``plot.own_frame_robots`` sees it in its own frame (a re-simulation with an observer).
- ``scalability`` (Fig. scalability_exp): H(t) and R(t) per N; final H and R(T) against N.
- ``noise`` (Fig. noise_exp): H(t) and R(t) per σ_AP; final regret against σ_AP; R(T) against T
  on log-log axes with fitted exponents beside Theorem 2's √T (NOTES §7: measured, not asserted).
- ``dynamic-density``, ``dynamic-anchor`` (Figs. N4_targetTracking, N4_dynamicAP): frame
  sequences at ``plot.frames`` steps from a re-simulation of AOC's first seed.
- any other scenario: H(t) and R(t) per method and sweep point.

Costs are the paper's H (eq. ``tarditionalLLoydCost``, with the ½, NOTES §6) on true positions,
the true density and the nominal workspace; r(t) = H(t) − H* and R(T) = Σ r(t) (eq.
``eqn: regret``). Figures are drawn on matplotlib's Agg canvas (no screen, no pyplot state).
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colors as mcolors
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from ..experiments import runner
from ..experiments.config import ConfigError, Scenario, scenario_from_dict, scenario_to_dict
from ..experiments.reading import (
    PAPER_ORDER,
    FinishedTask,
    PointSpec,
    Results,
    ScenarioResults,
    load_results,
)
from ..experiments.runner import build_density, simulate
from ..geometry import ConvexPolygon, Square, voronoi_cells
from ..geometry.polygon import FloatArray
from ..sim.engine import SimulationError

__all__ = [
    "METHOD_COLORS",
    "METHOD_LABELS",
    "METHOD_ORDER",
    "FigureFile",
    "GrowthFit",
    "draw_figures",
    "fit_growth_exponent",
    "plot_results",
]

log = logging.getLogger(__name__)

# The paper's panel order (Figs. N4_0.1std, N6_0.1std): the GPS baseline, then AOC without and
# with consensus. Colours are fixed per method across every figure so panels can be compared.
METHOD_ORDER = PAPER_ORDER
METHOD_COLORS = {"cvt": "#1f77b4", "aoc-nc": "#ff7f0e", "aoc": "#2ca02c"}
METHOD_LABELS = {"cvt": "CVT (GPS)", "aoc-nc": "AOC (no consensus)", "aoc": "AOC (consensus)"}
_METHOD_STYLE = {"aoc": "-", "cvt": "--", "aoc-nc": ":"}
_UNKNOWN_COLOR = "#7f7f7f"

# --- statistics -------------------------------------------------------------------------------


@dataclass(frozen=True)
class GrowthFit:
    """``log R = exponent · log T + log_coefficient`` fitted by least squares."""

    exponent: float
    log_coefficient: float
    points: int

    def __call__(self, t: FloatArray) -> FloatArray:
        return np.exp(self.log_coefficient) * np.asarray(t, dtype=np.float64) ** self.exponent


def fit_growth_exponent(
    steps: Sequence[float] | FloatArray,
    cumulative_regret: Sequence[float] | FloatArray,
    start_fraction: float = 0.5,
) -> GrowthFit:
    """Fit ``R(T) ≈ c · T^a`` over the last part of a run (Theorem 2 bounds ``a`` by ½).

    Least squares on ``log R`` against ``log T`` over the points with ``T ≥ start_fraction ·
    max T`` (default: the second half of the run) where ``T > 0`` and ``R > 0``; the early
    transient, where r(t) is still falling, would otherwise dominate the slope. NaN when fewer
    than two points qualify.
    """
    t = np.asarray(steps, dtype=np.float64)
    r = np.asarray(cumulative_regret, dtype=np.float64)
    ok = np.isfinite(t) & np.isfinite(r) & (t > 0) & (r > 0)
    if not ok.any():
        return GrowthFit(math.nan, math.nan, 0)
    ok &= t >= start_fraction * t[ok].max()
    if ok.sum() < 2 or np.ptp(t[ok]) == 0:
        return GrowthFit(math.nan, math.nan, int(ok.sum()))
    slope, intercept = np.polyfit(np.log(t[ok]), np.log(r[ok]), 1)
    return GrowthFit(float(slope), float(intercept), int(ok.sum()))


def stack_series(tasks: Sequence[FinishedTask], column: str) -> tuple[FloatArray, FloatArray]:
    """``(time (L,), values (trials, L))`` of one column over trials, NaN-padded to the longest
    run (a run that stopped at convergence contributes nothing after it stopped)."""
    runs = [t.series for t in tasks if t.has_series and column in t.series]
    if not runs:
        return np.zeros(0), np.zeros((0, 0))
    longest = max(runs, key=lambda s: s[column].size)
    out = np.full((len(runs), longest[column].size), np.nan)
    for i, s in enumerate(runs):
        out[i, : s[column].size] = s[column]
    return longest["time"], out


def nan_mean_std(values: FloatArray, axis: int = 0) -> tuple[FloatArray, FloatArray]:
    """Mean and sample standard deviation (ddof 1; 0 for one trial), ignoring NaN."""
    v = np.asarray(values, dtype=np.float64)
    n = np.sum(np.isfinite(v), axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        total = np.nansum(v, axis=axis)
        mean = np.where(n > 0, total / np.maximum(n, 1), np.nan)
        dev = np.nansum((v - np.expand_dims(mean, axis)) ** 2, axis=axis)
        std = np.where(n > 1, np.sqrt(dev / np.maximum(n - 1, 1)), 0.0)
    return mean, std


# --- drawing helpers --------------------------------------------------------------------------


@dataclass(frozen=True)
class FigureFile:
    """A written figure: its scenario, a short name, what it shows and its file(s)."""

    scenario: str
    name: str
    caption: str
    paths: tuple[Path, ...]


def new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(
    data: ScenarioResults,
    fig: Figure,
    out_dir: Path,
    stem: str,
    caption: str,
    formats: Sequence[str],
) -> FigureFile:
    """Write ``fig`` as ``out_dir/stem.<fmt>`` for every format; the record the report links."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in formats:
        path = out_dir / f"{stem}.{fmt}"
        fig.savefig(path, format=fmt, dpi=110)
        paths.append(path)
    return FigureFile(data.name, stem, caption, tuple(paths))


def method_color(method: str) -> str:
    return METHOD_COLORS.get(method, _UNKNOWN_COLOR)


def method_label(method: str) -> str:
    return METHOD_LABELS.get(method, method)


def _shade(method: str, i: int, k: int) -> tuple[float, float, float]:
    """The method's colour, light for the first of ``k`` sweep points and full for the last, so a
    sweep reads as an ordered family while the method stays recognisable."""
    base = np.array(mcolors.to_rgb(method_color(method)))
    fade = 0.55 * (1.0 - i / max(k - 1, 1)) if k > 1 else 0.0
    return tuple(base + (1.0 - base) * fade)  # type: ignore[return-value]


def cost_unit(config: Mapping[str, Any]) -> str:
    """The unit of H = Σ ∫ ½‖q − p‖² φ dq: m⁴ for φ = 1, m² for a probability density."""
    kind = (config.get("density") or {}).get("kind", "uniform")
    if kind == "uniform":
        return "m⁴"
    if kind in ("gaussian_mixture", "moving_gaussian"):
        return "m²"
    return "m²·[φ·m²]"


def draw_cells(
    ax: Axes,
    cells: Sequence[FloatArray],
    color: str,
    highlight: int | None = None,
    alpha: float = 0.12,
) -> None:
    """Exact Voronoi cells as filled polygons; ``highlight`` is filled more strongly."""
    polys = [c for c in cells if len(c) >= 3]
    if polys:
        ax.add_collection(
            PolyCollection(polys, facecolors=color, edgecolors=color, alpha=alpha, linewidths=1.0)
        )
        ax.add_collection(
            PolyCollection(polys, facecolors="none", edgecolors=color, linewidths=1.0)
        )
    if highlight is not None and 0 <= highlight < len(cells) and len(cells[highlight]) >= 3:
        ax.add_collection(
            PolyCollection(
                [cells[highlight]], facecolors=color, edgecolors="black", alpha=0.45, linewidths=1.8
            )
        )


def draw_region(ax: Axes, region: ConvexPolygon, color: str = "black", **kw: Any) -> None:
    v = np.vstack([region.vertices, region.vertices[:1]])
    ax.plot(v[:, 0], v[:, 1], color=color, **kw)


def draw_robots(
    ax: Axes, points: FloatArray, color: str, ids: Sequence[int] | None = None, size: float = 40
) -> None:
    ax.scatter(points[:, 0], points[:, 1], s=size, color=color, edgecolors="black", zorder=5)
    labels = ids if ids is not None else range(len(points))
    for (x, y), j in zip(points, labels, strict=True):
        ax.annotate(str(j), (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7, zorder=6)


def square_axes(ax: Axes, lo: FloatArray, hi: FloatArray, frame: str = "global frame") -> None:
    span = float(max(hi - lo)) * 0.55 + 1e-9
    mid = (lo + hi) / 2
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x, {frame} (m)")
    ax.set_ylabel(f"y, {frame} (m)")


def _not_run(ax: Axes, what: str) -> None:
    ax.text(0.5, 0.5, f"{what}\nnot run", ha="center", va="center", transform=ax.transAxes)
    ax.set_xticks([])
    ax.set_yticks([])


def _band(ax: Axes, x: FloatArray, values: FloatArray, color: Any, label: str, **kw: Any) -> None:
    """Mean line with a ± one standard deviation band over trials."""
    mean, std = nan_mean_std(values)
    ax.plot(x, mean, color=color, label=label, **kw)
    if values.shape[0] > 1:
        ax.fill_between(x, mean - std, mean + std, color=color, alpha=0.2, linewidth=0)


def nominal_square(config: Mapping[str, Any], anchor: Sequence[float]) -> Square:
    """The nominal workspace Q (eq. ``eq:square``): half-width r*, angle θ*, about the anchor."""
    ws = config.get("workspace") or {}
    return Square(anchor, float(ws.get("radius", 1.0)), math.radians(ws.get("angle_deg", 0.0)))


def truth_boundary(point: PointSpec, seed: int) -> tuple[float, float]:
    """``(r, θ)`` of the workspace truth is measured on (and CVT covers) in one trial.

    ``metrics.workspace = "nominal"`` (the default): the scenario's ``(r*, θ*)``. ``"agreed"``:
    the boundary exact consensus reaches from the trial's proposals, as the runner defines it.
    """
    if point.get("metrics.workspace", "nominal") == "nominal":
        ws = point.config.get("workspace") or {}
        return float(ws.get("radius", 1.0)), math.radians(ws.get("angle_deg", 0.0))
    return scenario_boundary(point.scenario(), seed)


def scenario_boundary(s: Scenario, seed: int) -> tuple[float, float]:
    """:func:`truth_boundary` of a validated scenario."""
    reference = getattr(runner, "reference_boundary", None)
    if getattr(s.metrics, "workspace", "nominal") == "nominal" or reference is None:
        # (A runner without the option measures on the nominal workspace.)
        return s.workspace.radius, s.workspace.angle
    r, theta = reference(s, runner.trial_start(s, seed))
    return float(r), float(theta)


def truth_name(point: PointSpec) -> str:
    """How figures call the workspace truth is measured on."""
    agreed = point.get("metrics.workspace", "nominal") == "agreed"
    return "agreed workspace" if agreed else "nominal workspace"


# --- small / large: Figs. N4_0.1std and N6_0.1std ---------------------------------------------


def plot_coverage(data: ScenarioResults, out_dir: Path, formats: Sequence[str]) -> list[FigureFile]:
    """Initial positions; final positions and exact cells of CVT, AOC without consensus and AOC
    (first seed, global frame); r(t) mean ± std over trials (Figs. N4_0.1std, N6_0.1std)."""
    files = []
    points = data.run_points()
    for point in points:
        methods = data.run_methods(point.index)
        seed = data.first_seed(point.index, methods)
        if seed is None:
            continue
        config = point.config
        fig = new_figure(22, 4.6)
        axes = fig.subplots(1, 5)
        first = next(t for m in methods if (t := data.task(m, point.index, seed)) is not None)
        start = first.robots()
        s0 = first.series
        r_truth, theta_truth = truth_boundary(point, seed)
        q0 = Square((s0["anchor_x"][0], s0["anchor_y"][0]), r_truth, theta_truth)
        xy0 = np.column_stack([start["x"][0], start["y"][0]])
        lo, hi = q0.vertices.min(axis=0), q0.vertices.max(axis=0)
        draw_region(axes[0], q0, lw=1.5)
        draw_cells(axes[0], voronoi_cells(xy0, q0), "#9e9e9e", alpha=0.08)
        draw_robots(axes[0], xy0, "#9e9e9e")
        axes[0].plot(*q0.center, marker="*", color="red", ms=12, ls="none", label="anchor")
        axes[0].set_title(f"Initial positions (seed {seed})")
        axes[0].legend(loc="upper right", fontsize=7)
        square_axes(axes[0], lo, hi)
        for ax, method in zip(axes[1:4], METHOD_ORDER, strict=True):
            task = data.task(method, point.index, seed)
            if task is None:
                _not_run(ax, method_label(method))
                ax.set_title(method_label(method))
                continue
            rb, s = task.robots(), task.series
            anchor = (s["anchor_x"][-1], s["anchor_y"][-1])
            q = Square(anchor, r_truth, theta_truth)
            xy = np.column_stack([rb["x"][-1], rb["y"][-1]])
            color = method_color(method)
            for j in range(xy.shape[0]):
                ax.plot(rb["x"][:, j], rb["y"][:, j], color=color, lw=0.6, alpha=0.5)
            draw_cells(ax, voronoi_cells(xy, q), color)
            if method != "cvt":
                # Each robot's own boundary (r_i, θ_i), drawn about the true anchor: without
                # consensus they differ, and the cells each robot computes do not tile Q.
                for r_i, a_i in zip(rb["radius"][-1], rb["angle"][-1], strict=True):
                    if r_i > 0:
                        draw_region(ax, Square(anchor, r_i, a_i), color=color, lw=0.7, ls="--")
            draw_region(ax, q, lw=1.5)
            draw_robots(ax, xy, color)
            ax.plot(*anchor, marker="*", color="red", ms=12, ls="none")
            ax.set_title(f"{method_label(method)}: final, H = {s['cost'][-1]:.4g}")
            # Frame the robots' own boundaries too, up to twice the nominal one: a larger agreed
            # radius is why AOC's robots spread past Q.
            r_cap = 2.0 * q.half_width
            own = [
                Square(anchor, min(r, r_cap), a).vertices
                for r, a in zip(rb["radius"][-1], rb["angle"][-1], strict=True)
                if r > 0
            ]
            all_xy = np.vstack([xy, q.vertices, xy0, *(own if method != "cvt" else [])])
            square_axes(ax, all_xy.min(axis=0), all_xy.max(axis=0))
        ax = axes[4]
        unit = cost_unit(config)
        for method in methods:
            time, values = stack_series(data.tasks_for(method, point.index), "regret")
            if values.size:
                legend = f"{method_label(method)} (n = {values.shape[0]})"
                _band(ax, time, values, method_color(method), legend)
        ax.set_xlabel("time t (s)")
        ax.set_ylabel(f"regret r(t) = H(t) − H* ({unit})")
        ax.set_title("r(t), mean ± 1 std over trials")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        suffix = "" if len(data.points) == 1 else f"_p{point.index}"
        label = f" ({point.label})" if len(data.points) > 1 else ""
        fig.suptitle(
            f"{data.name}{label}: coverage in the global frame (exact cells on the "
            f"{truth_name(point)}; dashed: each robot's own boundary about the true anchor)"
        )
        stem = f"{data.name}{suffix}_coverage"
        caption = (
            f"{data.name}{label}: initial positions, final positions and cells of CVT, AOC "
            f"without consensus and AOC (seed {seed}), and r(t) mean ± 1 std over trials"
        )
        files.append(_save(data, fig, out_dir, stem, caption, formats))
    return files


# --- re-simulation with an observer ------------------------------------------------------------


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
    ``eq: anchor_oriented_voronoi``), as the robot itself computes it."""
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


def _reference_method(data: ScenarioResults, point: int) -> str | None:
    methods = data.run_methods(point)
    for m in ("aoc", "aoc-nc", "cvt"):
        if m in methods:
            return m
    return methods[0] if methods else None


def _clamp_frames(frames: Sequence[int] | None, steps: int, count: int = 5) -> list[int]:
    """State indices to draw: ``plot.frames`` clipped to ``0 … T``, else ``count`` evenly spaced
    states from the first to the last."""
    if not frames:
        frames = np.linspace(0, steps, count).round().astype(int).tolist()
    return sorted({min(max(int(f), 0), steps) for f in frames})


# --- orientation: Fig. N4_orientation ----------------------------------------------------------


def plot_orientation(
    data: ScenarioResults, out_dir: Path, formats: Sequence[str]
) -> list[FigureFile]:
    """The initial global view and, at the final step, the partition each robot of
    ``plot.own_frame_robots`` computes in its own frame (Fig. N4_orientation, Theorem 1)."""
    files = []
    for point in data.run_points():
        method = _reference_method(data, point.index)
        seed = data.first_seed(point.index, [method]) if method else None
        if method is None or seed is None:
            continue
        scenario = point.scenario()
        n = scenario.robots.count
        robots = [r for r in (data.own_frame_robots or range(n)) if 0 <= r < n]
        last = scenario.steps - 1
        snaps = record_run(scenario, method, seed, lambda k, last=last: k in (0, last), robots)
        first, final = snaps[0], snaps[-1]
        color = method_color(method)
        fig = new_figure(4.4 * (1 + len(robots)), 4.6)
        axes = np.atleast_1d(fig.subplots(1, 1 + len(robots)))
        ax = axes[0]
        q = first.workspace
        draw_region(ax, q, lw=1.5)
        draw_cells(ax, first.cells, "#9e9e9e", alpha=0.08)
        draw_robots(ax, first.positions, "#9e9e9e")
        span = 0.15 * q.half_width
        for (x, y), psi in zip(first.positions, first.headings, strict=True):
            ax.arrow(
                x,
                y,
                span * math.cos(psi),
                span * math.sin(psi),
                width=span * 0.06,
                color="black",
                length_includes_head=True,
                zorder=6,
            )
        ax.plot(*first.anchor, marker="*", color="red", ms=12, ls="none", label="anchor")
        ax.legend(loc="upper right", fontsize=7)
        ax.set_title(f"Initial, global frame (seed {seed}; arrows: headings)")
        square_axes(ax, q.vertices.min(axis=0), q.vertices.max(axis=0))
        for ax, view in zip(axes[1:], final.views, strict=True):
            draw_cells(ax, view.cells, color, highlight=view.own)
            draw_region(ax, view.workspace, lw=1.5)
            draw_robots(ax, view.points, color, ids=view.ids)
            ax.plot(
                *view.workspace.center,
                marker="*",
                color="red",
                ms=12,
                ls="none",
                label="anchor estimate",
            )
            ax.plot(
                *view.centroid, marker="x", color="black", ms=8, ls="none", label="own centroid"
            )
            ax.legend(loc="upper right", fontsize=7)
            box = np.vstack([view.workspace.vertices, view.points])
            square_axes(ax, box.min(axis=0), box.max(axis=0), frame=f"robot {view.robot} frame")
            ax.set_title(f"Robot {view.robot}'s frame, step {final.step} (own cell dark)")
        fig.suptitle(
            f"{data.name}: {method_label(method)}, the partition as each robot sees it in its "
            "own odometry frame"
        )
        suffix = "" if len(data.points) == 1 else f"_p{point.index}"
        stem = f"{data.name}{suffix}_own_frames"
        caption = (
            f"{data.name}: initial global view and robots {robots}' own-frame partitions at step "
            f"{final.step} ({method_label(method)}, seed {seed})"
        )
        files.append(_save(data, fig, out_dir, stem, caption, formats))
    return files


# --- dynamic density / anchor: Figs. N4_targetTracking and N4_dynamicAP -----------------------


def plot_frames(data: ScenarioResults, out_dir: Path, formats: Sequence[str]) -> list[FigureFile]:
    """Frames at ``plot.frames`` steps of AOC's first seed: density φ shaded, anchor, nominal
    workspace and true cells (Figs. N4_targetTracking, N4_dynamicAP)."""
    files = []
    for point in data.run_points():
        method = _reference_method(data, point.index)
        seed = data.first_seed(point.index, [method]) if method else None
        if method is None or seed is None:
            continue
        scenario = point.scenario()
        frames = _clamp_frames(data.plot_frames, scenario.steps)
        wanted = set(frames)
        anchors: list[FloatArray] = []

        def keep(step: int, wanted: set[int] = wanted) -> bool:
            return step in wanted

        # The last state T is seen by no observer call; a run that stops at convergence ends
        # early, and then its last state stands in for the frames it never reached.
        final = max(frames) >= scenario.steps or scenario.convergence.stop
        snaps = record_run(scenario, method, seed, keep, final=final)
        task = data.task(method, point.index, seed)
        if task is not None:
            s = task.series
            anchors = [np.column_stack([s["anchor_x"], s["anchor_y"]])]
        box = np.vstack([np.vstack([sn.workspace.vertices, sn.positions]) for sn in snaps])
        lo, hi = box.min(axis=0), box.max(axis=0)
        pad = 0.08 * float(max(hi - lo))
        lo, hi = lo - pad, hi + pad
        grids = [density_grid(sn.density, lo, hi) for sn in snaps]
        vmax = max(float(g.max()) for g, _ in grids)
        vmin = min(float(g.min()) for g, _ in grids)
        shaded = vmax > vmin
        color = method_color(method)
        fig = new_figure(4.4 * len(snaps) + 1.0, 4.6)
        axes = np.atleast_1d(fig.subplots(1, len(snaps)))
        image = None
        for ax, sn, (grid, extent) in zip(axes, snaps, grids, strict=True):
            if shaded:
                image = ax.imshow(
                    grid,
                    origin="lower",
                    extent=extent,
                    cmap="Reds",
                    vmin=vmin,
                    vmax=vmax,
                    alpha=0.8,
                    interpolation="bilinear",
                )
            if anchors:
                path = anchors[0][: sn.step + 1]
                ax.plot(path[:, 0], path[:, 1], color="red", lw=0.8, alpha=0.6)
            draw_cells(ax, sn.cells, color, alpha=0.08)
            draw_region(ax, sn.workspace, lw=1.5)
            draw_robots(ax, sn.positions, color)
            ax.plot(*sn.anchor, marker="*", color="red", ms=12, ls="none", label="anchor")
            ax.set_title(f"t = {sn.time:.1f} s (step {sn.step})")
            square_axes(ax, lo, hi)
        axes[0].legend(loc="upper right", fontsize=7)
        if image is not None:
            fig.colorbar(image, ax=list(axes), shrink=0.8, label=f"density φ ({_phi_unit(point)})")
        fig.suptitle(
            f"{data.name}: {method_label(method)}, seed {seed}: true cells on the "
            f"{truth_name(point)} (outline) about the anchor (star)"
            + (", density φ shaded" if shaded else "")
        )
        suffix = "" if len(data.points) == 1 else f"_p{point.index}"
        stem = f"{data.name}{suffix}_frames"
        caption = (
            f"{data.name}: frames at steps {[sn.step for sn in snaps]} "
            f"({method_label(method)}, seed {seed}): density, anchor, workspace and true cells"
        )
        files.append(_save(data, fig, out_dir, stem, caption, formats))
    return files


def _phi_unit(point: PointSpec) -> str:
    kind = point.get("density.kind", "uniform")
    return "1/m²" if kind in ("gaussian_mixture", "moving_gaussian") else "a.u."


# --- sweeps: scalability (Fig. scalability_exp) and noise (Fig. noise_exp) ---------------------


def _sweep_curves(
    data: ScenarioResults,
    values: Mapping[int, float],
    label: Callable[[float], str],
    methods: Sequence[str],
    title: str,
) -> Figure:
    """H(t) and R(t), mean over trials, one line per sweep point (light to dark)."""
    fig = new_figure(12, 4.6)
    ax_h, ax_r = fig.subplots(1, 2)
    order = sorted(values, key=lambda i: values[i])
    unit = cost_unit(data.config)
    lines: dict[Axes, list[tuple[FloatArray, FloatArray, dict[str, Any]]]] = {ax_h: [], ax_r: []}
    for method in methods:
        style = _METHOD_STYLE.get(method, "-.")
        for k, index in enumerate(order):
            tasks = data.tasks_for(method, index)
            color = _shade(method, k, len(order))
            name = f"{method_label(method)}, {label(values[index])} (n = {len(tasks)})"
            for ax, column in ((ax_h, "cost"), (ax_r, "cumulative_regret")):
                time, v = stack_series(tasks, column)
                if v.size:
                    style_kw = {"color": color, "ls": style, "label": name}
                    lines[ax].append((time, nan_mean_std(v)[0], style_kw))
    for ax, drawn in lines.items():
        means = np.concatenate([m for _, m, _ in drawn]) if drawn else np.zeros(0)
        positive = means[np.isfinite(means) & (means > 0)]
        # Team sizes change H by orders of magnitude: a linear axis would flatten all but one.
        log = bool(positive.size and positive.max() > 10 * positive.min())
        for time, mean, kw in drawn:
            ax.plot(time, np.where(mean > 0, mean, np.nan) if log else mean, **kw)
        if log:
            ax.set_yscale("log")
    ax_h.set_ylabel(f"cost H(t) ({unit})")
    ax_r.set_ylabel(f"cumulative regret R(t) = Σ r ({unit})")
    ax_h.set_title("Cost H(t), mean over trials")
    ax_r.set_title("Cumulative regret R(t), mean over trials")
    for ax in (ax_h, ax_r):
        ax.set_xlabel("time t (s)")
        ax.grid(alpha=0.3, which="both")
    ax_r.legend(fontsize=6, ncol=2 if len(order) * len(methods) > 8 else 1)
    fig.suptitle(title)
    return fig


def _final_against(
    data: ScenarioResults,
    values: Mapping[int, float],
    panels: Sequence[tuple[str, str]],
    xlabel: str,
    title: str,
    log_x: bool = False,
) -> Figure:
    """Summary values (``final_cost``, …) against the swept quantity, mean ± std per method."""
    fig = new_figure(6 * len(panels), 4.6)
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    order = sorted(values, key=lambda i: values[i])
    for ax, (key, ylabel) in zip(axes, panels, strict=True):
        for method in data.run_methods():
            xs, means, stds = [], [], []
            for index in order:
                v = np.array([t.value(key) for t in data.tasks_for(method, index)])
                v = v[np.isfinite(v)]
                if v.size:
                    m, s = nan_mean_std(v)
                    xs.append(values[index])
                    means.append(float(m))
                    stds.append(float(s))
            if xs:
                ax.errorbar(
                    xs,
                    means,
                    yerr=stds,
                    color=method_color(method),
                    marker="o",
                    capsize=3,
                    ls=_METHOD_STYLE.get(method, "-."),
                    label=method_label(method),
                )
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        if log_x:
            ax.set_xscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    return fig


def plot_scalability(
    data: ScenarioResults, out_dir: Path, formats: Sequence[str]
) -> list[FigureFile]:
    """H(t) and R(t) per N; final H and R(T) against N (Fig. scalability_exp)."""
    values = {p.index: float(p.robot_count) for p in data.run_points()}
    if not values:
        return []
    unit = cost_unit(data.config)
    methods = [m for m in ("aoc", "cvt") if m in data.run_methods()] or data.run_methods()
    files = []
    fig = _sweep_curves(
        data,
        values,
        lambda n: f"N = {n:.0f}",
        methods,
        f"{data.name}: cost and cumulative regret for each team size N (AOC solid, CVT dashed)",
    )
    stem = f"{data.name}_curves"
    caption = f"{data.name}: H(t) and R(t) for each N, mean over trials"
    files.append(_save(data, fig, out_dir, stem, caption, formats))
    fig = _final_against(
        data,
        values,
        [
            ("final_cost", f"final cost H(T) ({unit})"),
            ("cumulative_regret", f"cumulative regret R(T) ({unit})"),
        ],
        "number of robots N",
        f"{data.name}: final H and R(T) against N (mean ± 1 std)",
        log_x=max(values.values()) / max(min(values.values()), 1) >= 8,
    )
    stem = f"{data.name}_vs_n"
    caption = f"{data.name}: final H and R(T) against N, mean ± 1 std over trials"
    files.append(_save(data, fig, out_dir, stem, caption, formats))
    return files


@dataclass(frozen=True)
class NoiseGrowth:
    """R(T) growth at one σ_AP > 0: the trial-mean curve, its fit and each trial's fit."""

    point: int
    sigma: float
    steps: FloatArray
    mean: FloatArray
    fit: GrowthFit
    trials: tuple[GrowthFit, ...]


def noise_growth(data: ScenarioResults, method: str) -> list[NoiseGrowth]:
    """R(T) growth exponents per sweep point with σ_AP > 0, ordered by σ_AP (NOTES §7)."""
    out = []
    for point in data.run_points():
        sigma = point.anchor_sigma
        tasks = [t for t in data.tasks_for(method, point.index) if t.has_series]
        if sigma <= 0 or not tasks:
            continue
        _, values = stack_series(tasks, "cumulative_regret")
        steps = np.arange(values.shape[1], dtype=np.float64)  # R is per control step (R(0) = 0)
        mean = nan_mean_std(values)[0]
        trials = tuple(fit_growth_exponent(steps, row) for row in values)
        out.append(
            NoiseGrowth(point.index, sigma, steps, mean, fit_growth_exponent(steps, mean), trials)
        )
    return sorted(out, key=lambda g: g.sigma)


def plot_noise(data: ScenarioResults, out_dir: Path, formats: Sequence[str]) -> list[FigureFile]:
    """H(t), R(t) per σ_AP; final regret against σ_AP; R(T) against T on log-log axes with the
    fitted exponents beside Theorem 2's √T (Fig. noise_exp; NOTES §7)."""
    values = {p.index: p.anchor_sigma for p in data.run_points()}
    if not values:
        return []
    unit = cost_unit(data.config)
    # The paper states σ_AP as a percentage of the environment size (the side 2 r*).
    side = 2.0 * float((data.config.get("workspace") or {}).get("radius", 1.0))
    methods = [m for m in ("aoc", "cvt") if m in data.run_methods()] or data.run_methods()
    files = []
    fig = _sweep_curves(
        data,
        values,
        lambda s: f"σ_AP = {s:.3g} m ({100 * s / side:.3g} % of 2r*)",
        methods,
        f"{data.name}: cost and cumulative regret for each anchor noise σ_AP",
    )
    stem = f"{data.name}_curves"
    caption = f"{data.name}: H(t) and R(t) for each σ_AP, mean over trials"
    files.append(_save(data, fig, out_dir, stem, caption, formats))
    fig = _final_against(
        data,
        values,
        [("final_regret", f"final regret r(T) = H(T) − H* ({unit})")],
        "anchor noise σ_AP (m per axis)",
        f"{data.name}: final regret against σ_AP (mean ± 1 std)",
    )
    stem = f"{data.name}_regret"
    caption = f"{data.name}: final regret against σ_AP per method, mean ± 1 std over trials"
    files.append(_save(data, fig, out_dir, stem, caption, formats))
    method = growth_method(data)
    growth = noise_growth(data, method) if method else []
    fig = new_figure(7, 5)
    ax = fig.subplots()
    for k, g in enumerate(growth):
        ok = (g.steps > 0) & (g.mean > 0)
        ax.plot(
            g.steps[ok],
            g.mean[ok],
            color=_shade(method or "aoc", k, len(growth)),
            label=f"σ_AP = {g.sigma:.3g} m: fitted exponent {g.fit.exponent:.3f}",
        )
        if math.isfinite(g.fit.exponent):
            tt = g.steps[ok & (g.steps >= 0.5 * g.steps[-1])]
            ax.plot(tt, g.fit(tt), color="black", ls=":", lw=1)
    if growth:
        # Theorem 2's bound O(√(T(1 + σ²))) as a slope-½ reference, drawn through the noisiest
        # curve's fit at mid-run so the eye compares slopes, not levels.
        g = growth[-1]
        t_end = max(float(g.steps[-1]), 2.0)
        tt = np.geomspace(1.0, t_end, 50)
        level = float(g.fit(np.array([t_end / 2]))[0]) if math.isfinite(g.fit.exponent) else 1.0
        ax.plot(
            tt,
            level * np.sqrt(tt / (t_end / 2)),
            color="grey",
            ls="--",
            lw=1.5,
            label="Theorem 2 reference ∝ √T (slope ½)",
        )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.legend(fontsize=7)
    else:
        _not_run(ax, "no σ_AP > 0 point")
    ax.set_xlabel("horizon T (control steps)")
    ax.set_ylabel(f"cumulative regret R(T) ({unit})")
    ax.grid(alpha=0.3, which="both")
    ax.set_title(
        f"{data.name}: R(T) growth, {method_label(method or '')}, mean over trials\n"
        "(dotted: least-squares fit on the second half of the run)"
    )
    stem = f"{data.name}_growth"
    caption = (
        f"{data.name}: R(T) against T on log-log axes per σ_AP > 0 with fitted exponents and "
        "a √T reference line"
    )
    files.append(_save(data, fig, out_dir, stem, caption, formats))
    return files


def growth_method(data: ScenarioResults) -> str | None:
    """The method whose R(T) growth is fitted: AOC (the method anchor noise acts on)."""
    methods = data.run_methods()
    for m in ("aoc", "aoc-nc", "cvt"):
        if m in methods:
            return m
    return methods[0] if methods else None


def plot_generic(data: ScenarioResults, out_dir: Path, formats: Sequence[str]) -> list[FigureFile]:
    """H(t) and R(t) per method and sweep point, for a scenario without a dedicated figure."""
    points = data.run_points()
    if not points:
        return []
    values = {p.index: float(k) for k, p in enumerate(points)}
    labels = {float(k): (p.label or f"point {p.index}") for k, p in enumerate(points)}
    fig = _sweep_curves(
        data,
        values,
        lambda v: labels[v],
        data.run_methods(),
        f"{data.name}: cost and cumulative regret per method and sweep point",
    )
    stem = f"{data.name}_curves"
    caption = f"{data.name}: H(t) and R(t) per method and sweep point, mean over trials"
    return [_save(data, fig, out_dir, stem, caption, formats)]


FIGURES: dict[str, Callable[[ScenarioResults, Path, Sequence[str]], list[FigureFile]]] = {
    "small": plot_coverage,
    "large": plot_coverage,
    "orientation": plot_orientation,
    "scalability": plot_scalability,
    "noise": plot_noise,
    "dynamic-density": plot_frames,
    "dynamic-anchor": plot_frames,
}


def draw_figures(
    results_dir: Path | str, formats: Sequence[str] = ("png",), results: Results | None = None
) -> list[FigureFile]:
    """Draw every figure the directory has data for into ``results_dir/figures``.

    A scenario that is absent or has no finished task is skipped (the report says "not run").
    ``formats`` are matplotlib file formats: ``png`` (default), ``svg``, ``pdf``.
    """
    formats = [f.lower().lstrip(".") for f in formats]
    bad = [f for f in formats if f not in ("png", "svg", "pdf")]
    if bad or not formats:
        raise ValueError(f"plot_results: formats {bad or formats!r}; allowed: png, svg, pdf")
    results = results if results is not None else load_results(results_dir)
    out_dir = Path(results_dir) / "figures"
    files: list[FigureFile] = []
    for name, data in results.scenarios.items():
        if not data.tasks:
            log.info("%s: no finished tasks; no figure", name)
            continue
        try:
            files.extend(FIGURES.get(name, plot_generic)(data, out_dir, formats))
        except (ConfigError, SimulationError) as exc:
            # A manifest written by another package version may hold a scenario this one can
            # no longer validate or re-run; the other figures and the report still stand.
            warnings.warn(f"{name}: figures not drawn: {exc}", stacklevel=2)
    return files


def plot_results(results_dir: Path | str, formats: Sequence[str] = ("png",)) -> list[Path]:
    """Draw the paper's figures from a results directory into ``results_dir/figures/``; return
    every file written (one per figure and format)."""
    return [p for f in draw_figures(results_dir, formats) for p in f.paths]

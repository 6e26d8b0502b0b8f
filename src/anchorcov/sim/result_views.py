"""Views of a :class:`~anchorcov.sim.engine.RunResult`: its per-state columns (the rows of a
task's parquet file and of :meth:`RunResult.to_frame`), a one-line summary for its ``repr`` and
a figure of the coverage path and the curves.

The columns are defined here once: the results writer (:mod:`anchorcov.experiments.results`)
stores exactly these, and ``docs/results.md`` documents them with their units. pandas and
matplotlib are imported only when a frame or a figure is asked for.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .engine import RunResult

__all__ = ["result_figure", "result_frame", "result_repr", "state_columns"]

#: What ``to_frame`` says when pandas is missing: one line, naming the extra that brings it.
PANDAS_MISSING = (
    "RunResult.to_frame needs pandas, an optional dependency: pip install 'anchorcov[pandas]'"
)


def state_columns(result: RunResult) -> dict[str, np.ndarray]:
    """The per-state columns of one run, ``t = 0 … T`` (per-robot columns as ``(T+1, N)``).

    ``rounds``, ``radius``, ``angle``, ``radius_spread``, ``mean_radius``, ``centre_x``,
    ``centre_y``, ``centre_error`` and ``max_centre_error`` at state ``t ≥ 1`` describe the step
    that led to it; at ``t = 0`` they describe the workspaces the robots start from: the
    proposals ``(r_i, θ_i)``, except for ``cvt`` whose robots start from (and keep) the nominal
    ``(r*, θ*)``, 0 rounds, and the centres of their first workspaces (those of step 0, as at
    ``t = 1``). A centre is where the robot's workspace lay in the world
    (:attr:`~anchorcov.sim.engine.RunResult.centres`), its error the distance to the true
    anchor at the state its step observed (:attr:`~anchorcov.sim.engine.RunResult.centre_error`:
    ``t − 1``'s anchor for state ``t ≥ 1``), the mean over robots and the largest.
    ``heading`` is each robot's true heading ψ_i at the state. ``regret`` is
    ``r(t) = H(t) − H*(t)`` (eq. (17)), ``cumulative_regret`` ``R(t) = Σ_{s=1}^{t} r(s)``.
    ``min_distance`` is the smallest true distance between two robots (``inf`` for one robot),
    ``contacts`` the pairs closer than two body radii (:mod:`anchorcov.sim.metrics`).
    """
    n_states = result.cost.shape[0]
    n_robots = result.positions.shape[1]
    if result.method == "cvt":
        initial = np.tile(np.asarray(result.nominal_boundary, dtype=np.float64), (n_robots, 1))
    else:
        initial = np.asarray(result.proposals, dtype=np.float64)
    boundary = np.concatenate([initial[None], result.boundary], axis=0)
    radius, angle = boundary[:, :, 0], boundary[:, :, 1]
    # Step k's workspaces describe state k + 1; state 0 gets the first ones (step 0's).
    centres = np.concatenate([result.centres[:1], result.centres], axis=0)
    error = result.centre_error
    error = np.concatenate([error[:1], error], axis=0)
    step = np.arange(n_states, dtype=np.int64)
    return {
        "step": step,
        "time": step * float(result.dt),
        "cost": np.asarray(result.cost, dtype=np.float64),
        "optimal": np.asarray(result.optimal, dtype=np.float64),
        "regret": np.asarray(result.regret, dtype=np.float64),
        "cumulative_regret": np.asarray(result.cumulative_regret, dtype=np.float64),
        "max_centroid_distance": np.asarray(result.centroid_distance, dtype=np.float64).max(axis=1),
        "rounds": np.concatenate([[0], np.asarray(result.rounds)]).astype(np.int64),
        "radius_spread": np.ptp(radius, axis=1),
        "mean_radius": radius.mean(axis=1),
        "anchor_x": np.asarray(result.anchor[:, 0], dtype=np.float64),
        "anchor_y": np.asarray(result.anchor[:, 1], dtype=np.float64),
        "min_distance": np.asarray(result.min_distance, dtype=np.float64),
        "contacts": np.asarray(result.contacts, dtype=np.int64),
        "centre_error": error.mean(axis=1),
        "max_centre_error": error.max(axis=1),
        "x": np.asarray(result.positions[:, :, 0], dtype=np.float64),
        "y": np.asarray(result.positions[:, :, 1], dtype=np.float64),
        "radius": np.ascontiguousarray(radius),
        "angle": np.ascontiguousarray(angle),
        "heading": np.asarray(result.headings, dtype=np.float64),
        "centre_x": np.ascontiguousarray(centres[:, :, 0]),
        "centre_y": np.ascontiguousarray(centres[:, :, 1]),
    }


def result_repr(result: RunResult) -> str:
    """``RunResult(method='aoc', seed=3, steps=200, robots=4, H(T)=…, H*=…, r(T)=…, R(T)=…,
    …)``: what the run was and how it ended, no arrays."""
    final = {
        "final_cost": float(result.cost[-1]),
        "optimal_cost": float(result.optimal[-1]),
        "final_regret": float(result.regret[-1]),
        "cumulative_regret": float(result.cumulative_regret[-1]),
    }
    if result.consensus and result.steps:
        final["agreed_radius"] = float(result.boundary[-1, :, 0].mean())
    parts = [
        f"method={result.method!r}",
        f"seed={result.seed}",
        f"steps={result.steps}",
        f"robots={result.positions.shape[1]}",
        *(f"{k}={v:.6g}" for k, v in final.items()),
        f"converged_step={result.converged_step}",
        f"collisions={result.collisions}",
    ]
    if "team_path" in result.extra:
        parts.append(f"team_path={result.extra['team_path']!r}")
    return f"RunResult({', '.join(parts)})"


def result_frame(result: RunResult) -> Any:
    """The per-state metrics as a pandas DataFrame: one row per state ``t = 0 … T``, the
    one-value-per-state columns of :func:`state_columns` (the parquet's scalar columns)."""
    try:
        import pandas as pd
    except ImportError:
        raise ImportError(PANDAS_MISSING) from None
    columns = {k: v for k, v in state_columns(result).items() if v.ndim == 1}
    return pd.DataFrame(columns)


def result_figure(result: RunResult) -> Any:
    """A matplotlib Figure: left, every robot's true path (start ○, end ●), the anchor's and the
    nominal workspace at the end; right, the coverage cost H(t), the optimum H*(t) and the
    regret r(t) against time. Not registered with pyplot: ``fig.savefig(path)`` writes it."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..geometry import Square

    fig = Figure(figsize=(10.0, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    path_ax, curve_ax = fig.subplots(1, 2)
    xy = result.positions
    for i in range(xy.shape[1]):
        (line,) = path_ax.plot(xy[:, i, 0], xy[:, i, 1], lw=1.0, gid=f"robot {i}")
        path_ax.plot(*xy[0, i], "o", mfc="none", color=line.get_color())
        path_ax.plot(*xy[-1, i], "o", color=line.get_color())
    r_star, theta_star = result.nominal_boundary
    square = Square(result.anchor[-1], r_star, theta_star).vertices
    closed = np.vstack([square, square[:1]])
    path_ax.plot(closed[:, 0], closed[:, 1], "k-", lw=0.8, label="nominal workspace")
    path_ax.plot(result.anchor[:, 0], result.anchor[:, 1], "k*", ms=8, label="anchor")
    path_ax.set_aspect("equal")
    path_ax.set_xlabel("x (m)")
    path_ax.set_ylabel("y (m)")
    path_ax.set_title(f"{result.method}, seed {result.seed}: true paths")
    path_ax.legend(loc="best", fontsize="small")
    time = np.arange(result.cost.shape[0]) * float(result.dt)
    curve_ax.plot(time, result.cost, label="H(t)")
    curve_ax.plot(time, result.optimal, "k--", label="H*")
    curve_ax.plot(time, result.regret, label="r(t) = H(t) − H*")
    curve_ax.set_xlabel("time (s)")
    curve_ax.set_ylabel("coverage cost")
    curve_ax.set_title("cost and regret")
    curve_ax.legend(fontsize="small")
    return fig

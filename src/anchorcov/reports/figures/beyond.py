"""Beyond the paper: the filtered anchor estimate (``aoc-kf``, docs/estimator.md) measured.

What the report's section "Beyond the paper" computes and draws, from the stored results only:

- on ``noise``, the final regret r(T) of every method against σ_AP, and the law
  ``R(T) ≈ c · σ_AP^a · T^b`` fitted per method by least squares on ``log R`` over every trial's
  second half (:func:`fit_regret_law`), with bootstrap confidence intervals over trials: the
  bound that holds in place of Theorem 2's √T (paper-notes §7);
- on ``dynamic-anchor``, where each robot centred its workspace against the true anchor: how
  far from it and how far behind it along its motion (:func:`centre_lag`);
- on ``drift``, r(T) against the odometry drift: where filtering stops helping.

The figures are named ``<scenario>_filter_<what>`` (:data:`FILTER_TAG`); the report shows them
in that section, not beside the paper's figures, which draw the paper's methods only. The
``noise`` and ``dynamic-anchor`` drawers return no figure when the filtered method did not run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...experiments.reading import FinishedTask, ScenarioResults
from ...geometry.polygon import FloatArray
from .stats import nan_mean_std, stack_series
from .style import (
    METHOD_STYLE,
    FigureFile,
    cost_unit,
    method_color,
    method_label,
    new_figure,
    save_figure,
    shade,
)
from .sweeps import summary_errorbars

__all__ = [
    "FILTERED",
    "FILTER_TAG",
    "LAW_LEVEL",
    "RegretLaw",
    "centre_lag",
    "centre_lag_series",
    "fit_regret_law",
    "plot_drift",
    "plot_filter_noise",
    "plot_filter_tracking",
]

FILTERED = "aoc-kf"
# Figures of this module carry it in their name; the report places them in "Beyond the paper".
FILTER_TAG = "_filter_"
# Two-sided confidence level of the fitted law's intervals, and the bootstrap that gives them.
LAW_LEVEL = 0.95
LAW_RESAMPLES = 1000
LAW_SEED = 0
# The law is fitted on the part of each run where the early transient has passed (as the
# growth exponents of paper-notes §7 are).
LAW_START_FRACTION = 0.5


# --- numbers --------------------------------------------------------------------------------


@dataclass(frozen=True)
class RegretLaw:
    """``R(T) ≈ c · σ^a · T^b`` for one method, fitted on ``log R = log c + a log σ + b log T``.

    ``*_ci`` are the :data:`LAW_LEVEL` percentile intervals of a bootstrap that resamples whole
    trials within each σ (a trial's R(T) values are one correlated curve, not independent
    points); ``rms`` is the residual standard deviation of ``log R`` (0.1 ≈ 10 % scatter)."""

    method: str
    log_c: float
    a: float
    b: float
    log_c_ci: tuple[float, float]
    a_ci: tuple[float, float]
    b_ci: tuple[float, float]
    rms: float
    sigmas: tuple[float, ...]
    trials: int
    points: int

    def __call__(self, sigma: float, t: FloatArray) -> FloatArray:
        return np.exp(self.log_c) * sigma**self.a * np.asarray(t, dtype=np.float64) ** self.b


def _law_rows(task: FinishedTask, sigma: float) -> FloatArray | None:
    """``(k, 3)`` rows ``(log σ, log T, log R)`` of one trial over its second half."""
    if not task.has_series or "cumulative_regret" not in task.series:
        return None
    r = task.series["cumulative_regret"]
    t = np.arange(r.size, dtype=np.float64)  # R is per control step (R(0) = 0)
    ok = np.isfinite(r) & (r > 0) & (t > 0) & (t >= LAW_START_FRACTION * (r.size - 1))
    if ok.sum() < 2:
        return None
    return np.column_stack([np.full(ok.sum(), math.log(sigma)), np.log(t[ok]), np.log(r[ok])])


def _solve(rows: FloatArray) -> FloatArray:
    design = np.column_stack([np.ones(rows.shape[0]), rows[:, 0], rows[:, 1]])
    coef, *_ = np.linalg.lstsq(design, rows[:, 2], rcond=None)
    return coef


def fit_regret_law(data: ScenarioResults, method: str) -> RegretLaw | None:
    """Fit ``R(T) ≈ c · σ_AP^a · T^b`` over every finished trial of ``method`` at σ_AP > 0.

    None without trials at two or more σ_AP (``a`` would not be identified)."""
    groups: list[list[FloatArray]] = []
    sigmas = []
    for point in sorted(data.run_points(), key=lambda p: p.anchor_sigma):
        sigma = point.anchor_sigma
        if sigma <= 0:
            continue
        rows = [
            r for t in data.tasks_for(method, point.index) if (r := _law_rows(t, sigma)) is not None
        ]
        if rows:
            groups.append(rows)
            sigmas.append(sigma)
    if len(groups) < 2:
        return None
    every = np.concatenate([r for g in groups for r in g])
    coef = _solve(every)
    design = np.column_stack([np.ones(every.shape[0]), every[:, 0], every[:, 1]])
    rms = float(np.sqrt(np.mean((design @ coef - every[:, 2]) ** 2)))
    # The bootstrap on each trial's normal equations: a resample's X^T X and X^T y are the
    # count-weighted sums of its trials' (the same least squares, 3 x 3 solves instead of
    # thousands of row-wise fits).
    trials = [r for g in groups for r in g]
    gram = np.empty((len(trials), 3, 3))
    moment = np.empty((len(trials), 3))
    for k, rows in enumerate(trials):
        x = np.column_stack([np.ones(rows.shape[0]), rows[:, 0], rows[:, 1]])
        gram[k], moment[k] = x.T @ x, x.T @ rows[:, 2]
    rng = np.random.default_rng(LAW_SEED)
    counts = np.zeros((LAW_RESAMPLES, len(trials)))
    start = 0
    for g in groups:
        picks = rng.integers(0, len(g), (LAW_RESAMPLES, len(g)))
        for j in range(len(g)):
            counts[:, start + j] = (picks == j).sum(axis=1)
        start += len(g)
    boot = np.linalg.solve(
        np.einsum("rk,kij->rij", counts, gram), np.einsum("rk,ki->ri", counts, moment)[..., None]
    )[..., 0]
    tail = 100 * (1 - LAW_LEVEL) / 2
    lo, hi = np.percentile(boot, [tail, 100 - tail], axis=0)
    return RegretLaw(
        method,
        float(coef[0]),
        float(coef[1]),
        float(coef[2]),
        (float(lo[0]), float(hi[0])),
        (float(lo[1]), float(hi[1])),
        (float(lo[2]), float(hi[2])),
        rms,
        tuple(sigmas),
        sum(len(g) for g in groups),
        int(every.shape[0]),
    )


def _step_centres(task: FinishedTask) -> tuple[FloatArray, FloatArray] | None:
    """``(centres (T, N, 2), anchor (T + 1, 2))``: where each robot centred its workspace at
    each step ``k = 0 … T−1`` (rows ``1 … T`` of the per-state columns, docs/results.md) and the
    true anchor at every state; None for a task stored without the centres."""
    robots = task.robots()
    if "centre_x" not in robots or robots["centre_x"].shape[0] < 2:
        return None
    centres = np.stack([robots["centre_x"][1:], robots["centre_y"][1:]], axis=-1)
    anchor = np.column_stack([task.series["anchor_x"], task.series["anchor_y"]])
    return centres, anchor


def centre_lag_series(task: FinishedTask) -> FloatArray | None:
    """``‖c_i(k) − p_AP(k)‖`` per step ``k``, the mean over robots: how far the robots' own
    workspaces lay from the true anchor at the state each step observed (None for a task
    stored without the centres)."""
    stored = _step_centres(task)
    if stored is None:
        return None
    centres, anchor = stored
    gap = centres - anchor[:-1, None, :]
    return np.hypot(gap[..., 0], gap[..., 1]).mean(axis=1)


def centre_lag(task: FinishedTask) -> tuple[float, float, float]:
    """``(lag, distance, worst)`` of the robots' workspace centres against the true anchor, in
    metres, over the steps: ``lag`` is the mean over robots and over the steps from which the
    anchor moves on of ``(p_AP − c_i) · u`` (``u`` its direction of motion to the next state;
    positive: behind; NaN for an anchor that never moves), ``distance`` the mean over robots and
    steps of ``‖c_i − p_AP‖`` (the summary's ``mean_centre_error``) and ``worst`` the mean over
    steps of the largest over robots. All NaN for a task stored without the centres."""
    stored = _step_centres(task)
    if stored is None:
        return math.nan, math.nan, math.nan
    centres, anchor = stored
    gap = anchor[:-1, None, :] - centres
    error = np.hypot(gap[..., 0], gap[..., 1])
    step = np.diff(anchor, axis=0)
    speed = np.hypot(step[:, 0], step[:, 1])
    moving = np.flatnonzero(speed > 0)
    u = step[moving] / speed[moving, None]
    behind = np.einsum("knj,kj->kn", gap[moving], u)
    lag = float(behind.mean()) if moving.size else math.nan
    return lag, float(error.mean()), float(error.max(axis=1).mean())


# --- figures --------------------------------------------------------------------------------


def plot_filter_noise(
    data: ScenarioResults, out_dir: Path, formats: Sequence[str]
) -> list[FigureFile]:
    """``noise``: r(T) against σ_AP per method (log scale), and R(T) against T on log-log axes
    for AOC and the filtered method with the fitted law ``c σ^a T^b`` beside each curve."""
    if not data.tasks_for(FILTERED):
        return []
    unit = cost_unit(data.config)
    sigma = {p.index: p.anchor_sigma for p in data.run_points()}
    fig = new_figure(7, 5)
    ax = fig.subplots()
    summary_errorbars(ax, data, sigma, data.run_methods(), "final_regret")
    ax.set_yscale("log")
    ax.set_xlabel("anchor noise σ_AP (m per axis)")
    ax.set_ylabel(f"final regret r(T) ({unit})")
    ax.set_title(f"{data.name}: final regret against σ_AP, mean ± 1 std over trials")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    files = [
        save_figure(
            data,
            fig,
            out_dir,
            f"{data.name}{FILTER_TAG}regret",
            f"{data.name}: final regret against σ_AP with the filtered anchor (log scale)",
            formats,
        )
    ]
    methods = [m for m in ("aoc", FILTERED) if data.tasks_for(m)]
    fig = new_figure(6 * len(methods), 5)
    axes = np.atleast_1d(fig.subplots(1, len(methods), sharey=True))
    points = sorted(
        (p for p in data.run_points() if p.anchor_sigma > 0), key=lambda p: p.anchor_sigma
    )
    for ax, method in zip(axes, methods, strict=True):
        law = fit_regret_law(data, method)
        for k, point in enumerate(points):
            _, values = stack_series(data.tasks_for(method, point.index), "cumulative_regret")
            if not values.size:
                continue
            mean = nan_mean_std(values)[0]
            t = np.arange(mean.size, dtype=np.float64)
            ok = (t > 0) & (mean > 0)
            ax.plot(
                t[ok],
                mean[ok],
                color=shade(method, k, len(points)),
                label=f"σ_AP = {point.anchor_sigma:.3g} m",
            )
            if law is not None:
                tt = t[ok & (t >= LAW_START_FRACTION * t[-1])]
                ax.plot(tt, law(point.anchor_sigma, tt), color="black", ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("horizon T (control steps)")
        fitted = f"fit c·σ^{law.a:.2f}·T^{law.b:.2f} (dotted)" if law is not None else "no fit"
        ax.set_title(f"{method_label(method)}: R(T), mean over trials\n{fitted}")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    axes[0].set_ylabel(f"cumulative regret R(T) ({unit})")
    files.append(
        save_figure(
            data,
            fig,
            out_dir,
            f"{data.name}{FILTER_TAG}growth",
            f"{data.name}: R(T) on log-log axes per σ_AP, AOC and the filtered anchor, with the "
            "fitted law R ≈ c σ^a T^b over the second half of each run",
            formats,
        )
    )
    return files


def plot_filter_tracking(
    data: ScenarioResults, out_dir: Path, formats: Sequence[str]
) -> list[FigureFile]:
    """``dynamic-anchor``: how far the robots' workspace centres lay from the true anchor over
    time, the mean over robots, per method (mean ± 1 std over trials; tasks stored without the
    centres are left out; no figure when none has them)."""
    if not data.tasks_for(FILTERED):
        return []
    fig = new_figure(8, 4.6)
    ax = fig.subplots()
    drawn = False
    for method in data.run_methods():
        tasks = [t for t in data.tasks_for(method) if t.has_series]
        found = [(t, v) for t in tasks if (v := centre_lag_series(t)) is not None]
        if not found:
            continue
        longest = max(v.size for _, v in found)
        stacked = np.full((len(found), longest), np.nan)
        for i, (_, v) in enumerate(found):
            stacked[i, : v.size] = v
        mean, std = nan_mean_std(stacked)
        # Step k's workspaces were built at time k · dt.
        time = next(t.series["time"][:-1] for t, v in found if v.size == longest)
        color = method_color(method)
        ax.plot(
            time, mean, color=color, ls=METHOD_STYLE.get(method, "-."), label=method_label(method)
        )
        ax.fill_between(time, mean - std, mean + std, color=color, alpha=0.15, lw=0)
        drawn = True
    if not drawn:
        return []
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("‖workspace centre − true anchor‖ (m), mean over robots")
    ax.set_title(f"{data.name}: how far the robots' workspaces lie from the anchor")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return [
        save_figure(
            data,
            fig,
            out_dir,
            f"{data.name}{FILTER_TAG}tracking",
            f"{data.name}: distance from each robot's workspace centre to the true anchor over "
            "time (mean over robots), mean ± 1 std over trials, with and without the filtered "
            "anchor",
            formats,
        )
    ]


def drift_values(data: ScenarioResults) -> dict[int, float]:
    """Each run point's odometry drift (m/√s)."""
    return {p.index: float(p.get("sensors.odometry_drift", 0.0)) for p in data.run_points()}


def plot_drift(data: ScenarioResults, out_dir: Path, formats: Sequence[str]) -> list[FigureFile]:
    """``drift``: r(T) against the odometry drift per method (symmetric-log x: drift 0 is on
    the axis)."""
    drift = drift_values(data)
    fig = new_figure(7, 5)
    ax = fig.subplots()
    summary_errorbars(ax, data, drift, data.run_methods(), "final_regret")
    positive = [d for d in drift.values() if d > 0]
    if positive:
        ax.set_xscale("symlog", linthresh=min(positive))
    ax.set_xlabel("odometry drift (m/√s)")
    ax.set_ylabel(f"final regret r(T) ({cost_unit(data.config)})")
    sigma = data.points[0].anchor_sigma if data.points else math.nan
    ax.set_title(f"{data.name}: final regret against odometry drift (σ_AP = {sigma:.3g} m)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    return [
        save_figure(
            data,
            fig,
            out_dir,
            f"{data.name}{FILTER_TAG}regret",
            f"{data.name}: final regret against odometry drift, mean ± 1 std over trials",
            formats,
        )
    ]

"""Figures of the paper's sweeps: ``scalability`` (Fig. 8) and ``noise`` (Fig. 9).

- ``scalability``: H(t) and R(t) per team size N; final H and R(T) against N;
- ``noise``: H(t) and R(t) per σ_AP; final regret against σ_AP; R(T) against T on log-log axes
  with fitted exponents beside Theorem 2's √T (paper-notes §7: measured, not asserted).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ...experiments.reading import PAPER_ORDER, ScenarioResults
from ...geometry.polygon import FloatArray
from .stats import growth_method, nan_mean_std, noise_growth, stack_series
from .style import (
    METHOD_STYLE,
    FigureFile,
    cost_unit,
    method_color,
    method_label,
    new_figure,
    not_run,
    save_figure,
    shade,
)

__all__ = ["plot_noise", "plot_scalability"]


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
        style = METHOD_STYLE.get(method, "-.")
        for k, index in enumerate(order):
            tasks = data.tasks_for(method, index)
            color = shade(method, k, len(order))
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


def summary_errorbars(
    ax: Axes,
    data: ScenarioResults,
    values: Mapping[int, float],
    methods: Sequence[str],
    key: str,
) -> None:
    """Summary value ``key`` (``final_cost``, ``final_regret``, …) of each sweep point's
    trials against the swept quantity ``values`` (point → x), mean ± std per method, the
    non-finite left out; a method with no finite value draws nothing."""
    for method in methods:
        xs, means, stds = [], [], []
        for index in sorted(values, key=lambda i: values[i]):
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
                ls=METHOD_STYLE.get(method, "-."),
                label=method_label(method),
            )


def _final_against(
    data: ScenarioResults,
    values: Mapping[int, float],
    panels: Sequence[tuple[str, str]],
    xlabel: str,
    title: str,
    log_x: bool = False,
    methods: Sequence[str] | None = None,
) -> Figure:
    """Summary values (``final_cost``, …) against the swept quantity, mean ± std per method
    (``methods``, default every method that ran)."""
    fig = new_figure(6 * len(panels), 4.6)
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    for ax, (key, ylabel) in zip(axes, panels, strict=True):
        summary_errorbars(ax, data, values, data.run_methods() if methods is None else methods, key)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        if log_x:
            ax.set_xscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    return fig


def _compared_methods(data: ScenarioResults) -> list[str]:
    """The methods a sweep's curves compare: AOC and CVT where they ran, else every method."""
    return [m for m in ("aoc", "cvt") if m in data.run_methods()] or data.run_methods()


def _curves_file(
    data: ScenarioResults,
    out_dir: Path,
    formats: Sequence[str],
    values: Mapping[int, float],
    label: Callable[[float], str],
    methods: Sequence[str],
    title: str,
    caption: str,
) -> FigureFile:
    """:func:`_sweep_curves` written as ``<scenario>_curves``."""
    fig = _sweep_curves(data, values, label, methods, title)
    return save_figure(data, fig, out_dir, f"{data.name}_curves", caption, formats)


def plot_scalability(
    data: ScenarioResults, out_dir: Path, formats: Sequence[str]
) -> list[FigureFile]:
    """H(t) and R(t) per N; final H and R(T) against N (Fig. 8)."""
    values = {p.index: float(p.robot_count) for p in data.run_points()}
    if not values:
        return []
    unit = cost_unit(data.config)
    curves = _curves_file(
        data,
        out_dir,
        formats,
        values,
        lambda n: f"N = {n:.0f}",
        _compared_methods(data),
        f"{data.name}: cost and cumulative regret for each team size N (AOC solid, CVT dashed)",
        f"{data.name}: H(t) and R(t) for each N, mean over trials",
    )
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
    caption = f"{data.name}: final H and R(T) against N, mean ± 1 std over trials"
    return [curves, save_figure(data, fig, out_dir, f"{data.name}_vs_n", caption, formats)]


def plot_noise(data: ScenarioResults, out_dir: Path, formats: Sequence[str]) -> list[FigureFile]:
    """H(t), R(t) per σ_AP; final regret against σ_AP; R(T) against T on log-log axes with the
    fitted exponents beside Theorem 2's √T (Fig. 9; paper-notes §7)."""
    values = {p.index: p.anchor_sigma for p in data.run_points()}
    if not values:
        return []
    unit = cost_unit(data.config)
    # The paper states σ_AP as a percentage of the environment size (the side 2 r*).
    side = 2.0 * float((data.config.get("workspace") or {}).get("radius", 1.0))
    files = [
        _curves_file(
            data,
            out_dir,
            formats,
            values,
            lambda s: f"σ_AP = {s:.3g} m ({100 * s / side:.3g} % of 2r*)",
            _compared_methods(data),
            f"{data.name}: cost and cumulative regret for each anchor noise σ_AP",
            f"{data.name}: H(t) and R(t) for each σ_AP, mean over trials",
        )
    ]
    fig = _final_against(
        data,
        values,
        [("final_regret", f"final regret r(T) = H(T) − H* ({unit})")],
        "anchor noise σ_AP (m per axis)",
        f"{data.name}: final regret against σ_AP (mean ± 1 std)",
        # Fig. 9 compares the paper's methods; the filtered anchor has its own figures
        # (:mod:`.beyond`).
        methods=[m for m in data.run_methods() if m in PAPER_ORDER],
    )
    caption = f"{data.name}: final regret against σ_AP per method, mean ± 1 std over trials"
    files.append(save_figure(data, fig, out_dir, f"{data.name}_regret", caption, formats))
    method = growth_method(data)
    growth = noise_growth(data, method) if method else []
    fig = new_figure(7, 5)
    ax = fig.subplots()
    for k, g in enumerate(growth):
        ok = (g.steps > 0) & (g.mean > 0)
        ax.plot(
            g.steps[ok],
            g.mean[ok],
            color=shade(method or "aoc", k, len(growth)),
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
        not_run(ax, "no σ_AP > 0 point")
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
    files.append(save_figure(data, fig, out_dir, stem, caption, formats))
    return files

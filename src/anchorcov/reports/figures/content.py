"""The figures of any scenario that is not one of the paper's, chosen by what its results hold.

The paper's scenarios keep their own figures (:data:`anchorcov.reports.figures.PAPER_FIGURES`);
a scenario of your own, whatever its name, gets, from what its results directory holds:

- ``<name>[_p<i>]_coverage``: the initial positions and each method's final positions, paths and
  exact cells (first seed) on common axes, with the density φ shaded (Figs. 3,
  4 draw the same panels);
- ``<name>_curves``: H(t), r(t) = H(t) − H*, R(t) = Σ r (eq. (17)) and the team's
  mean boundary radius, per method and sweep point, mean ± 1 std over trials;
- ``<name>[_p<i>]_frames`` when ``[plot] frames`` is set: the states it names, re-simulated
  (:mod:`.frames`); a frame past the run's last state is left out with a one-line warning;
- ``<name>[_p<i>]_own_frames`` when ``[plot] own_frame_robots`` is set: the partition each of
  those robots computes in its own frame (Theorem 1; :mod:`.frames`);
- ``<name>_vs_<key>`` for a sweep: final H, r(T) and R(T) against each swept key.

Per-point figures are drawn for at most :data:`MAX_POINT_FIGURES` sweep points (evenly spread
from the first to the last): a grid of thousands would otherwise draw thousands of files.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ...experiments.reading import PointSpec, ScenarioResults
from ...experiments.runner import build_density
from ...geometry import Square, voronoi_cells
from .frames import plot_frames, plot_orientation
from .replay import density_grid, truth_boundary, truth_name
from .stats import nan_mean_std, stack_series
from .style import (
    METHOD_STYLE,
    FigureFile,
    band,
    cost_unit,
    draw_cells,
    draw_density,
    draw_region,
    draw_robots,
    method_color,
    method_label,
    new_figure,
    phi_unit,
    plot_per_point,
    save_figure,
    shade,
    square_axes,
)

__all__ = ["MAX_POINT_FIGURES", "plot_scenario", "shown_points", "swept_keys"]

# Sweep points that get per-point figures (coverage, frames, own frames), spread evenly.
MAX_POINT_FIGURES = 6

# Above this many lines a curve panel's legend names each method once, not every line.
_LEGEND_LINES = 12


def plot_scenario(data: ScenarioResults, out_dir: Path, formats: Sequence[str]) -> list[FigureFile]:
    """Every figure the results of ``data`` have content for (see the module docstring)."""
    points = shown_points(data)
    if not points:
        return []
    files = plot_per_point(data, out_dir, formats, "coverage", _coverage_panels, points)
    files.append(_curves(data, out_dir, formats))
    if data.plot_frames:
        files += plot_frames(data, out_dir, formats, points)
    if data.own_frame_robots:
        files += plot_orientation(data, out_dir, formats, points)
    if len(data.run_points()) > 1:
        files += [_against(data, key, out_dir, formats) for key in swept_keys(data)]
    return files


def shown_points(data: ScenarioResults) -> list[PointSpec]:
    """The sweep points with finished tasks that get per-point figures: all of them up to
    :data:`MAX_POINT_FIGURES`, else that many spread evenly from the first to the last."""
    points = data.run_points()
    if len(points) <= MAX_POINT_FIGURES:
        return points
    picks = np.linspace(0, len(points) - 1, MAX_POINT_FIGURES).round().astype(int)
    return [points[i] for i in sorted(set(picks.tolist()))]


def swept_keys(data: ScenarioResults) -> list[str]:
    """The dotted keys the sweep sets, in the order the points name them."""
    keys: dict[str, None] = {}
    for point in data.points:
        for key, _ in point.overrides:
            keys.setdefault(key, None)
    return list(keys)


# --- coverage panels ----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Panel:
    """One coverage panel: a state of the first seed (the start, or a method's last state)."""

    title: str
    positions: np.ndarray
    paths: np.ndarray | None
    anchor: tuple[float, float]
    time: float
    color: str
    own: tuple[tuple[float, float], ...] = ()  # robots' own (r_i, θ_i), AOC methods only


def _panels(data: ScenarioResults, point: PointSpec, seed: int) -> list[_Panel]:
    """The initial state, then every method's last state, of ``seed`` at ``point``."""
    found = [(m, data.task(m, point.index, seed)) for m in data.run_methods(point.index)]
    tasks = [(m, t) for m, t in found if t is not None]
    start, s0 = tasks[0][1].robots(), tasks[0][1].series
    panels = [
        _Panel(
            f"Initial positions (seed {seed})",
            np.column_stack([start["x"][0], start["y"][0]]),
            None,
            (float(s0["anchor_x"][0]), float(s0["anchor_y"][0])),
            float(s0["time"][0]),
            "#9e9e9e",
        )
    ]
    for method, task in tasks:
        rb, s = task.robots(), task.series
        own = zip(rb["radius"][-1], rb["angle"][-1], strict=True) if method != "cvt" else ()
        panels.append(
            _Panel(
                f"{method_label(method)}: final, H = {s['cost'][-1]:.4g}",
                np.column_stack([rb["x"][-1], rb["y"][-1]]),
                np.stack([rb["x"], rb["y"]], axis=-1),
                (float(s["anchor_x"][-1]), float(s["anchor_y"][-1])),
                float(s["time"][-1]),
                method_color(method),
                tuple((float(r), float(a)) for r, a in own),
            )
        )
    return panels


def _coverage_panels(data: ScenarioResults, point: PointSpec) -> tuple[Figure, str, str] | None:
    """Initial positions and each method's final state (first seed) on common axes, φ shaded."""
    methods = data.run_methods(point.index)
    seed = data.first_seed(point.index, methods)
    if seed is None:
        return None
    panels = _panels(data, point, seed)
    density = build_density(point.scenario())
    r_truth, theta_truth = truth_boundary(point, seed)
    regions = [Square(p.anchor, r_truth, theta_truth) for p in panels]
    # Common axes: every panel frames the same box, so positions compare across methods. It
    # holds the robots' own boundaries too, up to twice the nominal one: a larger agreed radius
    # is why AOC's robots spread past Q.
    cap = 2.0 * r_truth
    # Own boundaries are drawn within [1e-9, 2] × r*: a radius the literal consensus drove to
    # 1e-200 (below what a Square takes) would be an invisible dot, a huge one off the axes.
    floor = 1e-9 * r_truth
    own = [
        Square(p.anchor, min(r, cap), a).vertices for p in panels for r, a in p.own if r >= floor
    ]
    box = np.vstack(
        [q.vertices for q in regions]
        + [p.positions for p in panels]
        + [p.paths.reshape(-1, 2) for p in panels if p.paths is not None]
        + own
    )
    lo, hi = box.min(axis=0), box.max(axis=0)
    pad = 0.06 * float(max(hi - lo))
    lo, hi = lo - pad, hi + pad
    grids = [density_grid(density.at(p.time), lo, hi) for p in panels]
    vmin = min(float(g.min()) for g, _ in grids)
    vmax = max(float(g.max()) for g, _ in grids)
    shaded = vmax > vmin
    fig = new_figure(4.4 * len(panels) + (1.0 if shaded else 0.0), 5.0)
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    image = None
    for ax, q, (grid, extent), panel in zip(axes, regions, grids, panels, strict=True):
        if shaded:
            image = draw_density(ax, grid, extent, vmin, vmax, alpha=0.7)
        if panel.paths is not None:
            for j in range(panel.paths.shape[1]):
                xy = panel.paths[:, j]
                ax.plot(xy[:, 0], xy[:, 1], color=panel.color, lw=0.6, alpha=0.6)
        draw_cells(ax, voronoi_cells(panel.positions, q), panel.color, alpha=0.1)
        # Each robot's own boundary about the true anchor: without consensus they differ, and
        # the cells each robot computes do not tile Q.
        for r_i, a_i in panel.own:
            if r_i >= floor:
                own_q = Square(panel.anchor, min(r_i, cap), a_i)
                draw_region(ax, own_q, color=panel.color, lw=0.7, ls="--")
        draw_region(ax, q, lw=1.5)
        draw_robots(ax, panel.positions, panel.color)
        ax.plot(*panel.anchor, marker="*", color="red", ms=12, ls="none", label="anchor")
        ax.set_title(panel.title)
        square_axes(ax, lo, hi)
    axes[0].legend(loc="upper right", fontsize=7)
    if image is not None:
        fig.colorbar(image, ax=list(axes), shrink=0.8, label=f"density φ ({phi_unit(point)})")
    label = f" ({point.label})" if len(data.points) > 1 else ""
    title = (
        f"{data.name}{label}: coverage, global frame\n(cells on the {truth_name(point)}; "
        "dashed: robots' own boundaries about the true anchor)"
    )
    caption = (
        f"{data.name}{label}: initial positions and each method's final positions, paths and "
        f"cells (seed {seed})" + (", density φ shaded" if shaded else "")
    )
    return fig, title, caption


# --- curves -------------------------------------------------------------------------------------

# (column, y label, title): the per-state columns the curves figure draws, one panel each.
_CURVES = (
    ("cost", "cost H(t) ({unit})", "Coverage cost H(t)"),
    ("regret", "regret r(t) = H(t) − H* ({unit})", "Regret r(t)"),
    ("cumulative_regret", "cumulative regret R(t) = Σ r ({unit})", "Cumulative regret R(t)"),
    ("mean_radius", "boundary radius, team mean (m)", "Boundary radius r(t), team mean"),
)


def _curves(data: ScenarioResults, out_dir: Path, formats: Sequence[str]) -> FigureFile:
    """H(t), r(t), R(t) and the team's mean radius per method and sweep point (light to dark),
    mean over trials; ± 1 std bands where the scenario has one point."""
    points = data.run_points()
    methods = data.run_methods()
    unit = cost_unit(data.config)
    fig = new_figure(12, 8.4)
    axes = fig.subplots(2, 2).ravel()
    many = len(points) * len(methods) > _LEGEND_LINES
    for ax, (column, ylabel, title) in zip(axes, _CURVES, strict=True):
        means: list[np.ndarray] = []
        for method in methods:
            for k, point in enumerate(points):
                tasks = data.tasks_for(method, point.index)
                time, values = stack_series(tasks, column)
                if not values.size:
                    continue
                where = f", {point.label}" if len(points) > 1 else ""
                name = f"{method_label(method)}{where} (n = {values.shape[0]})"
                if many:
                    name = method_label(method) if k == len(points) - 1 else "_"
                style = {"ls": METHOD_STYLE.get(method, "-."), "lw": 1.2}
                color = shade(method, k, len(points))
                if len(points) == 1:
                    band(ax, time, values, color, name, **style)
                else:
                    ax.plot(time, nan_mean_std(values)[0], color=color, label=name, **style)
                means.append(nan_mean_std(values)[0])
        if column == "mean_radius":
            radii = {float(p.get("workspace.radius", np.nan)) for p in points}
            if len(radii) == 1:
                ax.axhline(radii.pop(), color="black", lw=1, ls=":", label="r* (nominal)")
        elif column != "regret" and means:
            positive = np.concatenate(means)
            positive = positive[np.isfinite(positive) & (positive > 0)]
            # A team-size sweep changes H by orders of magnitude: linear would flatten most.
            if positive.size and positive.max() > 10 * positive.min():
                ax.set_yscale("log")
        ax.set_xlabel("time t (s)")
        ax.set_ylabel(ylabel.format(unit=unit))
        ax.set_title(f"{title}, mean over trials" + (" ± 1 std" if len(points) == 1 else ""))
        ax.grid(alpha=0.3, which="both")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6, ncol=2 if not many and len(points) * len(methods) > 6 else 1)
    order = " (light to dark: sweep points in order)" if len(points) > 1 else ""
    fig.suptitle(f"{data.name}: cost, regret and boundary radius per method{order}")
    caption = (
        f"{data.name}: H(t), r(t), R(t) and the mean boundary radius per method"
        + (" and sweep point" if len(points) > 1 else "")
        + ", mean over trials"
    )
    return save_figure(data, fig, out_dir, f"{data.name}_curves", caption, formats)


# --- final metrics against a swept key ----------------------------------------------------------

# (summary key, y label, title): the final metrics a sweep figure draws, one panel each.
_FINAL = (
    ("final_cost", "final cost H(T) ({unit})", "Final cost H(T)"),
    ("final_regret", "final regret r(T) = H(T) − H* ({unit})", "Final regret r(T)"),
    ("cumulative_regret", "cumulative regret R(T) ({unit})", "Cumulative regret R(T)"),
)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _shown(value: Any) -> str:
    return f"{value:g}" if _is_number(value) else json.dumps(value)


def _against(data: ScenarioResults, key: str, out_dir: Path, formats: Sequence[str]) -> FigureFile:
    """Final H, r(T) and R(T) against one swept key, mean ± 1 std over trials per method; with
    several swept keys, one line per value of the others. Numbers go on a numeric axis (log
    when they span a factor 8 or more), anything else on evenly spaced labelled positions."""
    points = data.run_points()
    values = {p.index: p.get(key) for p in points}
    numeric = all(_is_number(v) for v in values.values())
    labels = list(dict.fromkeys(_shown(v) for v in values.values()))
    if numeric:
        ordered = sorted({float(v) for v in values.values()})
        x_of = {i: float(v) for i, v in values.items()}
    else:
        ordered = [float(k) for k in range(len(labels))]
        x_of = {i: float(labels.index(_shown(v))) for i, v in values.items()}
    others = [k for k in swept_keys(data) if k != key]
    unit = cost_unit(data.config)
    fig = new_figure(5.6 * len(_FINAL), 4.6)
    axes = fig.subplots(1, len(_FINAL))
    for ax, (column, ylabel, title) in zip(axes, _FINAL, strict=True):
        for method in data.run_methods():
            groups: dict[str, list[PointSpec]] = {}
            for p in points:
                rest = ", ".join(f"{k} = {_shown(p.get(k))}" for k in others)
                groups.setdefault(rest, []).append(p)
            for g, (rest, members) in enumerate(groups.items()):
                xs, means, stds = [], [], []
                for p in sorted(members, key=lambda p: x_of[p.index]):
                    v = np.array([t.value(column) for t in data.tasks_for(method, p.index)])
                    v = v[np.isfinite(v)]
                    if v.size:
                        m, s = nan_mean_std(v)
                        xs.append(x_of[p.index])
                        means.append(float(m))
                        stds.append(float(s))
                if xs:
                    ax.errorbar(
                        xs,
                        means,
                        yerr=stds,
                        color=shade(method, g, len(groups)),
                        marker="o",
                        capsize=3,
                        ls=METHOD_STYLE.get(method, "-."),
                        label=method_label(method) + (f", {rest}" if rest else ""),
                    )
        if numeric and ordered[0] > 0 and ordered[-1] / ordered[0] >= 8:
            ax.set_xscale("log")
        if not numeric:
            ax.set_xticks(ordered, labels, rotation=20 if len(labels) > 3 else 0)
        elif all(isinstance(v, int) for v in values.values()) and len(ordered) <= _LEGEND_LINES:
            # Counts (robots, steps, rounds): ticks at the swept values, not at 5.25.
            ax.set_xticks(ordered, [f"{v:g}" for v in ordered])
        ax.set_xlabel(key)
        ax.set_ylabel(ylabel.format(unit=unit))
        ax.set_title(f"{title} against {key}")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6)
    fig.suptitle(f"{data.name}: final metrics against {key} (mean ± 1 std over trials)")
    caption = f"{data.name}: final H, r(T) and R(T) against {key}, mean ± 1 std over trials"
    stem = f"{data.name}_vs_{re.sub(r'[^A-Za-z0-9_-]+', '_', key)}"
    return save_figure(data, fig, out_dir, stem, caption, formats)

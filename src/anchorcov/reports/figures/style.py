"""How every figure looks and is written: method colours and labels, canvas, drawing helpers.

Colours are fixed per method across every figure so panels can be compared; a sweep's points
are shades of their method's colour (:func:`shade`). :func:`new_figure` makes an Agg canvas (no
screen, no pyplot state) and :func:`save_figure` writes it in each format as the
:class:`FigureFile` the report links.
"""

from __future__ import annotations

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

from ..._method_styles import METHOD_COLORS, METHOD_LABELS, method_color, method_label
from ...experiments.reading import PAPER_ORDER, PointSpec, ScenarioResults
from ...geometry import ConvexPolygon
from ...geometry.polygon import FloatArray
from .stats import nan_mean_std

__all__ = [
    "METHOD_COLORS",
    "METHOD_LABELS",
    "METHOD_ORDER",
    "FigureFile",
    "cost_unit",
    "draw_cells",
    "draw_region",
    "draw_robots",
    "method_color",
    "method_label",
    "new_figure",
    "plot_per_point",
    "point_stem",
    "save_figure",
    "square_axes",
]

# The paper's panel order (Figs. 3, 4): the GPS baseline, then AOC without and
# with consensus. Colours are fixed per method across every figure so panels can be compared.
METHOD_ORDER = PAPER_ORDER


METHOD_STYLE = {"aoc": "-", "cvt": "--", "aoc-nc": ":", "aoc-kf": "-."}


@dataclass(frozen=True)
class FigureFile:
    """A written figure: its scenario, a short name, what it shows, its file(s) and the titles
    of its panels (the axes of the drawn figure that carry a title, in drawing order)."""

    scenario: str
    name: str
    caption: str
    paths: tuple[Path, ...]
    panels: tuple[str, ...] = ()


_SLOW_LEGEND = 'Creating legend with loc="best" can be slow'


def new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(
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
        with warnings.catch_warnings():
            # matplotlib says so when its search for the best legend place took over a second
            # of wall time: on a busy machine a figure of a few hundred points, so a warning
            # line (and a test's clean stderr) would depend on the load, not on the figure.
            warnings.filterwarnings("ignore", message=_SLOW_LEGEND, category=UserWarning)
            fig.savefig(path, format=fmt, dpi=110)
        paths.append(path)
    panels = tuple(title for ax in fig.axes if (title := ax.get_title()))
    return FigureFile(data.name, stem, caption, tuple(paths), panels)


def shade(method: str, i: int, k: int) -> tuple[float, float, float]:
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


def phi_unit(point: PointSpec) -> str:
    kind = point.get("density.kind", "uniform")
    return "1/m²" if kind in ("gaussian_mixture", "moving_gaussian") else "a.u."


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


def draw_density(
    ax: Axes, grid: FloatArray, extent: Any, vmin: float, vmax: float, alpha: float
) -> Any:
    """The density φ shaded under a panel (row 0 at the bottom, ``extent`` its box), on one
    colour scale ``[vmin, vmax]``; returns the image, for a colour bar."""
    return ax.imshow(
        grid,
        origin="lower",
        extent=extent,
        cmap="Reds",
        vmin=vmin,
        vmax=vmax,
        alpha=alpha,
        interpolation="bilinear",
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


def not_run(ax: Axes, what: str) -> None:
    ax.text(0.5, 0.5, f"{what}\nnot run", ha="center", va="center", transform=ax.transAxes)
    ax.set_xticks([])
    ax.set_yticks([])


def band(ax: Axes, x: FloatArray, values: FloatArray, color: Any, label: str, **kw: Any) -> None:
    """Mean line with a ± one standard deviation band over trials."""
    mean, std = nan_mean_std(values)
    ax.plot(x, mean, color=color, label=label, **kw)
    if values.shape[0] > 1:
        ax.fill_between(x, mean - std, mean + std, color=color, alpha=0.2, linewidth=0)


def point_stem(data: ScenarioResults, point: PointSpec, figure: str) -> str:
    """The file stem of a per-point figure: ``<scenario>_<figure>``, with ``_p<index>`` after
    the scenario name when the scenario has several sweep points."""
    suffix = "" if len(data.points) == 1 else f"_p{point.index}"
    return f"{data.name}{suffix}_{figure}"


def plot_per_point(
    data: ScenarioResults,
    out_dir: Path,
    formats: Sequence[str],
    figure: str,
    draw: Callable[[ScenarioResults, PointSpec], tuple[Figure, str, str] | None],
    points: Sequence[PointSpec] | None = None,
) -> list[FigureFile]:
    """One figure per sweep point with a finished task (or per point of ``points``):
    ``draw(data, point)`` gives the figure, its title and its caption (None skips the point);
    each is written as ``point_stem(data, point, figure)``."""
    files = []
    for point in data.run_points() if points is None else points:
        drawn = draw(data, point)
        if drawn is None:
            continue
        fig, title, caption = drawn
        fig.suptitle(title)
        stem = point_stem(data, point, figure)
        files.append(save_figure(data, fig, out_dir, stem, caption, formats))
    return files

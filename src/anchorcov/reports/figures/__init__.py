"""Figures from a results directory (read by :mod:`anchorcov.experiments.reading`).

The paper's scenarios (the shipped names, :data:`PAPER_FIGURES`) keep the paper's figures
(section "Experiments and Results"), one family per module:

- :mod:`.coverage`: ``small``, ``large`` (Figs. 3, 4);
- :mod:`.frames`: ``orientation`` (Fig. 5), ``dynamic-density``, ``dynamic-anchor``
  (Figs. 6, 7), drawn from a re-simulation (:mod:`.replay`);
- :mod:`.sweeps`: ``scalability`` (Fig. 8), ``noise`` (Fig. 9).

Beyond the paper, :mod:`.beyond` (:data:`BEYOND_FIGURES`) draws the filtered anchor estimate
(``aoc-kf``) on ``noise`` and ``dynamic-anchor`` beside the paper's figures, which keep the
paper's methods, and the shipped ``drift`` sweep.

Any other scenario, a file of your own whatever its name, gets the figures its results have
content for (:mod:`.content`): coverage panels, the H(t)/r(t)/R(t) curves, frames at
``[plot] frames``, own-frame views of ``[plot] own_frame_robots`` and, for a sweep, the final
metrics against each swept key. A file that reuses a shipped name is drawn as that experiment.

:mod:`.style` holds the colours, canvas and drawing helpers every family shares, :mod:`.stats`
the trial statistics the report uses too. Costs are the paper's H (eq. (2),
with the ½, paper-notes §6) on true positions, the true density and the nominal workspace;
r(t) = H(t) − H* and R(T) = Σ r(t) (eq. (17)). Figures are drawn on matplotlib's Agg
canvas (no screen, no pyplot state).
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

from ...experiments.config import ConfigError
from ...experiments.reading import Results, ScenarioResults, load_results
from ...sim.engine import SimulationError
from .beyond import FILTER_TAG, plot_drift, plot_filter_noise, plot_filter_tracking
from .content import plot_scenario
from .coverage import plot_coverage
from .frames import plot_frames, plot_orientation
from .replay import OwnView, Snapshot, density_grid, record_run
from .stats import (
    GrowthFit,
    fit_growth_exponent,
    growth_method,
    nan_mean_std,
    noise_growth,
)
from .style import (
    METHOD_COLORS,
    METHOD_LABELS,
    METHOD_ORDER,
    FigureFile,
    method_color,
    method_label,
    new_figure,
    square_axes,
)
from .sweeps import plot_noise, plot_scalability

__all__ = [
    "BEYOND_FIGURES",
    "FILTER_TAG",
    "METHOD_COLORS",
    "METHOD_LABELS",
    "METHOD_ORDER",
    "PAPER_FIGURES",
    "FigureFile",
    "GrowthFit",
    "OwnView",
    "Snapshot",
    "density_grid",
    "draw_figures",
    "fit_growth_exponent",
    "growth_method",
    "method_color",
    "method_label",
    "nan_mean_std",
    "new_figure",
    "noise_growth",
    "plot_coverage",
    "plot_frames",
    "plot_noise",
    "plot_orientation",
    "plot_results",
    "plot_scalability",
    "plot_scenario",
    "record_run",
    "square_axes",
]

log = logging.getLogger(__name__)


Drawer = Callable[[ScenarioResults, Path, Sequence[str]], list[FigureFile]]

# The paper's experiments by their shipped names; any other scenario's figures follow from what
# its results hold (:func:`plot_scenario`).
PAPER_FIGURES: dict[str, Drawer] = {
    "small": plot_coverage,
    "large": plot_coverage,
    "orientation": plot_orientation,
    "scalability": plot_scalability,
    "noise": plot_noise,
    "dynamic-density": plot_frames,
    "dynamic-anchor": plot_frames,
}
# Beyond the paper: the filtered anchor's figures, drawn after a paper experiment's own (each
# draws nothing when aoc-kf did not run), and the figures of the shipped drift sweep.
BEYOND_FIGURES: dict[str, Drawer] = {
    "noise": plot_filter_noise,
    "dynamic-anchor": plot_filter_tracking,
    "drift": plot_drift,
}


def draw_figures(
    results_dir: Path | str,
    formats: Sequence[str] = ("png",),
    results: Results | None = None,
    scenarios: Sequence[str] | None = None,
) -> list[FigureFile]:
    """Draw every figure the directory has data for into ``results_dir/figures``.

    ``scenarios``: only these (names in the directory; default every one). A scenario that is
    absent or has no finished task is skipped. ``formats`` are matplotlib file formats: ``png``
    (default), ``svg``, ``pdf``.
    """
    formats = [f.lower().lstrip(".") for f in formats]
    bad = [f for f in formats if f not in ("png", "svg", "pdf")]
    if bad or not formats:
        raise ValueError(f"plot_results: formats {bad or formats!r}; allowed: png, svg, pdf")
    results = results if results is not None else load_results(results_dir)
    out_dir = Path(results_dir) / "figures"
    files: list[FigureFile] = []
    for name, data in results.scenarios.items():
        if scenarios is not None and name not in scenarios:
            continue
        if not data.tasks:
            log.info("%s: no finished tasks; no figure", name)
            continue
        drawers = [d for d in (PAPER_FIGURES.get(name), BEYOND_FIGURES.get(name)) if d]
        try:
            for drawer in drawers or [plot_scenario]:
                files.extend(drawer(data, out_dir, formats))
        except (ConfigError, SimulationError) as exc:
            # A manifest written by another package version may hold a scenario this one can
            # no longer validate or re-run; the other figures and the report still stand.
            warnings.warn(f"{name}: figures not drawn: {exc}", stacklevel=2)
    return files


def plot_results(
    results_dir: Path | str,
    formats: Sequence[str] = ("png",),
    scenarios: Sequence[str] | None = None,
) -> list[Path]:
    """Draw the figures of a results directory (of ``scenarios`` only, when given) into
    ``results_dir/figures/``; return every file written (one per figure and format)."""
    return [p for f in draw_figures(results_dir, formats, scenarios=scenarios) for p in f.paths]

"""anchorcov: anchor-oriented multi-robot coverage without a global frame.

Implements Munir, Latif & Parasuraman, *Anchor-Oriented Localized Voronoi Partitioning for
GPS-denied Multi-Robot Coverage*: robots agree on a square workspace around a commonly observed
anchor by consensus, partition it with Voronoi cells computed in their own frames, and move to
their cells' centroids (Lloyd's algorithm).

What a script needs is here: ``load_scenario`` (a shipped name or your own ``.toml`` file) and
``Scenario``, ``simulate`` and its ``RunResult``, and the geometry (``Square``,
``ConvexPolygon``, the densities, ``voronoi_cells``, ``cell_moments``, ``lloyd``)::

    import anchorcov
    result = anchorcov.simulate(anchorcov.load_scenario("my-team.toml"), "aoc", seed=0)

Each name is imported on first use, so ``import anchorcov`` (and the command line) stays free of
numba until something needs a compiled kernel (see ``_jitcache.prepare``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from . import _lazy

__version__ = "0.1.0"

# Where each public name lives: its module, relative to this package.
_HOMES = {
    "ConfigError": ".experiments.config",
    "Scenario": ".experiments.config",
    "list_scenarios": ".experiments.config",
    "load_scenario": ".experiments.config",
    "METHODS": ".experiments.runner",
    "simulate": ".experiments.runner",
    "RunResult": ".sim.engine",
    "SimulationError": ".sim.engine",
    **{
        name: ".geometry"
        for name in (
            "SE2",
            "CellMoments",
            "ConvexPolygon",
            "Density",
            "GaussianMixture",
            "GridDensity",
            "LloydResult",
            "MovingGaussian",
            "Square",
            "Uniform",
            "cell_moments",
            "lloyd",
            "partition_cost",
            "voronoi_cell",
            "voronoi_cells",
            "wrap_angle",
        )
    },
}

__all__ = [
    "METHODS",
    "SE2",
    "CellMoments",
    "ConfigError",
    "ConvexPolygon",
    "Density",
    "GaussianMixture",
    "GridDensity",
    "LloydResult",
    "MovingGaussian",
    "RunResult",
    "Scenario",
    "SimulationError",
    "Square",
    "Uniform",
    "__version__",
    "cell_moments",
    "list_scenarios",
    "lloyd",
    "load_scenario",
    "partition_cost",
    "simulate",
    "voronoi_cell",
    "voronoi_cells",
    "wrap_angle",
]

if TYPE_CHECKING:
    from .experiments.config import ConfigError, Scenario, list_scenarios, load_scenario
    from .experiments.runner import METHODS, simulate
    from .geometry import (
        SE2,
        CellMoments,
        ConvexPolygon,
        Density,
        GaussianMixture,
        GridDensity,
        LloydResult,
        MovingGaussian,
        Square,
        Uniform,
        cell_moments,
        lloyd,
        partition_cost,
        voronoi_cell,
        voronoi_cells,
        wrap_angle,
    )
    from .sim.engine import RunResult, SimulationError


__getattr__, __dir__ = _lazy.exports(__name__, _HOMES, globals())

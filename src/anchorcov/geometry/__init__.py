"""Pure planar geometry on arrays: SE(2), convex regions, exact bounded Voronoi cells,
densities and their exact cell moments, and Lloyd's algorithm. No robots, no time, no I/O."""

from .. import _jitcache

# Before any compiled kernel is defined: the cache is keyed by the sources, and numba's
# threading layer must run before a cached kernel does (see _jitcache).
_jitcache.prepare()


from .density import Density, GaussianMixture, GridDensity, MovingGaussian, Uniform
from .lloyd import LloydResult, lloyd, partition_cost
from .moments import CellMoments, cell_moments, cell_moments_packed
from .path import polyline_position
from .polygon import (
    clip_halfplane,
    pack,
    polygon_area,
    polygon_centroid,
    polygon_moments,
    unpack,
)
from .regions import ConvexPolygon, Square
from .se2 import SE2, angle_difference, rotation, wrap_angle
from .voronoi import voronoi_cell, voronoi_cells, voronoi_cells_packed

__all__ = [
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
    "angle_difference",
    "cell_moments",
    "cell_moments_packed",
    "clip_halfplane",
    "lloyd",
    "pack",
    "partition_cost",
    "polygon_area",
    "polygon_centroid",
    "polygon_moments",
    "polyline_position",
    "rotation",
    "unpack",
    "voronoi_cell",
    "voronoi_cells",
    "voronoi_cells_packed",
    "wrap_angle",
]

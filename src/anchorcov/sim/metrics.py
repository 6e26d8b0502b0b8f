"""Metrics from truth, in the world frame (paper-notes §6–7).

``H(t)``: the locational cost (eq. (2), with the ½) of the true positions,
true density and nominal workspace. ``H*``: the best cost over global-CVT runs to convergence
from the trial's start and from ``K`` random restarts. ``r(t) = H(t) − H*`` (eq. (17))
and ``R(T) = Σ_t r(t)``.

Safety, from the same truth: every robot is a disc of radius ``ρ`` (the scenario's
``safety.radius``, by default :data:`ROBOT_RADIUS`), so two robots *touch* when their centres
are closer than ``2ρ``. :func:`separation` gives a state's smallest pairwise distance and the
pairs in contact; :class:`ContactLog` counts *collisions*, contact episodes: a pair that comes
into contact counts once, however many states it stays in contact, and again only after it has
separated (a pair already in contact at ``t = 0`` counts once).
"""

from __future__ import annotations

import math

import numpy as np

from ..geometry import ConvexPolygon, Density, cell_moments_packed, lloyd, voronoi_cells_packed
from ..geometry._checks import density_argument
from ..geometry._parallel import spans_for
from ..geometry.polygon import FloatArray, IntArray

__all__ = ["ROBOT_RADIUS", "ContactLog", "coverage_state", "optimal_cost", "separation"]

#: The robots' default body radius (m), the default of the scenario's ``safety.radius`` (a test
#: keeps the two equal): about half a Robotarium GRITSbot's width, the robots the paper's
#: parameters are taken from.
ROBOT_RADIUS = 0.05


def _check_region_density(region: object, density: object, name: str) -> None:
    if not isinstance(region, ConvexPolygon):
        raise TypeError(
            f"{name}.region: must be a ConvexPolygon (or Square); got {type(region).__name__}"
        )
    density_argument(density, f"{name}.density")


def coverage_state(
    positions: FloatArray, region: ConvexPolygon, density: Density
) -> tuple[float, FloatArray]:
    """``H(p)`` and every robot's distance to its true Voronoi centroid. ``TypeError`` unless
    ``region`` is a :class:`ConvexPolygon` and ``density`` a :class:`Density`."""
    _check_region_density(region, density, "coverage_state")
    p = np.ascontiguousarray(positions, dtype=np.float64)
    n = p.shape[0]
    flat, offsets = voronoi_cells_packed(
        p, region.kernel_vertices, np.arange(n, dtype=np.int64), spans_for(n)
    )
    m = cell_moments_packed(flat, offsets, density, p)
    return m.total_cost, np.hypot(*(m.centroid - p).T)


def optimal_cost(
    start: FloatArray,
    region: ConvexPolygon,
    density: Density,
    restarts: int,
    rng: np.random.Generator,
    rel_tol: float = 1e-7,
    max_iter: int = 5000,
) -> tuple[float, FloatArray, bool]:
    """``H*``, its configuration, and whether every Lloyd run reached its tolerance: the best
    Lloyd fixed point from ``start`` and from ``restarts`` uniform random starts in ``region``.

    Lloyd stops when no generator moves more than ``rel_tol`` times the region's size; the cost
    error is second order in that step (H is stationary at a fixed point), ~1e-14 relative.
    """
    _check_region_density(region, density, "optimal_cost")
    size = float(np.sqrt(region.area))
    tol = rel_tol * size
    best = lloyd(start, region, density, tol=tol, max_iter=max_iter, record_costs=False)
    best_cost, best_p, converged = float(best.costs[-1]), best.positions, best.converged
    for _ in range(restarts):
        trial = lloyd(
            region.sample(rng, start.shape[0]),
            region,
            density,
            tol=tol,
            max_iter=max_iter,
            record_costs=False,
        )
        converged &= trial.converged
        if trial.costs[-1] < best_cost:
            best_cost, best_p = float(trial.costs[-1]), trial.positions
    return best_cost, best_p, converged


#: Robots from which :func:`separation` searches a k-d tree rather than measuring all
#: ``N(N − 1)/2`` pairs (below it, the pairs take microseconds).
_TREE_FROM = 64


def separation(positions: FloatArray, radius: float) -> tuple[float, IntArray]:
    """``min_{i<j} ‖p_i − p_j‖`` (``inf`` for fewer than two robots) and the pairs in contact,
    ``‖p_i − p_j‖ < 2·radius``, as a ``(K, 2)`` array of ``(i, j)``, ``i < j``, sorted.

    A team below :data:`_TREE_FROM` robots has every pair measured; a larger one a k-d tree,
    O(N log N) for a spread-out team (N = 1000 robots: about a millisecond): the smallest
    distance is the smallest nearest-neighbour distance, and the pairs are looked for only when
    it is below ``2·radius``. Distances are ``hypot`` of the coordinate differences, the same
    formula for the minimum and the contact test, so a state has a pair in contact exactly when
    its minimum is below ``2·radius``.
    """
    p = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 2)
    none = np.zeros((0, 2), dtype=np.int64)
    n = p.shape[0]
    if n < 2:
        return math.inf, none
    reach = 2.0 * float(radius)
    if n < _TREE_FROM:
        i, j = np.triu_indices(n, k=1)  # (i, j), i < j, in the order the result is sorted by
        gap = p[i] - p[j]
        d = np.hypot(gap[:, 0], gap[:, 1])
        closest = float(d.min())
        if not closest < reach:
            return closest, none
        inside = d < reach
        return closest, np.column_stack([i[inside], j[inside]]).astype(np.int64)
    # Imported here, not with the module: SciPy's spatial package is a fifth of a second to
    # import, which a small team's run does not pay.
    from scipy.spatial import cKDTree

    tree = cKDTree(p)
    _, nearest = tree.query(p, k=2)
    # Column 0 is each robot itself (or a robot on the same spot, at distance 0 either way).
    gap = p - p[nearest[:, 1]]
    closest = float(np.hypot(gap[:, 0], gap[:, 1]).min())
    if not closest < reach:
        return closest, none
    # The tree's own distance may round differently from hypot: look a little further, then
    # keep the pairs hypot puts strictly inside.
    pairs = tree.query_pairs(reach * (1.0 + 1e-9), output_type="ndarray").astype(np.int64)
    gap = p[pairs[:, 0]] - p[pairs[:, 1]]
    pairs = pairs[np.hypot(gap[:, 0], gap[:, 1]) < reach]
    pairs.sort(axis=1)
    return closest, pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


class ContactLog:
    """The safety record of a run, state by state: each state's smallest pairwise distance,
    its number of pairs in contact, and the collisions (contact episodes) so far.

    ``record(positions)`` takes one state's true positions (``t = 0, 1, …`` in order). A pair
    in contact at a state where it was not at the state before starts an episode (at
    ``t = 0``: every pair in contact). States are samples: with ``max_speed·dt`` above ``2ρ`` a
    pair could pass through each other between two states unseen.
    """

    def __init__(self, radius: float) -> None:
        self.radius = float(radius)
        self.min_distance: list[float] = []
        self.contacts: list[int] = []
        self.collisions = 0
        self._touching = np.zeros(0, dtype=np.int64)

    def record(self, positions: FloatArray) -> None:
        """Record one state."""
        closest, pairs = separation(positions, self.radius)
        n = np.asarray(positions).reshape(-1, 2).shape[0]
        # Each pair (i, j) as one integer i·N + j: episodes start where a key was not there before.
        keys = pairs[:, 0] * n + pairs[:, 1]
        self.collisions += int(np.setdiff1d(keys, self._touching, assume_unique=True).shape[0])
        self._touching = keys
        self.min_distance.append(closest)
        self.contacts.append(int(keys.shape[0]))

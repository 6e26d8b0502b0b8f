"""Importance densities φ(q) over the workspace and their exact cell moments.

Every density answers one question, :meth:`Density.moments_packed`: for packed convex cells and
reference points ``p_c``, the mass ``M = ∫φ``, first moment ``∫(q − p)φ`` and locational cost
``∫½‖q − p‖²φ`` (eqs. (4) and (2)). Every density can be
expressed in another frame with :meth:`Density.transformed` (a robot sees the density in its
own frame), and time-varying densities give their state at time ``t`` with :meth:`Density.at`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from ._checks import real_array, real_scalar
from .gaussian import mixture_moments_table, prepare_mixture
from .path import polyline_position
from .polygon import FloatArray, IntArray, _moments_about, clip_into, uniform_moments_packed
from .se2 import SE2

__all__ = ["Density", "GaussianMixture", "GridDensity", "MovingGaussian", "Uniform"]

Moments = tuple[FloatArray, FloatArray, FloatArray]


class Density(ABC):
    """A non-negative importance density φ on the plane."""

    @abstractmethod
    def moments_packed(
        self, flat: FloatArray, offsets: IntArray, about: FloatArray, need_cost: bool = True
    ) -> Moments:
        """``(mass (N,), first (N, 2), cost (N,))`` of packed cells about ``about (N, 2)``.

        ``need_cost=False`` is a hint that only mass and first moment (the centroid) will be
        used: a density may then skip the cost and return anything in its place (Gaussian
        mixtures return NaN; uniform and raster densities ignore the hint).
        """

    @abstractmethod
    def transformed(self, transform: SE2) -> Density:
        """This density expressed in the frame that ``transform`` maps the current frame into."""

    @abstractmethod
    def value(self, points: ArrayLike) -> FloatArray:
        """φ at points ``(..., 2)`` (for plots and independent checks)."""

    def at(self, t: float) -> Density:
        """The density at time ``t``; static densities return themselves."""
        return self

    @property
    def is_static(self) -> bool:
        return True


@dataclass(frozen=True)
class Uniform(Density):
    """φ ≡ ``level`` (the paper's experiments use φ = 1). ``level`` is a finite real > 0; the
    moments are ``level`` times the polygon's, and :func:`~.moments.cell_moments` refuses them
    where that product overflows."""

    level: float = 1.0

    def __post_init__(self) -> None:
        level = real_scalar(self.level, "Uniform.level")
        if not level > 0:
            raise ValueError(f"Uniform.level: must be finite and > 0; got {self.level!r}")
        object.__setattr__(self, "level", level)

    def moments_packed(
        self, flat: FloatArray, offsets: IntArray, about: FloatArray, need_cost: bool = True
    ) -> Moments:
        mass, first, cost = uniform_moments_packed(flat, offsets, about)
        if self.level != 1.0:
            mass, first, cost = mass * self.level, first * self.level, cost * self.level
        return mass, first, cost

    def transformed(self, transform: SE2) -> Uniform:
        return self

    def value(self, points: ArrayLike) -> FloatArray:
        return np.full(np.asarray(points).shape[:-1], self.level)


#: A mixture's total weight is at most this: the mass of a cell is at most the total weight, and
#: its first moment and cost the mass times the cell's distances, which must stay finite.
MAX_TOTAL_WEIGHT = 1e300


def _check_mixture(means: ArrayLike, covs: ArrayLike, weights: ArrayLike) -> tuple[FloatArray, ...]:
    mu = real_array(means, "GaussianMixture.means")
    sigma = real_array(covs, "GaussianMixture.covs")
    w = real_array(weights, "GaussianMixture.weights")
    if mu.size % 2:
        raise ValueError(f"GaussianMixture.means: must have shape (K, 2); got {mu.shape}")
    mu = mu.reshape(-1, 2)
    w = w.reshape(-1)
    k = mu.shape[0]
    if k == 0:
        raise ValueError("GaussianMixture.means: needs at least one component")
    if sigma.shape != (k, 2, 2):
        raise ValueError(f"GaussianMixture.covs: expected shape ({k}, 2, 2); got {sigma.shape}")
    if w.shape != (k,):
        raise ValueError(f"GaussianMixture.weights: expected {k} weights; got {w.shape[0]}")
    with np.errstate(over="ignore"):  # an overflowing sum is refused just below
        total = float(w.sum())
    if np.any(w < 0) or not total > 0:
        raise ValueError("GaussianMixture.weights: must be ≥ 0 with a positive sum")
    if not total <= MAX_TOTAL_WEIGHT:
        raise ValueError(
            f"GaussianMixture.weights: their sum must be at most {MAX_TOTAL_WEIGHT:g} (a cell's "
            f"mass, first moment and cost would overflow float64); got {total:.3g}"
        )
    for c in range(k):
        s = sigma[c]
        if abs(s[0, 1] - s[1, 0]) > 1e-12 * max(abs(s[0, 0]), abs(s[1, 1])):
            raise ValueError(f"GaussianMixture.covs[{c}]: must be symmetric; got {s.tolist()}")
        if not (s[0, 0] > 0 and s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0] > 0):
            raise ValueError(
                f"GaussianMixture.covs[{c}]: must be positive definite; got {s.tolist()}"
            )
    sigma = 0.5 * (sigma + np.transpose(sigma, (0, 2, 1)))
    return mu, sigma, w


@dataclass(frozen=True, eq=False)
class GaussianMixture(Density):
    """φ(q) = Σ_k w_k 𝒩(q; μ_k, Σ_k) with normalised normal pdfs and full covariances.

    Moments are exact (no rasterising): see :mod:`anchorcov.geometry.gaussian`.
    """

    means: FloatArray
    covs: FloatArray
    weights: FloatArray
    # The prepared table of :func:`~anchorcov.geometry.gaussian.prepare_mixture` (whitening
    # factors in double-double), made once here so that moment calls skip the factorisation.
    _table: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        mu, sigma, w = _check_mixture(self.means, self.covs, self.weights)
        for name, arr in (("means", mu), ("covs", sigma), ("weights", w)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        table = prepare_mixture(mu, sigma, w)
        object.__setattr__(self, "_table", table)

    @property
    def table(self) -> FloatArray:
        """The prepared moment table (:func:`~anchorcov.geometry.gaussian.prepare_mixture`), for
        compiled callers of :func:`~anchorcov.geometry.gaussian.mixture_moments_into`."""
        return self._table

    def moments_packed(
        self, flat: FloatArray, offsets: IntArray, about: FloatArray, need_cost: bool = True
    ) -> Moments:
        mass, first, cost, _ = mixture_moments_table(
            flat, offsets, about, self._table, need_cost=need_cost
        )
        return mass, first, cost

    def shifted(self, offset: ArrayLike) -> GaussianMixture:
        """This mixture with every mean moved by ``offset (2,)`` (same covariances, weights).

        Only the means change, so the prepared table is copied with its mean columns moved
        (bit-identical to preparing it afresh: the whitening factors depend on Σ alone) instead
        of being refactorised and the inputs revalidated.
        """
        d = real_array(offset, "GaussianMixture.shifted.offset")
        if d.shape != (2,):
            raise ValueError(f"GaussianMixture.shifted.offset: must be (2,); got {d.shape}")
        mu = self.means + d
        mu.setflags(write=False)
        out = object.__new__(GaussianMixture)
        table = self._table.copy()
        table[:, 0:2] = mu
        object.__setattr__(out, "means", mu)
        object.__setattr__(out, "covs", self.covs)
        object.__setattr__(out, "weights", self.weights)
        object.__setattr__(out, "_table", table)
        return out

    def transformed(self, transform: SE2) -> GaussianMixture:
        r = transform.rotation
        return GaussianMixture(transform.apply(self.means), r @ self.covs @ r.T, self.weights)

    def value(self, points: ArrayLike) -> FloatArray:
        q = np.asarray(points, dtype=np.float64)
        total = np.zeros(q.shape[:-1])
        for mu, sigma, w in zip(self.means, self.covs, self.weights, strict=True):
            inv = np.linalg.inv(sigma)
            d = q - mu
            quad = np.einsum("...i,ij,...j->...", d, inv, d)
            total += w * np.exp(-0.5 * quad) / (2 * math.pi * math.sqrt(np.linalg.det(sigma)))
        return total


@dataclass(frozen=True, eq=False)
class MovingGaussian(Density):
    """A Gaussian mixture moving rigidly: at constant ``velocity`` (m/s), or with its first mean
    travelling through ``path`` waypoints at ``speed`` (then stopping).

    ``at(t)`` is the mixture at time ``t``: the paper's dynamic-density experiment (a source that
    crosses the workspace). The object itself answers moments as the mixture at ``t = 0``.
    """

    base: GaussianMixture
    velocity: FloatArray = field(default_factory=lambda: np.zeros(2))
    path: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    speed: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.base, GaussianMixture):
            raise TypeError(
                f"MovingGaussian.base: must be a GaussianMixture; got {type(self.base).__name__}"
            )
        v = real_array(self.velocity, "MovingGaussian.velocity")
        path = real_array(self.path, "MovingGaussian.path")
        if v.shape != (2,):
            raise ValueError(f"MovingGaussian.velocity: must have shape (2,); got {v.shape}")
        if path.size % 2:
            raise ValueError(f"MovingGaussian.path: must have shape (P, 2); got {path.shape}")
        path = path.reshape(-1, 2)
        speed = real_scalar(self.speed, "MovingGaussian.speed")
        if not speed >= 0:
            raise ValueError(f"MovingGaussian.speed: must be finite and ≥ 0; got {self.speed!r}")
        object.__setattr__(self, "speed", speed)
        for arr in (v, path):
            arr.setflags(write=False)
        object.__setattr__(self, "velocity", v)
        object.__setattr__(self, "path", path)

    def offset(self, t: float) -> FloatArray:
        """How far the mixture has moved from its ``t = 0`` position."""
        if self.path.shape[0]:
            start = self.base.means[0]
            return polyline_position(start, self.path, self.speed, t) - start
        return self.velocity * t

    def at(self, t: float) -> GaussianMixture:
        # Only the means move: reuse the base mixture's validated, factorised table.
        return self.base.shifted(self.offset(t))

    @property
    def is_static(self) -> bool:
        return not (np.any(self.velocity) or (self.path.shape[0] and self.speed > 0))

    def moments_packed(
        self, flat: FloatArray, offsets: IntArray, about: FloatArray, need_cost: bool = True
    ) -> Moments:
        return self.base.moments_packed(flat, offsets, about, need_cost)

    def transformed(self, transform: SE2) -> MovingGaussian:
        path = transform.apply(self.path) if self.path.shape[0] else self.path
        return MovingGaussian(
            self.base.transformed(transform),
            transform.apply_vector(self.velocity),
            path,
            self.speed,
        )

    def value(self, points: ArrayLike) -> FloatArray:
        return self.base.value(points)


@njit(cache=True)
def _grid_moments_packed(
    flat: FloatArray,
    offsets: IntArray,
    about: FloatArray,
    values: FloatArray,
    x0: float,
    y0: float,
    dx: float,
    dy: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Exact moments of a piecewise-constant raster: clip each cell to every raster pixel it
    overlaps (column strips, then rows) and sum the pixel value times the uniform moments."""
    n = offsets.shape[0] - 1
    ny, nx = values.shape
    mass = np.zeros(n)
    first = np.zeros((n, 2))
    cost = np.zeros(n)
    for c in range(n):
        poly = flat[offsets[c] : offsets[c + 1]]
        k = poly.shape[0]
        if k < 3:
            continue
        cap = k + 5
        strip_a = np.empty((cap, 2))
        strip_b = np.empty((cap, 2))
        piece_a = np.empty((cap, 2))
        piece_b = np.empty((cap, 2))
        c_lo = max(int(math.floor((poly[:, 0].min() - x0) / dx)), 0)
        c_hi = min(int(math.floor((poly[:, 0].max() - x0) / dx)), nx - 1)
        r_lo = max(int(math.floor((poly[:, 1].min() - y0) / dy)), 0)
        r_hi = min(int(math.floor((poly[:, 1].max() - y0) / dy)), ny - 1)
        px = about[c, 0]
        py = about[c, 1]
        for col in range(c_lo, c_hi + 1):
            m = clip_into(poly, k, -1.0, 0.0, -(x0 + col * dx), strip_a)
            m = clip_into(strip_a, m, 1.0, 0.0, x0 + (col + 1) * dx, strip_b)
            if m < 3:
                continue
            for row in range(r_lo, r_hi + 1):
                val = values[row, col]
                if val == 0.0:
                    continue
                q = clip_into(strip_b, m, 0.0, -1.0, -(y0 + row * dy), piece_a)
                q = clip_into(piece_a, q, 0.0, 1.0, y0 + (row + 1) * dy, piece_b)
                if q < 3:
                    continue
                a, fx, fy, j = _moments_about(piece_b[:q], px, py)
                mass[c] += val * a
                first[c, 0] += val * fx
                first[c, 1] += val * fy
                cost[c] += val * j
    return mass, first, cost


@dataclass(frozen=True, eq=False)
class GridDensity(Density):
    """A raster density, piecewise constant on pixels, zero outside its extent.

    ``values[row, col]`` covers ``x ∈ [xmin + col·dx, xmin + (col+1)·dx)``,
    ``y ∈ [ymin + row·dy, …)`` in the grid's own frame; ``pose`` maps the grid frame into the
    frame this density is expressed in. Moments are exact for this definition.
    """

    values: FloatArray
    extent: tuple[float, float, float, float]
    pose: SE2 = field(default_factory=SE2)

    def __post_init__(self) -> None:
        v = real_array(self.values, "GridDensity.values")
        if v.ndim != 2 or v.shape[0] < 1 or v.shape[1] < 1:
            raise ValueError(f"GridDensity.values: must be a non-empty 2-D array; got {v.shape}")
        if np.any(v < 0):
            raise ValueError("GridDensity.values: must be finite and ≥ 0")
        if not isinstance(self.pose, SE2):
            raise TypeError(f"GridDensity.pose: must be an SE2; got {type(self.pose).__name__}")
        bounds = real_array(self.extent, "GridDensity.extent")
        if bounds.shape != (4,):
            raise ValueError(
                f"GridDensity.extent: must be (xmin, xmax, ymin, ymax); got shape {bounds.shape}"
            )
        xmin, xmax, ymin, ymax = (float(e) for e in bounds)
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(
                f"GridDensity.extent: need xmin < xmax and ymin < ymax; got {self.extent}"
            )
        if not (math.isfinite(xmax - xmin) and math.isfinite(ymax - ymin)):
            raise ValueError(
                f"GridDensity.extent: its width and height must be finite (below 1.8e308); "
                f"got {self.extent}"
            )
        v.setflags(write=False)
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "extent", (xmin, xmax, ymin, ymax))

    def moments_packed(
        self, flat: FloatArray, offsets: IntArray, about: FloatArray, need_cost: bool = True
    ) -> Moments:
        xmin, xmax, ymin, ymax = self.extent
        ny, nx = self.values.shape
        to_grid = self.pose.inverse()
        local = np.ascontiguousarray(to_grid.apply(flat)) if flat.size else flat
        mass, first, cost = _grid_moments_packed(
            local,
            offsets,
            np.ascontiguousarray(to_grid.apply(about)),
            self.values,
            xmin,
            ymin,
            (xmax - xmin) / nx,
            (ymax - ymin) / ny,
        )
        # Mass and cost are invariant under the rigid change of frame; the first moment rotates.
        return mass, self.pose.apply_vector(first), cost

    def transformed(self, transform: SE2) -> GridDensity:
        return GridDensity(self.values, self.extent, transform.compose(self.pose))

    def value(self, points: ArrayLike) -> FloatArray:
        q = self.pose.inverse().apply(np.asarray(points, dtype=np.float64))
        xmin, xmax, ymin, ymax = self.extent
        ny, nx = self.values.shape
        col = np.floor((q[..., 0] - xmin) / (xmax - xmin) * nx).astype(np.int64)
        row = np.floor((q[..., 1] - ymin) / (ymax - ymin) * ny).astype(np.int64)
        inside = (col >= 0) & (col < nx) & (row >= 0) & (row < ny)
        out = np.zeros(q.shape[:-1])
        out[inside] = self.values[row[inside], col[inside]]
        return out

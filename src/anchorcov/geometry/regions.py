"""Convex workspaces: a general convex polygon and the paper's anchor-centred square.

The paper's workspace (eq. (5)) is ``|u+v| + |u−v| ≤ 2r*`` in anchor-relative
coordinates, i.e. ``max(|u|, |v|) ≤ r*``: a square of half-width ``r*`` (side ``2r*``) about the
anchor, rotated by ``θ*`` in the common heading reference (paper-notes §4).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import MAX_EXTENT, MAX_REACH, MIN_EXTENT, check_extent, real_array, real_scalar
from .polygon import FloatArray, as_polygon, polygon_area, polygon_centroid
from .se2 import SE2, rotation

__all__ = ["ConvexPolygon", "Square"]


@dataclass(frozen=True, eq=False)
class ConvexPolygon:
    """A bounded convex region given by its vertices (any orientation; stored counter-clockwise).

    Raises ``TypeError`` unless the vertices are real numbers, and ``ValueError`` for fewer
    than three vertices, zero area, non-finite values, a non-convex vertex chain or an extent
    (larger side of the bounding box) outside ``[1e-150, 1e150]``: within it the area and the
    cells' moments are finite normal floats.
    """

    vertices: FloatArray
    normals: FloatArray = field(init=False, repr=False)
    offsets: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        v = as_polygon(self.vertices, "ConvexPolygon.vertices")
        if v.shape[0] < 3:
            raise ValueError(f"ConvexPolygon: needs at least 3 vertices; got {v.shape[0]}")
        check_extent(v, "ConvexPolygon.vertices")
        area = polygon_area(v)
        scale = float(np.max(np.abs(v - v.mean(axis=0))))
        if not abs(area) > 1e-14 * max(scale, 1e-300) ** 2:
            raise ValueError("ConvexPolygon: vertices enclose zero area")
        if area < 0:
            v = v[::-1]
        # Always a copy: the region freezes its own vertices below, never the caller's array.
        v = np.array(v, dtype=np.float64, order="C")
        edges = np.roll(v, -1, axis=0) - v
        cross = (
            edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1]
            - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
        )
        if np.any(cross < -1e-12 * scale * scale):
            raise ValueError("ConvexPolygon: vertices are not convex")
        # Left turns everywhere still admit a star (a pentagram turns 4π); a simple convex
        # polygon turns exactly once.
        heading = np.arctan2(edges[:, 1], edges[:, 0])
        turning = np.mod(np.roll(heading, -1) - heading + np.pi, 2 * np.pi) - np.pi
        if abs(turning.sum() - 2 * np.pi) > 1e-6:
            raise ValueError("ConvexPolygon: vertices wind more than once (self-intersecting)")
        # Outward normals n_e and offsets h_e: the region is {q : n_e·q ≤ h_e for every edge}.
        normals = np.column_stack([edges[:, 1], -edges[:, 0]])
        lengths = np.hypot(normals[:, 0], normals[:, 1])
        keep = lengths > 0
        normals = normals[keep] / lengths[keep, None]
        offsets = np.einsum("ij,ij->i", normals, v[keep])
        v.setflags(write=False)
        normals.setflags(write=False)
        offsets.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "normals", normals)
        object.__setattr__(self, "offsets", offsets)

    @cached_property
    def kernel_vertices(self) -> FloatArray:
        """The vertices as a writable copy, for compiled kernels only (they never write to it).

        :attr:`vertices` is read-only so that the region cannot change under its normals; but
        numba types a read-only array apart from a writable one, and every kernel handed one
        would compile a second time (issue 15 measured 14 such compiles, 33 s of a first
        run)."""
        return self.vertices.copy()

    @property
    def area(self) -> float:
        return polygon_area(self.vertices)

    @property
    def centroid(self) -> FloatArray:
        return polygon_centroid(self.vertices)

    def contains(self, points: ArrayLike, tol: float = 0.0) -> NDArray[np.bool_]:
        """Whether each point ``(..., 2)`` lies in the closed region (within ``tol``)."""
        p = real_array(points, "ConvexPolygon.contains.points")
        if p.shape[-1:] != (2,):
            raise ValueError(f"ConvexPolygon.contains.points: must be (..., 2); got {p.shape}")
        margin = real_scalar(tol, "ConvexPolygon.contains.tol")
        return np.all(p @ self.normals.T <= self.offsets + margin, axis=-1)

    def closest_point(self, point: ArrayLike) -> FloatArray:
        """The point of the closed region nearest to ``point`` (itself when inside)."""
        p = real_array(point, "ConvexPolygon.closest_point.point")
        if p.shape != (2,):
            raise ValueError(f"ConvexPolygon.closest_point.point: must be (2,); got {p.shape}")
        if self.contains(p):
            return p.copy()
        a = self.vertices
        e = np.roll(a, -1, axis=0) - a
        t = np.clip(np.einsum("ij,ij->i", p - a, e) / np.einsum("ij,ij->i", e, e), 0.0, 1.0)
        candidates = a + t[:, None] * e
        return candidates[np.argmin(np.hypot(*(candidates - p).T))]

    def transformed(self, transform: SE2) -> ConvexPolygon:
        """The same region expressed in another frame (``transform`` maps old → new)."""
        return ConvexPolygon(transform.apply(self.vertices))

    def sample(self, rng: np.random.Generator, count: int) -> FloatArray:
        """``count`` points uniform in the region (rejection sampling from the bounding box)."""
        lo = self.vertices.min(axis=0)
        hi = self.vertices.max(axis=0)
        out = np.empty((0, 2))
        while out.shape[0] < count:
            cand = rng.uniform(lo, hi, size=(2 * count + 8, 2))
            out = np.concatenate([out, cand[self.contains(cand)]])
        return out[:count]

    def __repr__(self) -> str:
        return f"ConvexPolygon({self.vertices.tolist()!r})"


def square_geometry(
    center: FloatArray, half_width: float, angle: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The ``(corners, normals, offsets)`` of :class:`Square` (its only formula), unchecked:
    for callers that need a trusted square's sides many times a step (the batched team's
    safety filter), where building the object and its checks would cost more than the use."""
    rot = rotation(angle)
    r = half_width
    corners = np.array([[-r, -r], [r, -r], [r, r], [-r, r]]) @ rot.T + center
    # A square needs none of the general polygon checks: its edges' outward normals are the
    # rotated axes, in counter-clockwise edge order (bottom, right, top, left).
    normals = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]) @ rot.T
    offsets = np.einsum("ij,ij->i", normals, corners)
    return corners, normals, offsets


def square_sides(
    center: FloatArray, half_width: FloatArray, angle: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The sides ``(normals (N, 4, 2), offsets (N, 4))`` of N squares at once, unchecked:
    :func:`square_geometry`'s, for arrays of centres ``(N, 2)``, half-widths and angles
    ``(N,)`` (the batched team's safety filter builds every robot's each step). The normals
    are the rotated axes ``R(φ)(0, −1), R(φ)(1, 0), …``; a side lies ``r`` out from the
    centre along its normal, so its offset is ``r + nᵀc`` (equal to :func:`square_geometry`'s
    ``nᵀ corner`` to rounding)."""
    c, s = np.cos(angle), np.sin(angle)
    normals = np.empty((c.shape[0], 4, 2))
    normals[:, 0, 0], normals[:, 0, 1] = s, -c
    normals[:, 1, 0], normals[:, 1, 1] = c, s
    normals[:, 2, 0], normals[:, 2, 1] = -s, c
    normals[:, 3, 0], normals[:, 3, 1] = -c, -s
    offsets = normals @ center[:, :, None]
    return normals, offsets[..., 0] + np.asarray(half_width, dtype=np.float64)[:, None]


class Square(ConvexPolygon):
    """The anchor-centred square workspace ``ⁱQ`` of eq. (5).

    ``center`` is the anchor (estimate), ``half_width`` is ``r*``, ``angle`` is ``θ*`` in radians.
    ``half_width`` must lie in ``[1e-150, 1e149]`` (the region limits of :class:`ConvexPolygon`)
    and ``|center|`` may be at most ``1e10·half_width``: the corners are rounded to the
    resolution of ``center``, about ``2⁻⁵²·|center|``, so a square smaller than that would be
    distorted by more than a millionth of its size (or collapse to a point).
    """

    def __init__(self, center: ArrayLike = (0.0, 0.0), half_width: float = 1.0, angle: float = 0.0):
        c = real_array(center, "Square.center")
        if c.shape != (2,):
            raise ValueError(f"Square.center: must have shape (2,); got {c.shape}")
        r = real_scalar(half_width, "Square.half_width")
        theta = real_scalar(angle, "Square.angle")
        if not MIN_EXTENT <= r <= 0.1 * MAX_EXTENT:
            raise ValueError(
                f"Square.half_width: must lie in [{MIN_EXTENT:g}, {0.1 * MAX_EXTENT:g}] "
                f"(areas and moments stay finite normal floats); got {half_width!r}"
            )
        if not float(np.max(np.abs(c))) <= MAX_REACH * r:
            raise ValueError(
                f"Square.center: |center| may be at most {MAX_REACH:g}·half_width, else the "
                f"corners round by more than a millionth of the square; got center "
                f"{c.tolist()} with half_width {r!r}"
            )
        # A full turn is exact in SE(2) but not in float: beyond 2^52 radians the angle has no
        # fractional bits left and sin/cos of it are meaningless.
        if abs(theta) > 2.0**52:
            raise ValueError(f"Square.angle: must lie within ±2^52 radians; got {angle!r}")
        angle = theta
        corners, normals, offsets = square_geometry(c, r, angle)
        for name, value in (("center", c), ("half_width", r), ("angle", angle)):
            object.__setattr__(self, name, value)
        for name, arr in (("vertices", corners), ("normals", normals), ("offsets", offsets)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    center: FloatArray
    half_width: float
    angle: float

    def transformed(self, transform: SE2) -> Square:
        """The same square expressed in another frame (``transform`` maps old → new)."""
        return Square(transform.apply(self.center), self.half_width, self.angle + transform.theta)

    def __repr__(self) -> str:
        c, r, a = self.center.tolist(), self.half_width, self.angle
        return f"Square(center={c}, half_width={r}, angle={a})"

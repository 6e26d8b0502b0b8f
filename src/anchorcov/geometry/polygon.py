"""Convex polygons as vertex arrays: exact uniform moments and half-plane clipping.

A polygon is a ``(k, 2)`` float64 array of vertices in counter-clockwise order; fewer than three
vertices is the empty polygon. Batches of polygons ("cells") are kept *packed*: one ``(V, 2)``
vertex array plus ``offsets`` of length ``N + 1`` (cell ``c`` is ``flat[offsets[c]:offsets[c+1]]``),
so the compiled kernels see flat arrays and no Python objects.

The uniform-density moments are the closed forms of Green's theorem over the edges (the
"shoelace" family). They are evaluated about a point near the polygon and shifted exactly, so a
reference point far away does not cost accuracy. These give the paper's mass ``M_V`` and centroid
``C_V`` (eq. (4)) and the locational cost term ``∫_V ½‖q − p‖² dq`` of
eq. (2) for φ ≡ 1.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from ._checks import check_finite_result, check_moment_extent, real_array, real_scalar

# What to change when a polygon moment overflows.
_SMALLER = "the polygon's vertices must span less (area ≈ size², cost ≈ size⁴)"

__all__ = [
    "as_polygon",
    "clip_halfplane",
    "pack",
    "polygon_area",
    "polygon_centroid",
    "polygon_moments",
    "uniform_moments_packed",
    "unpack",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

EMPTY: FloatArray = np.zeros((0, 2))


def as_polygon(vertices: ArrayLike, name: str = "polygon") -> FloatArray:
    """Validate and return a ``(k, 2)`` float64 C-contiguous, writable vertex array of finite
    reals (``name`` is the argument the messages name). A read-only input (a region's
    ``vertices``) is copied: numba types read-only arrays apart, and the kernels this feeds
    would compile a second time for them."""
    v = real_array(vertices, name)
    if v.ndim != 2 or v.shape[1] != 2:
        raise ValueError(f"{name}: vertices must have shape (k, 2); got {v.shape}")
    return v if v.flags.writeable else v.copy()


def pack(cells: Sequence[ArrayLike]) -> tuple[FloatArray, IntArray]:
    """Pack a sequence of ``(k_c, 2)`` polygons into ``(flat, offsets)``."""
    arrays = [np.asarray(c, dtype=np.float64).reshape(-1, 2) for c in cells]
    offsets = np.zeros(len(arrays) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([a.shape[0] for a in arrays])
    flat = np.concatenate(arrays) if arrays else np.zeros((0, 2))
    return np.ascontiguousarray(flat), offsets


def unpack(flat: FloatArray, offsets: IntArray) -> list[FloatArray]:
    """Inverse of :func:`pack`; each cell is a fresh array (no shared memory)."""
    return [flat[offsets[c] : offsets[c + 1]].copy() for c in range(offsets.shape[0] - 1)]


@njit(cache=True)
def _moments_about(v: FloatArray, px: float, py: float) -> tuple[float, float, float, float]:
    """``(A, ∫(x−px), ∫(y−py), ∫½‖q−p‖²)`` of one polygon, φ ≡ 1.

    Computed about the vertex mean ``c`` (well conditioned: the polygon's own scale), then
    shifted to ``p`` exactly: ``∫‖q−p‖² = ∫‖q−c‖² + 2(c−p)·∫(q−c) + ‖c−p‖² A``.
    """
    k = v.shape[0]
    if k < 3:
        return 0.0, 0.0, 0.0, 0.0
    cx = 0.0
    cy = 0.0
    for i in range(k):
        cx += v[i, 0]
        cy += v[i, 1]
    cx /= k
    cy /= k
    area2 = 0.0
    sx = 0.0
    sy = 0.0
    ixx = 0.0
    iyy = 0.0
    for i in range(k):
        j = i + 1 if i + 1 < k else 0
        x0 = v[i, 0] - cx
        y0 = v[i, 1] - cy
        x1 = v[j, 0] - cx
        y1 = v[j, 1] - cy
        cr = x0 * y1 - x1 * y0
        area2 += cr
        sx += (x0 + x1) * cr
        sy += (y0 + y1) * cr
        ixx += (x0 * x0 + x0 * x1 + x1 * x1) * cr
        iyy += (y0 * y0 + y0 * y1 + y1 * y1) * cr
    area = 0.5 * area2
    sx /= 6.0
    sy /= 6.0
    second = (ixx + iyy) / 12.0
    dx = cx - px
    dy = cy - py
    first_x = sx + dx * area
    first_y = sy + dy * area
    cost = 0.5 * (second + 2.0 * (dx * sx + dy * sy) + (dx * dx + dy * dy) * area)
    return area, first_x, first_y, cost


@njit(cache=True)
def uniform_moments_packed(
    flat: FloatArray, offsets: IntArray, about: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Batched ``(mass (N,), first (N, 2), cost (N,))`` for φ ≡ 1 about ``about (N, 2)``.

    ``first`` is ``∫(q − p) dq``; the centroid is ``p + first / mass``.
    """
    n = offsets.shape[0] - 1
    mass = np.zeros(n)
    first = np.zeros((n, 2))
    cost = np.zeros(n)
    for c in range(n):
        a, fx, fy, j = _moments_about(flat[offsets[c] : offsets[c + 1]], about[c, 0], about[c, 1])
        mass[c] = a
        first[c, 0] = fx
        first[c, 1] = fy
        cost[c] = j
    return mass, first, cost


@njit(cache=True)
def _copy_rows(dst: FloatArray, d0: int, src: FloatArray, s0: int, m: int) -> None:
    """``dst[d0 : d0 + m] = src[s0 : s0 + m]`` for ``(·, 2)`` arrays, as a loop: numba's slice
    assignment from an array compiles a shape-mismatch error message (string formatting of
    both shapes, about 1–5 s of CPU in every kernel that has one; issue 15), and the kernels'
    sizes are right by construction."""
    for v in range(m):
        dst[d0 + v, 0] = src[s0 + v, 0]
        dst[d0 + v, 1] = src[s0 + v, 1]


@njit(cache=True)
def clip_into(src: FloatArray, k: int, nx: float, ny: float, h: float, dst: FloatArray) -> int:
    """Sutherland–Hodgman: clip the convex polygon ``src[:k]`` by ``n·q ≤ h`` into ``dst``.

    Returns the vertex count written. A vertex exactly on the line counts as inside and an
    intersection is only generated for a strict sign change, so exact contacts never create
    duplicate vertices. ``dst`` must hold ``k + 1`` rows.
    """
    m = 0
    if k == 0:
        return 0
    prev_x = src[k - 1, 0]
    prev_y = src[k - 1, 1]
    prev_d = nx * prev_x + ny * prev_y - h
    for i in range(k):
        cur_x = src[i, 0]
        cur_y = src[i, 1]
        cur_d = nx * cur_x + ny * cur_y - h
        if (prev_d < 0.0 < cur_d) or (cur_d < 0.0 < prev_d):
            t = prev_d / (prev_d - cur_d)
            dst[m, 0] = prev_x + t * (cur_x - prev_x)
            dst[m, 1] = prev_y + t * (cur_y - prev_y)
            m += 1
        if cur_d <= 0.0:
            dst[m, 0] = cur_x
            dst[m, 1] = cur_y
            m += 1
        prev_x = cur_x
        prev_y = cur_y
        prev_d = cur_d
    return m


def clip_halfplane(polygon: ArrayLike, normal: ArrayLike, offset: float) -> FloatArray:
    """The part of a convex polygon with ``normal · q ≤ offset`` (empty: shape ``(0, 2)``)."""
    v = as_polygon(polygon)
    n = real_array(normal, "clip_halfplane.normal")
    if n.shape != (2,):
        raise ValueError(f"clip_halfplane.normal: must have shape (2,); got {n.shape}")
    h = real_scalar(offset, "clip_halfplane.offset")
    out = np.empty((v.shape[0] + 1, 2))
    m = clip_into(v, v.shape[0], float(n[0]), float(n[1]), h, out)
    return out[:m].copy() if m >= 3 else EMPTY.copy()


def polygon_area(polygon: ArrayLike) -> float:
    """Signed area (positive for counter-clockwise vertices); ``ValueError`` if it overflows
    float64 (vertices spread over more than about 1e154)."""
    v = as_polygon(polygon)
    area = float(_moments_about(v, 0.0, 0.0)[0])
    check_finite_result("polygon_area", _SMALLER, area=np.array(area))
    return area


def polygon_centroid(polygon: ArrayLike) -> FloatArray:
    """Area centroid; for a degenerate (zero-area) polygon, the vertex mean."""
    v = as_polygon(polygon)
    if v.shape[0] == 0:
        raise ValueError("polygon_centroid: the empty polygon has no centroid")
    check_moment_extent(v, "polygon_centroid")
    c = v.mean(axis=0)
    area, fx, fy, _ = _moments_about(v, c[0], c[1])
    check_finite_result(
        "polygon_centroid", _SMALLER, area=np.array(area), first_moment=np.array([fx, fy])
    )
    if area == 0.0:
        return c
    return c + np.array([fx, fy]) / area


def polygon_moments(
    polygon: ArrayLike, about: ArrayLike = (0.0, 0.0)
) -> tuple[float, FloatArray, float]:
    """``(A, ∫(q − p) dq, ∫½‖q − p‖² dq)`` of one polygon for φ ≡ 1; ``ValueError`` if one
    overflows float64 (the cost grows like the fourth power of the polygon's size)."""
    v = as_polygon(polygon)
    p = real_array(about, "polygon_moments.about")
    if p.shape != (2,):
        raise ValueError(f"polygon_moments.about: must have shape (2,); got {p.shape}")
    check_moment_extent(v, "polygon_moments")
    a, fx, fy, j = _moments_about(v, float(p[0]), float(p[1]))
    first = np.array([fx, fy])
    check_finite_result(
        "polygon_moments", _SMALLER, area=np.array(a), first_moment=first, cost=np.array(j)
    )
    return float(a), first, float(j)

"""Exact bounded Voronoi cells (eq. ``eq: Voronoi``), clipped to a convex region.

Each cell is the region intersected with the bisector half-planes
``{q : ‖q − p_i‖ ≤ ‖q − p_j‖}``. A cell is built by clipping the region polygon against its
neighbours' bisectors in order of distance; clipping stops as soon as the next candidate is at
least twice as far as the farthest vertex of the current cell, because such a point's bisector
cannot cut it (if ``‖v − p_j‖ < ‖v − p_i‖`` then ``‖p_j − p_i‖ < 2‖v − p_i‖``). The result is
the exact all-pairs cell.

Generators are first snapped to a lattice of spacing ``2⁻⁴⁰`` of the region's size (an exact
power-of-two rounding, far below any physical resolution): points closer than that are
indistinguishable, and every remaining bisector is well conditioned. Coincident points (equal
after the snap) are broken by a deterministic rule: the ``m``
points of a group, in increasing index order, receive the sectors
``[2πk/m, 2π(k+1)/m)`` (k = 0 … m−1, angles from the frame's +x axis) of the group's common cell,
apex at the shared point. Sectors of angle ≤ π are convex, they partition the common cell, and
each contains its point (the apex), so the partition properties hold and Lloyd's iteration
separates the group. Points outside the region get whatever part of the region is closest to
them, possibly an empty cell (shape ``(0, 2)``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from .polygon import FloatArray, IntArray, clip_into, unpack
from .regions import ConvexPolygon

__all__ = ["SNAP_BITS", "voronoi_cell", "voronoi_cells", "voronoi_cells_packed"]

#: Generators closer than 2⁻⁴⁰ (≈ 1e-12) of the region's size are indistinguishable.
SNAP_BITS = 40


@njit(cache=True)
def _cell_into(
    points: FloatArray, i: int, region: FloatArray, buf_a: FloatArray, buf_b: FloatArray
) -> tuple[int, int]:
    """Build the cell of point ``i`` in ``buf_a`` or ``buf_b``; returns ``(count, which)``.

    Works in coordinates relative to ``p_i`` so the bisector offsets ``‖p_j − p_i‖² / 2`` are
    computed from small differences.
    """
    n = points.shape[0]
    px = points[i, 0]
    py = points[i, 1]
    k = region.shape[0]
    for v in range(k):
        buf_a[v, 0] = region[v, 0] - px
        buf_a[v, 1] = region[v, 1] - py
    src = buf_a
    dst = buf_b
    which = 0
    dist2 = np.empty(n)
    for j in range(n):
        dx = points[j, 0] - px
        dy = points[j, 1] - py
        dist2[j] = dx * dx + dy * dy
    order = np.argsort(dist2, kind="mergesort")
    group = 0
    rank = 0
    for t in range(n):
        j = order[t]
        if points[j, 0] == px and points[j, 1] == py:
            if j < i:
                rank += 1
            group += 1
            continue
        if k < 3:
            break
        # Farthest vertex of the current cell from p_i (the origin here).
        far2 = 0.0
        for v in range(k):
            d = src[v, 0] * src[v, 0] + src[v, 1] * src[v, 1]
            if d > far2:
                far2 = d
        if dist2[j] >= 4.0 * far2:
            break
        nx = points[j, 0] - px
        ny = points[j, 1] - py
        k = clip_into(src, k, nx, ny, 0.5 * (nx * nx + ny * ny), dst)
        src, dst = dst, src
        which = 1 - which
    if group > 1 and k >= 3:
        a0 = 2.0 * math.pi * rank / group
        a1 = 2.0 * math.pi * (rank + 1) / group
        # Left of the ray at a0 and right of the ray at a1 (a wedge of angle 2π/m ≤ π).
        k = clip_into(src, k, math.sin(a0), -math.cos(a0), 0.0, dst)
        src, dst = dst, src
        which = 1 - which
        k = clip_into(src, k, -math.sin(a1), math.cos(a1), 0.0, dst)
        src, dst = dst, src
        which = 1 - which
    if k < 3:
        return 0, which
    # A sliver left by points closer than floating point can separate may round to a
    # non-positive area: it has no interior, so it is the empty cell.
    area2 = 0.0
    for v in range(k):
        w = v + 1 if v + 1 < k else 0
        area2 += src[v, 0] * src[w, 1] - src[w, 0] * src[v, 1]
    if not area2 > 0.0:
        return 0, which
    for v in range(k):
        src[v, 0] += px
        src[v, 1] += py
    return k, which


@njit(cache=True)
def _snap(points: FloatArray, region: FloatArray) -> FloatArray:
    """Generators on a lattice of spacing ``δ = 2^(⌊log₂ span⌋ − SNAP_BITS)`` (``span``: the
    region's larger extent). δ is a power of two, so the snap is exact arithmetic; afterwards
    any two generators are either identical or at least δ apart, which keeps every bisector
    well conditioned, and the grouping into coincident points is transitive."""
    span = max(region[:, 0].max() - region[:, 0].min(), region[:, 1].max() - region[:, 1].min())
    delta = 2.0 ** (math.floor(math.log2(span)) - SNAP_BITS)
    out = np.empty_like(points)
    for i in range(points.shape[0]):
        out[i, 0] = np.round(points[i, 0] / delta) * delta
        out[i, 1] = np.round(points[i, 1] / delta) * delta
    return out


@njit(cache=True)
def voronoi_cells_packed(
    points: FloatArray, region: FloatArray, indices: IntArray
) -> tuple[FloatArray, IntArray]:
    """Cells of ``points[indices]`` among all ``points``, packed as ``(flat, offsets)``."""
    points = _snap(points, region)
    n = points.shape[0]
    cap = region.shape[0] + n + 3
    buf_a = np.empty((cap, 2))
    buf_b = np.empty((cap, 2))
    m = indices.shape[0]
    offsets = np.zeros(m + 1, dtype=np.int64)
    chunks = []
    for c in range(m):
        k, which = _cell_into(points, indices[c], region, buf_a, buf_b)
        src = buf_a if which == 0 else buf_b
        chunks.append(src[:k].copy())
        offsets[c + 1] = offsets[c] + k
    flat = np.empty((offsets[m], 2))
    for c in range(m):
        flat[offsets[c] : offsets[c + 1]] = chunks[c]
    return flat, offsets


def _validate(points: ArrayLike, region: ConvexPolygon) -> FloatArray:
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 1:
        raise ValueError(f"voronoi: points must have shape (N, 2) with N ≥ 1; got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("voronoi: points must be finite (no NaN or inf)")
    if not isinstance(region, ConvexPolygon):
        raise TypeError(f"voronoi: region must be a ConvexPolygon; got {type(region).__name__}")
    return p


def voronoi_cells(points: ArrayLike, region: ConvexPolygon) -> list[FloatArray]:
    """The exact bounded Voronoi cell of every point, each ``(k, 2)`` counter-clockwise.

    The cells partition ``region``: they are convex, their interiors are disjoint and their
    areas sum to the region's area. An empty cell has shape ``(0, 2)``.
    """
    p = _validate(points, region)
    flat, offsets = voronoi_cells_packed(p, region.vertices, np.arange(p.shape[0], dtype=np.int64))
    return unpack(flat, offsets)


def voronoi_cell(points: ArrayLike, index: int, region: ConvexPolygon) -> FloatArray:
    """The cell of ``points[index]`` alone (what one robot needs), identical to
    ``voronoi_cells(points, region)[index]``."""
    p = _validate(points, region)
    if not -p.shape[0] <= index < p.shape[0]:
        raise IndexError(f"voronoi_cell: index {index} out of range for {p.shape[0]} points")
    flat, offsets = voronoi_cells_packed(
        p, region.vertices, np.array([index % p.shape[0]], dtype=np.int64)
    )
    return flat[offsets[0] : offsets[1]].copy()

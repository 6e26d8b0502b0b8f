"""Exact bounded Voronoi cells (eq. (1)), clipped to a convex region.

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

**Reference and index.** :func:`_cell_into` is the reference: it sorts all ``N`` candidates by
the computed ``d_j = fl(Δx² + Δy²)`` (ties by index) and walks them in that order, which costs
``O(N log N)`` per cell; the tests hold the kernels to it. Every run drives the same walk by a
uniform grid (built per call by a counting sort, about :data:`GRID_POINTS_PER_CELL` points per
grid cell), whatever the team's size, so one path is compiled: the grid cells around ``p_i`` are
visited in square rings ``m = 0, 1, 2, …``; visited points wait in a queue, and after each ring
those with ``d_j`` below a lower bound ``L_m`` on the ``d`` of every point not yet visited are
taken in ``(d_j, index)`` order. The result is **bit-for-bit** the reference's, because the
index changes *which points are looked at*, never the arithmetic:

* The grid lines ``b_0 < b_1 < …`` are stored floating-point numbers and a point's grid cell
  ``g`` is decided by exact comparisons (``b_g ≤ x < b_{g+1}``). An unvisited point lies beyond
  a grid line ``b`` on some side, and rounding is monotone, so its computed ``d_j`` is at least
  ``fl(fl(b − x_i)²)``: ``L_m`` is the smallest of these over the open sides, a bound on the
  *computed* distances with no error term. Hence the queued points below ``L_m``, sorted, are
  exactly the reference's next candidates, and every candidate is clipped with the same
  operands in the same order (:func:`_clip_buf` transcribes :func:`~.polygon.clip_into`
  expression by expression, and Numba compiles without fast-math, so the bits agree).
* The walk stops where the reference stops: at a candidate with ``d_j ≥ 4·far²``, or, without
  locating it, once ``L_m > 0`` and ``L_m ≥ 4·far²`` (the reference's next candidate has
  ``d ≥ L_m``, and ``d > 0`` means it is not coincident). A visited point already that far is
  never queued (it could only end the walk); since the cell only shrinks, up to rounding,
  ``far²`` can grow by a relative ``≈ 25u`` per clip at most, and the test keeps a ``10⁻⁶``
  margin for it.
* Coincident points have ``d = 0`` and share a grid cell, so the group size and rank are
  counted from the same ``d = 0`` prefix as in the reference. An emptied cell (``k < 3``) ends
  the walk at once: the reference returns the empty cell from there too.

:func:`cells_with_views` runs the same walk for batched robots, each with its own region and its
own view of the team (which points it sees), over one grid shared by all queries.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike

from ._checks import check_reach, integer, points_array
from ._parallel import PRANGE_ONLY, spans_for
from .polygon import FloatArray, IntArray, _copy_rows, clip_into, unpack
from .regions import ConvexPolygon

__all__ = [
    "GRID_POINTS_PER_CELL",
    "RESCALE_EXPONENT",
    "SNAP_BITS",
    "cells_with_views",
    "checked_generators",
    "snap_points",
    "voronoi_cell",
    "voronoi_cells",
    "voronoi_cells_packed",
]

#: Generators closer than 2⁻⁴⁰ (≈ 1e-12) of the region's size are indistinguishable.
SNAP_BITS = 40

#: Target mean number of generators per grid cell of the index.
GRID_POINTS_PER_CELL = 2.0

#: :func:`voronoi_cells_packed` works in coordinates scaled by a power of two (exact, so the
#: same bits) when the region's extent is beyond ``2^±RESCALE_EXPONENT``: squared distances of
#: points up to 1e10 region sizes away then neither overflow nor underflow.
RESCALE_EXPONENT = 200

# The far² test for discarding a visited point keeps this relative margin: clipping can only
# shrink the cell, but rounding may move a new vertex outwards by a few ulps per clip.
_FAR_MARGIN = 1.0 + 1e-6
# Queries walked in parallel spans (a caller's ``spans``, at most): each span of at least
# _SPAN_MIN queries, and each cell copied back through a slot of _SLOT vertices (a cell with more
# is walked again).
_SPAN_MIN = 8
_SLOT = 24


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
    # non-positive area: it has no interior, so it is the empty cell. The shoelace sum is
    # taken about the cell's first vertex, not about p_i: about p_i its terms are of order
    # ‖v − p_i‖², and for a generator far outside the region (‖v − p_i‖ ≫ the cell's size)
    # their rounding swamps the true area and a whole cell was called empty.
    area2 = 0.0
    x0 = src[0, 0]
    y0 = src[0, 1]
    for v in range(1, k - 1):
        e1x = src[v, 0] - x0
        e1y = src[v, 1] - y0
        e2x = src[v + 1, 0] - x0
        e2y = src[v + 1, 1] - y0
        area2 += e1x * e2y - e2x * e1y
    if not area2 > 0.0:
        return 0, which
    for v in range(k):
        src[v, 0] += px
        src[v, 1] += py
    return k, which


@njit(cache=True)
def snap_points(points: FloatArray, span: float) -> FloatArray:
    """Generators on a lattice of spacing ``δ = 2^(⌊log₂ span⌋ − SNAP_BITS)``.

    ``span`` is the region's larger extent (what :func:`voronoi_cells_packed` uses). δ is a
    power of two, so the snap is exact arithmetic; afterwards any two generators are either
    identical or at least δ apart, which keeps every bisector well conditioned, and the
    grouping into coincident points is transitive. Batched callers of
    :func:`cells_with_views` snap once with this (``span`` of the robots' common region size)
    to get the cells :func:`voronoi_cells_packed` would give for each filtered team. Compiled,
    so it can be called from other kernels too; ``points`` must be ``(N, 2)`` float64.
    """
    delta = 2.0 ** (math.floor(math.log2(span)) - SNAP_BITS)
    out = np.empty_like(points)
    for i in range(points.shape[0]):
        out[i, 0] = np.round(points[i, 0] / delta) * delta
        out[i, 1] = np.round(points[i, 1] / delta) * delta
    return out


@njit(cache=True)
def _snap(points: FloatArray, region: FloatArray) -> FloatArray:
    """:func:`snap_points` with ``span`` the region's larger extent."""
    span = max(region[:, 0].max() - region[:, 0].min(), region[:, 1].max() - region[:, 1].min())
    return snap_points(points, span)


# -- the grid index ------------------------------------------------------------------------------
@njit(cache=True)
def _grid_lines(lo: float, h: float, n: int) -> FloatArray:
    """``n`` strictly increasing grid lines ``b_g ≈ lo + g·h`` with ``b_0 = lo`` exactly.

    Strictness is all the exactness argument needs (a spacing below the ulp of ``lo`` is bumped
    to the next float); the even spacing only matters for speed.
    """
    b = np.empty(n)
    b[0] = lo
    for g in range(1, n):
        v = lo + g * h
        if not v > b[g - 1]:
            v = np.nextafter(b[g - 1], np.inf)
        b[g] = v
    return b


@njit(cache=True)
def _locate(b: FloatArray, x: float, lo: float, h: float) -> int:
    """The grid cell ``g`` of coordinate ``x ≥ b_0``: ``b_g ≤ x`` and (``g`` is the last cell or
    ``x < b_{g+1}``), decided by exact comparisons after an arithmetic first guess."""
    n = b.shape[0]
    g = int((x - lo) / h)
    g = min(max(g, 0), n - 1)
    while g > 0 and x < b[g]:
        g -= 1
    while g + 1 < n and x >= b[g + 1]:
        g += 1
    return g


@njit(cache=True)
def _build_grid(
    points: FloatArray, per_cell: float
) -> tuple[FloatArray, FloatArray, IntArray, IntArray, IntArray]:
    """A uniform grid over the points' bounding box, by a stable counting sort.

    Returns ``(bx, by, start, perm, cell)``: the grid lines, the slot range
    ``start[c] : start[c+1]`` of grid cell ``c = gy·nx + gx`` in ``perm`` (slot → point index,
    increasing within a cell) and each point's cell. The spacing gives about ``per_cell``
    points per cell over the box's area, or along its length when the box is thin (collinear
    points), so the cell count stays ``O(N)``.
    """
    n = points.shape[0]
    x0 = points[:, 0].min()
    y0 = points[:, 1].min()
    wx = points[:, 0].max() - x0
    wy = points[:, 1].max() - y0
    h = max(math.sqrt(wx * wy * per_cell / n), max(wx, wy) * per_cell / n)
    if h > 0.0 and h < np.inf:
        nx = int(wx / h) + 1
        ny = int(wy / h) + 1
    else:
        # All points identical, or a box so extreme its spacing under/overflows: one cell.
        h = 1.0
        nx = 1
        ny = 1
    bx = _grid_lines(x0, h, nx)
    by = _grid_lines(y0, h, ny)
    cell = np.empty(n, dtype=np.int64)
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(n):
        c = _locate(by, points[i, 1], y0, h) * nx + _locate(bx, points[i, 0], x0, h)
        cell[i] = c
        start[c + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    perm = np.empty(n, dtype=np.int64)
    for i in range(n):
        perm[fill[cell[i]]] = i
        fill[cell[i]] += 1
    return bx, by, start, perm, cell


# -- the indexed walk ----------------------------------------------------------------------------
@njit(cache=True)
def _clip_buf(buf: FloatArray, w: int, k: int, nx: float, ny: float, h: float) -> int:
    """:func:`~.polygon.clip_into` of ``buf[w, :k]`` by ``n·q ≤ h`` into ``buf[1 − w]``.

    The same arithmetic, expression by expression, so the same bits; but returns ``-1`` without
    writing when no vertex is strictly outside, since ``clip_into`` would then copy the polygon
    unchanged (it cuts only on a strict sign change and keeps vertices with ``d ≤ 0``). One
    ``(2, cap, 2)`` buffer indexed by ``w`` replaces swapping two arrays, which would cost
    reference counting on every swap.
    """
    cut = False
    for v in range(k):
        if nx * buf[w, v, 0] + ny * buf[w, v, 1] - h > 0.0:
            cut = True
            break
    if not cut:
        return -1
    o = 1 - w
    m = 0
    prev_x = buf[w, k - 1, 0]
    prev_y = buf[w, k - 1, 1]
    prev_d = nx * prev_x + ny * prev_y - h
    for v in range(k):
        cur_x = buf[w, v, 0]
        cur_y = buf[w, v, 1]
        cur_d = nx * cur_x + ny * cur_y - h
        if (prev_d < 0.0 < cur_d) or (cur_d < 0.0 < prev_d):
            t = prev_d / (prev_d - cur_d)
            buf[o, m, 0] = prev_x + t * (cur_x - prev_x)
            buf[o, m, 1] = prev_y + t * (cur_y - prev_y)
            m += 1
        if cur_d <= 0.0:
            buf[o, m, 0] = cur_x
            buf[o, m, 1] = cur_y
            m += 1
        prev_x = cur_x
        prev_y = cur_y
        prev_d = cur_d
    return m


@njit(cache=True)
def _walk_queries(
    points: FloatArray,
    bx: FloatArray,
    by: FloatArray,
    start: IntArray,
    pcell: IntArray,
    gx: FloatArray,
    gy: FloatArray,
    gtie: IntArray,
    gstamp: IntArray,
    sites: IntArray,
    site_tie: IntArray,
    view: np.ndarray,
    regions_flat: FloatArray,
    rlo: IntArray,
    rhi: IntArray,
) -> tuple[FloatArray, IntArray]:
    """The grid-driven equivalent of :func:`_cell_into` for every query, packed.

    Query ``c`` is the cell of ``points[sites[c]]`` (grid cell ``pcell``) in the region
    ``regions_flat[rlo[c] : rhi[c]]``. Grid slot ``s`` holds the point ``(gx[s], gy[s])`` with
    tie key ``gtie[s]`` (index or robot key; the coincident rank counts keys below
    ``site_tie[c]``), visible iff ``view`` has no columns (every point is) or ``view[c, gtie[s]]
    == gstamp[s]``; ``view`` is uint8 (gossip ages), so there is one signature. See the
    module docstring for why every step equals the reference's. All of the walk is written out
    in this one function: helpers taking arrays would either be real calls or, inlined by
    Numba, pay reference counting per use.
    """
    n = gx.shape[0]
    nq = sites.shape[0]
    nxg = bx.shape[0]
    nyg = by.shape[0]
    all_visible = view.shape[1] == 0
    cap = n + 3
    for c in range(nq):
        cap = max(cap, rhi[c] - rlo[c] + n + 3)
    buf = np.empty((2, cap, 2))
    # The queue: candidates [lo, hi) with their d, tie key and slot.
    pd = np.empty(n)
    pt = np.empty(n, dtype=np.int64)
    ps = np.empty(n, dtype=np.int64)
    offsets = np.zeros(nq + 1, dtype=np.int64)
    flat = np.empty((8 * nq + 8, 2))
    for c in range(nq):
        i = sites[c]
        px = points[i, 0]
        py = points[i, 1]
        tie = site_tie[c]
        qcx = pcell[i] % nxg
        qcy = pcell[i] // nxg
        k = rhi[c] - rlo[c]
        for v in range(k):
            buf[0, v, 0] = regions_flat[rlo[c] + v, 0] - px
            buf[0, v, 1] = regions_flat[rlo[c] + v, 1] - py
        w = np.int64(0)  # not the literal 0: _clip_buf would compile once for it, once for int64
        if k < 3:
            k = 0
        far2 = 0.0
        for v in range(k):
            d = buf[w, v, 0] * buf[w, v, 0] + buf[w, v, 1] * buf[w, v, 1]
            if d > far2:
                far2 = d
        group = 0
        rank = 0
        lo = 0
        hi = 0
        ring = -1
        last = max(max(qcx, nxg - 1 - qcx), max(qcy, nyg - 1 - qcy))
        # Lower bound on the computed d of every unvisited point; -1: nothing visited yet.
        bound = -1.0
        while k >= 3:
            # Move the queued candidates with d < bound to [lo, r), sorted by (d, tie): they
            # are the reference's next ones, as everything else has d ≥ bound. A branch-free
            # partition (swap with slot r, advance r by the test), then an insertion sort of
            # the few ready ones; cheaper than a heap over all queued points.
            r = lo
            for q in range(lo, hi):
                d = pd[q]
                t = pt[q]
                s = ps[q]
                pd[q] = pd[r]
                pt[q] = pt[r]
                ps[q] = ps[r]
                pd[r] = d
                pt[r] = t
                ps[r] = s
                r += 1 if d < bound else 0
            for q in range(lo + 1, r):
                d = pd[q]
                t = pt[q]
                s = ps[q]
                j = q
                while j > lo and (pd[j - 1] > d or (pd[j - 1] == d and pt[j - 1] > t)):
                    pd[j] = pd[j - 1]
                    pt[j] = pt[j - 1]
                    ps[j] = ps[j - 1]
                    j -= 1
                pd[j] = d
                pt[j] = t
                ps[j] = s
            done = False
            for q in range(lo, r):
                s = ps[q]
                qx = gx[s]
                qy = gy[s]
                if qx == px and qy == py:
                    if pt[q] < tie:
                        rank += 1
                    group += 1
                    continue
                if pd[q] >= 4.0 * far2:
                    done = True
                    break
                nx = qx - px
                ny = qy - py
                m = _clip_buf(buf, w, k, nx, ny, 0.5 * (nx * nx + ny * ny))
                if m >= 0:
                    k = m
                    w = 1 - w
                    if k < 3:
                        # The reference ends with the empty cell from here as well.
                        break
                    far2 = 0.0
                    for v in range(k):
                        d = buf[w, v, 0] * buf[w, v, 0] + buf[w, v, 1] * buf[w, v, 1]
                        if d > far2:
                            far2 = d
            lo = r
            if k < 3 or done or ring >= last:
                break  # stopped as the reference does, or every point was visited and taken
            if bound > 0.0 and bound >= 4.0 * far2:
                # The reference's next candidate has d ≥ bound > 0 (so it is not coincident)
                # and would stop the walk.
                break
            ring += 1
            # A visited point beyond 4·far² (with a margin for far² creeping up by rounding)
            # is never clipped: it could only end the walk where a later candidate ends it.
            drop = 4.0 * far2 * _FAR_MARGIN
            ylo = qcy - ring
            yhi = qcy + ring
            xlo = qcx - ring
            xhi = qcx + ring
            for cy in range(max(ylo, 0), min(yhi, nyg - 1) + 1):
                row = cy * nxg
                # A whole row of the ring is one run of slots; a side row two single cells.
                for part in range(2):
                    if cy == ylo or cy == yhi:
                        if part == 1:
                            break
                        s0 = start[row + max(xlo, 0)]
                        s1 = start[row + min(xhi, nxg - 1) + 1]
                    elif part == 0:
                        if xlo < 0:
                            continue
                        s0 = start[row + xlo]
                        s1 = start[row + xlo + 1]
                    else:
                        if xhi >= nxg:
                            continue
                        s0 = start[row + xhi]
                        s1 = start[row + xhi + 1]
                    for s in range(s0, s1):
                        if not all_visible and view[c, gtie[s]] != gstamp[s]:
                            continue
                        dx = gx[s] - px
                        dy = gy[s] - py
                        d = dx * dx + dy * dy  # the reference's expression: same bits
                        if d > drop:
                            continue
                        pd[hi] = d
                        pt[hi] = gtie[s]
                        ps[hi] = s
                        hi += 1
            bound = np.inf
            if ring < last:
                # Unvisited points lie beyond a grid line b on an open side, and rounding is
                # monotone: their d ≥ fl(fl(b − p)²).
                if qcx - ring - 1 >= 0:
                    a = px - bx[qcx - ring]
                    bound = min(bound, a * a)
                if qcx + ring + 1 <= nxg - 1:
                    a = bx[qcx + ring + 1] - px
                    bound = min(bound, a * a)
                if qcy - ring - 1 >= 0:
                    a = py - by[qcy - ring]
                    bound = min(bound, a * a)
                if qcy + ring + 1 <= nyg - 1:
                    a = by[qcy + ring + 1] - py
                    bound = min(bound, a * a)
        # The reference's epilogue: the coincident sector, then the zero-area test.
        if k >= 3 and group > 1:
            a0 = 2.0 * math.pi * rank / group
            a1 = 2.0 * math.pi * (rank + 1) / group
            m = _clip_buf(buf, w, k, math.sin(a0), -math.cos(a0), 0.0)
            if m >= 0:
                k = m
                w = 1 - w
            # Like the reference, the second side is clipped even if the first emptied it.
            m = _clip_buf(buf, w, k, -math.sin(a1), math.cos(a1), 0.0)
            if m >= 0:
                k = m
                w = 1 - w
        if k >= 3:
            # About the first vertex, as in the reference (see there why not about p_i).
            area2 = 0.0
            x0 = buf[w, 0, 0]
            y0 = buf[w, 0, 1]
            for v in range(1, k - 1):
                e1x = buf[w, v, 0] - x0
                e1y = buf[w, v, 1] - y0
                e2x = buf[w, v + 1, 0] - x0
                e2y = buf[w, v + 1, 1] - y0
                area2 += e1x * e2y - e2x * e1y
            if not area2 > 0.0:
                k = 0
        else:
            k = 0
        used = offsets[c]
        if used + k > flat.shape[0]:
            grown = np.empty((max(2 * flat.shape[0], used + k), 2))
            for v in range(used):  # not a slice assignment: see team_consensus.consensus_rounds
                grown[v, 0] = flat[v, 0]
                grown[v, 1] = flat[v, 1]
            flat = grown
        for v in range(k):
            flat[used + v, 0] = buf[w, v, 0] + px
            flat[used + v, 1] = buf[w, v, 1] + py
        offsets[c + 1] = used + k
    return flat[: offsets[nq]].copy(), offsets


# -- batched kernels -----------------------------------------------------------------------------
@njit(cache=True)
def _cells_all_pairs(
    points: FloatArray, region: FloatArray, indices: IntArray
) -> tuple[FloatArray, IntArray]:
    """The reference: :func:`_cell_into` for each index (``points`` already snapped). The
    tests check the grid walk against it; no run calls it (one path compiles, not two)."""
    n = points.shape[0]
    cap = region.shape[0] + n + 3
    buf_a = np.empty((cap, 2))
    buf_b = np.empty((cap, 2))
    m = indices.shape[0]
    offsets = np.zeros(m + 1, dtype=np.int64)
    flat = np.empty((max(4 * m, 1), 2))
    for c in range(m):
        k, which = _cell_into(points, indices[c], region, buf_a, buf_b)
        src = buf_a if which == 0 else buf_b
        used = offsets[c]
        if used + k > flat.shape[0]:  # grow: explicit copies (see _copy_rows)
            grown = np.empty((2 * (used + k), 2))
            _copy_rows(grown, 0, flat, 0, used)
            flat = grown
        _copy_rows(flat, used, src, 0, k)
        offsets[c + 1] = used + k
    out = np.empty((offsets[m], 2))
    _copy_rows(out, 0, flat, 0, offsets[m])
    return out, offsets


@njit(cache=True)
def voronoi_cells_packed(
    points: FloatArray, region: FloatArray, indices: IntArray, spans: int | None
) -> tuple[FloatArray, IntArray]:
    """Cells of ``points[indices]`` among all ``points``, packed as ``(flat, offsets)``.

    Snaps the generators, builds the grid index and walks it (the module docstring: the same
    bits as the all-pairs reference :func:`_cell_into`, for any team size). ``spans``: None
    walks the queries in one loop, an integer in up to that many parallel spans
    (:func:`~anchorcov.geometry._parallel.spans_for`; same bits). A region whose extent is
    beyond ``2^±RESCALE_EXPONENT`` is worked on scaled by a power of two (exact), so its
    squared distances stay normal floats. Inputs are trusted (finite, ``(N, 2)``, a convex
    counter-clockwise region, generators within 1e10 region sizes of it, writable C arrays:
    a read-only array is a numba type of its own and would compile all of this again); the
    public :func:`voronoi_cells` checks them.
    """
    span = max(region[:, 0].max() - region[:, 0].min(), region[:, 1].max() - region[:, 1].min())
    exponent = math.frexp(span)[1]
    scaled = abs(exponent) > RESCALE_EXPONENT
    down = math.ldexp(1.0, -exponent) if scaled else 1.0
    # Scaling by a power of two is exact; unscaled inputs are used as they are (no copy).
    work_points = points * down if scaled else points
    work_region = region * down if scaled else region
    # The scaled region's extent is span·down exactly (a power of two): _snap's span, without
    # a wrapper kernel (each one re-optimises all it calls when it is compiled).
    snapped = snap_points(work_points, span * down)
    n = snapped.shape[0]
    bx, by, start, perm, cell = _build_grid(snapped, GRID_POINTS_PER_CELL)
    gx = np.empty(n)
    gy = np.empty(n)
    for s in range(n):
        gx[s] = snapped[perm[s], 0]
        gy[s] = snapped[perm[s], 1]
    m = indices.shape[0]
    every = np.zeros((m, 0), dtype=np.uint8)  # no columns: every point is visible
    rlo = np.zeros(m, dtype=np.int64)
    rhi = np.full(m, work_region.shape[0], dtype=np.int64)
    if spans is None:
        flat, offsets = _walk_queries(
            snapped, bx, by, start, cell, gx, gy, perm, perm, indices, indices, every,
            work_region, rlo, rhi,
        )  # fmt: skip
    else:
        flat, offsets = _walk_spans(
            snapped, bx, by, start, cell, gx, gy, perm, perm, indices, indices, every,
            work_region, rlo, rhi, spans,
        )  # fmt: skip
    if scaled:
        flat = flat * math.ldexp(1.0, exponent)
    return flat, offsets


# Inlined into its caller (the batched team's team_cells) rather than compiled as a kernel of
# its own: a kernel's compile re-optimises every kernel it calls, and this one would add a
# second pass over the whole walk to a first run (issue 15). Called from Python (the tests), it
# compiles like any other.
@njit(cache=True, inline="always")
def cells_with_views(
    points: FloatArray,
    key: IntArray,
    stamp: IntArray,
    sites: IntArray,
    view: np.ndarray,
    regions_flat: FloatArray,
    region_offsets: IntArray,
    spans: int | None,
) -> tuple[FloatArray, IntArray]:
    """Cells of many queries, each with its own region and its own view of the team.

    ``points (P, 2)`` are generators already snapped (:func:`snap_points`), ``key (P,)`` in
    ``[0, K)`` says which robot a point is and ``stamp (P,)`` when it was measured. Query ``c``
    sees point ``p`` iff ``view[c, key[p]] == stamp[p]`` (``view (C, K)`` uint8, the gossip
    ages; at most one point per key may be visible to a query, else ties between them are
    unspecified), or sees every point when ``view`` has no columns (``(C, 0)``); its own
    generator is ``points[sites[c]]``, which it must see; its convex counter-clockwise region is
    ``regions_flat[region_offsets[c] : region_offsets[c + 1]]``. ``spans`` as in
    :func:`voronoi_cells_packed`.

    Returns the cells packed as ``(flat (W, 2), offsets (C + 1,))``; cell ``c`` is bit-identical
    to ``_cell_into(visible, r, region_c, …)`` where ``visible`` are the points query ``c`` sees
    in increasing key order and ``r`` the site's position among them (distance ties and the
    coincident-sector rank go by key), i.e. the cell :func:`voronoi_cells_packed` gives for that
    team (eq. (1)) when it is snapped with the region's span. One grid over all
    ``P`` points serves every query.
    """
    n = points.shape[0]
    nq = sites.shape[0]
    nkeys = view.shape[1]
    every = nkeys == 0
    if points.ndim != 2 or points.shape[1] != 2 or key.shape[0] != n or stamp.shape[0] != n:
        raise ValueError("cells_with_views: points (P, 2), key (P,) and stamp (P,) disagree")
    if view.shape[0] != nq or region_offsets.shape[0] != nq + 1:
        raise ValueError("cells_with_views: sites (C,), view (C, K), region_offsets (C + 1,)")
    for p in range(n):
        if not every and not 0 <= key[p] < nkeys:
            raise ValueError("cells_with_views: key must lie in [0, K)")
    for c in range(nq):
        if not 0 <= region_offsets[c] <= region_offsets[c + 1] <= regions_flat.shape[0]:
            raise ValueError("cells_with_views: region_offsets must be increasing, within V")
        i = sites[c]
        if not 0 <= i < n:
            raise ValueError("cells_with_views: sites must index points")
        if not every and view[c, key[i]] != stamp[i]:
            raise ValueError("cells_with_views: a query must see its own site")
    offsets = np.zeros(nq + 1, dtype=np.int64)
    if n == 0 or nq == 0:
        return np.empty((0, 2)), offsets
    bx, by, start, perm, cell = _build_grid(points, GRID_POINTS_PER_CELL)
    gx = np.empty(n)
    gy = np.empty(n)
    gkey = np.empty(n, dtype=np.int64)
    gstamp = np.empty(n, dtype=np.int64)
    site_key = np.empty(nq, dtype=np.int64)
    for s in range(n):
        gx[s] = points[perm[s], 0]
        gy[s] = points[perm[s], 1]
        gkey[s] = key[perm[s]]
        gstamp[s] = stamp[perm[s]]
    for c in range(nq):
        site_key[c] = key[sites[c]]
    rlo = region_offsets[:-1]
    rhi = region_offsets[1:]
    if spans is None:
        return _walk_queries(
            points, bx, by, start, cell, gx, gy, gkey, gstamp, sites, site_key, view,
            regions_flat, rlo, rhi,
        )  # fmt: skip
    return _walk_spans(
        points, bx, by, start, cell, gx, gy, gkey, gstamp, sites, site_key, view, regions_flat,
        rlo, rhi, spans,
    )  # fmt: skip


@njit(cache=True, parallel=PRANGE_ONLY)
def _walk_spans(
    points: FloatArray,
    bx: FloatArray,
    by: FloatArray,
    start: IntArray,
    pcell: IntArray,
    gx: FloatArray,
    gy: FloatArray,
    gtie: IntArray,
    gstamp: IntArray,
    sites: IntArray,
    site_tie: IntArray,
    view: np.ndarray,
    regions_flat: FloatArray,
    rlo: IntArray,
    rhi: IntArray,
    spans: int,
) -> tuple[FloatArray, IntArray]:
    """:func:`_walk_queries` over up to ``spans`` contiguous spans of the queries in parallel
    threads, each of at least _SPAN_MIN queries. Compiled only for callers handed an integer
    ``spans`` (large teams; :mod:`~anchorcov.geometry._parallel`).

    A query's walk reads only shared inputs and its own scratch, so each cell is the same
    bits whichever span or thread computes it (tested against the serial walk). Spans hand
    their cells back through fixed slots of _SLOT vertices; the rare larger cell is walked
    again alone, then everything is packed in query order.
    """
    nq = sites.shape[0]
    nspan = min(max(nq // _SPAN_MIN, 1), spans)
    count = np.zeros(nq, dtype=np.int64)
    slots = np.empty((nq, _SLOT, 2))
    for k in prange(nspan):
        c0 = k * nq // nspan
        c1 = (k + 1) * nq // nspan
        flat, offsets = _walk_queries(
            points, bx, by, start, pcell, gx, gy, gtie, gstamp, sites[c0:c1], site_tie[c0:c1],
            view[c0:c1], regions_flat, rlo[c0:c1], rhi[c0:c1],
        )  # fmt: skip
        for c in range(c1 - c0):
            m = offsets[c + 1] - offsets[c]
            count[c0 + c] = m
            if m <= _SLOT:
                for v in range(m):
                    slots[c0 + c, v, 0] = flat[offsets[c] + v, 0]
                    slots[c0 + c, v, 1] = flat[offsets[c] + v, 1]
    out_offsets = np.zeros(nq + 1, dtype=np.int64)
    for c in range(nq):
        out_offsets[c + 1] = out_offsets[c] + count[c]
    out = np.empty((out_offsets[nq], 2))
    for c in range(nq):
        m = count[c]
        if m <= _SLOT:
            _copy_rows(out, out_offsets[c], slots[c], 0, m)
        else:
            flat, _ = _walk_queries(
                points, bx, by, start, pcell, gx, gy, gtie, gstamp, sites[c : c + 1],
                site_tie[c : c + 1], view[c : c + 1], regions_flat, rlo[c : c + 1],
                rhi[c : c + 1],
            )  # fmt: skip
            _copy_rows(out, out_offsets[c], flat, 0, m)
    return out, out_offsets


def checked_generators(points: ArrayLike, region: ConvexPolygon, name: str) -> FloatArray:
    """The checks of the public cell functions (``name`` is the caller): ``points`` a finite
    real ``(N, 2)`` array within 1e10 region sizes of ``region``, a :class:`ConvexPolygon`."""
    if not isinstance(region, ConvexPolygon):
        raise TypeError(
            f"{name}.region: must be a ConvexPolygon (or Square); got {type(region).__name__}"
        )
    p = points_array(points, f"{name}.points")
    check_reach(p, region.vertices, f"{name}.points")
    return p


def voronoi_cells(points: ArrayLike, region: ConvexPolygon) -> list[FloatArray]:
    """The exact bounded Voronoi cell of every point, each ``(k, 2)`` counter-clockwise.

    The cells partition ``region``: they are convex, their interiors are disjoint and their
    areas sum to the region's area. An empty cell has shape ``(0, 2)``. Cells are computed
    relative to their generator, so a vertex carries a rounding error of about ``2⁻⁵²·(D + L)``
    for a generator at distance ``D`` from a region of size ``L`` (scale-free: any region
    :class:`ConvexPolygon` accepts, ``L ∈ [1e-150, 1e150]``, gives the same relative accuracy).

    Raises ``TypeError`` unless ``points`` is an array of real numbers and ``region`` a
    :class:`ConvexPolygon`; ``ValueError`` for a shape other than ``(N, 2)``, a NaN or
    infinity, or a point farther than 1e10 region sizes from the region (its cell would be
    wrong by more than about 1e-6 of the region).
    """
    p = checked_generators(points, region, "voronoi_cells")
    n = p.shape[0]
    flat, offsets = voronoi_cells_packed(
        p, region.kernel_vertices, np.arange(n, dtype=np.int64), spans_for(n)
    )
    return unpack(flat, offsets)


def voronoi_cell(points: ArrayLike, index: int, region: ConvexPolygon) -> FloatArray:
    """The cell of ``points[index]`` alone (what one robot needs), identical to
    ``voronoi_cells(points, region)[index]``, with the same checks (and ``TypeError`` for an
    ``index`` that is not an integer)."""
    p = checked_generators(points, region, "voronoi_cell")
    index = integer(index, "voronoi_cell.index")
    if not -p.shape[0] <= index < p.shape[0]:
        raise IndexError(f"voronoi_cell: index {index} out of range for {p.shape[0]} points")
    flat, offsets = voronoi_cells_packed(
        p, region.kernel_vertices, np.array([index % p.shape[0]], dtype=np.int64), None
    )
    return flat[offsets[0] : offsets[1]].copy()

"""Communication graphs and the in-process message bus (the default transport)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit, prange

from ..agent.consensus import graph_diameter, is_connected
from ..agent.messages import AgentMessage
from ..geometry._parallel import PRANGE_ONLY, spans_for
from ..geometry.polygon import FloatArray

__all__ = [
    "GRAPHS",
    "STATIC_GRAPHS",
    "InProcessBus",
    "adjacency",
    "graph_diameter",
    "is_connected",
    "links_matrix",
    "neighbours",
]

GRAPHS = ("complete", "ring", "line", "disk")
#: The graphs that follow robot ids, not positions: the same every step.
STATIC_GRAPHS = ("complete", "ring", "line")


def neighbours(
    kind: str, positions: FloatArray, comm_range: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The chosen graph over robots in id order as CSR rows ``(indptr, indices)``: robot *i*'s
    neighbours are ``indices[indptr[i]:indptr[i + 1]]``, ascending, never *i* itself.

    ``disk`` links robots within ``comm_range`` of each other (``Δx² + Δy² ≤ range²`` in
    floating point, on true positions: it changes as they move); ``ring`` and ``line`` follow
    robot ids. Every graph is undirected.
    """
    p = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 2)
    n = p.shape[0]
    if kind == "complete":
        ids = np.arange(n, dtype=np.int64)
        indices = np.broadcast_to(ids, (n, n))[~np.eye(n, dtype=bool)]
        return np.arange(n + 1, dtype=np.int64) * (n - 1), indices
    if kind in ("ring", "line"):
        a = np.zeros((n, n), dtype=bool)
        idx = np.arange(n - 1)
        a[idx, idx + 1] = True
        if kind == "ring" and n > 2:
            a[n - 1, 0] = True
        a |= a.T
        np.fill_diagonal(a, False)
        rows, cols = np.nonzero(a)
        indptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
        return indptr, cols.astype(np.int64)
    if kind == "disk":
        if comm_range is None or not comm_range > 0:
            raise ValueError("network.range: a disk graph needs range > 0")
        return _disk_neighbours(p, float(comm_range), spans_for(n))
    raise ValueError(f"network.graph: unknown {kind!r}; allowed: {', '.join(GRAPHS)}")


def adjacency(kind: str, positions: FloatArray, comm_range: float | None = None) -> np.ndarray:
    """:func:`neighbours` as a symmetric boolean ``(N, N)`` matrix (no self loops)."""
    return links_matrix(*neighbours(kind, positions, comm_range))


def links_matrix(indptr: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """CSR rows ``(indptr, indices)`` as a boolean ``(N, N)`` matrix: ``a[i, j]`` when *j* is
    among *i*'s neighbours."""
    n = indptr.shape[0] - 1
    a = np.zeros((n, n), dtype=bool)
    a[np.repeat(np.arange(n), np.diff(indptr)), indices] = True
    return a


@njit(cache=True)
def _disk_neighbours(
    p: FloatArray, reach: float, spans: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """Disk-graph CSR rows with a grid of bins of side ≥ ``reach``: each robot is compared only
    with the robots of the 3 × 3 bins around its own, O(N + pairs) for a spread-out team.

    The robots are stored bin by bin (row-major bins, ids ascending within a bin), so the
    three bins of one bin row are one contiguous run of coordinates: the in-range test over a
    run is a branch-free, stride-1 loop that vectorises. Every row is built on its own (a pair
    is tested from both ends; ``Δx² + Δy²`` is the same bits either way), counted in one pass
    and filled in a second (:func:`_count_rows`, :func:`_fill_rows`), so rows may run in
    parallel threads (``spans`` an integer, :mod:`anchorcov.geometry._parallel`) and the result
    does not depend on their number; a last serial pass puts each row in ascending order.
    """
    n = p.shape[0]
    indptr = np.zeros(n + 1, dtype=np.int64)
    if n < 2:
        return indptr, np.zeros(0, dtype=np.int64)
    x0 = p[:, 0].min()
    y0 = p[:, 1].min()
    # Bins: enough to cover the points, at most ~2N of them so sparse teams stay O(N).
    cols = min(int((p[:, 0].max() - x0) / reach) + 1, 2 * n + 1)
    rows = min(int((p[:, 1].max() - y0) / reach) + 1, 2 * n + 1)
    side_x = max(reach, (p[:, 0].max() - x0) / cols * (1.0 + 1e-12))
    side_y = max(reach, (p[:, 1].max() - y0) / rows * (1.0 + 1e-12))
    bx = np.empty(n, dtype=np.int64)
    by = np.empty(n, dtype=np.int64)
    start = np.zeros(cols * rows + 1, dtype=np.int64)
    for i in range(n):
        bx[i] = min(int((p[i, 0] - x0) / side_x), cols - 1)
        by[i] = min(int((p[i, 1] - y0) / side_y), rows - 1)
        start[by[i] * cols + bx[i] + 1] += 1
    for b in range(cols * rows):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    sid = np.empty(n, dtype=np.int64)
    sx = np.empty(n)
    sy = np.empty(n)
    for i in range(n):
        b = by[i] * cols + bx[i]
        m = fill[b]
        sid[m] = i
        sx[m] = p[i, 0]
        sy[m] = p[i, 1]
        fill[b] += 1
    reach2 = reach * reach
    # Bins and binned robots as one tuple, the row passes' shared input.
    grid = (bx, by, start, sid, sx, sy)
    count = np.zeros(n, dtype=np.int64)
    if spans is None:
        _count_rows(p, grid, cols, rows, reach2, count, np.int64(0), np.int64(n))
    else:
        _count_rows_parallel(p, grid, cols, rows, reach2, count, spans)
    for i in range(n):
        indptr[i + 1] = indptr[i] + count[i]
    found = np.empty(indptr[n], dtype=np.int64)
    if spans is None:
        _fill_rows(p, grid, cols, rows, reach2, indptr, found, np.int64(0), np.int64(n))
    else:
        _fill_rows_parallel(p, grid, cols, rows, reach2, indptr, found, spans)
    # Ascending rows without sorting: the graph is symmetric, so its transpose is itself, and
    # transposing row by row in ascending i appends to each row j its neighbours i in order.
    fill = indptr[:-1].copy()
    indices = np.empty(indptr[n], dtype=np.int64)
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            j = found[k]
            indices[fill[j]] = i
            fill[j] += 1
    return indptr, indices


# A span of rows run in a thread has at least this many.
_ROWS_MIN = 64


@njit(cache=True)
def _count_rows(
    p: FloatArray, grid: tuple, cols: int, rows: int, reach2: float, count: np.ndarray,
    i0: int, i1: int,
) -> None:  # fmt: skip
    """``count[i]``: robot *i*'s neighbours, for rows ``i0 … i1 − 1``."""
    bx, by, start, sid, sx, sy = grid
    for i in range(i0, i1):
        xi = p[i, 0]
        yi = p[i, 1]
        c = 0
        for gy in range(max(by[i] - 1, 0), min(by[i] + 2, rows)):
            m0 = start[gy * cols + max(bx[i] - 1, 0)]
            m1 = start[gy * cols + min(bx[i] + 2, cols)]
            for m in range(m0, m1):
                dx = xi - sx[m]
                dy = yi - sy[m]
                c += int(dx * dx + dy * dy <= reach2) & int(sid[m] != i)
        count[i] = c


@njit(cache=True)
def _fill_rows(
    p: FloatArray, grid: tuple, cols: int, rows: int, reach2: float, indptr: np.ndarray,
    found: np.ndarray, i0: int, i1: int,
) -> None:  # fmt: skip
    """Rows ``i0 … i1 − 1`` of ``found``: each robot's neighbours in bin order."""
    bx, by, start, sid, sx, sy = grid
    for i in range(i0, i1):
        xi = p[i, 0]
        yi = p[i, 1]
        k = indptr[i]
        last = indptr[i + 1]
        for gy in range(max(by[i] - 1, 0), min(by[i] + 2, rows)):
            m0 = start[gy * cols + max(bx[i] - 1, 0)]
            m1 = start[gy * cols + min(bx[i] + 2, cols)]
            for m in range(m0, m1):
                dx = xi - sx[m]
                dy = yi - sy[m]
                # Branch-free append (whether a candidate is in range is unpredictable): every
                # candidate is written, and kept by advancing k. Once the row is full (the count
                # is exact) no write may reach the next row, which another thread may fill.
                ok = (dx * dx + dy * dy <= reach2) & (sid[m] != i)
                if k < last:
                    found[k] = sid[m]
                k += ok


@njit(cache=True, parallel=PRANGE_ONLY)
def _count_rows_parallel(
    p: FloatArray, grid: tuple, cols: int, rows: int, reach2: float, count: np.ndarray,
    spans: int,
) -> None:  # fmt: skip
    """:func:`_count_rows` over up to ``spans`` spans of rows, in threads."""
    n = p.shape[0]
    nspan = min(max(n // _ROWS_MIN, 1), spans)
    for k in prange(nspan):
        _count_rows(p, grid, cols, rows, reach2, count, k * n // nspan, (k + 1) * n // nspan)


@njit(cache=True, parallel=PRANGE_ONLY)
def _fill_rows_parallel(
    p: FloatArray, grid: tuple, cols: int, rows: int, reach2: float, indptr: np.ndarray,
    found: np.ndarray, spans: int,
) -> None:  # fmt: skip
    """:func:`_fill_rows` over up to ``spans`` spans of rows, in threads."""
    n = p.shape[0]
    nspan = min(max(n // _ROWS_MIN, 1), spans)
    for k in prange(nspan):
        _fill_rows(p, grid, cols, rows, reach2, indptr, found, k * n // nspan, (k + 1) * n // nspan)


class InProcessBus:
    """Delivers each robot's message to its current neighbours, dropping each link's copy with
    probability ``drop``.

    Every message crosses the same byte encoding a network transport would use: it is encoded
    once by its sender and decoded once (all receivers get the same bytes, so they would decode
    equal, immutable objects).
    """

    def __init__(self, drop: float, rng: np.random.Generator) -> None:
        self.drop = drop
        self.rng = rng
        self.sent = 0
        self.delivered = 0

    def deliver(self, messages: Sequence[AgentMessage], a: np.ndarray) -> list[list[AgentMessage]]:
        decoded = [AgentMessage.from_bytes(m.to_bytes()) for m in messages]
        links = a.copy()
        if self.drop > 0:
            links &= self.rng.random(a.shape) >= self.drop
        self.sent += int(a.sum())
        self.delivered += int(links.sum())
        # inbox[i] holds what i hears: messages from every j with a live link j → i.
        return [[decoded[j] for j in np.flatnonzero(links[:, i])] for i in range(a.shape[0])]

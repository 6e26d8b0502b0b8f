"""Multi-hop gossip of positions for a whole team, as a matrix of ages.

:meth:`~anchorcov.agent.agent.CoverageAgent.receive` keeps, per robot *j*, the freshest
relayed position it has heard (a relayed stamp replaces a held one only when newer; positions
advance one hop per step). For the team that is one matrix: ``age[i, j]`` is how many steps
old robot *i*'s freshest position of robot *j* is; since a position is identified by its
(robot, step), the offsets themselves come from a short history shared by all
(:func:`fresh_points`). ``tests/test_team.py`` checks the two against each other.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..geometry._parallel import PRANGE_ONLY
from ..geometry.polygon import FloatArray, IntArray

__all__ = ["fresh_points", "gossip_ages"]


@njit(cache=True)
def gossip_ages(
    age: np.ndarray,
    indptr: IntArray,
    indices: IntArray,
    cap: int,
    out: np.ndarray,
    spans: int | None,
) -> None:
    """One step of the relayed-position gossip as ages: ``age[i, j]`` is how many steps old
    the freshest position of robot *j* that robot *i* holds is (``cap = max_age + 1``: unknown,
    or too old to be used). A robot hears itself and its neighbours now (age 0); any other
    entry is the freshest of its own and of its neighbours' previous entries, one step older:
    ``1 + min(age[i, j], min_k age[k, j])``, exactly ``CoverageAgent.receive``'s rule (keep a
    relayed stamp only when newer) in the age domain; neighbours as CSR rows. ``spans``: None
    merges the rows in one loop, an integer in up to that many spans of rows in parallel
    threads (:mod:`anchorcov.geometry._parallel`; rows are independent, so the same bits)."""
    n = age.shape[0]
    if spans is None:
        _merge_rows(age, indptr, indices, cap, out, np.int64(0), np.int64(n))
        return
    _merge_rows_parallel(age, indptr, indices, cap, out, spans)


@njit(cache=True, parallel=PRANGE_ONLY)
def _merge_rows_parallel(
    age: np.ndarray, indptr: IntArray, indices: IntArray, cap: int, out: np.ndarray, spans: int
) -> None:
    """:func:`_merge_rows` over up to ``spans`` contiguous spans of rows, in threads: each span
    writes only its own rows."""
    n = age.shape[0]
    nspan = min(max(n // _ROWS_MIN, 1), spans)
    for k in prange(nspan):
        _merge_rows(age, indptr, indices, cap, out, k * n // nspan, (k + 1) * n // nspan)


@njit(cache=True)
def _merge_rows(
    age: np.ndarray, indptr: IntArray, indices: IntArray, cap: int, out: np.ndarray, i0: int,
    i1: int,
) -> None:  # fmt: skip
    """:func:`gossip_ages` for rows ``i0 … i1 − 1``."""
    n = age.shape[0]
    for i in range(i0, i1):
        # The running minimum is kept in the output row itself (same narrow dtype as the ages,
        # cap + 1 still fits), so the min loops vectorise and nothing is allocated per row.
        row = age[i]
        dst = out[i]
        for j in range(n):
            dst[j] = row[j]
        for m in range(indptr[i], indptr[i + 1]):
            src = age[indices[m]]
            for j in range(n):
                dst[j] = min(dst[j], src[j])
        for j in range(n):
            dst[j] = min(dst[j] + 1, cap)
        for m in range(indptr[i], indptr[i + 1]):
            dst[indices[m]] = 0
        dst[i] = 0


# A span of rows or columns run in a thread has at least this many (fewer are not worth a task).
_ROWS_MIN = 64


@njit(cache=True)
def _used_ages(age: np.ndarray, horizon: int, spans: int | None) -> np.ndarray:
    """``used[a, j]`` (``a ≤ horizon``): some robot holds robot *j* at age *a* (ages above
    ``horizon − 1`` all land in row ``horizon``). Columns *j* are independent: ``spans`` None
    scans them in one loop, an integer in up to that many blocks of columns in parallel
    threads, each reading its own slice of every row of ``age`` (no reduction: the same result
    for any thread count)."""
    n = age.shape[1]
    used = np.zeros((horizon + 1, n), dtype=np.bool_)
    if spans is None:
        _used_columns(age, horizon, used, np.int64(0), np.int64(n))
    else:
        _used_columns_parallel(age, horizon, used, spans)
    return used


@njit(cache=True, parallel=PRANGE_ONLY)
def _used_columns_parallel(age: np.ndarray, horizon: int, used: np.ndarray, spans: int) -> None:
    """:func:`_used_columns` over up to ``spans`` blocks of columns, in threads."""
    n = age.shape[1]
    blocks = min(max(n // _ROWS_MIN, 1), spans)
    for b in prange(blocks):
        _used_columns(age, horizon, used, b * n // blocks, (b + 1) * n // blocks)


@njit(cache=True)
def _used_columns(age: np.ndarray, horizon: int, used: np.ndarray, j0: int, j1: int) -> None:
    """:func:`_used_ages` for columns ``j0 … j1 − 1``.

    Up to 63 rows (``max_age`` ≤ 61, the default is 50) the ages a column holds are gathered as
    bits of one integer per column, ``mask |= 1 << age``: the scan over the N × N ages is then
    branch-free and vectorises, where setting ``used[age, j]`` scatters one byte per entry
    (1.25 ms against 0.29 ms for the bench team of N = 1000)."""
    if horizon > 62:
        for i in range(age.shape[0]):
            row = age[i]
            for j in range(j0, j1):
                used[min(row[j], horizon), j] = True
        return
    mask = np.zeros(j1 - j0, dtype=np.int64)
    for i in range(age.shape[0]):
        # A slice from 0, so that the loop is a plain stride-1 one that LLVM vectorises.
        row = age[i, j0:j1]
        for j in range(j1 - j0):
            a = np.int64(row[j])
            mask[j] |= np.int64(1) << (a if a < horizon else horizon)
    for j in range(j0, j1):
        bits = mask[j - j0]
        for a in range(horizon + 1):
            used[a, j] = (bits >> a) & 1 != 0


@njit(cache=True)
def fresh_points(
    age: np.ndarray, history: FloatArray, step: int, max_age: int, spans: int | None
) -> tuple[FloatArray, IntArray, IntArray]:
    """The distinct positions some robot still uses: every (robot *j*, age *a*) with
    ``a ≤ max_age`` in ``age``, by robot then age, its offset from the history (measured at
    step ``step − a``). ``spans``: the scan's threads, as :func:`gossip_ages`."""
    n = age.shape[0]
    depth = history.shape[0]
    span = min(max_age, step) + 1
    used = _used_ages(age, span, spans)
    total = 0
    for j in range(n):
        for a in range(span):
            total += used[a, j]
    points = np.empty((total, 2))
    key = np.empty(total, dtype=np.int64)
    stamp = np.empty(total, dtype=np.int64)
    m = 0
    for j in range(n):
        for a in range(span):
            if used[a, j]:
                t = (step - a) % depth
                points[m, 0] = history[t, j, 0]
                points[m, 1] = history[t, j, 1]
                key[m] = j
                stamp[m] = a
                m += 1
    return points, key, stamp

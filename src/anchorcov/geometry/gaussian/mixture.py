"""The dispatcher and the public API: moments of a normal mixture over packed convex cells.

Per cell: every non-negligible component on the fast path (:mod:`.fast`), then each whose
rounding bound exceeds its share of the budget redone by the small-cell cubature
(:mod:`.cubature`) or the accurate kernel (:mod:`.accurate`); spans of cells in parallel.
Returns the mass and first moment of eq. (4) and the cost of eq.
(2) (with its ½). The acceptance rule: docs/gaussian.md, "The dispatcher".
"""

import math

import numpy as np
from numba import njit, prange

from .._parallel import PRANGE_ONLY, spans_for
from ._common import _D_UNDERFLOW, _EPS, _upper_tail
from .accurate import _component, _scratch
from .cubature import _small_component
from .fast import _fast_component
from .whiten import _whiten_nearest, prepare_mixture

# Fast-path acceptance: the rounding bounds of the accepted components, summed, stay below
# this fraction of the cell's mixture mass, mass × diameter (first moment) and cost.
_FAST_TOL = 1e-10
# Kernel modes (``_mixture_core``): choose per component, always accurate, always fast.
MODE_AUTO = 0
MODE_ACCURATE = 1
MODE_FAST = 2
# A component whose mass bound is below this fraction of the accumulated mass is skipped.
_SKIP_RATIO = 1e-25


@njit(cache=True, error_model="numpy")
def _add(
    mass: np.ndarray,
    first: np.ndarray,
    cost: np.ndarray,
    c: int,
    w: float,
    m0: float,
    fx: float,
    fy: float,
    h: float,
) -> None:
    """Add one component's moments (m0, (fx, fy), h), weighted by w, to cell c's."""
    mass[c] += w * m0
    first[c, 0] += w * fx
    first[c, 1] += w * fy
    cost[c] += w * h


@njit(cache=True, error_model="numpy")
def _mixture_span(
    flat: np.ndarray,
    offsets: np.ndarray,
    about: np.ndarray,
    table: np.ndarray,
    mass: np.ndarray,
    first: np.ndarray,
    cost: np.ndarray,
    stats: np.ndarray,
    mode: int,
    need_cost: bool,
    c_lo: int,
    c_hi: int,
) -> None:
    """Fill (mass, first, cost) for cells ``c_lo … c_hi − 1``; ``table`` rows are from
    :func:`prepare_mixture`. Scratch is this call's own, so spans may run in parallel.

    Per cell, components are visited in decreasing order of their mass bound w·Q(d) and the
    negligible ones skipped. Each remaining one is first done on the fast path
    (:func:`_fast_component`); then every component whose rounding bound, times its
    weight, exceeds _FAST_TOL / (number done) of the cell's mixture mass (lower bound), mass ×
    diameter or cost is redone: first by the small-cell cubature :func:`_small_component`
    when it can certify the same share (MODE_AUTO only), else by the accurate kernel
    :func:`_component`. ``stats``: see :func:`mixture_moments_table`. Why these criteria:
    docs/gaussian.md, "The dispatcher".
    """
    ncomp = table.shape[0]
    # np.int64, not the literal 3: _scratch(nmax) would compile once for each (issue 15).
    nmax = np.int64(3)
    for c in range(c_lo, c_hi):
        nmax = max(nmax, offsets[c + 1] - offsets[c])
    zbuf = np.empty((ncomp, 2, nmax))
    geo = np.empty((ncomp, 6))
    # The accurate kernel's scratch, allocated when a component first needs it (rarely).
    work = np.empty((0, 0))
    brk = np.empty(0)
    sl = np.empty((0, 0))
    pan = np.empty((0, 0))
    bound = np.empty(ncomp)
    order = np.empty(ncomp, dtype=np.int64)
    res = np.empty(9)
    # Per visited component: mass, first x, first y, cost, bounds on each, fast flag.
    part = np.empty((ncomp, 9))
    for c in range(c_lo, c_hi):
        lo = offsets[c]
        hi = offsets[c + 1]
        mass[c] = 0.0
        first[c, 0] = 0.0
        first[c, 1] = 0.0
        # Centroid-only calls leave the cost NaN, so that a caller cannot mistake it for one.
        cost[c] = 0.0 if need_cost else math.nan
        if hi - lo < 3:
            continue
        nv = hi - lo
        cell = flat[lo:hi]
        x0 = 0.0
        y0 = 0.0
        xlo = math.inf
        xhi = -math.inf
        ylo = math.inf
        yhi = -math.inf
        for i in range(nv):
            x0 += cell[i, 0]
            y0 += cell[i, 1]
            xlo = min(xlo, cell[i, 0])
            xhi = max(xhi, cell[i, 0])
            ylo = min(ylo, cell[i, 1])
            yhi = max(yhi, cell[i, 1])
        x0 /= nv
        y0 /= nv
        # A lower bound on the diameter: the scale of the centroid's error target.
        diam = max(xhi - xlo, yhi - ylo)
        px = about[c, 0]
        py = about[c, 1]
        dqx = x0 - px
        dqy = y0 - py
        dq = abs(dqx) + abs(dqy)
        for k in range(ncomp):
            row = table[k, 3:]
            _whiten_nearest(cell, x0, y0, table[k, 0], table[k, 1], row, zbuf[k], geo[k])
            dk = geo[k, 4]
            bound[k] = table[k, 2] * _upper_tail(dk) if dk <= _D_UNDERFLOW else 0.0
            order[k] = k
        for i in range(1, ncomp):
            j = i
            while j > 0 and bound[order[j - 1]] < bound[order[j]]:
                order[j - 1], order[j] = order[j], order[j - 1]
                j -= 1
        # Pass 1: fast path for every component that is not negligible.
        acc = 0.0
        hacc = 0.0
        ndone = 0
        for i in range(ncomp):
            k = order[i]
            if not bound[k] > _SKIP_RATIO * acc:
                break
            ndone += 1
            if geo[k, 5] == 0.0 or not geo[k, 4] <= _D_UNDERFLOW:
                part[i, :] = 0.0
                part[i, 8] = 1.0
                continue
            ok = False
            if mode != MODE_ACCURATE:
                ok = _fast_component(zbuf[k], nv, geo[k, 2], geo[k, 3], geo[k, 4], res, need_cost)
            part[i, 8] = 1.0 if ok else 0.0
            if not ok:
                part[i, 0:8] = 0.0
                continue
            l11 = table[k, 3]
            l21 = table[k, 4]
            l22 = table[k, 5]
            m0 = res[0]
            f1 = res[1]
            f2 = res[2]
            # Back to the plane: q − q0 = L x, first about p = L F + (q0 − p) M.
            lf1 = l11 * f1
            lf2 = l21 * f1 + l22 * f2
            w = table[k, 2]
            e_m = res[6]
            e_z = res[7]
            pmx = px - table[k, 0]
            pmy = py - table[k, 1]
            e_f = (
                (abs(l11) + abs(l21) + abs(l22)) * e_z
                + (abs(pmx) + abs(pmy)) * e_m
                + 2.0 * _EPS * (abs(lf1) + abs(lf2) + dq * abs(m0))
            )
            part[i, 0] = m0
            part[i, 1] = lf1 + m0 * dqx
            part[i, 2] = lf2 + m0 * dqy
            part[i, 4] = e_m
            part[i, 5] = e_f
            part[i, 7] = w
            acc += max(w * (m0 - e_m), 0.0)
            if not need_cost:
                part[i, 3] = 0.0
                part[i, 6] = 0.0
                continue
            g11 = l11 * l11 + l21 * l21
            g12 = l21 * l22
            g22 = l22 * l22
            second = g11 * res[3] + 2.0 * g12 * res[4] + g22 * res[5]
            cross = 2.0 * (dqx * lf1 + dqy * lf2)
            dd2 = (dqx * dqx + dqy * dqy) * m0
            h = 0.5 * (second + cross + dd2)
            # First-order propagation of the bounds on M, Z and G (_fast_component) to the
            # plane, plus the rounding of the final combinations (docs/gaussian.md, "The
            # dispatcher").
            e_g = res[8]
            vx = 2.0 * dqx - (x0 - table[k, 0])
            vy = 2.0 * dqy - (y0 - table[k, 1])
            e_h = 0.5 * (
                (g11 + g22 + pmx * pmx + pmy * pmy) * e_m
                + (abs(vx * l11 + vy * l21) + abs(vy * l22)) * e_z
                + (g11 + 2.0 * abs(g12) + g22) * e_g
                + 4.0 * _EPS * (abs(second) + abs(cross) + dd2)
            )
            part[i, 3] = h
            part[i, 6] = e_h
            hacc += max(w * (h - e_h), 0.0)
        # Pass 2: keep the fast results whose bounds fit the budget; redo the rest.
        share = _FAST_TOL / max(ndone, 1)
        for i in range(ndone):
            k = order[i]
            w = table[k, 2]
            if part[i, 8] == 1.0 and geo[k, 5] != 0.0 and geo[k, 4] <= _D_UNDERFLOW:
                bad_m = not w * part[i, 4] <= share * acc
                bad_f = not w * part[i, 5] <= share * acc * diam
                bad_h = need_cost and not w * part[i, 6] <= share * hacc
                keep = mode == MODE_FAST or not (bad_m or bad_f or bad_h)
                if not keep:
                    stats[3] += bad_m
                    stats[4] += bad_f
                    stats[5] += bad_h
                if keep:
                    stats[0] += 1
                    hk = max(part[i, 3], 0.0)
                    _add(mass, first, cost, c, w, part[i, 0], part[i, 1], part[i, 2], hk)
                    continue
            elif part[i, 8] == 1.0:
                continue  # zero area or underflow: contributes exactly nothing
            stats[1] += 1
            # A rejected fast result of a small cell is first redone by cubature about its
            # vertex mean (about half the accurate kernel's time); it must meet the same share.
            if mode == MODE_AUTO and part[i, 8] == 1.0 and w > 0.0:
                tol_h = share * hacc / w if need_cost else -1.0
                if _small_component(
                    zbuf[k],
                    nv,
                    geo[k, 2],
                    geo[k, 3],
                    table[k, 3:],
                    x0 - px,
                    y0 - py,
                    share * acc / w,
                    share * acc * diam / w,
                    tol_h,
                    res,
                ):
                    stats[6] += 1
                    _add(mass, first, cost, c, w, res[0], res[1], res[2], res[3])
                    continue
            if pan.shape[0] == 0:
                work, brk, sl, pan = _scratch(nmax)
            m0, fx, fy, h = _component(
                zbuf[k], nv, geo[k], x0, y0, px, py, table[k, 3:], work, brk, sl, pan, need_cost
            )
            _add(mass, first, cost, c, w, m0, fx, fy, h)
        stats[2] += ncomp - ndone


# Spans of cells run in parallel (a caller's ``spans``, at most; docs/gaussian.md, "The
# dispatcher"), each a span of at least _SPAN_MIN cells (a span allocates its own scratch, about
# a microsecond).
_SPAN_MIN = 2


@njit(cache=True, error_model="numpy")
def _mixture_core(
    flat: np.ndarray,
    offsets: np.ndarray,
    about: np.ndarray,
    table: np.ndarray,
    mass: np.ndarray,
    first: np.ndarray,
    cost: np.ndarray,
    stats: np.ndarray,
    mode: int,
    need_cost: bool,
    spans: int | None,
) -> None:
    """:func:`_mixture_span` over every cell: in one loop (``spans`` None), or in up to
    ``spans`` contiguous spans of cells in parallel threads (:func:`_mixture_spans`, compiled
    only for callers that pass an integer; :mod:`anchorcov.geometry._parallel`).

    ``mode`` and ``need_cost`` must reach here as run-time values, never constants: numba
    would compile the whole tree below once more for every literal combination.
    """
    if spans is None:
        _mixture_span(
            flat, offsets, about, table, mass, first, cost, stats, mode, need_cost, np.int64(0),
            np.int64(offsets.shape[0] - 1),
        )  # fmt: skip
    else:
        _mixture_spans(
            flat, offsets, about, table, mass, first, cost, stats, mode, need_cost, spans
        )


@njit(cache=True, error_model="numpy", parallel=PRANGE_ONLY)
def _mixture_spans(
    flat: np.ndarray,
    offsets: np.ndarray,
    about: np.ndarray,
    table: np.ndarray,
    mass: np.ndarray,
    first: np.ndarray,
    cost: np.ndarray,
    stats: np.ndarray,
    mode: int,
    need_cost: bool,
    spans: int,
) -> None:
    """:func:`_mixture_span` over up to ``spans`` contiguous spans of cells, in threads.

    Each cell's moments depend on that cell alone and are written to its own slots, so the
    result is the same bits for any number of threads or spans (tested); ``stats`` is summed
    over the spans (see :func:`_mixture_span` for what it counts).
    """
    ncell = offsets.shape[0] - 1
    nspan = min(max(ncell // _SPAN_MIN, 1), spans)
    part = np.zeros((nspan, stats.shape[0]), dtype=stats.dtype)
    for k in prange(nspan):
        _mixture_span(
            flat,
            offsets,
            about,
            table,
            mass,
            first,
            cost,
            part[k],
            mode,
            need_cost,
            k * ncell // nspan,
            (k + 1) * ncell // nspan,
        )
    for k in range(nspan):
        for j in range(stats.shape[0]):
            stats[j] += part[k, j]


@njit(cache=True, error_model="numpy")
def mixture_moments_into(
    flat: np.ndarray,
    offsets: np.ndarray,
    about: np.ndarray,
    table: np.ndarray,
    mass: np.ndarray,
    first: np.ndarray,
    cost: np.ndarray,
    need_cost: bool = True,
    spans: int | None = None,
) -> None:
    """Fill preallocated ``mass (N,)``, ``first (N, 2)``, ``cost (N,)`` for packed cells.

    The njit entry point (callable from other numba code): ``flat (V, 2)`` float64 vertices,
    ``offsets (N + 1,)`` int64, ``about (N, 2)``, ``table`` from :func:`prepare_mixture`.
    Same definitions and accuracy as :func:`gaussian_mixture_moments` (which validates its
    input; this does not). With ``need_cost=False`` only mass and first moment are computed
    and certified (``cost`` is filled with NaN): the centroid p + first / mass is all that
    Lloyd's controller needs, and without the cost far fewer cells need the accurate kernel.
    ``spans``: None (the default) runs the cells in one loop, an integer in up to that many
    parallel spans (:func:`~anchorcov.geometry._parallel.spans_for`; the same bits).
    """
    stats = np.zeros(7, dtype=np.int64)
    # Run-time mode and flag, and a plain None, whatever the caller passed (a constant or an
    # omitted default): one signature of the kernels below (see _mixture_core).
    mode, cost_too = np.int64(MODE_AUTO), bool(need_cost)
    if spans is None:
        _mixture_core(flat, offsets, about, table, mass, first, cost, stats, mode, cost_too, None)
    else:
        _mixture_core(flat, offsets, about, table, mass, first, cost, stats, mode, cost_too, spans)


@njit(cache=True, error_model="numpy")
def mixture_centroid_moments_into(
    flat: np.ndarray,
    offsets: np.ndarray,
    about: np.ndarray,
    table: np.ndarray,
    mass: np.ndarray,
    first: np.ndarray,
    spans: int | None = None,
) -> None:
    """:func:`mixture_moments_into` with ``need_cost=False``, without a cost array."""
    cost = np.empty(mass.shape[0])
    stats = np.zeros(7, dtype=np.int64)
    mode, cost_too = np.int64(MODE_AUTO), np.bool_(False)
    if spans is None:
        _mixture_core(flat, offsets, about, table, mass, first, cost, stats, mode, cost_too, None)
    else:
        _mixture_core(flat, offsets, about, table, mass, first, cost, stats, mode, cost_too, spans)


def _check_cells(
    flat: np.ndarray, offsets: np.ndarray, about: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    flat_a = np.ascontiguousarray(flat, dtype=np.float64).reshape(-1, 2)
    off = np.ascontiguousarray(offsets, dtype=np.int64).reshape(-1)
    n = off.shape[0] - 1
    if n < 0:
        raise ValueError("gaussian_mixture_moments: offsets must have at least one entry")
    if n > 0 and (off[0] < 0 or off[-1] > flat_a.shape[0] or np.any(np.diff(off) < 0)):
        raise ValueError("gaussian_mixture_moments: offsets must be non-decreasing within flat")
    p = np.ascontiguousarray(about, dtype=np.float64).reshape(n, 2)
    return flat_a, off, p


def mixture_moments_table(
    flat: np.ndarray,
    offsets: np.ndarray,
    about: np.ndarray,
    table: np.ndarray,
    mode: int = MODE_AUTO,
    need_cost: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(mass, first, cost, stats) for a prepared ``table``; ``stats`` = (fast, redone, skipped, …).

    ``mode`` forces a path for tests and measurements: MODE_AUTO (the default choice),
    MODE_ACCURATE (always the accurate kernel) or MODE_FAST (fast path wherever it runs,
    accepted whatever its bound says: for checking the bound). ``need_cost=False``: the
    centroid-only mode of :func:`mixture_moments_into` (cost NaN). ``stats[3:6]`` count the
    redone components that failed the mass, first-moment and cost criteria, ``stats[6]`` those
    of the redone ones that the small-cell cubature certified (the rest took the accurate
    kernel).
    """
    flat_a, off, p = _check_cells(flat, offsets, about)
    n = off.shape[0] - 1
    mass = np.zeros(n)
    first = np.zeros((n, 2))
    cost = np.zeros(n)
    stats = np.zeros(7, dtype=np.int64)
    if n > 0 and table.shape[0] > 0:
        _mixture_core(
            flat_a, off, p, table, mass, first, cost, stats, int(mode), bool(need_cost),
            spans_for(n),
        )  # fmt: skip
    elif not need_cost:
        cost[:] = math.nan
    return mass, first, cost, stats


def gaussian_mixture_moments(
    flat: np.ndarray,
    offsets: np.ndarray,
    about: np.ndarray,
    means: np.ndarray,
    covs: np.ndarray,
    weights: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (mass (N,), first (N, 2), cost (N,)) of φ(q) = Σ_k w_k 𝒩(q; μ_k, Σ_k) over cells.

    ``flat (V, 2)`` holds the vertices of all cells (each convex, counter-clockwise) and cell c
    is ``flat[offsets[c]:offsets[c + 1]]``; a cell with fewer than 3 vertices is empty. With
    p_c = ``about[c]``:

    * mass_c  = ∫_{V_c} φ(q) dq,
    * first_c = ∫_{V_c} (q − p_c) φ(q) dq,
    * cost_c  = ∫_{V_c} ½‖q − p_c‖² φ(q) dq (eq. (2), with the ½).

    Empty cells give exactly 0, 0, 0; the result is never NaN or inf for finite input
    (contributions below the double range underflow to 0). Relative accuracy ≈ 10⁻¹² or better
    on mass, cost and centroid (relative to the cell's diameter); see docs/gaussian.md.
    """
    flat_a, off, p = _check_cells(flat, offsets, about)
    table = prepare_mixture(means, covs, weights)
    return mixture_moments_table(flat_a, off, p, table)[:3]


def gaussian_polygon_moments(
    vertices: np.ndarray, about: np.ndarray, mean: np.ndarray, cov: np.ndarray
) -> tuple[float, np.ndarray, float]:
    """(mass, first (2,), cost) of one convex polygon for one normalised component 𝒩(mean, cov).

    Same definitions and accuracy as :func:`gaussian_mixture_moments` with N = K = 1.
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 2)
    mass, first, cost = gaussian_mixture_moments(
        v,
        np.array([0, v.shape[0]], dtype=np.int64),
        np.asarray(about, dtype=np.float64).reshape(1, 2),
        np.asarray(mean, dtype=np.float64).reshape(1, 2),
        np.asarray(cov, dtype=np.float64).reshape(1, 2, 2),
        np.ones(1),
    )
    return float(mass[0]), first[0].copy(), float(cost[0])

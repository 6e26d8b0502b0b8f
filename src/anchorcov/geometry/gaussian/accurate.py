"""The accurate kernel: moments of one whitened cell for one normal component by trapezoids,
closed-form chord integrals and globally adaptive Gauss–Kronrod (7/15) panels, every
contribution to the mass positive (relative error ≲ 10⁻¹³ even 12σ out).

The fallback of the dispatcher (:mod:`.mixture`) for what the fast path and the small-cell
cubature cannot certify. The method, step by step: docs/gaussian.md, "The accurate kernel".
"""

import math

import numpy as np
from numba import njit

from ._common import _D_UNDERFLOW, _GL8_W, _GL8_X, _INV_SQRT_2PI, _upper_tail

# Half-width of the band |v| ≤ _V_CLIP that is integrated: 2Q(10.5) ≈ 10⁻²⁵ relative.
_V_CLIP = 10.5
# Chord moments switch from closed form to Gauss–Legendre when w·max|u| ≤ this.
_DIRECT_CHORD = 1.5
# Chords starting beyond this many σ use the stable tail recurrence.
_TAIL = 3.0
# Relative target for the Kronrod-minus-Gauss error estimates.
_TOL = 1e-13
# Most bisections per (cell, component) (the tests never need more than ~30).
_MAX_PANELS = 400
# Initial panels are at most this long in v, a and b (whitened units, inside the band), and
# at most this many per trapezoid (16 · 2 covers the band).
_INIT_PANEL = 2.0
_INIT_MAX = 16
# Smallest error target: moments below ~10⁻²⁸⁰ are only resolved to this absolute level.
_TINY = 1e-293

# Gauss–Kronrod 15-point nodes (non-negative half, descending) and weights; the 7-point Gauss
# rule uses the odd-indexed nodes (QUADPACK qk15).
_GK15_X = np.array(
    [
        0.991455371120812639206854697526329,
        0.949107912342758524526189684047851,
        0.864864423359769072789712788640926,
        0.741531185599394439863864773280788,
        0.586087235467691130294144845693013,
        0.405845151377397166906606412076961,
        0.207784955007898467600689403773245,
        0.000000000000000000000000000000000,
    ]
)
_GK15_WK = np.array(
    [
        0.022935322010529224963732008058970,
        0.063092092629978553290700663189204,
        0.104790010322250183839876322541518,
        0.140653259715525918745189590510238,
        0.169004726639267902826583426598550,
        0.190350578064785409913256402421014,
        0.204432940075298892414161999234649,
        0.209482141084727828012999174891714,
    ]
)
_GK15_WG = np.array(
    [
        0.129484966168869693270611432679082,
        0.279705391489276667901467771423780,
        0.381830050505118944950369775488975,
        0.417959183673469387755102040816327,
    ]
)


@njit(cache=True, error_model="numpy")
def _tail_moments(x: float, xm: float) -> tuple[float, float, float]:
    """∫_x^∞ (u − d)^i φ(u) du for i = 0, 1, 2 and x ≥ _TAIL, where xm = x − d.

    The scaled repeated normal integrals h_n, by their recurrence run backwards (Miller's
    algorithm: stable, every term positive; docs/gaussian.md, "The accurate kernel").
    """
    pdf = _INV_SQRT_2PI * math.exp(-0.5 * x * x)
    if pdf == 0.0:
        return 0.0, 0.0, 0.0
    n = 20 + int(450.0 / (x * x))
    hp1 = 0.0
    h = 1.0
    h1 = 0.0
    h2 = 0.0
    while n >= 1:
        hm1 = (n + 1) * hp1 + x * h
        hp1 = h
        h = hm1
        n -= 1
        if n == 2:
            h2 = h
        elif n == 1:
            h1 = h
        # Keep the unnormalised sequence in range; only ratios matter.
        if h > 1e250:
            hp1 *= 1e-250
            h *= 1e-250
            h1 *= 1e-250
            h2 *= 1e-250
    hm1 = hp1 + x * h
    # Normalise the ratios first: pdf / h_{−1} alone can underflow for a deep tail.
    big0 = pdf * (h / hm1)
    big1 = pdf * (h1 / hm1)
    big2 = pdf * (h2 / hm1)
    return big0, big1 + xm * big0, 2.0 * big2 + xm * (2.0 * big1 + xm * big0)


@njit(cache=True, error_model="numpy")
def _tail_chord(x: float, xm: float, y: float, ym: float) -> tuple[float, float, float]:
    """:func:`_tail_moments` at x minus at y (x < y; xm, ym their offsets)."""
    p0, p1, p2 = _tail_moments(x, xm)
    q0, q1, q2 = _tail_moments(y, ym)
    return p0 - q0, p1 - q1, p2 - q2


@njit(cache=True, error_model="numpy")
def _chord_moments(alpha: float, w: float, d: float) -> tuple[float, float, float]:
    """∫ (u − d)^i φ(u) du, i = 0, 1, 2, over u ∈ [d + alpha, d + alpha + w]."""
    a = d + alpha
    b = a + w
    if w * max(abs(a), abs(b)) <= _DIRECT_CHORD:
        # Short chord: any closed form would cancel; the integrand is nearly constant.
        h = 0.5 * w
        j0 = 0.0
        j1 = 0.0
        j2 = 0.0
        for k in range(8):
            t = alpha + h * (1.0 + _GL8_X[k])
            u = d + t
            f = _GL8_W[k] * math.exp(-0.5 * u * u)
            j0 += f
            j1 += f * t
            j2 += f * t * t
        s = h * _INV_SQRT_2PI
        return j0 * s, j1 * s, j2 * s
    if a >= _TAIL:
        # Tail chord (every chord of a cell beyond 3σ): a difference of positive tails in
        # which the far one is at most about half the near one, the chord not being short.
        return _tail_chord(a, alpha, b, alpha + w)
    if b <= -_TAIL:
        # Mirror image of the above (u → −u, offset −d): the odd moment changes sign.
        j0, j1, j2 = _tail_chord(-b, -(alpha + w), -a, -alpha)
        return j0, -j1, j2
    # Chord reaching within 3σ of the mode: here d < 3 and the closed forms lose at most
    # about one digit.
    if a >= 0.0:
        j0 = _upper_tail(a) - _upper_tail(b)
    elif b <= 0.0:
        j0 = _upper_tail(-b) - _upper_tail(-a)
    else:
        j0 = 1.0 - _upper_tail(-a) - _upper_tail(b)
    pa = _INV_SQRT_2PI * math.exp(-0.5 * a * a)
    pb = _INV_SQRT_2PI * math.exp(-0.5 * b * b)
    j1 = pa - pb - d * j0
    j2 = j0 + alpha * pa - (alpha + w) * pb - d * j1
    return j0, j1, j2


@njit(cache=True, error_model="numpy")
def _panel(sl: np.ndarray, d: float, out: np.ndarray) -> None:
    """GK15 over τ ∈ [out[1], out[2]] of trapezoid ``sl``; fills out[3:9] and out[9:12].

    The trapezoid (v0, dv, a0, da, w0, dw) is v = v0 + τ dv, chord u − d ∈ [a0 + τ da,
    a0 + τ da + w0 + τ dw], τ ∈ [0, 1]. out[3:9] = (M, Mu, Mv, Muu, Muv, Mvv) about
    (u, v) = (d, 0) in the rotated whitened frame (K15); out[9:12] the |K15 − G7| of the
    mass, first and second moments.
    """
    v0 = sl[0]
    dv = sl[1]
    a0 = sl[2]
    da = sl[3]
    w0 = sl[4]
    dw = sl[5]
    c = 0.5 * (out[1] + out[2])
    h = 0.5 * (out[2] - out[1])
    k0 = k1 = k2 = k3 = k4 = k5 = 0.0
    g0 = g1 = g2 = g3 = g4 = g5 = 0.0
    for j in range(15):
        # Nodes c ± h x_i; the 7 Gauss nodes are the odd-indexed ones and the centre.
        idx = j if j < 8 else j - 8
        x = _GK15_X[idx] if j < 8 else -_GK15_X[idx]
        wk = _GK15_WK[idx]
        tau = c + h * x
        v = v0 + tau * dv
        j0, j1, j2 = _chord_moments(a0 + tau * da, max(w0 + tau * dw, 0.0), d)
        pv = _INV_SQRT_2PI * math.exp(-0.5 * v * v)
        f0 = pv * j0
        f1 = pv * j1
        f2 = pv * v * j0
        f3 = pv * j2
        f4 = pv * v * j1
        f5 = pv * v * v * j0
        k0 += wk * f0
        k1 += wk * f1
        k2 += wk * f2
        k3 += wk * f3
        k4 += wk * f4
        k5 += wk * f5
        if idx % 2 == 1:
            wg = _GK15_WG[idx // 2]
            g0 += wg * f0
            g1 += wg * f1
            g2 += wg * f2
            g3 += wg * f3
            g4 += wg * f4
            g5 += wg * f5
    s = h * dv
    out[3] = k0 * s
    out[4] = k1 * s
    out[5] = k2 * s
    out[6] = k3 * s
    out[7] = k4 * s
    out[8] = k5 * s
    out[9] = abs(k0 - g0) * s
    out[10] = (abs(k1 - g1) + abs(k2 - g2)) * s
    out[11] = (abs(k3 - g3) + abs(k4 - g4) + abs(k5 - g5)) * s


@njit(cache=True, error_model="numpy")
def _chain(work: np.ndarray, row: int, n: int, start: int, stop: int, step: int) -> int:
    """Copy the vertex chain start → stop (index step ±1) of work[2:4] into work[row:row+2].

    Heights are clamped to be non-decreasing, so rounding cannot make a convex chain dip.
    """
    m = 0
    i = start
    while True:
        work[row, m] = work[2, i]
        work[row + 1, m] = work[3, i] if m == 0 else max(work[3, i], work[row + 1, m - 1])
        m += 1
        if i == stop:
            return m
        i += step
        if i == n:
            i = 0
        elif i < 0:
            i = n - 1


@njit(cache=True, error_model="numpy")
def _build_slices(work: np.ndarray, n: int, brk: np.ndarray, sl: np.ndarray) -> int:
    """Cut the convex polygon (u, v) = work[2:4, :n] at its vertex heights into trapezoids.

    Row s of ``sl`` gets (v0, dv, a0, da, w0, dw): heights v0 … v0 + dv, left chord end
    a0 + τ da and width w0 + τ dw for τ ∈ [0, 1]. Returns the number of trapezoids. Either
    orientation works: the two chains from the lowest to the highest vertex are merged.
    """
    v = work[3]
    # Run-time integers, not literals: each literal combination is a signature of _chain.
    imin = np.int64(0)
    imax = np.int64(0)
    for i in range(1, n):
        if v[i] < v[imin]:
            imin = i
        if v[i] > v[imax]:
            imax = i
    if not v[imax] > v[imin]:
        return 0
    na = _chain(work, np.int64(4), n, imin, imax, np.int64(1))
    nb = _chain(work, np.int64(6), n, imin, imax, np.int64(-1))
    au = work[4]
    av = work[5]
    bu = work[6]
    bv = work[7]
    ia = 0
    ib = 0
    nk = 0
    while ia < na or ib < nb:
        if ib >= nb or (ia < na and av[ia] <= bv[ib]):
            brk[nk] = av[ia]
            ia += 1
        else:
            brk[nk] = bv[ib]
            ib += 1
        nk += 1
    ns = 0
    ja = 0
    jb = 0
    for k in range(nk - 1):
        lo = brk[k]
        hi = brk[k + 1]
        if not hi > lo:
            continue
        while av[ja + 1] <= lo:
            ja += 1
        while bv[jb + 1] <= lo:
            jb += 1
        # Over [lo, hi] each chain is one straight edge: interpolate it at both ends.
        fa = 1.0 / (av[ja + 1] - av[ja])
        dua = au[ja + 1] - au[ja]
        ua0 = au[ja] + min(max((lo - av[ja]) * fa, 0.0), 1.0) * dua
        ua1 = au[ja] + min(max((hi - av[ja]) * fa, 0.0), 1.0) * dua
        fb = 1.0 / (bv[jb + 1] - bv[jb])
        dub = bu[jb + 1] - bu[jb]
        ub0 = bu[jb] + min(max((lo - bv[jb]) * fb, 0.0), 1.0) * dub
        ub1 = bu[jb] + min(max((hi - bv[jb]) * fb, 0.0), 1.0) * dub
        if ua0 + ua1 <= ub0 + ub1:
            l0, l1, r0, r1 = ua0, ua1, ub0, ub1
        else:
            l0, l1, r0, r1 = ub0, ub1, ua0, ua1
        w0 = max(r0 - l0, 0.0)
        sl[ns, 0] = lo
        sl[ns, 1] = hi - lo
        sl[ns, 2] = l0
        sl[ns, 3] = l1 - l0
        sl[ns, 4] = w0
        sl[ns, 5] = max(r1 - l1, 0.0) - w0
        ns += 1
    return ns


@njit(cache=True, error_model="numpy")
def _overlap(x0: float, x1: float, lo: float, hi: float) -> float:
    """Length of [min(x0, x1), max(x0, x1)] ∩ [lo, hi]."""
    return max(0.0, min(max(x0, x1), hi) - max(min(x0, x1), lo))


@njit(cache=True, error_model="numpy")
def _component(
    z: np.ndarray,
    n: int,
    geo: np.ndarray,
    x0: float,
    y0: float,
    px: float,
    py: float,
    wh: np.ndarray,
    work: np.ndarray,
    brk: np.ndarray,
    sl: np.ndarray,
    pan: np.ndarray,
    need_cost: bool = True,
) -> tuple[float, float, float, float]:
    """(mass, first x, first y, cost) of one cell for one normalised component, about p.

    With ``need_cost`` False the refinement stops on the mass and first-moment targets alone
    (the returned cost is then only as accurate as those panels make it).

    z[:, :n] and geo are the whitened cell and its nearest point from :func:`_whiten_nearest`
    (relative to the cell's vertex mean (x0, y0)). ``pan`` rows are panels: (trapezoid, τ0,
    τ1, six K15 moments, three error estimates).
    """
    ncx = geo[0]
    ncy = geo[1]
    ox = geo[2]
    oy = geo[3]
    d = geo[4]
    if geo[5] == 0.0 or not d <= _D_UNDERFLOW:
        return 0.0, 0.0, 0.0, 0.0
    # Frame: u along mean → c (any frame when the mean is inside), origin at c.
    nx = 1.0
    ny = 0.0
    if d > 0.0:
        nx = ncx - ox
        ny = ncy - oy
        nrm = math.sqrt(nx * nx + ny * ny)
        nx /= nrm
        ny /= nrm
    hu_lo = math.inf
    hu_hi = -math.inf
    hv_lo = math.inf
    hv_hi = -math.inf
    for i in range(n):
        ex = z[0, i] - ncx
        ey = z[1, i] - ncy
        ru = nx * ex + ny * ey
        rv = nx * ey - ny * ex
        work[2, i] = ru
        work[3, i] = rv
        hu_lo = min(hu_lo, ru)
        hu_hi = max(hu_hi, ru)
        hv_lo = min(hv_lo, rv)
        hv_hi = max(hv_hi, rv)
    # First moments about c can be ~0 by symmetry; their error target is then measured against
    # mass × diameter / 10, the scale on which the centroid is judged.
    ell = 0.1 * math.hypot(hu_hi - hu_lo, hv_hi - hv_lo)
    ns = _build_slices(work, n, brk, sl)

    # Initial panels: each trapezoid clipped to the band |v| ≤ _V_CLIP and cut so that no
    # panel sweeps more than _INIT_PANEL in v or in a chord end within the u range that
    # matters (|u| ≤ 10.5 about the mean, or the first e^{−55} of decay beyond d).
    u_hi = math.sqrt(d * d + _V_CLIP * _V_CLIP) - d
    u_lo = -_V_CLIP - d
    npan = 0
    for s in range(ns):
        v0 = sl[s, 0]
        dv = sl[s, 1]
        t_lo = min(max((-_V_CLIP - v0) / dv, 0.0), 1.0)
        t_hi = min(max((_V_CLIP - v0) / dv, 0.0), 1.0)
        if not t_hi > t_lo:
            continue
        if t_lo > 0.0 or t_hi < 1.0:
            # Re-parametrise the trapezoid over its clipped part, so that τ ∈ [0, 1] spans at
            # most the band: panel widths of a huge trapezoid would otherwise be differences
            # of nearly equal τ and lose digits.
            v_lo = -_V_CLIP if t_lo > 0.0 else v0
            v_hi = _V_CLIP if t_hi < 1.0 else v0 + dv
            a_lo = sl[s, 2] + t_lo * sl[s, 3]
            a_hi = sl[s, 2] + t_hi * sl[s, 3]
            w_lo = max(sl[s, 4] + t_lo * sl[s, 5], 0.0)
            w_hi = max(sl[s, 4] + t_hi * sl[s, 5], 0.0)
            sl[s, 0] = v_lo
            sl[s, 1] = v_hi - v_lo
            sl[s, 2] = a_lo
            sl[s, 3] = a_hi - a_lo
            sl[s, 4] = w_lo
            sl[s, 5] = w_hi - w_lo
        a_s = sl[s, 2]
        a_e = sl[s, 2] + sl[s, 3]
        b_s = a_s + sl[s, 4]
        b_e = a_e + sl[s, 4] + sl[s, 5]
        sweep = max(sl[s, 1], _overlap(a_s, a_e, u_lo, u_hi), _overlap(b_s, b_e, u_lo, u_hi))
        m = min(max(int(math.ceil(sweep / _INIT_PANEL)), 1), _INIT_MAX)
        for q in range(m):
            pan[npan, 0] = s
            pan[npan, 1] = q / m
            pan[npan, 2] = (q + 1) / m
            npan += 1
    for i in range(npan):
        _panel(sl[int(pan[i, 0])], d, pan[i])
    if npan == 0:
        return 0.0, 0.0, 0.0, 0.0

    # Globally adaptive refinement: bisect the panel with the largest normalised error until
    # the summed estimates for mass, first and second moments all meet the tolerance.
    limit = min(pan.shape[0], npan + _MAX_PANELS)
    while npan < limit:
        t0 = 0.0
        t1 = 0.0
        t2 = 0.0
        e0 = 0.0
        e1 = 0.0
        e2 = 0.0
        for i in range(npan):
            t0 += pan[i, 3]
            t1 += abs(pan[i, 4]) + abs(pan[i, 5])
            t2 += pan[i, 6] + pan[i, 8]
            e0 += pan[i, 9]
            e1 += pan[i, 10]
            e2 += pan[i, 11]
        # Floors keep the targets positive when the totals are denormal (mass < 10⁻²⁸⁰).
        s0 = max(_TOL * t0, _TINY)
        s1 = max(_TOL * (t1 + t0 * ell), _TINY)
        s2 = max(_TOL * t2, _TINY)
        if not need_cost:
            e2 = 0.0
        if not (e0 > s0 or e1 > s1 or e2 > s2):
            break
        c2 = 1.0 / s2 if need_cost else 0.0
        worst = 0
        wmax = -1.0
        for i in range(npan):
            r = pan[i, 9] / s0 + pan[i, 10] / s1 + pan[i, 11] * c2
            if r > wmax:
                wmax = r
                worst = i
        ta = pan[worst, 1]
        tb = pan[worst, 2]
        tm = 0.5 * (ta + tb)
        if not (ta < tm < tb):
            break
        pan[npan, 0] = pan[worst, 0]
        pan[npan, 1] = tm
        pan[npan, 2] = tb
        pan[worst, 2] = tm
        row = sl[int(pan[worst, 0])]
        _panel(row, d, pan[worst])
        _panel(row, d, pan[npan])
        npan += 1

    m0 = 0.0
    mu = 0.0
    mv = 0.0
    muu = 0.0
    muv = 0.0
    mvv = 0.0
    for i in range(npan):
        m0 += pan[i, 3]
        mu += pan[i, 4]
        mv += pan[i, 5]
        muu += pan[i, 6]
        muv += pan[i, 7]
        mvv += pan[i, 8]

    # Back to the plane: q − c = A (u, v) with A = L R, R = [n, n⊥].
    l11 = wh[0]
    l21 = wh[1]
    l22 = wh[2]
    a11 = l11 * nx
    a12 = -l11 * ny
    a21 = l21 * nx + l22 * ny
    a22 = l22 * nx - l21 * ny
    fx = a11 * mu + a12 * mv
    fy = a21 * mu + a22 * mv
    second = (
        (a11 * a11 + a21 * a21) * muu
        + 2.0 * (a11 * a12 + a21 * a22) * muv
        + (a12 * a12 + a22 * a22) * mvv
    )
    # c − p, taken from the cell's own vertex mean so that nothing large cancels.
    dqx = (x0 - px) + l11 * ncx
    dqy = (y0 - py) + l21 * ncx + l22 * ncy
    cost = 0.5 * (second + 2.0 * (dqx * fx + dqy * fy) + (dqx * dqx + dqy * dqy) * m0)
    return m0, fx + m0 * dqx, fy + m0 * dqy, max(cost, 0.0)


@njit(cache=True, error_model="numpy")
def _scratch(nmax: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(work, brk, sl, pan) for :func:`_component` on cells of at most ``nmax`` vertices."""
    work = np.empty((8, nmax + 1))
    brk = np.empty(2 * nmax + 2)
    sl = np.empty((2 * nmax + 2, 6))
    pan = np.empty((_INIT_MAX * (2 * nmax + 2) + _MAX_PANELS, 12))
    return work, brk, sl, pan

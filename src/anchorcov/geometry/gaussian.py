"""Moments of a bivariate normal mixture over convex polygons, to machine precision.

For a density φ(q) = Σ_k w_k 𝒩(q; μ_k, Σ_k) and a convex cell V with reference point p this
module returns the integrals that Lloyd's algorithm needs: the mass and first moment of eq.
``eq:centroid`` (centroid = p + first / mass) and the locational cost of eq.
``tarditionalLLoydCost`` (with its ½):

    M = ∫_V φ,   F = ∫_V (q − p) φ,   H = ∫_V ½‖q − p‖² φ.

Nothing is rasterised or sampled; per (cell, component):

1. **Whitening.** With Σ = L Lᵀ, z = L⁻¹(q − μ) maps 𝒩(μ, Σ) dq to the standard normal
   φ(z₁)φ(z₂) dz, keeps the cell a convex polygon and maps moments back linearly. L and L⁻¹
   come from a 40-digit Cholesky factorisation and vertices are whitened *relative to the
   cell's vertex mean* in double-double arithmetic, so neither a correlated Σ (whose whitening
   cancels in plain doubles) nor a 10⁻⁴σ cell far from the mean loses digits here.
2. **A local frame.** φ(z₁)φ(z₂) is rotation invariant, so the cell is turned until the u axis
   points from the mean to c, the point of the cell nearest the mean (c is the mean itself
   when the cell contains it). The cell then lies in the half-plane u ≥ d = |c|, so on the
   line v = const the density is at most e^{−v²/2} times its peak and only the band
   |v| ≤ 10.5 is integrated (outside it the density is below e^{−55} of its peak, which a
   convex cell cannot make up for in area). Moments are accumulated
   about c, next to the mass, so the shift to "about p" does not cancel even 12σ out.
3. **Trapezoids and chords.** The cell is cut at its vertex heights into trapezoids whose
   chord at height v is u ∈ [a(v), a(v) + w(v)], a and w linear. The u-integrals of
   (u − d)^i φ(u), i ≤ 2, over the *whole* chord are closed form, in one of three ways chosen
   so that nothing cancels: a chord that is short in the Gaussian's own scale
   (w·max|u| ≤ 1.5) uses 8-point Gauss–Legendre (error < 10⁻¹⁸ since log φ varies by ≤ 1.5
   along it); a chord beyond 3σ uses ∫_x^∞ (u − d)^i φ from the stable backward recurrence of
   the repeated normal integrals (the textbook φ − xQ loses x⁴ε); a chord near the mode uses
   Φ differences taken from erfc tails on the far side of the mode.
4. **The remaining 1-D integral** over v of φ(v)·v^j·(chord moments) is analytic on each
   trapezoid and is computed by globally adaptive Gauss–Kronrod (7/15) panels, bisecting the
   panel with the largest |K15 − G7| until the summed estimates for mass, first and second
   moments are all below 10⁻¹³ of their totals. |K15 − G7| overestimates the error of K15 by
   orders of magnitude for analytic integrands, so what is delivered is near rounding.

Every contribution to the mass (trapezoids, chords, nodes) is positive, so a cell 12σ out
(mass ≈ 10⁻³²) is as accurate as one around the mean: measured against independent references
(tests/test_gaussian.py) the relative error is ≲ 10⁻¹³, growing only as ≈ 10⁻¹⁶ × the cell's
whitened aspect ratio for slivers (their shape itself is only that well represented in
doubles). Components whose mass is provably below 10⁻²⁵ of what is already accumulated for a
cell (bound: the half-plane mass Q(d)) are skipped, and so are those that underflow (d > 38.5).
"""

import decimal
import math

import numpy as np
from numba import njit

__all__ = ["gaussian_mixture_moments", "gaussian_polygon_moments"]

_INV_SQRT_2PI = 0.3989422804014327
_INV_SQRT2 = 0.7071067811865476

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
# A component whose mass bound is below this fraction of the accumulated mass is skipped.
_SKIP_RATIO = 1e-25
# Smallest error target: moments below ~10⁻²⁸⁰ are only resolved to this absolute level.
_TINY = 1e-293
# Beyond this whitened distance the mass underflows double precision (Q(38.5) ≈ 10⁻³²⁵).
_D_UNDERFLOW = 38.5

_GL8_X, _GL8_W = np.polynomial.legendre.leggauss(8)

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
def _upper_tail(x: float) -> float:
    """Q(x) = P(X > x) for a standard normal X, relatively accurate in the upper tail."""
    return 0.5 * math.erfc(x * _INV_SQRT2)


@njit(cache=True, error_model="numpy")
def _tail_moments(x: float, xm: float) -> tuple[float, float, float]:
    """∫_x^∞ (u − d)^i φ(u) du for i = 0, 1, 2 and x ≥ _TAIL, where xm = x − d.

    Written with the scaled repeated integrals h_n = H_n / φ(x), H_n = ∫_x^∞ (u − x)^n/n! φ,
    which obey n h_n = h_{n−2} − x h_{n−1} (h_{−1} = 1). Forward, that recurrence is the
    textbook formula H_1 = φ − xQ and cancels like x²; run backwards from h_N = 1, h_{N+1} = 0
    and normalised by h_{−1} it is stable (Miller's algorithm) and every term is positive.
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
        p0, p1, p2 = _tail_moments(a, alpha)
        q0, q1, q2 = _tail_moments(b, alpha + w)
        return p0 - q0, p1 - q1, p2 - q2
    if b <= -_TAIL:
        # Mirror image of the above (u → −u, offset −d).
        p0, p1, p2 = _tail_moments(-b, -(alpha + w))
        q0, q1, q2 = _tail_moments(-a, -alpha)
        return p0 - q0, q1 - p1, p2 - q2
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
def _two_prod(a: float, b: float) -> tuple[float, float]:
    """a·b = p + e exactly (Dekker's splitting; no FMA needed)."""
    p = a * b
    t = 134217729.0 * a
    ah = t - (t - a)
    al = a - ah
    t = 134217729.0 * b
    bh = t - (t - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@njit(cache=True, error_model="numpy")
def _dd_dot(
    ah: float, al: float, xh: float, xl: float, bh: float, bl: float, yh: float, yl: float
) -> float:
    """(a·x + b·y) in double-double arithmetic, rounded once to double."""
    p, e = _two_prod(ah, xh)
    q, f = _two_prod(bh, yh)
    s = p + q
    z = s - p
    g = (p - (s - z)) + (q - z)
    return s + (g + e + f + ah * xl + al * xh + bh * yl + bl * yh)


@njit(cache=True, error_model="numpy")
def _whiten(wh: np.ndarray, qx: float, qy: float, x0: float, y0: float) -> tuple[float, float]:
    """z = L⁻¹ (q − q0), accurate to a rounding of z itself however correlated Σ is.

    In plain double arithmetic the second component cancels (y-offset minus its regression on
    the x-offset) and loses a factor of the condition number of L; here q − q0 is formed
    exactly and L⁻¹ = [[w11, 0], [w21, w22]] is applied in double-double.
    """
    xh = qx - x0
    t = xh - qx
    xl = (qx - (xh - t)) - (x0 + t)
    yh = qy - y0
    t = yh - qy
    yl = (qy - (yh - t)) - (y0 + t)
    z1 = _dd_dot(wh[3], wh[4], xh, xl, 0.0, 0.0, 0.0, 0.0)
    z2 = _dd_dot(wh[5], wh[6], xh, xl, wh[7], wh[8], yh, yl)
    return z1, z2


@njit(cache=True, error_model="numpy")
def _whiten_nearest(
    cell: np.ndarray,
    x0: float,
    y0: float,
    mx: float,
    my: float,
    wh: np.ndarray,
    z: np.ndarray,
    geo: np.ndarray,
) -> None:
    """Whiten ``cell (k, 2)`` about (x0, y0) into z[0:2, :k]; find the point nearest the mean.

    Writes geo = (cx, cy, ox, oy, d, signed area): (ox, oy) is the whitened mean and (cx, cy)
    the point of the whitened cell nearest it (the mean itself when inside), both relative to
    (x0, y0); d is their distance (inf for a cell of zero area).
    """
    n = cell.shape[0]
    zx = z[0]
    zy = z[1]
    for i in range(n):
        zx[i], zy[i] = _whiten(wh, cell[i, 0], cell[i, 1], x0, y0)
    ox, oy = _whiten(wh, mx, my, x0, y0)
    area = 0.0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        area += zx[i] * zy[j] - zx[j] * zy[i]
    geo[2] = ox
    geo[3] = oy
    geo[5] = 0.5 * area
    if not area != 0.0:
        geo[0] = ox
        geo[1] = oy
        geo[4] = math.inf
        return
    sgn = 1.0 if area > 0.0 else -1.0
    inside = True
    best = math.inf
    bx = 0.0
    by = 0.0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        exx = zx[j] - zx[i]
        eyy = zy[j] - zy[i]
        rx = ox - zx[i]
        ry = oy - zy[i]
        if sgn * (exx * ry - eyy * rx) < 0.0:
            inside = False
        ee = exx * exx + eyy * eyy
        t = 0.0
        if ee > 0.0:
            t = min(max((rx * exx + ry * eyy) / ee, 0.0), 1.0)
        px = zx[i] + t * exx
        py = zy[i] + t * eyy
        dd = (px - ox) * (px - ox) + (py - oy) * (py - oy)
        if dd < best:
            best = dd
            bx = px
            by = py
    if inside:
        geo[0] = ox
        geo[1] = oy
        geo[4] = 0.0
    else:
        geo[0] = bx
        geo[1] = by
        geo[4] = math.sqrt(best)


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
    imin = 0
    imax = 0
    for i in range(1, n):
        if v[i] < v[imin]:
            imin = i
        if v[i] > v[imax]:
            imax = i
    if not v[imax] > v[imin]:
        return 0
    na = _chain(work, 4, n, imin, imax, 1)
    nb = _chain(work, 6, n, imin, imax, -1)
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
) -> tuple[float, float, float, float]:
    """(mass, first x, first y, cost) of one cell for one normalised component, about p.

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
        if not (e0 > s0 or e1 > s1 or e2 > s2):
            break
        worst = 0
        wmax = -1.0
        for i in range(npan):
            r = pan[i, 9] / s0 + pan[i, 10] / s1 + pan[i, 11] / s2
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
def _mixture_kernel(
    flat: np.ndarray,
    offsets: np.ndarray,
    about: np.ndarray,
    means: np.ndarray,
    whit: np.ndarray,
    weights: np.ndarray,
    mass: np.ndarray,
    first: np.ndarray,
    cost: np.ndarray,
) -> None:
    """Fill (mass, first, cost) for every cell; ``whit`` rows are from :func:`_whitening`."""
    ncell = offsets.shape[0] - 1
    ncomp = means.shape[0]
    nmax = 3
    for c in range(ncell):
        nmax = max(nmax, offsets[c + 1] - offsets[c])
    work = np.empty((8, nmax + 1))
    zbuf = np.empty((ncomp, 2, nmax))
    geo = np.empty((ncomp, 6))
    brk = np.empty(2 * nmax + 2)
    sl = np.empty((2 * nmax + 2, 6))
    pan = np.empty((_INIT_MAX * (2 * nmax + 2) + _MAX_PANELS, 12))
    bound = np.empty(ncomp)
    order = np.empty(ncomp, dtype=np.int64)
    for c in range(ncell):
        lo = offsets[c]
        hi = offsets[c + 1]
        mass[c] = 0.0
        first[c, 0] = 0.0
        first[c, 1] = 0.0
        cost[c] = 0.0
        if hi - lo < 3:
            continue
        cell = flat[lo:hi]
        x0 = 0.0
        y0 = 0.0
        for i in range(hi - lo):
            x0 += cell[i, 0]
            y0 += cell[i, 1]
        x0 /= hi - lo
        y0 /= hi - lo
        # Visit components in decreasing order of their mass bound w·Q(d) (the cell lies in
        # the half-plane beyond its nearest point), so negligible ones can be skipped.
        for k in range(ncomp):
            _whiten_nearest(cell, x0, y0, means[k, 0], means[k, 1], whit[k], zbuf[k], geo[k])
            dk = geo[k, 4]
            bound[k] = weights[k] * _upper_tail(dk) if dk <= _D_UNDERFLOW else 0.0
            order[k] = k
        for i in range(1, ncomp):
            j = i
            while j > 0 and bound[order[j - 1]] < bound[order[j]]:
                order[j - 1], order[j] = order[j], order[j - 1]
                j -= 1
        acc = 0.0
        for i in range(ncomp):
            k = order[i]
            if not bound[k] > _SKIP_RATIO * acc:
                break
            m0, fx, fy, h = _component(
                zbuf[k],
                hi - lo,
                geo[k],
                x0,
                y0,
                about[c, 0],
                about[c, 1],
                whit[k],
                work,
                brk,
                sl,
                pan,
            )
            wk = weights[k]
            mass[c] += wk * m0
            first[c, 0] += wk * fx
            first[c, 1] += wk * fy
            cost[c] += wk * h
            acc += wk * m0


def _whitening(cov: np.ndarray) -> np.ndarray:
    """(l11, l21, l22, w11, w11', w21, w21', w22, w22') for Σ = L Lᵀ, L⁻¹ = W = w + w'.

    L (rounded to double) maps moments back; W, kept as double-double pairs, whitens. Both
    come from a 40-digit Cholesky factorisation of the (symmetrised) Σ, so that strongly
    correlated or anisotropic covariances lose nothing to rounding in the factorisation.
    """
    with decimal.localcontext() as ctx:
        ctx.prec = 40
        s11 = decimal.Decimal(float(cov[0, 0]))
        s21 = (decimal.Decimal(float(cov[1, 0])) + decimal.Decimal(float(cov[0, 1]))) / 2
        s22 = decimal.Decimal(float(cov[1, 1]))
        if not (s11.is_finite() and s21.is_finite() and s22.is_finite() and s11 > 0):
            raise ValueError("gaussian_mixture_moments: covs must be finite positive definite")
        l11 = s11.sqrt()
        l21 = s21 / l11
        rest = s22 - l21 * l21
        if not rest > 0:
            raise ValueError("gaussian_mixture_moments: covs must be positive definite")
        l22 = rest.sqrt()
        out = [float(l11), float(l21), float(l22)]
        for x in (1 / l11, -l21 / (l11 * l22), 1 / l22):
            hi = float(x)
            out += [hi, float(x - decimal.Decimal(hi))]
    return np.array(out)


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
    * cost_c  = ∫_{V_c} ½‖q − p_c‖² φ(q) dq (eq. ``tarditionalLLoydCost``, with the ½).

    Empty cells give exactly 0, 0, 0; the result is never NaN or inf for finite input
    (contributions below the double range underflow to 0). Relative accuracy ≈ 10⁻¹³ or better
    on mass, cost and centroid (relative to the cell's diameter); see the module docstring.
    """
    flat_a = np.ascontiguousarray(flat, dtype=np.float64).reshape(-1, 2)
    off = np.ascontiguousarray(offsets, dtype=np.int64).reshape(-1)
    n = off.shape[0] - 1
    if n < 0:
        raise ValueError("gaussian_mixture_moments: offsets must have at least one entry")
    if n > 0 and (off[0] < 0 or off[-1] > flat_a.shape[0] or np.any(np.diff(off) < 0)):
        raise ValueError("gaussian_mixture_moments: offsets must be non-decreasing within flat")
    p = np.ascontiguousarray(about, dtype=np.float64).reshape(n, 2)
    mu = np.ascontiguousarray(means, dtype=np.float64).reshape(-1, 2)
    k = mu.shape[0]
    sigma = np.asarray(covs, dtype=np.float64).reshape(k, 2, 2)
    w = np.ascontiguousarray(weights, dtype=np.float64).reshape(k)
    if np.any(~(w >= 0.0)) or not np.all(np.isfinite(w)):
        raise ValueError("gaussian_mixture_moments: weights must be finite and non-negative")
    whit = np.empty((k, 9))
    for c in range(k):
        whit[c] = _whitening(sigma[c])
    mass = np.zeros(n)
    first = np.zeros((n, 2))
    cost = np.zeros(n)
    if n > 0 and k > 0:
        _mixture_kernel(flat_a, off, p, mu, whit, w, mass, first, cost)
    return mass, first, cost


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

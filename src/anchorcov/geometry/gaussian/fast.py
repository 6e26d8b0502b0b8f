"""The fast path: moments of one whitened cell for the standard normal as boundary integrals
(Green's theorem), with a bound on their rounding error that the dispatcher checks.

Short edges take 8-point Gauss–Legendre, long ones the closed forms in Φ, φ and Owen's T
(:mod:`.owen`). Derivation, panel rules and the rounding bounds: docs/gaussian.md, "The fast
path".
"""

import math

import numpy as np
from numba import njit

from ._common import _EPS, _GL8_W, _GL8_X, _INV_2PI, _INV_SQRT_2PI, _upper_tail
from .owen import _edge_t, _q_acc, _znorm1

# Panel criteria (docs/gaussian.md, "The fast path"): log-variation of φ₂ per panel and the
# distance of the poles of 1/r² from the panel in half-widths.
_LOG_VAR = 1.5
_POLE_RATIO = 4.5
# Edges covered by at most this many Gauss–Legendre panels use quadrature, longer ones the
# closed forms (Φ differences and Owen's T), which cost about two panels. Edges shorter than
# _SHORT_EDGE (whitened) take up to _QUAD_PANELS_SHORT panels: near the mean their T
# difference cancels (the fan angle is small against T), which quadrature does not.
_QUAD_PANELS = 2
_QUAD_PANELS_SHORT = 8
_SHORT_EDGE = 0.6
# No panel of _panel_end is wider than its step at s = 0, √_LOG_VAR (the pole rule only shrinks).
_MAX_PANEL = math.sqrt(_LOG_VAR) * (1.0 + 1e-12)
# Edge parts with r² > d² + _DROP_R2 are dropped (φ₂ < e^{−45} of the cell's peak).
_DROP_R2 = 90.0


@njit(cache=True, error_model="numpy")
def _panel_end(s0: float, hi: float, hh: float) -> float:
    """End of the quadrature panel that starts at s0 on an edge at squared distance hh.

    The panel keeps the log-variation of φ₂ below _LOG_VAR and its half-width below 1/_POLE_RATIO
    of the distance from the poles s = ±i·h of 1/r² (so 8-point Gauss–Legendre is exact to
    ≲ 10⁻¹⁶ relative). Returns s0 itself when no panel fits (a pole on the edge).
    """
    a0 = abs(s0)
    step = 0.5 * (math.sqrt(a0 * a0 + 4.0 * _LOG_VAR) - a0)
    s1 = min(s0 + step, hi)
    dist = s0 if s0 > 0.0 else (-s1 if s1 < 0.0 else 0.0)
    pole = math.sqrt(hh + dist * dist)
    if 0.5 * (s1 - s0) > pole / _POLE_RATIO:
        # Shrinking the panel only moves it away from the poles: still satisfied.
        s1 = s0 + 2.0 * pole / _POLE_RATIO
    return s1 if s1 > s0 else s0


@njit(cache=True, error_model="numpy")
def _add_outer(
    g11: float, g12: float, g21: float, g22: float, px: float, py: float, nx: float, ny: float
) -> tuple[float, float, float, float]:
    """g + p nᵀ, entry by entry: one edge's term of G = ∮ x_i φ₂ n_j."""
    return g11 + px * nx, g12 + px * ny, g21 + py * nx, g22 + py * ny


@njit(cache=True, error_model="numpy")
def _fast_component(
    z: np.ndarray,
    n: int,
    ox: float,
    oy: float,
    d: float,
    res: np.ndarray,
    need_cost: bool = True,
) -> bool:
    """Whitened moments of one cell for the standard normal, about the cell's vertex mean.

    ``z[0:2, :n]`` are the whitened vertices relative to the vertex mean c and (ox, oy) = −c
    the whitened mean; d is the distance from the mean to the cell (0 when inside). Fills
    ``res`` with (M, F1, F2, S11, S12, S22, eM, eZ, eG): F = ∫ x φ₂, S = ∫ x xᵀ φ₂ (x = z − c),
    and bounds on the rounding errors of the three independently summed quantities they are
    made of: M, Z = ∫ z φ₂ = −∮ φ₂ n (each component) and G = ∮ x_i φ₂ n_j (each entry).
    F = Z − cM and S = (I + c cᵀ) M − c Zᵀ + … − G are exact linear combinations of them, so
    the caller propagates the three bounds with the actual coefficients (cancellations between
    the M parts included). With ``need_cost`` False, S and eG are left 0.

    An edge that :func:`_panel_end` covers with at most _QUAD_PANELS panels is integrated by
    8-point Gauss–Legendre, longer ones by the closed forms in Φ, φ and Owen's T (per-edge
    formulas and the rounding bounds: docs/gaussian.md, "The fast path"). Always returns True
    (the signature is kept for the caller's fallback logic).
    """
    zx = z[0]
    zy = z[1]
    cx = -ox
    cy = -oy
    area2 = 0.0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        area2 += zx[i] * zy[j] - zx[j] * zy[i]
    sgn = 1.0 if area2 > 0.0 else -1.0
    r2_max = d * d + _DROP_R2
    inside = True
    msum = 0.0  # Σ fans
    mabs = 0.0  # Σ |quadrature fans| (times eta below)
    merr = 0.0  # error bounds of the closed-form fans
    gx = 0.0  # ∮ φ₂ n
    gy = 0.0
    aabs = 0.0
    aerr = 0.0
    g11 = 0.0  # ∮ x_i φ₂ n_j
    g12 = 0.0
    g21 = 0.0
    g22 = 0.0
    gabs = 0.0
    gerr = 0.0
    rr_max = 0.0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        ax = zx[i]
        ay = zy[i]
        dx = zx[j] - ax
        dy = zy[j] - ay
        ell = math.sqrt(dx * dx + dy * dy)
        if not ell > 0.0:
            continue
        tx = dx / ell
        ty = dy / ell
        # Outward normal (for either orientation) and the edge line relative to the mean.
        nx = sgn * ty
        ny = -sgn * tx
        pax = ax + cx
        pay = ay + cy
        h = nx * pax + ny * pay
        if not h > 0.0:
            inside = False
        hh = h * h
        if hh >= r2_max:
            continue
        s_a = tx * pax + ty * pay
        s_cut = math.sqrt(r2_max - hh)
        lo = max(s_a, -s_cut)
        hi = min(s_a + ell, s_cut)
        if not hi > lo:
            continue
        # Plan the panels; more than _QUAD_PANELS (or a pole on the edge): closed form.
        nq = _QUAD_PANELS_SHORT if ell <= _SHORT_EDGE else _QUAD_PANELS
        npan = 0
        s0 = lo
        if hi - lo > nq * _MAX_PANEL:
            npan = nq + 1  # longer than nq of the widest panels: the plan cannot fit
        while s0 < hi and npan <= nq:
            s1 = _panel_end(s0, hi, hh)
            if not s1 > s0:
                npan = nq + 1
                break
            npan += 1
            s0 = s1
        if npan <= nq:
            e_a = 0.0  # ∫ φ₂ ds
            e_b = 0.0  # ∫ λ φ₂ ds
            e_c = 0.0  # ∫ φ₂ / r² ds
            s0 = lo
            while s0 < hi:
                s1 = _panel_end(s0, hi, hh)
                half = 0.5 * (s1 - s0)
                mid = 0.5 * (s1 + s0)
                for k in range(8):
                    s = mid + half * _GL8_X[k]
                    r2 = hh + s * s
                    f = _GL8_W[k] * half * _INV_2PI * math.exp(-0.5 * r2)
                    e_a += f
                    e_b += f * ((s - s_a) / ell)
                    e_c += f / r2
                    rr_max = max(rr_max, r2)
                s0 = s1
            msum += h * e_c
            mabs += abs(h) * e_c
            gx += nx * e_a
            gy += ny * e_a
            aabs += e_a
            if need_cost:
                # x on the edge = a + λ Δ: ∮ x_i φ₂ n_j = Σ_e n_j (a_i e_a + Δ_i e_b).
                px = ax * e_a + dx * e_b
                py = ay * e_a + dy * e_b
                g11, g12, g21, g22 = _add_outer(g11, g12, g21, g22, px, py, nx, ny)
                gabs += (abs(ax) + abs(ay)) * e_a + (abs(dx) + abs(dy)) * e_b
            continue
        # Closed forms. Per-term relative error: erfc, Owen's T and exp (a few ulp each) at
        # arguments rounded from h and s (≲ 2 r² ulp), and the few operations combining them.
        eta_c = _EPS * (16.0 + 2.0 * (hh + max(lo * lo, hi * hi)))
        ph = _INV_SQRT_2PI * math.exp(-0.5 * hh)
        flo = _INV_SQRT_2PI * math.exp(-0.5 * lo * lo)
        fhi = _INV_SQRT_2PI * math.exp(-0.5 * hi * hi)
        # Q(|lo|) and Q(|hi|) serve the Φ difference here and the reflected Owen's T below.
        if lo >= 0.0:
            q_lo = _upper_tail(lo)
            q_hi = _upper_tail(hi)
            qa = q_lo
            qb = q_hi
            dphi = qa - qb
        elif hi <= 0.0:
            q_hi = _upper_tail(-hi)
            q_lo = _upper_tail(-lo)
            qa = q_hi
            qb = q_lo
            dphi = qa - qb
        else:
            q_lo = _upper_tail(-lo)
            q_hi = _upper_tail(hi)
            dphi = (1.0 - q_lo) - q_hi
            qa = q_lo + 1.0
            qb = q_hi
        e_a = ph * dphi
        # |s| φ(s) ε is what rounding s costs Φ(s).
        ea_err = eta_c * ph * (qa + qb + (1.0 + abs(lo)) * flo + (1.0 + abs(hi)) * fhi)
        gx += nx * e_a
        gy += ny * e_a
        aerr += ea_err
        # The fan is the angle the edge subtends at the mean (damped by e^{−r²/2}); moving the
        # edge line by δ (the rounding of h and s, ≲ 16 ε |z|) turns it by up to
        # δ (|s|+|h|)/r² per end. Unbounded (so: fallback) for an edge ending at the mean.
        r2lo = hh + lo * lo
        r2hi = hh + hi * hi
        if not (r2lo > 0.0 and r2hi > 0.0):
            merr = math.inf
        else:
            delta = 16.0 * _EPS * (abs(ax) + abs(ay) + abs(cx) + abs(cy) + abs(lo) + abs(hi))
            merr += delta * _INV_2PI * ((abs(lo) + abs(h)) / r2lo + (abs(hi) + abs(h)) / r2hi)
        if h != 0.0:
            ha = abs(h)
            qh = 0.0
            nh = 0.0
            if abs(lo) > ha or abs(hi) > ha:
                qh = _q_acc(ha)
                nh = _znorm1(ha) if ha <= 0.67 else 0.5 - qh
            tl = _edge_t(ha, lo, q_lo, qh, nh)
            tu = _edge_t(ha, hi, q_hi, qh, nh)
            msum += math.copysign(1.0, h) * (tu - tl)
            # a ∂T/∂a ≤ φ(h)/(2√(2π)) bounds the effect of rounding s/|h|.
            merr += eta_c * (abs(tl) + abs(tu)) + 4.0 * _EPS * ph
        if need_cost:
            # x on the edge = f + s t with f = h n − c the foot of the mean's perpendicular.
            s1m = ph * (flo - fhi)
            fx = h * nx - cx
            fy = h * ny - cy
            px = fx * e_a + tx * s1m
            py = fy * e_a + ty * s1m
            g11, g12, g21, g22 = _add_outer(g11, g12, g21, g22, px, py, nx, ny)
            fa = abs(fx) + abs(fy)
            gerr += fa * (ea_err + eta_c * abs(e_a)) + eta_c * 2.0 * ph * (flo + fhi)
    ind = 1.0 if inside else 0.0
    m = ind - msum
    # ∫ x φ₂ = −∮ φ₂ n − c M.
    f1 = -gx - cx * m
    f2 = -gy - cy * m
    # Per-term relative error of the quadrature terms: exp (1 ulp), r² from the rounded h and s
    # (≈ 4 r² ulp in the exponent, so 2 r² ulp in φ₂), the 8-node sums and the panel sums
    # (≲ 12 ulp together).
    eta = _EPS * (16.0 + 2.0 * rr_max)
    e_m = eta * (ind + mabs) + merr + _EPS * abs(m)
    e_z = eta * aabs + aerr
    res[0] = m
    res[1] = f1
    res[2] = f2
    res[6] = e_m
    res[7] = e_z
    if need_cost:
        res[3] = m - cx * f1 - g11
        res[5] = m - cy * f2 - g22
        res[4] = 0.5 * ((-cy * f1 - g12) + (-cx * f2 - g21))
        res[8] = eta * gabs + gerr
    else:
        res[3] = 0.0
        res[4] = 0.0
        res[5] = 0.0
        res[8] = 0.0
    return True

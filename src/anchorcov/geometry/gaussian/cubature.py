"""The small-cell cubature: moments of one cell small against 1/|o| (o the whitened mean relative
to the cell) by a 6 × 6 Gauss–Legendre rule on each fan triangle about the vertex mean, where
every term of the mass and the cost is positive, certified by a Bernstein-ellipse bound on its
truncation error (Trefethen 2008, Thm 4.5) before any node is evaluated.

The dispatcher's first redo of a rejected fast result; derivation of the bound:
docs/gaussian.md, "The small-cell cubature".
"""

import math

import numpy as np
from numba import njit

from ._common import _EPS, _INV_2PI

_LOG_2PI = 1.8378770664093453  # log 2π

# An N × N Gauss–Legendre rule on [0, 1]² per fan triangle, and the Bernstein ellipses E_ρ tried
# for its truncation bound (Trefethen 2008, Thm 4.5: ρ^(−2(N − 1)) (64/15) M / (ρ² − 1), ½ of
# that on [0, 1]; docs/gaussian.md, "The small-cell cubature").
_SC_N = 6
_SC_X, _SC_W = np.polynomial.legendre.leggauss(_SC_N)
_SC_R = 0.5 * (1.0 + _SC_X)
_SC_WR = 0.5 * _SC_W
_SC_RHO = np.array([3.0, 5.0, 8.0, 13.0, 21.0, 34.0, 55.0])
# On the image of E_ρ under t ↦ (1 + t)/2: |r| ≤ R1 (and |Re r| ≤ R1), Re r ≥ RLO, |Im r| ≤ I1.
_SC_R1 = 0.5 * (1.0 + 0.5 * (_SC_RHO + 1.0 / _SC_RHO))
_SC_RLO = 0.5 * (1.0 - 0.5 * (_SC_RHO + 1.0 / _SC_RHO))
_SC_I1 = 0.25 * (_SC_RHO - 1.0 / _SC_RHO)
_SC_LOGR1 = np.log(_SC_R1)
_SC_LOGC = np.log(0.5 * 64.0 / 15.0) - 2 * (_SC_N - 1) * np.log(_SC_RHO) - np.log(_SC_RHO**2 - 1)


@njit(cache=True, error_model="numpy")
def _fan_triangle(z: np.ndarray, n: int, i: int) -> tuple[float, float, float, float, float]:
    """Edge i of the cell (a, b) = (z[:, i], z[:, i + 1 mod n]) and the Jacobian |a × b| of its
    fan triangle (0, a, b)."""
    j = i + 1 if i + 1 < n else 0
    ax = z[0, i]
    ay = z[1, i]
    bx = z[0, j]
    by = z[1, j]
    return ax, ay, bx, by, abs(ax * by - ay * bx)


@njit(cache=True, error_model="numpy")
def _small_log_bounds(
    logj: float,
    logp_in: float,
    logp_out: float,
    bmax: float,
    gmax: float,
    b_a: float,
    b_b: float,
    dd: float,
) -> tuple[float, float, float]:
    """logs of bounds on the N × N rule's truncation error on one fan triangle, for the
    integrands J r P(x) e^(r β − r² γ/2) whose polynomial factor P has degree k = 0, 1, 2
    (mass, first moment, cost; each the best of the ellipses in _SC_RHO;
    :func:`_small_component` defines the arguments). Twice the larger of the inner and the
    outer rule's bound: derived in docs/gaussian.md, "The small-cell cubature".
    """
    b0 = math.inf
    b1 = math.inf
    b2 = math.inf
    for t in range(_SC_RHO.shape[0]):
        r1 = _SC_R1[t]
        q = 0.5 * _SC_I1[t] * _SC_I1[t]
        ex = max(0.0, b_a + _SC_RLO[t] * (b_b - b_a), b_a + r1 * (b_b - b_a))
        # Degree 0, then each degree adds one factor R1 p to both rules.
        inner = _SC_LOGC[t] + logj + _SC_LOGR1[t] + r1 * bmax + q * gmax
        outer = _SC_LOGC[t] + logj + ex + q * dd
        step_in = _SC_LOGR1[t] + logp_in
        step_out = _SC_LOGR1[t] + logp_out
        b0 = min(b0, max(inner, outer))
        b1 = min(b1, max(inner + step_in, outer + step_out))
        b2 = min(b2, max(inner + 2.0 * step_in, outer + 2.0 * step_out))
    log2 = math.log(2.0)
    return b0 + log2, b1 + log2, b2 + log2


@njit(cache=True, error_model="numpy")
def _small_component(
    z: np.ndarray,
    n: int,
    ox: float,
    oy: float,
    wh: np.ndarray,
    dqx: float,
    dqy: float,
    tol_m: float,
    tol_f: float,
    tol_h: float,
    res: np.ndarray,
) -> bool:
    """(mass, first x, first y, cost) of one cell for one normalised component, about p, by
    cubature about the cell's vertex mean; True when certified within the tolerances.

    ``z[0:2, :n]`` are the whitened vertices (a convex cell) relative to the vertex mean q0,
    (ox, oy) the whitened mean, ``wh`` the table row's whitening numbers (L in wh[0:3]) and
    dq = q0 − p, so that q − p = L z + dq. Each fan triangle (0, a, b) of an edge,
    z = r (a + u (b − a)), gets an N × N Gauss–Legendre rule (N = _SC_N) on (r, u) ∈ [0, 1]².
    ``tol_*`` are absolute bounds the results must meet (the caller's share of the cell's
    budget; tol_h < 0: no cost); truncation (:func:`_small_log_bounds`) is checked before any
    node is evaluated, and a NaN anywhere fails the check. ``res`` = (M, F1, F2, H, eM, eF,
    eH). The integrand, both bounds and why nothing cancels: docs/gaussian.md, "The small-cell
    cubature".
    """
    l11 = wh[0]
    l21 = wh[1]
    l22 = wh[2]
    half_oo = 0.5 * (ox * ox + oy * oy)
    # log of the common factor e^(−|o|²/2) / 2π, kept in the exponents so that a cell far
    # out (|o| > 37.6) does not go through a subnormal factor.
    log_e0 = -half_oo - _LOG_2PI
    dqn = math.sqrt(dqx * dqx + dqy * dqy)
    need_cost = tol_h >= 0.0
    tm = 0.0
    tf = 0.0
    th = 0.0
    kappa = 1.0
    for i in range(n):
        ax, ay, bx, by, jac = _fan_triangle(z, n, i)
        if jac == 0.0:
            continue
        kappa = max(kappa, (abs(ax * by) + abs(ay * bx)) / jac)
        dx = bx - ax
        dy = by - ay
        b_a = ox * ax + oy * ay
        b_b = ox * bx + oy * by
        bmax = max(abs(b_a), abs(b_b))
        gmax = max(ax * ax + ay * ay, bx * bx + by * by)
        la = math.hypot(l11 * ax, l21 * ax + l22 * ay)
        lb = math.hypot(l11 * bx, l21 * bx + l22 * by)
        ld = math.hypot(l11 * dx, l21 * dx + l22 * dy)
        logj = math.log(jac) + log_e0
        # |L e(u)| ≤ max(|La|, |Lb|) for real u; ≤ |La| + |u| |Ld| with |u| ≤ R1 (R1 ≥ 1 is
        # factored out in the bound) for complex u.
        lp_in = math.log(max(la, lb) + dqn)
        lp_out = math.log(la + ld + dqn)
        dd = dx * dx + dy * dy
        lm, lf, lh = _small_log_bounds(logj, lp_in, lp_out, bmax, gmax, b_a, b_b, dd)
        tm += math.exp(lm)
        # |δF_x| + |δF_y| ≤ √2 sup |v| for the first moment; ½|v|² for the cost.
        tf += math.sqrt(2.0) * math.exp(lf)
        if need_cost:
            th += 0.5 * math.exp(lh)
    if not (tm <= tol_m and tf <= tol_f and (not need_cost or th <= tol_h)):
        return False
    m = 0.0
    fx = 0.0
    fy = 0.0
    h = 0.0
    fabs = 0.0
    habs = 0.0
    xmax = 0.0
    for i in range(n):
        ax, ay, bx, by, jac = _fan_triangle(z, n, i)
        if jac == 0.0:
            continue
        dx = bx - ax
        dy = by - ay
        for ju in range(_SC_N):
            u = _SC_R[ju]
            ex = ax + u * dx
            ey = ay + u * dy
            beta = ox * ex + oy * ey
            gam = ex * ex + ey * ey
            lex = l11 * ex
            ley = l21 * ex + l22 * ey
            # |L e| before its own cancellation: the base of the rounding of v below.
            aex = abs(lex)
            aey = abs(l21 * ex) + abs(l22 * ey)
            wu = _SC_WR[ju] * jac * _INV_2PI
            for ir in range(_SC_N):
                r = _SC_R[ir]
                xmax = max(xmax, r * abs(beta) + 0.5 * r * r * gam)
                f = wu * _SC_WR[ir] * r * math.exp(r * beta - 0.5 * r * r * gam - half_oo)
                vx = r * lex + dqx
                vy = r * ley + dqy
                m += f
                fx += f * vx
                fy += f * vy
                h += f * (vx * vx + vy * vy)
                sx = r * aex + abs(dqx)
                sy = r * aey + abs(dqy)
                fabs += f * (sx + sy)
                habs += f * (sx * sx + sy * sy)
    eta = _EPS * (2.0 * _SC_N * _SC_N * n + 16.0 + 4.0 * xmax + 4.0 * half_oo + 4.0 * kappa)
    res[0] = m
    res[1] = fx
    res[2] = fy
    res[3] = 0.5 * h
    res[4] = eta * m + tm
    res[5] = eta * fabs + tf
    res[6] = (eta + 4.0 * _EPS) * 0.5 * habs + th
    return res[4] <= tol_m and res[5] <= tol_f and (not need_cost or res[6] <= tol_h)

"""The whitened frame: the prepared mixture table (each Σ's Cholesky factor L and its inverse,
in double-double arithmetic) and the whitening z = L⁻¹(q − q0) of a cell's vertices about
their mean, with the point of the whitened cell nearest the component's mean.

Every kernel starts from what this file computes; why whitening and how it keeps its digits:
docs/gaussian.md, "Whitening".
"""

import math

import numpy as np
from numba import njit

from ._dd import _dd_div, _dd_dot, _dd_mul, _dd_sqrt, _two_sum

# Columns of a prepared mixture table row: mean (2), weight, then the 9 whitening numbers
# (l11, l21, l22, w11, w11', w21, w21', w22, w22') that ``_whiten`` / ``_component`` read.
TABLE_COLS = 12


@njit(cache=True, error_model="numpy")
def _whitening_row(s11: float, s12: float, s21: float, s22: float, out: np.ndarray) -> bool:
    """(l11, l21, l22, w11, w11', w21, w21', w22, w22') for Σ = L Lᵀ, L⁻¹ = W = w + w'.

    The Cholesky factor of the symmetrised Σ in double-double arithmetic (≈ 32 digits), so
    strongly correlated or anisotropic covariances lose nothing to rounding in the
    factorisation: L rounded to double maps moments back, W (double-double pairs) whitens.
    Returns False when Σ is not positive definite.
    """
    if not (s11 > 0.0):
        return False
    # (s12 + s21) / 2 exactly as a double-double.
    bh, bl = _two_sum(s12, s21)
    bh *= 0.5
    bl *= 0.5
    l11h, l11l = _dd_sqrt(s11, 0.0)
    l21h, l21l = _dd_div(bh, bl, l11h, l11l)
    qh, ql = _dd_mul(l21h, l21l, l21h, l21l)
    rh, rl = _two_sum(s22, -qh)
    rh, rl = _two_sum(rh, rl - ql)
    if not (rh > 0.0):
        return False
    l22h, l22l = _dd_sqrt(rh, rl)
    w11h, w11l = _dd_div(1.0, 0.0, l11h, l11l)
    w22h, w22l = _dd_div(1.0, 0.0, l22h, l22l)
    ph, pl = _dd_mul(l11h, l11l, l22h, l22l)
    w21h, w21l = _dd_div(-l21h, -l21l, ph, pl)
    out[0] = l11h
    out[1] = l21h
    out[2] = l22h
    out[3] = w11h
    out[4] = w11l
    out[5] = w21h
    out[6] = w21l
    out[7] = w22h
    out[8] = w22l
    return True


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
def _prepare_table(mu: np.ndarray, sigma: np.ndarray, w: np.ndarray, table: np.ndarray) -> int:
    """Fill ``table``; returns the index of the first non-positive-definite Σ, or −1."""
    for k in range(mu.shape[0]):
        table[k, 0] = mu[k, 0]
        table[k, 1] = mu[k, 1]
        table[k, 2] = w[k]
        if not _whitening_row(
            sigma[k, 0, 0], sigma[k, 0, 1], sigma[k, 1, 0], sigma[k, 1, 1], table[k, 3:]
        ):
            return k
    return -1


def prepare_mixture(means: np.ndarray, covs: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The float64 table ``(K, 12)`` that :func:`mixture_moments_into` reads, one row a component.

    Row k is (μ_k, w_k, l11, l21, l22, w11, w11', w21, w21', w22, w22'): the Cholesky factor
    L of the symmetrised Σ_k and its inverse as double-double pairs, computed in double-double
    arithmetic (:func:`_whitening_row`). Raises ValueError (with the messages of
    :func:`gaussian_mixture_moments`) for a covariance that is not finite positive definite
    or a weight that is negative or not finite.
    """
    mu = np.ascontiguousarray(means, dtype=np.float64).reshape(-1, 2)
    k = mu.shape[0]
    sigma = np.ascontiguousarray(covs, dtype=np.float64).reshape(k, 2, 2)
    w = np.ascontiguousarray(weights, dtype=np.float64).reshape(k)
    if np.any(~(w >= 0.0)) or not np.all(np.isfinite(w)):
        raise ValueError("gaussian_mixture_moments: weights must be finite and non-negative")
    table = np.empty((k, TABLE_COLS))
    if k == 0:
        return table
    if not np.all(np.isfinite(sigma)) or np.any(~(sigma[:, 0, 0] > 0.0)):
        raise ValueError("gaussian_mixture_moments: covs must be finite positive definite")
    if _prepare_table(mu, sigma, w, table) >= 0:
        raise ValueError("gaussian_mixture_moments: covs must be positive definite")
    return table

"""Double-double arithmetic: error-free sums and products (Dekker's splitting, no FMA needed),
double-double multiply, divide and square root, and a dot product rounded once.

What the whitening (:mod:`.whiten`) needs to factor Σ and whiten a cell without the
cancellation of plain doubles, and what Owen's T (:mod:`.owen`) uses for exact squares; see
docs/gaussian.md, "Whitening".
"""

import math

from numba import njit


@njit(cache=True, error_model="numpy")
def _two_sum(a: float, b: float) -> tuple[float, float]:
    s = a + b
    z = s - a
    return s, (a - (s - z)) + (b - z)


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
def _dd_mul(ah: float, al: float, bh: float, bl: float) -> tuple[float, float]:
    p, e = _two_prod(ah, bh)
    e += ah * bl + al * bh
    return _two_sum(p, e)


@njit(cache=True, error_model="numpy")
def _dd_div(ah: float, al: float, bh: float, bl: float) -> tuple[float, float]:
    """(a / b) to ~10⁻³² relative: one Newton-style correction of the double quotient."""
    q1 = ah / bh
    ph, pl = _dd_mul(q1, 0.0, bh, bl)
    rh, rl = _two_sum(ah, -ph)
    rl += al - pl
    q2 = (rh + rl) / bh
    return _two_sum(q1, q2)


@njit(cache=True, error_model="numpy")
def _dd_sqrt(ah: float, al: float) -> tuple[float, float]:
    s = math.sqrt(ah)
    ph, pl = _two_prod(s, s)
    rh, rl = _two_sum(ah, -ph)
    rl += al - pl
    return _two_sum(s, (rh + rl) / (2.0 * s))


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

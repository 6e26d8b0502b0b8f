"""Owen's T function T(h, a) (Patefield & Tandy 2000, to ≈ 10⁻¹⁶ relative) and the accurate
normal tails it is built from, for the closed-form edge fans of the fast path (:mod:`.fast`).

Methods, regions and the reflection for |a| > 1: docs/gaussian.md, "Owen's T".
"""

import math

import numpy as np
from numba import njit

from ._common import _INV_2PI, _INV_SQRT2, _INV_SQRT_2PI
from ._dd import _dd_mul, _two_prod

_INV_SQRT2_LO = -4.833646656726463e-17  # 1/√2 − _INV_SQRT2
_INV_SQRT_PI = 0.5641895835477563

# Region boundaries in h and a and the 8 × 15 selection table of Patefield & Tandy (2000),
# zero-based: region code → (method, order). The orders are those of their extended-precision
# variant (Boost's 64-bit table), one to three terms more than the double-precision table, so
# that the truncation error stays well below the 10⁻¹⁶ of the rounding in every region.
_OT_HRANGE = np.array(
    [0.02, 0.06, 0.09, 0.125, 0.26, 0.4, 0.6, 1.6, 1.7, 2.33, 2.4, 3.36, 3.4, 4.8]
)
_OT_ARANGE = np.array([0.025, 0.09, 0.15, 0.36, 0.5, 0.9, 0.99999])
_OT_SELECT = np.array(
    [
        [0, 0, 1, 12, 12, 12, 12, 12, 12, 12, 12, 15, 15, 15, 8],
        [0, 1, 1, 2, 2, 4, 4, 13, 13, 14, 14, 15, 15, 15, 8],
        [1, 1, 2, 2, 2, 4, 4, 14, 14, 14, 14, 15, 15, 15, 9],
        [1, 1, 2, 4, 4, 4, 4, 6, 6, 15, 15, 15, 15, 15, 9],
        [1, 2, 2, 4, 4, 5, 5, 7, 7, 16, 16, 16, 11, 11, 10],
        [1, 2, 4, 4, 4, 5, 5, 7, 7, 16, 16, 16, 11, 11, 11],
        [1, 2, 3, 3, 5, 5, 7, 7, 16, 16, 16, 16, 16, 11, 11],
        [1, 2, 3, 3, 5, 5, 17, 17, 17, 17, 16, 16, 16, 11, 11],
    ],
    dtype=np.int64,
)
_OT_METHOD = np.array([1, 1, 1, 1, 1, 1, 1, 1, 2, 2, 2, 3, 4, 4, 4, 4, 5, 6], dtype=np.int64)
_OT_ORDER = np.array(
    [3, 4, 5, 6, 8, 11, 13, 19, 10, 20, 30, 20, 7, 10, 11, 23, 0, 0], dtype=np.int64
)
# T3: Chebyshev-economised coefficients of the series in h⁻² (Patefield & Tandy, double
# precision: the 31-term extended-precision set amplifies rounding ~100× in doubles at h ≈ 3.4).
_OT_C2 = np.array(
    [
        0.99999999999999987510,
        -0.99999999999988796462,
        0.99999999998290743652,
        -0.99999999896282500134,
        0.99999996660459362918,
        -0.99999933986272476760,
        0.99999125611136965852,
        -0.99991777624463387686,
        0.99942835555870132569,
        -0.99697311720723000295,
        0.98751448037275303682,
        -0.95915857980572882813,
        0.89246305511006708555,
        -0.76893425990463999675,
        0.58893528468484693250,
        -0.38380345160440256652,
        0.20317601701045299653,
        -0.82813631607004984866e-01,
        0.24167984735759576523e-01,
        -0.44676566663971825242e-02,
        0.39141169402373836468e-03,
    ]
)
# 1/j and 1/(2j − 1): the series of T1 and T4 multiply by these instead of dividing (a division
# in their recurrences costs several times a multiplication; the product adds one rounding).
_OT_INV = np.array([0.0] + [1.0 / j for j in range(1, 64)])
_OT_INV_ODD = np.array([0.0] + [1.0 / (2 * j - 1) for j in range(1, 64)])
# T5: 19-point Gauss–Legendre on [0, 1] in x² (squared nodes, weights / 2π).
_OT_PTS = np.array(
    [
        0.0016634282895983227941,
        0.014904509242697054183,
        0.04103478879005817919,
        0.079359853513391511008,
        0.1288612130237615133,
        0.18822336642448518856,
        0.25586876186122962384,
        0.32999972011807857222,
        0.40864620815774761438,
        0.48971819306044782365,
        0.57106118513245543894,
        0.6505134942981533829,
        0.72596367859928091618,
        0.79540665919549865924,
        0.85699701386308739244,
        0.90909804422384697594,
        0.95032536436570154409,
        0.97958418733152273717,
        0.99610366384229088321,
    ]
)
_OT_WTS = np.array(
    [
        0.012975111395684900835,
        0.012888764187499150078,
        0.012716644398857307844,
        0.012459897461364705691,
        0.012120231988292330388,
        0.011699908404856841158,
        0.011201723906897224448,
        0.010628993848522759853,
        0.0099855296835573320047,
        0.0092756136096132857933,
        0.0085039700881139589055,
        0.0076757344408814561254,
        0.0067964187616556459109,
        0.005871875456524750363,
        0.0049082589542498110071,
        0.0039119870792519721409,
        0.0028897090921170700834,
        0.0018483371329504443947,
        0.00079623320100438873578,
    ]
)


@njit(cache=True, error_model="numpy")
def _exp_half_sq(x: float) -> float:
    """exp(−x²/2) with x² formed exactly: plain exp(−0.5·x·x) is off by ≈ x²/2 ulp."""
    p, e = _two_prod(x, x)
    return math.exp(-0.5 * p) * (1.0 - 0.5 * e)


@njit(cache=True, error_model="numpy")
def _q_acc(x: float) -> float:
    """Q(x) = ½ erfc(x/√2) with x/√2 in double-double (erfc amplifies its rounding by 2x²/2)."""
    xh, xl = _dd_mul(x, 0.0, _INV_SQRT2, _INV_SQRT2_LO)
    q = 0.5 * math.erfc(xh)
    if xl != 0.0 and q > 0.0:
        q -= _INV_SQRT_PI * math.exp(-xh * xh) * xl
    return q


@njit(cache=True, error_model="numpy")
def _znorm1(x: float) -> float:
    """Φ(x) − ½ = ½ erf(x/√2), relatively accurate near 0."""
    return 0.5 * math.erf(x * _INV_SQRT2)


@njit(cache=True, error_model="numpy")
def _owens_t_core(h: float, a: float, ah: float, znorm1_ah: float) -> float:
    """T(h, a) for h ≥ 0, 0 ≤ a ≤ 1 (``ah`` = a·h; ``znorm1_ah`` = Φ(ah) − ½ or NaN).

    Methods of Patefield & Tandy (2000): T1 the series in a with incomplete-gamma coefficients
    (small h), T2 and T3 the series in h⁻² (large h, small a; T3 economised), T4 the series
    in a² for large h, T5 19-point Gauss–Legendre in x², T6 the expansion about a = 1.
    """
    if h == 0.0:
        return math.atan(a) * _INV_2PI
    if a == 0.0:
        return 0.0
    if a == 1.0:
        return 0.5 * _q_acc(-h) * _q_acc(h)
    ih = 14
    for i in range(14):
        if h <= _OT_HRANGE[i]:
            ih = i
            break
    ia = 7
    for i in range(7):
        if a <= _OT_ARANGE[i]:
            ia = i
            break
    code = _OT_SELECT[ia, ih]
    meth = _OT_METHOD[code]
    m = _OT_ORDER[code]
    if meth == 1:
        hs = -0.5 * h * h
        dhs = math.exp(hs)
        a2 = a * a
        j = 1
        aj = a * _INV_2PI
        dj = math.expm1(hs)
        gj = hs * dhs
        val = math.atan(a) * _INV_2PI
        while True:
            val += dj * aj * _OT_INV_ODD[j]
            if m <= j:
                return val
            j += 1
            aj *= a2
            dj = gj - dj
            gj *= hs * _OT_INV[j]
    if meth == 2 or meth == 3:
        if not znorm1_ah == znorm1_ah:
            znorm1_ah = _znorm1(ah)
        hs = h * h
        a2 = a * a
        y = 1.0 / hs
        vi = a * _exp_half_sq(ah) * _INV_SQRT_2PI
        z = znorm1_ah / h
        val = 0.0
        if meth == 2:
            maxii = m + m + 1
            ii = 1
            while True:
                val += z
                if maxii <= ii:
                    return val * _exp_half_sq(h) * _INV_SQRT_2PI
                z = y * (vi - ii * z)
                vi *= -a2
                ii += 2
        ii = 1.0
        for i in range(_OT_C2.shape[0]):
            val += z * _OT_C2[i]
            z = y * (ii * z - vi)
            vi *= a2
            ii += 2.0
        return val * _exp_half_sq(h) * _INV_SQRT_2PI
    if meth == 4:
        maxii = m + m + 1
        hs = h * h
        a2 = -a * a
        ii = 1
        ai = a * _exp_half_sq(h) * _exp_half_sq(a * h) * _INV_2PI
        yi = 1.0
        val = 0.0
        while True:
            val += ai * yi
            if maxii <= ii:
                return val
            ii += 2
            yi = (1.0 - hs * yi) * _OT_INV[ii]
            ai *= a2
    if meth == 5:
        a2 = a * a
        hs = -0.5 * h * h
        val = 0.0
        for i in range(_OT_PTS.shape[0]):
            r = 1.0 + a2 * _OT_PTS[i]
            val += _OT_WTS[i] * math.exp(hs * r) / r
        return val * a
    normh = _q_acc(h)
    y = 1.0 - a
    r = math.atan2(y, 1.0 + a)
    val = 0.5 * normh * (1.0 - normh)
    if r != 0.0:
        val -= r * math.exp(-0.5 * y * h * h / r) * _INV_2PI
    return val


@njit(cache=True, error_model="numpy")
def owens_t(h: float, a: float) -> float:
    """Owen's T function T(h, a) = (1/2π) ∫₀^a exp(−h²(1 + x²)/2) / (1 + x²) dx.

    Even in h, odd in a; for |a| > 1 the reflection (Owen 1956, eq. 2.3)
    T(h, a) = ½Q(h) + ½Q(ah) − Q(h)Q(ah) − T(ah, 1/a) (h, a ≥ 0, Q the upper tail; written
    with Φ − ½ for small h) reduces to 0 ≤ a ≤ 1. Relative accuracy ≈ 10⁻¹⁶ (tested against
    mpmath over h ∈ [0, 38], a ∈ [10⁻⁸, 10⁸]).
    """
    h = abs(h)
    fa = abs(a)
    if not fa > 1.0:
        val = _owens_t_core(h, fa, fa * h, math.nan)
    elif fa == math.inf:
        val = 0.5 * _q_acc(h)
    else:
        fah = fa * h
        if h <= 0.67:
            nh = _znorm1(h)
            val = 0.25 - nh * _znorm1(fah) - _owens_t_core(fah, 1.0 / fa, h, nh)
        else:
            qh = _q_acc(h)
            qah = _q_acc(fah)
            val = 0.5 * (qh + qah) - qh * qah - _owens_t_core(fah, 1.0 / fa, h, 0.5 - qh)
    return -val if a < 0.0 else val


@njit(cache=True, error_model="numpy")
def _edge_t(h: float, x: float, qx: float, qh: float, nh: float) -> float:
    """Owen's T(h, x/h) at an edge end x for h > 0, with ``qx`` = Q(|x|), ``qh`` = Q(h) and
    ``nh`` = Φ(h) − ½ that the edge has already computed (the last two needed only if
    |x| > h).

    :func:`owens_t` with its reflection for |a| > 1 written in those shared values:
    T(h, a) = ½Q(h) + (Φ(h) − ½)·Q(ah) − T(ah, 1/a) (the same identity, all terms positive,
    so it is accurate both for small h, where owens_t uses ¼ − (Φ(h) − ½)(Φ(ah) − ½), and for
    large h). An edge then pays one Q(h) instead of two Q evaluations per end.
    """
    ax = abs(x)
    if not ax > h:
        val = _owens_t_core(h, ax / h, ax, math.nan)
    else:
        val = 0.5 * qh + nh * qx - _owens_t_core(ax, h / ax, h, nh)
    return -val if x < 0.0 else val

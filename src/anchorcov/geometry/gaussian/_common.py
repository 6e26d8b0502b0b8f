"""Constants and the normal upper tail Q that more than one of the gaussian kernels read.

They live in a file with a compiled kernel because a kernel freezes the constants it reads
(see :mod:`anchorcov._jitcache`).
"""

import math

import numpy as np
from numba import njit

_INV_SQRT_2PI = 0.3989422804014327
_INV_SQRT2 = 0.7071067811865476
_INV_2PI = 0.15915494309189535
# Unit roundoff of float64.
_EPS = 2.0**-53
# Beyond this whitened distance the mass underflows double precision (Q(38.5) ≈ 10⁻³²⁵).
_D_UNDERFLOW = 38.5
# 8-point Gauss–Legendre on [−1, 1]: short chords (accurate kernel) and edge panels (fast path).
_GL8_X, _GL8_W = np.polynomial.legendre.leggauss(8)


@njit(cache=True, error_model="numpy")
def _upper_tail(x: float) -> float:
    """Q(x) = P(X > x) for a standard normal X, relatively accurate in the upper tail."""
    return 0.5 * math.erfc(x * _INV_SQRT2)

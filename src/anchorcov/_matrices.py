"""Checks on small matrices that need only NumPy, shared by the scenario schema and the
densities: the schema validates a scenario without importing the compiled geometry (numba),
so that ``anchorcov show`` and the runtime's start-up do not pay for it."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["covariance_problem"]


def covariance_problem(sigma: ArrayLike) -> str | None:
    """Why a 2×2 matrix is not a covariance (``None`` when it is): it must be finite, symmetric
    (to 1e-9 relative, so values computed numerically pass) and positive definite."""
    s = np.asarray(sigma, dtype=np.float64)
    if s.shape != (2, 2) or not np.isfinite(s).all():
        return "must be a finite 2×2 matrix"
    if abs(s[0, 1] - s[1, 0]) > 1e-9 * max(abs(s[0, 0]), abs(s[1, 1]), abs(s[0, 1]), 1e-300):
        return "is not symmetric"
    if not (s[0, 0] > 0 and s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0] > 0):
        return "is not positive definite"
    return None

"""How the report quotes trial values: the finite values of a summary key, and ``mean ± std``."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..experiments.reading import FinishedTask
from .figures import nan_mean_std

__all__ = ["pm", "values"]


def values(tasks: Sequence[FinishedTask], key: str) -> np.ndarray:
    """The finite values of summary ``key`` over ``tasks``."""
    v = np.array([t.value(key) for t in tasks], dtype=np.float64)
    return v[np.isfinite(v)]


def pm(values: np.ndarray, digits: int = 4) -> str:
    """``mean ± std`` (sample std, ddof 1) or ``—`` without data."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return "—"
    mean, std = nan_mean_std(v)
    if v.size == 1:
        return f"{float(mean):.{digits}g}"
    return f"{float(mean):.{digits}g} ± {float(std):.2g}"

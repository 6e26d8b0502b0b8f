"""Motion along a polyline at constant speed (moving anchors, moving density sources)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .polygon import FloatArray

__all__ = ["polyline_position"]


def polyline_position(start: ArrayLike, waypoints: ArrayLike, speed: float, t: float) -> FloatArray:
    """Position at time ``t`` ≥ 0 when moving from ``start`` through ``waypoints`` at ``speed``.

    Stops at the last waypoint. With no waypoints or zero speed the position is ``start``.
    """
    p0 = np.asarray(start, dtype=np.float64).reshape(2)
    wp = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
    if wp.shape[0] == 0 or speed <= 0.0 or t <= 0.0:
        return p0.copy()
    path = np.vstack([p0, wp])
    seg = np.diff(path, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    travelled = speed * t
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    if travelled >= cum[-1]:
        return path[-1].copy()
    k = int(np.searchsorted(cum, travelled, side="right") - 1)
    frac = (travelled - cum[k]) / lengths[k] if lengths[k] > 0 else 0.0
    return path[k] + frac * seg[k]

"""Lloyd's centroid-seeking law ``ṗ = k(C − p)`` (NOTES §5: the descent sign) with a speed limit,
and its map to body-frame commands for single integrators and unicycles."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from ..geometry.polygon import FloatArray
from .observation import Command

__all__ = ["DYNAMICS", "body_command", "lloyd_velocity"]

DYNAMICS = ("single_integrator", "unicycle")


def lloyd_velocity(
    position: ArrayLike, centroid: ArrayLike, gain: float, max_speed: float
) -> FloatArray:
    """``v = k(C − p)`` (eq. ``eq: positionController_relativeLocalization`` with NOTES §5's sign),
    scaled down to ``max_speed`` when faster (the direction is kept)."""
    v = gain * (np.asarray(centroid, dtype=np.float64) - np.asarray(position, dtype=np.float64))
    speed = math.hypot(v[0], v[1])
    if speed > max_speed:
        v = v * (max_speed / speed)
    return v


def body_command(
    velocity: ArrayLike,
    heading: float,
    dynamics: str,
    max_speed: float,
    max_turn_rate: float,
    lookahead: float,
) -> Command:
    """Turn a desired planar velocity (in the frame where the robot's heading is ``heading``)
    into a body-frame command.

    Single integrator: the velocity rotated into the body frame. Unicycle: the near-identity
    diffeomorphism: the point ``l`` ahead of the wheel axis follows the velocity,
    ``v = cosψ ẋ + sinψ ẏ``, ``ω = (−sinψ ẋ + cosψ ẏ)/l``, then ``v`` and ``ω`` are saturated.
    """
    vx, vy = float(velocity[0]), float(velocity[1])
    c, s = math.cos(heading), math.sin(heading)
    forward = c * vx + s * vy
    lateral = -s * vx + c * vy
    if dynamics == "single_integrator":
        return Command(forward, lateral, 0.0)
    if dynamics == "unicycle":
        omega = lateral / lookahead
        forward = max(-max_speed, min(max_speed, forward))
        omega = max(-max_turn_rate, min(max_turn_rate, omega))
        return Command(forward, 0.0, omega)
    raise ValueError(f"dynamics: unknown {dynamics!r}; allowed: {', '.join(DYNAMICS)}")

"""Robot dynamics in the world frame (truth): single integrator and unicycle."""

from __future__ import annotations

import math

import numpy as np

from ..agent.observation import Command
from ..geometry.polygon import FloatArray

__all__ = ["integrate"]


def integrate(
    pose: FloatArray,
    command: Command,
    dt: float,
    dynamics: str,
    max_speed: float,
    max_turn_rate: float,
) -> FloatArray:
    """Advance a true pose ``(x, y, ψ)`` by one step of ``dt`` under a body-frame command.

    The world enforces the physical limits whatever the robot asks for. Single integrator:
    ``ṗ = R(ψ)(vx, vy)``, speed-limited, heading unchanged. Unicycle: ``(v, ω)`` held for ``dt``
    and integrated exactly along the arc.
    """
    x, y, psi = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(psi), math.sin(psi)
    if dynamics == "single_integrator":
        vx, vy = command.vx, command.vy
        speed = math.hypot(vx, vy)
        if speed > max_speed:
            vx, vy = vx * max_speed / speed, vy * max_speed / speed
        return np.array([x + (c * vx - s * vy) * dt, y + (s * vx + c * vy) * dt, psi])
    v = max(-max_speed, min(max_speed, command.vx))
    w = max(-max_turn_rate, min(max_turn_rate, command.omega))
    if abs(w * dt) < 1e-9:
        return np.array([x + v * c * dt, y + v * s * dt, psi + w * dt])
    psi1 = psi + w * dt
    return np.array([x + v / w * (math.sin(psi1) - s), y - v / w * (math.cos(psi1) - c), psi1])

"""Robot dynamics in the world frame (truth): single integrator and unicycle."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..agent.observation import Command
from ..geometry.polygon import FloatArray
from ..geometry.se2 import wrap_scalar

__all__ = ["integrate", "integrate_all"]

# |ω·dt| below this integrates the unicycle as a straight segment (the arc formula's v/ω
# would divide a vanishing chord by a vanishing rate).
_STRAIGHT = 1e-9


@njit(cache=True)
def integrate_into(
    poses: FloatArray,
    commands: FloatArray,
    dt: float,
    unicycle: bool,
    max_speed: float,
    max_turn_rate: float,
    wrap: bool,
    out: FloatArray,
) -> None:
    """:func:`integrate_all`'s arithmetic into ``out`` (for compiled callers: the engine's
    one-call step, :mod:`anchorcov.sim.fused`)."""
    for i in range(poses.shape[0]):
        x, y, psi = poses[i, 0], poses[i, 1], poses[i, 2]
        c, s = math.cos(psi), math.sin(psi)
        if not unicycle:
            vx, vy = commands[i, 0], commands[i, 1]
            speed = math.hypot(vx, vy)
            if speed > max_speed:
                vx, vy = vx * max_speed / speed, vy * max_speed / speed
            out[i, 0] = x + (c * vx - s * vy) * dt
            out[i, 1] = y + (s * vx + c * vy) * dt
            out[i, 2] = wrap_scalar(psi) if wrap else psi
            continue
        v = max(-max_speed, min(max_speed, commands[i, 0]))
        w = max(-max_turn_rate, min(max_turn_rate, commands[i, 2]))
        psi1 = psi + w * dt
        if abs(w * dt) < _STRAIGHT:
            out[i, 0] = x + v * c * dt
            out[i, 1] = y + v * s * dt
        else:
            out[i, 0] = x + v / w * (math.sin(psi1) - s)
            out[i, 1] = y - v / w * (math.cos(psi1) - c)
        out[i, 2] = wrap_scalar(psi1) if wrap else psi1


def integrate_all(
    poses: FloatArray,
    commands: FloatArray,
    dt: float,
    dynamics: str,
    max_speed: float,
    max_turn_rate: float,
    wrap: bool = False,
) -> FloatArray:
    """Advance true poses ``(N, 3)`` = ``(x, y, ψ)`` by one step of ``dt`` under body-frame
    commands ``(N, 3)`` = ``(vx, vy, ω)``; returns the new poses (ψ wrapped to ``[−π, π)`` with
    ``wrap``).

    The world enforces the physical limits whatever a robot asks for. Single integrator:
    ``ṗ = R(ψ)(vx, vy)``, speed-limited (direction kept), heading unchanged. Unicycle: ``(v, ω)``
    (``vx`` and ``omega``) clipped to the limits, held for ``dt`` and integrated exactly along
    the arc.
    """
    if dynamics not in ("single_integrator", "unicycle"):
        raise ValueError(f"dynamics: unknown {dynamics!r}; allowed: single_integrator, unicycle")
    p = np.ascontiguousarray(poses, dtype=np.float64).reshape(-1, 3)
    u = np.ascontiguousarray(commands, dtype=np.float64).reshape(-1, 3)
    out = np.empty_like(p)
    unicycle = dynamics == "unicycle"
    integrate_into(p, u, float(dt), unicycle, max_speed, max_turn_rate, wrap, out)
    return out


def integrate(
    pose: FloatArray,
    command: Command,
    dt: float,
    dynamics: str,
    max_speed: float,
    max_turn_rate: float,
) -> FloatArray:
    """:func:`integrate_all` for one pose ``(x, y, ψ)`` and one :class:`Command`."""
    u = np.array([[command.vx, command.vy, command.omega]])
    return integrate_all(
        np.asarray(pose, dtype=np.float64), u, dt, dynamics, max_speed, max_turn_rate
    )[0]

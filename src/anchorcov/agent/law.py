"""The robot's law, written once: what every path that decides a robot's action calls.

The per-robot :class:`~anchorcov.agent.agent.CoverageAgent` (and through it the network
robot), the batched team (:mod:`anchorcov.agent.team`) and the engine's one-call step
(:mod:`anchorcov.sim.fused`) all call these functions; none of them writes the law again.
Each is a compiled leaf on floats: the team's kernels call it compiled, the per-robot path
calls its Python body (``.py_func``), so a robot process compiles nothing for it and keeps
CPython's ``math.hypot`` (numba's differs in the last bit for about 0.2 % of inputs: the
paths agree to rounding, each bit for bit with itself).

- :func:`lloyd_command`: Lloyd's law ``ṗ = k(C − p)`` (eq.
  (9), with the sign of docs/paper-notes.md §5),
  speed-limited, with the empty-cell fallback, the ``‖C − p‖ ≤ ε`` test and the map to a
  body-frame command (single integrator, or a unicycle's near-identity diffeomorphism).
- :func:`linear_increment` and :func:`agrees`: one neighbour's term of the linear boundary
  consensus and the local stopping rule (docs/paper-notes.md §1–2).

**Adding a control parameter** (docs/design.md): a field of :class:`ControlLaw`, its index
below, its use in :func:`lloyd_command`, and the scenario field of the same name in the
``robots`` section of the schema. The runner copies every field by name, and the batched and
fused paths carry the packed array whole.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from ..geometry.polygon import FloatArray
from ..geometry.se2 import wrap_scalar

__all__ = [
    "DYNAMICS",
    "ControlLaw",
    "agrees",
    "linear_increment",
    "lloyd_command",
]

DYNAMICS = ("single_integrator", "unicycle")

#: Where each field of :class:`ControlLaw` sits in :meth:`ControlLaw.packed` (field order).
GAIN, MAX_SPEED, DYNAMICS_KIND, MAX_TURN_RATE, LOOKAHEAD, EPSILON = _INDICES = range(6)


@dataclass(frozen=True)
class ControlLaw:
    """The parameters of the control law, one value each for a robot.

    ``gain`` k (1/s), ``max_speed`` (m/s, the commanded speed's limit), ``dynamics``
    (:data:`DYNAMICS`), a unicycle's ``max_turn_rate`` (rad/s) and ``lookahead`` l (m, the
    point ahead of the wheel axis that follows the velocity), and ``epsilon`` ε (m): a robot
    is converged when its centroid is within ε.
    """

    gain: float = 1.0
    max_speed: float = 0.2
    dynamics: str = "single_integrator"
    max_turn_rate: float = math.pi
    lookahead: float = 0.05
    epsilon: float = 1e-3

    def __post_init__(self) -> None:
        if self.dynamics not in DYNAMICS:
            raise ValueError(f"dynamics: unknown {self.dynamics!r}; allowed: {', '.join(DYNAMICS)}")

    def packed(self) -> FloatArray:
        """The parameters as one float array, in field order (``dynamics``: 1.0 for a
        unicycle), which compiled code reads by the indices above."""
        values = [getattr(self, f.name) for f in fields(self)]
        values[DYNAMICS_KIND] = float(self.dynamics == "unicycle")
        return np.array(values, dtype=np.float64)


assert len(_INDICES) == len(fields(ControlLaw)), "one index per ControlLaw field"


@njit(cache=True)
def lloyd_command(
    law: FloatArray,
    px: float,
    py: float,
    heading: float,
    cx: float,
    cy: float,
    empty: bool,
    ax: float,
    ay: float,
    half: float,
    phi: float,
) -> tuple[float, float, bool, float, float, float]:
    """One robot's command from its position ``p = (px, py)``, its heading θ and its cell's
    centroid ``C = (cx, cy)``, all in its own frame. Returns ``(target_x, target_y,
    converged, vx, vy, ω)``: the point it heads for, whether ``‖target − p‖ ≤ ε``, and the
    body-frame command.

    An ``empty`` cell (every point of ``ⁱQ`` is closer to another robot: this one is outside
    the workspace, behind others) sends the robot to the nearest point of ``ⁱQ``, the square
    of half-width ``half`` about ``ⁱp_AP = (ax, ay)`` rotated by ``phi``, instead of standing
    still; its cell grows back once it is inside. The velocity ``v = k(C − p)`` is scaled down
    to ``max_speed`` when faster (the direction is kept). A single integrator takes ``v``
    rotated into its body frame; a unicycle the near-identity map,
    ``v = cosθ ẋ + sinθ ẏ``, ``ω = (−sinθ ẋ + cosθ ẏ)/l``, each saturated.
    """
    if empty:
        c, s = math.cos(phi), math.sin(phi)
        dx, dy = px - ax, py - ay
        u = min(max(c * dx + s * dy, -half), half)
        w = min(max(-s * dx + c * dy, -half), half)
        cx = ax + c * u - s * w
        cy = ay + s * u + c * w
    converged = math.hypot(cx - px, cy - py) <= law[EPSILON]
    gain, max_speed = law[GAIN], law[MAX_SPEED]
    vx = gain * (cx - px)
    vy = gain * (cy - py)
    speed = math.hypot(vx, vy)
    if speed > max_speed:
        vx = vx * (max_speed / speed)
        vy = vy * (max_speed / speed)
    ch, sh = math.cos(heading), math.sin(heading)
    forward = ch * vx + sh * vy
    lateral = -sh * vx + ch * vy
    if law[DYNAMICS_KIND] != 0.0:
        turn = law[MAX_TURN_RATE]
        forward = max(-max_speed, min(max_speed, forward))
        omega = max(-turn, min(turn, lateral / law[LOOKAHEAD]))
        return cx, cy, converged, forward, 0.0, omega
    return cx, cy, converged, forward, lateral, 0.0


@njit(cache=True)
def linear_increment(
    alpha: float,
    weight: float,
    weight_sum: float,
    sender_sum: float,
    r: float,
    c: float,
    s: float,
    sent_r: float,
    sent_c: float,
    sent_s: float,
) -> tuple[float, float, float]:
    """One admitted neighbour's term of the linear boundary consensus (docs/paper-notes.md §1):
    ``a (s_j − s_i)`` with the symmetric step ``a = α w_j / max(S_i, S_j)``, for the state
    ``s_i = (r, c, s)`` and what neighbour *j* sent, ``(r_j, ρ_j cos θ_j, ρ_j sin θ_j)``.
    ``w_j`` is the weight counted into ``S_i`` (last round's), so the coefficients sum to at
    most α whatever *j* sends now; ``S_i ≥ w_j > 0``, so the division is safe."""
    a = alpha * weight / max(weight_sum, sender_sum)
    return a * (sent_r - r), a * (sent_c - c), a * (sent_s - s)


@njit(cache=True)
def agrees(r: float, angle: float, r0: float, angle0: float, tol: float) -> bool:
    """The stopping rule's test: ``(r, θ)`` is within ``tol`` of ``(r0, θ0)``, the radius in
    metres and the angle on the circle, ``|wrap(θ − θ0)| ≤ tol`` (docs/paper-notes.md §2)."""
    if abs(r - r0) > tol:
        return False
    d = angle - angle0
    if not -math.pi <= d < math.pi:
        d = wrap_scalar(d)
    return abs(d) <= tol

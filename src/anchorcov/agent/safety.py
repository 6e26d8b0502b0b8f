"""Safety barrier certificates: each robot's collision-free filter of its Lloyd command.

Decentralised control barrier certificate in the standard form of Wang, Ames & Egerstedt,
"Safety barrier certificates for collisions-free multirobot systems", IEEE T-RO 33(3), 2017
(the single-integrator form of Borrmann et al., "Control barrier certificates for safe swarm
behavior", ADHS 2015; the Robotarium's ``si_barrier_cert``). Robot *i*, at ``p_i`` in its own
frame, with nominal velocity ``û`` (the law's, :func:`~anchorcov.agent.law.lloyd_command`)
solves

    min_u ‖u − û‖²   s.t.   −2 (p_i − p_j)ᵀ u ≤ (γ/2) h_ij   for every neighbour j it knows,
                            n_kᵀ u ≤ γ h_k                   for the 4 sides k of ⁱQ (optional),

with ``h_ij = ‖p_i − p_j‖² − D_ij²`` and ``h_k = b_k − ρ − n_kᵀ p_i`` (the side ``n_kᵀx ≤ b_k``
of its own workspace square ``ⁱQ``, body radius ρ). The pair constraint ``ḣ_ij ≥ −γ h_ij``
is split evenly: each robot takes half (Wang et al. 2017, eq. (14)'s decentralised form), so
if both do, ``h_ij`` stays non-negative. The class-K function is linear, ``α(h) = γh``, not the
Robotarium's ``γh³``: with constant velocity over a step of length dt, ``‖Δp + dt Δu‖² ≥ ‖Δp‖²
+ 2 dt Δpᵀ Δu``, so ``h(t + dt) ≥ (1 − γ dt) h(t) ≥ 0`` whenever ``γ dt ≤ 1`` and every
neighbour's position is current: the certificate holds in discrete time too (boundary sides
likewise, ``h_k`` being affine). The speed limit is applied after the QP by scaling ``u``
down (as the Robotarium does before it); ``u = 0`` satisfies every constraint with ``h ≥ 0``,
the feasible set is convex, so the scaled command stays safe.

**Stale positions.** A position relayed by gossip (or last heard before messages were lost)
was measured ``a`` steps ago; its robot may since have moved up to ``a · v_max · dt``
(``v_max`` the team's ``max_speed``: a unicycle's centre too moves at most ``v`` a step). The
row then keeps ``p_i`` at ``D_ij = D + a · v_max · dt`` from it: outside that ball about the
heard position, ``p_i`` is at least ``D`` from every place the neighbour can be. Only the
neighbour's motion counts: robot *i*'s own position is its odometry, current (``2a`` would
count its own motion twice); the neighbour's row on *i* carries its own age of *i*'s
position, so each side of the split pays for what it does not know. A fresher position
never makes the row worse than the older one: the two lie at most ``(a − a′) v_max dt`` apart,
which is what ``D_ij`` shrinks by, so the margin ``‖p_i − p_j‖ − D_ij`` cannot drop on a
refresh. Age 0 (a neighbour heard this step) gives ``D`` itself.

**Rows that cannot bind** are dropped before the QP, exactly: when every row has ``b ≥ 0``,
``u = 0`` is feasible, so the QP's answer (the projection of ``û`` on the feasible set) lies
within ``‖û‖`` of ``û``, inside the ball ``‖u‖ ≤ 2‖û‖``; a row with ``b ≥ 2‖a‖‖û‖`` holds on
that whole ball, and the projection on the set without it lands in the ball, so it is the
projection on the full set too. For a pair row that is ``γ(d² − D_ij²) ≥ 8 d ‖û‖``, a
neighbour farther than :func:`reach` ``= 4s/γ + √((4s/γ)² + D_ij²)`` (``s = ‖û‖``): with
``γ dt ≤ 1`` at least ``D_ij + 4 s dt`` away, twice what the robot's filtered command (at
most ``2s``) covers in one step. A
robot with some ``b < 0`` (already too close, or outside ``ⁱQ``) keeps every row. The
command ``û`` satisfies a dropped row too (``aᵀû ≤ ‖a‖‖û‖ ≤ b``), so dropping never changes
whether a QP is needed; and when ``û`` satisfies every row no QP is solved: its answer is
``û`` itself, returned bit for bit.

**Unicycles** (docs/safety.md): the robot filters the single-integrator velocity of its point
``q_i = p_i + l (cos θ, sin θ)`` ahead of the axle (``l`` = ``projection``), then maps it back
with the near-identity map of :func:`~anchorcov.agent.law.lloyd_command` (``v = cosθ u_x +
sinθ u_y``, ``ω = (−sinθ u_x + cosθ u_y)/l``, each saturated). A robot hears its neighbours'
positions, not their headings, so their centres ``p_j`` stand for them and the distance is
enlarged by ``l``: ``‖q_i − p_j‖ ≥ D + l`` gives ``‖p_i − p_j‖ ≥ D``; the boundary margin
likewise is ``ρ + l``. This is a heuristic
certificate (the even split assumes both sides use the same ``h``), checked by simulation.

**Infeasible QPs** (overlapping robots pressed from both sides, or outside ``ⁱQ`` and pushed
by a neighbour): the least-violating command, the QP with one slack ``s ≥ 0`` shared by every
row (rows normalised to unit normals, so ``s`` is a speed), ``min ‖u − û‖² + ρ_s s²``; if the
solver fails even there, the robot stops. Both are counted (:class:`SafetyStats`); nothing
raises, nothing is NaN. The solver is DAQP (Arnström, Bemporad & Axehill, "A dual active-set
solver for embedded quadratic programming using recursive LDLᵀ updates", IEEE TAC 2022),
called through its own API and imported at the first QP, so a run without the filter never
loads it: docs/safety.md has the measurements that chose it.

**One function for every path.** :func:`safe_commands` filters a whole team at once: every
row as arrays, the nominal commands checked against all of them together, and a QP only for
the robots whose command breaks a row. :func:`safe_command` (one robot, what
:class:`~anchorcov.agent.agent.CoverageAgent` and so the robot processes call) is it on a team
of one, so the batched team, the agents and the processes compute the same rows the same way.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..geometry.polygon import FloatArray, IntArray
from .law import ControlLaw

__all__ = [
    "SafetyConfig",
    "SafetyStats",
    "filter_points",
    "reach",
    "safe_command",
    "safe_commands",
    "safe_velocity",
]

#: Weight ρ_s of the shared slack in the least-violating QP: violations cost far more than a
#: departure from the nominal command, so the slack is the smallest that makes it feasible.
SLACK_WEIGHT = 1e4
#: A constraint row shorter than this has no direction (two robots at one point).
_TINY = 1e-12
_NO_LOWER = -1e30

UNCHANGED, FILTERED, RELAXED, STOPPED = "unchanged", "filtered", "relaxed", "stopped"


@dataclass(frozen=True)
class SafetyConfig:
    """The barrier certificate's parameters: body ``radius`` ρ (m), safety ``distance`` D
    between robot centres (m, ≥ 2ρ), barrier ``gain`` γ (1/s), unicycle ``projection`` l (m)
    and whether to keep the robot inside its own workspace square (``boundary``)."""

    radius: float = 0.05
    distance: float = 0.12
    gain: float = 5.0
    projection: float = 0.05
    boundary: bool = True
    #: The control step dt (s): a neighbour's position heard ``a`` steps ago is kept at
    #: ``D + a · max_speed · dt`` (module docstring). 0: every position is taken as current.
    dt: float = 0.0

    def __post_init__(self) -> None:
        if not (self.radius > 0 and self.distance >= 2 * self.radius):
            raise ValueError(
                f"safety: radius {self.radius!r} and distance {self.distance!r}; "
                "allowed: radius > 0 and distance ≥ 2 · radius"
            )
        if not (self.gain > 0 and self.projection > 0):
            raise ValueError("safety: gain and projection must be > 0")
        if not (math.isfinite(self.dt) and self.dt >= 0):
            raise ValueError(f"safety: dt {self.dt!r}; allowed: a finite dt ≥ 0")


@dataclass
class SafetyStats:
    """One robot's filter counts: ``steps`` filtered calls, ``filtered`` commands the QP
    changed, ``infeasible`` QPs answered by the least-violating command, ``failures`` solver
    failures answered by stopping."""

    steps: int = 0
    filtered: int = 0
    infeasible: int = 0
    failures: int = 0

    def count(self, status: str) -> None:
        self.steps += 1
        self.filtered += status != UNCHANGED
        self.infeasible += status == RELAXED
        self.failures += status == STOPPED


def reach(speed: FloatArray | float, distance: FloatArray | float, gain: float) -> FloatArray:
    """The distance beyond which a pair row at ``D_ij = distance`` cannot bind for a robot of
    nominal speed ``speed`` (module docstring): the root of ``γ(d² − D²) = 8 d s``,
    ``4s/γ + √((4s/γ)² + D²)``."""
    c = 4.0 * np.asarray(speed, dtype=np.float64) / gain
    return c + np.sqrt(c * c + np.asarray(distance, dtype=np.float64) ** 2)


def filter_points(
    commands: FloatArray, poses: FloatArray, law: ControlLaw, config: SafetyConfig
) -> tuple[FloatArray, FloatArray]:
    """The ``(N, 2)`` points the robots filter (own frames: ``p_i``, or a unicycle's ``q_i``)
    and their ``(N, 2)`` nominal velocities ``û_i``, from the body-frame ``commands (N, 3)``
    at the odometry ``poses (N, 3)``: ``û = R(θ)(vx, vy)``, or a unicycle's ``v h + l ω h⊥``."""
    theta = poses[:, 2]
    ch, sh = np.cos(theta), np.sin(theta)
    vx, vy, omega = commands[:, 0], commands[:, 1], commands[:, 2]
    point, u_nom = np.empty((theta.shape[0], 2)), np.empty((theta.shape[0], 2))
    if law.dynamics == "unicycle":
        ahead = config.projection
        point[:, 0], point[:, 1] = poses[:, 0] + ahead * ch, poses[:, 1] + ahead * sh
        u_nom[:, 0] = vx * ch - ahead * omega * sh
        u_nom[:, 1] = vx * sh + ahead * omega * ch
        return point, u_nom
    point[:] = poses[:, :2]
    u_nom[:, 0], u_nom[:, 1] = ch * vx - sh * vy, sh * vx + ch * vy
    return point, u_nom


def _pair_rows(
    point: FloatArray, neighbours: FloatArray, distance: FloatArray | float, gain: float
) -> tuple[FloatArray, FloatArray]:
    """Pair rows ``a = −2(p − p_j)``, ``b = (γ/2)(‖p − p_j‖² − D_ij²)``, row by row."""
    diff = point - neighbours
    dx, dy = diff[:, 0], diff[:, 1]
    return -2.0 * diff, 0.5 * gain * (dx * dx + dy * dy - distance * distance)


def _side_rows(
    point: FloatArray, normals: FloatArray, offsets: FloatArray, margin: float, gain: float
) -> FloatArray:
    """Side bounds ``b_k = γ(b_k − margin − n_kᵀ p)`` for ``normals (…, 4, 2)``."""
    inward = normals[..., 0] * point[..., None, 0] + normals[..., 1] * point[..., None, 1]
    return gain * (offsets - margin - inward)


def _solve(
    u_nom: FloatArray, a: FloatArray, b: FloatArray, max_speed: float
) -> tuple[FloatArray, str]:
    """The QP of the module docstring on rows ``a u ≤ b`` that ``û`` breaks: its answer (or the
    least-violating one, or a stop) saturated to ``max_speed``, and the status."""
    import daqp  # only a run whose filter needs a QP loads the solver

    norms = np.hypot(a[:, 0], a[:, 1])
    if b.min() >= 0.0:
        # u = 0 is feasible: rows with b ≥ 2‖a‖‖û‖ cannot bind (module docstring).
        keep = b < 2.0 * math.hypot(u_nom[0], u_nom[1]) * norms
        a, b, norms = a[keep], b[keep], norms[keep]
    keep = norms > _TINY
    # A row without direction (two robots at one point) constrains nothing it can choose: it
    # is satisfied already (b ≥ 0), or no u helps (b < 0) and the QP is infeasible.
    degenerate = bool(np.any(b[~keep] < 0))
    a, b, norms = a[keep], b[keep], norms[keep]
    status = FILTERED
    u: FloatArray | None = None
    if not degenerate:
        x, _, flag, _ = daqp.solve(np.eye(2), -u_nom, a, b, np.full(b.size, _NO_LOWER))
        if flag > 0 and np.all(np.isfinite(x)):
            u = np.asarray(x, dtype=np.float64)
    if u is None:
        status = RELAXED
        # Least violation: unit rows â u − s ≤ b̂, s ≥ 0, min ½‖u − û‖² + ½ρ_s s².
        rows = np.column_stack([a / norms[:, None], -np.ones(b.size)])
        rows = np.vstack([rows, [0.0, 0.0, -1.0]])
        bound = np.concatenate([b / norms, [0.0]])
        hess = np.diag([1.0, 1.0, SLACK_WEIGHT])
        x, _, flag, _ = daqp.solve(
            hess, np.array([-u_nom[0], -u_nom[1], 0.0]), rows, bound, np.full(bound.size, _NO_LOWER)
        )
        if not (flag > 0 and np.all(np.isfinite(x))):
            return np.zeros(2), STOPPED
        u = np.asarray(x[:2], dtype=np.float64)
    speed = math.hypot(u[0], u[1])
    if speed > max_speed:
        u = u * (max_speed / speed)
    return u, status


def safe_velocity(
    u_nom: FloatArray,
    point: FloatArray,
    neighbours: FloatArray,
    config: SafetyConfig,
    max_speed: float,
    sides: tuple[FloatArray, FloatArray] | None = None,
    distance: float | None = None,
    margin: float | None = None,
) -> tuple[FloatArray, str]:
    """One point's filtered velocity (own frame) and what happened (``"unchanged"``,
    ``"filtered"``, ``"relaxed"`` (infeasible: least violation), ``"stopped"`` (solver failed)),
    every position taken as current.

    ``neighbours`` (k, 2) the positions it knows of, ``sides`` the workspace's ``(normals,
    offsets)`` (``n_kᵀx ≤ b_k``) or None; ``distance``/``margin`` default to D and ρ. A
    command that already satisfies every row is returned as it is (the same object)."""
    d = config.distance if distance is None else distance
    rho = config.radius if margin is None else margin
    a, b = _pair_rows(point[None, :], np.reshape(neighbours, (-1, 2)), d, config.gain)
    if sides is not None:
        a = np.vstack([a, sides[0]])
        b = np.concatenate([b, _side_rows(point, sides[0], sides[1], rho, config.gain)])
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.all(np.isfinite(u_nom))):
        return np.zeros(2), STOPPED
    if b.size == 0 or np.all(a @ u_nom <= b):
        return u_nom, UNCHANGED
    return _solve(u_nom, a, b, max_speed)


def _body_command(
    u: FloatArray, theta: float, law: ControlLaw, config: SafetyConfig
) -> tuple[float, float, float]:
    """The body-frame command that gives the filtered point the velocity ``u``: a single
    integrator's ``R(θ)ᵀu``; a unicycle's near-identity map, scaled as a whole to its turn
    limit (module docstring)."""
    ch, sh = math.cos(theta), math.sin(theta)
    forward = ch * u[0] + sh * u[1]
    side = -sh * u[0] + ch * u[1]
    if law.dynamics != "unicycle":
        return float(forward), float(side), 0.0
    ahead = config.projection
    # One factor on the whole of u, not a clip of its sideways part alone: a scaled-down safe
    # u stays safe (u = 0 satisfies every row and the feasible set is convex), a u with only
    # its turn clipped need not. |forward| ≤ |u| ≤ max_speed already.
    turn_reach = ahead * law.max_turn_rate
    if abs(side) > turn_reach:
        scale = turn_reach / abs(side)
        forward, side = forward * scale, side * scale
    forward = max(-law.max_speed, min(law.max_speed, forward))
    turn = max(-law.max_turn_rate, min(law.max_turn_rate, side / ahead))
    return float(forward), 0.0, float(turn)


def safe_commands(
    commands: FloatArray,
    poses: FloatArray,
    owner: IntArray,
    neighbours: FloatArray,
    ages: IntArray,
    sides: tuple[FloatArray, FloatArray] | None,
    law: ControlLaw,
    config: SafetyConfig,
    view: Callable[[int], tuple[FloatArray, IntArray]] | None = None,
) -> tuple[FloatArray, list[str]]:
    """A team's filtered body-frame commands ``(N, 3)`` and each robot's status (as
    :func:`safe_velocity`'s), from its ``commands (N, 3)`` at its odometry ``poses (N, 3)``.

    Robot ``owner[m]`` (non-decreasing) knows a neighbour at ``neighbours[m]`` (its own frame),
    heard ``ages[m]`` steps ago; ``sides`` the workspaces' ``(normals (N, 4, 2), offsets
    (N, 4))`` or None. Every row is built and ``û`` checked against it for the whole team at
    once; only a robot whose ``û`` breaks a row solves its QP, and the others' commands are
    returned as they are.

    ``view``: None when the rows given are each robot's all. Otherwise they may be only those
    that can bind (nearer than :func:`reach`, module docstring), and ``view(i)`` gives robot
    *i*'s every known position and its age: a robot with a row at ``b < 0`` that needs its QP
    solves it on those (the rows are dropped exactly only when every ``b ≥ 0``). Whether a
    robot needs a QP the near rows decide alone: a far row has ``b > 0`` and ``aᵀû ≤ b``."""
    n = commands.shape[0]
    point, u_nom = filter_points(commands, poses, law, config)
    ahead = config.projection if law.dynamics == "unicycle" else 0.0
    distance = config.distance + ahead + ages * (law.max_speed * config.dt)
    a, b = _pair_rows(point[owner], neighbours, distance, config.gain)
    own_u = u_nom[owner]
    # aᵀû − b: > 0 where û breaks the row (the same test as aᵀû > b), and not finite where
    # a, b or û is not (a NaN or an infinity in any of them reaches it): that robot stops.
    excess = a[:, 0] * own_u[:, 0] + a[:, 1] * own_u[:, 1] - b
    violated = np.bincount(owner[excess > 0.0], minlength=n) > 0
    bad = ~np.isfinite(u_nom).all(axis=1) | (
        np.bincount(owner[~np.isfinite(excess)], minlength=n) > 0
    )
    if sides is not None:
        normals, offsets = sides
        b_side = _side_rows(point, normals, offsets, config.radius + ahead, config.gain)
        side = normals[..., 0] * u_nom[:, None, 0] + normals[..., 1] * u_nom[:, None, 1] - b_side
        violated |= (side > 0.0).any(axis=1)
        bad |= ~np.isfinite(side).all(axis=1)
    out = commands.astype(np.float64, copy=True)
    status = [UNCHANGED] * n
    todo = np.flatnonzero(bad | violated)
    if todo.size == 0:
        return out, status
    start = np.searchsorted(owner, np.arange(n + 1))
    for i in todo.tolist():
        if bad[i]:
            u, status[i] = np.zeros(2), STOPPED
        else:
            rows, bounds = a[start[i] : start[i + 1]], b[start[i] : start[i + 1]]
            if view is not None and (
                bounds.min(initial=0.0) < 0.0 or (sides is not None and b_side[i].min() < 0.0)
            ):
                near, near_ages = view(i)
                far = config.distance + ahead + near_ages * (law.max_speed * config.dt)
                rows, bounds = _pair_rows(point[i][None, :], near, far, config.gain)
            if sides is not None:
                rows = np.vstack([rows, sides[0][i]])
                bounds = np.concatenate([bounds, b_side[i]])
            u, status[i] = _solve(u_nom[i], rows, bounds, law.max_speed)
        out[i] = _body_command(u, float(poses[i, 2]), law, config)
    return out, status


def safe_command(
    command: tuple[float, float, float],
    pose: tuple[float, float, float],
    neighbours: FloatArray,
    sides: tuple[FloatArray, FloatArray] | None,
    law: ControlLaw,
    config: SafetyConfig,
    ages: IntArray | None = None,
) -> tuple[tuple[float, float, float], str]:
    """Robot's body-frame ``command (vx, vy, ω)`` filtered at its own-frame ``pose (x, y, θ)``
    against ``neighbours`` (k, 2), heard ``ages`` (k,) steps ago (None: all now), and its
    workspace ``sides`` (None: no boundary rows): :func:`safe_commands` on a team of one.
    Returns the body-frame command (the input itself when unchanged) and the status. A
    single integrator filters its velocity ``R(θ)(vx, vy)``; a unicycle the velocity of its
    projected point (module docstring)."""
    others = np.reshape(np.asarray(neighbours, dtype=np.float64), (-1, 2))
    k = others.shape[0]
    out, status = safe_commands(
        np.array([command], dtype=np.float64),
        np.array([pose], dtype=np.float64),
        np.zeros(k, dtype=np.int64),
        others,
        np.zeros(k, dtype=np.int64) if ages is None else np.asarray(ages, dtype=np.int64),
        None if sides is None else (sides[0][None], sides[1][None]),
        law,
        config,
    )
    if status[0] == UNCHANGED:
        return command, status[0]
    return (float(out[0, 0]), float(out[0, 1]), float(out[0, 2])), status[0]

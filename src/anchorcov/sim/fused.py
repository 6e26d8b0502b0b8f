"""The engine's batched control step in one compiled call: sense, exchange, act, integrate.

A batched step (:class:`~anchorcov.sim.team.BatchedTeam`) is a handful of compiled kernels
with Python between them: the world's sensing, the team's offsets, its gossip and consensus
rounds, its cells, centroids and commands, and the world's integration. For a small team the
arithmetic is tens of microseconds, and the calls themselves (unboxing some fifty arrays,
boxing the fresh arrays they return, the Python between them) cost as much again. The
:class:`FusedStep` runs the same kernels, in the same order and on the same arrays, from one
compiled function, so a step pays one call.

Truth and the robots stay apart (DESIGN invariant 2) exactly as in the separate calls: the
world's part reads truth and writes only the robots' observations; the team's part reads only
those observations and its own state and writes the commands; the world's integration reads
only the commands. The random draws stay in Python, in the world's streams and order
(:meth:`~anchorcov.sim.world.World.sensor_draws`). Results are the same bits as
``team.observe(world.observe_team()); team.exchange(); world.advance(team.act())``
(``tests/test_fused.py``).

Used by :func:`~anchorcov.sim.engine.run` where :func:`fused_problem` allows it and no observer
needs to look between acting and moving; ``anchorcov bench``'s ``aoc-step`` steps through it
as the engine does.
"""

from __future__ import annotations

import numpy as np
from numba import njit, typeof, types
from numba.experimental import structref

from ..agent.agent import anchor_weight
from ..geometry import GaussianMixture, Uniform
from ..geometry.polygon import FloatArray, IntArray
from .dynamics import _integrate_kernel
from .team import (
    BatchedTeam,
    _act_fused,
    _consensus_rounds,
    _fresh_points,
    _gossip,
    _observe_offsets,
)
from .world import TeamObservation, World, _sense_into

__all__ = ["FusedStep", "fused_problem"]


def fused_problem(world: World, team: BatchedTeam) -> str | None:
    """Why this world and team cannot take the one-call step (``None``: they can).

    Supported: a static density that the team integrates in its compiled act (uniform or a
    Gaussian mixture; any other goes through the separate calls).
    """
    density = world.params.density
    if not density.is_static:
        return "the density moves"
    if not isinstance(density, Uniform | GaussianMixture):
        return f"density {type(density).__name__} is not uniform or a Gaussian mixture"
    if team.n != world.n:
        return f"{team.n} robots in the team, {world.n} in the world"
    return None


@structref.register
class _FixedArgsType(types.StructRef):
    """The numba type of :class:`_FixedArgs` (its fields' types come from the values)."""

    def preprocess_fields(self, fields: tuple) -> tuple:
        return tuple((name, types.unliteral(t)) for name, t in fields)


class _FixedArgs(structref.StructRefProxy):
    """The arguments of :func:`_engine_step` that are the same objects every step, in one
    compiled struct: a call then unboxes one object instead of some forty arrays and scalars
    (about 4 µs of a small team's step)."""


structref.define_boxing(_FixedArgsType, _FixedArgs)

# In _engine_step's order of old; _pack, _new_fixed and _engine_step's unpacking follow it.
_FIXED_FIELDS = (
    "to_odom", "drift", "exact_global", "odom", "own_from_world", "anchor_own", "heading",
    "delta", "offset", "history", "cap", "max_age", "linear", "state", "previous",
    "previous_count", "weight_sum", "alpha", "tol", "settled", "rounds", "boundary", "ids",
    "zeros", "all_visible", "radius_min", "gaussian", "table", "gain", "max_speed", "epsilon",
    "unicycle", "max_turn_rate", "lookahead", "centroid", "converged", "commands", "flat_out",
    "offsets_out", "dt", "world_unicycle", "world_max_speed", "world_max_turn_rate",
)  # fmt: skip


@njit(cache=True)
def _new_fixed(
    t: types.TypeRef,
    to_odom: object,
    drift: object,
    exact_global: object,
    odom: object,
    own_from_world: object,
    anchor_own: object,
    heading: object,
    delta: object,
    offset: object,
    history: object,
    cap: object,
    max_age: object,
    linear: object,
    state: object,
    previous: object,
    previous_count: object,
    weight_sum: object,
    alpha: object,
    tol: object,
    settled: object,
    rounds: object,
    boundary: object,
    ids: object,
    zeros: object,
    all_visible: object,
    radius_min: object,
    gaussian: object,
    table: object,
    gain: object,
    max_speed: object,
    epsilon: object,
    unicycle: object,
    max_turn_rate: object,
    lookahead: object,
    centroid: object,
    converged: object,
    commands: object,
    flat_out: object,
    offsets_out: object,
    dt: object,
    world_unicycle: object,
    world_max_speed: object,
    world_max_turn_rate: object,
) -> _FixedArgs:
    """A :class:`_FixedArgs` of type ``t`` (cached, unlike the proxy's own constructor,
    which compiles anew in every process)."""
    fx = structref.new(t)
    fx.to_odom = to_odom
    fx.drift = drift
    fx.exact_global = exact_global
    fx.odom = odom
    fx.own_from_world = own_from_world
    fx.anchor_own = anchor_own
    fx.heading = heading
    fx.delta = delta
    fx.offset = offset
    fx.history = history
    fx.cap = cap
    fx.max_age = max_age
    fx.linear = linear
    fx.state = state
    fx.previous = previous
    fx.previous_count = previous_count
    fx.weight_sum = weight_sum
    fx.alpha = alpha
    fx.tol = tol
    fx.settled = settled
    fx.rounds = rounds
    fx.boundary = boundary
    fx.ids = ids
    fx.zeros = zeros
    fx.all_visible = all_visible
    fx.radius_min = radius_min
    fx.gaussian = gaussian
    fx.table = table
    fx.gain = gain
    fx.max_speed = max_speed
    fx.epsilon = epsilon
    fx.unicycle = unicycle
    fx.max_turn_rate = max_turn_rate
    fx.lookahead = lookahead
    fx.centroid = centroid
    fx.converged = converged
    fx.commands = commands
    fx.flat_out = flat_out
    fx.offsets_out = offsets_out
    fx.dt = dt
    fx.world_unicycle = world_unicycle
    fx.world_max_speed = world_max_speed
    fx.world_max_turn_rate = world_max_turn_rate
    return fx


def _fixed_args(values: tuple[object, ...]) -> _FixedArgs:
    """Pack ``values`` (in :data:`_FIXED_FIELDS` order) into a :class:`_FixedArgs`."""
    t = _FixedArgsType([(name, typeof(v)) for name, v in zip(_FIXED_FIELDS, values, strict=True)])
    return _new_fixed(t, *values)


@njit(cache=True)
def _engine_step(
    # what changes from step to step
    poses: FloatArray,
    anchor: FloatArray,
    noise: FloatArray,
    heading_base: FloatArray,
    initial: bool,
    step: int,
    known: np.ndarray,
    known_next: np.ndarray,
    indptr: IntArray,
    indices: IntArray,
    max_rounds: int,
    weight: FloatArray,
    poses_out: FloatArray,
    sigmas: FloatArray,
    fx: _FixedArgs,
) -> tuple[int, int]:
    """One control step (module docstring). Returns ``(rounds used, cell vertices)``: the cells
    are copied into ``flat_out``/``offsets_out`` when they fit (else the count is −1 and the
    caller recomputes them, the same pure function of the state this leaves). ``fx`` holds
    the arguments that stay the same from step to step (:class:`_FixedArgs`)."""
    to_odom = fx.to_odom
    drift = fx.drift
    exact_global = fx.exact_global
    odom = fx.odom
    own_from_world = fx.own_from_world
    anchor_own = fx.anchor_own
    heading = fx.heading
    delta = fx.delta
    offset = fx.offset
    history = fx.history
    cap = fx.cap
    max_age = fx.max_age
    linear = fx.linear
    state = fx.state
    previous = fx.previous
    previous_count = fx.previous_count
    weight_sum = fx.weight_sum
    alpha = fx.alpha
    tol = fx.tol
    settled = fx.settled
    rounds = fx.rounds
    boundary = fx.boundary
    ids = fx.ids
    zeros = fx.zeros
    all_visible = fx.all_visible
    radius_min = fx.radius_min
    gaussian = fx.gaussian
    table = fx.table
    gain = fx.gain
    max_speed = fx.max_speed
    epsilon = fx.epsilon
    unicycle = fx.unicycle
    max_turn_rate = fx.max_turn_rate
    lookahead = fx.lookahead
    centroid = fx.centroid
    converged = fx.converged
    commands = fx.commands
    flat_out = fx.flat_out
    offsets_out = fx.offsets_out
    dt = fx.dt
    world_unicycle = fx.world_unicycle
    world_max_speed = fx.world_max_speed
    world_max_turn_rate = fx.world_max_turn_rate
    n = poses.shape[0]
    # World.observe_team.
    if exact_global:
        for i in range(n):
            for k in range(3):
                odom[i, k] = poses[i, k]
                own_from_world[i, k] = 0.0
            anchor_own[i, 0] = anchor[0]
            anchor_own[i, 1] = anchor[1]
            heading[i] = poses[i, 2]
    else:
        _sense_into(
            poses, to_odom, drift, anchor, sigmas, noise, heading_base, initial,
            odom, own_from_world, anchor_own, heading,
        )  # fmt: skip
    # BatchedTeam.observe.
    _observe_offsets(heading, odom, anchor_own, delta, offset)
    history[step % history.shape[0]] = offset
    # BatchedTeam.exchange (the caller swaps the gossip buffers afterwards).
    gossip = known.shape[0] > 0
    if gossip:
        _gossip(known, indptr, indices, cap, known_next)
    used = 1
    if linear:
        used = _consensus_rounds(
            state, weight, previous, previous_count, weight_sum, indptr, indices, alpha, tol,
            settled, rounds, boundary, max_rounds,
        )  # fmt: skip
    # BatchedTeam.act.
    if gossip:
        points, key, stamp = _fresh_points(known_next, history, step, max_age)
        sites = np.flatnonzero(stamp == 0)
        flat, offsets = _act_fused(
            boundary, radius_min, points, key, stamp, sites, known_next, offset, anchor_own,
            delta, odom, own_from_world, gaussian, table, gain, max_speed, epsilon, unicycle,
            max_turn_rate, lookahead, centroid, converged, commands,
        )  # fmt: skip
    else:
        flat, offsets = _act_fused(
            boundary, radius_min, offset, ids, zeros, ids, all_visible, offset, anchor_own,
            delta, odom, own_from_world, gaussian, table, gain, max_speed, epsilon, unicycle,
            max_turn_rate, lookahead, centroid, converged, commands,
        )  # fmt: skip
    nv = flat.shape[0]
    if nv <= flat_out.shape[0]:
        flat_out[:nv] = flat
        offsets_out[:] = offsets
    else:
        nv = -1
    # World.advance.
    _integrate_kernel(
        poses, commands, dt, world_unicycle, world_max_speed, world_max_turn_rate, True, poses_out
    )
    return used, nv


class FusedStep:
    """A world and its batched team stepped by one compiled call per control step.

    :meth:`step` leaves both exactly as ``team.observe(world.observe_team(exact_global))``,
    ``team.exchange(graph, max_rounds)``, ``world.advance(team.act(), dt)`` would (the same
    bits), except that the team's observation arrays and commands are buffers reused from step
    to step (nobody else sees them). Raises ``ValueError`` where :func:`fused_problem` does.
    """

    def __init__(self, world: World, team: BatchedTeam, dt: float, exact_global: bool) -> None:
        problem = fused_problem(world, team)
        if problem is not None:
            raise ValueError(f"FusedStep: {problem}")
        self.world = world
        self.team = team
        self.dt = float(dt)
        self.exact_global = exact_global
        n = world.n
        p = world.params
        density = p.density
        self._density = density
        self._gaussian = isinstance(density, GaussianMixture)
        self._table = density.table if isinstance(density, GaussianMixture) else team._no_table
        self._odom = np.empty((n, 3))
        self._own_from_world = np.empty((n, 3))
        self._anchor_own = np.empty((n, 2))
        self._heading = np.empty(n)
        self._commands = np.empty((n, 3))
        # An exact observation (CVT) is certain: σ = 0 for the consensus weights, as observe_team.
        self._sigmas = np.zeros(n) if exact_global else world._sigmas
        self._heading_sigma = 0.0 if exact_global else p.heading_sigma
        self._zero_noise = np.zeros((n, 2))
        self._no_known = np.zeros((0, 0), dtype=np.uint8)
        self._static_anchor = p.anchor_waypoints.shape[0] == 0
        # Room for the cells of a typical step (a bounded Voronoi cell averages under six
        # vertices); a step that needs more recomputes them once and the room grows.
        self._flat = np.empty((8 * n + 16, 2))
        self._offsets = np.empty(n + 1, dtype=np.int64)
        if p.dynamics not in ("single_integrator", "unicycle"):
            raise ValueError(
                f"dynamics: unknown {p.dynamics!r}; allowed: single_integrator, unicycle"
            )
        self._fixed = self._pack()

    def _pack(self) -> _FixedArgs:
        """The arguments that are the same objects every step (neither the world nor the team
        rebinds them after construction), packed once into a :class:`_FixedArgs`: looking up
        and unboxing some forty attributes per step costs more than a small team's arithmetic."""
        world, team, c, p = self.world, self.team, self.team.config, self.world.params
        return _fixed_args(
            (
                world._to_odom, world._drift, self.exact_global, self._odom,
                self._own_from_world, self._anchor_own, self._heading,
                team._delta, team._offset, team._history, team._cap, c.max_age, team._linear,
                team._state, team._previous, team._previous_count, team._weight_sum, c.alpha,
                c.tolerance, team._settled, team.rounds, team._boundary,
                team._ids, team._zeros, team._all_visible, c.radius_min, self._gaussian,
                self._table, c.gain, c.max_speed, c.epsilon, c.dynamics == "unicycle",
                c.max_turn_rate, c.lookahead, team.centroid, team.converged, self._commands,
                self._flat, self._offsets,
                self.dt, p.dynamics == "unicycle", p.max_speed, p.max_turn_rate,
            )
        )  # fmt: skip

    def step(self, graph: tuple[IntArray, IntArray], max_rounds: int) -> int:
        """One control step over the undirected ``graph`` (CSR rows); returns the rounds used."""
        world, team = self.world, self.team
        if self.exact_global:
            noise, heading_base, initial = self._zero_noise, self._sigmas, False  # unread
        else:
            noise, heading_base, initial = world.sensor_draws()
        anchor = world._anchor_start if self._static_anchor else world.anchor
        if team._weight is None:
            team._weight = np.array([anchor_weight(float(x)) for x in self._sigmas])
        known = team._known
        if known is not None and team._known_next is None:
            team._known_next = np.empty_like(known)
        known_next = team._known_next
        indptr, indices = graph
        poses_out = np.empty_like(world.poses)
        used, nv = _engine_step(
            world.poses, anchor, noise, heading_base, initial, world.step_index,
            self._no_known if known is None else known,
            self._no_known if known_next is None else known_next,
            indptr, indices, max_rounds, team._weight, poses_out, self._sigmas, self._fixed,
        )  # fmt: skip
        if known is not None:
            team._known, team._known_next = known_next, known
        team._obs = obs = TeamObservation(
            world.step_index,
            world.time,
            self._odom,
            self._anchor_own,
            self._sigmas,
            self._heading,
            self._heading_sigma,
            self._density,
            self._own_from_world,
        )
        if nv >= 0:
            team._cells = (self._flat[:nv], self._offsets)
        else:
            team._cells = team.cells_after(obs)
            self._flat = np.empty((2 * team._cells[0].shape[0], 2))
            self._fixed = self._pack()
        world.moved(poses_out, self.dt)
        return int(used) if team._linear else 1

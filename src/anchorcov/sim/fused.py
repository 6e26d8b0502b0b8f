"""The engine's batched control step in one compiled call: sense, exchange, act, integrate.

A batched step (:class:`~anchorcov.agent.team.BatchedTeam`) is a handful of compiled kernels
with Python between them: the world's sensing, the team's offsets, its gossip and consensus
rounds, its cells, centroids and commands, and the world's integration. For a small team the
arithmetic is tens of microseconds, and the calls themselves (unboxing some fifty arrays,
boxing the fresh arrays they return, the Python between them) cost as much again. The
:class:`FusedStep` runs the same kernels, in the same order and on the same arrays, from one
compiled function, so a step pays one call.

It reads the world and the team only through their public bundles (the world's
:class:`~anchorcov.sim.world.SensorArrays`, the team's :class:`~anchorcov.agent.team.TeamArrays`
and :class:`~anchorcov.agent.team.Gossip`), packed once by field name into one compiled struct
(:func:`pack`): the bundles' field lists are the only lists. Truth and the robots stay apart
(DESIGN invariant 2) exactly as in the separate calls: the world's part reads truth and writes
only the robots' observations; the team's part reads only those observations and its own state
and writes the commands; the world's integration reads only the commands. The random draws stay
in Python, in the world's streams and order (:meth:`~anchorcov.sim.world.World.sensor_draws`).
Results are the same bits as ``team.observe(world.observe_team()); team.exchange();
world.advance(team.act())`` (``tests/test_fused.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields

import numpy as np
from numba import njit, typeof, types
from numba.core.extending import intrinsic
from numba.experimental import structref
from numba.experimental.structref import _Utils

from ..agent.anchor_estimate import estimate_anchors
from ..agent.gossip import fresh_points, gossip_ages
from ..agent.observation import TeamObservation
from ..agent.team import BatchedTeam
from ..agent.team_act import centroids_and_commands, observe_offsets, team_cells
from ..agent.team_consensus import consensus_rounds
from ..geometry import GaussianMixture, Uniform
from ..geometry.polygon import FloatArray, IntArray
from .dynamics import integrate_into
from .world import World, sense_into

__all__ = ["FusedStep", "fused_problem", "pack"]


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


# -- a compiled struct of named values ------------------------------------------------------------


@structref.register
class _BundleType(types.StructRef):
    """The numba type of :class:`Bundle` (its fields' names and types come from the values)."""

    def preprocess_fields(self, fields: tuple) -> tuple:
        return tuple((name, types.unliteral(t)) for name, t in fields)


class Bundle(structref.StructRefProxy):
    """Named values in one compiled struct: a compiled function that takes it unboxes one
    object instead of one per value (some forty arrays and scalars cost about 4 µs a call)."""


structref.define_boxing(_BundleType, Bundle)


@intrinsic
def _fill(typingctx: object, instance: types.Type, values: types.BaseTuple) -> tuple:
    """Set every field of the struct ``instance`` from the tuple ``values``, in field order
    (what ``instance.name = value`` does, for all fields at once and by position: a struct's
    constructor then needs no argument list of its own)."""

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        inst, tup = args
        data = _Utils(context, builder, instance).get_data_struct(inst)
        for k, (name, field_type) in enumerate(instance.field_dict.items()):
            value = context.cast(builder, builder.extract_value(tup, k), values[k], field_type)
            context.nrt.incref(builder, field_type, value)
            setattr(data, name, value)
        return context.get_dummy_value()

    return types.none(instance, values), codegen


@njit(cache=True)
def _new_bundle(t: types.TypeRef, values: tuple) -> Bundle:
    """A :class:`Bundle` of type ``t`` holding ``values`` (cached, unlike the proxy's own
    constructor, which compiles anew in every process)."""
    bundle = structref.new(t)
    _fill(bundle, values)
    return bundle


def pack(items: Sequence[tuple[str, object]]) -> Bundle:
    """One :class:`Bundle` of ``(name, value)`` pairs; a compiled function reads the values as
    ``bundle.name``. The names must be distinct."""
    names = [name for name, _ in items]
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"pack: names given twice: {', '.join(twice)}")
    t = _BundleType([(name, typeof(value)) for name, value in items])
    return _new_bundle(t, tuple(value for _, value in items))


def _fields(bundle: object) -> list[tuple[str, object]]:
    """``(name, value)`` for every field of the dataclass ``bundle``, in declaration order."""
    return [(f.name, getattr(bundle, f.name)) for f in fields(bundle)]  # type: ignore[arg-type]


# -- the step --------------------------------------------------------------------------------------


@njit(cache=True)
def _engine_step(
    poses: FloatArray,
    anchor: FloatArray,
    noise: FloatArray,
    heading_base: FloatArray,
    initial: bool,
    step: int,
    time: float,
    known: np.ndarray | None,
    known_next: np.ndarray | None,
    indptr: IntArray,
    indices: IntArray,
    max_rounds: int,
    poses_out: FloatArray,
    fx: Bundle,
) -> tuple[int, int]:
    """One control step (module docstring). Returns ``(rounds used, cell vertices)``: the cells
    are copied into ``flat_out``/``offsets_out`` when they fit (else the count is −1 and the
    caller recomputes them, the same pure function of the state this leaves). ``fx`` holds
    what stays the same from step to step: the world's sensing arrays, the team's arrays and
    this step's buffers, by name (:meth:`FusedStep._pack`). ``known`` is None on a complete
    graph (no gossip) and ``fx.table`` None for a uniform density: numba prunes those branches
    by type, so a run compiles only the gossip and density code it uses."""
    n = poses.shape[0]
    odom, own_from_world = fx.odom, fx.own_from_world
    anchor_own, heading = fx.anchor_own, fx.heading
    # World.observe_team.
    if fx.exact_global:
        for i in range(n):
            for k in range(3):
                odom[i, k] = poses[i, k]
                own_from_world[i, k] = 0.0
            anchor_own[i, 0] = anchor[0]
            anchor_own[i, 1] = anchor[1]
            heading[i] = poses[i, 2]
    else:
        sense_into(
            poses, fx.to_odom, fx.drift, anchor, fx.sigmas, noise, heading_base, initial,
            odom, own_from_world, anchor_own, heading,
        )  # fmt: skip
    # BatchedTeam.observe (its weights were set by the caller: BatchedTeam.weigh).
    delta, offset, history = fx.delta, fx.offset, fx.history
    estimate = fx.anchor_estimate
    estimate_anchors(
        fx.estimator, fx.estimator_state, anchor_own, fx.detection_sigma, time, estimate
    )
    observe_offsets(heading, odom, estimate, delta, offset)
    # Element by element, as below: slice assignments would compile numba's shape-mismatch
    # error formatting (about a second of a first run; issue 15).
    slot = history[step % history.shape[0]]
    for i in range(n):
        slot[i, 0] = offset[i, 0]
        slot[i, 1] = offset[i, 1]
    # BatchedTeam.exchange (the caller swaps the gossip buffers afterwards).
    if known is not None and known_next is not None:
        gossip_ages(known, indptr, indices, fx.cap, known_next, fx.spans)
    used = 1
    if fx.linear:
        used = consensus_rounds(
            fx.state, fx.weight, fx.previous, fx.previous_count, fx.weight_sum, indptr, indices,
            fx.alpha, fx.tol, fx.settled, fx.rounds, fx.boundary, max_rounds,
        )  # fmt: skip
    # BatchedTeam.act: the cells among the gossiped positions still in use, or, on a complete
    # graph, among the current ones (BatchedTeam.cell_inputs).
    boundary, radius_min = fx.boundary, fx.radius_min
    if known is not None and known_next is not None:
        points, key, stamp = fresh_points(known_next, history, step, fx.max_age, fx.spans)
        sites = np.flatnonzero(stamp == 0)
        flat, offsets, half = team_cells(
            boundary, radius_min, points, key, stamp, sites, known_next, fx.spans
        )
    else:
        flat, offsets, half = team_cells(
            boundary, radius_min, offset, fx.ids, fx.zeros, fx.ids, fx.all_visible, fx.spans
        )
    centroids_and_commands(
        flat, offsets, half, boundary, offset, estimate, delta, odom, own_from_world,
        fx.table, fx.spans, fx.law, fx.centroid, fx.converged, fx.commands,
    )  # fmt: skip
    nv = flat.shape[0]
    if nv <= fx.flat_out.shape[0]:
        flat_out, offsets_out = fx.flat_out, fx.offsets_out
        for v in range(nv):
            flat_out[v, 0] = flat[v, 0]
            flat_out[v, 1] = flat[v, 1]
        for i in range(n + 1):
            offsets_out[i] = offsets[i]
    else:
        nv = -1
    # World.advance.
    integrate_into(
        poses, fx.commands, fx.dt, fx.world_unicycle, fx.world_max_speed,
        fx.world_max_turn_rate, True, poses_out,
    )  # fmt: skip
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
        self._table = density.table if isinstance(density, GaussianMixture) else None
        self._odom = np.empty((n, 3))
        self._own_from_world = np.empty((n, 3))
        self._anchor_own = np.empty((n, 2))
        self._heading = np.empty(n)
        self._commands = np.empty((n, 3))
        # An exact observation (CVT) is certain: σ = 0 for the consensus weights, as observe_team.
        self._sigmas = np.zeros(n) if exact_global else world.sensing.sigmas
        self._heading_sigma = 0.0 if exact_global else p.heading_sigma
        self._zero_noise = np.zeros((n, 2))
        # Room for the cells of a typical step (a bounded Voronoi cell averages under six
        # vertices); a step that needs more recomputes them once and the room grows.
        self._flat = np.empty((8 * n + 16, 2))
        self._offsets = np.empty(n + 1, dtype=np.int64)
        if p.dynamics not in ("single_integrator", "unicycle"):
            raise ValueError(
                f"dynamics: unknown {p.dynamics!r}; allowed: single_integrator, unicycle"
            )
        self._fixed = self._pack()
        #: The last step's observation (its arrays are the buffers the next step overwrites):
        #: the engine maps the robots' workspace centres with its ``own_from_world``.
        self.observation: TeamObservation | None = None

    def _pack(self) -> Bundle:
        """What is the same object every step (neither the world nor the team rebinds it after
        construction), packed once: the world's and the team's bundles, this step's buffers and
        the plant's limits. Looking up and unboxing some forty values per step costs more than a
        small team's arithmetic."""
        p = self.world.params
        own = {
            "exact_global": self.exact_global,
            "odom": self._odom,
            "own_from_world": self._own_from_world,
            "anchor_own": self._anchor_own,
            # Writable for every method (the world's σ are read-only, CVT's zeros are not):
            # one compiled step serves both.
            "detection_sigma": np.array(self._sigmas, dtype=np.float64),
            "heading": self._heading,
            "table": self._table,
            "commands": self._commands,
            "flat_out": self._flat,
            "offsets_out": self._offsets,
            "dt": self.dt,
            "world_unicycle": p.dynamics == "unicycle",
            "world_max_speed": float(p.max_speed),
            "world_max_turn_rate": float(p.max_turn_rate),
        }
        return pack([*_fields(self.world.sensing), *_fields(self.team.arrays), *own.items()])

    def step(self, graph: tuple[IntArray, IntArray], max_rounds: int) -> int:
        """One control step over the undirected ``graph`` (CSR rows); returns the rounds used."""
        world, team = self.world, self.team
        if self.exact_global:
            noise, heading_base, initial = self._zero_noise, self._sigmas, False  # unread
        else:
            noise, heading_base, initial = world.sensor_draws()
        sensing = world.sensing
        anchor = sensing.anchor_start if sensing.static_anchor else world.anchor
        # The weights come from the first estimate's variance, which every estimator starts at
        # the first detection's σ² (agent.anchor_estimate): known before the call runs it.
        team.weigh(self._sigmas * self._sigmas)
        gossip = team.gossip
        known = None if gossip is None else gossip.ages
        spare = None if gossip is None else gossip.spare
        indptr, indices = graph
        poses_out = np.empty_like(world.poses)
        used, nv = _engine_step(
            world.poses, anchor, noise, heading_base, initial, world.step_index, world.time,
            known, spare, indptr, indices, max_rounds, poses_out, self._fixed,
        )  # fmt: skip
        if gossip is not None:
            gossip.swap()
        obs = TeamObservation(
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
        self.observation = obs
        if nv >= 0:
            team.stepped(obs, (self._flat[:nv], self._offsets))
        else:
            team.stepped(obs, None)
            self._flat = np.empty((2 * team.cells[0].shape[0], 2))
            self._fixed = self._pack()
        world.moved(poses_out, self.dt)
        return int(used)

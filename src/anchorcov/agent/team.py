"""The whole team's AOC step as arrays: what N :class:`CoverageAgent` objects compute, batched.

:class:`~anchorcov.agent.agent.CoverageAgent` is the reference: one robot, one object, messages
through the byte encoding, exactly what a robot process runs. Simulating N of them costs Python
work per robot per round. :class:`BatchedTeam` computes the same step for the whole team with a
few compiled calls (one, world included, through :mod:`anchorcov.sim.fused`), for the
configurations :func:`batch_problem` allows, through the same law (:mod:`anchorcov.agent.law`):
the consensus rounds of :mod:`~anchorcov.agent.team_consensus`, the gossip ages of
:mod:`~anchorcov.agent.gossip`, the act step of :mod:`~anchorcov.agent.team_act` (each module's
docstring says why the arrays compute what the agents do). Its state is one public bundle,
:class:`TeamArrays`, which the one-call step reads by name.

Results equal the per-agent path to rounding (``tests/test_team.py`` compares them on random
teams, frames, graphs and densities); the two paths are each deterministic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..geometry import GaussianMixture, Square, Uniform, cell_moments_packed, wrap_angle
from ..geometry._parallel import spans_for
from ..geometry.polygon import FloatArray, IntArray
from ..geometry.regions import square_sides
from .agent import AgentConfig
from .anchor_estimate import estimate_anchors, new_estimate_state, variance_weight
from .consensus import ConsensusMethod
from .gossip import fresh_points, gossip_ages
from .observation import TeamObservation
from .safety import RELAXED, STOPPED, UNCHANGED, SafetyStats, reach, safe_commands
from .team_act import (
    centroids_and_commands,
    observe_offsets,
    own_to_world,
    team_cells,
    team_commands,
    to_own_frames,
    world_to_own,
)
from .team_consensus import boundary_from_state, consensus_rounds

__all__ = ["BatchedTeam", "Gossip", "RobotView", "TeamArrays", "batch_problem"]

#: Consensus methods the batched path runs (the others go through the agents).
BATCHED_CONSENSUS = (None, ConsensusMethod.LINEAR)

#: The safety filter's neighbour search compares every (robot, position in use) pair up to
#: this many pairs, and searches a k-d tree above (the brute force's arrays grow as N²).
_BRUTE_PAIRS = 20_000

#: AgentConfig fields that must be equal across the team for the batched path.
_SHARED = (
    "consensus", "alpha", "tolerance", "law", "radius_min", "max_age", "safety", "estimator",
)  # fmt: skip


def batch_problem(configs: Sequence[AgentConfig], drop: float) -> str | None:
    """Why this team cannot take the batched path (``None``: it can).

    Supported: robot ids ``0 … N−1`` in order, one configuration shared by all but the
    proposals, consensus ``linear`` or none, and a lossless network (a lost message is a draw
    of the bus's random stream, which only the per-agent path makes).
    """
    if not configs:
        return "no robots"
    if [c.robot_id for c in configs] != list(range(len(configs))):
        return "robot ids are not 0 … N−1 in order"
    first = configs[0]
    for name in _SHARED:
        if any(getattr(c, name) != getattr(first, name) for c in configs):
            return f"robots differ in {name}"
    if first.consensus not in BATCHED_CONSENSUS:
        return f"consensus {first.consensus} is per-agent only"
    if drop > 0:
        return "lossy network"
    return None


@dataclass(frozen=True, eq=False)
class TeamArrays:
    """The batched team's state, by name: the arrays its compiled step reads and writes in
    place, and the constants it reads. The team never rebinds them after construction, so a
    compiled caller may hold them (:mod:`anchorcov.sim.fused` packs them once, by field name).

    Per robot *i* (row *i*): ``anchor_estimate`` its anchor estimate ``ⁱp̂_AP`` (own frame;
    the detection without an estimator), ``estimator_state`` its anchor estimator's state
    (:func:`~anchorcov.agent.anchor_estimate.update_anchor_estimate`), ``delta`` δ_i,
    ``offset`` the anchor-relative position o_i it sends, ``state`` its consensus state
    ``(r, cos θ, sin θ)``, ``boundary`` the ``(r, θ)`` it reports, ``weight`` its consensus
    weight ``w_i`` (set once, from the first estimate's variance: the first detection's
    σ²_AP), ``previous``/``previous_count``/``weight_sum`` the neighbourhood of its last round
    (the admission lag), ``settled`` its stopping rule, ``rounds`` its rounds so far,
    ``centroid`` the point it heads for and ``converged`` its ε test. ``history`` (max_age + 1,
    N, 2) the offsets of the last steps (gossiped positions are read from it by age); ``ids``,
    ``zeros``, ``all_visible`` the constant view of a complete graph (``all_visible`` a view
    with no columns: every robot sees every robot). ``law`` the packed
    :class:`~anchorcov.agent.law.ControlLaw`; ``spans`` the kernels' threads for this team's
    size (:func:`~anchorcov.geometry._parallel.spans_for`: None runs them serially); the rest
    are the shared configuration (``estimator`` the packed
    :class:`~anchorcov.agent.anchor_estimate.AnchorEstimator`).
    """

    anchor_estimate: FloatArray
    estimator_state: FloatArray
    estimator: FloatArray
    delta: FloatArray
    offset: FloatArray
    history: FloatArray
    state: FloatArray
    boundary: FloatArray
    weight: FloatArray
    previous: np.ndarray
    previous_count: IntArray
    weight_sum: FloatArray
    settled: np.ndarray
    rounds: IntArray
    centroid: FloatArray
    converged: np.ndarray
    ids: IntArray
    zeros: IntArray
    all_visible: np.ndarray
    law: FloatArray
    spans: int | None
    linear: bool
    alpha: float
    tol: float
    radius_min: float
    max_age: int
    cap: int


class Gossip:
    """The relayed-position ages (:mod:`~anchorcov.agent.gossip`), double-buffered: a step's
    merge reads :attr:`ages` and writes :attr:`spare`, then :meth:`swap` makes it current."""

    def __init__(self, n: int, cap: int) -> None:
        # Ages up to cap, and cap + 1 while merging, must fit the dtype.
        dtype = np.uint8 if cap < 2**8 - 1 else np.uint16 if cap < 2**16 - 1 else np.int64
        self.ages = np.full((n, n), cap, dtype=dtype)
        self.spare = np.empty_like(self.ages)

    def swap(self) -> None:
        self.ages, self.spare = self.spare, self.ages


class BatchedTeam:
    """N robots running :class:`~anchorcov.agent.agent.CoverageAgent`'s step as arrays.

    Same protocol as the agents, for the whole team: :meth:`observe`, :meth:`exchange` (the
    rounds of one step), :meth:`act`. Built from the agents' configurations; raises
    ``ValueError`` where :func:`batch_problem` finds the team unsupported. ``arrays`` is its
    state (:class:`TeamArrays`); ``gossip`` the ages of what each robot has heard of the others
    (``None`` on a complete graph, where every robot hears every current position directly).
    """

    def __init__(self, configs: Sequence[AgentConfig], complete_graph: bool = True) -> None:
        problem = batch_problem(configs, 0.0)
        if problem is not None:
            raise ValueError(f"BatchedTeam: {problem}")
        c = configs[0]
        self.config = c
        self.n = n = len(configs)
        radius = np.array([cfg.radius for cfg in configs], dtype=np.float64)
        angle = np.array([cfg.angle for cfg in configs], dtype=np.float64)
        linear = c.consensus is ConsensusMethod.LINEAR
        wrapped = np.asarray(wrap_angle(angle), dtype=np.float64).reshape(n)
        self.arrays = a = TeamArrays(
            anchor_estimate=np.zeros((n, 2)),
            estimator_state=new_estimate_state(n),
            estimator=c.estimator.packed(),
            delta=np.zeros(n),
            offset=np.zeros((n, 2)),
            history=np.zeros((c.max_age + 1, n, 2)),
            state=np.column_stack([radius, np.cos(wrapped), np.sin(wrapped)]),
            # (r, θ) as the agents report it: the proposal without consensus (θ as configured),
            # else the consensus state's (r, atan2(s, c)).
            boundary=np.column_stack([radius, angle]),
            weight=np.zeros(n),
            previous=np.zeros((n, n), dtype=np.bool_),
            previous_count=np.zeros(n, dtype=np.int64),
            weight_sum=np.zeros(n),
            settled=np.zeros(n, dtype=np.bool_),
            rounds=np.zeros(n, dtype=np.int64),
            centroid=np.zeros((n, 2)),
            converged=np.zeros(n, dtype=np.bool_),
            ids=np.arange(n, dtype=np.int64),
            zeros=np.zeros(n, dtype=np.int64),
            all_visible=np.zeros((n, 0), dtype=np.uint8),
            law=c.law.packed(),
            spans=spans_for(n),
            linear=linear,
            alpha=float(c.alpha),
            tol=float(c.tolerance),
            radius_min=float(c.radius_min),
            max_age=int(c.max_age),
            cap=int(c.max_age) + 1,
        )
        if linear:
            boundary_from_state(a.state, a.boundary)
        self._weighted = False
        self.gossip = None if complete_graph else Gossip(n, a.cap)
        self._obs: TeamObservation | None = None
        self._cells: tuple[FloatArray, IntArray] | None = None
        # Per robot, the safety filter's counts (steps, filtered, infeasible, failures).
        self._safety_counts = np.zeros((n, 4), dtype=np.int64)

    @property
    def safety_stats(self) -> list[SafetyStats]:
        """Per robot, what the safety filter did so far (all zero without one); fresh
        objects, as each :class:`CoverageAgent`'s ``safety_stats``."""
        return [SafetyStats(*map(int, row)) for row in self._safety_counts]

    # -- observe ---------------------------------------------------------------------------
    def weigh(self, variance: FloatArray) -> None:
        """Set each robot's consensus weight ``w_i = 1/(σ̂_i² + σ₀²)`` from the per-axis variance
        of its anchor estimate, once (the first observation's, which every estimator starts at
        the first detection's σ²_AP; later calls change nothing, as the agents' weights are
        fixed)."""
        if not self._weighted:
            self.arrays.weight[:] = [variance_weight(float(x)) for x in variance]
            self._weighted = True

    def observe(self, obs: TeamObservation) -> None:
        """This step's observations: each robot's anchor estimate ``ⁱp̂_AP`` from its detection
        (:func:`~anchorcov.agent.anchor_estimate.estimate_anchors`), heading offsets ``δ_i`` and
        the offsets ``o_i`` each robot will send (``agent.partition.anchor_offset``, row-wise)."""
        if obs.odometry.shape[0] != self.n:
            raise ValueError(f"BatchedTeam.observe: {obs.odometry.shape[0]} rows for {self.n}")
        a = self.arrays
        self._obs = obs
        # A writable copy of σ: the world's is read-only, an exact observation's (CVT) is not,
        # and numba would compile the estimator once for each.
        sigmas = np.array(obs.anchor_sigma, dtype=np.float64)
        estimate_anchors(
            a.estimator, a.estimator_state, obs.anchor, sigmas, obs.time, a.anchor_estimate
        )
        observe_offsets(obs.heading, obs.odometry, a.anchor_estimate, a.delta, a.offset)
        a.history[obs.step % a.history.shape[0]] = a.offset
        self.weigh(a.estimator_state[:, 4])

    # -- exchange --------------------------------------------------------------------------
    def exchange(self, graph: tuple[IntArray, IntArray], max_rounds: int) -> int:
        """Run this step's message rounds over the undirected ``graph`` (CSR rows
        ``(indptr, indices)``, :func:`~anchorcov.sim.network.neighbours`) until every robot's
        consensus is settled or ``max_rounds``; returns the rounds used."""
        self._require_obs()
        a = self.arrays
        indptr, indices = graph
        if self.gossip is not None:
            gossip_ages(self.gossip.ages, indptr, indices, a.cap, self.gossip.spare, a.spans)
            self.gossip.swap()
        if not a.linear:
            return 1
        return consensus_rounds(
            a.state, a.weight, a.previous, a.previous_count, a.weight_sum, indptr, indices,
            a.alpha, a.tol, a.settled, a.rounds, a.boundary, max_rounds,
        )  # fmt: skip

    @property
    def boundary(self) -> FloatArray:
        """(N, 2) every robot's current ``(r, θ)`` (θ in the common heading reference); a
        fresh array."""
        return self.arrays.boundary.copy()

    @property
    def workspace_centres(self) -> FloatArray:
        """(N, 2) the centre of every robot's ``ⁱQ`` in its own frame, its anchor estimate
        ``ⁱp̂_AP`` (eq. (5)), as :attr:`CoverageAgent.workspace_centre
        <anchorcov.agent.agent.CoverageAgent.workspace_centre>`; a fresh array."""
        self._require_obs()
        return self.arrays.anchor_estimate.copy()

    @property
    def rounds(self) -> IntArray:
        """(N,) every robot's consensus rounds so far."""
        return self.arrays.rounds

    @property
    def centroid(self) -> FloatArray:
        """(N, 2) the point each robot heads for after :meth:`act` (its centroid), own frame."""
        return self.arrays.centroid

    @property
    def converged(self) -> np.ndarray:
        """(N,) each robot's own test ``‖C_i − p_i‖ ≤ ε`` after :meth:`act`."""
        return self.arrays.converged

    @property
    def consensus_converged(self) -> bool:
        return not self.arrays.linear or bool(self.arrays.settled.all())

    # -- act ---------------------------------------------------------------------------------
    def act(self) -> FloatArray:
        """Every robot's cell and centroid; returns the body-frame commands ``(N, 3)``."""
        obs = self._require_obs()
        a = self.arrays
        inputs = self.cell_inputs(obs.step)
        flat, offsets, half = team_cells(a.boundary, a.radius_min, *inputs, a.spans)
        density = obs.density
        commands = np.empty((self.n, 3))
        if isinstance(density, Uniform | GaussianMixture):
            table = density.table if isinstance(density, GaussianMixture) else None
            centroids_and_commands(
                flat, offsets, half, a.boundary, a.offset, a.anchor_estimate, a.delta, obs.odometry,
                obs.own_from_world, table, a.spans, a.law, a.centroid, a.converged, commands,
            )  # fmt: skip
        else:
            # Any other density: its own moments code, on the cells mapped to the world frame.
            own_flat = to_own_frames(flat, offsets, a.anchor_estimate, a.delta)
            world_flat, about = own_to_world(
                own_flat, offsets, obs.own_from_world, obs.odometry[:, :2]
            )
            moments = cell_moments_packed(world_flat, offsets, density, about, need_cost=False)
            a.centroid[:] = world_to_own(moments.centroid, obs.own_from_world)
            team_commands(
                a.law, a.centroid, offsets, half, a.boundary, a.anchor_estimate, a.delta,
                obs.odometry,
                a.converged, commands,
            )  # fmt: skip
        self._cells = (flat, offsets)
        if self.config.safety is not None:
            self.filter_commands(commands, inputs[:3])
        return commands

    def filter_commands(
        self, commands: FloatArray, known: tuple[FloatArray, IntArray, IntArray] | None = None
    ) -> None:
        """The safety filter on the ``(N, 3)`` body-frame ``commands``, in place: the agents'
        own :func:`~anchorcov.agent.safety.safe_commands` for the whole team at once, each
        robot against the team it knows (:meth:`team_of`, with the age of each position) in
        its own workspace (:meth:`workspace_of`), at its odometry pose. ``known``: the
        positions in use, ``(points, key, stamp)`` of :meth:`cell_inputs` (recomputed when
        None).

        Only the rows that can bind are gathered (:meth:`_nearby`); a robot with a broken row
        that needs its QP reads its whole view (:meth:`_view`), as the filter requires."""
        obs = self._require_obs()
        safety, law = self.config.safety, self.config.law
        assert safety is not None
        a = self.arrays
        if known is None:
            known = self.cell_inputs(obs.step)[:3]
        sides = None
        if safety.boundary:
            # workspace_of(i)'s sides for every robot, without building (and checking) Squares
            # (the angle unwrapped: only its cosine and sine enter).
            half = np.maximum(a.boundary[:, 0], a.radius_min)
            sides = square_sides(a.anchor_estimate, half, a.boundary[:, 1] - a.delta)
        owner, ages, neighbours = self._nearby(commands, known)
        out, status = safe_commands(
            commands, obs.odometry, owner, neighbours, ages, sides, law, safety, self._view
        )
        commands[:] = out
        counts = self._safety_counts
        counts[:, 0] += 1
        for i in [i for i, st in enumerate(status) if st != UNCHANGED]:
            counts[i, 1] += 1
            counts[i, 2] += status[i] == RELAXED
            counts[i, 3] += status[i] == STOPPED

    def _nearby(
        self, commands: FloatArray, known: tuple[FloatArray, IntArray, IntArray]
    ) -> tuple[IntArray, IntArray, FloatArray]:
        """Every robot's rows that can bind, as ``(owner, ages, neighbours)`` sorted by owner
        then id (:meth:`team_of`'s order, less itself): the positions within each robot's
        :func:`~anchorcov.agent.safety.reach`, in its own frame. Distances are the same in
        every frame, so they are found among the anchor-relative offsets in use: every
        (robot, position) pair at once for a small team, one k-d tree of the current offsets
        for a large one."""
        safety, law = self.config.safety, self.config.law
        assert safety is not None
        a = self.arrays
        points, key, stamp = known
        n = self.n
        # ‖û‖ without the frame change: a rotation keeps it; a unicycle's is ‖(v, l ω)‖.
        if law.dynamics == "unicycle":
            ahead = safety.projection
            speed = np.hypot(commands[:, 0], ahead * commands[:, 2])
        else:
            ahead = 0.0
            speed = np.hypot(commands[:, 0], commands[:, 1])
        farthest = safety.distance + ahead + float(stamp.max(initial=0)) * law.max_speed * safety.dt
        # The robot's point is within l of p_i, and p_i is o_i in the anchor-relative frame
        # up to the rounding of the frame change (the slack).
        slack = 1e-9 * (1.0 + float(np.abs(points).max(initial=0.0)))
        radius = reach(speed, farthest, safety.gain) + ahead + slack
        if not (np.isfinite(points).all() and np.isfinite(radius).all()):
            # A non-finite position or command: no search; every row (the filter stops the
            # robots it concerns).
            parts = [self._view_offsets(i) for i in range(n)]
            owner, ages, rows = (np.concatenate(column) for column in zip(*parts, strict=True))
            return owner, ages, self._own_frames(owner, rows)
        if n * points.shape[0] <= _BRUTE_PAIRS:
            dx = a.offset[:, 0, None] - points[None, :, 0]
            dy = a.offset[:, 1, None] - points[None, :, 1]
            d2 = dx * dx + dy * dy
            # By owner, then entry: by id (fresh_points' order, one age per robot a view uses).
            owner, entry = np.nonzero(d2 <= (radius * radius)[:, None])
            keep = key[entry] != owner
            if self.gossip is not None:
                keep &= self.gossip.ages[owner, key[entry]] == stamp[entry]
            owner, entry = owner[keep], entry[keep]
            return owner, stamp[entry], self._own_frames(owner, points[entry])
        # A large team: a k-d tree of the N current offsets, searched out to each radius plus
        # the farthest any position in use lies from its robot's current one (entries come by
        # robot, its own current one among them), every pair at once, then the exact test on
        # the position each robot holds: the same pairs as the brute force's, by owner and id.
        drift = points - a.offset[key]
        spread = math.sqrt(float((drift[:, 0] * drift[:, 0] + drift[:, 1] * drift[:, 1]).max()))
        # Imported here: a small team, and every robot process, never needs SciPy's spatial.
        from scipy.spatial import cKDTree

        pairs = cKDTree(a.offset).query_pairs(float(radius.max()) + spread, output_type="ndarray")
        both = np.concatenate([pairs, pairs[:, ::-1]])
        both = both[np.argsort(both[:, 0] * n + both[:, 1])]
        owner, other = both[:, 0], both[:, 1]
        if self.gossip is None:
            ages = np.zeros(other.size, dtype=np.int64)
            held = a.offset[other]
        else:
            ages = self.gossip.ages[owner, other].astype(np.int64)
            depth = a.history.shape[0]
            held = a.history[(self._require_obs().step - ages) % depth, other]
        gap = a.offset[owner] - held
        near = gap[:, 0] * gap[:, 0] + gap[:, 1] * gap[:, 1] <= (radius * radius)[owner]
        keep = near & (other != owner) & (ages <= a.max_age)
        owner = owner[keep]
        return owner, ages[keep], self._own_frames(owner, held[keep])

    def _own_frames(self, owner: IntArray, rows: FloatArray) -> FloatArray:
        """Anchor-relative ``rows`` into the frames of their ``owner`` robots (sorted)."""
        self._require_obs()
        a = self.arrays
        indptr = np.searchsorted(owner, np.arange(self.n + 1))
        return to_own_frames(rows, indptr, a.anchor_estimate, a.delta)

    def _view(self, i: int) -> tuple[FloatArray, IntArray]:
        """Robot *i*'s every known position but its own, in its own frame (:meth:`team_of`'s),
        and the age of each."""
        owner, ages, offsets = self._view_offsets(i)
        self._require_obs()
        a = self.arrays
        points = to_own_frames(
            np.ascontiguousarray(offsets), np.array([0, owner.size]), a.anchor_estimate[i : i + 1],
            a.delta[i : i + 1],
        )  # fmt: skip
        return points, ages

    def _view_offsets(self, i: int) -> tuple[IntArray, IntArray, FloatArray]:
        """Robot *i*'s whole view but itself, anchor-relative: ``(owner, ages, offsets)``
        (:meth:`team_of`'s positions before the frame change), by id."""
        a = self.arrays
        if self.gossip is None:
            known = np.arange(self.n)
            ages = np.zeros(self.n, dtype=np.int64)
            offsets = a.offset
        else:
            row = self.gossip.ages[i]
            known = np.flatnonzero(row <= a.max_age)
            ages = row[known].astype(np.int64)
            depth = a.history.shape[0]
            offsets = a.history[(self._require_obs().step - ages) % depth, known]
        other = known != i
        return np.full(int(other.sum()), i, dtype=np.int64), ages[other], offsets[other]

    def cell_inputs(self, step: int) -> tuple[FloatArray, IntArray, IntArray, IntArray, np.ndarray]:
        """``(points, key, stamp, sites, view)`` of
        :func:`~anchorcov.geometry.voronoi.cells_with_views` at ``step``: every position some
        robot still uses and who sees which."""
        a = self.arrays
        if self.gossip is None:
            return a.offset, a.ids, a.zeros, a.ids, a.all_visible
        points, key, stamp = fresh_points(self.gossip.ages, a.history, step, a.max_age, a.spans)
        # A robot's own current position is the entry (i, age 0); entries are by key.
        return points, key, stamp, np.flatnonzero(stamp == 0), self.gossip.ages

    def stepped(self, obs: TeamObservation, cells: tuple[FloatArray, IntArray] | None) -> None:
        """Take a step that a compiled caller ran on :attr:`arrays` (:mod:`anchorcov.sim.fused`):
        its observation and the packed cells it computed, or ``None`` to recompute them from
        the state it left (the same pure function of it)."""
        self._obs = obs
        if cells is None:
            a = self.arrays
            flat, offsets, _ = team_cells(
                a.boundary, a.radius_min, *self.cell_inputs(obs.step), a.spans
            )
            cells = (flat, offsets)
        self._cells = cells

    @property
    def cells(self) -> tuple[FloatArray, IntArray]:
        """The last packed cells ``(flat, offsets)``, in the anchor-relative frame."""
        if self._cells is None:
            raise RuntimeError("BatchedTeam: act() must be called before reading cells")
        return self._cells

    def cells_in_own_frames(self) -> list[FloatArray]:
        """Each robot's last cell in its own frame (for inspection and tests)."""
        self._require_obs()
        flat, offsets = self.cells
        a = self.arrays
        own = to_own_frames(flat, offsets, a.anchor_estimate, a.delta)
        return [own[offsets[i] : offsets[i + 1]].copy() for i in range(self.n)]

    def team_of(self, i: int) -> tuple[FloatArray, int, list[int]]:
        """Robot *i*'s ``ⁱP``: itself and every robot it knows within ``max_age``, by id, in
        its own frame, with its index and the ids (as :meth:`CoverageAgent.team_in_own_frame`)."""
        obs = self._require_obs()
        a = self.arrays
        if self.gossip is None:
            known = np.arange(self.n)
            offsets = a.offset
        else:
            # Array indexing, not a Python loop over the known robots: the safety filter calls
            # this for every robot every step (the same values, gathered at once).
            row = self.gossip.ages[i]
            known = np.flatnonzero(row <= a.max_age)
            depth = a.history.shape[0]
            offsets = a.history[(obs.step - row[known].astype(np.int64)) % depth, known]
        points = to_own_frames(
            np.ascontiguousarray(offsets, dtype=np.float64),
            np.array([0, known.shape[0]]),
            a.anchor_estimate[i : i + 1],
            a.delta[i : i + 1],
        )
        own = int(np.searchsorted(known, i))  # ids are increasing, and i is among them
        points[own] = obs.odometry[i, :2]
        return np.ascontiguousarray(points), own, known.tolist()

    def workspace_of(self, i: int) -> Square:
        """Robot *i*'s ``ⁱQ`` in its own frame."""
        self._require_obs()
        a = self.arrays
        r, theta = a.boundary[i]
        half = max(float(r), a.radius_min)
        return Square(a.anchor_estimate[i], half, float(wrap_angle(float(theta) - a.delta[i])))

    def views(self) -> list[RobotView]:
        """Every robot's own view after :meth:`act`, read like a :class:`CoverageAgent`'s
        (``team_in_own_frame()``, ``workspace()``, ``centroid``, ``cell``), for observers."""
        return [RobotView(self, i) for i in range(self.n)]

    def _require_obs(self) -> TeamObservation:
        if self._obs is None:
            raise RuntimeError("BatchedTeam: observe() must be called before exchange or act")
        return self._obs


class RobotView:
    """Robot *i* of a :class:`BatchedTeam`, seen through the agent's read-only interface."""

    def __init__(self, team: BatchedTeam, index: int) -> None:
        self._team = team
        self._i = index

    @property
    def centroid(self) -> FloatArray:
        return self._team.centroid[self._i].copy()

    @property
    def cell(self) -> FloatArray:
        return self._team.cells_in_own_frames()[self._i]

    @property
    def boundary(self) -> tuple[float, float]:
        r, theta = self._team.arrays.boundary[self._i]
        return float(r), float(theta)

    def team_in_own_frame(self) -> tuple[FloatArray, int, list[int]]:
        """``ⁱP``: itself and every robot it knows within ``max_age``, by id (as the agent)."""
        return self._team.team_of(self._i)

    def workspace(self) -> Square:
        """``ⁱQ`` in the robot's own frame."""
        return self._team.workspace_of(self._i)

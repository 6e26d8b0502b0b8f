"""One robot's brain: ``observe → exchange (consensus rounds) → act``.

DESIGN invariant 1: this module sees only what the robot could know (its
:class:`~anchorcov.agent.observation.Observation` and its neighbours' messages). The same class
runs in the simulator, in a process of its own over the network, and on a robot.

Per control step (Algorithm 1):
1. ``observe(obs)``: odometry pose, anchor detection (σ_AP), heading in the common reference,
   density in its own frame. The detection goes through the robot's anchor estimator
   (:mod:`anchorcov.agent.anchor_estimate`; ``none``, the paper's, keeps it as it is), and the
   estimate ``ⁱp̂_AP`` stands for ``ⁱp_AP`` in everything below.
2. For each consensus round: ``message(round)`` → transport → ``receive(messages)``. The boundary
   ``b_i = (r_i, θ_i)`` is updated by the chosen consensus (paper-notes §1–2); every message also
   carries the robot's anchor-relative position ``o_i``.
3. ``act()``: rebuild the team in its own frame (eq. (8)), build
   ``ⁱQ`` from its anchor estimate and the agreed ``(r*, θ*)`` (eq. (5)), compute its own
   cell and centroid (eq. (4)) and command ``ṗ = k(C − p)`` (paper-notes §5).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..geometry import Square, cell_moments_packed, voronoi_cells_packed
from ..geometry.polygon import EMPTY, FloatArray
from .anchor_estimate import (
    SIGMA_FLOOR,
    AnchorEstimator,
    new_estimate_state,
    update_anchor_estimate,
    variance_weight,
)
from .consensus import BoundaryConsensus, ConsensusDomainError, ConsensusMethod
from .law import ControlLaw, lloyd_command
from .messages import AgentMessage
from .observation import Command, Observation
from .partition import anchor_offset, heading_offset, local_workspace, rebuild_team
from .safety import SafetyConfig, SafetyStats, safe_command

__all__ = ["SIGMA_FLOOR", "AgentConfig", "CoverageAgent", "anchor_weight"]

_NEVER = (-1, (0.0, 0.0))

# The law's Python body (agent.law): a robot compiles nothing for it, and keeps CPython's math.
_command = lloyd_command.py_func
# The anchor estimator's Python body, for the same reason.
_estimate = update_anchor_estimate.py_func


def anchor_weight(anchor_sigma: float) -> float:
    """Consensus weight ``w_i ∝ 1/σ²_AP,i`` (eq. (6)), floored at ``SIGMA_FLOOR``: the
    :func:`~anchorcov.agent.anchor_estimate.variance_weight` of a detection's variance."""
    return variance_weight(anchor_sigma * anchor_sigma)


@dataclass(frozen=True)
class AgentConfig:
    """Everything a robot is configured with before it starts (no world state)."""

    robot_id: int
    radius: float
    angle: float
    consensus: ConsensusMethod | None = ConsensusMethod.LINEAR
    alpha: float = 0.5
    tolerance: float = 1e-6
    #: The control law's parameters (gain, speed limit, dynamics, ε, …).
    law: ControlLaw = field(default_factory=ControlLaw)
    #: The smallest half-width the robot will build ``ⁱQ`` with. Only the paper's ``literal``
    #: consensus drives the agreed radius below it (it decays to 0, paper-notes §1); the robot then
    #: covers the smallest workspace it accepts instead of a degenerate one.
    radius_min: float = 1e-3
    #: Oldest relayed position (in control steps) the robot still partitions against. Positions
    #: of robots that are not direct neighbours arrive by gossip, one hop per step, so this must
    #: exceed the graph's diameter; a robot not heard of for longer is presumed gone.
    max_age: int = 50
    #: The collision-avoidance filter of its command (:mod:`anchorcov.agent.safety`); None:
    #: none (robots are points that pass through each other, the paper's setting).
    safety: SafetyConfig | None = None
    #: How it filters its anchor detections (:mod:`anchorcov.agent.anchor_estimate`); the
    #: default, ``none``, is the paper: each step's detection as it comes.
    estimator: AnchorEstimator = field(default_factory=AnchorEstimator)


class CoverageAgent:
    """Anchor-oriented coverage for one robot.

    ``consensus=None`` keeps the robot's own proposal (the ``aoc-nc`` baseline, and ``cvt`` whose
    proposal is the nominal workspace).
    """

    def __init__(self, config: AgentConfig) -> None:
        self.config = config
        self._law = tuple(config.law.packed().tolist())
        self._consensus: BoundaryConsensus | None = None
        self._obs: Observation | None = None
        self._delta = 0.0
        self._offset = np.zeros(2)
        self._estimator = config.estimator.packed()
        #: The anchor estimator's state (:data:`~anchorcov.agent.anchor_estimate.STATE_SIZE`).
        self._anchor_state = new_estimate_state()
        #: ``ⁱp̂_AP``: this step's anchor estimate in its own frame, and its per-axis variance.
        self._anchor = np.zeros(2)
        self._anchor_variance = 0.0
        #: Latest known anchor-relative position of every other robot, with the step at which
        #: that robot measured it: heard directly or relayed by neighbours (multi-hop gossip).
        self._known: dict[int, tuple[int, tuple[float, float]]] = {}
        #: Robots it was told are gone, with the stamp of the last position it held of each:
        #: relayed copies no newer than that do not bring them back (:meth:`forget`).
        self._gone: dict[int, int] = {}
        self._relayed = False
        self.cell: FloatArray = EMPTY
        self.centroid: FloatArray = np.zeros(2)
        self.converged = False
        #: Set when the consensus update left its domain (only the paper's ``literal`` form can:
        #: its radius goes ≤ 0). The robot then keeps its last valid boundary and stops updating.
        self.consensus_failed = False
        #: What the safety filter did so far (all zero without one).
        self.safety_stats = SafetyStats()

    # -- observe ---------------------------------------------------------------------------
    def observe(self, obs: Observation) -> None:
        """Take this step's observation (own frame only) and start a new exchange."""
        self._obs = obs
        state = self._anchor_state
        _estimate(
            self._estimator, state, float(obs.anchor[0]), float(obs.anchor[1]),
            obs.anchor_sigma, obs.time,
        )  # fmt: skip
        self._anchor = np.array([state[0], state[1]])
        self._anchor_variance = float(state[4])
        self._delta = heading_offset(obs.heading, obs.pose.theta)
        self._offset = anchor_offset(obs.position, self._anchor, self._delta)
        self._relayed = False
        if self._consensus is None and self.config.consensus is not None:
            # The weight is fixed at the first observation (eq. (6)): its estimate's variance,
            # which every estimator starts at the first detection's σ² (docs/estimator.md).
            c = self.config
            self._consensus = BoundaryConsensus(
                c.robot_id,
                c.radius,
                c.angle,
                variance_weight(self._anchor_variance),
                c.consensus,
                c.alpha,
                c.tolerance,
            )

    # -- exchange ----------------------------------------------------------------------------
    def message(self, round_index: int) -> AgentMessage:
        """The message for this round: id, step, anchor-relative position and boundary state."""
        obs = self._require_obs()
        if self._consensus is not None:
            fields = self._consensus.message_fields()
        else:
            fields = {
                "radius": self.config.radius,
                "angle": self.config.angle,
                "weight": variance_weight(self._anchor_variance),
            }
        return AgentMessage(
            robot_id=self.config.robot_id,
            step=obs.step,
            round=round_index % 2**16,  # the wire field is a uint16
            anchor_offset=(float(self._offset[0]), float(self._offset[1])),
            relay=tuple(
                (j, stamp, offset[0], offset[1])
                for j, (stamp, offset) in sorted(self._known.items())
                if stamp <= obs.step
            ),
            **fields,
        )

    def receive(
        self, messages: Sequence[AgentMessage], ages: Mapping[int, int] | None = None
    ) -> None:
        """One round's messages from neighbours: update the boundary, remember positions (the
        senders' own and those they relay), keeping the freshest stamp per robot.

        ``ages``: for a sender, how many steps before this one it measured the position it
        sends, where a transport hands a held message over again (the wall-clock node,
        runtime/neighbours.py); absent, 0 (the lock-stepped paths: sent this step). The
        position is kept at that older stamp, so the safety filter's margin and the relay
        count its age."""
        obs = self._require_obs()
        own = self.config.robot_id
        current = [m for m in messages if m.robot_id != own and m.step == obs.step]
        known = self._known
        for m in current:
            stamp = m.step if ages is None else m.step - ages.get(m.robot_id, 0)
            if stamp >= known.get(m.robot_id, _NEVER)[0]:
                known[m.robot_id] = (stamp, m.anchor_offset)
        if current and not self._relayed:
            # Relayed positions advance one hop per step: merging them from the first round that
            # brings messages is enough; later rounds of the step carry the same tables. A table
            # naming only robots heard directly this step (the complete-graph case) holds
            # nothing fresher, and the subset test skips it at C speed.
            direct = {m.robot_id for m in current}
            direct.add(own)
            get = known.get
            gone = self._gone.get
            for m in current:
                if m.relay_ids <= direct:
                    continue
                for j, stamp, ox, oy in m.relay:
                    if j not in direct and stamp > get(j, _NEVER)[0] and stamp > gone(j, -1):
                        known[j] = (stamp, (ox, oy))
            self._relayed = True
        if self._consensus is not None and not self.consensus_failed:
            try:
                self._consensus.update(current)
            except ConsensusDomainError:
                self.consensus_failed = True

    def forget(self, robot_id: int) -> None:
        """Drop what it knows of robot ``robot_id`` (its network reported it gone): its cell no
        longer counts it, instead of waiting ``max_age`` steps for its position to age out.
        Neighbours that have not yet forgotten it still relay its last position; only one
        measured after the last it held brings it back (heard directly, or relayed fresher)."""
        held = self._known.pop(int(robot_id), None)
        if held is not None:
            self._gone[int(robot_id)] = max(held[0], self._gone.get(int(robot_id), -1))

    def anchor_relative_pose(self) -> tuple[float, float, float]:
        """``(x, y, ψ)``: its position relative to the anchor, ``p_i − p_AP``, and its heading,
        both in the common heading reference (what it sends; paper-notes §3)."""
        obs = self._require_obs()
        return float(self._offset[0]), float(self._offset[1]), float(obs.heading)

    @property
    def anchor_estimate(self) -> tuple[FloatArray, float]:
        """``(ⁱp̂_AP, σ̂²)``: this step's anchor estimate in its own frame (a copy) and its
        per-axis variance (the detection and its σ² without an estimator)."""
        self._require_obs()
        return self._anchor.copy(), self._anchor_variance

    def exchange_state(self) -> object:
        """An opaque copy of everything :meth:`receive` changes (consensus state, known
        positions), for :meth:`restore_exchange_state`: a distributed robot runs rounds ahead
        of knowing that the team already agreed, and then goes back to the round it agreed at."""
        return copy.deepcopy((self._consensus, self._known, self._relayed, self.consensus_failed))

    def restore_exchange_state(self, state: object) -> None:
        """Go back to a state from :meth:`exchange_state` (of the same step)."""
        consensus, known, relayed, failed = copy.deepcopy(state)  # type: ignore[misc]
        self._consensus, self._known, self._relayed = consensus, known, relayed
        self.consensus_failed = failed

    @property
    def boundary(self) -> tuple[float, float]:
        """The robot's current ``(r, θ)`` (θ in the common heading reference)."""
        if self._consensus is None:
            return self.config.radius, self.config.angle
        return self._consensus.estimate

    @property
    def consensus_converged(self) -> bool:
        """No more rounds are needed: agreed locally, not running consensus, or failed."""
        return self._consensus is None or self.consensus_failed or self._consensus.converged

    @property
    def consensus_rounds(self) -> int:
        return 0 if self._consensus is None else self._consensus.rounds

    # -- act -----------------------------------------------------------------------------------
    def team_in_own_frame(self) -> tuple[FloatArray, int, list[int]]:
        """``ⁱP``: positions of itself and of every robot known within ``max_age`` steps, sorted
        by robot id, with the index of itself and the ids."""
        obs = self._require_obs()
        oldest = obs.step - self.config.max_age
        fresh = {j: o for j, (stamp, o) in self._known.items() if stamp >= oldest}
        own = self.config.robot_id
        ids = sorted([*fresh, own])
        offsets = np.array([fresh[j] if j != own else self._offset for j in ids])
        points = rebuild_team(self._anchor, self._delta, offsets)
        own = ids.index(self.config.robot_id)
        # The robot knows its own position directly; do not round-trip it through the offset.
        points[own] = obs.position
        return np.ascontiguousarray(points), own, ids

    @property
    def workspace_centre(self) -> FloatArray:
        """The centre of ``ⁱQ`` in the robot's own frame (a copy): its anchor estimate
        ``ⁱp̂_AP`` (eq. (5); the detection without an estimator)."""
        self._require_obs()
        return self._anchor.copy()

    def workspace(self) -> Square:
        """``ⁱQ`` for the current boundary, in the robot's own frame."""
        self._require_obs()
        r, theta = self.boundary
        return local_workspace(self._anchor, self._delta, max(r, self.config.radius_min), theta)

    def act(self) -> Command:
        """Compute the own cell and centroid and return the body-frame velocity command."""
        obs = self._require_obs()
        c = self.config
        points, own, ids = self.team_in_own_frame()
        region = self.workspace()
        # One query: serial (spans None), and the region's writable copy (one signature).
        flat, offsets = voronoi_cells_packed(
            points, region.kernel_vertices, np.array([own], dtype=np.int64), None
        )
        # Only the centroid drives the robot (the cost is the metrics' business).
        moments = cell_moments_packed(
            flat, offsets, obs.density, points[own : own + 1], need_cost=False
        )
        self.cell = flat
        p = obs.position
        r, theta = self.boundary
        cx, cy = moments.centroid[0] if offsets[1] > 0 else (0.0, 0.0)
        tx, ty, converged, vx, vy, omega = _command(
            self._law, float(p[0]), float(p[1]), obs.pose.theta, float(cx), float(cy),
            bool(offsets[1] == 0), float(self._anchor[0]), float(self._anchor[1]),
            max(r, c.radius_min), theta - self._delta,
        )  # fmt: skip
        self.centroid = np.array([tx, ty])
        self.converged = converged
        if c.safety is not None:
            # The neighbours it partitioned against, in its own frame, and how many steps ago
            # each measured the position it holds (safety.py: an old one may have moved).
            others = np.delete(points, own, axis=0)
            ages = [max(obs.step - self._known[j][0], 0) for j in ids if j != c.robot_id]
            sides = (region.normals, region.offsets) if c.safety.boundary else None
            (vx, vy, omega), status = safe_command(
                (vx, vy, omega), (float(p[0]), float(p[1]), obs.pose.theta), others, sides,
                c.law, c.safety, np.array(ages, dtype=np.int64),
            )  # fmt: skip
            self.safety_stats.count(status)
        return Command(vx, vy, omega)

    def _require_obs(self) -> Observation:
        if self._obs is None:
            raise RuntimeError("CoverageAgent: observe() must be called before exchange or act")
        return self._obs

"""The engine: every step senses, exchanges messages, runs each agent and integrates.

It wires the systems together (DESIGN: a Drake-style diagram) and records truth:
``World`` (truth, sensors, dynamics) → ``Observation`` per robot → ``CoverageAgent`` ×N with
messages over the ``InProcessBus`` → ``Command`` per robot → ``World.advance``. It knows
nothing of scenario files: :mod:`anchorcov.experiments.runner` builds the world, the agents and
the :class:`EngineSpec` from a scenario. The same inputs and streams give bit-identical results.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

import numpy as np

from ..agent.agent import CoverageAgent
from ..agent.observation import Command
from ..agent.team import BatchedTeam, batch_problem
from ..errors import SimulationError
from ..geometry import wrap_angle
from ..geometry.polygon import FloatArray, IntArray
from .fused import FusedStep, fused_problem
from .metrics import ROBOT_RADIUS, ContactLog, coverage_state, optimal_cost
from .network import STATIC_GRAPHS, InProcessBus, adjacency, is_connected, links_matrix, neighbours
from .world import World, points_to_world

#: Steps of workspace centres the recorder maps to the world at once (Recorder._place_centres).
_PLACE_BLOCK = 256

#: ``observer(step, world, agents)`` (see :func:`run`).
Observer = Callable[[int, World, Sequence[Any]], None]

__all__ = [
    "AgentStepper",
    "BatchedStepper",
    "EngineSpec",
    "FusedStepper",
    "Recorder",
    "RunResult",
    "SimulationError",
    "StepReport",
    "Stepper",
    "check_initial_graph",
    "drive",
    "run",
    "stepper_for",
]


@dataclass(frozen=True)
class EngineSpec:
    """How to run a team: steps, period, network and metrics (no world state).

    ``exact_global``: robots observe truth in the world frame (the GPS baseline, CVT).
    ``require_connected``: the initial graph must be connected (boundary consensus needs it).
    """

    steps: int
    dt: float
    graph: str
    comm_range: float | None
    drop: float
    max_rounds: int
    restarts: int
    #: The robots' body radius ρ (m): two robots closer than 2ρ are in contact (truth metrics,
    #: :class:`~anchorcov.sim.metrics.ContactLog`).
    collision_radius: float = ROBOT_RADIUS
    exact_global: bool = False
    require_connected: bool = False
    stop_on_convergence: bool = False
    #: Step the team as arrays (:class:`~anchorcov.agent.team.BatchedTeam`) where it supports the
    #: set-up; ``False`` always runs one :class:`CoverageAgent` per robot (the reference).
    batched: bool = True


@dataclass(frozen=True, eq=False)
class RunResult:
    """One run's record. Arrays are indexed by state ``t = 0 … T`` (T steps taken) unless noted."""

    method: str
    seed: int
    dt: float
    positions: FloatArray  # (T+1, N, 2) true world positions
    headings: FloatArray  # (T+1, N)
    anchor: FloatArray  # (T+1, 2)
    cost: FloatArray  # (T+1,) H(t)
    optimal: FloatArray  # (T+1,) H*(t)
    centroid_distance: FloatArray  # (T+1, N) true ‖C_i − p_i‖
    min_distance: FloatArray  # (T+1,) true min_{i<j} ‖p_i − p_j‖ (inf for one robot)
    contacts: IntArray  # (T+1,) pairs closer than 2 · collision_radius
    collisions: int  # contact episodes over the run (sim.metrics.ContactLog)
    collision_radius: float  # the robots' body radius ρ (m) the contacts are counted with
    boundary: FloatArray  # (T, N, 2) each robot's (r, θ) used at each step
    # (T, N, 2) where each robot's workspace ⁱQ lay in the world at each step: its own-frame
    # centre (its anchor estimate) mapped to the world frame with truth (the engine's mapping,
    # sim.world.points_to_world; the robot never knows it).
    centres: FloatArray
    rounds: FloatArray  # (T,) message rounds used at each step
    proposals: FloatArray  # (N, 2) initial (r_i, θ_i)
    nominal_boundary: tuple[float, float]  # (r*, θ*) of the nominal workspace
    target_boundary: tuple[float, float]  # inverse-variance weighted mean of the proposals
    converged_step: int | None  # first step with ‖C − p‖ ≤ ε for every robot (agents' view)
    consensus: bool = True  # whether the method runs boundary consensus
    extra: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        """What ran and how it ended (method, seed, steps, robots, final metrics); no arrays."""
        from .result_views import result_repr

        return result_repr(self)

    def to_frame(self) -> Any:
        """The per-state metrics (``step``, ``time``, ``cost``, ``regret``, …, one row per state
        ``t = 0 … T``) as a pandas DataFrame; the columns are a task parquet's scalar columns
        (docs/results.md). Needs pandas: ``pip install 'anchorcov[pandas]'``, else ImportError."""
        from .result_views import result_frame

        return result_frame(self)

    def plot(self) -> Any:
        """A matplotlib Figure of the run: the robots' true paths and the nominal workspace, and
        the curves H(t), H* and r(t) against time; ``fig.savefig("run.png")`` writes it."""
        from .result_views import result_figure

        return result_figure(self)

    @property
    def steps(self) -> int:
        return self.boundary.shape[0]

    @property
    def regret(self) -> FloatArray:
        """``r(t) = H(t) − H*`` (eq. (17))."""
        return self.cost - self.optimal

    @property
    def cumulative_regret(self) -> FloatArray:
        """``R(t) = Σ_{s=1}^{t} r(s)`` per control step (``R(0) = 0``; not scaled by dt)."""
        return np.concatenate([[0.0], np.cumsum(self.regret[1:])])

    @property
    def consensus_error(self) -> FloatArray:
        """(T,) disagreement on the radius across robots, ``max_i r_i − min_i r_i`` (m)."""
        return np.ptp(self.boundary[:, :, 0], axis=1)

    @property
    def centre_error(self) -> FloatArray:
        """(T, N) how far each robot's workspace centre lay from the true anchor at each step,
        ``‖c_i(t) − p_AP(t)‖`` (m), the anchor taken at the state the step observed: the
        detection's noise (``none``), what a filter leaves of it and its lag behind a moving
        anchor."""
        gap = self.centres - self.anchor[: self.steps, None, :]
        return np.hypot(gap[..., 0], gap[..., 1])

    @property
    def angle_disagreement(self) -> FloatArray:
        """(T,) largest angular distance of a robot's θ_i from the team's circular mean (rad)."""
        theta = self.boundary[:, :, 1]
        mean = np.arctan2(np.sin(theta).mean(axis=1), np.cos(theta).mean(axis=1))
        return np.max(np.abs(wrap_angle(theta - mean[:, None])), axis=1)

    def summary(self) -> dict[str, Any]:
        """The JSON summary of ``anchorcov run --json``."""
        final_r, final_theta = self.boundary[-1, :, 0], self.boundary[-1, :, 1]
        agreed_theta = math.atan2(np.sin(final_theta).mean(), np.cos(final_theta).mean())
        return {
            "method": self.method,
            "seed": self.seed,
            "steps": self.steps,
            "final_cost": float(self.cost[-1]),
            "optimal_cost": float(self.optimal[-1]),
            "final_regret": float(self.regret[-1]),
            "cumulative_regret": float(self.cumulative_regret[-1]),
            # Rounds spent reaching agreement at the first step (0 without consensus).
            "consensus_rounds": int(self.rounds[0]) if self.consensus and self.steps else 0,
            "total_rounds": int(self.rounds.sum()),
            "consensus_error": float(self.consensus_error[-1]),
            "angle_disagreement_deg": math.degrees(float(self.angle_disagreement[-1])),
            "agreed_radius": float(final_r.mean()),
            "agreed_angle_deg": math.degrees(agreed_theta),
            "radius_error": float(final_r.mean() - self.nominal_boundary[0]),
            "target_radius": self.target_boundary[0] if self.consensus else None,
            "converged_step": self.converged_step,
            "final_centroid_distance": float(self.centroid_distance[-1].max()),
            # Where the workspaces lay: each robot's centre's distance to the true anchor, the
            # mean over robots (and the largest) at the last step, and the mean over every step.
            **_centre_errors(self.centre_error),
            # Safety from truth: the closest two robots came (None for one robot) and the
            # contact episodes, pairs closer than 2 · collision_radius.
            "min_distance": _finite_or_none(float(self.min_distance.min())),
            "collisions": self.collisions,
            "collision_radius": self.collision_radius,
            "final_positions": self.positions[-1].tolist(),
            **{k: v for k, v in self.extra.items() if isinstance(v, int | float | bool | str)},
        }


def _centre_errors(error: FloatArray) -> dict[str, float]:
    """The summary's workspace-centre errors from :attr:`RunResult.centre_error` (T, N): the
    mean over robots at the last step, the largest there, and the mean over robots and steps."""
    return {
        "final_centre_error": float(error[-1].mean()),
        "max_centre_error": float(error[-1].max()),
        "mean_centre_error": float(error.mean()),
    }


def _finite_or_none(value: float) -> float | None:
    """JSON has no infinity: the minimum over no pair of robots is reported as null."""
    return value if math.isfinite(value) else None


class StepReport(NamedTuple):
    """What a team reported at one control step: ``boundary`` (N, 2) each robot's (r, θ), the
    message ``rounds`` used, whether every robot's own ``‖C_i − p_i‖ ≤ ε`` test passed, the
    body-frame ``commands`` for the world to integrate (``None``: the stepper moved the world
    itself, as the one-call step does), ``centres`` (N, 2) the centre each robot built its
    ``ⁱQ`` about, in its own frame, and ``own_from_world`` (N, 3) the transform ``O_i ← world``
    its sensors used at this step (truth the stepper holds and the robot does not), with which
    the recorder places the centres in the world (:func:`~.world.points_to_world`)."""

    boundary: FloatArray
    rounds: int
    converged: bool
    commands: Sequence[Command] | FloatArray | None
    centres: FloatArray
    own_from_world: FloatArray


class Stepper(Protocol):
    """One control step of a team over this step's graph: the one interface behind
    :func:`drive`, whether one :class:`CoverageAgent` per robot (:class:`AgentStepper`), the
    batched team (:class:`BatchedStepper`), the one-call step
    (:class:`~anchorcov.sim.fused.FusedStep`) or robot processes over the network (the runtime
    world)."""

    def step(self, step: int, graph: tuple[IntArray, IntArray], max_rounds: int) -> StepReport:
        """Observe, exchange up to ``max_rounds`` rounds over ``graph`` (CSR rows), act."""
        ...


class AgentStepper:
    """One :class:`CoverageAgent` per robot, messages encoded and delivered by the bus: the
    reference, and the only path for lossy networks and per-agent-only consensus methods."""

    path = "agents"

    def __init__(
        self, world: World, agents: Sequence[CoverageAgent], spec: EngineSpec, bus: InProcessBus,
        observer: Observer | None,
    ) -> None:  # fmt: skip
        self.world, self.agents, self.spec, self.bus, self.observer = (
            world, agents, spec, bus, observer
        )  # fmt: skip
        self._graph: tuple[IntArray, IntArray] | None = None
        self._links = np.zeros((0, 0), dtype=bool)

    @property
    def messages(self) -> tuple[int, int]:
        """Messages ``(sent, delivered)`` so far."""
        return self.bus.sent, self.bus.delivered

    def step(self, step: int, graph: tuple[IntArray, IntArray], max_rounds: int) -> StepReport:
        agents = self.agents
        if graph is not self._graph:
            self._graph, self._links = graph, links_matrix(*graph)
        observed = self.world.observe_team(self.spec.exact_global)
        for agent, obs in zip(agents, observed.split(), strict=True):
            agent.observe(obs)
        used = 0
        while True:
            inbox = self.bus.deliver([a.message(used) for a in agents], self._links)
            for agent, received in zip(agents, inbox, strict=True):
                agent.receive(received)
            used += 1
            if used >= max_rounds or all(a.consensus_converged for a in agents):
                break
        commands = [a.act() for a in agents]
        if self.observer is not None:
            self.observer(step, self.world, agents)
        boundary = np.array([a.boundary for a in agents], dtype=np.float64)
        centres = np.array([a.workspace_centre for a in agents], dtype=np.float64).reshape(-1, 2)
        return StepReport(
            boundary, used, all(a.converged for a in agents), commands, centres,
            observed.own_from_world,
        )  # fmt: skip


class BatchedStepper:
    """The team as arrays (:class:`~anchorcov.agent.team.BatchedTeam`): observe, exchange and
    act are a few compiled calls; an observer sees :class:`~anchorcov.agent.team.RobotView`
    objects."""

    path = "batched"

    def __init__(
        self, world: World, team: BatchedTeam, spec: EngineSpec, observer: Observer | None
    ) -> None:
        self.world, self.team, self.spec, self.observer = world, team, spec, observer
        self.sent = 0

    @property
    def messages(self) -> tuple[int, int]:
        """Messages ``(sent, delivered)`` so far (a lossless network: the same)."""
        return self.sent, self.sent

    def step(self, step: int, graph: tuple[IntArray, IntArray], max_rounds: int) -> StepReport:
        team = self.team
        observed = self.world.observe_team(exact_global=self.spec.exact_global)
        team.observe(observed)
        used = team.exchange(graph, max_rounds)
        self.sent += used * int(graph[1].shape[0])
        commands = team.act()
        if self.observer is not None:
            self.observer(step, self.world, team.views())
        return StepReport(
            team.boundary, used, bool(team.converged.all()), commands, team.workspace_centres,
            observed.own_from_world,
        )  # fmt: skip


class FusedStepper(BatchedStepper):
    """The batched team and the world in one compiled call a step
    (:class:`~anchorcov.sim.fused.FusedStep`, the same bits as :class:`BatchedStepper`); it
    moves the world itself, so no observer can look between acting and moving."""

    def __init__(self, world: World, team: BatchedTeam, spec: EngineSpec) -> None:
        super().__init__(world, team, spec, None)
        self.fused = FusedStep(world, team, spec.dt, spec.exact_global)

    def step(self, step: int, graph: tuple[IntArray, IntArray], max_rounds: int) -> StepReport:
        used = self.fused.step(graph, max_rounds)
        self.sent += used * int(graph[1].shape[0])
        team = self.team
        # The transform the step's sensing used, before the world moved (the step's own
        # observation, in a buffer the next step overwrites: the recorder copies it).
        observed = self.fused.observation
        assert observed is not None
        return StepReport(
            team.boundary, used, bool(team.converged.all()), None, team.workspace_centres,
            observed.own_from_world,
        )  # fmt: skip


def stepper_for(
    world: World,
    agents: Sequence[CoverageAgent],
    spec: EngineSpec,
    bus: InProcessBus,
    observer: Observer | None = None,
) -> AgentStepper | BatchedStepper:
    """The fastest stepper that runs this set-up: the one-call step where the team batches
    (:func:`~anchorcov.agent.team.batch_problem`), ``spec.batched``, no observer must look
    between acting and moving and :func:`~anchorcov.sim.fused.fused_problem` allows it; else the
    batched team; else one agent per robot. They agree to rounding, the first two bit for bit.
    A team with a safety filter (``AgentConfig.safety``) never takes the one-call step."""
    configs = [a.config for a in agents]
    if not spec.batched or batch_problem(configs, spec.drop) is not None:
        return AgentStepper(world, agents, spec, bus, observer)
    team = BatchedTeam(configs, complete_graph=spec.graph == "complete")
    # The safety filter solves a QP per robot in Python (agent.safety): the one-call compiled
    # step cannot run it, the batched team runs it after its compiled act.
    safe = configs[0].safety is not None
    if observer is None and not safe and fused_problem(world, team) is None:
        return FusedStepper(world, team, spec)
    return BatchedStepper(world, team, spec, observer)


def check_initial_graph(
    graph: str, positions: FloatArray, comm_range: float | None, what: str = ""
) -> None:
    """Refuse (:class:`SimulationError`) a disconnected initial ``graph`` where boundary
    consensus needs a connected one; ``what`` names the trial in the message (e.g. " of
    seed 3")."""
    if not is_connected(adjacency(graph, positions, comm_range)):
        raise SimulationError(
            f"network: the initial {graph} graph{what} is disconnected, but boundary consensus "
            "needs a connected graph; allowed: a larger network.range or another network.graph"
        )


def drive(
    world: World,
    stepper: Stepper,
    spec: EngineSpec,
    record: Recorder,
    progress: Callable[[int], None] | None = None,
) -> None:
    """The step loop, the one every path runs (the runtime world's too): per step, this step's
    graph from true positions (once, for graphs that follow robot ids), the initial graph's
    check where ``spec.require_connected``, the stepper's step, then truth recorded and the
    world moved; it stops early once every robot has converged if
    ``spec.stop_on_convergence``. ``progress(step)`` is called at each step's start."""
    # Graphs that follow robot ids do not change: computed once.
    static = spec.graph in STATIC_GRAPHS
    graph = neighbours(spec.graph, world.positions, spec.comm_range) if static else None
    for step in range(spec.steps):
        if progress is not None:
            progress(step)
        if not static:
            graph = neighbours(spec.graph, world.positions, spec.comm_range)
        if step == 0 and spec.require_connected:
            check_initial_graph(spec.graph, world.positions, spec.comm_range)
        assert graph is not None
        report = stepper.step(step, graph, spec.max_rounds)
        record.step(step, report)
        if report.commands is not None:
            world.advance(report.commands, spec.dt)
        record.snapshot()
        if spec.stop_on_convergence and record.converged_step is not None:
            break


def run(
    world: World,
    agents: Sequence[CoverageAgent],
    spec: EngineSpec,
    rngs: dict[str, np.random.Generator],
    *,
    method: str,
    seed: int,
    proposals: FloatArray,
    target: tuple[float, float],
    observer: Observer | None = None,
    progress: Callable[[int], None] | None = None,
) -> RunResult:
    """Step the team ``spec.steps`` times and record truth.

    Per step (:func:`drive`): every robot observes; message rounds (each robot's message
    reaches its current neighbours) until every robot's consensus is locally settled or
    ``spec.max_rounds``; every robot acts; the world integrates. ``rngs`` needs ``network`` and
    ``metrics`` streams. ``observer(step, world, agents)``, if given, is called after the robots
    act and before the world moves (figures and animations read each robot's own view there:
    ``agent.cell``, ``agent.centroid``, ``agent.team_in_own_frame()``, ``agent.workspace()``);
    on the batched path ``agents`` are :class:`~anchorcov.agent.team.RobotView` objects with
    the same members. It must not mutate them.

    The team is stepped by :func:`stepper_for`'s choice: as arrays where the set-up allows it
    and ``spec.batched`` (with the world, in one compiled call, when no observer looks), else
    one :class:`CoverageAgent` per robot exchanging encoded messages over the bus. The paths
    agree to rounding; ``extra["team_path"]`` says which ran. ``progress(step)``, if given, is
    called at each step's start (:func:`drive`); unlike an observer it plays no part in the
    choice of stepper, so it changes nothing of the run.
    """
    bus = InProcessBus(spec.drop, rngs["network"])
    record = Recorder(world, spec, rngs)
    stepper = stepper_for(world, agents, spec, bus, observer)
    drive(world, stepper, spec, record, progress)
    sent, delivered = stepper.messages
    return record.result(
        method=method,
        seed=seed,
        proposals=proposals,
        target=target,
        consensus=any(a.config.consensus is not None for a in agents),
        extra={
            "messages_sent": sent,
            "messages_delivered": delivered,
            "consensus_failures": sum(a.consensus_failed for a in agents),
            # Which implementation stepped the team: "batched" (arrays) or "agents" (one
            # CoverageAgent per robot, the reference); they agree to rounding.
            "team_path": stepper.path,
            **_safety_extra(agents, stepper),
        },
    )


def _safety_extra(agents: Sequence[CoverageAgent], stepper: Stepper) -> dict[str, int]:
    """The safety filter's counts summed over the team (``safety_filtered``,
    ``safety_infeasible``, ``safety_failures``); nothing when no robot runs one, so a run
    without it records exactly what it did before."""
    if all(a.config.safety is None for a in agents):
        return {}
    team = getattr(stepper, "team", None)
    stats = team.safety_stats if isinstance(team, BatchedTeam) else [a.safety_stats for a in agents]
    return {
        "safety_filtered": sum(s.filtered for s in stats),
        "safety_infeasible": sum(s.infeasible for s in stats),
        "safety_failures": sum(s.failures for s in stats),
    }


class Recorder:
    """Truth and the team's reports, recorded per state and per step exactly as :func:`run`
    does; the network runtime's world process records with the same object.

    ``snapshot()`` records the current state (metrics from truth, world frame: cost H(t), the
    optimum H*(t) it is compared with, true centroid distances, the robots' separation and
    contacts); ``step(...)`` what the team reported at a step (each robot's (r, θ), the message
    rounds, whether every robot's own convergence test passed, where its workspace lay);
    ``result(...)`` the :class:`RunResult`. Construction records the initial state (t = 0) and
    spends the H* restarts.
    """

    def __init__(self, world: World, spec: EngineSpec, rngs: dict[str, np.random.Generator]):
        self.world = world
        self.dt = spec.dt
        self.rngs = rngs
        self.static_truth = (
            world.params.density.is_static and world.params.anchor_waypoints.shape[0] == 0
        )
        self.h_star, self.p_star, self.star_converged = optimal_cost(
            world.positions,
            world.nominal_workspace(),
            world.density,
            spec.restarts,
            rngs["metrics"],
        )
        self.optimum_center = world.nominal_workspace().center
        self.positions: list[FloatArray] = []
        self.headings: list[FloatArray] = []
        self.anchors: list[FloatArray] = []
        self.costs: list[float] = []
        self.optima: list[float] = []
        self.dists: list[FloatArray] = []
        self.contacts = ContactLog(spec.collision_radius)
        self.boundaries: list[FloatArray] = []
        # Each workspace's centre in its robot's frame, with the transform that places it in
        # the world, for the last steps; mapped to the world a block at a time (_place_centres).
        self.centres: list[FloatArray] = []
        self.frames: list[FloatArray] = []
        self.placed: list[FloatArray] = []  # (k, N, 2) blocks of world-frame centres
        self.rounds_used: list[int] = []
        self.converged_step: int | None = None
        self.snapshot()

    def snapshot(self) -> None:
        """Record truth for the current state."""
        world = self.world
        region, density = world.nominal_workspace(), world.density
        if not self.static_truth and world.step_index > 0:
            # A moving density or anchor moves the optimum: follow it with Lloyd warm-started
            # from the previous optimum carried along with the workspace (restarts are spent
            # once, at t = 0).
            shifted = self.p_star + (region.center - self.optimum_center)
            # Tracking tolerance: the previous optimum is a close warm start, and the cost error
            # is second order in the Lloyd step (1e-6 of the size → ~1e-12 relative).
            self.h_star, self.p_star, ok = optimal_cost(
                shifted, region, density, 0, self.rngs["metrics"], rel_tol=1e-6
            )
            self.star_converged &= ok
            self.optimum_center = region.center
        cost, dist = coverage_state(world.positions, region, density)
        self.positions.append(world.positions)
        self.headings.append(world.poses[:, 2].copy())
        self.anchors.append(world.anchor)
        self.costs.append(cost)
        self.optima.append(self.h_star)
        self.dists.append(dist)
        self.contacts.record(world.positions)

    def step(self, step: int, report: StepReport) -> None:
        """What the team reported at ``step`` (:class:`StepReport`): each robot's (r, θ), the
        message rounds, whether every robot's convergence test passed, and each workspace's
        centre in the robot's frame with the transform that places it in the world (copied:
        mapped :data:`_PLACE_BLOCK` steps at a time, :meth:`_place_centres`)."""
        self.boundaries.append(np.asarray(report.boundary, dtype=np.float64))
        self.centres.append(np.array(report.centres, dtype=np.float64))
        self.frames.append(np.array(report.own_from_world, dtype=np.float64))
        if len(self.centres) >= _PLACE_BLOCK:
            self._place_centres()
        self.rounds_used.append(int(report.rounds))
        if self.converged_step is None and report.converged:
            self.converged_step = step

    def last_centres(self) -> FloatArray | None:
        """(N, 2) where each workspace lay in the world at the last step recorded (the centres
        that led to the last state; None before the first step): the live viewer's."""
        if self.centres:
            return points_to_world(self.frames[-1], self.centres[-1])
        if self.placed:
            return self.placed[-1][-1].copy()
        return None

    def _place_centres(self) -> None:
        """The centres recorded since the last call, mapped to the world frame as one block.
        Mapping a block at a time keeps a step's cost to two small copies (mapping each step
        alone costs a handful of NumPy calls), and a long run's memory to the mapped centres
        (16 B a robot and step) instead of the frames, centres and the mapping's temporaries
        of the whole run at once (some 130 B)."""
        if not self.centres:
            return
        n = self.world.n
        placed = points_to_world(
            np.asarray(self.frames, dtype=np.float64).reshape(-1, 3),
            np.asarray(self.centres, dtype=np.float64).reshape(-1, 2),
        )
        self.placed.append(placed.reshape(-1, n, 2))
        self.centres.clear()
        self.frames.clear()

    def result(
        self,
        *,
        method: str,
        seed: int,
        proposals: FloatArray,
        target: tuple[float, float],
        consensus: bool,
        extra: dict[str, Any],
    ) -> RunResult:
        """The run's record; a static truth's optimum is first polished from the final state."""
        world = self.world
        optima = self.optima
        if self.static_truth:
            # The run itself may end in a basin the restarts missed: polish its final
            # configuration with Lloyd too, so H* is the best fixed point known and r(T) ≥ 0 up
            # to tolerance.
            h_end, _, ok = optimal_cost(
                world.positions, world.nominal_workspace(), world.density, 0, self.rngs["metrics"]
            )
            if h_end < self.h_star:
                optima = [min(h, h_end) for h in optima]
                self.star_converged &= ok
        n = world.n
        # Where each workspace lay in the world (truth's transforms; docs/results.md).
        self._place_centres()
        centres = np.concatenate([np.empty((0, n, 2)), *self.placed], axis=0)
        return RunResult(
            method=method,
            seed=seed,
            dt=self.dt,
            positions=np.asarray(self.positions),
            headings=np.asarray(self.headings),
            anchor=np.asarray(self.anchors),
            cost=np.asarray(self.costs),
            optimal=np.asarray(optima),
            centroid_distance=np.asarray(self.dists),
            min_distance=np.asarray(self.contacts.min_distance, dtype=np.float64),
            contacts=np.asarray(self.contacts.contacts, dtype=np.int64),
            collisions=self.contacts.collisions,
            collision_radius=self.contacts.radius,
            boundary=np.asarray(self.boundaries, dtype=np.float64).reshape(-1, n, 2),
            centres=centres,
            rounds=np.asarray(self.rounds_used, dtype=np.float64),
            proposals=np.asarray(proposals, dtype=np.float64),
            nominal_boundary=(world.params.workspace_radius, world.params.workspace_angle),
            target_boundary=(float(target[0]), float(target[1])),
            converged_step=self.converged_step,
            consensus=consensus,
            extra={**extra, "optimum_converged": bool(self.star_converged)},
        )

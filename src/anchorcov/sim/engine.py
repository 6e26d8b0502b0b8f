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
from typing import Any

import numpy as np

from ..agent.agent import CoverageAgent
from ..geometry import wrap_angle
from ..geometry.polygon import FloatArray
from .fused import FusedStep, fused_problem
from .metrics import coverage_state, optimal_cost
from .network import InProcessBus, adjacency, is_connected, neighbours
from .team import BatchedTeam, batch_problem
from .world import World

__all__ = ["EngineSpec", "Recorder", "RunResult", "SimulationError", "run"]


class SimulationError(ValueError):
    """A set-up that validates but cannot run (e.g. a disconnected initial graph)."""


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
    exact_global: bool = False
    require_connected: bool = False
    stop_on_convergence: bool = False
    #: Step the team as arrays (:class:`~anchorcov.sim.team.BatchedTeam`) where it supports the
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
    boundary: FloatArray  # (T, N, 2) each robot's (r, θ) used at each step
    rounds: FloatArray  # (T,) message rounds used at each step
    proposals: FloatArray  # (N, 2) initial (r_i, θ_i)
    nominal_boundary: tuple[float, float]  # (r*, θ*) of the nominal workspace
    target_boundary: tuple[float, float]  # inverse-variance weighted mean of the proposals
    converged_step: int | None  # first step with ‖C − p‖ ≤ ε for every robot (agents' view)
    consensus: bool = True  # whether the method runs boundary consensus
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return self.boundary.shape[0]

    @property
    def regret(self) -> FloatArray:
        """``r(t) = H(t) − H*`` (eq. ``eqn: regret``)."""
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
            "final_positions": self.positions[-1].tolist(),
            **{k: v for k, v in self.extra.items() if isinstance(v, int | float | bool | str)},
        }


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
    observer: Callable[[int, World, Sequence[Any]], None] | None = None,
) -> RunResult:
    """Step the team ``spec.steps`` times and record truth.

    Per step: every robot observes; message rounds (each robot's message reaches its current
    neighbours through the bus) until every robot's consensus is locally settled or
    ``spec.max_rounds``; every robot acts; the world integrates. ``rngs`` needs ``network`` and
    ``metrics`` streams. ``observer(step, world, agents)``, if given, is called after the robots
    act and before the world moves (figures and animations read each robot's own view there:
    ``agent.cell``, ``agent.centroid``, ``agent.team_in_own_frame()``, ``agent.workspace()``);
    on the batched path ``agents`` are :class:`~anchorcov.sim.team.RobotView` objects with the
    same members. It must not mutate them.

    Where :func:`~anchorcov.sim.team.batch_problem` allows it and ``spec.batched``, the team is
    stepped as arrays (:class:`~anchorcov.sim.team.BatchedTeam`), and without an observer the
    world's sensing, the team's step and the integration run as one compiled call
    (:class:`~anchorcov.sim.fused.FusedStep`, the same bits); otherwise one
    :class:`CoverageAgent` per robot exchanges encoded messages over the bus. The two agree to
    rounding; ``extra["team_path"]`` says which ran.
    """
    bus = InProcessBus(spec.drop, rngs["network"])
    record = Recorder(world, spec, rngs)
    configs = [a.config for a in agents]
    team = (
        BatchedTeam(configs, complete_graph=spec.graph == "complete")
        if spec.batched and batch_problem(configs, spec.drop) is None
        else None
    )
    # The one-call step needs no observer between acting and moving (it would see the world
    # already moved).
    fused = (
        FusedStep(world, team, spec.dt, spec.exact_global)
        if team is not None and observer is None and fused_problem(world, team) is None
        else None
    )
    batched_messages = 0
    # Graphs that follow robot ids do not change: computed once.
    static_graph = spec.graph in ("complete", "ring", "line")
    graph = neighbours(spec.graph, world.positions, spec.comm_range) if static_graph else None
    links = adjacency(spec.graph, world.positions) if static_graph else None
    for step in range(spec.steps):
        if not static_graph:
            graph = neighbours(spec.graph, world.positions, spec.comm_range)
            links = None
        if (
            step == 0
            and spec.require_connected
            and not is_connected(adjacency(spec.graph, world.positions, spec.comm_range))
        ):
            raise SimulationError(
                f"network: the initial {spec.graph} graph is disconnected, but boundary "
                "consensus needs a connected graph; allowed: a larger network.range or "
                "another network.graph"
            )
        assert graph is not None
        if fused is not None:
            # Sense, exchange, act and integrate in one compiled call (the same bits).
            used = fused.step(graph, spec.max_rounds)
            batched_messages += used * int(graph[1].shape[0])
            record.step(step, team.boundary, used, bool(team.converged.all()))
            record.snapshot()
            if spec.stop_on_convergence and record.converged_step is not None:
                break
            continue
        if team is not None:
            team.observe(world.observe_team(exact_global=spec.exact_global))
            used = team.exchange(graph, spec.max_rounds)
            batched_messages += used * int(graph[1].shape[0])
            commands = team.act()
            if observer is not None:
                observer(step, world, team.views())
            boundary = team.boundary
            all_converged = bool(team.converged.all())
        else:
            if links is None:
                links = adjacency(spec.graph, world.positions, spec.comm_range)
            for agent, obs in zip(agents, world.observe(spec.exact_global), strict=True):
                agent.observe(obs)
            used = 0
            while True:
                inbox = bus.deliver([a.message(used) for a in agents], links)
                for agent, received in zip(agents, inbox, strict=True):
                    agent.receive(received)
                used += 1
                if used >= spec.max_rounds or all(a.consensus_converged for a in agents):
                    break
            commands = [a.act() for a in agents]
            if observer is not None:
                observer(step, world, agents)
            boundary = np.array([a.boundary for a in agents], dtype=np.float64)
            all_converged = all(a.converged for a in agents)
        record.step(step, boundary, used, all_converged)
        world.advance(commands, spec.dt)
        record.snapshot()
        if spec.stop_on_convergence and record.converged_step is not None:
            break

    return record.result(
        method=method,
        seed=seed,
        proposals=proposals,
        target=target,
        consensus=any(a.config.consensus is not None for a in agents),
        extra={
            "messages_sent": bus.sent + batched_messages,
            "messages_delivered": bus.delivered + batched_messages,
            "consensus_failures": sum(a.consensus_failed for a in agents),
            # Which implementation stepped the team: "batched" (arrays) or "agents" (one
            # CoverageAgent per robot, the reference); they agree to rounding.
            "team_path": "agents" if team is None else "batched",
        },
    )


class Recorder:
    """Truth and the team's reports, recorded per state and per step exactly as :func:`run`
    does; the network runtime's world process records with the same object.

    ``snapshot()`` records the current state (metrics from truth, world frame: cost H(t), the
    optimum H*(t) it is compared with, true centroid distances); ``step(...)`` what the team
    reported at a step (each robot's (r, θ), the message rounds, whether every robot's own
    convergence test passed); ``result(...)`` the :class:`RunResult`. Construction records the
    initial state (t = 0) and spends the H* restarts.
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
        self.boundaries: list[FloatArray] = []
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

    def step(self, step: int, boundary: FloatArray, rounds: int, all_converged: bool) -> None:
        """What the team reported at ``step``: ``boundary (N, 2)`` each robot's (r, θ)."""
        self.boundaries.append(np.asarray(boundary, dtype=np.float64))
        self.rounds_used.append(int(rounds))
        if self.converged_step is None and all_converged:
            self.converged_step = step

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
            boundary=np.asarray(self.boundaries, dtype=np.float64).reshape(-1, n, 2),
            rounds=np.asarray(self.rounds_used, dtype=np.float64),
            proposals=np.asarray(proposals, dtype=np.float64),
            nominal_boundary=(world.params.workspace_radius, world.params.workspace_angle),
            target_boundary=(float(target[0]), float(target[1])),
            converged_step=self.converged_step,
            consensus=consensus,
            extra={**extra, "optimum_converged": bool(self.star_converged)},
        )

"""The engine: every step senses, exchanges messages, runs each agent and integrates.

It wires the systems together (DESIGN: Drake-style diagram) and records truth:
``World`` (truth, sensors, dynamics) → ``Observation`` per robot → ``CoverageAgent`` ×N with
messages over the ``InProcessBus`` → ``Command`` per robot → ``World.advance``. The same
scenario and seed give bit-identical results.

Methods (paper, section "Experiments and Results"):
- ``cvt``: the GPS baseline: world frame, true positions, exact anchor, nominal workspace.
- ``aoc``: anchor-oriented coverage with boundary consensus.
- ``aoc-nc``: anchor-oriented coverage without consensus (each robot keeps its own ``r_i, θ_i``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..agent.agent import AgentConfig, CoverageAgent, anchor_weight
from ..agent.consensus import ConsensusMethod, weighted_circular_mean
from ..experiments.config import Scenario
from ..geometry import GaussianMixture, MovingGaussian, Square, Uniform, wrap_angle
from ..geometry.density import Density, GridDensity
from ..geometry.polygon import FloatArray
from .metrics import coverage_state, optimal_cost
from .network import InProcessBus, adjacency, is_connected
from .world import World, WorldParams

__all__ = ["METHODS", "RunResult", "SimulationError", "build_density", "simulate"]

METHODS = ("cvt", "aoc", "aoc-nc")


class SimulationError(ValueError):
    """A scenario that validates but cannot run (e.g. a disconnected initial graph)."""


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
    rounds: FloatArray  # (T,) consensus rounds used at each step
    proposals: FloatArray  # (N, 2) initial (r_i, θ_i)
    target_boundary: tuple[float, float]  # the inverse-variance weighted mean of the proposals
    converged_step: int | None  # first step with ‖C − p‖ ≤ ε for every robot (agents' view)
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
        """``R(t) = Σ_{s=1}^{t} r(s)`` (``R(0) = 0``)."""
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
            "consensus_rounds": int(self.rounds[0]) if self.steps else 0,
            "total_rounds": int(self.rounds.sum()),
            "consensus_error": float(self.consensus_error[-1]) if self.steps else 0.0,
            "angle_disagreement_deg": (
                math.degrees(float(self.angle_disagreement[-1])) if self.steps else 0.0
            ),
            "target_radius": self.target_boundary[0],
            "agreed_radius": float(final_r.mean()),
            "agreed_angle_deg": math.degrees(agreed_theta),
            "radius_spread": float(final_r.max() - final_r.min()),
            "converged_step": self.converged_step,
            "final_centroid_distance": float(self.centroid_distance[-1].max()),
            "final_positions": self.positions[-1].tolist(),
        }


def build_density(s: Scenario) -> Density:
    """The true (world-frame) density of a scenario."""
    d = s.density
    if d.kind == "uniform":
        return Uniform()
    if d.kind == "grid":
        return GridDensity(np.asarray(d.grid, dtype=np.float64), tuple(d.extent))
    mixture = GaussianMixture(np.asarray(d.means), np.asarray(d.covs), np.asarray(d.weights))
    if d.kind == "moving_gaussian":
        return MovingGaussian(mixture, d.velocity_array, np.asarray(d.path).reshape(-1, 2),
                              float(d.speed or 0.0))
    return mixture


@dataclass(frozen=True, eq=False)
class _Setup:
    world: WorldParams
    proposals: FloatArray
    weights: FloatArray


def _setup(s: Scenario, seed: int) -> tuple[_Setup, dict[str, np.random.Generator]]:
    streams = np.random.SeedSequence(seed).spawn(5)
    rngs = dict(
        zip(
            ("init", "proposals", "sensors", "network", "metrics"),
            (np.random.default_rng(c) for c in streams),
            strict=True,
        )
    )
    n = s.robots.count
    r_star, theta_star = s.workspace.radius, s.workspace.angle
    anchor0 = np.asarray(s.anchor.position, dtype=np.float64)
    nominal = Square(anchor0, r_star, theta_star)
    if s.robots.positions:
        xy = np.asarray(s.robots.positions, dtype=np.float64)
    else:
        xy = nominal.sample(rngs["init"], n)
    if s.robots.headings_deg:
        psi = np.radians(np.asarray(s.robots.headings_deg, dtype=np.float64))
    else:
        psi = rngs["init"].uniform(-math.pi, math.pi, n)
    b = s.boundary
    radii = b.sample_radius_proposals(r_star, n, rngs["proposals"])
    angles = np.asarray(wrap_angle(b.sample_angle_proposals(theta_star, n, rngs["proposals"])))
    sigmas = s.sensors.anchor_sigmas(n)
    weights = np.array([anchor_weight(float(x)) for x in sigmas])
    params = WorldParams(
        initial_poses=np.column_stack([xy, wrap_angle(psi)]),
        anchor_start=anchor0,
        anchor_waypoints=np.asarray(s.anchor.waypoints, dtype=np.float64).reshape(-1, 2),
        anchor_speed=float(s.anchor.speed),
        density=build_density(s),
        workspace_radius=r_star,
        workspace_angle=theta_star,
        anchor_sigmas=sigmas,
        heading_sigma=s.sensors.heading_sigma,
        heading_reference=s.sensors.heading_reference,
        odometry_drift=s.sensors.odometry_drift,
        dynamics=s.robots.dynamics,
        max_speed=s.robots.max_speed,
        max_turn_rate=math.radians(s.robots.max_turn_rate_deg),
    )
    return _Setup(params, np.column_stack([radii, angles]), weights), rngs


def simulate(s: Scenario, method: str, seed: int | None = None) -> RunResult:
    """Run one trial of ``method`` on scenario ``s`` with ``seed`` (default: the scenario's)."""
    if method not in METHODS:
        raise ValueError(f"method: unknown {method!r}; allowed: {', '.join(METHODS)}")
    seed = s.seed if seed is None else int(seed)
    setup, rngs = _setup(s, seed)
    world = World(setup.world, rngs["sensors"])
    n = s.robots.count
    r_star, theta_star = s.workspace.radius, s.workspace.angle
    consensus = ConsensusMethod(s.boundary.consensus) if method == "aoc" else None
    agents = []
    for i in range(n):
        radius, angle = (r_star, theta_star) if method == "cvt" else setup.proposals[i]
        agents.append(
            CoverageAgent(
                AgentConfig(
                    robot_id=i,
                    radius=float(radius),
                    angle=float(angle),
                    consensus=consensus,
                    alpha=s.boundary.alpha,
                    tolerance=s.boundary.tolerance,
                    gain=s.robots.gain,
                    max_speed=s.robots.max_speed,
                    dynamics=s.robots.dynamics,
                    max_turn_rate=math.radians(s.robots.max_turn_rate_deg),
                    lookahead=s.robots.lookahead,
                    epsilon=s.convergence.epsilon,
                    radius_min=s.boundary.radius_floor(r_star),
                )
            )
        )
    bus = InProcessBus(s.network.drop, rngs["network"])
    target = weighted_circular_mean(setup.proposals[:, 0], setup.proposals[:, 1], setup.weights)

    static_truth = world.params.density.is_static and world.params.anchor_waypoints.shape[0] == 0
    h_star, p_star = optimal_cost(
        world.positions,
        world.nominal_workspace(),
        world.density,
        s.metrics.restarts,
        rngs["metrics"],
    )
    optimum_center = world.nominal_workspace().center
    positions, headings, anchors, costs, optima, dists = [], [], [], [], [], []
    boundaries, rounds_used = [], []

    def snapshot() -> None:
        """Record truth for the current state (metrics from truth, world frame)."""
        nonlocal h_star, p_star, optimum_center
        region, density = world.nominal_workspace(), world.density
        if not static_truth and world.step_index > 0:
            # A moving density or anchor moves the optimum: follow it with Lloyd warm-started
            # from the previous optimum carried along with the workspace (restarts are spent
            # once, at t = 0).
            shifted = p_star + (region.center - optimum_center)
            h_star, p_star = optimal_cost(shifted, region, density, 0, rngs["metrics"])
            optimum_center = region.center
        cost, dist = coverage_state(world.positions, region, density)
        positions.append(world.positions)
        headings.append(world.poses[:, 2].copy())
        anchors.append(world.anchor)
        costs.append(cost)
        optima.append(h_star)
        dists.append(dist)

    snapshot()
    converged_step: int | None = None
    for step in range(s.steps):
        for agent, obs in zip(agents, world.observe(exact_global=method == "cvt"), strict=True):
            agent.observe(obs)
        links = adjacency(s.network.graph, world.positions, s.network.range)
        if step == 0 and consensus is not None and not is_connected(links):
            raise SimulationError(
                f"network: the initial {s.network.graph} graph is disconnected, but boundary "
                "consensus needs a connected graph; allowed: a larger network.range or "
                "another network.graph"
            )
        used = 0
        while True:
            inbox = bus.deliver([a.message(used) for a in agents], links)
            for agent, received in zip(agents, inbox, strict=True):
                agent.receive(received)
            used += 1
            if used >= s.boundary.max_rounds or all(a.consensus_converged for a in agents):
                break
        commands = [a.act() for a in agents]
        boundaries.append([a.boundary for a in agents])
        rounds_used.append(used)
        if converged_step is None and all(a.converged for a in agents):
            converged_step = step
        world.advance(commands, s.dt)
        snapshot()
        if s.convergence.stop and converged_step is not None:
            break

    return RunResult(
        method=method,
        seed=seed,
        dt=s.dt,
        positions=np.asarray(positions),
        headings=np.asarray(headings),
        anchor=np.asarray(anchors),
        cost=np.asarray(costs),
        optimal=np.asarray(optima),
        centroid_distance=np.asarray(dists),
        boundary=np.asarray(boundaries, dtype=np.float64).reshape(-1, n, 2),
        rounds=np.asarray(rounds_used, dtype=np.float64),
        proposals=setup.proposals,
        target_boundary=(float(target[0]), float(target[1])),
        converged_step=converged_step,
        extra={"messages_sent": bus.sent, "messages_delivered": bus.delivered},
    )

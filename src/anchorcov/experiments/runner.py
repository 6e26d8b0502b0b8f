"""Turn a validated scenario into a run: the world, the agents and the engine spec.

Methods (paper, section "Experiments and Results"):

- ``cvt``: the GPS baseline: world frame, true positions, exact anchor, nominal workspace.
- ``aoc``: anchor-oriented coverage with boundary consensus.
- ``aoc-nc``: anchor-oriented coverage without consensus (each robot keeps its own ``r_i, θ_i``).
- ``aoc-kf``: ``aoc`` with each robot's anchor detections Kalman-filtered in its odometry frame
  (docs/estimator.md; beyond the paper, so not among a scenario's default methods nor ``run
  --method all``).

The scenario's ``[estimator]`` sets how ``aoc`` and ``aoc-nc`` robots filter their detections
(default ``none``, the paper); ``aoc-kf`` always filters with ``kalman``, ``cvt`` never (GPS).
All run the same agent code over the same network, so they differ only in what the robots
know. Random streams are spawned from ``SeedSequence(seed)``, one per purpose (initial positions,
initial headings, radius proposals, angle proposals, sensors, network, metrics): every method
sees the same trial start and the same proposals, and turning one noise source on does not
shift the draws of another.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..agent.agent import AgentConfig, CoverageAgent, anchor_weight
from ..agent.anchor_estimate import AnchorEstimator
from ..agent.consensus import ConsensusMethod, weighted_circular_mean
from ..agent.law import ControlLaw
from ..agent.safety import SafetyConfig
from ..geometry import (
    Density,
    GaussianMixture,
    GridDensity,
    MovingGaussian,
    Square,
    Uniform,
    wrap_angle,
)
from ..geometry.polygon import FloatArray
from ..limits import MAX_SEED
from ..sim.engine import EngineSpec, RunResult, SimulationError, check_initial_graph, run
from ..sim.world import World, WorldParams
from .config import Scenario

if TYPE_CHECKING:
    from .reading import PointSpec

__all__ = [
    "CONSENSUS_METHODS",
    "METHODS",
    "PAPER_METHODS",
    "Trial",
    "TrialStart",
    "anchor_estimator",
    "available_memory",
    "build_density",
    "check_memory",
    "preflight",
    "prepare",
    "reference_boundary",
    "robot_radius",
    "run_memory_bytes",
    "scenario_boundary",
    "simulate",
    "trial_start",
    "truth_boundary",
]

METHODS = ("cvt", "aoc", "aoc-nc", "aoc-kf")
#: The paper's methods (``run --method all``, a scenario's default ``methods``).
PAPER_METHODS = ("cvt", "aoc", "aoc-nc")
#: The methods that run boundary consensus.
CONSENSUS_METHODS = ("aoc", "aoc-kf")
_STREAMS = ("positions", "headings", "radius", "angle", "sensors", "network", "metrics")


def build_density(s: Scenario) -> Density:
    """The true (world-frame) density of a scenario."""
    d = s.density
    if d.kind == "uniform":
        return Uniform()
    if d.kind == "grid":
        assert d.extent is not None  # guaranteed by the schema
        return GridDensity(d.grid_array, d.extent)
    mixture = GaussianMixture(d.means_array, d.covs_array, d.weights_array)
    if d.kind == "moving_gaussian":
        path = np.asarray(d.path, dtype=np.float64).reshape(-1, 2)
        return MovingGaussian(mixture, d.velocity_array, path, float(d.speed or 0.0))
    return mixture


@dataclass(frozen=True, eq=False)
class TrialStart:
    """What one trial seed fixes for every method: start poses, proposals and weights."""

    poses: FloatArray  # (N, 3) world x, y, ψ
    proposals: FloatArray  # (N, 2) r_i, θ_i
    weights: FloatArray  # (N,) w_i = 1/(σ² + σ₀²)
    seeds: dict[str, np.random.SeedSequence]


def trial_start(s: Scenario, seed: int) -> TrialStart:
    """Draw a trial's start from its seed (the same for every method)."""
    seeds = dict(zip(_STREAMS, np.random.SeedSequence(seed).spawn(len(_STREAMS)), strict=True))
    rng = {k: np.random.default_rng(v) for k, v in seeds.items()}
    n = s.robots.count
    r_star, theta_star = s.workspace.radius, s.workspace.angle
    xy = s.robots.initial_positions
    if xy is None:
        xy = Square(s.anchor.position, r_star, theta_star).sample(rng["positions"], n)
    psi = s.robots.initial_headings
    if psi is None:
        psi = rng["headings"].uniform(-math.pi, math.pi, n)
    b = s.boundary
    radii = b.sample_radius_proposals(r_star, n, rng["radius"])
    angles = np.asarray(wrap_angle(b.sample_angle_proposals(theta_star, n, rng["angle"])))
    weights = np.array([anchor_weight(float(x)) for x in s.sensors.anchor_sigmas(n)])
    poses = np.column_stack([xy, wrap_angle(psi)])
    return TrialStart(poses, np.column_stack([radii, angles]), weights, seeds)


def reference_boundary(s: Scenario, start: TrialStart) -> tuple[float, float]:
    """The workspace ``(r, θ)`` that truth is measured on and that CVT covers.

    ``metrics.workspace = "nominal"``: the scenario's ``(r*, θ*)``. ``"agreed"``: the
    inverse-variance weighted mean of the trial's proposals, the boundary exact consensus
    agrees on; then CVT, given GPS, covers the same workspace the team agreed on, and the
    comparison isolates localisation from boundary estimation (Theorem 1's setting).
    """
    if getattr(s.metrics, "workspace", "nominal") == "agreed":
        radii, angles = start.proposals[:, 0], start.proposals[:, 1]
        r, theta = weighted_circular_mean(radii, angles, start.weights)
        return float(r), float(theta)
    return s.workspace.radius, s.workspace.angle


def scenario_boundary(s: Scenario, seed: int) -> tuple[float, float]:
    """``(r, θ)`` of the workspace truth is measured on in trial ``seed`` of ``s``:
    :func:`reference_boundary` of the trial's start (drawn only for ``"agreed"``, which needs
    the trial's proposals)."""
    if getattr(s.metrics, "workspace", "nominal") == "nominal":
        return s.workspace.radius, s.workspace.angle
    r, theta = reference_boundary(s, trial_start(s, seed))
    return float(r), float(theta)


def truth_boundary(point: PointSpec, seed: int) -> tuple[float, float]:
    """:func:`scenario_boundary` of a stored sweep point (its resolved configuration, as a
    results directory records it): for ``"nominal"`` (the default) read from the configuration
    without validating it, so that figures of a directory written by another version still
    draw."""
    if point.get("metrics.workspace", "nominal") == "nominal":
        ws = point.config.get("workspace") or {}
        return float(ws.get("radius", 1.0)), math.radians(ws.get("angle_deg", 0.0))
    return scenario_boundary(point.scenario(), seed)


def _world_params(s: Scenario, start: TrialStart) -> WorldParams:
    radius, angle = reference_boundary(s, start)
    return WorldParams(
        initial_poses=start.poses,
        anchor_start=np.asarray(s.anchor.position, dtype=np.float64),
        anchor_waypoints=s.anchor.path[1:],
        anchor_speed=float(s.anchor.speed),
        density=build_density(s),
        workspace_radius=radius,
        workspace_angle=angle,
        anchor_sigmas=s.sensors.anchor_sigmas(s.robots.count),
        heading_sigma=s.sensors.heading_sigma,
        heading_reference=s.sensors.heading_reference,
        odometry_drift=s.sensors.odometry_drift,
        dynamics=s.robots.dynamics,
        max_speed=s.robots.max_speed,
        max_turn_rate=s.robots.max_turn_rate,
    )


def robot_radius(s: Scenario) -> float:
    """The robots' body radius ρ (m) that truth counts contacts with: ``safety.radius``
    (:data:`~anchorcov.sim.metrics.ROBOT_RADIUS` by default), whether or not the filter is on:
    point robots collide as much as filtered ones could."""
    return float(s.safety.radius)


def control_law(s: Scenario) -> ControlLaw:
    """The robots' :class:`~anchorcov.agent.law.ControlLaw`: every field from the ``robots``
    section's field of the same name, but ``epsilon`` from ``convergence``."""
    names = [f.name for f in fields(ControlLaw) if f.name != "epsilon"]
    return ControlLaw(
        epsilon=s.convergence.epsilon, **{name: getattr(s.robots, name) for name in names}
    )


def safety_config(s: Scenario) -> SafetyConfig | None:
    """The robots' collision-avoidance filter from the ``safety`` section (None when it is
    off); its projection defaults to the law's ``robots.lookahead``, and its ``dt`` (how far a
    neighbour heard some steps ago may have moved) is the scenario's."""
    v = s.safety
    if not v.enabled:
        return None
    projection = s.robots.lookahead if v.projection is None else v.projection
    return SafetyConfig(v.radius, v.distance, v.gain, projection, v.boundary, s.dt)


def anchor_estimator(s: Scenario, method: str) -> AnchorEstimator:
    """How ``method``'s robots filter their anchor detections (docs/estimator.md): ``none`` for
    ``cvt`` (exact), ``kalman`` for ``aoc-kf``, else ``estimator.kind``. The Kalman filter's
    process noise is what the scenario tells a robot of the anchor and of its own odometry:
    white acceleration ``q_a = anchor.speed² / estimator.maneuver_time``, and the odometry
    random walk ``q_d = sensors.odometry_drift²``. A moving anchor's velocity is not known
    beforehand: no velocity prior (the two-point start, unbiased from the first step; a prior of
    mean 0 lagged the anchor while the filter started), and for a static one it is 0.
    """
    kind = {"cvt": "none", "aoc-kf": "kalman"}.get(method, s.estimator.kind)
    speed = float(s.anchor.speed) if not s.anchor.is_static else 0.0
    return AnchorEstimator(
        kind=kind,
        acceleration=speed * speed / s.estimator.maneuver_time,
        drift=s.sensors.odometry_drift**2,
        velocity=math.inf if speed > 0 else 0.0,
    )


def _agents(s: Scenario, method: str, start: TrialStart) -> list[CoverageAgent]:
    consensus = ConsensusMethod(s.boundary.consensus) if method in CONSENSUS_METHODS else None
    estimator = anchor_estimator(s, method)
    r_star = s.workspace.radius
    reference = reference_boundary(s, start)
    law = control_law(s)
    safety = safety_config(s)
    agents = []
    for i in range(s.robots.count):
        radius, angle = reference if method == "cvt" else start.proposals[i]
        config = AgentConfig(
            robot_id=i,
            radius=float(radius),
            angle=float(angle),
            consensus=consensus,
            alpha=s.boundary.alpha,
            tolerance=s.boundary.tolerance,
            law=law,
            radius_min=s.boundary.radius_floor(r_star),
            max_age=s.network.max_age,
            safety=safety,
            estimator=estimator,
        )
        agents.append(CoverageAgent(config))
    return agents


def agent_config(s: Scenario, method: str, seed: int, robot_id: int) -> AgentConfig:
    """What robot ``robot_id`` of a trial is configured with before it starts (its proposal
    (r_i, θ_i) drawn from the trial's seed, gains, limits): all a robot process takes from the
    scenario; nothing of the world's state."""
    if method not in METHODS:
        raise SimulationError(f"method: unknown {method!r}; allowed: {', '.join(METHODS)}")
    if not 0 <= robot_id < s.robots.count:
        raise SimulationError(
            f"robot id: {robot_id} is not in the team; allowed: 0 … {s.robots.count - 1}"
        )
    return _agents(s, method, trial_start(s, seed))[robot_id].config


# Memory of one run, measured (issue 13): every state is recorded, ~200-320 B per robot and
# step in the simulation and its per-step table, plus ~1.2 kB per step whatever the team size,
# and the network's dense N × N preflight; the estimate rounds these up. Since the workspace
# centres and headings are recorded (three more list columns), writing the per-step table also
# takes a fixed 20-35 MB of the Parquet writer's buffers (high-water mark: 300 robots, 300
# steps, 59 MB in all; 1000 steps, 117 MB), which the per-step terms no longer covered.
_BYTES_PER_ROBOT_STEP = 384
_BYTES_PER_STEP = 1536
_BYTES_PER_ROBOT_PAIR = 24
_BYTES_PER_RUN = 32 << 20


def run_memory_bytes(s: Scenario) -> int:
    """An upper estimate of the memory one run of ``s`` needs beyond the interpreter's own."""
    n, states = s.robots.count, s.steps + 1
    per_state = _BYTES_PER_STEP + _BYTES_PER_ROBOT_STEP * n
    return _BYTES_PER_RUN + states * per_state + _BYTES_PER_ROBOT_PAIR * n * n


def available_memory() -> int | None:
    """Bytes this machine can still give a process (Linux ``MemAvailable``), or None if unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (OSError, ValueError, AttributeError):
        return None


def check_memory(s: Scenario) -> None:
    """Refuse (SimulationError) a run that would need more memory than this machine has, before
    anything is allocated: steps × robots is the size of what a run records."""
    need = run_memory_bytes(s)
    have = available_memory()
    if have is not None and need > have:
        gib = 2.0**30
        raise SimulationError(
            f"steps, robots.count: a run of {s.steps} steps with {s.robots.count} robots needs "
            f"about {need / gib:.1f} GiB, more than the {have / gib:.1f} GiB this machine has "
            "available; allowed: fewer steps or robots (memory grows with steps × robots)"
        )


def preflight(s: Scenario, methods: Iterable[str], seeds: Iterable[int]) -> None:
    """Refuse, before anything runs, what some run would refuse midway: an unknown method, a run
    larger than this machine's memory, or a disconnected initial graph where boundary consensus
    needs a connected one."""
    methods = list(methods)
    for m in methods:
        if m not in METHODS:
            raise SimulationError(f"method: unknown {m!r}; allowed: {', '.join(METHODS)}")
    check_memory(s)
    if not set(methods) & set(CONSENSUS_METHODS):
        return
    for seed in seeds:
        start = trial_start(s, seed)
        check_initial_graph(
            s.network.graph, start.poses[:, :2], s.network.range, f" of seed {seed}"
        )


@dataclass(frozen=True, eq=False)
class Trial:
    """Everything one run of ``method`` needs, built from a scenario and a seed (nothing run)."""

    scenario: Scenario
    method: str
    seed: int
    start: TrialStart
    world: World
    agents: list[CoverageAgent]
    spec: EngineSpec
    rngs: dict[str, np.random.Generator]
    target: tuple[float, float]


def prepare(s: Scenario, method: str, seed: int | None = None, *, batched: bool = True) -> Trial:
    """Build the world, the agents and the engine spec of one trial (see :func:`simulate`)."""
    seed = s.seed if seed is None else int(seed)
    preflight(s, [method], [seed])
    start = trial_start(s, seed)
    world = World(_world_params(s, start), start.seeds["sensors"])
    spec = EngineSpec(
        steps=s.steps,
        dt=s.dt,
        graph=s.network.graph,
        comm_range=s.network.range,
        drop=s.network.drop,
        max_rounds=s.boundary.max_rounds,
        restarts=s.metrics.restarts,
        collision_radius=robot_radius(s),
        exact_global=method == "cvt",
        require_connected=method in CONSENSUS_METHODS,
        stop_on_convergence=s.convergence.stop,
        batched=batched,
    )
    rngs = {k: np.random.default_rng(start.seeds[k]) for k in ("network", "metrics")}
    target = weighted_circular_mean(start.proposals[:, 0], start.proposals[:, 1], start.weights)
    return Trial(
        s,
        method,
        seed,
        start,
        world,
        _agents(s, method, start),
        spec,
        rngs,
        (float(target[0]), float(target[1])),
    )


def _check_simulate_args(
    s: object, method: object, seed: object, observer: object, batched: object, progress: object
) -> None:
    """Refuse, naming the argument and what it accepts, what a script may pass wrong:
    ``TypeError`` for a wrong type, :class:`SimulationError` (a ``ValueError``) for a value out
    of range. Inside, the run trusts its types; a wrong one there would surface as an
    ``AttributeError`` deep in the engine."""
    if not isinstance(s, Scenario):
        hint = (
            f" (load it first: anchorcov.load_scenario({s!r}))" if isinstance(s, str | Path) else ""
        )
        raise TypeError(
            "simulate.scenario: must be a Scenario (from anchorcov.load_scenario); "
            f"got {type(s).__name__}{hint}"
        )
    if not isinstance(method, str):
        raise TypeError(
            f"simulate.method: must be a method name ({', '.join(METHODS)}); "
            f"got {type(method).__name__}"
        )
    if method not in METHODS:
        raise SimulationError(f"simulate.method: unknown {method!r}; allowed: {', '.join(METHODS)}")
    if seed is not None:
        if isinstance(seed, bool | np.bool_) or not isinstance(seed, numbers.Integral):
            raise TypeError(
                f"simulate.seed: must be an integer or None (the scenario's seed); "
                f"got {type(seed).__name__}"
            )
        if not 0 <= int(seed) <= MAX_SEED:
            raise SimulationError(f"simulate.seed: must be in [0, {MAX_SEED}]; got {seed}")
    for name, hook in (("observer", observer), ("progress", progress)):
        if hook is not None and not callable(hook):
            raise TypeError(
                f"simulate.{name}: must be a function or None; got {type(hook).__name__}"
            )
    if not isinstance(batched, bool | np.bool_):
        raise TypeError(f"simulate.batched: must be a bool; got {type(batched).__name__}")


def simulate(
    s: Scenario,
    method: str,
    seed: int | None = None,
    observer: Callable[[int, World, Sequence[Any]], None] | None = None,
    *,
    batched: bool = True,
    progress: Callable[[int], None] | None = None,
) -> RunResult:
    """Run one trial of ``method`` on scenario ``s`` with ``seed`` (default: the scenario's).

    ``observer(step, world, agents)`` is called every step after the robots act (see
    :func:`anchorcov.sim.engine.run`). ``batched=False`` forces the per-agent path (the
    reference) even where the batched team path (:mod:`anchorcov.agent.team`) supports the set-up;
    both give the same results to rounding. ``progress(step)`` is called at each step's start
    (a progress bar's hook): it sees the step index only and changes neither the path the run
    takes nor a bit of its result.

    Raises ``TypeError`` for an argument of the wrong type (``s`` not a :class:`Scenario`, say)
    and :class:`~anchorcov.sim.engine.SimulationError` for an unknown method, a seed out of
    range or a set-up that cannot run (see :func:`preflight`)."""
    _check_simulate_args(s, method, seed, observer, batched, progress)
    t = prepare(s, method, seed, batched=batched)
    return run(
        t.world,
        t.agents,
        t.spec,
        t.rngs,
        method=method,
        seed=t.seed,
        proposals=t.start.proposals,
        target=t.target,
        observer=observer,
        progress=progress,
    )

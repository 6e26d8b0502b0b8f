"""The team run inside the Robotarium's simulator: anchorcov's agents, the Robotarium's physics.

Per control step (``sim.engine.drive``, the one step loop, with :class:`RobotariumStepper` as
its stepper):

1. the world (``sim.world.World``, here a mirror of the Robotarium's poses mapped back to the
   scenario's frame, :mod:`anchorcov.robotarium.arena`) turns truth into each robot's own
   observation with anchorcov's sensor model (``World.observe``: odometry in the robot's own
   frame, its noisy anchor estimate, its heading, the density it senses);
2. one :class:`~anchorcov.agent.agent.CoverageAgent` per robot exchanges messages over the
   in-process bus until consensus settles, and acts (``sim.engine.AgentStepper``, the
   per-agent reference path);
3. each robot's unicycle command ``(v, ω)`` is scaled into the arena, passed through the
   Robotarium's own barrier certificate (``create_unicycle_barrier_certificate_with_boundary``:
   pairwise separation and the arena's walls) and its actuator limits, and the Robotarium
   steps its unicycle model for its ``time_step`` (0.033 s);
4. the Robotarium's new poses, mapped back, are the world's truth (``World.moved``), and the
   engine's ``Recorder`` measures H, H* and regret on them (``sim.metrics``), as for ``run``.

So nothing of the team's brain changes: it sees only its own sensors, and the Robotarium is the
physics. The result is a :class:`~anchorcov.sim.engine.RunResult` whose ``summary()`` has the
keys of ``anchorcov run --json`` and the Robotarium's own counts.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..agent.agent import CoverageAgent
from ..experiments.config import Scenario
from ..experiments.runner import prepare
from ..geometry.polygon import FloatArray, IntArray
from ..sim.engine import AgentStepper, EngineSpec, Recorder, RunResult, StepReport, drive
from ..sim.network import InProcessBus
from ..sim.world import World
from .arena import PROJECTION_DISTANCE, SAFETY_RADIUS, ArenaMap, arena_map, robotarium_scenario
from .compat import (
    RobotariumError,
    Simulator,
    certified,
    error_counts,
    load,
    make_robotarium,
    wheel_limited,
)

__all__ = ["ROBOTARIUM_METHODS", "RobotariumStepper", "default_steps", "run_robotarium"]

#: The methods a Robotarium run takes: the anchor-oriented team, with and without consensus,
#: and the GPS baseline ``cvt`` (``run``'s: the same agents, observing their true world-frame
#: poses, which the Robotarium's tracking system gives its robots; the stepper's
#: :class:`~anchorcov.sim.engine.AgentStepper` observes them so when the spec says
#: ``exact_global``).
ROBOTARIUM_METHODS = ("aoc", "aoc-nc", "cvt")


def _min_distance(points: FloatArray) -> float:
    """Smallest pairwise distance of ``points`` (2, N); inf for fewer than two."""
    n = points.shape[1]
    if n < 2:
        return math.inf
    i, j = np.triu_indices(n, 1)
    return float(np.hypot(points[0, i] - points[0, j], points[1, i] - points[1, j]).min())


def _check_start(points: FloatArray, diameter: float) -> None:
    """Refuse a start (arena metres, (2, N)) that puts two robots closer than a robot is wide:
    no testbed could place them there, and the certificate would spend the first steps pushing
    them apart, a collision the Robotarium flags at every one of those steps."""
    n = points.shape[1]
    if n < 2:
        return
    i, j = np.triu_indices(n, 1)
    gaps = np.hypot(points[0, i] - points[0, j], points[1, i] - points[1, j])
    k = int(np.argmin(gaps))
    if gaps[k] < diameter:
        raise RobotariumError(
            f"start: robots {i[k]} and {j[k]} start {gaps[k]:.3f} m apart in the arena, closer "
            f"than the Robotarium's robots are wide ({diameter:.3f} m); allowed: a start whose "
            "robots are at least that far apart (another --seed, or robots.positions)"
        )


class RobotariumStepper:
    """:class:`~anchorcov.sim.engine.AgentStepper`'s step, then the Robotarium moves the
    robots (module docstring); it moves the world itself (its report's ``commands`` is None)."""

    path = "robotarium"

    def __init__(
        self,
        world: World,
        agents: Sequence[CoverageAgent],
        spec: EngineSpec,
        bus: InProcessBus,
        arena: ArenaMap,
        sim: Simulator,
    ) -> None:
        self.world, self.spec, self.arena, self.sim = world, spec, arena, sim
        self.team = AgentStepper(world, agents, spec, bus, None)
        self.robotarium = make_robotarium(sim, arena.to_arena(world.poses))
        x_min, y_min, width, height = sim.boundaries
        self.barrier = sim.unicycle_barrier(
            safety_radius=SAFETY_RADIUS,
            projection_distance=PROJECTION_DISTANCE,
            boundary_points=np.array([x_min, x_min + width, y_min, y_min + height]),
        )
        self.ids = np.arange(world.n)
        # get_poses returns the simulator's live array (compat fix 5): a copy a step.
        self.poses = np.array(self.robotarium.get_poses(), dtype=np.float64)
        self.barrier_failures = 0
        self.min_separation = _min_distance(self.poses[:2])
        _check_start(self.poses[:2], sim.robot_diameter)

    @property
    def messages(self) -> tuple[int, int]:
        """Messages ``(sent, delivered)`` so far."""
        return self.team.messages

    def step(self, step: int, graph: tuple[IntArray, IntArray], max_rounds: int) -> StepReport:
        report = self.team.step(step, graph, max_rounds)
        assert report.commands is not None
        wanted = self.arena.commands(list(report.commands))
        safe, solved = certified(self.barrier, wanted, self.poses)
        self.barrier_failures += not solved
        # set_velocities clips its argument in place (compat fix 5): it gets its own array.
        self.robotarium.set_velocities(self.ids, wheel_limited(self.sim, safe).copy())
        self.robotarium.step()
        self.poses = np.array(self.robotarium.get_poses(), dtype=np.float64)
        self.min_separation = min(self.min_separation, _min_distance(self.poses[:2]))
        self.world.moved(self.arena.from_arena(self.poses), self.spec.dt)
        return report._replace(commands=None)


def default_steps(s: Scenario) -> int:
    """Robotarium steps that last the scenario's own duration, ``steps × dt``
    (:class:`~anchorcov.robotarium.compat.RobotariumError` without the simulator)."""
    return max(1, round(s.steps * s.dt / load().time_step))


def run_robotarium(
    s: Scenario,
    method: str = "aoc",
    seed: int | None = None,
    steps: int | None = None,
    *,
    progress: Callable[[int], None] | None = None,
) -> RunResult:
    """One trial of ``method`` (:data:`ROBOTARIUM_METHODS`) on scenario ``s`` inside the
    Robotarium's simulator, for ``steps`` Robotarium steps (default :func:`default_steps`),
    from the trial start of ``seed`` (default: the scenario's), the start ``anchorcov run``
    draws. Raises :class:`~anchorcov.robotarium.compat.RobotariumError` for a missing
    simulator or a scenario the arena cannot hold, and the runner's errors otherwise."""
    if method not in ROBOTARIUM_METHODS:
        raise RobotariumError(
            f"method: {method!r} does not run on the Robotarium; allowed: "
            f"{', '.join(ROBOTARIUM_METHODS)}"
        )
    sim = load()
    arena = arena_map(s, sim, seed)
    mapped = robotarium_scenario(s, default_steps(s) if steps is None else steps, arena, sim)
    trial = prepare(mapped, method, seed, batched=False)
    spec, world = trial.spec, trial.world
    bus = InProcessBus(spec.drop, trial.rngs["network"])
    record = Recorder(world, spec, trial.rngs)
    stepper = RobotariumStepper(world, trial.agents, spec, bus, arena, sim)
    drive(world, stepper, spec, record, progress)
    sent, delivered = stepper.messages
    counts = error_counts(stepper.robotarium)
    extra: dict[str, Any] = {
        "messages_sent": sent,
        "messages_delivered": delivered,
        "consensus_failures": sum(a.consensus_failed for a in trial.agents),
        "team_path": stepper.path,
        "arena_scale": arena.scale,
        "arena_centre_x": arena.centre[0],
        "arena_centre_y": arena.centre[1],
        # Arena metres: the closest two robot centres came, start included.
        # None for a team of one (inf is no JSON).
        "min_separation_m": (
            stepper.min_separation if math.isfinite(stepper.min_separation) else None
        ),
        "barrier_failures": stepper.barrier_failures,
        # The simulator's own per-step checks (what the Robotarium would flag).
        "robotarium_collision_steps": counts["collision"],
        "robotarium_boundary_steps": counts["boundary"],
        "robotarium_actuator_steps": counts["actuator"],
    }
    if any(a.config.safety is not None for a in trial.agents):
        # The robots' own filter ([safety], agent/safety.py) runs before the Robotarium's
        # certificate; its counts under run's names.
        stats = [a.safety_stats for a in trial.agents]
        for key in ("filtered", "infeasible", "failures"):
            extra[f"safety_{key}"] = sum(getattr(st, key) for st in stats)
    return record.result(
        method=method,
        seed=trial.seed,
        proposals=trial.start.proposals,
        target=trial.target,
        consensus=any(a.config.consensus is not None for a in trial.agents),
        extra=extra,
    )

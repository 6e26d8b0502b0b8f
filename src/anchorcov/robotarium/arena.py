"""A scenario's world placed in the Robotarium's arena: one similarity map, and the scenario the
team runs under there.

The arena is the simulator's ``boundaries`` (3.2 × 2 m, centred on the origin). A scenario's
world frame maps to it by ``a = s (p − c)`` with headings unchanged (no rotation, so the common
heading reference stays the arena's x axis): ``c`` is the centre of the box that holds, along
the anchor's whole path, the nominal workspace ``(r*, θ*)`` and the one the team will agree on
(the weighted mean of the trial's proposals, the consensus target, which a trial's seed fixes
before it starts), and the scenario's explicit start positions (``robots.positions``, which
may lie outside both), and ``s`` the largest scale that fits that box inside the arena less
:data:`MARGIN` on every side. ``aoc-nc`` robots whose own proposal reaches past the box are held
in by the certificate's walls. The whole run is scaled in space and not in
time, so a speed maps by ``s`` and a turn rate by 1. docs/robotarium.md has the numbers for the
shipped scenarios.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..agent.consensus import weighted_circular_mean
from ..agent.observation import Command
from ..experiments.config import Scenario, scenario_from_dict, scenario_to_dict
from ..experiments.runner import trial_start
from ..geometry.polygon import FloatArray
from .compat import RobotariumError, Simulator

__all__ = [
    "CERTIFICATE_SEPARATION",
    "MARGIN",
    "MAX_ROBOTS",
    "PROJECTION_DISTANCE",
    "SAFETY_RADIUS",
    "ArenaMap",
    "agreed_workspace",
    "arena_map",
    "robotarium_scenario",
]

#: m, arena: kept free between the scaled workspace and the arena's edge. The certificate holds
#: a robot's projected point ``(SAFETY_RADIUS + PROJECTION_DISTANCE) / 2`` = 0.085 m inside the
#: edge, and that point is ``PROJECTION_DISTANCE`` from the robot's centre: a robot on the
#: workspace's edge keeps its point at least 0.1 m inside, where the walls' barrier (cubic in
#: that distance) barely acts.
MARGIN = 0.15
#: m: the unicycle certificate's ``safety_radius`` (its default, the robots' 0.11 m diameter
#: plus a centimetre), and its ``projection_distance``: the point ahead of each robot that
#: the single-integrator certificate keeps apart.
SAFETY_RADIUS = 0.12
PROJECTION_DISTANCE = 0.05
#: m: the separation the certificate enforces between projected points.
CERTIFICATE_SEPARATION = SAFETY_RADIUS + PROJECTION_DISTANCE
#: The simulator refuses more (``RobotariumABC.__init__`` asserts ``N ≤ 50``).
MAX_ROBOTS = 50


@dataclass(frozen=True)
class ArenaMap:
    """``a = scale · (p − centre)``: world (scenario) frame → arena frame; headings unchanged."""

    scale: float
    centre: tuple[float, float]

    def to_arena(self, poses: FloatArray) -> FloatArray:
        """World poses (N, 3) → the simulator's (3, N) arena poses."""
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        out = np.empty((3, p.shape[0]))
        out[0] = self.scale * (p[:, 0] - self.centre[0])
        out[1] = self.scale * (p[:, 1] - self.centre[1])
        out[2] = p[:, 2]
        return out

    def from_arena(self, x: FloatArray) -> FloatArray:
        """The simulator's (3, N) arena poses → world poses (N, 3)."""
        x = np.asarray(x, dtype=np.float64).reshape(3, -1)
        return np.column_stack(
            [x[0] / self.scale + self.centre[0], x[1] / self.scale + self.centre[1], x[2]]
        )

    def commands(self, commands: list[Command]) -> FloatArray:
        """Each robot's unicycle command ``(v, ω)`` (forward speed ``vx``, world units) as the
        simulator's (2, N) arena velocities: the speed scaled, the turn rate as it is."""
        u = np.array([[c.vx, c.omega] for c in commands], dtype=np.float64).reshape(-1, 2)
        return np.vstack([self.scale * u[:, 0], u[:, 1]])


def _extent(s: Scenario, workspaces: list[tuple[float, float]]) -> tuple[FloatArray, FloatArray]:
    """The world box ``(low, high)`` that squares of these ``(radius, angle)`` about the anchor
    cover along its path (straight between waypoints; a square's box is the same everywhere on
    it, so the path's vertices bound it)."""
    half = max(r * (abs(math.cos(a)) + abs(math.sin(a))) for r, a in workspaces)
    path = np.asarray(s.anchor.path, dtype=np.float64).reshape(-1, 2)
    return path.min(axis=0) - half, path.max(axis=0) + half


def agreed_workspace(s: Scenario, seed: int | None = None) -> tuple[float, float]:
    """``(r, θ)`` the team's consensus converges to in the trial of ``seed`` (default: the
    scenario's): the weighted mean of the proposals that trial draws (paper-notes §1–2)."""
    start = trial_start(s, s.seed if seed is None else int(seed))
    r, theta = weighted_circular_mean(start.proposals[:, 0], start.proposals[:, 1], start.weights)
    return float(r), float(theta)


def arena_map(s: Scenario, sim: Simulator, seed: int | None = None) -> ArenaMap:
    """The map of the trial ``seed`` of scenario ``s`` into ``sim``'s arena (module
    docstring); refuses (:class:`RobotariumError`) a team the simulator or the scaled workspace
    cannot hold."""
    x0, y0, width, height = sim.boundaries
    nominal = (s.workspace.radius, s.workspace.angle)
    low, high = _extent(s, [nominal, agreed_workspace(s, seed)])
    start = s.robots.initial_positions
    if start is not None:
        # A given start outside the workspaces would put robots outside the arena.
        low, high = np.minimum(low, start.min(axis=0)), np.maximum(high, start.max(axis=0))
    size = high - low
    scale = min((width - 2 * MARGIN) / size[0], (height - 2 * MARGIN) / size[1])
    n = s.robots.count
    # Robots at the certificate's separation, hexagonally packed in the scaled nominal workspace.
    side = 2.0 * s.workspace.radius * scale
    packed = int(side * side / (math.sqrt(3.0) / 2.0 * CERTIFICATE_SEPARATION**2))
    limit = min(MAX_ROBOTS, packed)
    if n > limit:
        why = (
            "the simulator's own limit"
            if limit == MAX_ROBOTS
            else f"robots {CERTIFICATE_SEPARATION:g} m apart (the barrier certificate's "
            f"separation) in the {side:.2f} m square the workspace scales to"
        )
        raise RobotariumError(
            f"robots.count: {n} robots do not fit the Robotarium's arena; allowed: at most "
            f"{limit} ({why})"
        )
    centre = (low + high) / 2.0 - np.array([x0 + width / 2.0, y0 + height / 2.0]) / scale
    return ArenaMap(float(scale), (float(centre[0]), float(centre[1])))


def robotarium_scenario(s: Scenario, steps: int, arena: ArenaMap, sim: Simulator) -> Scenario:
    """``s`` as the team runs it in the Robotarium: unicycles stepped every ``sim.time_step``
    for ``steps`` steps, their speed limit the scenario's or the arena's ``max_linear_velocity``
    in world units (whichever is lower), their turn-rate limit the scenario's or the simulator's
    (whichever is lower). ``anchorcov run`` on this scenario is the same team on anchorcov's own
    dynamics (the comparison of tests/test_robotarium.py). A value the schema refuses (too many
    steps) is its one-line :class:`~anchorcov.experiments.config.ConfigError`."""
    data = scenario_to_dict(s)
    robots = data["robots"]
    robots["dynamics"] = "unicycle"
    robots["max_speed"] = min(float(robots["max_speed"]), sim.max_linear_velocity / arena.scale)
    # The certificate's single-integrator → unicycle map caps |ω| at π as well.
    turn = min(sim.max_angular_velocity, math.pi)
    robots["max_turn_rate_deg"] = min(float(robots["max_turn_rate_deg"]), math.degrees(turn))
    data["dt"] = sim.time_step
    data["steps"] = int(steps)
    # The truth metrics' body (collisions closer than 2ρ) is the Robotarium's robot, in world
    # units: its diameter in arena metres over the arena's scale. The filter's D keeps at least
    # that body's width (the scenario's own D where it is larger).
    safety = data["safety"]
    safety["radius"] = 0.5 * sim.robot_diameter / arena.scale
    safety["distance"] = max(float(safety["distance"]), 2.0 * safety["radius"])
    return scenario_from_dict(data, source=f"{s.name} (robotarium)")

"""The simulated world: the only holder of truth (DESIGN invariant 2).

It holds true poses, the true anchor (static or moving along waypoints), the true density
(static or a moving source) and each robot's odometry frame, and turns truth into each robot's
observation in that robot's own frame.

Frames. Robot *i*'s odometry frame ``O_i`` is its true starting pose (a random local frame: the
robot starts at the origin of its own frame, facing its own +x). The common heading reference
is the world's x axis (e.g. magnetic north), so the robot's true heading in the common reference
is its world heading ``ψ_i``. Either a compass reports it every step with fresh noise
``heading_sigma``, or (``initial``) the robot is told its starting heading once at the command
station, with one draw of that noise, and follows it with odometry (NOTES §3).
Odometry may drift: a random walk added to the odometry position. An anchor observation is a
relative measurement made from the robot's body and placed with its (possibly drifted) odometry
pose, plus Gaussian noise ``σ_AP`` per axis, re-drawn every step. The density is sensed the same
way, relative to the body and placed with the odometry pose. So the anchor-relative positions a
robot sends, and its own partition, are immune to odometry drift: drift moves the robot's belief
of where it is and of where the anchor is by the same amount (``tests/test_sim.py`` checks it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..agent.observation import Command, Observation
from ..geometry import SE2, Density, Square, polyline_position, wrap_angle
from ..geometry.polygon import FloatArray
from .dynamics import integrate

__all__ = ["World", "WorldParams"]


@dataclass(frozen=True, eq=False)
class WorldParams:
    """The physical set-up of one trial (truth)."""

    initial_poses: FloatArray  # (N, 3) x, y, ψ in the world frame
    anchor_start: FloatArray  # (2,)
    anchor_waypoints: FloatArray  # (W, 2)
    anchor_speed: float
    density: Density  # world frame; may be time-varying
    workspace_radius: float  # r*
    workspace_angle: float  # θ* (rad)
    anchor_sigmas: FloatArray  # (N,)
    heading_sigma: float  # rad
    heading_reference: str  # "compass" (noisy every step) or "initial" (told once, then odometry)
    odometry_drift: float  # m / sqrt(s)
    dynamics: str
    max_speed: float
    max_turn_rate: float


class World:
    """Truth, sensors and dynamics for ``N`` robots.

    ``seed`` spawns one independent stream per noise source (anchor, heading, initial heading,
    odometry drift), so switching one source on or off leaves the others' draws unchanged.
    """

    NOISE_SOURCES = ("anchor", "heading", "initial_heading", "drift")

    def __init__(self, params: WorldParams, seed: np.random.SeedSequence) -> None:
        self.params = params
        self.rngs = dict(
            zip(self.NOISE_SOURCES, (np.random.default_rng(c) for c in seed.spawn(4)), strict=True)
        )
        self.poses = np.array(params.initial_poses, dtype=np.float64)
        self.n = self.poses.shape[0]
        self.time = 0.0
        self.step_index = 0
        # T_{O_i ← world}: the inverse of each robot's true starting pose.
        self._to_odom = [SE2(*p).inverse() for p in self.poses]
        self._drift = np.zeros((self.n, 2))
        # "initial": each robot is told its starting heading once, with one draw of noise, and
        # carries it forward with its odometry, so its frame-to-reference rotation error is fixed.
        self._initial_heading_error = (
            params.heading_sigma * self.rngs["initial_heading"].standard_normal(self.n)
            if params.heading_reference == "initial"
            else np.zeros(self.n)
        )

    # -- truth ---------------------------------------------------------------------------
    @property
    def positions(self) -> FloatArray:
        return self.poses[:, :2].copy()

    @property
    def anchor(self) -> FloatArray:
        p = self.params
        return polyline_position(p.anchor_start, p.anchor_waypoints, p.anchor_speed, self.time)

    @property
    def density(self) -> Density:
        return self.params.density.at(self.time)

    def nominal_workspace(self) -> Square:
        """The true workspace ``Q``: the nominal ``(r*, θ*)`` square about the true anchor."""
        return Square(self.anchor, self.params.workspace_radius, self.params.workspace_angle)

    # -- sensors ---------------------------------------------------------------------------
    def observe(self, exact_global: bool = False) -> list[Observation]:
        """Each robot's observation in its own frame.

        ``exact_global=True`` is the GPS baseline (CVT): the robot's frame is the world frame and
        its anchor and heading are exact.
        """
        p = self.params
        anchor = self.anchor
        density = self.density
        out: list[Observation] = []
        if exact_global:
            for i in range(self.n):
                pose = SE2(*self.poses[i])
                out.append(
                    Observation(
                        self.step_index, self.time, pose, anchor, 0.0, pose.theta, 0.0, density
                    )
                )
            return out
        noise = self.rngs["anchor"].standard_normal((self.n, 2))
        heading_noise = (
            self.rngs["heading"].standard_normal(self.n)
            if p.heading_reference == "compass"
            else np.zeros(self.n)
        )
        for i in range(self.n):
            true_pose = SE2(*self.poses[i])
            odom = self._to_odom[i].compose(true_pose)
            odom = SE2(odom.x + self._drift[i, 0], odom.y + self._drift[i, 1], odom.theta)
            anchor_body = true_pose.inverse().apply(anchor)
            anchor_own = odom.apply(anchor_body) + p.anchor_sigmas[i] * noise[i]
            if p.heading_reference == "initial":
                # Initial heading (ψ_i(0) + error) plus the odometry's heading change since then.
                start = self.params.initial_poses[i, 2] + self._initial_heading_error[i]
                heading = float(wrap_angle(start + odom.theta))
            else:
                heading = float(wrap_angle(true_pose.theta + p.heading_sigma * heading_noise[i]))
            out.append(
                Observation(
                    self.step_index,
                    self.time,
                    odom,
                    anchor_own,
                    float(p.anchor_sigmas[i]),
                    heading,
                    p.heading_sigma,
                    density.transformed(odom.compose(true_pose.inverse())),
                )
            )
        return out

    # -- dynamics --------------------------------------------------------------------------
    def advance(self, commands: list[Command], dt: float) -> None:
        """Integrate every robot's command for ``dt`` and advance time."""
        p = self.params
        for i, cmd in enumerate(commands):
            self.poses[i] = integrate(
                self.poses[i], cmd, dt, p.dynamics, p.max_speed, p.max_turn_rate
            )
        self.poses[:, 2] = wrap_angle(self.poses[:, 2])
        if p.odometry_drift > 0:
            walk = self.rngs["drift"].standard_normal((self.n, 2))
            self._drift += p.odometry_drift * math.sqrt(dt) * walk
        self.time += dt
        self.step_index += 1

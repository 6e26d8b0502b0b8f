"""The simulated world: the only holder of truth (DESIGN invariant 2).

It holds true poses, the true anchor (static or moving along waypoints), the true density
(static or a moving source) and each robot's odometry frame, and turns truth into each robot's
observation in that robot's own frame.

Frames. Robot *i*'s odometry frame ``O_i`` is its true starting pose (a random local frame: the
robot starts at the origin of its own frame, facing its own +x). The common heading reference
is the world's x axis (e.g. magnetic north), so the robot's true heading in the common reference
is its world heading ``ψ_i``. Either a compass reports it every step with fresh noise
``heading_sigma``, or (``initial``) the robot is told its starting heading once at the command
station, with one draw of that noise, and follows it with odometry (paper-notes §3).
Odometry may drift: a random walk added to the odometry position. An anchor observation is a
relative measurement made from the robot's body and placed with its (possibly drifted) odometry
pose, plus Gaussian noise ``σ_AP`` per axis, re-drawn every step. The density is sensed the same
way, relative to the body and placed with the odometry pose. So the anchor-relative positions a
robot sends, and its own partition, are immune to odometry drift: drift moves the robot's belief
of where it is and of where the anchor is by the same amount (``tests/test_sim.py`` checks it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..agent.observation import Command, Observation, TeamObservation
from ..geometry import Density, Square, polyline_position
from ..geometry.polygon import FloatArray
from ..geometry.se2 import se2_inverse, wrap_scalar
from .dynamics import integrate_all

__all__ = ["SensorArrays", "TeamObservation", "World", "WorldParams", "points_to_world"]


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


@dataclass(frozen=True, eq=False)
class SensorArrays:
    """What the world's sensing reads besides the true poses and the step's random draws, by
    name, for a compiled caller (:mod:`anchorcov.sim.fused`): the world updates them in place
    and never rebinds them. ``to_odom`` (N, 3) each robot's ``O_i ← world``, ``drift`` (N, 2)
    its odometry drift so far, ``sigmas`` (N,) its σ_AP (read-only), ``anchor_start`` (2,)
    the anchor's start (its position throughout when ``static_anchor``)."""

    to_odom: FloatArray
    drift: FloatArray
    sigmas: FloatArray
    anchor_start: FloatArray
    static_anchor: bool


def points_to_world(own_from_world: FloatArray, points: FloatArray) -> FloatArray:
    """Point *i* of ``points`` (N, 2), given in robot *i*'s own frame, in the world frame:
    ``x_w = R(θ)ᵀ(x − t)`` for row *i* of ``own_from_world`` = ``(t, θ)``, the transform
    ``O_i ← world`` with which that robot's sensors placed what they saw at that step (truth:
    its true pose composed with its odometry, drift included; all zeros, the identity, for an
    exact observation). A point the robot placed from a detection comes back where the
    detection put it in the world: the truth plus the detection's noise, whatever the drift."""
    t = np.asarray(own_from_world, dtype=np.float64).reshape(-1, 3)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    c, s = np.cos(t[:, 2]), np.sin(t[:, 2])
    x, y = p[:, 0] - t[:, 0], p[:, 1] - t[:, 1]
    return np.column_stack([c * x + s * y, c * y - s * x])


@njit(cache=True)
def sense_into(
    poses: FloatArray,
    to_odom: FloatArray,
    drift: FloatArray,
    anchor: FloatArray,
    sigmas: FloatArray,
    noise: FloatArray,
    heading_base: FloatArray,
    initial: bool,
    odom: FloatArray,
    own_from_world: FloatArray,
    anchor_own: FloatArray,
    heading: FloatArray,
) -> None:
    """Every robot's odometry pose ``(O_i ← world) ∘ x_i`` plus drift into ``odom`` (N, 3),
    the transform ``O_i ← world`` its sensors place things with into ``own_from_world`` (N, 3),
    its noisy anchor estimate into ``anchor_own`` (N, 2) and its heading in the common reference
    into ``heading`` (N,) (``initial``: ``heading_base + θ_odom``; compass: ``ψ_i +
    heading_base``, the noise). The same arithmetic as :meth:`SE2.compose`/``inverse``/``apply``.
    The engine's one-call step (:mod:`anchorcov.sim.fused`) keeps the outputs between steps."""
    for i in range(poses.shape[0]):
        ax, ay, at = to_odom[i, 0], to_odom[i, 1], to_odom[i, 2]
        bx, by, bt = poses[i, 0], poses[i, 1], poses[i, 2]
        c, s = math.cos(at), math.sin(at)
        ox = ax + c * bx - s * by + drift[i, 0]
        oy = ay + s * bx + c * by + drift[i, 1]
        ot = wrap_scalar(at + bt)
        odom[i, 0], odom[i, 1], odom[i, 2] = ox, oy, ot
        # world → body: the inverse of the true pose.
        cb, sb = math.cos(bt), math.sin(bt)
        ix = -(cb * bx + sb * by)
        iy = sb * bx - cb * by
        it = wrap_scalar(-bt)
        co, so = math.cos(ot), math.sin(ot)
        tx = ox + co * ix - so * iy
        ty = oy + so * ix + co * iy
        tt = wrap_scalar(ot + it)
        own_from_world[i, 0], own_from_world[i, 1], own_from_world[i, 2] = tx, ty, tt
        ct, st = math.cos(tt), math.sin(tt)
        anchor_own[i, 0] = ct * anchor[0] - st * anchor[1] + tx + sigmas[i] * noise[i, 0]
        anchor_own[i, 1] = st * anchor[0] + ct * anchor[1] + ty + sigmas[i] * noise[i, 1]
        if initial:
            heading[i] = wrap_scalar(heading_base[i] + ot)
        else:
            heading[i] = wrap_scalar(bt + heading_base[i])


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
        # The anchor noise, drawn ahead in blocks of steps (the same numbers, in the same order,
        # as one draw per step: the generator fills arrays sequentially).
        self._noise_block = np.empty((0, self.n, 2))
        self._noise_next = 0
        # "initial": each robot is told its starting heading once, with one draw of noise, and
        # carries it forward with its odometry, so its frame-to-reference rotation error is fixed.
        self._initial_heading_error = (
            params.heading_sigma * self.rngs["initial_heading"].standard_normal(self.n)
            if params.heading_reference == "initial"
            else np.zeros(self.n)
        )
        self._initial_heading = np.ascontiguousarray(
            params.initial_poses[:, 2] + self._initial_heading_error, dtype=np.float64
        )
        self._zeros = np.zeros(self.n)
        sigmas = np.ascontiguousarray(params.anchor_sigmas, dtype=np.float64).reshape(self.n)
        sigmas.setflags(write=False)
        #: The sensing's fixed inputs (:class:`SensorArrays`); ``O_i ← world`` is the inverse of
        #: each robot's true starting pose.
        self.sensing = SensorArrays(
            to_odom=se2_inverse(self.poses),
            drift=np.zeros((self.n, 2)),
            sigmas=sigmas,
            anchor_start=np.ascontiguousarray(params.anchor_start, dtype=np.float64).reshape(2),
            static_anchor=params.anchor_waypoints.shape[0] == 0,
        )

    # -- truth ---------------------------------------------------------------------------
    @property
    def positions(self) -> FloatArray:
        return self.poses[:, :2].copy()

    @property
    def anchor(self) -> FloatArray:
        p = self.params
        if self.sensing.static_anchor:
            return self.sensing.anchor_start.copy()
        return polyline_position(p.anchor_start, p.anchor_waypoints, p.anchor_speed, self.time)

    @property
    def density(self) -> Density:
        return self.params.density.at(self.time)

    def nominal_workspace(self) -> Square:
        """The true workspace ``Q``: the nominal ``(r*, θ*)`` square about the true anchor."""
        return Square(self.anchor, self.params.workspace_radius, self.params.workspace_angle)

    # -- sensors ---------------------------------------------------------------------------
    def observe_team(self, exact_global: bool = False) -> TeamObservation:
        """Every robot's observation at this step, as arrays (row *i*: robot *i*'s own frame).

        ``exact_global=True`` is the GPS baseline (CVT): each robot's frame is the world frame
        and its anchor and heading are exact. Otherwise, per robot: the odometry pose
        ``O_i ← world`` composed with the true pose (plus drift), the anchor seen from the body
        and placed with the odometry pose plus ``σ_AP`` noise, and the heading from the compass
        or from the initial heading carried by odometry (module docstring).
        """
        p = self.params
        anchor = self.anchor
        density = self.density
        n = self.n
        if exact_global:
            return TeamObservation(
                step=self.step_index,
                time=self.time,
                odometry=self.poses.copy(),
                anchor=np.broadcast_to(anchor, (n, 2)).copy(),
                anchor_sigma=np.zeros(n),
                heading=self.poses[:, 2].copy(),
                heading_sigma=0.0,
                density=density,
                own_from_world=np.zeros((n, 3)),
            )
        noise, heading_base, initial = self.sensor_draws()
        odom, own_from_world = np.empty((n, 3)), np.empty((n, 3))
        anchor_own, heading = np.empty((n, 2)), np.empty(n)
        s = self.sensing
        sense_into(
            self.poses, s.to_odom, s.drift, anchor, s.sigmas, noise, heading_base, initial,
            odom, own_from_world, anchor_own, heading,
        )  # fmt: skip
        return TeamObservation(
            self.step_index,
            self.time,
            odom,
            anchor_own,
            self.sensing.sigmas,
            heading,
            p.heading_sigma,
            density,
            own_from_world,
        )

    def sensor_draws(self) -> tuple[FloatArray, FloatArray, bool]:
        """This step's random draws for sensing: ``(anchor noise (N, 2), heading base (N,),
        initial)`` (see :func:`sense_into`); each call is one step's draws, in the streams'
        order."""
        p = self.params
        noise = self._anchor_noise()
        initial = p.heading_reference == "initial"
        if initial:
            # Initial heading (ψ_i(0) + error), carried forward by the odometry's heading.
            return noise, self._initial_heading, True
        if p.heading_sigma > 0:
            return noise, p.heading_sigma * self.rngs["heading"].standard_normal(self.n), False
        return noise, self._zeros, False  # an exact compass: nothing to draw

    def _anchor_noise(self) -> FloatArray:
        """This step's ``(N, 2)`` standard-normal anchor noise."""
        if self._noise_next == self._noise_block.shape[0]:
            steps = max(1, min(256, 65536 // max(self.n, 1)))
            self._noise_block = self.rngs["anchor"].standard_normal((steps, self.n, 2))
            self._noise_next = 0
        self._noise_next += 1
        return self._noise_block[self._noise_next - 1]

    def observe(self, exact_global: bool = False) -> list[Observation]:
        """Each robot's :class:`Observation` in its own frame (see :meth:`observe_team`)."""
        return self.observe_team(exact_global).split()

    # -- dynamics --------------------------------------------------------------------------
    def advance(self, commands: Sequence[Command] | FloatArray, dt: float) -> None:
        """Integrate every robot's body-frame command (``Command`` objects or an ``(N, 3)``
        array of ``(vx, vy, ω)``) for ``dt`` and advance time."""
        p = self.params
        if isinstance(commands, np.ndarray):
            u = commands
        else:
            u = np.array([[c.vx, c.vy, c.omega] for c in commands], dtype=np.float64)
        if u.shape != (self.n, 3):
            raise ValueError(f"World.advance: need {self.n} commands; got shape {u.shape}")
        self.moved(
            integrate_all(self.poses, u, dt, p.dynamics, p.max_speed, p.max_turn_rate, wrap=True),
            dt,
        )

    def moved(self, poses: FloatArray, dt: float) -> None:
        """Commit the poses integrated over ``dt`` (by :meth:`advance`, or by the engine's
        one-call step with the same kernel), then drift the odometry and advance time."""
        p = self.params
        self.poses = poses
        if p.odometry_drift > 0:
            walk = self.rngs["drift"].standard_normal((self.n, 2))
            self.sensing.drift[:] += p.odometry_drift * math.sqrt(dt) * walk
        self.time += dt
        self.step_index += 1

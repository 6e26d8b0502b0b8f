"""A robot driver stand-in: one simulated robot per process, speaking a robot's ROS 2 topics.

The truth of one robot lives here and nowhere else on the network (DESIGN invariant 2): a
one-robot :class:`~anchorcov.sim.world.World` (the simulator's own sensors and dynamics), its
true pose drawn from the trial's seed like ``run``'s robot ``id``. Every ``1 / rate`` seconds
of wall clock it integrates the latest ``geometry_msgs/Twist`` from ``cmd_vel`` over the time
that passed (zero once the last command is older than ``cmd_timeout``, as a base controller's
own watchdog does) with the scenario's dynamics (``robots.dynamics``: ``unicycle`` takes
``linear.x`` and ``angular.z``, ``single_integrator`` a holonomic base's ``linear.x``, ``.y``),
and publishes what a robot's drivers would:

* ``nav_msgs/Odometry`` on ``odom``: the odometry pose in ``odom_frame`` (the robot's start,
  plus the scenario's drift), ``child_frame_id`` = ``base_frame``, the body twist it moved with;
* ``geometry_msgs/PoseWithCovarianceStamped`` on ``anchor_detection``: the anchor seen from
  the body (``base_frame``) with the scenario's σ_AP noise, covariance σ² on x and y;
* ``sensor_msgs/Imu`` on ``imu``: the heading in the common reference (the scenario's compass,
  or its initial heading carried by odometry) as the orientation's yaw, yaw variance σ².

Its report (one JSON line on stdout when it stops) carries its true final pose and its true
track (wall-clock time and position at every step), which only ``anchorcov fleet`` reads, to
measure the coverage cost, the regret and the closest approach from truth.
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import rosmsg
from .node import (
    ANCHOR_TYPE,
    HEADING_TYPE,
    ODOMETRY_TYPE,
    TWIST_TYPE,
    RobotTopics,
    default_namespace,
)
from .rosgraph import RosGraphNode
from .session import close_session, open_node_session

__all__ = ["NODE_NAME", "SimRobot", "SimRobotOptions"]

#: The ROS 2 node's name, in the robot's namespace.
NODE_NAME = "anchorcov_sim_robot"


@dataclass(kw_only=True)
class SimRobotOptions(RobotTopics):
    """How one simulated robot runs (``anchorcov sim-robot``): the node's :class:`RobotTopics`
    and this."""

    #: Seconds after which the last command no longer drives the robot.
    cmd_timeout: float = 0.5


class SimRobot:
    """One simulated robot (module docstring); ``run()`` steps until ``stop()``."""

    def __init__(self, opts: SimRobotOptions, log: Callable[[str], None] = lambda _: None):
        from ..experiments.runner import _world_params, trial_start
        from ..sim.world import World

        s = opts.scenario
        self.opts = opts
        self.id = opts.robot_id
        self.period = s.dt if opts.rate is None else 1.0 / opts.rate
        start = trial_start(s, opts.seed)
        params = _world_params(s, start)
        i = slice(opts.robot_id, opts.robot_id + 1)
        one = dataclasses.replace(
            params, initial_poses=params.initial_poses[i], anchor_sigmas=params.anchor_sigmas[i]
        )
        self.world = World(one, np.random.SeedSequence([opts.seed, opts.robot_id, 0x51A]))
        self._lock = threading.Lock()
        self._cmd = np.zeros(3)
        self._cmd_at = -math.inf
        self._stop = threading.Event()
        self.steps = 0
        #: ``[t, x, y]`` of every step: wall-clock seconds, the true position (truth: for the
        #: fleet's history of the cost and of the closest approach).
        self.track: list[list[float]] = []
        self.commands = 0
        self.rejected = 0
        namespace = opts.namespace or default_namespace(opts.team, opts.robot_id)
        self.session = open_node_session(
            opts,
            log,
            f"sim-robot {self.id}",
            "--listen tcp/127.0.0.1:PORT or --mode client",
            timestamping=opts.qos.transient_local,  # its advanced publishers order by stamps
        )
        self.ros = RosGraphNode(
            self.session,
            NODE_NAME,
            namespace,
            opts.domain_id,
            (0x8000_0000 | self.id).to_bytes(4, "big"),
            opts.qos,
        )
        self.ros.subscription(opts.cmd_topic, TWIST_TYPE, self._on_cmd)
        self.odom = self.ros.publisher(opts.odom_topic, ODOMETRY_TYPE)
        self.anchor = self.ros.publisher(opts.anchor_topic, ANCHOR_TYPE)
        self.imu = self.ros.publisher(opts.imu_topic, HEADING_TYPE)

    def _on_cmd(self, sample: Any) -> None:
        try:
            msg = rosmsg.decode(sample.payload.to_bytes(), TWIST_TYPE)
        except ValueError:
            with self._lock:
                self.rejected += 1
            return
        u = np.array([msg.linear.x, msg.linear.y, msg.angular.z], dtype=np.float64)
        with self._lock:
            if not np.isfinite(u).all():
                self.rejected += 1
                return
            self._cmd, self._cmd_at = u, time.monotonic()
            self.commands += 1

    def stop(self) -> None:
        self._stop.set()

    def run(self) -> None:
        """Publish, then integrate the latest command for the wall time that passed, every
        period, until :meth:`stop`."""
        last = time.monotonic()
        next_tick = last
        while not self._stop.is_set():
            now = time.monotonic()
            if now < next_tick:
                self._stop.wait(next_tick - now)
                continue
            with self._lock:
                fresh = now - self._cmd_at <= self.opts.cmd_timeout
                u = self._cmd.copy() if fresh else np.zeros(3)
            dt = now - last
            if dt > 0:
                self.world.advance(u[None, :], dt)
            last = now
            x, y = (float(v) for v in self.world.poses[0, :2])
            self.track.append([time.time(), x, y])
            self._publish(u)
            self.steps += 1
            next_tick += self.period
            if next_tick < now:
                next_tick = now + self.period

    def _publish(self, u: Any) -> None:
        o = self.opts
        obs = self.world.observe_team()
        x, y, th = (float(v) for v in obs.odometry[0])
        stamp_ns = time.time_ns()
        v3 = "geometry_msgs/msg/Vector3"
        odom = rosmsg.message(
            ODOMETRY_TYPE,
            header=rosmsg.header(stamp_ns, o.odom_frame),
            child_frame_id=o.base_frame,
            pose=rosmsg.message("geometry_msgs/msg/PoseWithCovariance", pose=rosmsg.pose(x, y, th)),
            twist=rosmsg.message(
                "geometry_msgs/msg/TwistWithCovariance",
                twist=rosmsg.message(
                    "geometry_msgs/msg/Twist",
                    linear=rosmsg.message(v3, x=float(u[0]), y=float(u[1])),
                    angular=rosmsg.message(v3, z=float(u[2])),
                ),
            ),
        )
        self.odom.publish(odom)
        # The detection as a body-mounted sensor reports it: the world's noisy estimate in the
        # odometry frame taken back into the body with the odometry pose (a rotation keeps the
        # isotropic noise's law).
        ax, ay = (float(v) for v in obs.anchor[0])
        c, s = math.cos(th), math.sin(th)
        bx, by = c * (ax - x) + s * (ay - y), -s * (ax - x) + c * (ay - y)
        sigma2 = float(obs.anchor_sigma[0]) ** 2
        cov = np.zeros(36)
        cov[0] = cov[7] = sigma2
        anchor = rosmsg.message(
            ANCHOR_TYPE,
            header=rosmsg.header(stamp_ns, o.base_frame),
            pose=rosmsg.message(
                "geometry_msgs/msg/PoseWithCovariance",
                pose=rosmsg.pose(bx, by, 0.0),
                covariance=cov,
            ),
        )
        self.anchor.publish(anchor)
        ocov = np.zeros(9)
        ocov[8] = float(obs.heading_sigma) ** 2
        imu = rosmsg.message(
            HEADING_TYPE,
            header=rosmsg.header(stamp_ns, o.base_frame),
            orientation=rosmsg.planar_quaternion(float(obs.heading[0])),
            orientation_covariance=ocov,
            angular_velocity=rosmsg.message(v3, z=float(u[2])),
        )
        self.imu.publish(imu)

    def summary(self) -> str:
        """The report: steps, commands taken, the true final pose and the true track (truth:
        for the fleet)."""
        x, y, psi = (float(v) for v in self.world.poses[0])
        return json.dumps(
            {
                "sim_robot": self.id,
                "steps": self.steps,
                "commands": self.commands,
                "rejected": self.rejected,
                "true_pose": [x, y, psi],
                "sim_time": self.world.time,
                "track": self.track,
            }
        )

    def close(self, timeout: float = 1.0) -> bool:
        return close_session(
            self.session, self.ros.tokens[0], [*self.ros.tokens[1:], *self.ros.handles], timeout
        )

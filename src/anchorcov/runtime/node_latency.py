"""The ``node`` bench case: how long a robot node takes from odometry in to ``cmd_vel`` out.

N :class:`~.node.CoverageNode` processes (``anchorcov node``, scenario ``small`` with
``robots.count = N``, AOC) gossip over a Zenoh router in this process on 127.0.0.1. This process
is every robot's drivers: at the nodes' rate it publishes each robot's heading and anchor
detection and then its odometry, robots standing still at the trial's start poses (the
odometry frame is the start pose, so the odometry pose is the identity and the detection is the
anchor seen from the start), the robots' publications spread evenly over the period, as N
robots' drivers would be, out of phase. A node ticks on fresh odometry
(:meth:`~.node.CoverageNode.run`), so each odometry message is answered by one command; the
latency of one answer is the time from just before the odometry is published (its CDR encoding
included, about 0.1 ms) to the arrival of the next ``cmd_vel`` of that robot here, both on this
process's ``time.perf_counter``: the node's whole tick (decoding, the watchdog, observe, gossip,
one consensus round, the cell and the command, encoding) and two hops through the router.
Samples start once every node says ``covering`` and a warm-up has passed.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from typing import IO, Any

import numpy as np

__all__ = ["LatencyProbe", "measure_latency"]

#: Seconds the nodes may take to start and have all their inputs.
STARTUP_TIMEOUT_S = 120.0
#: Seconds of ticks after every node covers, before samples are kept.
WARMUP_S = 2.0


class LatencyProbe:
    """Pairs each robot's odometry publications with its next command: :meth:`sent` when an
    odometry message goes out, :meth:`answered` when a ``cmd_vel`` comes in; a command with no
    odometry waiting (a tick of the node's own timer) is not a sample, and an odometry message
    not yet answered when the next one goes out is counted as ``unanswered``."""

    def __init__(self, robots: int) -> None:
        self._pending: list[float | None] = [None] * robots
        self._lock = threading.Lock()
        self.keep = False
        self.samples: list[float] = []
        self.unanswered = 0

    def sent(self, robot: int, t: float) -> None:
        with self._lock:
            if self._pending[robot] is not None and self.keep:
                self.unanswered += 1
            self._pending[robot] = t

    def answered(self, robot: int, t: float) -> None:
        with self._lock:
            sent, self._pending[robot] = self._pending[robot], None
            if sent is not None and self.keep:
                self.samples.append(t - sent)


def _node_process(args: list[str], stderr: IO[bytes]) -> subprocess.Popen[bytes]:
    # stderr to a file: a pipe nobody reads until the end could fill up and stall the node.
    return subprocess.Popen(
        [sys.executable, "-m", "anchorcov", *args],
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
        stdout=subprocess.DEVNULL,
        stderr=stderr,
        start_new_session=True,
    )


def _last_line(f: IO[bytes]) -> str:
    f.seek(0)
    lines = f.read().decode("utf-8", "replace").strip().splitlines()
    return lines[-1] if lines else ""


def measure_latency(
    robots: int, seconds: float, log: Callable[[str], None] = lambda _: None
) -> tuple[list[float], dict[str, Any]]:
    """The latencies (s) of ``seconds`` of ticks of ``robots`` nodes (module docstring), and
    what else the run says: ``rate_hz``, ``unanswered``. RuntimeError if a node fails or the
    team does not start within :data:`STARTUP_TIMEOUT_S`."""
    from ..experiments import load_scenario
    from ..experiments.runner import trial_start
    from . import rosmsg
    from .launch import free_port
    from .node import (
        ANCHOR_TYPE,
        DIAGNOSTICS_TYPE,
        HEADING_TYPE,
        ODOMETRY_TYPE,
        TWIST_TYPE,
        default_namespace,
    )
    from .rosgraph import RosGraphNode
    from .session import close_session, open_session, session_config

    overrides = [f"robots.count={robots}"]
    s = load_scenario("small", overrides)
    period = s.dt
    start = trial_start(s, s.seed)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session(session_config("router", [endpoint], None, None))
    probe = LatencyProbe(robots)
    covering: set[int] = set()
    drivers: list[RosGraphNode] = []
    procs: list[subprocess.Popen[bytes]] = []
    logs = [tempfile.TemporaryFile() for _ in range(robots)]
    try:
        ax, ay = (float(v) for v in s.anchor.position)
        sigmas = s.sensors.anchor_sigmas(robots)
        inputs = []
        for i in range(robots):
            ns = default_namespace("team", i)
            gid = (0xB000_0000 | i).to_bytes(4, "big")
            ros = RosGraphNode(router, "anchorcov_bench_driver", ns, 0, gid)
            drivers.append(ros)
            x, y, psi = (float(v) for v in start.poses[i])
            c, sn = math.cos(psi), math.sin(psi)
            # The anchor in the robot's odometry frame (its start pose): R(−ψ)(p_AP − p).
            bx, by = c * (ax - x) + sn * (ay - y), -sn * (ax - x) + c * (ay - y)
            inputs.append(
                (
                    ros.publisher("imu", HEADING_TYPE),
                    ros.publisher("anchor_detection", ANCHOR_TYPE),
                    ros.publisher("odom", ODOMETRY_TYPE),
                    psi,
                    (bx, by),
                    float(sigmas[i]) ** 2,
                )
            )

            def on_cmd(_: Any, robot: int = i) -> None:
                probe.answered(robot, time.perf_counter())

            ros.subscription("cmd_vel", TWIST_TYPE, on_cmd)

            def on_diagnostics(sample: Any, robot: int = i) -> None:
                msg = rosmsg.decode(sample.payload.to_bytes(), DIAGNOSTICS_TYPE)
                if any(st.message == "covering" for st in msg.status):
                    covering.add(robot)

            ros.subscription("coverage/diagnostics", DIAGNOSTICS_TYPE, on_diagnostics)
        common = ["--scenario", "small", "--set", overrides[0], "--mode", "client"]
        common += ["--connect", endpoint]
        procs = [_node_process(["node", *common, "--id", str(i)], logs[i]) for i in range(robots)]

        def publish(i: int) -> None:
            imu, anchor, odom, psi, (bx, by), var = inputs[i]
            now = time.time_ns()
            ocov = np.zeros(9)
            imu.publish(
                rosmsg.message(
                    HEADING_TYPE,
                    header=rosmsg.header(now, "base_link"),
                    orientation=rosmsg.planar_quaternion(psi),
                    orientation_covariance=ocov,
                )
            )
            cov = np.zeros(36)
            cov[0] = cov[7] = var
            anchor.publish(
                rosmsg.message(
                    ANCHOR_TYPE,
                    header=rosmsg.header(now, "odom"),
                    pose=rosmsg.message(
                        "geometry_msgs/msg/PoseWithCovariance",
                        pose=rosmsg.pose(bx, by, 0.0),
                        covariance=cov,
                    ),
                )
            )
            msg = rosmsg.message(
                ODOMETRY_TYPE,
                header=rosmsg.header(now, "odom"),
                child_frame_id="base_link",
                pose=rosmsg.message(
                    "geometry_msgs/msg/PoseWithCovariance", pose=rosmsg.pose(0.0, 0.0, 0.0)
                ),
            )
            probe.sent(i, time.perf_counter())
            odom.publish(msg)

        t0 = time.perf_counter()
        began: float | None = None
        kept_from = math.inf
        tick = 0
        while True:
            for i, p in enumerate(procs):
                if p.poll() is not None:
                    raise RuntimeError(
                        f"bench node: node {i} exited (status {p.returncode}): "
                        f"{_last_line(logs[i])}"
                    )
            for i in range(robots):
                # Robot i's drivers publish at i/N of the period, every period.
                due = t0 + (tick + i / robots) * period
                wait = due - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                publish(i)
            tick += 1
            now = time.perf_counter()
            if began is None:
                if len(covering) == robots:
                    began = now
                    log(f"bench node: {robots} nodes covering")
                elif now - t0 > STARTUP_TIMEOUT_S:
                    raise RuntimeError(
                        f"bench node: {len(covering)} of {robots} nodes covering after "
                        f"{STARTUP_TIMEOUT_S:g} s"
                    )
            elif not probe.keep and now - began >= WARMUP_S:
                probe.keep = True
                kept_from = now
            elif probe.keep and now - kept_from >= seconds:
                break
        time.sleep(period)  # the last answers
        probe.keep = False
        return list(probe.samples), {"rate_hz": 1.0 / period, "unanswered": probe.unanswered}
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        handles = [h for d in drivers for h in (*d.tokens, *d.handles)]
        if handles:
            close_session(router, handles[0], handles[1:], 2.0)
        else:
            router.close()
        for f in logs:
            f.close()

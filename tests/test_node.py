"""The wall-clock robot node (``anchorcov node``), its driver stand-in (``sim-robot``) and
``anchorcov fleet``: no world process, ROS 2 topics in rmw_zenoh's layout.

Pure parts first (the gossip's ages, saturation, names); then one node process fed by this
test acting as the robot's drivers, then by a ``sim-robot`` process that is killed; then one
fleet. Every process runs on 127.0.0.1 with explicit endpoints (multicast scouting off, free
ports) and is ended in a ``finally``; every wait is bounded.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np
import pytest

from anchorcov.agent.messages import AgentMessage
from anchorcov.agent.observation import Command
from anchorcov.runtime import ros, rosmsg
from anchorcov.runtime.launch import free_port
from anchorcov.runtime.neighbours import CLOCK_MODULUS, NeighbourTable, serial_newer, to_wire
from anchorcov.runtime.node import (
    ANCHOR_TYPE,
    HEADING_TYPE,
    NODE_NAME,
    ODOMETRY_TYPE,
    default_namespace,
    saturate,
)
from anchorcov.runtime.rosgraph import resolve_topic

LIMIT_S = 60.0


def _message(robot: int, step: int, relay: tuple = ()) -> AgentMessage:
    return AgentMessage(
        robot_id=robot,
        step=step,
        round=0,
        anchor_offset=(0.5, -0.25),
        radius=1.0,
        angle=0.0,
        weight=1.0,
        relay=relay,
    )


# -- pure ---------------------------------------------------------------------------------------


def test_relayed_ages_survive_the_wire_in_the_receivers_ticks() -> None:
    """Sender at its tick 100 relays robot 7 measured at its tick 96 (4 ticks = 0.4 s old at
    10 Hz). On the wire that is the clock 400 ms before the message's; the receiver, at its
    tick 60 and 0.2 s (2 ticks) after it arrived, holds robot 7 at 60 − 2 − 4 = 54 and the
    sender itself at 60 (heard within the window counts as current)."""
    wired = to_wire(_message(3, 100, ((7, 96, 0.1, 0.2),)), now_ms=5_000_000, tick_period_s=0.1)
    assert wired.step == 5_000_000 and wired.relay == ((7, 5_000_000 - 400, 0.1, 0.2),)
    table = NeighbourTable(window=1.0)
    assert table.accept(wired, received=10.0) == "new"
    (current,) = table.current(now=10.2, tick=60, tick_period_s=0.1)
    assert current.step == 60 and current.robot_id == 3
    assert current.relay == ((7, 54, 0.1, 0.2),)
    # An entry older than the receiver's first tick is left out (it has aged out anyway).
    (old,) = table.current(now=10.2, tick=5, tick_period_s=0.1)
    assert old.relay == ()


def test_copies_and_late_messages_are_dropped_and_counted() -> None:
    table = NeighbourTable(window=1.0)
    assert table.accept(_message(1, 1000), 0.0) == "new"
    assert table.accept(_message(1, 1000), 0.01) == "duplicate"
    assert table.accept(_message(1, 900), 0.02) == "late"
    assert table.accept(_message(1, 1100), 0.03) == "new"
    # A clock set back by more than the window (a restart after a clock change) is taken.
    assert table.accept(_message(1, (1100 - 5000) % CLOCK_MODULUS), 0.04) == "new"
    assert (table.duplicates, table.late) == (1, 1)
    assert table.neighbours(0.5) == [1]
    assert table.neighbours(1.5) == [] and table.silent(1.5) == [1]


def test_wire_times_compare_across_the_wrap() -> None:
    assert serial_newer(5, CLOCK_MODULUS - 5) and not serial_newer(CLOCK_MODULUS - 5, 5)
    assert not serial_newer(7, 7)


@pytest.mark.parametrize(
    ("dynamics", "command", "expected"),
    [
        ("unicycle", Command(0.5, 0.3, -9.0), Command(0.2, 0.0, -math.pi)),
        ("unicycle", Command(-0.1, 0.0, 1.0), Command(-0.1, 0.0, 1.0)),
        ("single_integrator", Command(0.3, 0.4, 2.0), Command(0.12, 0.16, 0.0)),
    ],
)
def test_commands_are_saturated_to_the_robots_limits(
    dynamics: str, command: Command, expected: Command
) -> None:
    got = saturate(command, dynamics, 0.2, math.pi)
    assert got.vx == pytest.approx(expected.vx) and got.vy == pytest.approx(expected.vy)
    assert got.omega == pytest.approx(expected.omega)


def test_topic_names_resolve_in_the_robots_namespace() -> None:
    assert resolve_topic("odom", "/r0") == "/r0/odom"
    assert resolve_topic("/odom", "/r0") == "/odom"
    assert resolve_topic("coverage/markers", "/a/b/") == "/a/b/coverage/markers"
    for bad in ("", "odom/", "a//b", "1odom", "od-om"):
        with pytest.raises(ValueError, match="topic"):
            resolve_topic(bad, "/r0")


def test_subscription_token_is_the_publisher_layout_with_ms() -> None:
    """rmw_zenoh writes both from one ``Entity`` (liveliness_utils.cpp): only the kind differs."""
    args = ("1a2b", 0, 3, "node", "/r/odom", "/r")
    pub = ros.ros_publisher_liveliness_key(*args)
    sub = ros.ros_subscription_liveliness_key(*args)
    assert sub.split("/")[5] == "MS" and pub.split("/")[5] == "MP"
    assert sub.replace("/MS/", "/MP/") == pub


# -- one node process ---------------------------------------------------------------------------


def _spawn(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "anchorcov", *args],
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _end(p: subprocess.Popen[str]) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGTERM)
        try:
            p.wait(timeout=3)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


class _Driver:
    """This test as a robot's drivers and as ROS 2 tooling: publishes odometry, heading and
    anchor detection (rosbags), records every sample on the node's namespace and every
    ``@ros2_lv`` token."""

    def __init__(self, endpoint: str, namespace: str) -> None:
        import zenoh

        from anchorcov.runtime.session import open_session, session_config

        self.z = open_session(session_config("client", None, [endpoint], None))
        self.ns = namespace
        self.samples: list[tuple[str, bytes, bytes, float]] = []
        self.tokens: set[str] = set()
        self.lock = threading.Lock()

        def on_sample(s: Any) -> None:
            att = s.attachment.to_bytes() if s.attachment is not None else b""
            with self.lock:
                self.samples.append((str(s.key_expr), s.payload.to_bytes(), att, time.time()))

        def on_token(s: Any) -> None:
            if s.kind == zenoh.SampleKind.PUT:
                with self.lock:
                    self.tokens.add(str(s.key_expr))

        self.handles = [
            self.z.declare_subscriber(f"0/{namespace[1:]}/**", on_sample),
            self.z.liveliness().declare_subscriber("@ros2_lv/**", on_token, history=True),
        ]
        self.pubs = {
            t: self.z.declare_publisher(
                ros.ros_topic_key(
                    resolve_topic(topic, namespace),
                    type_name=rosmsg.ros_type(t).dds_name,
                    type_hash=rosmsg.ros_type(t).hash,
                )
            )
            for t, topic in (
                (ODOMETRY_TYPE, "odom"),
                (HEADING_TYPE, "imu"),
                (ANCHOR_TYPE, "anchor_detection"),
            )
        }
        self.seq = 0

    def publish(self, which: tuple[str, ...], x: float = 0.3, y: float = -0.2) -> None:
        now = time.time_ns()
        msgs = {
            ODOMETRY_TYPE: rosmsg.message(
                ODOMETRY_TYPE,
                header=rosmsg.header(now, "odom"),
                child_frame_id="base_link",
                pose=rosmsg.message(
                    "geometry_msgs/msg/PoseWithCovariance", pose=rosmsg.pose(x, y, 0.4)
                ),
            ),
            HEADING_TYPE: rosmsg.message(
                HEADING_TYPE,
                header=rosmsg.header(now, "base_link"),
                orientation=rosmsg.planar_quaternion(1.0),
            ),
            ANCHOR_TYPE: rosmsg.message(
                ANCHOR_TYPE,
                header=rosmsg.header(now, "odom"),
                pose=rosmsg.message(
                    "geometry_msgs/msg/PoseWithCovariance",
                    pose=rosmsg.pose(1.0, 0.5, 0.0),
                    covariance=np.eye(6).ravel() * 0.01,
                ),
            ),
        }
        self.seq += 1
        for t in which:
            self.pubs[t].put(
                rosmsg.encode(msgs[t], t),
                attachment=ros.rmw_attachment(self.seq, now, bytes(16)),
            )

    def of(self, topic: str, ros_type: str) -> list[tuple[bytes, bytes, float]]:
        t = rosmsg.ros_type(ros_type)
        key = ros.ros_topic_key(
            resolve_topic(topic, self.ns), type_name=t.dds_name, type_hash=t.hash
        )
        with self.lock:
            return [(d, a, w) for k, d, a, w in self.samples if k == key]

    def close(self) -> None:
        for h in self.handles:
            h.undeclare()
        self.z.close()


def _twists(driver: _Driver) -> list[tuple[float, float, float, int]]:
    out = []
    for data, att, _ in driver.of("cmd_vel", "geometry_msgs/msg/Twist"):
        m = rosmsg.decode(data, "geometry_msgs/msg/Twist")
        _, source_ns, _ = ros.decode_rmw_attachment(att)
        out.append((m.linear.x, m.linear.y, m.angular.z, source_ns))
    return out


def _wait(cond: Any, limit: float, what: str) -> None:
    deadline = time.monotonic() + limit
    while not cond():
        assert time.monotonic() < deadline, f"not within {limit:g} s: {what}"
        time.sleep(0.05)


def test_node_on_ros_topics_watchdog_and_wire_layout() -> None:
    """One node (hosting the router) with this test as its drivers, then a sim-robot.

    - fed odometry, heading and anchor, it commands motion within the unicycle's limits;
    - every sample it and the sim-robot publish decodes with rosbags against the standard
      definitions of its key's type, the key's type hash is rosbags' own, and each carries
      rmw_zenoh's attachment with sequence numbers rising from 1;
    - its tokens are rmw_zenoh's: a node ``NN``, publishers ``MP``, subscriptions ``MS``;
    - stale odometry (heading and anchor still coming) stops the robot: zero velocity within
      1 s of the last odometry, and the diagnostics say why;
    - a SIGKILLed driver makes it publish zero velocity within 1 s of the driver's last
      odometry stamp.
    """
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    ns = default_namespace("team", 0)
    common = ["--scenario", "small", "--set", "robots.dynamics=unicycle", "--id", "0"]
    node = _spawn("node", *common, "--mode", "router", "--listen", endpoint, "--stale", "0.5")
    driver: _Driver | None = None
    sim: subprocess.Popen[str] | None = None
    try:
        driver = _Driver(endpoint, ns)
        d = driver

        # Fed by this test: motion, within limits.
        def moving() -> bool:
            d.publish((ODOMETRY_TYPE, HEADING_TYPE, ANCHOR_TYPE))
            return any(abs(v) > 1e-6 or abs(w) > 1e-6 for v, _, w, _ in _twists(d))

        _wait(moving, 30.0, "the node commands motion")
        for v, vy, w, _ in _twists(d):
            assert abs(v) <= 0.2 + 1e-12 and vy == 0.0 and abs(w) <= math.pi + 1e-12

        # Stale odometry: heading and anchor keep coming, odometry stops.
        last_odom = time.time_ns()
        d.publish((ODOMETRY_TYPE, HEADING_TYPE, ANCHOR_TYPE))
        seen = len(_twists(d))

        def stopped() -> bool:
            d.publish((HEADING_TYPE, ANCHOR_TYPE))
            time.sleep(0.05)
            return any(v == w == 0.0 for v, _, w, _ in _twists(d)[seen:])

        _wait(stopped, 5.0, "zero velocity on stale odometry")
        first_zero = next(t for v, _, w, t in _twists(d)[seen:] if v == w == 0.0)
        assert 0 < first_zero - last_odom <= 1_000_000_000
        time.sleep(0.6)  # a diagnostics period
        states = [
            s.message
            for data, _, _ in d.of("coverage/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
            for s in rosmsg.decode(data, "diagnostic_msgs/msg/DiagnosticArray").status
        ]
        assert "covering" in states and "stale odometry: zero velocity" in states

        # A sim-robot takes over as the driver; the node moves it; then it is killed.
        sim = _spawn("sim-robot", *common, "--mode", "client", "--connect", endpoint)
        seen = len(_twists(d))
        _wait(
            lambda: any(abs(v) > 1e-6 for v, _, _, _ in _twists(d)[seen:]),
            30.0,
            "the node drives the sim-robot",
        )
        os.killpg(sim.pid, signal.SIGKILL)
        sim.wait(timeout=5)
        killed_at = len(_twists(d))
        time.sleep(1.5)
        odoms = [rosmsg.decode(data, ODOMETRY_TYPE) for data, _, _ in d.of("odom", ODOMETRY_TYPE)]
        last_stamp = max(rosmsg.stamp_ns(m.header.stamp) for m in odoms)
        after = [(v, w, t) for v, _, w, t in _twists(d)[killed_at - 2 :] if t > last_stamp]
        first_zero = next(t for v, w, t in after if v == w == 0.0)
        assert first_zero - last_stamp <= 1_000_000_000
        # Zero from then on (nothing else drives it).
        assert all(v == w == 0.0 for v, w, t in after if t >= first_zero)

        # Every sample decodes against its key's standard type; attachments rise from 1.
        store = rosmsg.typestore()
        by_hash = {}
        with d.lock:
            samples = list(d.samples)
        keys = {k for k, *_ in samples}
        names = {
            "geometry_msgs/msg/Twist", "visualization_msgs/msg/MarkerArray",
            "geometry_msgs/msg/PolygonStamped", "diagnostic_msgs/msg/DiagnosticArray",
            ODOMETRY_TYPE, HEADING_TYPE, ANCHOR_TYPE,
        }  # fmt: skip
        for name in names:
            t = rosmsg.ros_type(name)
            assert t.hash == store.hash_rihs01(name)
            by_hash[(t.dds_name, t.hash)] = name
        decoded = {}
        for key in keys:
            parts = key.split("/")
            name = by_hash[(parts[-2], parts[-1])]
            topic = "/" + "/".join(parts[1:-2])
            assert parts[0] == "0" and topic.startswith(ns + "/"), key
            seqs: dict[bytes, list[int]] = {}
            for k, data, att, _ in samples:
                if k == key:
                    store.deserialize_cdr(data, name)
                    seq, _, gid = ros.decode_rmw_attachment(att)
                    seqs.setdefault(gid, []).append(seq)
            decoded[topic[len(ns) + 1 :]] = name
            for gid, got in seqs.items():
                if gid != bytes(16):  # (this test's own publishers send gid 0)
                    assert got == sorted(got) and got[0] >= 1, key
        assert decoded == {
            "cmd_vel": "geometry_msgs/msg/Twist",
            "coverage/markers": "visualization_msgs/msg/MarkerArray",
            "coverage/boundary": "geometry_msgs/msg/PolygonStamped",
            "coverage/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
            "odom": ODOMETRY_TYPE,
            "imu": HEADING_TYPE,
            "anchor_detection": ANCHOR_TYPE,
        }
        markers = rosmsg.decode(
            d.of("coverage/markers", "visualization_msgs/msg/MarkerArray")[-1][0],
            "visualization_msgs/msg/MarkerArray",
        )
        assert [m.type for m in markers.markers] == [4, 4, 2]
        assert all(m.header.frame_id == "odom" for m in markers.markers)

        # The ROS graph: the node's tokens as rmw_zenoh's Entity::make splits them.
        with d.lock:
            tokens = [k.split("/") for k in d.tokens]
        mangled = ns.replace("/", "%")
        mine = [p for p in tokens if p[8] == NODE_NAME]
        assert all(p[0] == "@ros2_lv" and p[1] == "0" and p[6] == "%" for p in mine)
        assert all(p[7] == mangled for p in mine)
        kinds = sorted(p[5] for p in mine)
        assert kinds == ["MP"] * 4 + ["MS"] * 3 + ["NN"]
        ids = sorted(int(p[4]) for p in mine)
        assert ids == list(range(8)) and all(p[3] == "0" for p in mine)
        qos = ros.rmw_qos_keyexpr()
        entities = {(p[5], p[9]): p for p in mine if p[5] != "NN"}
        for (_, topic), p in entities.items():
            assert len(p) == 13 and p[12] == qos
            name = decoded[topic.replace("%", "/")[len(ns) + 1 :]]
            t = rosmsg.ros_type(name)
            assert (p[10], p[11]) == (t.dds_name, t.hash)
        assert {t for k, t in entities if k == "MS"} == {
            f"{mangled}%odom",
            f"{mangled}%imu",
            f"{mangled}%anchor_detection",
        }
    finally:
        if sim is not None:
            _end(sim)
        if driver is not None:
            driver.close()
        _end(node)


# -- the fleet ----------------------------------------------------------------------------------


def test_fleet_converges_as_run_does_with_loss() -> None:
    """``fleet small`` (4 sim-robots, 4 nodes, no world) with 10 % gossip loss: the nodes agree
    on ``run``'s boundary (the proposals' weighted mean, eq. (7)) and the drivers' true final
    positions cost within 5 % of ``run small --method aoc`` on the same dynamics (unicycle) and
    noise. σ_AP is lowered to 0.02 m in both so that the cost of one final state is a stable
    quantity (with 0.1 m it moves by ±6 % from step to step of one run)."""
    from anchorcov.experiments import load_scenario, simulate
    from anchorcov.runtime.fleet import FleetOptions, fleet

    overrides = ["robots.dynamics=unicycle", "steps=150", "sensors.anchor_sigma=0.02"]
    ref = simulate(load_scenario("small", overrides), "aoc", 0).summary()
    got = fleet(FleetOptions(scenario="small", overrides=overrides, seed=0, drop=0.1))
    assert got["team_path"] == "fleet" and len(got["drivers"]) == 4
    assert got["agreed_radius"] == pytest.approx(ref["agreed_radius"], rel=1e-9)
    assert got["consensus_error"] == pytest.approx(0.0, abs=1e-9)
    assert got["optimal_cost"] == pytest.approx(ref["optimal_cost"], rel=1e-6)
    assert got["final_cost"] == pytest.approx(ref["final_cost"], rel=0.05)
    assert sum(n["dropped_at_sender"] for n in got["nodes"]) > 0
    for key in ("final_cost", "optimal_cost", "final_regret", "agreed_radius", "seed"):
        assert key in ref and key in got


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        # Refused before a session opens: the process ends after its one line (it hung with
        # the session's threads alive when the name was refused after the session opened).
        (["node", "--scenario", "small", "--id", "0", "--odom-topic", "1bad"], "1bad"),
        # A held detection would count as new at every tick (no predict-only step yet).
        (["node", "--scenario", "small", "--id", "0", "--method", "aoc-kf"],
         "estimator.kind 'kalman' (method 'aoc-kf') is not supported yet"),
        (["fleet", "small", "--method", "aoc-kf"], "--method aoc or aoc-nc only"),
        # Its cost is measured around the anchor's start.
        (["fleet", "dynamic-anchor"], "fleet: the anchor must be static"),
    ],
    ids=["bad-topic", "node-estimator", "fleet-estimator", "fleet-moving-anchor"],
)  # fmt: skip
def test_refusals_end_the_process_in_one_line(args: list[str], needle: str) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "anchorcov", *args, "--listen", f"tcp/127.0.0.1:{free_port()}"]
        if args[0] == "node"
        else [sys.executable, "-m", "anchorcov", *args],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert done.returncode == 2, (done.returncode, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], lines

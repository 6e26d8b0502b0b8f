"""The wall-clock robot node (``anchorcov node``), its driver stand-in (``sim-robot``) and
``anchorcov fleet``: no world process, ROS 2 topics in rmw_zenoh's layout.

Pure parts first (the gossip's ages, replays, saturation, names, the bench's pairing); then
one node in this process, stepped by hand, fed forged gossip; then one node process fed by this
test acting as the robot's drivers, then by a ``sim-robot`` process that is killed; then two
fleets (loss and a restart; a killed driver). Every process runs on 127.0.0.1 with explicit
endpoints (multicast scouting off, free ports) and is ended in a ``finally``; every wait is
bounded.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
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
from anchorcov.runtime.rosgraph import QosProfile, RosGraphNode, resolve_topic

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
    tick 60 and 0.2 s (2 ticks) after it arrived, holds robot 7 at 60 − 2 − 4 = 54, and the
    sender's message as one of tick 60 (its consensus round) whose own position is 2 ticks
    old."""
    wired = to_wire(_message(3, 100, ((7, 96, 0.1, 0.2),)), now_ms=5_000_000, tick_period_s=0.1)
    assert wired.step == 5_000_000 and wired.relay == ((7, 5_000_000 - 400, 0.1, 0.2),)
    table = NeighbourTable(window=1.0)
    assert table.accept(wired, received=10.0) == "new"
    (current,) = table.current(now=10.2, tick=60, tick_period_s=0.1)
    assert current.step == 60 and current.robot_id == 3
    assert current.relay == ((7, 54, 0.1, 0.2),)
    assert table.ages(now=10.2, tick=60, tick_period_s=0.1) == {3: 2}
    # An entry older than the receiver's first tick is left out (it has aged out anyway), and
    # no age goes past the receiver's tick 0.
    (old,) = table.current(now=10.2, tick=5, tick_period_s=0.1)
    assert old.relay == ()
    assert table.ages(now=10.9, tick=5, tick_period_s=0.1) == {3: 5}


def test_a_directly_heard_neighbour_is_kept_as_old_as_its_message() -> None:
    """``receive(…, ages)``: a neighbour's message of this step whose position is 4 steps old
    is kept at step − 4, which is what the agent relays (and what its safety rows' ages are
    computed from); without ages (the lock-stepped paths) it is current. A relayed copy of a
    forgotten robot no newer than what the agent held does not bring it back; a fresher one
    does."""
    from anchorcov.agent.agent import CoverageAgent
    from anchorcov.agent.observation import Observation
    from anchorcov.experiments import load_scenario
    from anchorcov.experiments.runner import agent_config
    from anchorcov.geometry import SE2, Uniform

    def observe(agent: CoverageAgent, step: int) -> CoverageAgent:
        agent.observe(
            Observation(
                step=step, time=0.1 * step, pose=SE2(0.0, 0.0, 0.0),
                anchor=np.array([1.0, 0.0]), anchor_sigma=0.1, heading=0.0, heading_sigma=0.0,
                density=Uniform(),
            )
        )  # fmt: skip
        return agent

    def new_agent() -> CoverageAgent:
        return observe(CoverageAgent(agent_config(load_scenario("small"), "aoc", 0, 0)), 60)

    heard = _message(3, 60, ((5, 50, -0.5, 0.5),))
    aged, fresh = new_agent(), new_agent()
    aged.receive([heard], {3: 4})
    fresh.receive([heard])
    assert {j: stamp for j, stamp, _, _ in aged.message(0).relay} == {3: 56, 5: 50}
    assert {j: stamp for j, stamp, _, _ in fresh.message(0).relay} == {3: 60, 5: 50}
    # Robot 5 is reported gone; at the next step robot 3, which has not noticed yet, relays
    # the same position again; at the one after, a fresher one.
    aged.forget(5)
    observe(aged, 61).receive([_message(3, 61, ((5, 50, -0.5, 0.5),))], {3: 0})
    assert aged.team_in_own_frame()[2] == [0, 3]
    observe(aged, 62).receive([_message(3, 62, ((5, 51, -0.5, 0.5),))], {3: 0})
    assert aged.team_in_own_frame()[2] == [0, 3, 5]


def test_with_a_key_a_replay_is_dropped_and_counted_even_after_silence() -> None:
    """``guard_replays``: the newest wire time of each sender is kept after it falls silent;
    an older message is ``late`` within the window and ``replayed`` beyond it, never taken."""
    table = NeighbourTable(window=1.0, guard_replays=True)
    assert table.accept(_message(1, 10_000), 0.0) == "new"
    assert table.accept(_message(1, 9_500), 0.1) == "late"
    assert table.accept(_message(1, 4_000), 0.2) == "replayed"
    assert table.silent(5.0) == [1] and table.neighbours(5.0) == []
    # Silent, forgotten as a neighbour: a recording of it is still no news.
    assert table.accept(_message(1, 10_000), 5.1) == "duplicate"
    assert table.accept(_message(1, 8_000), 5.2) == "replayed"
    assert table.neighbours(5.2) == []
    assert table.accept(_message(1, 10_100), 5.3) == "new" and table.neighbours(5.3) == [1]
    assert (table.duplicates, table.late, table.replayed) == (1, 1, 2)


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


def test_the_bench_pairs_each_odometry_with_the_next_command() -> None:
    from anchorcov.bench import TARGETS, node_record
    from anchorcov.runtime.node_latency import LatencyProbe

    probe = LatencyProbe(2)
    probe.answered(0, 0.5)  # before sampling: a timer tick's command, no odometry waiting
    probe.keep = True
    probe.sent(0, 1.0)
    probe.sent(1, 1.05)
    probe.answered(1, 1.053)
    probe.answered(0, 1.002)
    probe.answered(0, 1.09)  # a timer tick: nothing waiting
    probe.sent(0, 1.1)
    probe.sent(0, 1.2)  # the one at 1.1 was never answered
    probe.answered(0, 1.204)
    assert probe.samples == pytest.approx([0.003, 0.002, 0.004])
    assert probe.unanswered == 1
    rec = node_record(10, probe.samples, {"rate_hz": 10.0, "unanswered": 1})
    assert (rec["case"], rec["n"], rec["density"], rec["runs"]) == ("node", 10, "uniform", 3)
    assert rec["median_s"] == pytest.approx(0.003) and rec["p99_s"] == pytest.approx(0.004)
    assert rec["target_s"] == TARGETS[("node", 10, "uniform")] == 5e-3 and rec["met"] is True


def test_fleet_faults_are_checked_in_one_line() -> None:
    import argparse

    from anchorcov.runtime.fleet import check_faults
    from anchorcov.runtime.node_cli import _fault

    assert _fault("2@1.5") == (2, 1.5)
    for bad in ("2", "@1", "a@1", "-1@1", "1@-2", "1@nan", "1@inf"):
        with pytest.raises(argparse.ArgumentTypeError, match="must be ROBOT@SECONDS"):
            _fault(bad)
    assert check_faults("--restart", [(1, 5.0), (0, 2.0)], 4, 10.0) == [(0, 2.0), (1, 5.0)]
    for faults, needle in (
        ([(4, 1.0)], "--restart 4@1: the robot must be in [0, 3]"),
        ([(1, 10.0)], "--restart 1@10: the time must be in [0, 10) s"),
        ([(1, 1.0), (1, 2.0)], "robot 1 is named twice"),
    ):
        with pytest.raises(ValueError, match=re.escape(needle)):
            check_faults("--restart", faults, 4, 10.0)


def test_fleet_history_samples_the_drivers_tracks_every_dt() -> None:
    """Two robots at (±0.5, 0) in ``small``'s 2 m square: each Voronoi cell is a 1 × 2 m
    rectangle about its robot, whose cost is ½ · a·b·(a² + b²)/12 = 5/12 each (the ½ of
    H = ½ Σ ∫ ‖q − p_i‖², as H* = 1/3 for four 1 m squares). Ten samples after the first
    (1 s at dt = 0.1) against H* = 0.5 sum to 10 · (5/6 − 1/2). Robot 1 moving from x = 0.5
    to 0.7 over the second is interpolated (the closest approach stays the first sample's
    1 m); a pass within 2ρ = 0.1 m of robot 0 is one collision; the stopping rule holds for
    both from 100.45 s to 100.65 s: the sample at 100.5 s, step 5."""
    from anchorcov.experiments import load_scenario
    from anchorcov.runtime.fleet import fleet_history

    s = load_scenario("small")
    still = [[100.0, -0.5, 0.0], [101.0, -0.5, 0.0]]
    got = fleet_history(
        s, 0, [still, [[100.0, 0.5, 0.0], [101.0, 0.5, 0.0]]], 100.0, 1.0, 0.5,
        [[100.25], [100.45, 100.65, 100.85]],
    )  # fmt: skip
    assert got["steps"] == 10
    assert got["cumulative_regret"] == pytest.approx(10 * (5 / 6 - 0.5), rel=1e-9)
    assert got["min_distance"] == pytest.approx(1.0) and got["collisions"] == 0
    assert got["converged_step"] == 5
    moving = [[100.0, 0.5, 0.0], [101.0, 0.7, 0.0]]
    assert fleet_history(s, 0, [still, moving], 100.0, 1.0, 0.5)["min_distance"] == 1.0
    close = [[100.0, 0.5, 0.0], [100.45, -0.45, 0.0], [100.55, -0.45, 0.0], [101.0, 0.5, 0.0]]
    got = fleet_history(s, 0, [still, close], 100.0, 1.0, 0.5, [[100.25], None])
    assert got["collisions"] == 1 and got["min_distance"] == pytest.approx(0.05)
    assert got["converged_step"] is None  # a node left no report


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


@pytest.mark.parametrize(
    ("profile", "fields"),
    [
        # rmw's enums (rmw/types.h): RELIABLE 1, BEST_EFFORT 2; TRANSIENT_LOCAL 1, VOLATILE 2;
        # KEEP_LAST 1, KEEP_ALL 2. qos_to_keyexpr leaves out what equals rmw_zenoh's default
        # (reliable, volatile, keep last, depth 42, infinite times, automatic liveliness).
        (QosProfile(), ("", "", ",10", ",", ",", ",,")),
        (QosProfile("best_effort", "transient_local", depth=5), ("2", "1", ",5", ",", ",", ",,")),
        # rclcpp's KeepAll() has depth 0, which rmw_zenoh makes 42: the depth is left out.
        (QosProfile(history="keep_all"), ("", "", "2,", ",", ",", ",,")),
        (QosProfile("reliable", "transient_local", "keep_all", 7),
         ("", "1", "2,7", ",", ",", ",,")),
    ],
    ids=["ros-default", "best-effort-transient-5", "keep-all", "transient-keep-all-7"],
)  # fmt: skip
def test_tokens_carry_the_configured_qos_field_by_field(
    profile: QosProfile, fields: tuple[str, ...]
) -> None:
    """Every ``MP`` and ``MS`` token of a node ends in its profile as rmw_zenoh's
    ``qos_to_keyexpr`` writes it: reliability, durability, history and depth, deadline,
    lifespan, liveliness (``:``-separated)."""
    import zenoh

    from anchorcov.runtime.session import open_session, session_config

    z = open_session(
        session_config("peer", [f"tcp/127.0.0.1:{free_port()}"], None, timestamping=True)
    )
    try:
        graph = RosGraphNode(z, "probe", "/r0", 3, bytes(4), profile)
        graph.subscription("odom", ODOMETRY_TYPE, lambda _: None)
        pub = graph.publisher("cmd_vel", "geometry_msgs/msg/Twist")
        entities = [k.split("/") for k in graph.token_keys if "/NN/" not in k]
        assert sorted(p[5] for p in entities) == ["MP", "MS"]
        assert all(tuple(p[12].split(":")) == fields for p in entities)
        # Congestion control as PublisherData::make sets it: BLOCK only for reliable keep-all.
        block = profile.reliability == "reliable" and profile.history == "keep_all"
        want = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        assert pub._pub.congestion_control == want
        for h in [*graph.handles, *graph.tokens]:
            h.undeclare()
    finally:
        z.close()


def test_best_effort_is_zenohs_best_effort() -> None:
    """A volatile best-effort publisher is declared with Zenoh's BEST_EFFORT and DROP (the
    advanced publisher of a transient-local one does not expose its reliability: its token
    says it, above); the default profile with RELIABLE."""
    import zenoh

    from anchorcov.runtime.session import open_session, session_config

    z = open_session(
        session_config("peer", [f"tcp/127.0.0.1:{free_port()}"], None, timestamping=True)
    )
    try:
        for profile, want in (
            (QosProfile("best_effort"), zenoh.Reliability.BEST_EFFORT),
            (QosProfile(), zenoh.Reliability.RELIABLE),
        ):
            graph = RosGraphNode(z, "probe", "/r0", 0, bytes(4), profile)
            pub = graph.publisher("cmd_vel", "geometry_msgs/msg/Twist")
            assert pub._pub.reliability == want
            assert pub._pub.congestion_control == zenoh.CongestionControl.DROP
            for h in [*graph.handles, *graph.tokens]:
                h.undeclare()
    finally:
        z.close()


@pytest.mark.parametrize("durability", ["transient_local", "volatile"])
def test_a_late_subscriber_gets_the_last_samples_only_when_transient_local(
    durability: str,
) -> None:
    """Three Twists published, then a subscription declared in another session (as a ROS 2
    node that starts late): with transient local and depth 2 it receives the last two, in
    order, each with its attachment (sequence numbers 2 and 3), then the next one live; with
    volatile only the live one."""
    from anchorcov.runtime.session import open_session, session_config

    twist = "geometry_msgs/msg/Twist"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    qos = QosProfile(durability=durability, depth=2)
    a = open_session(session_config("router", [endpoint], None, timestamping=True))
    b = open_session(session_config("client", None, [endpoint], timestamping=True))
    got: list[tuple[float, int]] = []
    lock = threading.Lock()

    def on_twist(sample: Any) -> None:
        m = rosmsg.decode(sample.payload.to_bytes(), twist)
        seq, _, _ = ros.decode_rmw_attachment(sample.attachment.to_bytes())
        with lock:
            got.append((m.linear.x, seq))

    try:
        pub = RosGraphNode(a, "early", "/r0", 0, bytes(4), qos).publisher("cmd_vel", twist)
        for x in (0.1, 0.2, 0.3):
            pub.publish(
                rosmsg.message(twist, linear=rosmsg.message("geometry_msgs/msg/Vector3", x=x))
            )
        late = RosGraphNode(b, "late", "/r0", 0, bytes([0, 0, 0, 1]), qos)
        late.subscription("cmd_vel", twist, on_twist)
        if durability == "transient_local":
            _wait(lambda: len(got) >= 2, 10.0, "the cached samples")
        # Live samples until one arrives (a volatile subscription may be routed a moment later).
        x = 0.4

        def live() -> bool:
            nonlocal x
            with lock:
                if any(v >= 0.4 for v, _ in got):
                    return True
            pub.publish(
                rosmsg.message(twist, linear=rosmsg.message("geometry_msgs/msg/Vector3", x=x))
            )
            x += 0.1
            time.sleep(0.05)
            return False

        _wait(live, 10.0, "a live sample")
        with lock:
            early = [(v, s) for v, s in got if v < 0.35]
        if durability == "transient_local":
            assert early == [(pytest.approx(0.2), 2), (pytest.approx(0.3), 3)]
        else:
            assert early == []
    finally:
        b.close()
        a.close()


def test_qos_profile_refuses_what_rmw_does_not_have() -> None:
    assert QosProfile().depth == 10 and QosProfile(history="keep_all").depth == 42
    for kwargs, needle in (
        ({"reliability": "sometimes"}, "allowed: reliable, best_effort"),
        ({"durability": "transient"}, "allowed: volatile, transient_local"),
        ({"history": "all"}, "allowed: keep_last, keep_all"),
        ({"depth": 0}, "qos depth must be in [1, 10000]"),
    ):
        with pytest.raises(ValueError, match=re.escape(needle)):
            QosProfile(**kwargs)


def test_qos_options_reach_the_profile() -> None:
    """``node`` and ``sim-robot`` take the same QoS options, parsed into one profile; ``fleet``
    takes them and passes them on to both."""
    from anchorcov.cli import _build_parser
    from anchorcov.runtime.node_cli import _qos, qos_arguments

    parser = _build_parser()
    flags = ["--qos-reliability", "best_effort", "--qos-durability", "transient_local",
             "--qos-history", "keep_all", "--qos-depth", "3"]  # fmt: skip
    for command in ("node", "sim-robot"):
        args = parser.parse_args([command, "--scenario", "small", "--id", "0", *flags])
        assert _qos(args) == QosProfile("best_effort", "transient_local", "keep_all", 3)
        plain = parser.parse_args([command, "--scenario", "small", "--id", "0"])
        assert _qos(plain) == QosProfile("reliable", "volatile", "keep_last", 10)
    # `fleet` takes them too and hands every node and driver the same profile.
    for fleet_flags, want in (
        (flags, QosProfile("best_effort", "transient_local", "keep_all", 3)),
        ([], QosProfile("reliable", "volatile", "keep_last", 10)),
    ):
        handed = qos_arguments(parser.parse_args(["fleet", "small", *fleet_flags]))
        for command in ("node", "sim-robot"):
            args = parser.parse_args([command, "--scenario", "small", "--id", "0", *handed])
            assert _qos(args) == want, (command, handed)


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


# -- one node in this process, stepped by hand ---------------------------------------------------


class _LockedWrites(dict):
    """A node's counters that note every write made without the node's lock held."""

    def __init__(self, counts: dict[str, int], lock: Any) -> None:
        super().__init__(counts)
        self.lock = lock
        self.unlocked: list[str] = []

    def __setitem__(self, key: str, value: int) -> None:
        if not self.lock.locked():
            self.unlocked.append(key)
        super().__setitem__(key, value)


def test_forged_gossip_changes_nothing_and_a_heard_position_ages() -> None:
    """A node with a team key (this test its robot's drivers and its team-mates, the node
    stepped here by hand):

    - a genuine message of robot 1 is taken; a wrong key, no tag, another run's tag and a
      message naming another sender are refused, by reason, and a recording of robot 1 older
      than the window is dropped as ``replayed``, a copy as a ``duplicate``: the agreed
      boundary is the weighted mean (eq. (7)) of its own and robot 1's proposals alone, and
      the diagnostics and the report count every one;
    - robot 1's position, heard some 0.45 s before the tick, is relayed as that old (it was
      relayed as current before: no age margin for a directly heard neighbour);
    - every counter is written with the node's lock held."""
    from anchorcov.experiments import load_scenario
    from anchorcov.runtime import wire
    from anchorcov.runtime.neighbours import clock_ms
    from anchorcov.runtime.node import CoverageNode, CoverageNodeOptions, gossip_key

    key, run = b"team-secret-0123456789", "run-a"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    opts = CoverageNodeOptions(
        scenario=load_scenario("small"), robot_id=0, key=key, run_id=run, mode="router",
        listen=[endpoint], window=5.0, stale=5.0, anchor_timeout=5.0,
    )  # fmt: skip
    node = CoverageNode(opts)
    counts = node.counts = _LockedWrites(node.counts, node._lock)
    driver: _Driver | None = None
    try:
        driver = _Driver(endpoint, node.namespace)
        d = driver
        sent: list[bytes] = []
        d.handles.append(
            d.z.declare_subscriber(
                gossip_key("team", 0), lambda smp: sent.append(smp.payload.to_bytes())
            )
        )

        def covering() -> bool:
            d.publish((ODOMETRY_TYPE, HEADING_TYPE, ANCHOR_TYPE))
            time.sleep(0.05)
            node.step(time.monotonic())
            return node.status == "covering"

        _wait(covering, 20.0, "the node covers")
        own_r = node.agent.config.radius
        weight = node.agent.message(0).weight  # its own: the detection's σ² = 0.01 (eq. (6))

        def packet(step_ms: int, k: Any, radius: float = 1.5, sender: int = 1) -> bytes:
            msg = AgentMessage(
                robot_id=sender, step=step_ms, round=0, anchor_offset=(0.5, -0.25),
                radius=radius, angle=0.0, weight=weight, flood=((sender, radius, 0.0, weight),),
            )  # fmt: skip
            return wire.encode_state(msg, 0, k)

        team = wire.TeamKey(key, "team", run)
        now_ms = clock_ms(time.time_ns())
        genuine = packet(now_ms, team)
        d.z.put(gossip_key("team", 1), genuine)
        _wait(lambda: node.counts["gossip_received"] == 1, 10.0, "the genuine message")
        heard_at = time.monotonic()
        forged = [
            (1, packet(now_ms + 50, wire.TeamKey(b"x" * 22, "team", run), radius=9.0)),
            (1, packet(now_ms + 60, None, radius=9.0)),
            (1, packet(now_ms + 70, wire.TeamKey(key, "team", "run-b"), radius=9.0)),
            (2, packet(now_ms + 80, team, radius=9.0)),  # robot 1's, put as robot 2's
            (1, packet(now_ms - 6000, team, radius=9.0)),  # a recording, 6 s older
            (1, genuine),
        ]
        for robot, data in forged:
            d.z.put(gossip_key("team", robot), data)
        _wait(
            lambda: node.rejected.total == 4 and node.table.replayed == 1
            and node.table.duplicates == 1,
            10.0, "the forged messages counted",
        )  # fmt: skip
        assert node.rejected.as_dict() == {"bad-tag": 2, "sender": 1, "untagged": 1}
        assert node.counts["gossip_received"] == 3  # the genuine one, the copy, the recording

        time.sleep(max(0.0, heard_at + 0.45 - time.monotonic()))
        d.publish((ODOMETRY_TYPE, HEADING_TYPE, ANCHOR_TYPE))
        time.sleep(0.05)
        node._next_viz = 0.0  # the diagnostics with this tick
        node.step(time.monotonic())
        r, theta = node.agent.boundary
        assert r == pytest.approx(0.5 * (own_r + 1.5), rel=1e-12) and theta == 0.0
        assert node.table.neighbours(time.monotonic()) == [1]
        # The node's own timer ticks gossip too, and a message of an early one (before robot 1
        # was heard) can arrive after this tick: wait for one stamped this tick or later (the
        # stamps are milliseconds of a wrapping 32-bit clock).
        since = clock_ms(time.time_ns())

        def newer() -> list[Any]:
            messages = [wire.decode(b, team).message for b in list(sent)]
            return [m for m in messages if (m.step - since) % 2**32 < 2**31]

        node.step(time.monotonic())
        _wait(lambda: bool(newer()), 5.0, "the node's gossip")
        msg = newer()[0]
        (age_ms,) = [(msg.step - stamp) % 2**32 for j, stamp, _, _ in msg.relay if j == 1]
        assert age_ms >= 350, msg.relay

        report = json.loads(node.summary())
        assert (report["replayed"], report["duplicates"], report["rejected_total"]) == (1, 1, 4)
        assert report["neighbours"] == [1]

        # Diagnostics published before the forged messages (all counts 0) may still be the last
        # sample received when this tick's are on their way: wait for this tick's, and say what
        # arrived on a miss.
        def diagnosed() -> list[tuple[str, str, str]]:
            seen = []
            for data, _, _ in d.of("coverage/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"):
                (status,) = rosmsg.decode(data, "diagnostic_msgs/msg/DiagnosticArray").status
                values = {kv.key: kv.value for kv in status.values}
                seen.append((values["rejected"], values["replayed"], values["duplicates"]))
            return seen

        deadline = time.monotonic() + 5.0
        while ("4", "1", "1") not in diagnosed():
            assert time.monotonic() < deadline, f"(rejected, replayed, duplicates): {diagnosed()}"
            time.sleep(0.05)
        assert counts.unlocked == []
        assert counts["ticks"] == counts["commands"] + counts["zero_commands"]
    finally:
        if driver is not None:
            driver.close()
        node.close()


# -- the fleet ----------------------------------------------------------------------------------


def test_fleet_converges_as_run_does_with_loss_and_a_restart() -> None:
    """``fleet small`` (4 sim-robots, 4 nodes, no world) with 10 % gossip loss and node 1
    killed (SIGKILL) and started again 4 s in: the restarted node catches up (its new
    instance covers on the team's boundary again), the nodes agree on ``run``'s boundary (the
    proposals' weighted mean, eq. (7)) and the drivers' true final positions cost within 5 %
    of ``run small --method aoc`` on the same dynamics (unicycle) and noise. σ_AP is lowered
    to 0.02 m in both so that the cost of one final state is a stable quantity (with 0.1 m it
    moves by ±6 % from step to step of one run)."""
    from anchorcov.experiments import load_scenario, simulate
    from anchorcov.runtime.fleet import FleetOptions, fleet

    overrides = ["robots.dynamics=unicycle", "steps=150", "sensors.anchor_sigma=0.02"]
    ref = simulate(load_scenario("small", overrides), "aoc", 0).summary()
    got = fleet(
        FleetOptions(scenario="small", overrides=overrides, seed=0, drop=0.1, restart=[(1, 4.0)])
    )
    assert got["team_path"] == "fleet" and len(got["drivers"]) == 4
    assert got["agreed_radius"] == pytest.approx(ref["agreed_radius"], rel=1e-9)
    assert got["consensus_error"] == pytest.approx(0.0, abs=1e-9)
    assert got["optimal_cost"] == pytest.approx(ref["optimal_cost"], rel=1e-6)
    assert got["final_cost"] == pytest.approx(ref["final_cost"], rel=0.05)
    assert sum(n["dropped_at_sender"] for n in got["nodes"]) > 0
    # The history, from the drivers' tracks sampled every dt.
    assert got["steps"] == ref["steps"] == 150
    assert got["collisions"] == ref["collisions"] and got["min_distance"] > 0.1
    assert got["cumulative_regret"] == pytest.approx(ref["cumulative_regret"], rel=0.2)
    ((restart,),) = [got["restarts"]]
    assert restart["robot"] == 1 and restart["rejoined_s"] is not None
    # The report is the new instance's, which ran the shorter time.
    assert got["nodes"][1]["ticks"] < min(got["nodes"][i]["ticks"] for i in (0, 2, 3))
    assert all(n["neighbours"] == [j for j in range(4) if j != i]
               for i, n in enumerate(got["nodes"]))  # fmt: skip
    for key, value in got.items():
        if key in ref and isinstance(value, int | float) and not isinstance(value, bool):
            assert isinstance(ref[key], int | float), key
    for key in ("final_cost", "optimal_cost", "final_regret", "agreed_radius", "seed"):
        assert key in ref and key in got


def test_fleet_survivors_recover_a_killed_robots_area(tmp_path: Path) -> None:
    """``fleet small`` with a team key and robot 3's driver killed 1 s in (the robot dies):
    its node commands zero from then on and stops gossiping, the others drop it from their
    neighbours after ``--window`` and their relays stop bringing it back, and the three
    survivors cover the whole workspace again: on their own Voronoi partition of the agreed
    square (``metrics.workspace = agreed``, the square the robots cover) their final cost is
    within 3 % of the three-robot optimum H* and each is within 10 cm of its cell's centroid.
    The bounds can fail: three of the four robots of the four-robot optimum, which is where a
    team that still partitioned against the dead robot would stay, cost about 26 % more and
    stand 0.48 m from their centroids (computed here).

    The fleet runs 15 s of wall clock: with 10 s about one run in six ended with the survivors
    still on their way (cost 1.04–1.10 H*, up to 0.19 m from the centroids; Lloyd's iteration
    from those final positions reaches H* itself, so they were heading for it, not for another
    fixed point); 7 runs of 15 s ended within 1.006 H* and 0.03 m."""
    from anchorcov.experiments import load_scenario
    from anchorcov.experiments.runner import build_density, reference_boundary, trial_start
    from anchorcov.geometry import Square
    from anchorcov.runtime.fleet import FleetOptions, fleet
    from anchorcov.sim.metrics import coverage_state, optimal_cost

    key = tmp_path / "team.key"
    key.write_bytes(os.urandom(32))
    key.chmod(0o600)
    overrides = [
        "robots.dynamics=unicycle",
        "sensors.anchor_sigma=0.02",
        "metrics.workspace=agreed",
    ]
    got = fleet(
        FleetOptions(
            scenario="small", overrides=overrides, seed=0, key_file=str(key), duration=15.0,
            kill_driver=[(3, 1.0)],
        )
    )  # fmt: skip
    assert got["survivors"] == [0, 1, 2] and len(got["final_positions"]) == 3
    # What a miss needs to be understood (a run of wall-clock time): each node's ticks, its
    # neighbours at the end, its status and commands.
    state = [{k: n.get(k) for k in ("ticks", "neighbours", "status", "commands", "zero_commands")}
             for n in got["nodes"]]  # fmt: skip
    assert got["final_cost"] <= 1.03 * got["optimal_cost"], (got["final_cost"], state)
    assert got["final_centroid_distance"] <= 0.10, (got["final_centroid_distance"], state)
    dead = got["nodes"][3]
    assert dead["status"] == "stale odometry: zero velocity"
    assert dead["zero_commands"] > 0 and dead["commands"] < got["nodes"][0]["commands"]
    assert all(got["nodes"][i]["neighbours"] == [j for j in range(3) if j != i] for i in range(3))
    assert all(n["rejected_total"] == 0 for n in got["nodes"])  # the team's own tags pass
    # The control: the four-robot optimum without robot 3, on the same square.
    s = load_scenario("small", overrides)
    start = trial_start(s, 0)
    region = Square(np.zeros(2), *reference_boundary(s, start))
    density = build_density(s)
    _, four, _ = optimal_cost(start.poses[:, :2], region, density, 0, np.random.default_rng(0))
    stay, dist = coverage_state(four[:3], region, density)
    assert stay > 1.2 * got["optimal_cost"] and dist.max() > 0.3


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
        (["node", "--scenario", "small", "--id", "0", "--qos-depth", "0"],
         "--qos-depth: must be an integer in [1, 10000]"),
        (["sim-robot", "--scenario", "small", "--id", "0", "--qos-durability", "forever"],
         "choose from 'volatile', 'transient_local'"),
        # Its cost is measured around the anchor's start.
        (["fleet", "dynamic-anchor"], "fleet: the anchor must be static"),
    ],
    ids=["bad-topic", "node-estimator", "fleet-estimator", "node-qos-depth",
         "sim-robot-qos-durability", "fleet-moving-anchor"],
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

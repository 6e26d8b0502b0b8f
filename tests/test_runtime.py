"""The team as separate processes over Zenoh on 127.0.0.1 (``anchorcov launch``).

Every test starts its own world and robot processes through :func:`launch` (explicit loopback
endpoints, multicast scouting off, a free port each) and ends them whatever happens; each has a
hard wall-clock limit.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from anchorcov.experiments import load_scenario, simulate
from anchorcov.runtime.launch import LaunchOptions, launch, parse_kill
from anchorcov.runtime.robot import diameter_bound

LIMIT_S = 240.0


@pytest.fixture(scope="module", autouse=True)
def _compiled_kernels() -> None:
    """Compile what the processes run (agents, world, metrics) once, into the shared cache,
    before several processes would each compile it at once."""
    s = load_scenario("small", ["steps=2", "network.graph=ring", "robots.count=3"])
    simulate(s, "aoc", 0, batched=False)


def _launch(overrides: list[str], **kw: object) -> dict:
    s = load_scenario("small", overrides)
    opts = LaunchOptions(
        scenario="small", overrides=overrides, robots=s.robots.count, timeout=LIMIT_S, **kw
    )
    return launch(opts)


def _same_run(
    launched: dict, overrides: list[str], seed: int | None = None, method: str = "aoc"
) -> None:
    s = load_scenario("small", overrides)
    ref = simulate(s, method, seed).summary()
    got = np.array(launched["final_positions"])
    want = np.array(ref["final_positions"])
    scale = np.abs(want).max()
    assert np.abs(got - want).max() <= 1e-9 * scale
    for key in ("steps", "consensus_rounds", "total_rounds", "converged_step"):
        assert launched[key] == ref[key], key
    assert launched["final_cost"] == pytest.approx(ref["final_cost"], rel=1e-9)
    # Where the robots put their workspaces: each robot reports its own-frame centre in its
    # cmd, and the world places it with truth, as the engine does.
    for key in ("final_centre_error", "max_centre_error", "mean_centre_error"):
        assert launched[key] == pytest.approx(ref[key], rel=1e-9, abs=1e-12), key
    assert launched["team_path"] == "runtime"
    for key in ("safety_filtered", "safety_infeasible", "safety_failures"):
        # Counted by the robots' own filters, summed by the launcher: as `run` counts them.
        assert launched.get(key) == ref.get(key), key


def test_launch_with_the_robots_own_filters_equals_run() -> None:
    """The robot processes run CoverageAgent, which filters its anchor detections (its anchor
    estimator, docs/estimator.md: aoc-kf, from nothing but its observations' anchor, σ and
    time) and its command (agent.safety). With both on, noisy detections and odometry, and a
    density that packs the team so that the safety filter acts, the launched team is the
    simulator's run to rounding, and every robot reports its filter's counts. (One launch for
    both: a launch costs seconds of start-up.)"""
    packed = [
        "steps=60",  # the team closes in on the density's peak, and the filter acts, by ~40
        "robots.count=3",
        "density.kind='gaussian_mixture'",
        "density.means=[[0.0, 0.0]]",
        "density.covs=[[[0.001, 0.0], [0.0, 0.001]]]",
        "density.weights=[1.0]",
        "safety.enabled=true",
        "sensors.anchor_sigma=0.3",
        "sensors.odometry_drift=0.02",
    ]
    out = _launch(packed, method="aoc-kf")
    _same_run(out, packed, method="aoc-kf")
    assert all(r["safety_failures"] == 0 for r in out["robots"])
    assert sum(r["safety_filtered"] for r in out["robots"]) > 0


def test_launch_equals_run_on_a_complete_graph_and_drop_on_the_command_line_wins() -> None:
    # The scenario asks for 50 % loss; the launcher's --drop 0 overrides it, and the run is the
    # simulator's without loss (one launch for both: a launch costs seconds of start-up).
    out = _launch(["steps=30", "robots.count=3", "network.drop=0.5"], drop=0.0)
    _same_run(out, ["steps=30", "robots.count=3"])
    assert len(out["robots"]) == 3
    for report in out["robots"]:
        assert report["drop"] == 0.0 and report["dropped_at_sender"] == 0
        # D = 1: one round beyond the team's stopping round at every step, rolled back.
        assert report["rounds"] == out["total_rounds"] + out["steps"]
        assert report["rejected_total"] == 0 and report["round_timeouts"] == 0


def test_launch_equals_run_on_a_ring_many_hops_to_agree() -> None:
    # On a ring of 5 robots a robot learns that everyone settled 4 rounds later (D = N − 1).
    overrides = ["steps=12", "robots.count=5", "network.graph=ring"]
    assert diameter_bound("ring", 5) == 4
    out = _launch(overrides)
    _same_run(out, overrides)


def test_launch_equals_run_when_the_round_cap_stops_consensus() -> None:
    # With at most 3 rounds per step the team stops at the cap, unsettled, every step early on.
    overrides = ["steps=12", "robots.count=3", "boundary.max_rounds=3"]
    out = _launch(overrides)
    assert out["consensus_rounds"] == 3
    _same_run(out, overrides)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "anchorcov", *args],
        capture_output=True,
        text=True,
        timeout=LIMIT_S,
    )


def test_cli_launch_prints_the_run_summary() -> None:
    out = _cli("launch", "small", "--set", "steps=5", "--robots", "3", "--json")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    assert summary["steps"] == 5 and len(summary["final_positions"]) == 3


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--kill", "two@5"], "--kill: 'two@5' is not ROBOT@STEP"),
        (["--kill", "9@5"], "--kill: robot 9 is not in the team of 4"),
        (["--drop", "1.5"], "--drop: must be a probability in [0, 1]"),
        (["--robots", "0"], "--robots: must be an integer in [1, 64]"),
        (["--key-file", "/nonexistent/key"], "/nonexistent/key"),
        (["--team", "a/b"], "team: 'a/b' is not allowed"),
    ],
)
def test_cli_launch_refuses_bad_input_in_one_line(args: list[str], needle: str, cli_here) -> None:
    out = cli_here("launch", "small", *args)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], out.stderr
    assert "Traceback" not in out.stderr


@pytest.mark.parametrize("command", ["robot", "world"])
@pytest.mark.parametrize("run_id", ["two words", "", "a" * 65, "run/1"])
def test_cli_nodes_refuse_a_bad_run_id_in_one_line(command: str, run_id: str, cli_here) -> None:
    extra = ["--id", "0"] if command == "robot" else []
    out = cli_here(command, "--scenario", "small", *extra, "--run-id", run_id)
    _refused_run_id(out)


def _refused_run_id(out: subprocess.CompletedProcess[str]) -> None:
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    assert lines[0].startswith("anchorcov: error: --run-id: ")
    assert "use 1 to 64 letters, digits, '_' or '-'" in lines[0]


def test_each_command_refuses_in_one_line_in_a_process_of_its_own() -> None:
    """The refusals above run in this process (``cli_here``); one of each command here runs
    as ``python -m anchorcov`` does: the exit status is 2 and nothing else reaches stderr."""
    out = _cli("launch", "small", "--key-file", "/nonexistent/key")
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "/nonexistent/key" in lines[0], out.stderr
    assert "Traceback" not in out.stderr
    _refused_run_id(_cli("robot", "--scenario", "small", "--id", "0", "--run-id", "two words"))
    _refused_run_id(_cli("world", "--scenario", "small", "--run-id", "run/1"))


def test_parse_kill() -> None:
    assert parse_kill("2@50") == (2, 50)
    with pytest.raises(ValueError, match="ROBOT@STEP"):
        parse_kill("2@")


# -- faults ----------------------------------------------------------------------------------

# Where "converges" is each robot's own test ‖C_i − p_i‖ ≤ ε (see the restart test).
_CONVERGING = ["metrics.workspace=agreed", "convergence.epsilon=0.05", "sensors.anchor_sigma=0.01"]


def test_a_killed_robot_is_noticed_and_the_survivors_re_cover() -> None:
    # The agreed workspace: the survivors cover the square they agreed on, and a fresh CVT of
    # the survivors is computed on that same square (the nominal one would charge both the
    # proposals' boundary error, see the issue-3 finding).
    overrides = ["steps=150", "robots.count=3", "metrics.workspace=agreed"]
    out = _launch(overrides, kills=[(2, 40)])
    assert out["survivors"] == 2 and out["lost_robots"] == 1
    assert out["survivor_cost"] <= 1.05 * out["survivor_optimal"]
    (kill,) = out["killed"]
    survivors = [r for r in out["robots"] if r["robot"] != 2]
    assert len(survivors) == 2
    for report in survivors:
        assert report["steps"] == 150
        assert report["gone_at"]["2"] - kill["time"] <= 1.0


def test_a_restarted_robot_rejoins_and_the_team_re_converges() -> None:
    # ε = 5 cm: Lloyd's last centimetres take hundreds of steps (also in `run`); σ_AP = 1 cm:
    # with the scenario's 10 cm, re-drawn every step, each robot's own test flickers near ε.
    # The world does not wait for the new process. Stepping as fast as they answer (about 3 ms
    # a step), the others kept both cores busy while it started: 4-5 s on a quiet 2-core
    # machine, so 3000 steps and some 30 s of CPU for the test; under load it joined at step
    # 1311 of 1500, or never, which failed the test. At 20 ms a step the starting process has
    # the CPU: it joined at step 235 of 1000 at 10 ms (2.3 s), at 308 of 500 at 20 ms on a
    # machine loaded 6 (5.4 s), and the test takes some 11 s of CPU.
    steps, period = 600, 0.02
    overrides = [*_CONVERGING, f"steps={steps}", "robots.count=3"]
    began = time.monotonic()
    out = _launch(overrides, kills=[(1, 30)], restarts=[(1, 40)], step_period=period)
    # The world kept to its period: no fewer seconds than steps × period passed.
    assert time.monotonic() - began >= steps * period
    assert "survivors" not in out  # everyone is back at the end
    # The killed process reports nothing (SIGKILL). The new one joins once it is up (the
    # world does not wait for it: a few seconds of start-up) and then takes part in every step
    # from there on (never in the 40 before its restart; the step it is seen at may be its
    # first or the one before).
    (report,) = [r for r in out["robots"] if r["robot"] == 1]
    rejoined = out["rejoined_step"]
    assert 40 < rejoined and steps - rejoined - 1 <= report["steps"] <= steps - rejoined, (
        rejoined,
        report["steps"],
    )
    # It entered consensus with its own proposal again: the team agrees anew (on a boundary
    # that is no longer the original proposals' mean, so truth's centroid distances on that
    # square do not apply) and every robot's own convergence test passes again after it.
    assert out["consensus_error"] <= 1e-4
    assert out["last_converged_step"] > out["rejoined_step"]


@pytest.mark.parametrize(("drop", "source"), [(0.1, "--drop"), (0.3, "network.drop")])
def test_the_team_converges_under_message_loss(drop: float, source: str) -> None:
    # The loss comes from the launcher's --drop, or from the scenario's own network.drop.
    # The team converges by about step 90 with either loss (its own test, and agreement), and
    # the run ends there (convergence.stop: the steps after it would only repeat the wait for
    # lost messages); 200 steps leave twice that, and some 200 round messages a robot for the
    # loss rate.
    steps = 200
    overrides = [*_CONVERGING, f"steps={steps}", "robots.count=3", "convergence.stop=true"]
    if source == "--drop":
        out = _launch(overrides, drop=drop)
    else:
        out = _launch([*overrides, f"network.drop={drop}"])
    assert all(r["drop"] == drop for r in out["robots"])
    dropped = sum(r["dropped_at_sender"] for r in out["robots"])
    sent = sum(r["sent"] for r in out["robots"])
    assert dropped > 0 and dropped / (dropped + sent) == pytest.approx(drop, abs=0.1)
    # Lost messages make the linear consensus asymmetric, so the team agrees on a boundary
    # near, not at, the proposals' mean: convergence is each robot's own test (‖C_i − p_i‖ ≤ ε
    # in its frame, on the boundary it agreed on), and the team agrees.
    assert out["consensus_error"] <= 1e-3
    assert out["converged_step"] is not None and out["steps"] < steps
    for report in out["robots"]:
        # Every robot took each of the world's steps, the one it converged at included.
        assert report["steps"] == out["steps"] and report["round_timeouts"] == 0
    # On this complete graph a robot keeps its stop notice and sends it only to a neighbour
    # still asking (one that missed the robot's last round message resends its own while it
    # waits): with loss that happens, and the asking robots still stopped with the team.
    assert sum(r["notices_on_demand"] for r in out["robots"]) > 0


# -- who may speak -------------------------------------------------------------------------


class _Rogue:
    """A process on the team's keys that is not on the team: it records robot 1's genuine
    state messages and publishes garbage, forgeries and replays until told to stop."""

    def __init__(self, port: int, team: str = "team") -> None:
        import random

        from anchorcov.runtime.session import TeamKeys, open_session, session_config

        self.keys = TeamKeys(team)
        self.session = open_session(
            session_config("client", connect=[f"tcp/127.0.0.1:{port}"], connect_timeout=60)
        )
        self.recorded: list[bytes] = []
        self.sent = 0
        self._random = random.Random(7)
        import zenoh

        # Only what the team publishes (not this process's own garbage on the same key).
        self._sub = self.session.declare_subscriber(
            self.keys.state(1),
            lambda s: self.recorded.append(s.payload.to_bytes()),
            allowed_origin=zenoh.Locality.REMOTE,
        )

    def _garbage(self) -> list[bytes]:
        from anchorcov.runtime import wire

        rnd = self._random
        out = [rnd.randbytes(rnd.randrange(1, 300)), b"AOCR" + rnd.randbytes(40)]
        out.append(rnd.randbytes(wire.MAX_ENVELOPE_BYTES + 1))  # oversize
        if self.recorded:
            genuine = bytearray(self.recorded[-1])
            schema = bytearray(genuine)
            schema[4:6] = (3).to_bytes(2, "big")  # a newer schema
            out.append(bytes(schema))
            nan = bytearray(genuine)
            nan[62:70] = bytes.fromhex("7ff8000000000000")  # the radius field: NaN
            out.append(bytes(nan))
            untagged = bytearray(genuine[: len(genuine) - (32 if genuine[7] & 1 else 0)])
            untagged[7] = 0
            out.append(bytes(untagged))
            if genuine[7] & 1:
                forged = bytearray(genuine)
                forged[-1] ^= 0x55  # a tag that is not the team's
                out.append(bytes(forged))
            out.extend(self.recorded[:3])  # replays of the first steps
        return out

    def run(self, until: threading.Event) -> None:
        while not until.is_set():
            # The team's robots 0 … 2, and a robot 3 that is not on it.
            for robot in range(4):
                for packet in self._garbage():
                    self.session.put(self.keys.state(robot), packet)
                    self.sent += 1
                self.session.put(self.keys.obs(robot), self._random.randbytes(90))
                self.session.put(self.keys.cmd(robot), self._random.randbytes(70))
            until.wait(0.01)

    def close(self) -> None:
        self._sub.undeclare()
        self.session.close()


def _launch_beside(opts: LaunchOptions, beside: Callable[[threading.Event], None]) -> dict:
    """``launch(opts)`` in a thread while ``beside(done)`` runs here until ``done`` is set (the
    launch has ended); the launch's error, if any, is raised after ``beside`` returned."""
    result: dict = {}
    done = threading.Event()

    def team() -> None:
        try:
            result["out"] = launch(opts)
        except BaseException as exc:  # reported below, after `beside` is stopped
            result["error"] = exc
        finally:
            done.set()

    runner = threading.Thread(target=team)
    runner.start()
    try:
        beside(done)
    finally:
        runner.join(timeout=LIMIT_S)
    if "error" in result:
        raise result["error"]
    assert "out" in result, "the launch did not end within its limit"
    return result["out"]


def _options(overrides: list[str], **kw: object) -> LaunchOptions:
    """Launch options on a known free port (for a process beside the team to connect to)."""
    from anchorcov.runtime.launch import free_port

    s = load_scenario("small", overrides)
    return LaunchOptions(
        scenario="small",
        overrides=overrides,
        robots=s.robots.count,
        timeout=LIMIT_S,
        port=free_port(),
        **kw,
    )


def _client(port: int) -> Any:
    """A Zenoh client session on the launch's router (127.0.0.1 only)."""
    from anchorcov.runtime.session import open_session, session_config

    return open_session(
        session_config("client", connect=[f"tcp/127.0.0.1:{port}"], connect_timeout=60)
    )


def _launch_with_rogue(overrides: list[str], key_file: str | None) -> tuple[dict, _Rogue]:
    opts = _options(overrides, key_file=key_file)
    rogues: list[_Rogue] = []

    def beside(done: threading.Event) -> None:
        rogue = _Rogue(opts.port or 0)
        rogues.append(rogue)
        try:
            rogue.run(done)
        finally:
            rogue.close()

    out = _launch_beside(opts, beside)
    return out, rogues[0]


def test_a_rogue_without_the_team_key_changes_nothing(tmp_path: Path) -> None:
    key = tmp_path / "team.key"
    key.write_bytes(b"a-shared-team-key-of-some-length\n")
    overrides = ["steps=60", "robots.count=3"]
    out, rogue = _launch_with_rogue(overrides, str(key))
    assert rogue.sent > 100 and rogue.recorded
    _same_run(out, overrides)  # positions, rounds and convergence as without the rogue
    rejected: dict[str, int] = {}
    for report in out["robots"]:
        for reason, n in report["rejected"].items():
            rejected[reason] = rejected.get(reason, 0) + n
        if report["robot"] != 1:  # the replays are robot 1's own messages: it ignores them
            assert report["stale"] > 0  # replayed old steps
    for reason in ("untagged", "bad-tag", "oversize", "magic"):
        assert rejected.get(reason, 0) > 0, (reason, rejected)
    assert out["rejected_messages"] > 0  # the world's garbage commands


def test_a_recording_of_an_earlier_run_under_the_same_key_is_dropped(tmp_path: Path) -> None:
    """Steps restart at 0 in every run: without the run id in the tag, an earlier run's state
    messages (another seed here, so other proposals) would pass for this run's, and replayed
    one step ahead of the team they would be the first copies and replace the genuine ones.
    Each launch draws a fresh run id, so they fail as ``bad-tag``. Both launches use the team
    key: each equals the simulator's run of its seed."""
    import zenoh

    from anchorcov.runtime import wire
    from anchorcov.runtime.session import TeamKeys

    key = tmp_path / "team.key"
    key.write_bytes(b"one-key-for-every-run-of-the-team\n")
    overrides = ["steps=30", "robots.count=3"]
    keys = TeamKeys("team")
    # step → the first copy of each (sender, round, kind of message) recorded in that step.
    recorded: dict[int, dict[tuple[int, int, bool], tuple[str, bytes]]] = {}
    earlier = _options(overrides, key_file=str(key), seed=1)

    def on_earlier(sample: Any) -> None:
        data = sample.payload.to_bytes()
        head = wire.peek(data)
        if head is not None and len(data) > wire.HEADER_BYTES:
            notice = bool(data[wire.HEADER_BYTES] & 0x80)
            slot = recorded.setdefault(head[2], {})
            slot.setdefault((head[1], head[3], notice), (str(sample.key_expr), data))

    def record(done: threading.Event) -> None:
        client = _client(earlier.port or 0)
        sub = client.declare_subscriber(
            keys.state("*"), on_earlier, allowed_origin=zenoh.Locality.REMOTE
        )
        try:
            done.wait(LIMIT_S)
        finally:
            sub.undeclare()
            client.close()

    first = _launch_beside(earlier, record)
    assert len(recorded) == 30
    # A launch with a team key and a seed of its own is the simulator's run of that seed (the
    # recorder only listens).
    _same_run(first, overrides, seed=1)

    replayed = [0]
    step = [-1]
    later = _options(overrides, key_file=str(key))

    def on_later(sample: Any) -> None:
        head = wire.peek(sample.payload.to_bytes())
        if head is not None:
            step[0] = max(step[0], head[2])

    def replay(done: threading.Event) -> None:
        # The step the team is in, from its own traffic: the earlier run's messages of that
        # step and the next go out whenever it changes, and again every 50 ms.
        client = _client(later.port or 0)
        sub = client.declare_subscriber(
            keys.state("*"), on_later, allowed_origin=zenoh.Locality.REMOTE
        )
        last, at = -2, 0.0
        try:
            while not done.is_set():
                now = time.monotonic()
                if step[0] != last or now - at > 0.05:
                    last, at = step[0], now
                    for k in (last, last + 1):
                        for where, packet in recorded.get(k, {}).values():
                            client.put(where, packet)
                            replayed[0] += 1
                done.wait(0.002)
        finally:
            sub.undeclare()
            client.close()

    out = _launch_beside(later, replay)
    assert out["run_id"] != first["run_id"]
    assert replayed[0] > 100
    _same_run(out, overrides)  # as if nothing had been replayed
    bad_tags = sum(report["rejected"].get("bad-tag", 0) for report in out["robots"])
    assert bad_tags > 0


def test_malformed_messages_are_dropped_and_counted_without_a_key() -> None:
    overrides = ["steps=40", "robots.count=3"]
    out, _ = _launch_with_rogue(overrides, None)
    _same_run(out, overrides)
    rejected: dict[str, int] = {}
    for report in out["robots"]:
        for reason, n in report["rejected"].items():
            rejected[reason] = rejected.get(reason, 0) + n
    # Random bytes, a newer schema, NaN in a field, oversize; the untagged copies are the
    # genuine bytes here (no key), so they count as duplicates or stale replays.
    for reason in ("magic", "schema", "message", "oversize"):
        assert rejected.get(reason, 0) > 0, (reason, rejected)


# -- the ROS 2 view ----------------------------------------------------------------------------


def test_each_robot_publishes_its_pose_and_declares_its_ros2_liveliness_tokens() -> None:
    """What a ROS 2 node on rmw_zenoh would see of the team, from one launch with a listener
    beside it (a launch costs seconds of start-up; the two checks share one):

    - the pose topics: decoded here by rosbags (an independent ROS 2 message library), each
      robot's samples are its anchor-relative pose at each step, equal to the simulator's truth
      when the anchor is seen exactly;
    - the graph: ``ros2 node list`` / ``ros2 topic list`` under rmw_zenoh build it from
      ``@ros2_lv/**`` liveliness tokens; every robot declares one for its node and one for its
      pose publisher, each parsed here field by field as rmw_zenoh's ``Entity::make`` splits it.
    """
    import zenoh
    from rosbags.typesys import Stores, get_typestore

    from anchorcov.runtime import ros

    overrides = ["steps=15", "robots.count=3", "sensors.anchor_sigma=0"]
    s = load_scenario("small", overrides)
    n = s.robots.count
    opts = _options(overrides)
    samples: dict[int, list[tuple[bytes, bytes]]] = {i: [] for i in range(n)}
    seen: set[str] = set()

    def listen(done: threading.Event) -> None:
        # The world's router comes up first and the robots publish only once all of them are
        # up, so a listener connecting now hears (nearly) every step.
        client = _client(opts.port or 0)

        def on_token(sample: Any) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                seen.add(str(sample.key_expr))

        subs = [
            client.declare_subscriber(
                ros.ros_topic_key(f"/anchorcov/team/robot_{i}/pose"),
                lambda smp, i=i: samples[i].append(
                    (smp.payload.to_bytes(), smp.attachment.to_bytes())
                ),
            )
            for i in range(n)
        ]
        subs.append(client.liveliness().declare_subscriber("@ros2_lv/**", on_token, history=True))
        try:
            done.wait(LIMIT_S)
        finally:
            for sub in subs:
                sub.undeclare()
            client.close()

    _launch_beside(opts, listen)

    # The pose samples.
    truth = simulate(s, "aoc", None)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    for i in range(n):
        assert len(samples[i]) >= 10
        for data, attachment in samples[i]:
            msg = typestore.deserialize_cdr(data, "geometry_msgs/msg/PoseStamped")
            assert msg.header.frame_id == "anchor"
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            k = round(stamp / s.dt)
            assert stamp == pytest.approx(k * s.dt, abs=1e-9) and 0 <= k < 15
            p = msg.pose.position
            np.testing.assert_allclose([p.x, p.y], truth.positions[k, i], rtol=0, atol=1e-9)
            q = msg.pose.orientation
            assert (q.x, q.y, p.z) == (0.0, 0.0, 0.0)
            heading = 2.0 * math.atan2(q.z, q.w)
            assert math.remainder(heading - truth.headings[k, i], 2 * math.pi) == pytest.approx(
                0.0, abs=1e-9
            )
            seq, _, gid = ros.decode_rmw_attachment(attachment)
            assert seq == k + 1 and len(gid) == ros.RMW_GID_SIZE

    # The liveliness tokens.
    nodes: dict[str, list[str]] = {}
    publishers: dict[str, list[str]] = {}
    for key in seen:
        parts = key.split("/")
        # admin space, domain, zid, node id, entity id, kind, enclave, namespace, node name
        # [, topic, type name, type hash, qos]
        assert parts[0] == "@ros2_lv" and parts[1] == "0" and all(parts), key
        assert parts[6] == "%" and parts[7] == "%anchorcov%team", key  # enclave, namespace
        if parts[5] == "NN":
            assert len(parts) == 9 and parts[3] == parts[4] == "0", key
            nodes[parts[8]] = parts
        else:
            assert parts[5] == "MP" and len(parts) == 13, key
            assert (parts[3], parts[4]) == ("0", "1"), key  # its node's id, its own id
            publishers[parts[8]] = parts
    names = {f"robot_{i}" for i in range(n)}
    assert set(nodes) == names and set(publishers) == names
    for name in names:
        pub = publishers[name]
        assert pub[2] == nodes[name][2]  # one robot process, one Zenoh session
        assert pub[9].replace("%", "/") == f"/anchorcov/team/{name}/pose"
        assert pub[10] == ros.POSE_STAMPED_TYPE_NAME
        assert pub[11] == ros.POSE_STAMPED_TYPE_HASH
        assert pub[12] == "::,10:,:,:,,"  # the ROS default: reliable, volatile, keep last 10
        # The data key the same robot publishes its samples on (the topic's key).
        assert ros.ros_topic_key(pub[9].replace("%", "/")) == (
            f"0/anchorcov/team/{name}/pose/{pub[10]}/{pub[11]}"
        )
    assert len({nodes[name][2] for name in names}) == n  # a session per robot


def test_a_zenoh_config_file_is_read_and_the_options_win(tmp_path: Path) -> None:
    """What TLS or access control would go through: a JSON5 file, explicit options on top."""
    from anchorcov.runtime.session import session_config

    conf = tmp_path / "zenoh.json5"
    conf.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:9"] },'
        " transport: { unicast: { max_links: 3 } } }"
    )
    config = session_config("peer", listen=["tcp/127.0.0.1:0"], config_file=conf)
    assert json.loads(config.get_json("mode")) == "peer"  # the option wins over the file
    assert json.loads(config.get_json("transport/unicast/max_links")) == 3  # the file's own
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    with pytest.raises(ValueError, match="not a regular file"):
        session_config(config_file=tmp_path / "missing.json5")
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ValueError, match="zenoh config"):
        session_config(config_file=bad)
    with pytest.raises(ValueError, match="not an endpoint"):
        session_config(listen=["127.0.0.1:7447"])

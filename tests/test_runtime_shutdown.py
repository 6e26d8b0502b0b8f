"""How the runtime's processes end, and who counts as present (issue 13, groups 2-4).

SIGTERM and SIGINT end ``launch``, ``world`` and ``robot`` and every child with one line and
exit 143 / 130; a killed launcher (its pipes broken) leaves no process behind; a liveliness token
nobody backs with (authenticated) hellos neither starts the world nor stalls it; a key file is
checked; every numeric option is range-checked before anything starts.

Every process here is started by the test on 127.0.0.1 only (explicit loopback endpoints), and
killed in ``finally`` whatever happens. Bounds are generous (a loaded 2-core machine): they
check that things end, not how fast; the times measured are printed (``pytest -s``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from anchorcov.experiments import load_scenario
from anchorcov.runtime import wire
from anchorcov.runtime.launch import LaunchOptions, free_port, launch
from anchorcov.runtime.session import TeamKeys, exposed_endpoints, open_session, session_config

#: The most any one wait here may take (start-up compiles kernels on a loaded machine).
LIMIT_S = 300.0
#: The most the processes may take to be gone after a signal (the target is 2 s).
GONE_S = 20.0
KEY = b"a-team-key-for-the-shutdown-tests"


# -- processes ---------------------------------------------------------------------------------


def _spawn(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "anchorcov", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def _children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            if ppid == pid:
                out.append(int(entry))
    return out


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid``: a launch's fork server and the world and robots it forked."""
    found, todo = [], [pid]
    while todo:
        below = _children(todo.pop())
        found += below
        todo += below
    return found


def _wait_gone(pids: list[int], timeout: float) -> float | None:
    """Seconds until every pid is gone, or None if one outlives ``timeout``."""
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        if not any(_alive(p) for p in pids):
            return time.monotonic() - start
        time.sleep(0.02)
    return None


def _kill_all(procs: list[subprocess.Popen[str]], pids: list[int]) -> None:
    for pid in pids:
        if _alive(pid):
            try:
                os.killpg(pid, signal.SIGKILL)
            except OSError:
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass
    for p in procs:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except OSError:
                pass
        try:
            p.communicate(timeout=10)
        except (subprocess.TimeoutExpired, ValueError):
            pass


class _Lines:
    """A process's stderr, read on a thread, line by line."""

    def __init__(self, stream: Any) -> None:
        self.lines: list[str] = []
        self._cv = threading.Condition()
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream: Any) -> None:
        for line in stream:
            with self._cv:
                self.lines.append(line.rstrip("\n"))
                self._cv.notify_all()

    def wait_for(self, needle: str, timeout: float) -> str | None:
        deadline = time.monotonic() + timeout
        with self._cv:
            while True:
                for line in self.lines:
                    if needle in line:
                        return line
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cv.wait(min(left, 0.2))

    def done(self, timeout: float = 10.0) -> list[str]:
        self._thread.join(timeout)
        return list(self.lines)


def _client(port: int) -> Any:
    return open_session(
        session_config("client", connect=[f"tcp/127.0.0.1:{port}"], connect_timeout=LIMIT_S)
    )


def _wait_stepping(port: int, robot: int = 0, timeout: float = LIMIT_S, count: int = 1) -> None:
    """Until the world on ``port`` has sent robot ``robot`` ``count`` observations (it is
    stepping; with ``count`` ≥ 3 the robot has finished a whole step: the world sends a step's
    observation only once it has the previous step's command)."""
    seen = threading.Event()
    heard = [0]

    def on_obs(_: object) -> None:
        heard[0] += 1
        if heard[0] >= count:
            seen.set()

    client = _client(port)
    sub = client.declare_subscriber(TeamKeys("team").obs(robot), on_obs)
    try:
        assert seen.wait(timeout), f"the world did not send {count} observation(s)"
    finally:
        sub.undeclare()
        client.close()


@pytest.fixture(scope="module", autouse=True)
def _compiled_kernels() -> None:
    """Compile what the processes run once, into the shared cache, before several processes
    would each compile it at once."""
    from anchorcov.experiments import simulate

    s = load_scenario("small", ["steps=2", "robots.count=3"])
    simulate(s, "aoc", 0, batched=False)


# -- group 2: signals and broken pipes -----------------------------------------------------------


@pytest.mark.parametrize(
    ("signum", "status", "word"),
    [
        (signal.SIGTERM, 143, "terminated"),
        (signal.SIGINT, 130, "interrupted"),
        (signal.SIGKILL, -9, None),  # the launcher gone at once: its children's pipes break
    ],
)
def test_a_signal_to_a_stepping_launch_ends_it_and_every_child(
    signum: int, status: int, word: str | None
) -> None:
    launcher = _spawn("launch", "small", "--set", "steps=100000", "--robots", "2")
    procs, pids = [launcher], [launcher.pid]
    try:
        err = _Lines(launcher.stderr)
        assert err.wait_for("router listens on", LIMIT_S), err.lines
        port = int(err.wait_for("router listens on", 1).rsplit(":", 1)[1])
        _wait_stepping(port)
        children = _descendants(launcher.pid)
        assert len(children) == 4, children  # the fork server, the world and 2 robots
        pids += children
        sent = time.monotonic()
        launcher.send_signal(signum)
        gone = _wait_gone(pids, GONE_S)
        print(f"\n{signal.Signals(signum).name}: launcher and children gone after {gone} s")
        assert gone is not None, [p for p in pids if _alive(p)]
        assert launcher.wait(timeout=5) == status
        lines = err.done()
        if word is not None:
            assert lines[-1] == f"anchorcov: {word}", lines
            assert not any("Traceback" in line for line in lines), lines
            assert time.monotonic() - sent < GONE_S
    finally:
        _kill_all(procs, pids)


def test_a_signal_during_start_up_ends_the_launch_and_every_child() -> None:
    launcher = _spawn("launch", "small", "--set", "steps=100000", "--robots", "2")
    procs, pids = [launcher], [launcher.pid]
    try:
        err = _Lines(launcher.stderr)
        assert err.wait_for("router listens on", LIMIT_S)
        deadline = time.monotonic() + LIMIT_S
        while len(_descendants(launcher.pid)) < 4 and time.monotonic() < deadline:
            time.sleep(0.05)
        pids += _descendants(launcher.pid)
        assert len(pids) == 5  # the launcher, its fork server, the world and 2 robots
        time.sleep(1.0)  # the children importing, compiling, connecting
        launcher.send_signal(signal.SIGTERM)
        gone = _wait_gone(pids, GONE_S)
        print(f"\nSIGTERM at start-up: all gone after {gone} s")
        assert gone is not None, [p for p in pids if _alive(p)]
        assert launcher.wait(timeout=5) == 143
        lines = err.done()
        assert lines[-1] == "anchorcov: terminated", lines
        assert not any("Traceback" in line for line in lines), lines
    finally:
        _kill_all(procs, pids)


def test_a_world_and_a_robot_each_end_on_sigterm_with_one_line() -> None:
    port = free_port()
    common = ["--scenario", "small", "--set", "steps=100000", "--set", "robots.count=1"]
    world = _spawn("world", *common, "--listen", f"tcp/127.0.0.1:{port}", "--json")
    robot = _spawn(
        "robot", *common, "--id", "0", "--mode", "client", "--connect", f"tcp/127.0.0.1:{port}"
    )
    procs = [world, robot]
    try:
        world_err, robot_err = _Lines(world.stderr), _Lines(robot.stderr)
        # Three observations: the robot has finished a step, so its report has one to count
        # (one observation raced its first step on a busy machine).
        _wait_stepping(port, count=3)
        robot.send_signal(signal.SIGTERM)
        assert _wait_gone([robot.pid], GONE_S) is not None
        # Its stdout only: communicate() would read stderr too, racing robot_err for the line.
        robot.wait(timeout=10)
        out = robot.stdout.read()
        assert robot.returncode == 143
        assert robot_err.done() == ["anchorcov: terminated"]
        report = json.loads(out.strip().splitlines()[-1])  # its report, still
        assert report["robot"] == 0 and report["steps"] > 0
        # The world goes on without it (its token vanished), until its own SIGTERM.
        assert world_err.wait_for("world: robot 0 is gone", 30), world_err.lines
        world.send_signal(signal.SIGTERM)
        gone = _wait_gone([world.pid], GONE_S)
        print(f"\nSIGTERM to the world: gone after {gone} s")
        assert gone is not None
        assert world.wait(timeout=5) == 143
        lines = world_err.done()
        assert lines[-1] == "anchorcov: terminated", lines
        assert not any("Traceback" in line for line in lines)
    finally:
        _kill_all(procs, [])


def test_a_robot_whose_world_vanished_stops_and_reports() -> None:
    """SIGKILL to the world (it hosts the router): the robot sees the world's token go and ends
    on its own, report printed, exit 0."""
    port = free_port()
    common = ["--scenario", "small", "--set", "steps=100000", "--set", "robots.count=1"]
    world = _spawn("world", *common, "--listen", f"tcp/127.0.0.1:{port}")
    robot = _spawn(
        "robot", *common, "--id", "0", "--mode", "client", "--connect", f"tcp/127.0.0.1:{port}"
    )
    try:
        _Lines(world.stderr)
        _wait_stepping(port)
        os.kill(world.pid, signal.SIGKILL)
        gone = _wait_gone([robot.pid], GONE_S)
        print(f"\nworld killed: the robot ended after {gone} s")
        assert gone is not None
        out, _ = robot.communicate(timeout=10)
        assert robot.returncode == 0
        assert json.loads(out.strip().splitlines()[-1])["robot"] == 0
    finally:
        _kill_all([world, robot], [])


def test_a_phantom_world_token_does_not_keep_a_robot_waiting(tmp_path: Path) -> None:
    """The router is this test's own session, which also holds a keyless token on the world's
    key; the keyed world (a client of it) is killed. The robot stops once the world's
    authenticated hellos stop (its ``--world-silence``, 2 s), not after its 60 s observation
    timeout."""
    key = tmp_path / "team.key"
    key.write_bytes(KEY)
    key.chmod(0o600)
    port = free_port()
    router = open_session(session_config("router", listen=[f"tcp/127.0.0.1:{port}"]))
    phantom = router.liveliness().declare_token(TeamKeys("team").alive_world)
    common = ["--scenario", "small", "--set", "steps=100000", "--set", "robots.count=1"]
    common += ["--key-file", str(key), "--run-id", "r1", "--mode", "client"]
    world = _spawn("world", *common, "--connect", f"tcp/127.0.0.1:{port}")
    # A short world silence (the option's floor is 1 s): the 10 s default adds nothing here.
    robot = _spawn(
        "robot", *common, "--id", "0", "--connect", f"tcp/127.0.0.1:{port}", "--world-silence", "2"
    )
    try:
        _Lines(world.stderr)
        robot_err = _Lines(robot.stderr)
        _wait_stepping(port)
        os.kill(world.pid, signal.SIGKILL)
        gone = _wait_gone([robot.pid], 45.0)
        print(f"\nworld killed, its token held by a phantom: the robot ended after {gone} s")
        assert gone is not None
        assert robot.wait(timeout=10) == 0
        assert "robot 0: no hello from the world for 2 s" in robot_err.done()
    finally:
        _kill_all([world, robot], [])
        phantom.undeclare()
        router.close()


# -- group 3: presence needs (authenticated) hellos ------------------------------------------------


@pytest.fixture
def phantom_world() -> Iterator[tuple[Any, list[str], int]]:
    """A keyed world in this process on a loopback port, its log lines, its port."""
    from anchorcov.runtime.world import WorldNode, WorldOptions

    port = free_port()
    lines: list[str] = []
    opts = WorldOptions(
        scenario=load_scenario("small", ["steps=5"]),
        key=KEY,
        run_id="r1",
        listen=[f"tcp/127.0.0.1:{port}"],
        startup_timeout=6.0,
        silence_timeout=1.5,
    )
    node = WorldNode(opts, log=lines.append)
    try:
        yield node, lines, port
    finally:
        node.close()


def test_keyless_liveliness_tokens_do_not_start_a_keyed_world(phantom_world) -> None:
    from anchorcov.sim import SimulationError

    node, lines, port = phantom_world
    keys = TeamKeys("team")
    phantom = _client(port)
    tokens = [phantom.liveliness().declare_token(keys.alive(i)) for i in range(4)]
    steps: list[int] = []
    # Hellos it cannot tag, and one genuine hello for robot 0 (as recorded from the wire)
    # replayed over and over: a copy proves nothing, so robot 0 is lost again.
    genuine = wire.encode_hello(0, 77, 1, wire.TeamKey(KEY, "team", "r1"))
    stop = threading.Event()

    def forge() -> None:
        seq = 0
        while not stop.wait(0.05):
            seq += 1
            for i in range(4):
                phantom.put(keys.hello(i), wire.encode_hello(i, 5, seq, None))
            phantom.put(keys.hello(0), genuine)

    forger = threading.Thread(target=forge, daemon=True)
    forger.start()
    try:
        with pytest.raises(SimulationError, match=r"did not come up.*liveliness token, no hello"):
            node.run(progress=steps.append)
    finally:
        stop.set()
        forger.join(5)
        for token in tokens:
            token.undeclare()
        phantom.close()
    assert steps == []  # never stepped
    assert node.rejected["token"] == 4  # each phantom token counted once
    assert node.rejected["untagged"] > 0 and node.rejected["stale"] > 0
    assert "world: robot 0 is lost: no hello or command for 1.5 s" in lines
    assert any("robot 3's liveliness token is ignored" in line for line in lines), lines


def test_a_phantom_token_after_a_kill_does_not_stall_the_world(tmp_path: Path) -> None:
    """A keyless process holds robot 2's token from the start (Zenoh merges it with the real
    one); robot 2 is killed at step 10. The world declares it lost for want of hellos within
    seconds and goes on, and the survivors take every step."""
    key = tmp_path / "team.key"
    key.write_bytes(KEY)
    key.chmod(0o600)
    overrides = ["steps=40", "robots.count=3"]
    opts = LaunchOptions(
        scenario="small",
        overrides=overrides,
        robots=load_scenario("small", overrides).robots.count,
        kills=[(2, 10)],
        key_file=str(key),
        timeout=LIMIT_S,
        port=free_port(),
        # The waits the kill's step costs, shortened (their defaults are 5 s each).
        round_timeout=1.0,
        silence_timeout=1.5,
    )
    result: dict[str, Any] = {}
    done = threading.Event()

    def team() -> None:
        try:
            result["out"] = launch(opts)
        except BaseException as exc:  # raised below
            result["error"] = exc
        finally:
            done.set()

    runner = threading.Thread(target=team)
    runner.start()
    try:
        phantom = _client(opts.port or 0)
        token = phantom.liveliness().declare_token(TeamKeys("team").alive(2))
        try:
            done.wait(LIMIT_S)
        finally:
            token.undeclare()
            phantom.close()
    finally:
        runner.join(LIMIT_S)
    if "error" in result:
        raise result["error"]
    out = result["out"]
    assert out["steps"] == 40 and out["survivors"] == 2 and out["lost_robots"] == 1
    assert out["rejected_tokens"] >= 1  # the phantom, once robot 2 fell silent
    survivors = [r for r in out["robots"] if r["robot"] != 2]
    assert len(survivors) == 2
    for report in survivors:
        assert report["steps"] == 40
        # The kill's step costs about a round timeout (1 s here), never the world's 120 s.
        assert max(report["step_ms"]) < 60_000


# -- the key file and the options ------------------------------------------------------------------


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "anchorcov", *args], capture_output=True, text=True, timeout=LIMIT_S
    )


def test_a_key_file_readable_by_others_is_warned_about(tmp_path: Path, cli_here) -> None:
    key = tmp_path / "team.key"
    key.write_bytes(KEY)
    key.chmod(0o644)
    out = _cli("launch", "small", "--key-file", str(key), "--kill", "9@5")  # refused after
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 2, out.stderr
    assert lines[0] == (
        f"anchorcov: warning: permissions 0644 for '{key}' are too open: the team key must "
        "be readable by its owner only (chmod 600)"
    )
    key.chmod(0o600)
    # The same refusal without the warning (in this process: the child above showed the rest).
    out = cli_here("launch", "small", "--key-file", str(key), "--kill", "9@5")
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr


@pytest.mark.parametrize("content", [b"", b"\n", b"short-key\n"])
@pytest.mark.parametrize("command", ["launch", "world", "robot"])
def test_an_empty_or_short_key_is_refused_in_one_line(
    tmp_path: Path, content: bytes, command: str, cli_here
) -> None:
    _short_key_refused(cli_here, tmp_path, content, command)


_KEYED = {
    "launch": ["launch", "small"],
    "world": ["world", "--scenario", "small", "--listen", "tcp/127.0.0.1:9"],
    "robot": ["robot", "--scenario", "small", "--id", "0", "--mode", "client"],
}


def _short_key_refused(run: Any, tmp_path: Path, content: bytes, command: str) -> None:
    key = tmp_path / f"{command}.key"
    key.write_bytes(content)
    key.chmod(0o600)
    out = run(*_KEYED[command], "--key-file", str(key))
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1, out.stderr
    assert "MIN_KEY_BYTES = 16" in lines[0] and str(key) in lines[0]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["launch", "small", "--timeout", "nan"], "--timeout: must be a number of seconds in (0,"),
        (["launch", "small", "--timeout", "-5"], "--timeout: must be a number of seconds in (0,"),
        (["launch", "small", "--timeout", "0"], "--timeout: must be a number of seconds in (0,"),
        (["launch", "small", "--timeout", "inf"], "--timeout: must be a number of seconds"),
        (["launch", "small", "--robots", "5000"], "--robots: must be an integer in [1, 64]"),
        (["launch", "small", "--robots", "0"], "--robots: must be an integer in [1, 64]"),
        (["launch", "small", "--set", "robots.count=200"], "--robots: launch starts a process"),
        (["launch", "small", "--drop", "nan"], "--drop: must be a probability in [0, 1]"),
        (["launch", "small", "--seed", "-1"], "--seed: must be an integer in [0, "),
        (["launch", "small", "--kill", "1@100000"], "--kill: step 100000 is not in [0, 299]"),
        (["launch", "small", "--kill", "1@5", "--restart", "1@400"], "--restart: step 400"),
        (["robot", "--scenario", "small", "--id", "-1"], "--id: must be an integer in [0, "),
        (["robot", "--scenario", "small", "--id", "4"], "--id: must be in [0, 3]"),
        (["robot", "--scenario", "small", "--id", "0", "--drop", "2"], "--drop: must be a"),
        (["world", "--scenario", "small", "--seed", "x"], "--seed: must be an integer in [0, "),
        (["world", "--scenario", "small", "--silence-timeout", "0.5"], "--silence-timeout: mu"),
        (["robot", "--scenario", "small", "--id", "0", "--world-silence", "nan"], "--world-si"),
        (["robot", "--scenario", "small", "--id", "0", "--round-timeout", "0"], "--round-tim"),
        (["launch", "small", "--silence-timeout", "inf"], "in [1, 604800] (at least four"),
        (["launch", "small", "--round-timeout", "-1"], "must be a number of seconds in [0.2, "),
        (["launch", "small", "--step-period", "-0.1"], "--step-period: must be a number of sec"),
        (["world", "--scenario", "small", "--step-period", "nan"], "seconds in [0, 60]"),
        (["launch", "small", "--step-period", "61"], "seconds in [0, 60]"),
    ],
)
def test_numeric_options_are_refused_before_anything_starts(
    args: list[str], needle: str, cli_here
) -> None:
    _refused_before_start(cli_here(*args), needle)


def _refused_before_start(out: subprocess.CompletedProcess[str], needle: str) -> None:
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1, out.stderr
    assert needle in lines[0], lines[0]
    assert "router listens" not in out.stderr and "Traceback" not in out.stderr


def test_refusals_in_a_process_of_their_own(tmp_path: Path) -> None:
    """The key and option refusals above run in this process (``cli_here``); one of each kind
    for each command here runs as ``python -m anchorcov`` does: exit status 2, and nothing else
    on stderr."""
    _short_key_refused(_cli, tmp_path, b"", "world")
    _short_key_refused(_cli, tmp_path, b"\n", "robot")
    _short_key_refused(_cli, tmp_path, b"short-key\n", "launch")
    _refused_before_start(
        _cli("launch", "small", "--timeout", "nan"), "--timeout: must be a number of seconds in (0,"
    )
    _refused_before_start(
        _cli("robot", "--scenario", "small", "--id", "4"), "--id: must be in [0, 3]"
    )
    _refused_before_start(
        _cli("world", "--scenario", "small", "--seed", "x"), "--seed: must be an integer in [0, "
    )


def test_launch_refuses_bad_options_before_it_starts_anything() -> None:
    for bad in ({"timeout": float("nan")}, {"timeout": -5.0}, {"robots": 5000}, {"drop": 2.0}):
        opts = LaunchOptions(scenario="small", **{"robots": 4, **bad})  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="launch: "):
            launch(opts)


def test_a_node_listening_on_every_interface_says_so() -> None:
    """What the first log line of a bare ``world`` (router: Zenoh listens on ``tcp/[::]:7447``)
    or ``robot`` (peer: ``tcp/[::]:0``) names; ``launch``'s loopback endpoints name nothing."""
    assert exposed_endpoints(session_config("router"), "router") == ["tcp/[::]:7447"]
    assert exposed_endpoints(session_config("peer"), "peer") == ["tcp/[::]:0"]
    assert exposed_endpoints(session_config("client"), "client") == []
    wide = session_config("router", listen=["tcp/0.0.0.0:7447", "tcp/127.0.0.1:7448"])
    assert exposed_endpoints(wide, "router") == ["tcp/0.0.0.0:7447"]
    assert exposed_endpoints(session_config("peer", listen=["tcp/127.0.0.1:0"]), "peer") == []


@pytest.mark.parametrize(
    ("node", "signum", "status"),
    [("robot", signal.SIGTERM, 143), ("world", signal.SIGINT, 130)],
)
def test_a_client_with_no_router_ends_at_once_on_a_signal(node: str, signum: int, status: int):
    """A client whose router does not answer waits in Zenoh's native connect for about 30 s,
    where no signal handler runs; the session opens on a thread of its own, so the signal still
    ends the node at once with one line."""
    port = free_port()  # nothing listens there
    args = ["--scenario", "small", "--mode", "client", "--connect", f"tcp/127.0.0.1:{port}"]
    proc = _spawn(node, *args, *(["--id", "0"] if node == "robot" else []))
    try:
        time.sleep(3.0)  # well into the connect wait (the CLI itself starts in about a second)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signum)
        gone = _wait_gone([proc.pid], GONE_S)
        assert gone is not None, f"{node} still waiting {GONE_S} s after the signal"
        _, err = proc.communicate(timeout=10)
        assert proc.returncode == status, err
        lines = err.strip().splitlines()
        assert lines[-1] in ("anchorcov: terminated", "anchorcov: interrupted"), lines
        assert not any("Traceback" in line for line in lines), lines
    finally:
        _kill_all([proc], [])

"""The fork server of ``launch`` and ``fleet`` (``anchorcov.runtime.forkserver``): a forked child
is the process ``python -m anchorcov ARGS`` would be (output, exit status, signals, its own
session), the server ends its children when its launcher goes, and a launch without it runs
as before."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from anchorcov.experiments import load_scenario, simulate
from anchorcov.runtime import forkserver
from anchorcov.runtime.launch import LaunchOptions, _environment, _spawn, free_port, launch

LIMIT_S = 120.0


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except OSError:
        return False


def _gone_within(pid: int, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if not _alive(pid):
            return True
        time.sleep(0.02)
    return False


def _plain(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "anchorcov", *args],
        capture_output=True, text=True, env=_environment(), timeout=LIMIT_S, check=False,
    )  # fmt: skip


@pytest.fixture(scope="module")
def server() -> forkserver.ForkServer:
    started = forkserver.start(_environment())
    assert started is not None, "no fork server on Linux"
    yield started
    started.close()


def _waiting_robot() -> list[str]:
    """A robot whose router does not answer: it waits (in Zenoh's connect) until a signal."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    return ["robot", "--scenario", "small", "--id", "0", "--mode", "client", "--connect", endpoint]


@pytest.mark.parametrize(
    "args",
    [
        ["--version"],
        ["show", "small"],
        ["run", "small", "--set", "steps=3", "--trials", "1", "--json", "--quiet"],
        ["run", "small", "--set", "steps=-1"],  # a refusal: one line, status 2
        ["no-such-command"],
        ["robot", "--scenario", "small", "--id", "9"],  # out of range: refused before Zenoh
    ],
)
def test_a_forked_command_prints_and_exits_as_a_new_interpreter_would(
    server: forkserver.ForkServer, args: list[str]
) -> None:
    child = server.spawn(args)
    out, err = child.stdout.read(), child.stderr.read()
    status = child.wait(timeout=LIMIT_S)
    plain = _plain(*args)
    assert (status, out, err) == (plain.returncode, plain.stdout, plain.stderr)
    assert child.poll() == status and child.returncode == status


def test_a_forked_child_has_its_own_session_and_the_servers_parent(
    server: forkserver.ForkServer,
) -> None:
    child = server.spawn(_waiting_robot())
    try:
        assert os.getsid(child.pid) == child.pid  # its own session (a terminal's Ctrl-C: ours)
        assert os.getpgid(child.pid) == child.pid  # so killpg(pid) reaches it and only it
        with open(f"/proc/{child.pid}/stat") as f:
            assert int(f.read().rsplit(")", 1)[1].split()[1]) == server.pid
        assert child.poll() is None
        with pytest.raises(subprocess.TimeoutExpired):
            child.wait(timeout=0.2)
    finally:
        os.killpg(child.pid, signal.SIGKILL)
    assert child.wait(timeout=10) == -signal.SIGKILL  # Popen's convention for a signal


@pytest.mark.parametrize(
    ("signum", "status", "word"),
    [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")],
)
def test_a_signal_ends_a_forked_child_with_its_one_line(
    server: forkserver.ForkServer, signum: int, status: int, word: str
) -> None:
    child = server.spawn(_waiting_robot())
    time.sleep(1.5)  # past start-up, into the connect wait
    assert child.poll() is None
    child.send_signal(signum)
    assert child.wait(timeout=10) == status
    lines = child.stderr.read().strip().splitlines()
    assert lines[-1] == f"anchorcov: {word}", lines
    assert not any("Traceback" in line for line in lines), lines


def test_a_closed_server_ends_its_children() -> None:
    started = forkserver.start(_environment())
    assert started is not None
    child = started.spawn(_waiting_robot())
    started.close()
    assert _gone_within(child.pid, forkserver.GRACE_S + 5.0)
    assert not _alive(started.pid)
    assert child.poll() is not None  # its end is known, though the server is gone


def test_a_killed_launcher_leaves_no_child(tmp_path: Path) -> None:
    """The server sees its socket close when the launcher dies, and ends what it forked."""
    code = (
        "import sys, time\n"
        "from anchorcov.runtime import forkserver\n"
        "from anchorcov.runtime.launch import _environment\n"
        "server = forkserver.start(_environment())\n"
        f"child = server.spawn({_waiting_robot()!r})\n"
        "print(server.pid, child.pid, flush=True)\n"
        "time.sleep(600)\n"
    )
    launcher = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        server_pid, child_pid = map(int, launcher.stdout.readline().split())
        assert _alive(child_pid)
        launcher.kill()
        launcher.wait(timeout=10)
        assert _gone_within(child_pid, forkserver.GRACE_S + 5.0)
        assert _gone_within(server_pid, 5.0)
    finally:
        if launcher.poll() is None:
            launcher.kill()


def test_a_server_that_cannot_import_refuses_and_the_launch_starts_plain_processes(
    tmp_path: Path,
) -> None:
    broken = tmp_path / "zenoh.py"
    broken.write_text("raise ImportError('no zenoh on this machine')\n")
    path = os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])
    env = dict(_environment(), PYTHONPATH=path)
    started = forkserver.start(env)
    assert started is not None
    try:
        with pytest.raises(forkserver.ForkServerError, match="no zenoh on this machine"):
            started.spawn(["--version"])
        child = _spawn(["--version"], started)  # the launcher's fallback: a new interpreter
        assert isinstance(child, subprocess.Popen)
        assert child.wait(timeout=LIMIT_S) == 0
        child.stdout.close()
        child.stderr.close()
    finally:
        started.close()


def test_a_launch_without_the_fork_server_is_the_same_run() -> None:
    overrides = ["steps=12", "robots.count=3"]
    results = [
        launch(LaunchOptions(scenario="small", overrides=overrides, robots=3, timeout=LIMIT_S,
                             fork_server=forking))
        for forking in (False, True)
    ]  # fmt: skip
    reference = simulate(load_scenario("small", overrides), "aoc", None).summary()
    for out in results:
        got, want = np.array(out["final_positions"]), np.array(reference["final_positions"])
        assert np.abs(got - want).max() <= 1e-9
        assert out["total_rounds"] == reference["total_rounds"]
        assert len(out["robots"]) == 3
    plain, forked = results
    assert plain["final_positions"] == forked["final_positions"]


def test_a_second_launch_forks_from_the_kept_server_and_runs_the_same(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A launch that ended cleanly leaves its server for the next launch of this process with
    the same environment: no second server's imports, the same run, no child left running.
    The next test's name (pytest's PYTEST_CURRENT_TEST) is not another environment."""
    opts = LaunchOptions(scenario="small", overrides=["steps=8", "robots.count=2"], robots=2,
                         timeout=LIMIT_S)  # fmt: skip
    first = launch(opts)
    kept = forkserver._kept
    assert kept is not None and kept.alive() and kept.running() == []
    monkeypatch.setenv("PYTEST_CURRENT_TEST", "tests/test_other.py::test_next (call)")
    second = launch(opts)
    assert forkserver._kept is kept  # the same process served the second launch
    assert first["final_positions"] == second["final_positions"]
    assert first["run_id"] != second["run_id"]


def test_another_environment_gets_its_own_server_and_the_kept_one_is_closed() -> None:
    env = _environment()
    a = forkserver.acquire(env)
    assert a is not None
    forkserver.release(a)
    assert forkserver._kept is a and forkserver.acquire(env) is a  # taken again, not new
    b = forkserver.acquire(dict(env, ANCHORCOV_TEST_ENVIRONMENT="b"))
    assert b is not None and b is not a and b.pid != a.pid
    forkserver.release(a)
    forkserver.release(b)  # b replaces a, which is closed
    assert forkserver._kept is b
    assert _gone_within(a.pid, 10.0)
    c = forkserver.acquire(env)
    assert c is not None and c is not b  # b's environment is another
    forkserver.release(c)


def test_the_per_request_variables_are_the_launchers_at_each_request(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A variable of :data:`PER_REQUEST_ENV` is left out of the kept server's environment and
    sent with each request: the child sees the launcher's value of that moment. Here COLUMNS,
    which the help's line width follows, stands in for pytest's PYTEST_CURRENT_TEST."""
    monkeypatch.setattr(forkserver, "PER_REQUEST_ENV", ("COLUMNS",))
    monkeypatch.setenv("COLUMNS", "60")
    server = forkserver.acquire(_environment())
    assert server is not None
    forkserver.release(server)
    monkeypatch.setenv("COLUMNS", "140")
    assert forkserver.acquire(_environment()) is server
    try:
        helps = []
        for columns in ("60", "140"):
            monkeypatch.setenv("COLUMNS", columns)
            child = server.spawn(["run", "--help"])
            out = child.stdout.read()
            assert child.wait(timeout=LIMIT_S) == 0
            assert out == _plain("run", "--help").stdout
            helps.append(out)
        assert helps[0] != helps[1]  # the width did reach the child
    finally:
        forkserver.release(server)


def test_a_server_with_a_child_still_running_is_closed_not_kept() -> None:
    server = forkserver.acquire(dict(_environment(), ANCHORCOV_TEST_ENVIRONMENT="running"))
    assert server is not None
    child = server.spawn(_waiting_robot())
    forkserver.release(server)  # the child still runs: kept, it would outlive its launch
    assert forkserver._kept is not server
    assert _gone_within(child.pid, forkserver.GRACE_S + 5.0)
    assert _gone_within(server.pid, 10.0)


def test_a_launch_that_fails_closes_its_server(monkeypatch: pytest.MonkeyPatch) -> None:
    """A launch that ends by an error gives its server back closed: whatever it forked ends."""
    used: list[forkserver.ForkServer] = []
    acquire = forkserver.acquire

    def spy(env: dict[str, str], warm: Any = None) -> forkserver.ForkServer | None:
        server = acquire(env, warm)
        if server is not None:
            used.append(server)
        return server

    monkeypatch.setattr(forkserver, "acquire", spy)
    opts = LaunchOptions(scenario="small", overrides=["steps=100000"], robots=2, timeout=3.0)
    with pytest.raises(RuntimeError, match="did not finish within 3 s"):
        launch(opts)
    (server,) = used
    assert forkserver._kept is not server
    assert _gone_within(server.pid, 10.0)


def test_a_forked_child_runs_in_the_launchers_directory(
    server: forkserver.ForkServer, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The server started elsewhere; a relative path in the arguments is the launcher's."""
    small = resources.files("anchorcov.experiments").joinpath("scenarios", "small.toml")
    (tmp_path / "mine.toml").write_text(small.read_text(encoding="utf-8"), encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    child = server.spawn(["show", "mine.toml"])
    out, err = child.stdout.read(), child.stderr.read()
    assert child.wait(timeout=LIMIT_S) == 0, err
    assert out == _plain("show", "mine.toml").stdout


def test_a_forked_copy_of_the_launcher_forgets_the_kept_server() -> None:
    """A process forked from the launcher (a pool worker) must not share its server's socket:
    it starts its own; the parent's stays alive and kept."""
    server = forkserver.acquire(_environment())
    assert server is not None
    forkserver.release(server)
    pid = os.fork()
    if pid == 0:
        os._exit(0 if forkserver._kept is None else 1)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
    assert forkserver._kept is server and server.alive()


def test_the_kept_server_ends_with_its_process() -> None:
    code = (
        "from anchorcov.runtime import forkserver\n"
        "from anchorcov.runtime.launch import _environment\n"
        "server = forkserver.acquire(_environment())\n"
        "forkserver.release(server)\n"
        "print(server.pid, flush=True)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=LIMIT_S, check=True)  # fmt: skip
    assert _gone_within(int(done.stdout), 5.0)


def test_a_pid_that_comes_round_again_is_a_running_child() -> None:
    """An earlier child's exit status is not the next child's that gets the same pid."""
    server = forkserver.start(_environment())
    assert server is not None
    try:
        server._take({"exit": 4242, "status": 0})
        assert server._status(4242) == 0
        server._take({"pid": 4242})
        assert server._status(4242) is None
    finally:
        server._pids.clear()
        server.close()


_THREADS_CHILD = """
import os, sys
from anchorcov import _jitcache

_jitcache.start_threads_after_fork()  # what the fork server does before its imports
import anchorcov.geometry  # noqa: F401 - prepares the cache
import numba.np.ufunc.parallel as layer
import numpy as np
from numba import njit, prange

assert not layer._is_initialized, "the server started numba's threads"


@njit(parallel=True, cache=False)
def total(x):
    s = 0.0
    for i in prange(x.shape[0]):
        s += x[i]
    return s


pid = os.fork()
if pid == 0:
    _jitcache.start_parallel_runtime()  # what each forked child does
    ok = layer._is_initialized and total(np.arange(1000.0)) == 499500.0
    os._exit(0 if ok else 1)
_, status = os.waitpid(pid, 0)
print(os.waitstatus_to_exitcode(status))
"""


def test_numbas_threads_start_in_each_forked_child_not_in_the_server() -> None:
    """numba's threading layer does not survive a fork: the server never starts it, and a
    forked child that starts it runs a threaded kernel (here: a prange sum, 2 threads)."""
    env = dict(_environment(), NUMBA_NUM_THREADS="2")
    done = subprocess.run(
        [sys.executable, "-c", _THREADS_CHILD],
        capture_output=True, text=True, env=env, timeout=LIMIT_S, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["0"], (done.stdout, done.stderr[-2000:])


def _cache_loads(log_dir: Path) -> dict[str, int]:
    """Kernels each child of a launch loaded from numba's cache: ``NUMBA_DEBUG_CACHE`` prints
    a line for each to the child's standard output, which the launch's log directory keeps."""
    return {f.stem: f.read_text().count("data loaded") for f in sorted(log_dir.glob("*.out"))}


def test_a_warmed_server_forks_a_world_and_robots_that_load_no_kernel(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Before its first fork a launch has its server run the scenario (``ForkServer.warm``):
    the world and every robot find the kernels they call in the server's memory and load none
    from the cache. Without the warm, each loads its own. (Each launch has an environment of
    its own, so neither takes a server kept by an earlier test.)"""
    monkeypatch.setenv("NUMBA_DEBUG_CACHE", "1")
    opts = {"scenario": "small", "overrides": ["steps=2", "robots.count=2"], "robots": 2,
            "timeout": LIMIT_S}  # fmt: skip
    monkeypatch.setenv("ANCHORCOV_TEST_ENVIRONMENT", "warmed")
    launch(LaunchOptions(**opts, log_dir=str(tmp_path / "warmed")))
    assert _cache_loads(tmp_path / "warmed") == {"robot0": 0, "robot1": 0, "world": 0}

    monkeypatch.setattr(forkserver.ForkServer, "warm", lambda self, *run: None)
    monkeypatch.setenv("ANCHORCOV_TEST_ENVIRONMENT", "not warmed")
    launch(LaunchOptions(**opts, log_dir=str(tmp_path / "cold")))
    cold = _cache_loads(tmp_path / "cold")
    assert sorted(cold) == ["robot0", "robot1", "world"] and min(cold.values()) > 0, cold


def test_a_warm_the_server_cannot_run_leaves_it_forking(server: forkserver.ForkServer) -> None:
    """A scenario the warm cannot load is the children's to report: the server answers the
    warm and forks as before; the same run's warm is not asked for again."""
    server.warm("no-such-scenario", [], "aoc")
    sent: list[bytes] = []

    class Counting:  # the server's socket, counting what the launcher sends
        def __init__(self, sock: Any) -> None:
            self.sock = sock

        def sendall(self, data: bytes) -> None:
            sent.append(data)
            self.sock.sendall(data)

        def __getattr__(self, name: str) -> Any:
            return getattr(self.sock, name)

    original = server._sock
    server._sock = Counting(original)  # type: ignore[assignment]
    try:
        server.warm("no-such-scenario", [], "aoc")  # warmed for that run already: not sent
        assert sent == []
    finally:
        server._sock = original
    child = server.spawn(["--version"])
    assert child.wait(timeout=LIMIT_S) == 0
    assert child.stdout.read().startswith("anchorcov ")
    child.stdout.close()
    child.stderr.close()


def test_a_failed_warm_gives_no_server_and_the_launch_plain_processes(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A warm that does not finish in time raises ``ForkServerError`` and kills the server (it
    would answer nothing else until its warm ended); a server that is gone raises it too.
    ``acquire`` then closes the server it would have given and gives None (the launch starts
    new interpreters)."""
    started = forkserver.start(_environment())
    assert started is not None
    monkeypatch.setattr(forkserver, "_WARM_TIMEOUT_S", 0.0)
    with pytest.raises(forkserver.ForkServerError, match="fork server: not warm in 0 s"):
        started.warm("small", [], "aoc")
    assert _gone_within(started.pid, 10.0)
    with pytest.raises(forkserver.ForkServerError, match=r"fork server: (exited|gone)"):
        started.warm("small", ["steps=3"], "aoc")
    started.close()

    closed: list[forkserver.ForkServer] = []

    def gone(self: forkserver.ForkServer, *run: Any) -> None:
        closed.append(self)
        raise forkserver.ForkServerError("fork server: exited")

    monkeypatch.setattr(forkserver.ForkServer, "warm", gone)
    env = dict(_environment(), ANCHORCOV_TEST_ENVIRONMENT="failed warm")
    assert forkserver.acquire(env, ("small", [], "aoc")) is None
    (server,) = closed
    assert _gone_within(server.pid, 10.0) and forkserver._kept is not server


def test_a_warm_that_started_numbas_threads_says_so() -> None:
    """The server must not fork once numba's threading layer runs in it (the threads would not
    be in the children): ``_warm`` says so, which the server then answers every request with.
    A small team's warm starts no thread (the server's own case: no failure)."""
    code = (
        "import os, sys\n"
        "from anchorcov import _jitcache\n"
        "from anchorcov.runtime import forkserver\n"
        "_jitcache.start_threads_after_fork()\n"
        "spec = {'scenario': 'small', 'overrides': [], 'method': 'aoc', 'cwd': os.getcwd()}\n"
        "print(forkserver._warm(spec))\n"
        "_jitcache.start_parallel_runtime()\n"
        "print(forkserver._warm(spec))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=_environment(),
        timeout=LIMIT_S, check=True,
    ).stdout.splitlines()  # fmt: skip
    assert out == ["None", "numba's threads started in the fork server, which cannot fork them"]


def test_a_server_that_can_no_longer_fork_after_its_warm_is_not_used() -> None:
    """A warm answered with a failure (the server would refuse every fork: ``_warm``'s guard)
    raises ``ForkServerError`` naming it, and the server's process is killed. The server here
    is this test's end of a socket, answering as ``_serve`` does, over a stand-in process."""
    ours, theirs = socket.socketpair()
    stand_in = subprocess.Popen(["sleep", "60"])
    client = forkserver.ForkServer(stand_in, ours)
    try:

        def answer() -> None:
            request = json.loads(theirs.makefile("rb").readline())
            assert set(request["warm"]) == {"scenario", "overrides", "method", "cwd"}
            theirs.sendall(b'{"warmed": true, "failure": "threads started"}\n')

        replier = threading.Thread(target=answer)
        replier.start()
        with pytest.raises(forkserver.ForkServerError, match="fork server: threads started"):
            client.warm("small", [], "aoc")
        replier.join(timeout=10)
        assert stand_in.wait(timeout=10) == -signal.SIGKILL
    finally:
        theirs.close()
        client.close(timeout=1.0)

"""A fork server for ``anchorcov launch`` and ``fleet``: the world and the robots (the nodes and
their drivers) forked from one process that has imported them already.

Each ``python -m anchorcov robot`` spends over a second of CPU before its first step, none of
it its own work: the interpreter imports NumPy, numba, pydantic, Zenoh and anchorcov, numba
builds its target context (its ``refresh``, the first time a kernel is loaded from the cache)
and rosbags its ROS 2 type store. A launch of 4 robots and a world paid that five times over;
on 2 cores that is seconds of wall time per launch, and a minute over the test suite's
launches. The fork server pays it once: a process (:func:`_serve`) imports everything a world
or a robot imports, then waits on a Unix socket; for each request it forks, and the child runs
``anchorcov ARGS`` exactly as a new ``python -m anchorcov ARGS`` would (:func:`_child`: its own
session, standard output and error on the pipes the launcher passed with the request, the
entry point's signal handling installed afresh, the same exit statuses). Forked children also
share the imported pages with the server until they write to them.

The launcher keeps the processes as :class:`Forked` handles with the part of
``subprocess.Popen``'s interface it uses (``pid``, ``stdout``, ``stderr``, ``poll``, ``wait``,
``returncode``: negative for a signal, as ``Popen``'s). The server reaps its children and sends
each exit status back. When the launcher closes the socket, or dies, the server ends whatever
children are left (SIGTERM, SIGKILL after :data:`GRACE_S`) and exits, so a killed launcher
leaves no robot behind.

Where no fork server can start (no ``os.fork`` or Unix sockets, the server failed to import),
:func:`start` returns None and the launcher starts plain processes, as before. The server is
started with the launcher's environment at that moment, so a child sees the environment a
plain process would have; each request carries the launcher's working directory, which the
child enters, and the few variables that change from call to call (:data:`PER_REQUEST_ENV`).

Before the first fork, a launch has the server run its scenario for two steps
(:meth:`ForkServer.warm`, :func:`_warm`): the kernels a world and a robot call are then loaded
from numba's cache, or on an empty cache compiled, once, in the server, and every child finds
them in memory. Measured on the 2-core VM (``launch small --set steps=20``): the world loaded 7
kernels from the cache and each robot 3 before, none after; a robot's first step took 130–180
ms before, 25–31 ms after; on an empty cache the launch took 21.3 s of CPU before, 19.4 s after.

A launch takes its server with :func:`acquire` and gives it back with :func:`release`: a
server whose launch ended cleanly, with no child of it still running, is kept for the next
launch of this process with the same environment (a script or a test session that launches
many teams pays the imports once, not once per launch); any other is closed, which ends what
it still runs. The kept server is closed when the process exits (and ends by itself if the
process dies: its socket reaches its end).
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time
from typing import IO, Any

__all__ = ["GRACE_S", "ForkServer", "ForkServerError", "Forked", "acquire", "release", "start"]

#: Seconds the server's children have to end after SIGTERM once the launcher has gone.
GRACE_S = 1.5
#: Seconds :meth:`ForkServer.spawn` waits for the server to fork (it imports first: a few
#: seconds on a loaded machine).
_SPAWN_TIMEOUT_S = 120.0
#: Seconds :meth:`ForkServer.warm` waits for the server's warm run: on an empty kernel cache it
#: compiles what the launch's processes would have compiled (a minute or two on a loaded
#: 2-core machine).
_WARM_TIMEOUT_S = 600.0
#: How often the server looks for children that ended (seconds between ``waitpid`` polls).
_REAP_PERIOD_S = 0.02
_MAX_MESSAGE = 1 << 16
#: Environment variables each request carries, which the child sets (or unsets) itself,
#: rather than being part of the environment a server is started and kept for: pytest sets
#: PYTEST_CURRENT_TEST to the running test's name, anew for every test of a session, and no
#: import reads it; a server keyed on it would serve one test only.
PER_REQUEST_ENV = ("PYTEST_CURRENT_TEST",)


class ForkServerError(RuntimeError):
    """The fork server failed to start a process, or is gone."""


class Forked:
    """A process the fork server started, seen as ``subprocess.Popen`` would show it."""

    def __init__(
        self, server: ForkServer, pid: int, args: list[str], stdout: IO[str], stderr: IO[str]
    ) -> None:
        self.pid = pid
        self.args = args
        self.stdout = stdout
        self.stderr = stderr
        self.returncode: int | None = None
        self._server = server

    def poll(self) -> int | None:
        """The exit status if the process has ended, else None (``Popen.poll``)."""
        if self.returncode is None:
            self.returncode = self._server._status(self.pid)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        """Wait for the end (``Popen.wait``: ``subprocess.TimeoutExpired`` after ``timeout``)."""
        if self.poll() is None:
            self.returncode = self._server._wait(self.pid, timeout, self.args)
        return self.returncode  # type: ignore[return-value]

    def send_signal(self, signum: int) -> None:
        if self.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signum)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def __repr__(self) -> str:
        return f"Forked(pid={self.pid}, returncode={self.returncode})"


class ForkServer:
    """The launcher's end of a fork server (see the module docstring); :func:`start` makes one."""

    def __init__(self, proc: subprocess.Popen[bytes], sock: socket.socket) -> None:
        self._proc = proc
        self._sock = sock
        self._lock = threading.Lock()  # one request at a time: a request, then its pid
        self._cv = threading.Condition()
        self._pids: list[int | str] = []  # the replies not taken yet (a pid, or an error)
        self._ended: dict[int, int] = {}  # pid → exit status (Popen's convention)
        self._gone = False  # the server's socket reached its end
        self._spawned: set[int] = set()  # every pid it forked for this process
        self._warmed: list[str | None] = []  # the warm replies not taken yet
        self._warm_runs: set[str] = set()  # the runs it warmed for (ForkServer.warm)
        self.key: tuple[tuple[str, str], ...] = ()  # the environment it runs in (acquire)
        self._reader = threading.Thread(target=self._read, name="forkserver", daemon=True)
        self._reader.start()

    # -- the server's messages, on a thread -------------------------------------------------

    def _read(self) -> None:
        buffer = b""
        try:
            while True:
                data = self._sock.recv(_MAX_MESSAGE)
                if not data:
                    break
                buffer += data
                *lines, buffer = buffer.split(b"\n")
                for line in lines:
                    self._take(json.loads(line))
        except (OSError, ValueError):
            pass
        with self._cv:
            self._gone = True
            self._cv.notify_all()

    def _take(self, message: dict[str, Any]) -> None:
        with self._cv:
            if "exit" in message:
                self._ended[int(message["exit"])] = int(message["status"])
            elif "warmed" in message:
                self._warmed.append(message.get("failure"))
            elif "pid" in message:
                pid = int(message["pid"])
                # A kept server lives through many launches: a pid can come round again, and
                # an earlier child's status under it is not this one's.
                self._ended.pop(pid, None)
                self._pids.append(pid)
            else:
                self._pids.append(str(message.get("error", "unknown error")))
            self._cv.notify_all()

    def _status(self, pid: int) -> int | None:
        with self._cv:
            return self._known(pid)

    def _known(self, pid: int) -> int | None:
        """``pid``'s exit status if known (the caller holds ``_cv``). A child whose server is
        gone has a new parent and its real status went with the server: 255 once it has ended,
        None while it runs."""
        status = self._ended.get(pid)
        if status is None and self._gone and not _exists(pid):
            status = self._ended[pid] = 255
        return status

    def _wait(self, pid: int, timeout: float | None, args: list[str]) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cv:
            while True:
                status = self._known(pid)
                if status is not None:
                    return status
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    raise subprocess.TimeoutExpired(args, timeout or 0.0)
                # A gone server's orphans are polled: nothing will notify their end.
                self._cv.wait(0.05 if self._gone else left)

    # -- the launcher's calls --------------------------------------------------------------

    def warm(self, scenario: str, overrides: list[str], method: str) -> None:
        """Have the server run scenario ``scenario`` (with ``overrides``) by ``method`` for two
        steps before it forks anything (:func:`_warm`), and wait for it: the kernels the
        launch's world and robots call are then in the server's memory, and in every child it
        forks. A scenario the warm cannot load is left to the children, which say what is
        wrong. A kept server warmed for the same run already is not asked again.

        Raises :class:`ForkServerError` if the server is gone, has not finished within
        :data:`_WARM_TIMEOUT_S` or can no longer fork (:func:`_warm`). A warm cut short (that,
        or Ctrl-C) kills the server: it has forked nothing since it was last idle, and it would
        answer nothing else until its warm ended (a minute or more of compiling on an empty
        cache), not even a close."""
        spec = {"scenario": scenario, "overrides": overrides, "method": method, "cwd": os.getcwd()}
        key = json.dumps(spec, sort_keys=True)
        if key in self._warm_runs:
            return
        with self._lock:
            try:
                self._sock.sendall(json.dumps({"warm": spec}).encode() + b"\n")
                failure = self._next(self._warmed, _WARM_TIMEOUT_S, "not warm")
                if failure is not None:  # it refuses every fork from now on
                    raise ForkServerError(f"fork server: {failure}")
            except BaseException as exc:
                with contextlib.suppress(OSError):
                    self._proc.kill()
                if isinstance(exc, OSError):
                    raise ForkServerError(f"fork server: gone ({exc})") from None
                raise
        self._warm_runs.add(key)

    def spawn(self, args: list[str]) -> Forked:
        """``anchorcov ARGS`` in a new process forked by the server, its standard output and
        error on new pipes (the handle's ``stdout`` and ``stderr``, text)."""
        out_r, out_w = os.pipe()
        err_r, err_w = os.pipe()
        try:
            with self._lock:
                own = {k: os.environ.get(k) for k in PER_REQUEST_ENV}
                request = json.dumps({"args": args, "cwd": os.getcwd(), "env": own}).encode()
                request += b"\n"
                try:
                    socket.send_fds(self._sock, [request], [out_w, err_w])
                except OSError as exc:
                    raise ForkServerError(f"fork server: gone ({exc})") from None
                finally:
                    os.close(out_w)
                    os.close(err_w)
                reply = self._reply()
        except BaseException:
            os.close(out_r)
            os.close(err_r)
            raise
        if isinstance(reply, str):
            os.close(out_r)
            os.close(err_r)
            raise ForkServerError(f"fork server: {reply}")
        self._spawned.add(reply)
        stdout = open(out_r, encoding="utf-8", errors="replace")
        stderr = open(err_r, encoding="utf-8", errors="replace")
        return Forked(self, reply, args, stdout, stderr)

    def _reply(self) -> int | str:
        return self._next(self._pids, _SPAWN_TIMEOUT_S, "did not answer")

    def _next(self, replies: list[Any], timeout: float, late: str) -> Any:
        """The first of ``replies`` (a list the reader fills), within ``timeout`` seconds, or
        :class:`ForkServerError`: the server is gone, or ``late`` in ``timeout`` s."""
        deadline = time.monotonic() + timeout
        with self._cv:
            while not replies:
                left = deadline - time.monotonic()
                if self._gone or left <= 0:
                    what = "exited" if self._gone else f"{late} in {timeout:g} s"
                    raise ForkServerError(f"fork server: {what}")
                self._cv.wait(left)
            return replies.pop(0)

    def alive(self) -> bool:
        """Whether the server still runs and answers (its socket has not reached its end)."""
        with self._cv:
            gone = self._gone
        return not gone and self._proc.poll() is None

    def running(self, wait: float = 0.0) -> list[int]:
        """The children it forked whose end it has not reported, after waiting up to ``wait``
        seconds for them (a child just killed is reaped within :data:`_REAP_PERIOD_S`)."""
        deadline = time.monotonic() + wait
        with self._cv:
            while True:
                left = [pid for pid in sorted(self._spawned) if self._known(pid) is None]
                self._spawned.intersection_update(left)  # the ended need no more looking at
                remaining = deadline - time.monotonic()
                if not left or remaining <= 0 or self._gone:
                    return left
                self._cv.wait(min(remaining, 0.05))

    def close(self, timeout: float = 10.0) -> None:
        """Close the socket: the server ends what it still runs and exits; wait for it."""
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_WR)
        try:
            self._proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(timeout=5)
        self._reader.join(timeout=1.0)
        self._sock.close()

    @property
    def pid(self) -> int:
        return self._proc.pid


def _exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # a process we may not signal holds the pid: counted as there
    return True


def start(env: dict[str, str] | None = None) -> ForkServer | None:
    """A fork server with environment ``env`` (default: this process's), or None where none
    can run here (no ``os.fork``, no Unix sockets)."""
    if not (hasattr(os, "fork") and hasattr(socket, "send_fds") and hasattr(socket, "AF_UNIX")):
        return None
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        proc = subprocess.Popen(
            [sys.executable, "-c", _SERVER_CODE, str(theirs.fileno())],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            pass_fds=(theirs.fileno(),),
            start_new_session=True,  # a Ctrl-C in the terminal is the launcher's alone
        )
    except OSError:
        ours.close()
        return None
    finally:
        theirs.close()
    return ForkServer(proc, ours)


# -- the server kept for the next launch ---------------------------------------------------------

#: Seconds :func:`release` waits for a launch's last children to be reported ended.
_RELEASE_WAIT_S = 1.0
_pool_lock = threading.Lock()
#: The server kept for the next launch, or None: at most one (each holds its imports in
#: memory), for the environment of the last launch that ended cleanly.
_kept: ForkServer | None = None


def acquire(
    env: dict[str, str], warm: tuple[str, list[str], str] | None = None
) -> ForkServer | None:
    """A fork server running in environment ``env``: the one kept from an earlier launch of
    this process with the same environment if it is still alive, else a new one (:func:`start`;
    None where none can run here). With ``warm`` (scenario, overrides, method), warmed for
    that run (:meth:`ForkServer.warm`); a server whose warm failed is closed, and None
    returned. Give it back with :func:`release`."""
    server = _acquire(env)
    if server is not None and warm is not None:
        try:
            server.warm(*warm)
        except ForkServerError:
            server.close(timeout=1.0)
            return None
        except BaseException:  # Ctrl-C while it warmed: the warm killed it
            server.close(timeout=1.0)
            raise
    return server


def _acquire(env: dict[str, str]) -> ForkServer | None:
    global _kept
    key = tuple(sorted((k, v) for k, v in env.items() if k not in PER_REQUEST_ENV))
    stale = None
    with _pool_lock:
        if _kept is not None and _kept.key == key and _kept.alive():
            server, _kept = _kept, None
            return server
        if _kept is not None and _kept.key == key:  # dead: a new one replaces it
            stale, _kept = _kept, None
    if stale is not None:
        stale.close(timeout=1.0)
    server = start(env)
    if server is not None:
        server.key = key
    return server


def release(server: ForkServer | None, reuse: bool = True) -> None:
    """Give back a server from :func:`acquire`. It is kept for the next launch if ``reuse``
    (the launch ended cleanly), it is alive and none of its children is still running after
    :data:`_RELEASE_WAIT_S`; otherwise it is closed, which ends whatever it still runs. A kept
    server replaces the one kept before (closed), and is closed at exit."""
    global _kept
    if server is None:
        return
    if not (reuse and server.alive() and not server.running(wait=_RELEASE_WAIT_S)):
        server.close()
        return
    with _pool_lock:
        old, _kept = _kept, server
    if old is not None and old is not server:
        old.close()


def _close_kept() -> None:
    global _kept
    with _pool_lock:
        server, _kept = _kept, None
    if server is not None:
        server.close(timeout=5.0)


def _forget_kept() -> None:
    """In a forked copy of this process: the kept server is the parent's (its socket too), so
    this copy forgets it, without closing it."""
    global _kept, _pool_lock
    _kept = None
    _pool_lock = threading.Lock()


atexit.register(_close_kept)  # nothing to do unless a server is kept
if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_kept)


# -- the server ----------------------------------------------------------------------------------

# `python -c`: no __main__ module of anchorcov's is imported, and sys.argv[1] is the socket.
_SERVER_CODE = "from anchorcov.runtime.forkserver import _serve; _serve()"


def _preload() -> None:
    """Import what a world, a robot, a node and a driver import, and what the first cached
    kernel costs."""
    from .. import _jitcache

    _jitcache.start_threads_after_fork()  # numba's threads would not survive the fork
    # _entry: the entry point's signal handling, which each child installs again (_child).
    from .. import _entry, _signals, cli  # noqa: F401

    _signals.import_held("zenoh")
    from . import node, robot, simrobot, world  # noqa: F401
    from .rosmsg import typestore

    typestore()
    # numba's target context, built when a process loads its first kernel from the cache.
    from numba.core.registry import cpu_target

    cpu_target.target_context.refresh()


def _warm(spec: dict[str, Any]) -> str | None:
    """In the server, for :meth:`ForkServer.warm`: the scenario cut as ``anchorcov warm`` cuts
    it (two steps, one trial), run along the per-agent path, whose kernels are a robot's
    (:class:`~anchorcov.agent.agent.CoverageAgent`) and whose engine, truth and cost are the
    world's; a team larger than a launch may start (``launch.MAX_LAUNCH_ROBOTS``: the run grows
    with the team, and such a team is refused anyway) is not run. Anything that fails is left to
    the children (they load the scenario themselves and report it). Returns None, or the
    failure that must stop every later fork: numba's threading layer started here (its
    threads would not survive a fork); a small team's kernels run no threads
    (:mod:`anchorcov.geometry._parallel`), so this is a guard, not a path."""
    import warnings

    with contextlib.suppress(Exception):
        os.chdir(str(spec["cwd"]))  # a relative scenario path is the launcher's
        from ..experiments.config import load_scenario
        from ..experiments.runner import simulate
        from ..warm import CUT
        from .launch import MAX_LAUNCH_ROBOTS

        s = load_scenario(str(spec["scenario"]), [*map(str, spec["overrides"]), *CUT])
        if s.robots.count <= MAX_LAUNCH_ROBOTS:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the server's stderr is the launcher's
                simulate(s, str(spec["method"]), s.seed, batched=False)
    import numba

    try:
        numba.threading_layer()
    except ValueError:  # not started: forking stays safe
        return None
    return "numba's threads started in the fork server, which cannot fork them"


def _serve() -> None:
    """The server's loop: fork a child per request, report each pid and each exit status."""
    sock = socket.socket(fileno=int(sys.argv[1]))
    try:
        _preload()
    except BaseException as exc:  # every request is answered with the error
        failure: str | None = f"cannot import what a robot needs: {type(exc).__name__}: {exc}"
    else:
        failure = None
    children: set[int] = set()
    selector = selectors.DefaultSelector()
    selector.register(sock, selectors.EVENT_READ)
    pending = b""
    try:
        while True:
            ready = selector.select(timeout=_REAP_PERIOD_S)
            _reap(sock, children)
            if not ready:
                continue
            data, fds, _, _ = socket.recv_fds(sock, _MAX_MESSAGE, 2)
            if not data:
                break  # the launcher closed its end, or died
            pending += data
            if b"\n" not in pending:  # a request is one message (the launcher waits for
                for fd in fds:  # its reply before the next): a partial one is refused
                    os.close(fd)
                pending = b""
                _send(sock, {"error": "a request arrived in parts"})
                continue
            line, _, pending = pending.partition(b"\n")
            request = json.loads(line)
            if "warm" in request:
                for fd in fds:
                    os.close(fd)
                if failure is None:
                    failure = _warm(request["warm"])
                _send(sock, {"warmed": True, "failure": failure})
                continue
            if failure is not None or len(fds) != 2:
                for fd in fds:
                    os.close(fd)
                _send(sock, {"error": failure or f"a request carries 2 pipes, not {len(fds)}"})
                continue
            args = [str(a) for a in request["args"]]
            cwd = str(request.get("cwd", os.getcwd()))
            own = {str(k): v for k, v in dict(request.get("env", {})).items()}
            sys.stdout.flush()
            sys.stderr.flush()
            ready_r, ready_w = os.pipe()
            pid = os.fork()
            if pid == 0:
                os.close(ready_r)
                _child(args, cwd, own, fds, sock, ready_w)  # never returns
            for fd in (*fds, ready_w):
                os.close(fd)
            # The pid goes out once the child leads its own session, as Popen's does: a
            # killpg(pid) right after finds the group.
            os.read(ready_r, 1)
            os.close(ready_r)
            children.add(pid)
            _send(sock, {"pid": pid})
    except (OSError, ValueError):
        pass  # the launcher's end is broken: end the children below
    _end_children(sock, children)


def _send(sock: socket.socket, message: dict[str, Any]) -> None:
    with contextlib.suppress(OSError):
        sock.sendall(json.dumps(message).encode() + b"\n")


def _reap(sock: socket.socket, children: set[int]) -> None:
    for pid in list(children):
        try:
            done, status = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            children.discard(pid)
            continue
        if done:
            children.discard(pid)
            _send(sock, {"exit": pid, "status": os.waitstatus_to_exitcode(status)})


def _end_children(sock: socket.socket, children: set[int]) -> None:
    """SIGTERM to each child still there, SIGKILL after :data:`GRACE_S`, then reap them."""
    for pid in children:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(pid, signal.SIGTERM)
    deadline = time.monotonic() + GRACE_S
    while children and time.monotonic() < deadline:
        _reap(sock, children)
        time.sleep(_REAP_PERIOD_S)
    for pid in children:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(pid, signal.SIGKILL)
    while children:
        _reap(sock, children)
        time.sleep(_REAP_PERIOD_S)


def _child(
    args: list[str],
    cwd: str,
    own: dict[str, str | None],
    fds: list[int],
    sock: socket.socket,
    ready: int,
) -> None:
    """In the forked child: become what ``python -m anchorcov ARGS`` started in directory
    ``cwd`` would be (with the :data:`PER_REQUEST_ENV` variables ``own``: a value, or None
    for unset), run it, exit. Closing ``ready`` tells the server it has its own session."""
    code = 1
    try:
        sock.close()
        os.setsid()  # its own session and process group, as Popen(start_new_session=True)
        os.dup2(fds[0], 1)
        os.dup2(fds[1], 2)
        for fd in (*fds, ready):
            os.close(fd)
        for name, value in own.items():  # the launcher's, at its request
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = str(value)
        try:
            os.chdir(cwd)  # the launcher's, as a new process started there would have it
        except OSError as exc:
            print(f"anchorcov: cannot enter the launcher's directory: {exc}", file=sys.stderr)
            return  # exit status 1 (the finally below)
        from .. import _entry, _jitcache

        _jitcache.start_parallel_runtime()  # the server left it to each child (see _preload)

        # The entry point's first step (see anchorcov._entry): a signal before the command
        # line's own handling is installed ends the process with its one line.
        _entry.install_early()
        sys.argv = [sys.argv[0], *args]
        try:
            _entry.main()
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            if not isinstance(exc.code, int | None):
                print(exc.code, file=sys.stderr)
    except BaseException:
        import traceback

        traceback.print_exc()
        code = 1
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)

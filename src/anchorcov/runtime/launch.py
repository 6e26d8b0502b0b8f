"""``anchorcov launch``: a world and N robot processes on 127.0.0.1, run to the step limit.

The world process hosts the Zenoh router (``mode = router``, listening on a free loopback
port); each robot is a Zenoh client connected to it, with multicast scouting off. The launcher
starts every process, can kill a robot at a given step (``--kill I@STEP``, SIGKILL: no
goodbye, its liveliness token vanishes with its connection) and start it again later
(``--restart I@STEP``: a new process with a fresh agent), waits for the world to finish, then
stops every process it started, whatever happened: after a normal end it gives the robots a
moment to see the world gone and print their reports; on an error, Ctrl-C or SIGTERM it sends
every child SIGTERM at once and SIGKILL to any still there ``STOP_GRACE_S`` later, with further
signals held off until that is done (``_signals.deferred``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from .. import _signals
from . import forkserver

__all__ = [
    "MAX_LAUNCH_ROBOTS",
    "STOP_GRACE_S",
    "LaunchOptions",
    "free_port",
    "launch",
    "new_run_id",
    "parse_kill",
]

#: Most robot processes one launch starts on this host (each is a Python process with NumPy
#: and its compiled kernels, ~150 MB; a ring or line is also limited to 64 by the rounds).
MAX_LAUNCH_ROBOTS = 64
#: Seconds a child has to end after SIGTERM before it is sent SIGKILL.
STOP_GRACE_S = 1.5
#: Seconds the robots have, after the world ended, to see it gone and report by themselves.
_LINGER_S = 10.0

_KILL = re.compile(r"(\d+)@(\d+)")


def parse_kill(text: str, flag: str = "--kill") -> tuple[int, int]:
    """``"I@STEP"`` → (robot id, step)."""
    m = _KILL.fullmatch(text.strip())
    if m is None:
        raise ValueError(f"{flag}: {text!r} is not ROBOT@STEP (e.g. 2@50)")
    return int(m.group(1)), int(m.group(2))


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class LaunchOptions:
    """What ``anchorcov launch`` starts."""

    scenario: str
    overrides: list[str] = field(default_factory=list)
    method: str = "aoc"
    seed: int | None = None
    robots: int = 0  # the scenario's count after overrides; set by the caller
    #: Loss at every robot's sender; None: the scenario's ``network.drop``.
    drop: float | None = None
    kills: list[tuple[int, int]] = field(default_factory=list)
    #: Robots started again (a new process, fresh state) at a step, after a kill.
    restarts: list[tuple[int, int]] = field(default_factory=list)
    key_file: str | None = None
    team: str = "team"
    #: The run id every process binds into its HMAC tags (None: a fresh random one per launch,
    #: so that no recording of an earlier run is accepted).
    run_id: str | None = None
    #: Directory to write every process's stdout and stderr to (``world.err``, ``robot2.out``, …).
    log_dir: str | None = None
    #: Loopback port of the world's router (None: a free one).
    port: int | None = None
    #: Wall-clock limit of the whole run, seconds.
    timeout: float = 600.0
    #: The robots' ``--round-timeout`` and ``--world-silence``, the world's ``--silence-timeout``
    #: (seconds; see RobotOptions and WorldOptions).
    round_timeout: float = 5.0
    world_silence: float = 10.0
    silence_timeout: float = 5.0
    #: The world's ``--step-period``: least wall-clock seconds a step takes (0: no pause).
    step_period: float = 0.0
    #: Called with each line of the world's stdout as it comes; with it set, the world prints
    #: every recorded state there (``world --view-lines``): the live viewer's hook.
    watch: Callable[[str], None] | None = None
    #: Fork the world and the robots from one process that has imported them already
    #: (:mod:`.forkserver`: a second of CPU less per process); False: a new interpreter each.
    fork_server: bool = True


def new_run_id() -> str:
    """A fresh run id: 128 random bits in hex, so no two launches share one."""
    return secrets.token_hex(16)


def _common(opts: LaunchOptions, run_id: str) -> list[str]:
    args = ["--scenario", opts.scenario, "--method", opts.method, "--team", opts.team]
    args += ["--run-id", run_id]
    if opts.seed is not None:
        args += ["--seed", str(opts.seed)]
    for o in opts.overrides:
        args += ["--set", o]
    if opts.key_file is not None:
        args += ["--key-file", opts.key_file]
    return args


def _environment() -> dict[str, str]:
    return dict(os.environ, PYTHONUNBUFFERED="1")


#: A child process: a plain one, or one the fork server started (the same interface).
Child = subprocess.Popen[str] | forkserver.Forked


def _spawn(args: list[str], server: forkserver.ForkServer | None = None) -> Child:
    """``anchorcov ARGS`` in a child process, its standard output and error on pipes: forked
    by ``server`` when there is one, else a new interpreter."""
    if server is not None:
        with contextlib.suppress(forkserver.ForkServerError):  # then a new interpreter
            return server.spawn(args)
    # Each child in its own session: a Ctrl-C in the terminal reaches the launcher alone, and
    # the launcher ends the children.
    return subprocess.Popen(
        [sys.executable, "-m", "anchorcov", *args],
        env=_environment(),
        text=True,
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


# The world's progress line (cli: ``world: step K``); anything else on its stderr is passed on.
_STEP_LINE = re.compile(r"world: step (\d+)")


def _pump(stream: IO[str], sink: list[str], on_line: Any = None) -> None:
    for line in stream:
        sink.append(line)
        if on_line is not None:
            on_line(line)


def launch(opts: LaunchOptions, log: Any = lambda _: None) -> dict[str, Any]:
    """Run the team; returns the world's summary (``anchorcov run --json``'s object) with the
    robots' own reports under ``"robots"``, the kills done (robot, step, Unix time) under
    ``"killed"`` and the run id every process bound into its tags under ``"run_id"``. Raises
    RuntimeError if a process fails, ValueError (before starting anything) for options out of
    range."""
    _check(opts)
    port = opts.port or free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    run_id = new_run_id() if opts.run_id is None else opts.run_id
    log(f"launch: the world's router listens on {endpoint}")
    procs: list[Child] = []
    robots: dict[int, Child] = {}
    server: forkserver.ForkServer | None = None
    names: dict[int, str] = {}  # pid → output name
    outputs: dict[str, list[str]] = {}
    threads: list[threading.Thread] = []
    step_seen = [-1]
    killed: list[dict[str, Any]] = []
    killed_procs: set[int] = set()
    step_lock = threading.Condition()

    def on_world_line(line: str) -> None:
        match = _STEP_LINE.fullmatch(line.rstrip("\n"))
        if match is not None:
            with step_lock:
                step_seen[0] = int(match.group(1))
                step_lock.notify_all()

    def reader(name: str, stream: IO[str] | None, on_line: Any = None) -> None:
        if stream is None:
            return
        sink = outputs.setdefault(name, [])
        t = threading.Thread(target=_pump, args=(stream, sink, on_line), daemon=True)
        t.start()
        threads.append(t)

    ended = False  # the run ended cleanly: its fork server may serve the next launch
    try:
        if opts.fork_server:
            run = (opts.scenario, list(opts.overrides), opts.method)  # what it warms
            server = forkserver.acquire(_environment(), run)
        world = _spawn(
            [
                "world",
                *_common(opts, run_id),
                *["--mode", "router", "--listen", endpoint, "--json"],
                *["--silence-timeout", repr(opts.silence_timeout)],
                *["--step-period", repr(opts.step_period)],
                *([] if opts.watch is None else ["--view-lines"]),
            ],
            server,
        )
        procs.append(world)
        reader("world.out", world.stdout, opts.watch)
        reader("world.err", world.stderr, on_world_line)

        def start_robot(i: int, tag: str = "") -> None:
            p = _spawn(
                [
                    "robot",
                    *_common(opts, run_id),
                    "--id",
                    str(i),
                    "--mode",
                    "client",
                    "--connect",
                    endpoint,
                    *([] if opts.drop is None else ["--drop", repr(opts.drop)]),
                    *["--round-timeout", repr(opts.round_timeout)],
                    *["--world-silence", repr(opts.world_silence)],
                ],
                server,
            )
            procs.append(p)
            robots[i] = p
            names[p.pid] = f"robot{i}{tag}"
            reader(f"robot{i}{tag}.out", p.stdout)
            reader(f"robot{i}{tag}.err", p.stderr)

        for i in range(opts.robots):
            start_robot(i)
        deadline = time.monotonic() + opts.timeout
        pending = sorted(opts.kills, key=lambda k: k[1])
        revive = sorted(opts.restarts, key=lambda k: k[1])
        while world.poll() is None:
            if time.monotonic() > deadline:
                raise RuntimeError(f"launch: the run did not finish within {opts.timeout:g} s")
            with step_lock:
                step_lock.wait(0.05)
                now = step_seen[0]
            while pending and now >= pending[0][1]:
                victim, at = pending.pop(0)
                proc = robots.get(victim)
                if proc is not None and proc.poll() is None:
                    log(f"launch: killing robot {victim} at step {now} (asked for {at})")
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(proc.pid, signal.SIGKILL)
                    killed.append({"robot": victim, "step": now, "time": time.time()})
                    killed_procs.add(proc.pid)
            # A killed process may take a moment to exit: its restart waits for that.
            while revive and now >= revive[0][1] and robots[revive[0][0]].poll() is not None:
                robot, at = revive.pop(0)
                log(f"launch: restarting robot {robot} at step {now} (asked for {at})")
                start_robot(robot, f".{at}")
            for i, p in robots.items():
                if p.poll() not in (None, 0) and p.pid not in killed_procs:
                    raise RuntimeError(
                        f"launch: robot {i} failed (exit {p.returncode}): "
                        + _last_line(outputs.get(names[p.pid] + ".err", []))
                    )
        for t in threads[:2]:
            t.join(timeout=5)
        # The robots see the world's token go and end by themselves, reports printed.
        linger = time.monotonic() + _LINGER_S
        for p in procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=max(0.0, linger - time.monotonic()))
        if world.returncode != 0:
            raise RuntimeError(
                f"launch: the world failed (exit {world.returncode}): "
                + _last_line(outputs.get("world.err", []))
            )
        text = "".join(outputs.get("world.out", [])).strip()
        try:
            summary: dict[str, Any] = json.loads(text.splitlines()[-1])
        except (IndexError, json.JSONDecodeError):
            raise RuntimeError("launch: the world printed no summary") from None
        ended = True
    finally:
        # A second Ctrl-C or SIGTERM must not cut this short: it would leave children behind.
        with _signals.deferred() as late:
            _stop_all(procs)
            # Closed unless the run ended cleanly: it ends any child it forked that is not
            # in procs yet (a request interrupted before its reply).
            forkserver.release(server, reuse=ended)
            for t in threads:
                t.join(timeout=0.5)
        if opts.log_dir is not None:
            out = Path(opts.log_dir)
            out.mkdir(parents=True, exist_ok=True)
            for name, lines in outputs.items():
                (out / name).write_text("".join(lines))
    reports = []
    robot_outputs = [n for n in outputs if n.startswith("robot") and n.endswith(".out")]
    for name in sorted(robot_outputs, key=lambda n: int(re.match(r"robot(\d+)", n).group(1))):
        lines = [ln for ln in outputs[name] if ln.startswith("{")]
        with contextlib.suppress(json.JSONDecodeError, IndexError):
            reports.append(json.loads(lines[-1]))
    summary["robots"] = reports
    # The filter runs on the robots, so only they count it: their sum is `run --json`'s.
    for key in _SAFETY_COUNTS:
        if any(key in r for r in reports):
            summary[key] = sum(int(r.get(key, 0)) for r in reports)
    summary["killed"] = killed
    summary["run_id"] = run_id
    late.raise_if_set()
    return summary


#: The safety filter's counts each robot reports (``runtime.robot``) and ``run`` sums.
_SAFETY_COUNTS = ("safety_filtered", "safety_infeasible", "safety_failures")


def _check(opts: LaunchOptions) -> None:
    """What :func:`launch` refuses before it starts anything (the CLI says the same first)."""
    if not 1 <= opts.robots <= MAX_LAUNCH_ROBOTS:
        raise ValueError(
            f"launch: robots must be in [1, {MAX_LAUNCH_ROBOTS}] (a process each); got "
            f"{opts.robots}"
        )
    if not 0.0 < opts.timeout < math.inf:  # NaN fails too
        raise ValueError(f"launch: timeout must be a number of seconds > 0; got {opts.timeout!r}")
    if opts.drop is not None and not 0.0 <= opts.drop <= 1.0:
        raise ValueError(f"launch: drop must be a probability in [0, 1]; got {opts.drop!r}")


def _last_line(lines: list[str]) -> str:
    text = [ln.strip() for ln in lines if ln.strip()]
    return text[-1] if text else "(no output)"


def _stop_all(procs: list[Child]) -> None:
    """SIGTERM every process group still running, then SIGKILL whatever outlives
    ``STOP_GRACE_S``."""
    for p in procs:
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGTERM)
    deadline = time.monotonic() + STOP_GRACE_S
    for p in procs:
        try:
            p.wait(timeout=max(0.01, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=5)

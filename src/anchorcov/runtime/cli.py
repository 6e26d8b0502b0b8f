"""The command line of the network runtime: ``anchorcov robot``, ``world`` and ``launch`` (and,
from :mod:`.node_cli`, ``node``, ``sim-robot`` and ``fleet``).

:func:`add_parsers` adds their arguments to the ``anchorcov`` parser; ``robot_command``,
``world_command`` and ``launch_command`` run them (see :mod:`anchorcov.cli` for the rest and
``docs/runtime.md`` for the protocol). Every numeric option is checked, with its allowed range
in a one-line error (exit 2), before anything starts; a robot and a world end as
:mod:`.ending` says (one line and 130 / 143 on a signal, never a hang on Zenoh's threads).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import traceback
from typing import Any, NoReturn

from .._terminal import (
    EXIT_USAGE,
    METHODS,
    add_set_option,
    fail,
    integer_option,
    log,
    number_option,
    print_table,
)
from .ending import EXIT_BROKEN_PIPE, Ending, say

__all__ = ["MAX_TIMEOUT_S", "add_parsers", "launch_command", "robot_command", "world_command"]

#: The longest ``launch --timeout``: a week.
MAX_TIMEOUT_S = 7 * 24 * 3600.0


_probability = number_option(lambda p: 0.0 <= p <= 1.0, "a probability in [0, 1]")
_seconds = number_option(
    lambda t: 0.0 < t <= MAX_TIMEOUT_S, f"a number of seconds in (0, {MAX_TIMEOUT_S:g}]"
)
#: The shortest silence a node may take for a peer's absence: four of the robots' 0.25 s
#: heartbeats, so that one late hello on a busy machine does not lose a live peer.
MIN_SILENCE_S = 1.0
_silence = number_option(
    lambda t: MIN_SILENCE_S <= t <= MAX_TIMEOUT_S,
    f"a number of seconds in [{MIN_SILENCE_S:g}, {MAX_TIMEOUT_S:g}] (at least four heartbeats)",
)
#: The shortest round timeout: a round on a loaded machine takes tens of milliseconds.
MIN_ROUND_TIMEOUT_S = 0.2
_round_timeout = number_option(
    lambda t: MIN_ROUND_TIMEOUT_S <= t <= MAX_TIMEOUT_S,
    f"a number of seconds in [{MIN_ROUND_TIMEOUT_S:g}, {MAX_TIMEOUT_S:g}]",
)


def _robot_timing(p: argparse.ArgumentParser) -> None:
    """How long a robot waits for what may never come (a lossy link, a dead peer or world)."""
    p.add_argument(
        "--round-timeout",
        type=_round_timeout,
        default=5.0,
        metavar="S",
        help="seconds to wait for a round's messages from live neighbours (default: 5)",
    )
    p.add_argument(
        "--world-silence",
        type=_silence,
        default=10.0,
        metavar="S",
        help="seconds without the world's hello after which the robot stops (default: 10)",
    )


#: The longest step period the world takes (a minute a step is already a slide show).
MAX_STEP_PERIOD_S = 60.0
_step_period = number_option(
    lambda t: 0.0 <= t <= MAX_STEP_PERIOD_S,
    f"a number of seconds in [0, {MAX_STEP_PERIOD_S:g}]",
)


def _world_timing(p: argparse.ArgumentParser) -> None:
    """How long the world waits before it counts a silent robot lost, and how fast it steps."""
    p.add_argument(
        "--silence-timeout",
        type=_silence,
        default=5.0,
        metavar="S",
        help="seconds without a robot's hello or command after which it is lost (default: 5)",
    )
    p.add_argument(
        "--step-period",
        type=_step_period,
        default=0.0,
        metavar="S",
        help="least wall-clock seconds from one step's start to the next (default: 0, as fast "
        "as the robots answer; the scenario's dt steps it in real time)",
    )


def add_parsers(sub: Any) -> None:
    """``robot``, ``world`` and ``launch``: the team as separate processes over Zenoh."""

    from ..limits import MAX_ROBOTS, MAX_SEED
    from .launch import MAX_LAUNCH_ROBOTS

    def common(p: argparse.ArgumentParser, positional: bool) -> None:
        if positional:
            p.add_argument("scenario", help="a shipped scenario name or a .toml file")
        else:
            p.add_argument("--scenario", required=True, help="a shipped scenario or a .toml file")
        p.add_argument(
            "--method", default="aoc", choices=list(METHODS), help="the method the team runs"
        )
        seed = integer_option(0, MAX_SEED)
        p.add_argument("--seed", type=seed, default=None, help="trial seed (default: scenario's)")
        add_set_option(p)
        p.add_argument("--team", default="team", help="team name, the key prefix's last part")
        p.add_argument(
            "--key-file",
            default=None,
            help="shared team key: HMAC-SHA256 tags (default: none, messages are not signed)",
        )

    def zenoh_opts(p: argparse.ArgumentParser, mode: str) -> None:
        p.add_argument(
            "--mode", default=mode, choices=["peer", "client", "router"], help="Zenoh's mode"
        )
        p.add_argument(
            "--listen",
            action="append",
            default=None,
            metavar="ENDPOINT",
            help="listen on ENDPOINT, e.g. tcp/127.0.0.1:7447 (repeatable; default: Zenoh's "
            "own listeners, all interfaces for a router or a peer)",
        )
        p.add_argument(
            "--connect",
            action="append",
            default=None,
            metavar="ENDPOINT",
            help="connect to ENDPOINT (repeatable; default: none, Zenoh's discovery)",
        )
        p.add_argument(
            "--zenoh-config",
            default=None,
            help="a Zenoh JSON5 config, e.g. TLS (default: none)",
        )

    def run_id(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--run-id",
            default=None,
            metavar="ID",
            help="this run's id, bound into every HMAC tag (default: none; launch makes a "
            "fresh one)",
        )

    def robot_id(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--id",
            type=integer_option(0, MAX_ROBOTS - 1),
            required=True,
            dest="robot_id",
            help="this robot's index in the team (required)",
        )

    robot = sub.add_parser("robot", help="one robot agent in this process (over Zenoh)")
    robot_id(robot)
    common(robot, positional=False)
    run_id(robot)
    zenoh_opts(robot, "peer")
    robot.add_argument(
        "--drop",
        type=_probability,
        default=None,
        help="drop own messages with prob. P (default: the scenario's network.drop)",
    )
    _robot_timing(robot)

    world = sub.add_parser("world", help="the simulated world for robot processes (over Zenoh)")
    common(world, positional=False)
    run_id(world)
    zenoh_opts(world, "router")
    _world_timing(world)
    world.add_argument("--json", action="store_true", help="print the run's summary as JSON")
    world.add_argument(
        "--view-lines",
        action="store_true",
        help="print each recorded state as one JSON line on stdout (what launch --view reads)",
    )

    launch = sub.add_parser("launch", help="a world and N robot processes on 127.0.0.1")
    common(launch, positional=True)
    launch.add_argument(
        "--robots",
        type=integer_option(1, MAX_LAUNCH_ROBOTS),
        default=None,
        help=f"team size (robots.count), at most {MAX_LAUNCH_ROBOTS} processes (default: the "
        "scenario's)",
    )
    launch.add_argument(
        "--drop",
        type=_probability,
        default=None,
        help="message loss P at each sender (default: the scenario's network.drop)",
    )
    launch.add_argument(
        "--kill",
        action="append",
        default=[],
        metavar="ROBOT@STEP",
        help="SIGKILL a robot at a step (repeatable; default: none)",
    )
    launch.add_argument(
        "--restart",
        action="append",
        default=[],
        metavar="ROBOT@STEP",
        help="start a killed robot again at a step (repeatable; default: none)",
    )
    launch.add_argument(
        "--timeout",
        type=_seconds,
        default=600.0,
        help=f"wall-clock limit, s, in (0, {MAX_TIMEOUT_S:g}]",
    )
    _robot_timing(launch)
    _world_timing(launch)
    launch.add_argument(
        "--log-dir",
        default=None,
        help="write each process's output here (default: not written)",
    )
    launch.add_argument("--json", action="store_true", help="print the summary as JSON")
    launch.add_argument(
        "--view",
        action="store_true",
        help="serve the live viewer: the page and the world's states over a websocket "
        "(docs/viewing.md); with --key-file the page needs the token printed with its address",
    )
    launch.add_argument(
        "--port",
        type=integer_option(0, 65535),
        default=8765,
        metavar="P",
        help="the live viewer's port, with --view (0: any free one)",
    )
    launch.add_argument(
        "--host",
        default="127.0.0.1",
        help="the address the live viewer listens on, with --view (loopback unless given)",
    )

    # The wall-clock robot (no world): node, sim-robot, fleet (runtime/node_cli.py).
    from . import node_cli

    node_cli.add_parsers(sub, common, zenoh_opts, run_id, robot_id)


def _runtime_key(args: argparse.Namespace) -> tuple[bytes | None, str | None]:
    """The team key of ``--key-file`` (or a one-line refusal) and, if the file is readable by
    others, the warning to log."""
    # From the modules that define them, not .wire, whose codecs import the geometry (numba):
    # a launcher, and any refusal of a bad key file, need none of it.
    from .auth import key_file_too_open, load_key
    from .fields import WireError

    if args.key_file is None:
        return None, None
    try:
        key = load_key(args.key_file)
    except WireError as exc:
        fail(str(exc))
    warning = key_file_too_open(args.key_file)
    return key, None if warning is None else f"anchorcov: warning: {warning}"


def _runtime_scenario(args: argparse.Namespace) -> Any:
    from ..experiments import load_scenario
    from .session import TeamKeys

    if args.seed is not None and args.seed < 0:
        fail(f"--seed: must be ≥ 0; got {args.seed}")
    try:
        TeamKeys(args.team)
    except ValueError as exc:
        fail(f"--{exc}")
    return load_scenario(args.scenario, args.overrides)


def _run_id(args: argparse.Namespace) -> str:
    """``--run-id`` checked ("" without it: the tags then bind no run, see docs/runtime.md)."""
    from .auth import check_run_id  # not .wire (see _runtime_key)

    if args.run_id is None:
        return ""
    try:
        return check_run_id(args.run_id)
    except ValueError as exc:
        fail(str(exc).replace("run id:", "--run-id:", 1))


def _node_options(args: argparse.Namespace, scenario: Any) -> tuple[dict[str, Any], str | None]:
    """What ``robot`` and ``world`` share: the trial, the team, its key and run id, and the
    Zenoh session; and the key file's warning, logged once the node is up (its first log line
    is its own: whether it listens beyond this machine)."""
    key, warning = _runtime_key(args)
    opts = {
        "scenario": scenario,
        "method": args.method,
        "seed": scenario.seed if args.seed is None else args.seed,
        "team": args.team,
        "key": key,
        "run_id": _run_id(args),
        "mode": args.mode,
        "listen": args.listen,
        "connect": args.connect,
        "zenoh_config": args.zenoh_config,
    }
    return opts, warning


def _node_log(text: str) -> None:
    """A node's log line; a closed stderr is no reason to fail (its Zenoh threads log too)."""
    say(text)


def _start_node(node_class: Any, opts: Any) -> Any:
    """The robot or world node, or a one-line error for what it cannot start with."""
    try:
        return node_class(opts, log=_node_log)
    except (ValueError, RuntimeError) as exc:
        fail(str(exc).splitlines()[0])


def _crash(ending: Ending, node: Any) -> None:
    """An unexpected error: its traceback (as far as stderr takes it), the session closed, exit 1
    without the interpreter's exit (see :mod:`.ending`)."""
    with contextlib.suppress(OSError, ValueError):
        traceback.print_exc()
    node.close()
    ending.finish(1)


def robot_command(args: argparse.Namespace) -> int:
    """One robot until the world is gone, no observation comes, or a signal: its report on
    stdout in every case, then the process ends (:mod:`.ending`)."""
    scenario = _runtime_scenario(args)
    n = scenario.robots.count
    if not 0 <= args.robot_id < n:
        fail(f"--id: must be in [0, {n - 1}] (robots.count = {n}); got {args.robot_id}")
    options, warning = _node_options(args, scenario)
    # After the checks: a refusal waits for no kernels (the robot's imports are a second).
    from .robot import RobotNode, RobotOptions

    opts = RobotOptions(
        robot_id=args.robot_id,
        drop=args.drop,
        round_timeout=args.round_timeout,
        world_silence=args.world_silence,
        **options,
    )
    serve(_start_node(RobotNode, opts), warning)


def serve(node: Any, warning: str | None) -> NoReturn:
    """Run a robot, node or driver until it ends or a signal comes: its one-line report on
    stdout, then the end of the process (:mod:`.ending`)."""
    ending = Ending()
    ending.report = node.summary  # the report, even if the watchdog has to end the process
    ending.arm(node.stop)
    if warning is not None:
        say(warning)
    try:
        node.run()
    except BaseException as exc:
        ending.note(exc)
        if ending.signum is None:
            _crash(ending, node)
    ending.report = None  # written here; the watchdog need not write it again
    say(node.summary(), stream=sys.stdout)
    node.close()
    ending.finish(0)


def world_command(args: argparse.Namespace) -> int:
    """The world until its last step or a signal, then its summary and the end of the process
    (:mod:`.ending`). It logs ``world: step K`` at each step; if stderr is gone (its launcher
    is), it stops there and exits 141."""
    scenario = _runtime_scenario(args)
    options, warning = _node_options(args, scenario)
    from ..sim import SimulationError  # after the checks, as a robot's (robot_command)
    from .wire import WireError
    from .world import WorldNode, WorldOptions

    timing = {"silence_timeout": args.silence_timeout, "step_period": args.step_period}
    node = _start_node(WorldNode, WorldOptions(**timing, **options))
    ending = Ending()
    ending.arm(raise_=True)
    if warning is not None:
        say(warning)

    def progress(k: int) -> None:
        if not say(f"world: step {k}"):
            raise BrokenPipeError(f"world: stderr is closed at step {k}")

    try:
        result = node.run(
            progress=progress, watch=_state_printer(node) if args.view_lines else None
        )
    except BrokenPipeError:
        ending.calm()
        node.close()
        ending.finish(EXIT_BROKEN_PIPE)
    except (SimulationError, WireError) as exc:
        ending.calm()
        node.close()
        say(f"anchorcov: error: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}")
        ending.finish(EXIT_USAGE)
    except BaseException as exc:
        ending.calm()
        ending.note(exc)
        if ending.signum is None:
            _crash(ending, node)
        node.close()
        ending.finish(0)
    ending.calm()
    node.close()
    summary = result.summary()
    try:
        if args.json:
            print(json.dumps(summary), flush=True)
        else:
            print_table(scenario.name, [summary])
    except (OSError, ValueError):
        ending.finish(EXIT_BROKEN_PIPE)
    ending.finish(0)


def _state_printer(node: Any) -> Any:
    """``world --view-lines``: each recorded state as one JSON line on stdout
    (:func:`.live_view.state_line`); a closed stdout ends the world as a closed stderr does."""
    import numpy as np

    from .live_view import state_line

    initial = np.array([[a.config.radius, a.config.angle] for a in node.trial.agents])
    dt = float(node.trial.spec.dt)

    def watch(record: Any) -> None:
        if not say(state_line(record, initial, node.heard_ages(), dt), stream=sys.stdout):
            raise BrokenPipeError("world: stdout is closed")

    return watch


def _live_view(args: argparse.Namespace, scenario: Any) -> Any:
    """``launch --view``: the live viewer bound (a taken port refused in one line before any
    process starts), its address logged once, with the token a team key asks for."""
    import secrets

    from ..viewer.data import live_data
    from ..viewer.page import page_html
    from .live_view import LiveView, LiveViewError, is_loopback

    seed = scenario.seed if args.seed is None else args.seed
    token = None if args.key_file is None else secrets.token_urlsafe(16)
    page = page_html(live_data(scenario, args.method, seed), f"anchorcov live · {scenario.name}")
    try:
        view = LiveView(page, args.host, args.port, token)
    except LiveViewError as exc:
        fail(str(exc))
    if not is_loopback(args.host):
        open_to = "" if token else "; anyone who reaches it can watch: give --key-file for a token"
        log(f"anchorcov: warning: the live view listens beyond this machine ({args.host}){open_to}")
    log(f"launch: live view at {view.url}")
    return view


def launch_command(args: argparse.Namespace) -> int:
    """A world and its robots on 127.0.0.1 (:func:`launch.launch`), everything checked first."""
    from .launch import MAX_LAUNCH_ROBOTS, LaunchOptions, launch, parse_kill

    scenario = _runtime_scenario(args)
    # A bad key is refused here, not in every child; a key readable by others is said once.
    _, warning = _runtime_key(args)
    if warning is not None:
        log(warning)
    overrides = list(args.overrides)
    if args.robots is not None:
        overrides.append(f"robots.count={args.robots}")
        scenario = _runtime_scenario(argparse.Namespace(**{**vars(args), "overrides": overrides}))
    n = scenario.robots.count
    if n > MAX_LAUNCH_ROBOTS:
        fail(
            f"--robots: launch starts a process per robot, at most {MAX_LAUNCH_ROBOTS} on one "
            f"host; got robots.count = {n}"
        )
    try:
        kills = [parse_kill(k) for k in args.kill]
        restarts = [parse_kill(k, "--restart") for k in args.restart]
    except ValueError as exc:
        fail(str(exc))
    for flag, events in (("--kill", kills), ("--restart", restarts)):
        for robot, step in events:
            if not 0 <= robot < n:
                fail(f"{flag}: robot {robot} is not in the team of {n}")
            if not 0 <= step < scenario.steps:
                fail(
                    f"{flag}: step {step} is not in [0, {scenario.steps - 1}] (the run has "
                    f"{scenario.steps} steps)"
                )
    for robot, at in restarts:
        if not any(v == robot and k < at for v, k in kills):
            fail(f"--restart: robot {robot} at step {at} needs an earlier --kill {robot}@STEP")
    if not args.view and (args.port != 8765 or args.host != "127.0.0.1"):
        fail("--port/--host: set the live viewer's address; allowed: only with --view")
    view = _live_view(args, scenario) if args.view else None
    opts = LaunchOptions(
        scenario=args.scenario,
        overrides=overrides,
        method=args.method,
        seed=args.seed,
        robots=scenario.robots.count,
        drop=args.drop,
        kills=kills,
        restarts=restarts,
        key_file=args.key_file,
        team=args.team,
        timeout=args.timeout,
        log_dir=args.log_dir,
        round_timeout=args.round_timeout,
        world_silence=args.world_silence,
        silence_timeout=args.silence_timeout,
        step_period=args.step_period,
        watch=None if view is None else view.publish_line,
    )
    try:
        if view is None:
            summary = launch(opts, log=log)
        else:
            from .live_view import run_with_view

            summary = run_with_view(view, lambda: launch(opts, log=log))
    except RuntimeError as exc:
        fail(str(exc).splitlines()[0])
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        print_table(scenario.name, [summary])
    return 0

"""The command line of the network runtime: ``anchorcov robot``, ``world`` and ``launch``.

:func:`add_parsers` adds their arguments to the ``anchorcov`` parser; ``robot_command``,
``world_command`` and ``launch_command`` run them (see :mod:`anchorcov.cli` for the rest and
``docs/runtime.md`` for the protocol).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from .._terminal import METHODS, fail, log, print_table

__all__ = ["add_parsers", "launch_command", "robot_command", "world_command"]


def add_parsers(sub: Any) -> None:
    """``robot``, ``world`` and ``launch``: the team as separate processes over Zenoh."""

    def common(p: argparse.ArgumentParser, positional: bool) -> None:
        if positional:
            p.add_argument("scenario", help="a shipped scenario name or a .toml file")
        else:
            p.add_argument("--scenario", required=True, help="a shipped scenario or a .toml file")
        p.add_argument("--method", default="aoc", choices=list(METHODS))
        p.add_argument("--seed", type=int, default=None, help="trial seed (default: scenario's)")
        p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
        p.add_argument("--team", default="team", help="team name, the key prefix's last part")
        p.add_argument("--key-file", default=None, help="shared team key: HMAC-SHA256 tags")

    def zenoh_opts(p: argparse.ArgumentParser, mode: str) -> None:
        p.add_argument("--mode", default=mode, choices=["peer", "client", "router"])
        p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT")
        p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT")
        p.add_argument("--zenoh-config", default=None, help="a Zenoh JSON5 config (e.g. TLS)")

    def run_id(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--run-id",
            default=None,
            metavar="ID",
            help="this run's id, bound into every HMAC tag (launch makes a fresh one)",
        )

    robot = sub.add_parser("robot", help="one robot agent in this process (over Zenoh)")
    robot.add_argument("--id", type=int, required=True, dest="robot_id")
    common(robot, positional=False)
    run_id(robot)
    zenoh_opts(robot, "peer")
    robot.add_argument(
        "--drop",
        type=float,
        default=None,
        help="drop own messages with prob. P (default: the scenario's network.drop)",
    )

    world = sub.add_parser("world", help="the simulated world for robot processes (over Zenoh)")
    common(world, positional=False)
    run_id(world)
    zenoh_opts(world, "router")
    world.add_argument("--json", action="store_true", help="print the run's summary as JSON")

    launch = sub.add_parser("launch", help="a world and N robot processes on 127.0.0.1")
    common(launch, positional=True)
    launch.add_argument("--robots", type=int, default=None, help="team size (robots.count)")
    launch.add_argument(
        "--drop",
        type=float,
        default=None,
        help="message loss P at each sender (default: the scenario's network.drop)",
    )
    launch.add_argument(
        "--kill", action="append", default=[], metavar="ROBOT@STEP", help="SIGKILL a robot"
    )
    launch.add_argument(
        "--restart", action="append", default=[], metavar="ROBOT@STEP", help="start it again"
    )
    launch.add_argument("--timeout", type=float, default=600.0, help="wall-clock limit, s")
    launch.add_argument("--log-dir", default=None, help="write each process's output here")
    launch.add_argument("--json", action="store_true", help="print the summary as JSON")


def _runtime_key(args: argparse.Namespace) -> bytes | None:
    from .wire import WireError, load_key

    if args.key_file is None:
        return None
    try:
        return load_key(args.key_file)
    except WireError as exc:
        fail(str(exc))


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


def _check_drop(drop: float | None) -> None:
    """``--drop`` is a probability (None: the scenario's ``network.drop``, already checked)."""
    if drop is not None and not 0 <= drop <= 1:  # NaN fails too
        fail(f"--drop: must be in [0, 1]; got {drop}")


def _on_sigterm(stop: Any) -> None:
    import signal

    signal.signal(signal.SIGTERM, lambda *_: stop())


def _run_id(args: argparse.Namespace) -> str:
    """``--run-id`` checked ("" without it: the tags then bind no run, see docs/runtime.md)."""
    from .wire import check_run_id

    if args.run_id is None:
        return ""
    try:
        return check_run_id(args.run_id)
    except ValueError as exc:
        fail(str(exc).replace("run id:", "--run-id:", 1))


def _node_options(args: argparse.Namespace, scenario: Any) -> dict[str, Any]:
    """What ``robot`` and ``world`` share: the trial, the team, its key and run id, and the
    Zenoh session."""
    return {
        "scenario": scenario,
        "method": args.method,
        "seed": scenario.seed if args.seed is None else args.seed,
        "team": args.team,
        "key": _runtime_key(args),
        "run_id": _run_id(args),
        "mode": args.mode,
        "listen": args.listen,
        "connect": args.connect,
        "zenoh_config": args.zenoh_config,
    }


def _start_node(node_class: Any, opts: Any) -> Any:
    """The robot or world node, or a one-line error for what it cannot start with."""
    try:
        return node_class(opts, log=log)
    except (ValueError, RuntimeError) as exc:
        fail(str(exc).splitlines()[0])


def robot_command(args: argparse.Namespace) -> int:
    from .robot import RobotNode, RobotOptions

    scenario = _runtime_scenario(args)
    _check_drop(args.drop)
    opts = RobotOptions(robot_id=args.robot_id, drop=args.drop, **_node_options(args, scenario))
    node = _start_node(RobotNode, opts)
    _on_sigterm(node.stop)
    try:
        node.run()
    finally:
        print(node.summary(), flush=True)
        node.close()
    return 0


def world_command(args: argparse.Namespace) -> int:
    from .world import WorldNode, WorldOptions

    scenario = _runtime_scenario(args)
    node = _start_node(WorldNode, WorldOptions(**_node_options(args, scenario)))
    try:
        result = node.run(progress=lambda k: log(f"world: step {k}"))
    finally:
        node.close()
    summary = result.summary()
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        print_table(scenario.name, [summary])
    return 0


def launch_command(args: argparse.Namespace) -> int:
    from .launch import LaunchOptions, launch, parse_kill

    scenario = _runtime_scenario(args)
    overrides = list(args.overrides)
    if args.robots is not None:
        if args.robots < 1:
            fail(f"--robots: must be ≥ 1; got {args.robots}")
        overrides.append(f"robots.count={args.robots}")
        scenario = _runtime_scenario(argparse.Namespace(**{**vars(args), "overrides": overrides}))
    _check_drop(args.drop)
    try:
        kills = [parse_kill(k) for k in args.kill]
        restarts = [parse_kill(k, "--restart") for k in args.restart]
    except ValueError as exc:
        fail(str(exc))
    for flag, events in (("--kill", kills), ("--restart", restarts)):
        for robot, _ in events:
            if not 0 <= robot < scenario.robots.count:
                fail(f"{flag}: robot {robot} is not in the team of {scenario.robots.count}")
    for robot, at in restarts:
        if not any(v == robot and k < at for v, k in kills):
            fail(f"--restart: robot {robot} at step {at} needs an earlier --kill {robot}@STEP")
    if args.key_file is not None:
        _runtime_key(args)  # refuse a bad key here, not in every child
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
    )
    try:
        summary = launch(opts, log=log)
    except RuntimeError as exc:
        fail(str(exc).splitlines()[0])
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        print_table(scenario.name, [summary])
    return 0

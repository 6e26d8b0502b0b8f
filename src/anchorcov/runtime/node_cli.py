"""The command line of the wall-clock robot: ``anchorcov node``, ``sim-robot`` and ``fleet``.

:func:`add_parsers` is called by :func:`.cli.add_parsers` with its shared option groups (the
scenario and team, the Zenoh session, the run id), so the three commands take them exactly as
``robot`` and ``world`` do; every numeric option is checked with its range in a one-line error
(exit 2) before anything starts. See docs/robots.md.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from typing import Any

from .._terminal import fail, integer_option, log, number_option, print_table

__all__ = ["add_parsers", "fleet_command", "node_command", "sim_robot_command"]

#: The slowest and fastest control rates a node takes, Hz.
MIN_RATE_HZ, MAX_RATE_HZ = 0.1, 1000.0
_rate = number_option(
    lambda r: MIN_RATE_HZ <= r <= MAX_RATE_HZ, f"a rate in [{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}] Hz"
)
_positive = number_option(lambda t: 0.0 < t <= 3600.0, "a number of seconds in (0, 3600]")
_metres = number_option(lambda d: 0.0 < d < math.inf, "a distance in metres > 0")
_probability = number_option(lambda p: 0.0 <= p <= 1.0, "a probability in [0, 1]")
_duration = number_option(lambda t: 0.0 < t <= 86400.0, "a number of seconds in (0, 86400]")


def _fault(text: str) -> tuple[int, float]:
    """An argparse type: ``ROBOT@SECONDS``, a robot index and a time ≥ 0 in seconds (the
    fleet checks both against the team and the duration)."""
    robot, at, seconds = text.partition("@")
    try:
        value = (int(robot), float(seconds))
    except ValueError:
        value = None
    if not at or value is None or value[0] < 0 or not 0.0 <= value[1] < math.inf:
        raise argparse.ArgumentTypeError(
            f"must be ROBOT@SECONDS, a robot index and a time ≥ 0 s (e.g. 1@5); got {text!r}"
        )
    return value


def _ros_opts(p: argparse.ArgumentParser, node: bool) -> None:
    """Namespace, domain, rate, topics and frames: what a robot's ROS 2 side is wired with."""
    p.add_argument(
        "--namespace",
        default=None,
        help="ROS 2 namespace of the robot's topics (default: /anchorcov/<team>/robot_<id>)",
    )
    p.add_argument(
        "--domain-id",
        type=integer_option(0, 232),
        default=0,
        help="ROS_DOMAIN_ID, the first part of every topic key (default: 0)",
    )
    p.add_argument(
        "--rate",
        type=_rate,
        default=None,
        metavar="HZ",
        help="ticks per second (default: 1 / the scenario's dt)",
    )
    for name, default, what in (
        ("odom-topic", "odom", "nav_msgs/Odometry"),
        ("anchor-topic", "anchor_detection", "geometry_msgs/PoseWithCovarianceStamped"),
        ("imu-topic", "imu", "sensor_msgs/Imu heading"),
        ("cmd-topic", "cmd_vel", "geometry_msgs/Twist"),
    ):
        p.add_argument(f"--{name}", default=default, help=f"{what} topic (default: {default})")
    p.add_argument("--odom-frame", default="odom", help="odometry frame id (default: odom)")
    p.add_argument("--base-frame", default="base_link", help="body frame id (default: base_link)")
    _qos_opts(p)
    if not node:
        return
    for name, default, what in (
        ("markers-topic", "coverage/markers", "visualization_msgs/MarkerArray"),
        ("boundary-topic", "coverage/boundary", "geometry_msgs/PolygonStamped workspace"),
        ("diagnostics-topic", "coverage/diagnostics", "diagnostic_msgs/DiagnosticArray"),
    ):
        p.add_argument(f"--{name}", default=default, help=f"{what} topic (default: {default})")


def _qos_opts(p: argparse.ArgumentParser) -> None:
    """The QoS profile of every ROS 2 topic of a node or a driver (:class:`.qos.QosProfile`);
    the defaults are the ROS default profile, reliable, volatile, keep last 10."""
    from .qos import DURABILITIES, HISTORIES, MAX_QOS_DEPTH, RELIABILITIES

    g = p.add_argument_group("ROS 2 QoS (every topic; see docs/robots.md)")
    g.add_argument(
        "--qos-reliability",
        choices=RELIABILITIES,
        default="reliable",
        help="reliable or best_effort, Zenoh's reliability (default: reliable)",
    )
    g.add_argument(
        "--qos-durability",
        choices=DURABILITIES,
        default="volatile",
        help="transient_local keeps the last DEPTH samples of each topic for subscribers that "
        "join late (default: volatile)",
    )
    g.add_argument(
        "--qos-history",
        choices=HISTORIES,
        default="keep_last",
        help="keep_last DEPTH, or keep_all: reliable keep_all blocks on congestion rather than "
        "dropping (default: keep_last)",
    )
    g.add_argument(
        "--qos-depth",
        type=integer_option(1, MAX_QOS_DEPTH),
        default=None,
        metavar="N",
        help="history depth (default: 10; 42, rmw_zenoh's, with keep_all)",
    )


def qos_arguments(args: argparse.Namespace) -> list[str]:
    """The ``--qos-*`` options of ``args`` as command-line arguments again: what ``fleet``
    hands every node and driver it starts, so that the whole fleet uses one profile."""
    out = ["--qos-reliability", args.qos_reliability, "--qos-durability", args.qos_durability]
    out += ["--qos-history", args.qos_history]
    if args.qos_depth is not None:
        out += ["--qos-depth", str(args.qos_depth)]
    return out


def _qos(args: argparse.Namespace) -> Any:
    from .qos import QosProfile

    return QosProfile(
        reliability=args.qos_reliability,
        durability=args.qos_durability,
        history=args.qos_history,
        depth=args.qos_depth,
    )


def _node_timing(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--stale",
        type=_positive,
        default=0.5,
        metavar="S",
        help="odometry or heading older than S seconds: zero velocity (default: 0.5)",
    )
    p.add_argument(
        "--anchor-timeout",
        type=_positive,
        default=2.0,
        metavar="S",
        help="anchor detection older than S seconds is held and reported lost (default: 2)",
    )
    p.add_argument(
        "--window",
        type=_positive,
        default=1.0,
        metavar="S",
        help="a robot heard within S seconds is a neighbour (default: 1)",
    )
    p.add_argument(
        "--range",
        type=_metres,
        default=None,
        dest="neighbour_range",
        metavar="M",
        help="only robots whose reported position is within M metres are neighbours "
        "(default: any distance)",
    )
    p.add_argument(
        "--viz-period",
        type=_positive,
        default=0.5,
        metavar="S",
        help="seconds between markers, boundary and diagnostics (default: 0.5)",
    )


def add_parsers(sub: Any, common: Callable[..., None], zenoh_opts: Callable[..., None],
                run_id: Callable[..., None], robot_id: Callable[..., None]) -> None:  # fmt: skip
    """``node``, ``sim-robot`` and ``fleet``, with the option groups they share with ``robot``,
    ``world`` and ``launch`` (runtime/cli.py)."""
    node = sub.add_parser("node", help="one robot on wall clock, ROS 2 topics in and out")
    robot_id(node)
    common(node, positional=False)
    run_id(node)
    zenoh_opts(node, "peer")
    node.add_argument(
        "--drop",
        type=_probability,
        default=None,
        help="drop own gossip with prob. P (default: the scenario's network.drop)",
    )
    _ros_opts(node, node=True)
    _node_timing(node)

    sim = sub.add_parser("sim-robot", help="one simulated robot driver speaking ROS 2 topics")
    robot_id(sim)
    common(sim, positional=False)
    run_id(sim)
    zenoh_opts(sim, "peer")
    _ros_opts(sim, node=False)
    sim.add_argument(
        "--cmd-timeout",
        type=_positive,
        default=0.5,
        metavar="S",
        help="a command older than S seconds no longer drives the robot (default: 0.5)",
    )

    fleet = sub.add_parser("fleet", help="N sim-robots and N nodes on 127.0.0.1, no world")
    common(fleet, positional=True)
    fleet.add_argument(
        "--drop",
        type=_probability,
        default=None,
        help="gossip loss P at each node (default: the scenario's network.drop)",
    )
    fleet.add_argument(
        "--duration",
        type=_duration,
        default=None,
        metavar="S",
        help="wall-clock seconds of coverage once every node is up (default: steps · dt)",
    )
    fleet.add_argument(
        "--restart",
        type=_fault,
        action="append",
        default=[],
        metavar="ROBOT@S",
        help="kill robot ROBOT's node S seconds into the coverage and start it again "
        "(repeatable; default: none)",
    )
    fleet.add_argument(
        "--kill-driver",
        type=_fault,
        action="append",
        default=[],
        metavar="ROBOT@S",
        help="kill robot ROBOT's driver S seconds into the coverage: the robot dies, the cost "
        "is the survivors' (repeatable; default: none)",
    )
    _qos_opts(fleet)
    fleet.add_argument("--json", action="store_true", help="print the summary as JSON")


def _scenario_and_options(args: argparse.Namespace) -> tuple[Any, dict[str, Any], str | None]:
    from .cli import _node_options, _runtime_scenario

    scenario = _runtime_scenario(args)
    n = scenario.robots.count
    if not 0 <= args.robot_id < n:
        fail(f"--id: must be in [0, {n - 1}] (robots.count = {n}); got {args.robot_id}")
    options, warning = _node_options(args, scenario)
    ros = {
        "namespace": args.namespace,
        "domain_id": args.domain_id,
        "rate": args.rate,
        "odom_topic": args.odom_topic,
        "anchor_topic": args.anchor_topic,
        "imu_topic": args.imu_topic,
        "cmd_topic": args.cmd_topic,
        "odom_frame": args.odom_frame,
        "base_frame": args.base_frame,
        "qos": _qos(args),
    }
    return scenario, {**options, **ros, "robot_id": args.robot_id}, warning


def node_command(args: argparse.Namespace) -> int:
    """``anchorcov node``: one robot until SIGINT / SIGTERM (:mod:`.node`)."""
    _, options, warning = _scenario_and_options(args)
    from .cli import _start_node, serve  # after the checks, as a robot's (cli.robot_command)
    from .node import CoverageNode, CoverageNodeOptions

    opts = CoverageNodeOptions(
        **options,
        drop=args.drop,
        markers_topic=args.markers_topic,
        boundary_topic=args.boundary_topic,
        diagnostics_topic=args.diagnostics_topic,
        stale=args.stale,
        anchor_timeout=args.anchor_timeout,
        window=args.window,
        neighbour_range=args.neighbour_range,
        viz_period=args.viz_period,
    )
    serve(_start_node(CoverageNode, opts), warning)


def sim_robot_command(args: argparse.Namespace) -> int:
    """``anchorcov sim-robot``: one simulated driver until SIGINT / SIGTERM (:mod:`.simrobot`)."""
    _, options, warning = _scenario_and_options(args)
    from .cli import _start_node, serve  # after the checks, as a robot's (cli.robot_command)
    from .simrobot import SimRobot, SimRobotOptions

    options.pop("key")  # a driver's topics are the robot's own stack: not team-signed
    opts = SimRobotOptions(**options, cmd_timeout=args.cmd_timeout)
    serve(_start_node(SimRobot, opts), warning)


def fleet_command(args: argparse.Namespace) -> int:
    """``anchorcov fleet SCENARIO`` (:func:`.fleet.fleet`)."""
    from .cli import _runtime_key, _runtime_scenario
    from .fleet import FleetOptions, fleet
    from .launch import MAX_LAUNCH_ROBOTS

    scenario = _runtime_scenario(args)
    _, warning = _runtime_key(args)
    if warning is not None:
        log(warning)
    n = scenario.robots.count
    if n > MAX_LAUNCH_ROBOTS:
        fail(f"fleet: at most {MAX_LAUNCH_ROBOTS} robots on one host; got robots.count = {n}")
    if scenario.density.kind != "uniform" or args.method not in ("aoc", "aoc-nc"):
        fail(
            "fleet: the nodes take density.kind = 'uniform' and --method aoc or aoc-nc only; "
            f"got {scenario.density.kind!r} and {args.method!r}"
        )
    if not scenario.anchor.is_static:
        # Its cost is measured on the workspace around the anchor's start (fleet.py).
        fail("fleet: the anchor must be static (anchor.waypoints empty); got a moving anchor")
    opts = FleetOptions(
        scenario=args.scenario,
        overrides=list(args.overrides),
        method=args.method,
        seed=args.seed,
        drop=args.drop,
        key_file=args.key_file,
        team=args.team,
        duration=args.duration,
        restart=list(args.restart),
        kill_driver=list(args.kill_driver),
        ros_args=qos_arguments(args),
    )
    try:
        summary = fleet(opts, log=log)
    except (RuntimeError, ValueError) as exc:
        fail(str(exc).splitlines()[0])
    if args.json:
        print(json.dumps(summary), flush=True)
    else:
        print_table(scenario.name, [summary])
    return 0

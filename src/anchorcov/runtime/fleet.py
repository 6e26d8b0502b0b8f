"""``anchorcov fleet``: N simulated robots (:mod:`.simrobot`) and N robot nodes (:mod:`.node`) on
127.0.0.1, with no world process, and the final coverage cost measured from truth.

This process hosts the Zenoh router (``tcp/127.0.0.1:<free port>``); every driver and node is
a client of it. It waits until every node reports ``covering`` in its diagnostics (all inputs
present), lets the fleet run ``steps · dt`` seconds of wall clock, stops every process and
reads the drivers' reports, whose true final poses are the only truth it uses: the cost
``H(p)`` on the trial's reference workspace (``metrics.workspace``) and the optimum ``H*``
(best Lloyd fixed point from the start and ``metrics.restarts`` random starts, then polished
from the final configuration), as ``anchorcov run`` computes them (sim/metrics.py).

Faults on a schedule, in seconds after every node first covers: ``restart`` kills a node
(SIGKILL, a crash) and starts it again at once, with the same arguments; its robot stands
still meanwhile (the driver's own command timeout), and the fleet reports when its
diagnostics again show it covering on the team's boundary (``rejoined_s``, to the diagnostics'
period). ``kill_driver`` kills a robot's driver (SIGKILL): the robot is gone, its node goes on
with stale odometry, and the cost and the optimum are then those of the survivors, on their
own Voronoi partition of the workspace (the dead robot covers nothing).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np

from .. import _signals
from . import forkserver
from .launch import Child, _environment, _spawn, free_port, new_run_id

__all__ = ["FleetOptions", "fleet", "fleet_summary"]

#: How long the fleet waits for every node to have all its inputs, seconds.
STARTUP_TIMEOUT_S = 60.0


@dataclass
class FleetOptions:
    """What ``anchorcov fleet`` starts."""

    scenario: str
    overrides: list[str] = field(default_factory=list)
    method: str = "aoc"
    seed: int | None = None
    drop: float | None = None
    key_file: str | None = None
    team: str = "team"
    #: Wall-clock seconds the fleet covers once every node is up; None: steps · dt.
    duration: float | None = None
    #: Extra arguments for every node (e.g. ``["--stale", "0.5"]``).
    node_args: list[str] = field(default_factory=list)
    #: ``(robot, seconds)``: kill that robot's node at that time and start it again.
    restart: list[tuple[int, float]] = field(default_factory=list)
    #: ``(robot, seconds)``: kill that robot's driver at that time (the robot dies).
    kill_driver: list[tuple[int, float]] = field(default_factory=list)
    #: Arguments for every node and driver alike: the ROS 2 QoS profile of their topics
    #: (``--qos-*``, :func:`.node_cli.qos_arguments`), which both sides of a topic must share.
    ros_args: list[str] = field(default_factory=list)
    #: Fork the nodes and drivers from one process that has imported them already
    #: (:mod:`.forkserver`); False: a new interpreter each.
    fork_server: bool = True


def check_faults(
    what: str, faults: list[tuple[int, float]], robots: int, duration: float
) -> list[tuple[int, float]]:
    """``faults`` sorted by time, or ValueError in one line: each robot in ``[0, robots − 1]``
    (at most once), each time in ``[0, duration)``."""
    seen = set()
    for robot, at in faults:
        if not 0 <= robot < robots:
            raise ValueError(
                f"fleet: {what} {robot}@{at:g}: the robot must be in [0, {robots - 1}]"
            )
        if not (math.isfinite(at) and 0.0 <= at < duration):
            raise ValueError(
                f"fleet: {what} {robot}@{at:g}: the time must be in [0, {duration:g}) s "
                "(the duration)"
            )
        if robot in seen:
            raise ValueError(f"fleet: {what}: robot {robot} is named twice")
        seen.add(robot)
    return sorted(faults, key=lambda f: f[1])


def _pump(stream: IO[str], sink: list[str]) -> None:
    for line in stream:
        sink.append(line)


def fleet(opts: FleetOptions, log: Any = lambda _: None) -> dict[str, Any]:
    """Run the fleet; returns ``run --json``'s keys computed from the drivers' true final
    positions, plus ``team_path = "fleet"``, the nodes' reports (``nodes``), the drivers'
    (``drivers``) and the ``run_id``. RuntimeError if a process fails or never gets going."""
    import zenoh

    from ..experiments import load_scenario
    from . import rosmsg
    from .node import DIAGNOSTICS_TYPE, default_namespace
    from .ros import ros_topic_key
    from .rosgraph import resolve_topic
    from .session import session_config

    s = load_scenario(opts.scenario, opts.overrides)
    seed = s.seed if opts.seed is None else opts.seed
    n = s.robots.count
    duration = s.steps * s.dt if opts.duration is None else opts.duration
    restarts = check_faults("--restart", opts.restart, n, duration)
    kills = check_faults("--kill-driver", opts.kill_driver, n, duration)
    if len(kills) == n:
        raise ValueError("fleet: --kill-driver: every driver is named; one robot must survive")
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    run_id = new_run_id()
    common = ["--scenario", opts.scenario, "--method", opts.method, "--team", opts.team]
    common += ["--run-id", run_id]
    common += ["--seed", str(seed), "--mode", "client", "--connect", endpoint]
    for o in opts.overrides:
        common += ["--set", o]
    router = zenoh.open(session_config("router", [endpoint], None, None))
    log(f"fleet: the router listens on {endpoint}")
    covering: set[int] = set()
    #: Each robot's radius in its latest diagnostics that said ``covering``.
    radius: dict[int, str] = {}
    #: Restarted robot → when it was restarted (wall clock, ns: the diagnostics' stamps) and
    #: how long until its diagnostics first said it covered on the team's boundary (s).
    rejoin: dict[int, list[Any]] = {}
    lock = threading.Condition()
    t = rosmsg.ros_type(DIAGNOSTICS_TYPE)

    def on_diagnostics(sample: Any) -> None:
        try:
            msg = rosmsg.decode(sample.payload.to_bytes(), DIAGNOSTICS_TYPE)
        except ValueError:
            return
        for st in msg.status:
            if st.message == "covering":
                # Another tool's diagnostics on the same topic name no robot of the team.
                tail = st.hardware_id.rsplit("_", 1)[-1]
                if not tail.isdecimal() or int(tail) >= n:
                    continue
                robot = int(tail)
                r = next((kv.value for kv in st.values if kv.key == "radius_m"), "")
                stamp = rosmsg.stamp_ns(msg.header.stamp)
                with lock:
                    back = rejoin.get(robot)
                    if back is not None and stamp <= back[0]:
                        continue  # the killed instance's, still on its way
                    covering.add(robot)
                    radius[robot] = r
                    others = {v for j, v in radius.items() if j != robot and j not in rejoin}
                    if back is not None and back[1] is None and others == {r}:
                        back[1] = 1e-9 * (stamp - back[0])
                    lock.notify_all()

    try:
        subs = [
            router.declare_subscriber(
                ros_topic_key(
                    resolve_topic("coverage/diagnostics", default_namespace(opts.team, i)),
                    type_name=t.dds_name,
                    type_hash=t.hash,
                ),
                on_diagnostics,
            )
            for i in range(n)
        ]
    except BaseException:
        # A refusal (a team name no topic takes) must not leave the router's threads running.
        router.close()
        raise
    procs: dict[str, Child] = {}
    server: forkserver.ForkServer | None = None
    outputs: dict[str, list[str]] = {}
    threads: list[threading.Thread] = []
    arguments: dict[str, list[str]] = {}

    def start(name: str, args: list[str]) -> None:
        p = _spawn(args, server)
        procs[name] = p
        arguments[name] = args
        for suffix, stream in ((".out", p.stdout), (".err", p.stderr)):
            sink = outputs[name + suffix] = []  # a restarted node's report is its own
            th = threading.Thread(target=_pump, args=(stream, sink), daemon=True)
            th.start()
            threads.append(th)

    key = [] if opts.key_file is None else ["--key-file", opts.key_file]
    drop = [] if opts.drop is None else ["--drop", repr(opts.drop)]
    ended = False  # the fleet ran its time: its fork server may serve the next one
    try:
        if opts.fork_server:
            run = (opts.scenario, list(opts.overrides), opts.method)  # what it warms
            server = forkserver.acquire(_environment(), run)
        for i in range(n):
            ros = opts.ros_args
            start(f"driver{i}", ["sim-robot", *common, *ros, "--id", str(i)])
            start(f"node{i}", ["node", *common, *ros, *key, *drop, "--id", str(i), *opts.node_args])
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        with lock:
            while len(covering) < n:
                _check_alive(procs, outputs)
                if time.monotonic() > deadline:
                    raise RuntimeError(
                        f"fleet: only {len(covering)} of {n} nodes had their inputs within "
                        f"{STARTUP_TIMEOUT_S:g} s"
                    )
                lock.wait(0.1)
        log(f"fleet: all {n} nodes covering; running {duration:g} s")
        began = time.monotonic()
        began_wall = time.time()  # the drivers' tracks are stamped with wall clock
        end = began + duration
        events = sorted(
            [(at, "restart", i) for i, at in restarts] + [(at, "kill", i) for i, at in kills]
        )
        while time.monotonic() < end:
            while events and time.monotonic() - began >= events[0][0]:
                at, kind, i = events.pop(0)
                name = f"node{i}" if kind == "restart" else f"driver{i}"
                _kill(procs.pop(name))  # no longer checked, nor asked for a report
                if kind == "restart":
                    with lock:
                        covering.discard(i)
                        radius.pop(i, None)
                        rejoin[i] = [time.time_ns(), None]
                    start(name, arguments[name])
                log(f"fleet: {at:g} s: {'node' if kind == 'restart' else 'driver'} {i} "
                    f"{'restarted' if kind == 'restart' else 'killed'}")  # fmt: skip
            _check_alive(procs, outputs)
            wake = end if not events else min(end, began + events[0][0])
            time.sleep(min(0.2, max(0.0, wake - time.monotonic())))
        ended = True
    finally:
        with _signals.deferred() as late:
            _stop(list(procs.values()))
            forkserver.release(server, reuse=ended)
            for th in threads:
                th.join(timeout=1.0)
            for sub in subs:
                with contextlib.suppress(Exception):
                    sub.undeclare()
            with contextlib.suppress(Exception):
                router.close()
    late.raise_if_set()
    dead = {i for i, _ in kills}
    survivors = [i for i in range(n) if i not in dead]
    drivers = [_report(outputs.get(f"driver{i}.out", [])) for i in survivors]
    nodes = [_report(outputs.get(f"node{i}.out", [])) for i in range(n)]
    if any(d is None for d in drivers):
        missing = [i for i, d in zip(survivors, drivers, strict=True) if d is None]
        raise RuntimeError(f"fleet: driver {missing[0]} printed no report")
    positions = np.array([d["true_pose"][:2] for d in drivers if d is not None])
    summary = fleet_summary(
        s, opts.method, seed, positions, [x for x in nodes if x], survivors=survivors
    )
    summary |= fleet_history(
        s, seed, [d["track"] for d in drivers if d is not None], began_wall, duration,
        summary["optimal_cost"], [(nodes[i] or {}).get("converged_changes") for i in survivors],
    )  # fmt: skip
    summary |= _message_counts([x for x in nodes if x])
    for d in drivers:
        if d is not None:
            d["track"] = len(d["track"])  # the samples, in the summary: their count
    summary |= {"team_path": "fleet", "duration_s": duration, "run_id": run_id}
    summary["restarts"] = [
        {
            "robot": i,
            "at_s": at,
            "rejoined_s": rejoin[i][1],
        }
        for i, at in restarts
    ]
    summary["killed_drivers"] = [{"robot": i, "at_s": at} for i, at in kills]
    summary |= {"survivors": survivors, "drivers": drivers, "nodes": nodes}
    return summary


def fleet_summary(
    s: Any,
    method: str,
    seed: int,
    positions: Any,
    nodes: list[dict[str, Any]],
    survivors: list[int] | None = None,
) -> dict[str, Any]:
    """``run --json``'s keys that one final state gives, from the true ``positions`` (M, 2) of
    the robots ``survivors`` (default: all N): cost and optimum of those M robots on the trial's
    reference workspace (the optimum from their own start, :func:`~..sim.metrics.optimal_cost`),
    regret, the agreed boundary (the nodes' mean), its error, the true centroid distance and the
    closest pair in the final state (:func:`fleet_history` has the closest approach)."""
    from ..agent.consensus import weighted_circular_mean
    from ..sim.metrics import coverage_state, optimal_cost, separation

    start, region, density = reference_workspace(s, seed)
    alive = list(range(s.robots.count)) if survivors is None else list(survivors)
    rng = np.random.default_rng(start.seeds["metrics"])
    cost, dist = coverage_state(positions, region, density)
    h_star, _, ok = optimal_cost(start.poses[alive, :2], region, density, s.metrics.restarts, rng)
    h_end, _, ok_end = optimal_cost(positions, region, density, 0, rng)
    if h_end < h_star:
        h_star, ok = h_end, ok and ok_end
    radii = [float(x["radius"]) for x in nodes]
    angles = [math.radians(float(x["angle_deg"])) for x in nodes]
    agreed_r = float(np.mean(radii)) if radii else float("nan")
    agreed_theta = math.atan2(np.sin(angles).mean(), np.cos(angles).mean()) if angles else 0.0
    spread = [abs(math.remainder(a - agreed_theta, 2.0 * math.pi)) for a in angles]
    target_r, _ = weighted_circular_mean(
        start.proposals[:, 0], start.proposals[:, 1], start.weights
    )
    min_distance, _ = separation(positions, 0.0)
    return {
        "method": method,
        "seed": seed,
        "final_cost": float(cost),
        "optimal_cost": float(h_star),
        "final_regret": float(cost - h_star),
        "consensus_error": float(np.ptp(radii)) if radii else None,
        "angle_disagreement_deg": math.degrees(max(spread)) if spread else None,
        "agreed_radius": agreed_r if radii else None,
        "agreed_angle_deg": math.degrees(agreed_theta),
        "radius_error": agreed_r - s.workspace.radius if radii else None,
        "target_radius": float(target_r) if method == "aoc" else None,
        "final_centroid_distance": float(np.max(dist)),
        "min_distance": float(min_distance) if math.isfinite(min_distance) else None,
        "final_positions": positions.tolist(),
        "optimum_converged": bool(ok),
    }


def reference_workspace(s: Any, seed: int) -> tuple[Any, Any, Any]:
    """The trial's start (:func:`~..experiments.runner.trial_start`), the workspace truth is
    measured on (``metrics.workspace``: nominal or agreed) and the density, as ``run``'s."""
    from ..experiments.runner import build_density, reference_boundary, trial_start
    from ..geometry import Square

    start = trial_start(s, seed)
    r_ref, theta_ref = reference_boundary(s, start)
    region = Square(np.asarray(s.anchor.position, dtype=np.float64), r_ref, theta_ref)
    return start, region, build_density(s)


def fleet_history(
    s: Any,
    seed: int,
    tracks: list[list[list[float]]],
    began: float,
    duration: float,
    h_star: float,
    converged: list[list[float] | None] | None = None,
) -> dict[str, Any]:
    """``run --json``'s keys that need the history, from the drivers' true ``tracks``
    (``[t, x, y]`` rows, wall-clock s) sampled every ``dt`` from ``began`` for ``duration``
    seconds (``steps`` = duration / dt samples after the first, each driver's position
    interpolated between its own steps): ``cumulative_regret`` Σ (H − H*) over the samples
    after the first (as ``run``: not scaled by dt), the closest approach ``min_distance`` and
    the contact episodes ``collisions`` (pairs closer than 2 ``collision_radius``,
    :class:`~..sim.metrics.ContactLog`). Cost and regret are those of the tracked robots.
    ``converged``: each tracked robot's node's ``converged_changes`` (wall-clock times at which
    its stopping rule began and stopped holding); ``converged_step`` is the first sample at
    which every one held (the agents' view, as ``run``'s), None if none did or a node left no
    report."""
    from ..experiments.runner import robot_radius
    from ..sim.metrics import ContactLog, coverage_state

    steps = int(duration / s.dt + 1e-9)
    times = began + s.dt * np.arange(steps + 1)
    paths = [np.asarray(t, dtype=np.float64).reshape(-1, 3) for t in tracks]
    if not paths or any(p.shape[0] == 0 for p in paths):
        return {"steps": steps, "cumulative_regret": None, "converged_step": None}
    states = np.stack(
        [np.column_stack([np.interp(times, p[:, 0], p[:, 1]), np.interp(times, p[:, 0], p[:, 2])])
         for p in paths],
        axis=1,
    )  # fmt: skip
    _, region, density = reference_workspace(s, seed)
    contacts = ContactLog(robot_radius(s))
    regret = []
    for k, state in enumerate(states):
        contacts.record(state)
        if k > 0:
            regret.append(coverage_state(state, region, density)[0] - h_star)
    closest = min(contacts.min_distance)
    converged_step = None
    if converged and all(c is not None for c in converged):
        # Converged at t after an odd number of changes up to t.
        flags = np.array(
            [np.searchsorted(np.asarray(c), times, side="right") % 2 for c in converged]
        )
        every = np.flatnonzero(flags.all(axis=0))
        converged_step = int(every[0]) if every.size else None
    return {
        "steps": steps,
        "converged_step": converged_step,
        "cumulative_regret": float(np.sum(regret)),
        "min_distance": float(closest) if math.isfinite(closest) else None,
        "collisions": contacts.collisions,
        "collision_radius": contacts.radius,
    }


def _message_counts(nodes: list[dict[str, Any]]) -> dict[str, Any]:
    """The nodes' gossip summed: ``gossip_sent`` (messages put, each heard by every node
    listening: not ``run``'s ``messages_sent``, which counts one per link and round),
    ``gossip_received`` (messages taken, every receiver counting its own) and, as ``run``
    counts them, ``consensus_failures``."""
    return {
        "gossip_sent": sum(int(x.get("gossip_sent", 0)) for x in nodes),
        "gossip_received": sum(int(x.get("gossip_received", 0)) for x in nodes),
        "consensus_failures": sum(bool(x.get("consensus_failed")) for x in nodes),
    }


def _report(lines: list[str]) -> dict[str, Any] | None:
    for line in reversed(lines):
        if line.startswith("{"):
            with contextlib.suppress(json.JSONDecodeError):
                return json.loads(line)
    return None


def _check_alive(procs: dict[str, Child], outputs: dict[str, list[str]]) -> None:
    for name, p in procs.items():
        if p.poll() is not None:
            err = [ln.strip() for ln in outputs.get(name + ".err", []) if ln.strip()]
            raise RuntimeError(
                f"fleet: {name} exited early (exit {p.returncode}): {err[-1] if err else ''}"
            )


def _kill(p: Child) -> None:
    """SIGKILL ``p``'s process group (a crash: no report, no last command) and reap it."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(p.pid, signal.SIGKILL)
    p.wait()


def _stop(procs: list[Child], grace: float = 2.0) -> None:
    """SIGTERM every process group, SIGKILL what is left after ``grace`` seconds."""
    for p in procs:
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
    deadline = time.monotonic() + grace
    for p in procs:
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()

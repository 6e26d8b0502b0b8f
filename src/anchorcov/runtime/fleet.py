"""``anchorcov fleet``: N simulated robots (:mod:`.simrobot`) and N robot nodes (:mod:`.node`) on
127.0.0.1, with no world process, and the final coverage cost measured from truth.

This process hosts the Zenoh router (``tcp/127.0.0.1:<free port>``); every driver and node is
a client of it. It waits until every node reports ``covering`` in its diagnostics (all inputs
present), lets the fleet run ``steps · dt`` seconds of wall clock, stops every process and
reads the drivers' reports, whose true final poses are the only truth it uses: the cost
``H(p)`` on the trial's reference workspace (``metrics.workspace``) and the optimum ``H*``
(best Lloyd fixed point from the start and ``metrics.restarts`` random starts, then polished
from the final configuration), as ``anchorcov run`` computes them (sim/metrics.py).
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
from .launch import _spawn, free_port, new_run_id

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
                with lock:
                    covering.add(robot)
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
    procs: dict[str, subprocess.Popen[str]] = {}
    outputs: dict[str, list[str]] = {}
    threads: list[threading.Thread] = []

    def start(name: str, args: list[str]) -> None:
        p = _spawn(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        procs[name] = p
        for suffix, stream in ((".out", p.stdout), (".err", p.stderr)):
            sink = outputs.setdefault(name + suffix, [])
            th = threading.Thread(target=_pump, args=(stream, sink), daemon=True)
            th.start()
            threads.append(th)

    key = [] if opts.key_file is None else ["--key-file", opts.key_file]
    drop = [] if opts.drop is None else ["--drop", repr(opts.drop)]
    try:
        for i in range(n):
            start(f"driver{i}", ["sim-robot", *common, "--id", str(i)])
            start(f"node{i}", ["node", *common, *key, *drop, "--id", str(i), *opts.node_args])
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
        end = time.monotonic() + duration
        while time.monotonic() < end:
            _check_alive(procs, outputs)
            time.sleep(min(0.2, max(0.0, end - time.monotonic())))
    finally:
        with _signals.deferred() as late:
            _stop(list(procs.values()))
            for th in threads:
                th.join(timeout=1.0)
            for sub in subs:
                with contextlib.suppress(Exception):
                    sub.undeclare()
            with contextlib.suppress(Exception):
                router.close()
    late.raise_if_set()
    drivers = [_report(outputs.get(f"driver{i}.out", [])) for i in range(n)]
    nodes = [_report(outputs.get(f"node{i}.out", [])) for i in range(n)]
    if any(d is None for d in drivers):
        missing = [i for i, d in enumerate(drivers) if d is None]
        raise RuntimeError(f"fleet: driver {missing[0]} printed no report")
    positions = np.array([d["true_pose"][:2] for d in drivers])
    summary = fleet_summary(s, opts.method, seed, positions, [x for x in nodes if x])
    summary |= {"team_path": "fleet", "duration_s": duration, "run_id": run_id}
    summary |= {"drivers": drivers, "nodes": nodes}
    return summary


def fleet_summary(
    s: Any, method: str, seed: int, positions: Any, nodes: list[dict[str, Any]]
) -> dict[str, Any]:
    """``run --json``'s keys that one final state gives, from the true ``positions`` (N, 2):
    cost and optimum on the trial's reference workspace, regret, the agreed boundary (the
    nodes' mean), its error, the true centroid distance and the closest pair."""
    from ..experiments.runner import build_density, reference_boundary, trial_start
    from ..geometry import Square
    from ..sim.metrics import coverage_state, optimal_cost, separation

    start = trial_start(s, seed)
    r_ref, theta_ref = reference_boundary(s, start)
    region = Square(np.asarray(s.anchor.position, dtype=np.float64), r_ref, theta_ref)
    density = build_density(s)
    rng = np.random.default_rng(start.seeds["metrics"])
    cost, dist = coverage_state(positions, region, density)
    h_star, _, ok = optimal_cost(start.poses[:, :2], region, density, s.metrics.restarts, rng)
    h_end, _, ok_end = optimal_cost(positions, region, density, 0, rng)
    if h_end < h_star:
        h_star, ok = h_end, ok and ok_end
    radii = [float(x["radius"]) for x in nodes]
    angles = [math.radians(float(x["angle_deg"])) for x in nodes]
    agreed_r = float(np.mean(radii)) if radii else float("nan")
    agreed_theta = math.atan2(np.sin(angles).mean(), np.cos(angles).mean()) if angles else 0.0
    min_distance, _ = separation(positions, 0.0)
    return {
        "method": method,
        "seed": seed,
        "final_cost": float(cost),
        "optimal_cost": float(h_star),
        "final_regret": float(cost - h_star),
        "consensus_error": float(np.ptp(radii)) if radii else None,
        "agreed_radius": agreed_r if radii else None,
        "agreed_angle_deg": math.degrees(agreed_theta),
        "radius_error": agreed_r - s.workspace.radius if radii else None,
        "final_centroid_distance": float(np.max(dist)),
        "min_distance": float(min_distance) if math.isfinite(min_distance) else None,
        "final_positions": positions.tolist(),
        "optimum_converged": bool(ok),
    }


def _report(lines: list[str]) -> dict[str, Any] | None:
    for line in reversed(lines):
        if line.startswith("{"):
            with contextlib.suppress(json.JSONDecodeError):
                return json.loads(line)
    return None


def _check_alive(procs: dict[str, subprocess.Popen[str]], outputs: dict[str, list[str]]) -> None:
    for name, p in procs.items():
        if p.poll() is not None:
            err = [ln.strip() for ln in outputs.get(name + ".err", []) if ln.strip()]
            raise RuntimeError(
                f"fleet: {name} exited early (exit {p.returncode}): {err[-1] if err else ''}"
            )


def _stop(procs: list[subprocess.Popen[str]], grace: float = 2.0) -> None:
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

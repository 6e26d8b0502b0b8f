"""The simulated physical world for robot processes that have no hardware.

It holds ground truth (the same :class:`~anchorcov.sim.world.World` as the in-process engine,
built from the same scenario and seed), publishes each robot's observation on that robot's own
key, takes each robot's command, integrates the dynamics and records truth with the engine's
:class:`~anchorcov.sim.engine.Recorder`. A real robot replaces it with its own drivers.

Per step: the communication graph from true positions (over the robots alive), every robot's
:class:`~anchorcov.agent.observation.Observation` with the ids its radio hears, then the
commands of every live robot. A robot whose liveliness token vanished is dropped from the team:
it is no longer sent observations, heard by the others or moved (it stays where it stopped, and
truth's cost H(t) still counts it, as the engine's would); the summary then adds the survivors'
own cost and a fresh CVT of the survivors on the same workspace.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..agent.observation import Command
from ..experiments.config import Scenario
from ..experiments.runner import prepare
from ..sim.engine import Recorder, RunResult, SimulationError
from ..sim.metrics import coverage_state, optimal_cost
from ..sim.network import adjacency, is_connected, neighbours
from . import wire
from .session import TeamKeys, close_session, open_session, session_config

__all__ = ["WorldNode", "WorldOptions"]


@dataclass
class WorldOptions:
    """How the world process runs (from ``anchorcov world``)."""

    scenario: Scenario
    method: str = "aoc"
    seed: int = 0
    team: str = "team"
    key: bytes | None = None
    #: This run's id, bound into every HMAC tag with the team name ("" binds no run).
    run_id: str = ""
    mode: str = "router"
    listen: list[str] | None = None
    connect: list[str] | None = None
    zenoh_config: str | None = None
    #: Seconds to wait for every robot to be alive before step 0.
    startup_timeout: float = 60.0
    #: Seconds to wait for a step's commands (step 0 may run hundreds of consensus rounds).
    cmd_timeout: float = 120.0


class WorldNode:
    """The world's process (module docstring): ``run()`` steps the scenario and returns the
    :class:`RunResult`; ``close()`` releases the session."""

    def __init__(self, opts: WorldOptions, log: Callable[[str], None] = lambda _: None) -> None:
        self.opts = opts
        self.log = log
        self.trial = prepare(opts.scenario, opts.method, opts.seed)
        self.n = self.trial.world.n
        self.keys = TeamKeys(opts.team)
        self._key = None if opts.key is None else wire.TeamKey(opts.key, opts.team, opts.run_id)
        self.rejected = wire.DropCounter()
        self._cv = threading.Condition()
        self._alive: set[int] = set()
        self._ever: set[int] = set()
        self._rejoined: dict[int, int] = {}
        self._cmds: dict[int, wire.CmdEnvelope] = {}
        self._step = 0
        config = session_config(opts.mode, opts.listen, opts.connect, opts.zenoh_config)
        self.session = open_session(config)
        import zenoh

        block = zenoh.CongestionControl.BLOCK
        z = self.session
        self._subs = [
            z.declare_subscriber(self.keys.cmd("*"), self._on_cmd),
            z.liveliness().declare_subscriber(self.keys.alive("*"), self._on_alive, history=True),
        ]
        self._pubs = [
            z.declare_publisher(self.keys.obs(i), congestion_control=block) for i in range(self.n)
        ]
        self._token = z.liveliness().declare_token(self.keys.alive_world)

    # -- callbacks -------------------------------------------------------------------------
    def _on_cmd(self, sample: Any) -> None:
        try:
            env = wire.decode(sample.payload.to_bytes(), self._key)
        except wire.WireError as exc:
            with self._cv:
                self.rejected.count(exc.reason)
            return
        with self._cv:
            sender = TeamKeys.robot_of(str(sample.key_expr))
            if not isinstance(env, wire.CmdEnvelope) or sender != env.sender:
                self.rejected.count("kind" if not isinstance(env, wire.CmdEnvelope) else "sender")
                return
            if env.step != self._step or not 0 <= env.sender < self.n:
                self.rejected.count("stale")
                return
            self._cmds.setdefault(env.sender, env)
            self._cv.notify_all()

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        robot = TeamKeys.robot_of(str(sample.key_expr))
        if robot is None or not 0 <= robot < self.n:
            return
        with self._cv:
            if sample.kind == zenoh.SampleKind.PUT:
                if robot in self._ever and robot not in self._alive:
                    self._rejoined[robot] = self._step
                    self.log(f"world: robot {robot} is back")
                self._alive.add(robot)
                self._ever.add(robot)
            else:
                self._alive.discard(robot)
                self.log(f"world: robot {robot} is gone")
            self._cv.notify_all()

    # -- the loop ----------------------------------------------------------------------------
    def _await_team(self) -> None:
        deadline = time.monotonic() + self.opts.startup_timeout
        with self._cv:
            while len(self._alive) < self.n:
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = sorted(set(range(self.n)) - self._alive)
                    raise SimulationError(
                        f"world: robots {missing} did not come up within "
                        f"{self.opts.startup_timeout:g} s"
                    )
                self._cv.wait(min(left, 0.1))

    def _await_commands(self, expected: set[int]) -> dict[int, wire.CmdEnvelope]:
        deadline = time.monotonic() + self.opts.cmd_timeout
        with self._cv:
            while True:
                waiting = (expected & self._alive) - set(self._cmds)
                left = deadline - time.monotonic()
                if not waiting or left <= 0:
                    if waiting:
                        self.log(f"world: no command from robots {sorted(waiting)}")
                    cmds = dict(self._cmds)
                    self._cmds.clear()
                    self._step += 1
                    return cmds
                self._cv.wait(min(left, 0.1))

    def run(self, progress: Callable[[int], None] = lambda _: None) -> RunResult:
        """Step the scenario with the robot processes; ``progress(step)`` at each step's start."""
        trial = self.trial
        world, spec = trial.world, trial.spec
        self._await_team()
        record = Recorder(world, spec, trial.rngs)
        boundary = np.array([[a.config.radius, a.config.angle] for a in trial.agents])
        record_converged: list[bool] = []
        for step in range(spec.steps):
            progress(step)
            with self._cv:
                alive = set(self._alive)
            positions = world.positions
            if (
                step == 0
                and spec.require_connected
                and not is_connected(adjacency(spec.graph, positions, spec.comm_range))
            ):
                raise SimulationError(
                    f"network: the initial {spec.graph} graph is disconnected, but boundary "
                    "consensus needs a connected graph; allowed: a larger network.range or "
                    "another network.graph"
                )
            indptr, indices = neighbours(spec.graph, positions, spec.comm_range)
            key = self._key
            packets = []
            for i, obs in enumerate(world.observe(spec.exact_global)):
                if i not in alive:
                    continue
                heard = tuple(int(j) for j in indices[indptr[i] : indptr[i + 1]] if j in alive)
                packets.append((i, wire.encode_obs(obs, i, heard, key)))
            # Encoded first, then sent together: the robots start the step (and time it) as
            # close together as the transport allows, rather than one encode apart each.
            for i, packet in packets:
                self._pubs[i].put(packet)
            cmds = self._await_commands(alive)
            commands = [Command(0.0, 0.0, 0.0)] * self.n
            for i, env in cmds.items():
                commands[i] = env.command
                boundary[i] = (env.radius, env.angle)
            used = max((env.rounds for env in cmds.values()), default=0)
            all_converged = bool(cmds) and all(cmds[i].converged for i in cmds)
            all_converged = all_converged and set(cmds) >= alive
            record_converged.append(all_converged)
            record.step(step, boundary.copy(), used, all_converged)
            world.advance(commands, spec.dt)
            record.snapshot()
            if spec.stop_on_convergence and record.converged_step is not None:
                break
        extra: dict[str, Any] = {
            "team_path": "runtime",
            "rejected_messages": self.rejected.total,
            # The last step at which every live robot's own test ‖C_i − p_i‖ ≤ ε passed (in
            # its frame; with anchor noise re-drawn each step the test flickers near ε).
            "last_converged_step": max(
                (k for k, ok in enumerate(record_converged) if ok), default=None
            ),
        }
        if self._rejoined:
            # The step at which the last robot to come back was seen again (a scalar: the
            # summary keeps scalars only).
            extra["rejoined_step"] = max(self._rejoined.values())
        with self._cv:
            survivors = sorted(self._alive)
        if len(survivors) < self.n:
            extra.update(self._survivors(survivors))
        return record.result(
            method=trial.method,
            seed=trial.seed,
            proposals=trial.start.proposals,
            target=trial.target,
            consensus=any(a.config.consensus is not None for a in trial.agents),
            extra=extra,
        )

    def _survivors(self, survivors: list[int]) -> dict[str, Any]:
        """With robots gone: the survivors' own coverage cost on the nominal workspace, and a
        fresh CVT of the survivors (Lloyd from their positions and the scenario's restarts,
        from a generator of its own so the run's streams are untouched)."""
        world = self.trial.world
        region, density = world.nominal_workspace(), world.density
        lost = self.n - len(survivors)
        extra: dict[str, Any] = {"survivors": len(survivors), "lost_robots": lost}
        if not survivors:
            return extra
        p = world.positions[survivors]
        cost, _ = coverage_state(p, region, density)
        rng = np.random.default_rng([self.trial.seed, 0x5A7E])
        best, _, _ = optimal_cost(p, region, density, max(self.trial.spec.restarts, 5), rng)
        extra.update(survivor_cost=float(cost), survivor_optimal=float(best))
        return extra

    def close(self) -> None:
        close_session(self.session, self._token, self._subs)

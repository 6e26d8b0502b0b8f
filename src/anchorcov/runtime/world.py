"""The simulated physical world for robot processes that have no hardware.

It holds ground truth (the same :class:`~anchorcov.sim.world.World` as the in-process engine,
built from the same scenario and seed), publishes each robot's observation on that robot's own
key, takes each robot's command, integrates the dynamics and records truth with the engine's
:class:`~anchorcov.sim.engine.Recorder`. A real robot replaces it with its own drivers.

Per step: the communication graph from true positions (over the robots alive), every robot's
:class:`~anchorcov.agent.observation.Observation` with the ids its radio hears, then the
commands of every live robot.

**Who is in the team.** A robot is present once the world has a fresh hello from it (its
heartbeat, ``wire.encode_hello``; with a team key an authenticated one), never on its liveliness
token alone: anyone on the router can declare a token on any key, and Zenoh merges tokens on one
key, so a phantom token also hides the real one's disappearance. A hello is fresh if its
incarnation (one per robot process) is new or its sequence number rises: a replayed copy proves
nothing. A robot is lost when its token vanishes (a vanishing token cannot be forged: Zenoh
removes it only when every session holding it is gone), when no fresh hello or command came for
``silence_timeout`` seconds, or when its command for a step did not come within ``cmd_timeout``
(that process is then not taken back; a new one, a new incarnation, is). A token without fresh
hellos for ``silence_timeout`` is ignored and counted as a rejected message (reason
``"token"``). A lost robot is no longer sent observations, heard by the others or moved (it stays
where it stopped, and truth's cost H(t) still counts it, as the engine's would); one whose
hellos come back (a restart, or the same process after a silence) rejoins at the next step. The
summary then adds the survivors' own cost and a fresh CVT of the survivors on the same
workspace.

The world beats too (hellos from ``WORLD_ID`` on ``…/world/hello``), so that a robot can tell a
live world from a phantom token on its key.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..agent.observation import Command
from ..experiments.runner import prepare
from ..sim.engine import Recorder, RunResult, SimulationError, StepReport, drive
from ..sim.metrics import coverage_state, optimal_cost
from . import wire
from .session import Heartbeat, NodeOptions, TeamKeys, close_session, open_node_session

__all__ = ["WorldNode", "WorldOptions"]


@dataclass(kw_only=True)
class WorldOptions(NodeOptions):
    """How the world process runs (from ``anchorcov world``): :class:`.session.NodeOptions`
    (in router mode by default) and these (keywords only)."""

    mode: str = "router"
    #: Seconds to wait for every robot to be alive before step 0.
    startup_timeout: float = 60.0
    #: Seconds to wait for a step's commands (step 0 may run hundreds of consensus rounds).
    cmd_timeout: float = 120.0
    #: Seconds without a fresh hello or command after which a robot is lost (its hellos come
    #: every 0.25 s), and a liveliness token without hellos is counted as rejected.
    silence_timeout: float = 5.0
    #: Least wall-clock seconds from one step's start to the next (0: the next step starts as
    #: soon as the commands are in). The scenario's ``dt`` runs the world in real time, for
    #: watching it; a long period also leaves the CPU to whatever else runs (a robot process
    #: starting up while its team steps on).
    step_period: float = 0.0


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
        #: The robots present (module docstring), those ever present, when each came back.
        self._alive: set[int] = set()
        self._ever: set[int] = set()
        self._rejoined: dict[int, int] = {}
        #: Per robot: its process's incarnation and last hello number, when (monotonic) it was
        #: last heard from (a fresh hello, or a command), the incarnations it has left behind,
        #: and the one that missed a step's command (not taken back).
        self._incarnation: dict[int, int] = {}
        self._seq: dict[int, int] = {}
        self._heard: dict[int, float] = {}
        self._retired: dict[int, set[int]] = {}
        self._stalled: dict[int, int] = {}
        #: Robots whose liveliness token is present, since when; those counted as rejected.
        self._tokens: dict[int, float] = {}
        self._judged: set[int] = set()
        self._cmds: dict[int, wire.CmdEnvelope] = {}
        self._step = 0
        #: During :meth:`run`: each robot's last reported (r, θ), its last reported workspace
        #: centre (own frame) with the transform that places it in the world (:meth:`step`),
        #: and per step whether every live robot's own ‖C_i − p_i‖ ≤ ε test passed.
        self._boundary = np.zeros((self.n, 2))
        # When the next step may start (``step_period``); None before the first.
        self._due: float | None = None
        self._centres: np.ndarray | None = None
        self._frames = np.zeros((self.n, 3))
        self._converged: list[bool] = []
        self.session = open_node_session(opts, log, "world", "--listen tcp/127.0.0.1:PORT")
        import zenoh

        block = zenoh.CongestionControl.BLOCK
        z = self.session
        self._subs = [
            z.declare_subscriber(self.keys.cmd("*"), self._on_cmd),
            z.declare_subscriber(self.keys.hello("*"), self._on_hello),
            z.liveliness().declare_subscriber(self.keys.alive("*"), self._on_alive, history=True),
        ]
        self._pubs = [
            z.declare_publisher(self.keys.obs(i), congestion_control=block) for i in range(self.n)
        ]
        # The world's own heartbeat (the robots stop when it stops), then its token.
        self._heartbeat = Heartbeat(z, self.keys.world_hello, wire.WORLD_ID, self._key, 0.25)
        self._heartbeat.start()
        self._token = z.liveliness().declare_token(self.keys.alive_world)

    # -- callbacks -------------------------------------------------------------------------
    def _decoded(self, sample: Any) -> Any:
        """The sample's envelope, or None once a malformed or forged one is counted."""
        try:
            return wire.decode(sample.payload.to_bytes(), self._key)
        except wire.WireError as exc:
            with self._cv:
                self.rejected.count(exc.reason)
            return None

    def _on_cmd(self, sample: Any) -> None:
        env = self._decoded(sample)
        if env is None:
            return
        with self._cv:
            sender = TeamKeys.robot_of(str(sample.key_expr))
            if not isinstance(env, wire.CmdEnvelope) or sender != env.sender:
                self.rejected.count("kind" if not isinstance(env, wire.CmdEnvelope) else "sender")
                return
            if env.step != self._step or not 0 <= env.sender < self.n:
                self.rejected.count("stale")
                return
            self._heard[env.sender] = time.monotonic()
            self._cmds.setdefault(env.sender, env)
            self._cv.notify_all()

    def _on_hello(self, sample: Any) -> None:
        env = self._decoded(sample)
        if env is None:
            return
        with self._cv:
            if not isinstance(env, wire.HelloEnvelope):
                self.rejected.count("kind")
                return
            robot = env.sender
            if TeamKeys.robot_of(str(sample.key_expr)) != robot:
                self.rejected.count("sender")
                return
            if not 0 <= robot < self.n:
                self.rejected.count("stale")
                return
            retired = self._retired.setdefault(robot, set())
            current = self._incarnation.get(robot)
            if env.incarnation in retired or self._stalled.get(robot) == env.incarnation:
                self.rejected.count("stale")
                return
            if env.incarnation == current and env.seq <= self._seq[robot]:
                self.rejected.count("stale")  # a copy of a hello seen: proves nothing
                return
            restarted = current is not None and env.incarnation != current
            if restarted:
                retired.add(current)  # a new process for this id: the old one is over
            self._incarnation[robot] = env.incarnation
            self._seq[robot] = env.seq
            self._heard[robot] = time.monotonic()
            self._judged.discard(robot)
            if robot not in self._alive or restarted:
                if robot in self._ever:
                    self._rejoined[robot] = self._step
                    self.log(f"world: robot {robot} is back")
                self._alive.add(robot)
                self._ever.add(robot)
                self._cv.notify_all()

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        robot = TeamKeys.robot_of(str(sample.key_expr))
        if robot is None or not 0 <= robot < self.n:
            return
        with self._cv:
            if sample.kind == zenoh.SampleKind.PUT:
                # Not presence (module docstring): only a deadline for its hellos.
                self._tokens[robot] = time.monotonic()
            else:
                self._tokens.pop(robot, None)
                self._judged.discard(robot)
                self._lose(robot, "gone")
            self._cv.notify_all()

    # -- presence (call with the lock held) ----------------------------------------------------
    def _lose(self, robot: int, why: str) -> None:
        if robot in self._alive:
            self._alive.discard(robot)
            self.log(f"world: robot {robot} is {why}")

    def _sweep(self) -> None:
        """Lose the robots silent for ``silence_timeout``; count each liveliness token that has
        been present that long without a fresh hello from its robot."""
        now = time.monotonic()
        quiet = self.opts.silence_timeout
        for robot in sorted(self._alive):
            if now - self._heard.get(robot, -math.inf) > quiet:
                self._lose(robot, f"lost: no hello or command for {quiet:g} s")
        for robot, since in sorted(self._tokens.items()):
            if robot in self._judged:
                continue
            if now - max(since, self._heard.get(robot, -math.inf)) > quiet:
                self._judged.add(robot)
                self.rejected.count("token")
                what = "authenticated " if self._key is not None else ""
                self.log(
                    f"world: robot {robot}'s liveliness token is ignored: no {what}hello "
                    f"from it for {quiet:g} s"
                )

    # -- the loop ----------------------------------------------------------------------------
    def _await_team(self) -> None:
        deadline = time.monotonic() + self.opts.startup_timeout
        with self._cv:
            while True:
                self._sweep()
                if len(self._alive) >= self.n:
                    return
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = sorted(set(range(self.n)) - self._alive)
                    phantoms = sorted(set(missing) & set(self._tokens))
                    why = f" (robots {phantoms}: a liveliness token, no hello)" if phantoms else ""
                    raise SimulationError(
                        f"world: robots {missing} did not come up within "
                        f"{self.opts.startup_timeout:g} s{why}"
                    )
                self._cv.wait(min(left, 0.1))

    def _await_commands(self, expected: set[int]) -> dict[int, wire.CmdEnvelope]:
        deadline = time.monotonic() + self.opts.cmd_timeout
        with self._cv:
            while True:
                self._sweep()
                waiting = (expected & self._alive) - set(self._cmds)
                left = deadline - time.monotonic()
                if not waiting or left <= 0:
                    for robot in sorted(waiting):
                        # Alive by its hellos but not acting: that process is not taken back.
                        self._stalled[robot] = self._incarnation.get(robot, 0)
                        self._lose(robot, f"lost: no command for step {self._step}")
                    cmds = dict(self._cmds)
                    self._cmds.clear()
                    self._step += 1
                    return cmds
                self._cv.wait(min(left, 0.1))

    def run(
        self,
        progress: Callable[[int], None] = lambda _: None,
        watch: Callable[[Recorder], None] | None = None,
    ) -> RunResult:
        """Step the scenario with the robot processes; ``progress(step)`` at each step's start,
        ``watch(record)`` (the live viewer's hook) once each state is recorded, the initial one
        included: the :class:`~anchorcov.sim.engine.Recorder` of every state so far.

        The engine's own loop (:func:`~anchorcov.sim.engine.drive`) steps it, with this node
        as its stepper (:meth:`step`): the same graphs, initial-graph check, recording and
        stopping rule as an in-process run."""
        trial = self.trial
        world, spec = trial.world, trial.spec
        self._await_team()
        record = Recorder(world, spec, trial.rngs)
        self._boundary = np.array([[a.config.radius, a.config.angle] for a in trial.agents])
        self._centres = None
        self._converged = []
        step_start = progress
        if watch is not None:

            def step_start(k: int) -> None:
                watch(record)  # state k is recorded when step k starts
                progress(k)

        drive(world, self, spec, record, step_start)
        if watch is not None:
            watch(record)
        record_converged = self._converged
        extra: dict[str, Any] = {
            "team_path": "runtime",
            "rejected_messages": self.rejected.total,
            # Liveliness tokens without (authenticated) hellos, among the rejected messages.
            "rejected_tokens": self.rejected["token"],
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

    def step(self, step: int, graph: tuple[np.ndarray, np.ndarray], max_rounds: int) -> StepReport:
        """One step for :func:`~anchorcov.sim.engine.drive` (a
        :class:`~anchorcov.sim.engine.Stepper`): send every live robot its observation with the
        ids its radio hears, then wait for the live robots' commands. A robot that sent none
        stands still and counts with the last ``(r, θ)`` and workspace it sent (before its
        first command, a workspace about the detection it was sent at step 0). Each reported
        centre, in the robot's own frame, is placed in the world with the transform its
        sensors used this step (truth, which the world holds). ``max_rounds`` is each robot's
        own business (its scenario's)."""
        self._pace()
        with self._cv:
            self._sweep()
            alive = set(self._alive)
        indptr, indices = graph
        key = self._key
        packets = []
        observed = self.trial.world.observe_team(self.trial.spec.exact_global)
        if self._centres is None:
            self._centres = np.array(observed.anchor, dtype=np.float64)
            self._frames = np.array(observed.own_from_world, dtype=np.float64)
        for i, obs in enumerate(observed.split()):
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
            self._boundary[i] = (env.radius, env.angle)
            self._centres[i] = env.centre
            self._frames[i] = observed.own_from_world[i]
        used = max((env.rounds for env in cmds.values()), default=0)
        all_converged = bool(cmds) and all(cmds[i].converged for i in cmds)
        all_converged = all_converged and set(cmds) >= alive
        self._converged.append(all_converged)
        return StepReport(
            self._boundary.copy(), used, all_converged, commands, self._centres.copy(),
            self._frames.copy(),
        )  # fmt: skip

    def _pace(self) -> None:
        """Wait until ``step_period`` seconds after the previous step's start (a signal ends
        the sleep: the ending's handler raises)."""
        period = self.opts.step_period
        if period <= 0.0:
            return
        now = time.monotonic()
        if self._due is not None and self._due > now:
            time.sleep(self._due - now)
            now = self._due
        self._due = now + period

    def heard_ages(self) -> list[float | None]:
        """Seconds since the world last heard each robot (a fresh hello or a command); None for
        one never heard."""
        now = time.monotonic()
        with self._cv:
            return [now - self._heard[i] if i in self._heard else None for i in range(self.n)]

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

    def close(self, timeout: float = 1.0) -> bool:
        """Close the session within about ``timeout`` seconds (:func:`close_session`)."""
        self._heartbeat.stop(min(timeout, 0.5))
        return close_session(self.session, self._token, self._subs, timeout)

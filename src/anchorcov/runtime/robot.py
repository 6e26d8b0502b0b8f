"""One robot in its own process: the simulator's :class:`~anchorcov.agent.agent.CoverageAgent`,
fed by its own observation key and its neighbours' messages over Zenoh.

Per control step *k*:

1. Wait for this robot's observation of step *k* (``…/robot/<id>/obs``): its sensors and the ids
   its radio hears (the simulated world derives them from true positions as a radio's range
   would; on a real robot the network layer reports them). Nothing else the world publishes is
   read.
2. Rounds r = 0, 1, …: publish ``agent.message(r)`` on ``…/robot/<id>/state``, wait for every live
   neighbour's round-r message of step *k* (or a timeout), hand them to ``agent.receive`` in
   sender-id order (as the in-process bus does).
3. ``agent.act()``; publish the command (``…/cmd``) and the ROS 2 view of the pose.

**Stopping the rounds exactly where the simulator stops them.** The engine runs rounds until
*every* robot's consensus is settled (or ``max_rounds``); no robot can see that at once. Each
state message therefore carries a bit mask: bit d is the AND of the settled flags of round
r − 1 − d over every robot within d hops of the sender, as far as it knows. Merging the
neighbours' masks widens each AND by one hop per round, so after D rounds (D ≥ the graph's
diameter: 1 on a complete graph, N − 1 otherwise, at most 64) every robot knows, at the same
round, whether round r − D was the first at which all robots were settled. The robot runs those D
rounds ahead (they are cheap) and then goes back to the state it had after the stopping round
(:meth:`CoverageAgent.exchange_state`). With no loss this reproduces the engine's rounds, so
``launch`` gives ``run``'s positions to rounding; with loss or a dead neighbour a robot stops
when a neighbour has moved on to the next step, or at the round cap.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..agent.agent import CoverageAgent
from ..experiments.config import Scenario
from ..experiments.runner import agent_config
from . import ros, wire
from .session import TeamKeys, open_session, session_config

__all__ = ["RobotNode", "RobotOptions", "diameter_bound"]

#: Most rounds a settled mask can look back (its bits).
MAX_DIAMETER = 64


def diameter_bound(graph: str, n: int) -> int:
    """D, an upper bound of the communication graph's diameter that every robot knows."""
    if graph == "complete":
        return 1
    if graph in ("ring", "line") and n - 1 > MAX_DIAMETER:
        raise ValueError(
            f"runtime: a {graph} of {n} robots may have a diameter above {MAX_DIAMETER}, the "
            "most the round protocol supports; allowed: at most 65 robots on a ring or line"
        )
    return max(1, min(n - 1, MAX_DIAMETER))


@dataclass
class RobotOptions:
    """How one robot process runs (from ``anchorcov robot``)."""

    robot_id: int
    scenario: Scenario
    method: str = "aoc"
    seed: int = 0
    team: str = "team"
    key: bytes | None = None
    drop: float = 0.0
    mode: str = "peer"
    listen: list[str] | None = None
    connect: list[str] | None = None
    zenoh_config: str | None = None
    #: Seconds to wait for the next observation before giving up (the world may be gone).
    obs_timeout: float = 60.0
    #: Seconds to wait for a round's messages from live neighbours.
    round_timeout: float = 5.0
    #: Seconds to wait at start for the neighbours the radio reports to be alive.
    startup_timeout: float = 30.0


@dataclass
class RobotStats:
    """What the robot reports when it stops (its log and summary)."""

    steps: int = 0
    rounds: int = 0
    sent: int = 0
    dropped_at_sender: int = 0
    round_timeouts: int = 0
    stale: int = 0
    rejected: wire.DropCounter = field(default_factory=wire.DropCounter)
    #: Wall time of each step from its observation's arrival to its command's publication
    #: (observe, the rounds, act), seconds.
    step_seconds: list[float] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        # Step 0 runs consensus to agreement (hundreds of rounds): the steady state is after it.
        steady = sorted(self.step_seconds[1:])
        median = p99 = None
        if steady:
            median = 1e3 * float(np.median(steady))
            p99 = 1e3 * steady[min(len(steady) - 1, math.ceil(0.99 * len(steady)) - 1)]
        return {
            "step_median_ms": median,
            "step_p99_ms": p99,
            "step_ms": [round(1e3 * t, 4) for t in self.step_seconds],
            "steps": self.steps,
            "rounds": self.rounds,
            "sent": self.sent,
            "dropped_at_sender": self.dropped_at_sender,
            "round_timeouts": self.round_timeouts,
            "stale": self.stale,
            "rejected": self.rejected.as_dict(),
            "rejected_total": self.rejected.total,
        }


class RobotNode:
    """One robot's process (see the module docstring). ``run()`` blocks until the world is gone
    or ``stop()`` is called; ``close()`` releases the session."""

    def __init__(self, opts: RobotOptions, log: Callable[[str], None] = lambda _: None) -> None:
        s = opts.scenario
        self.opts = opts
        self.log = log
        self.id = opts.robot_id
        self.agent = CoverageAgent(agent_config(s, opts.method, opts.seed, opts.robot_id))
        self.max_rounds = s.boundary.max_rounds
        self.depth = diameter_bound(s.network.graph, s.robots.count)
        self.keys = TeamKeys(opts.team)
        self.stats = RobotStats()
        self._rng = np.random.default_rng([opts.seed, opts.robot_id, 0x5EED])
        self._cv = threading.Condition()
        # (step, round) → sender → envelope; observations by step.
        self._states: dict[tuple[int, int], dict[int, wire.StateEnvelope]] = {}
        self._newest_step: dict[int, int] = {}
        self._obs: dict[int, wire.ObsEnvelope] = {}
        self._alive: set[int] = set()
        self._world_alive = False
        self._world_seen = False
        self._stopping = False
        self._step = 0
        self._ros_seq = 0
        config = session_config(opts.mode, opts.listen, opts.connect, opts.zenoh_config)
        self.session = open_session(config)
        import zenoh

        block = zenoh.CongestionControl.BLOCK
        z = self.session
        self._subs = [
            z.declare_subscriber(self.keys.state("*"), self._on_state),
            z.declare_subscriber(self.keys.obs(self.id), self._on_obs),
            z.liveliness().declare_subscriber(
                f"{self.keys.prefix}/alive/**", self._on_alive, history=True
            ),
        ]
        self._pub_state = z.declare_publisher(self.keys.state(self.id), congestion_control=block)
        self._pub_cmd = z.declare_publisher(self.keys.cmd(self.id), congestion_control=block)
        self._ros_key = ros.ros_topic_key(f"/anchorcov/{opts.team}/robot_{self.id}/pose")
        self._pub_ros = z.declare_publisher(self._ros_key)
        self._gid = self.id.to_bytes(4, "big") + bytes(12)
        # Declared last: whoever sees the token can reach this robot's subscribers.
        self._token = z.liveliness().declare_token(self.keys.alive(self.id))

    # -- callbacks (Zenoh's threads) --------------------------------------------------------
    def _decode(self, sample: Any) -> Any:
        try:
            return wire.decode(sample.payload.to_bytes(), self.opts.key)
        except wire.WireError as exc:
            with self._cv:
                self.stats.rejected.count(exc.reason)
            return None

    def _on_state(self, sample: Any) -> None:
        env = self._decode(sample)
        if env is None:
            return
        with self._cv:
            if not isinstance(env, wire.StateEnvelope) or env.sender == self.id:
                if not isinstance(env, wire.StateEnvelope):
                    self.stats.rejected.count("kind")
                return
            if TeamKeys.robot_of(str(sample.key_expr)) != env.sender:
                self.stats.rejected.count("sender")
                return
            if env.step < self._step:
                self.stats.stale += 1  # an old step: a replay or a straggler
                return
            slot = self._states.setdefault((env.step, env.round), {})
            if env.sender in slot:
                self.stats.stale += 1  # a second copy of a round: a replay
                return
            slot[env.sender] = env
            self._newest_step[env.sender] = max(self._newest_step.get(env.sender, -1), env.step)
            self._cv.notify_all()

    def _on_obs(self, sample: Any) -> None:
        env = self._decode(sample)
        if env is None:
            return
        with self._cv:
            if not isinstance(env, wire.ObsEnvelope):
                self.stats.rejected.count("kind")
                return
            if env.robot_id != self.id:
                self.stats.rejected.count("field")
                return
            if env.step < self._step or env.step in self._obs:
                self.stats.stale += 1
                return
            self._obs[env.step] = env
            self._cv.notify_all()

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        key = str(sample.key_expr)
        up = sample.kind == zenoh.SampleKind.PUT
        with self._cv:
            if key == self.keys.alive_world:
                self._world_alive = up
                self._world_seen |= up
            else:
                robot = TeamKeys.robot_of(key)
                if robot is not None and robot != self.id:
                    (self._alive.add if up else self._alive.discard)(robot)
            self._cv.notify_all()

    # -- the loop ------------------------------------------------------------------------------
    def stop(self) -> None:
        with self._cv:
            self._stopping = True
            self._cv.notify_all()

    def run(self) -> RobotStats:
        """Steps until the world's token vanishes (after it was seen) or no observation comes."""
        while True:
            env = self._next_obs()
            if env is None:
                return self.stats
            self._run_step(env)

    def _next_obs(self) -> wire.ObsEnvelope | None:
        deadline = time.monotonic() + self.opts.obs_timeout
        with self._cv:
            while True:
                if self._stopping:
                    return None
                ready = [k for k in self._obs if k >= self._step]
                if ready:
                    k = min(ready)
                    env = self._obs.pop(k)
                    for old in [s for s in self._obs if s < k]:
                        del self._obs[old]
                    return env
                if self._world_seen and not self._world_alive:
                    return None
                left = deadline - time.monotonic()
                if left <= 0:
                    self.log(f"robot {self.id}: no observation for {self.opts.obs_timeout} s")
                    return None
                self._cv.wait(min(left, 0.25))

    def _run_step(self, env: wire.ObsEnvelope) -> None:
        started = time.perf_counter()
        k = env.step
        with self._cv:
            self._step = k
            for key in [key for key in self._states if key[0] < k]:
                del self._states[key]
        agent = self.agent
        agent.observe(env.observation())
        if k == 0:
            self._await_neighbours(env.neighbours)
        used = self._exchange(k, env.neighbours)
        command = agent.act()
        r, theta = agent.boundary
        self._pub_cmd.put(
            wire.encode_cmd(self.id, k, command, r, theta, agent.converged, used, self.opts.key)
        )
        self.stats.step_seconds.append(time.perf_counter() - started)
        self._publish_ros(env.time)
        self.stats.steps += 1
        with self._cv:
            self._step = k + 1

    def _await_neighbours(self, heard: tuple[int, ...]) -> None:
        deadline = time.monotonic() + self.opts.startup_timeout
        with self._cv:
            while not set(heard) <= self._alive and time.monotonic() < deadline:
                self._cv.wait(0.05)

    def _exchange(self, k: int, heard: tuple[int, ...]) -> int:
        """This step's rounds (module docstring); returns the rounds the team used."""
        agent = self.agent
        depth = self.depth
        settled: dict[int, bool] = {}
        saved: dict[int, object] = {}
        r = 0
        while True:
            mask = 0
            for d in range(depth):
                if settled.get(r - 1 - d, False):
                    mask |= 1 << d
            msg = agent.message(r)
            if self.opts.drop > 0 and self._rng.random() < self.opts.drop:
                self.stats.dropped_at_sender += 1
            else:
                self._pub_state.put(wire.encode_state(msg, mask, self.opts.key))
                self.stats.sent += 1
            got, moved_on = self._await_round(k, r, heard)
            for d in range(depth):
                rp = r - 1 - d
                if rp < 0:
                    break
                if not settled.get(rp, False):
                    continue
                for j in heard:
                    if j not in got or not (got[j].settled >> d) & 1:
                        settled[rp] = False
                        break
            agent.receive([got[j].message for j in sorted(got)])
            settled[r] = agent.consensus_converged
            saved[r] = agent.exchange_state()
            saved.pop(r - depth - 1, None)
            self.stats.rounds += 1
            stop = None
            rp = r - depth
            if 0 <= rp <= self.max_rounds - 2 and settled.get(rp, False):
                stop = rp
            elif rp >= self.max_rounds - 2:
                stop = self.max_rounds - 1
            elif moved_on:
                stop = r  # a neighbour finished the step: follow with what this robot has
            if stop is not None:
                if stop < r:
                    agent.restore_exchange_state(saved[stop])
                return stop + 1
            r += 1

    def _await_round(
        self, k: int, r: int, heard: tuple[int, ...]
    ) -> tuple[dict[int, wire.StateEnvelope], bool]:
        """Round r's messages of step k from the live robots the radio hears; and whether one
        of them has already sent a later step's message."""
        deadline = time.monotonic() + self.opts.round_timeout
        with self._cv:
            while True:
                slot = self._states.get((k, r), {})
                live = [j for j in heard if j in self._alive]
                moved_on = any(self._newest_step.get(j, -1) > k for j in heard)
                if all(j in slot for j in live) or moved_on or self._stopping:
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    self.stats.round_timeouts += 1
                    break
                self._cv.wait(min(left, 0.1))
            got = {j: slot[j] for j in heard if j in slot}
            self._states.pop((k, r - 1), None)
        return got, moved_on

    def _publish_ros(self, sim_time: float) -> None:
        x, y, heading = self.agent.anchor_relative_pose()
        stamp = max(0, round(sim_time * 1e9))
        data = ros.pose_stamped_cdr(x, y, math.remainder(heading, 2 * math.pi), stamp, "anchor")
        self._ros_seq += 1
        self._pub_ros.put(
            data, attachment=ros.rmw_attachment(self._ros_seq, time.time_ns(), self._gid)
        )

    def close(self) -> None:
        for closer in (self._token.undeclare, *(s.undeclare for s in self._subs)):
            try:
                closer()
            except Exception:  # already gone with the session
                pass
        self.session.close()

    def summary(self) -> str:
        return json.dumps({"robot": self.id, **self.stats.as_dict()})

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
3. ``agent.act()``; publish the command (``…/cmd``) and the ROS 2 view of the pose (whose node
   and publisher hold rmw_zenoh's ``@ros2_lv`` liveliness tokens, so ``ros2 topic list`` sees
   it).

**Stopping the rounds exactly where the simulator stops them** is :mod:`.rounds`' protocol
(settled masks, D rounds ahead, back to the stopping round); this module is its Zenoh link. With
no loss it reproduces the engine's rounds, so ``launch`` gives ``run``'s positions to rounding.

**Loss and faults.** A neighbour that has already sent a later round of the step is not waited
for (its message was lost), and leaves the rounds it did not confirm unconfirmed. A robot that
stops announces it (a state message with the mask's top bit set, round = the stopping round;
never dropped): a neighbour still in the step stops at that round too, so robots that saw
different messages still act on one decision. On a complete graph (D = 1) the announcement is
kept and sent only to a neighbour that asks: one still waiting in that step resends its round
message, and the stopped robot answers from its main thread. A neighbour silent for a whole
round timeout is not counted for the rest of the step; one whose liveliness token vanished is
forgotten (:meth:`CoverageAgent.forget`).

**Presence.** From its start to its close the robot publishes a hello on ``…/robot/<id>/hello``
every ``heartbeat`` seconds (:class:`~.session.Heartbeat`: a random incarnation per process and
a rising sequence number, tagged under the team key), from a thread of its own so that a long
step does not silence it: the world counts a robot present only on these (a liveliness token is
anyone's to declare), and declares it lost when they stop. The world beats the same way on
``…/world/hello``; once it has heard one, the robot stops when fresh ones stop coming for
``world_silence`` seconds (a phantom world token does not keep it waiting), as it stops when the
world's token vanishes.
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
from ..experiments.runner import agent_config
from . import ros, wire
from .rounds import DONE_BIT, Gathered, diameter_bound, exchange
from .session import Heartbeat, NodeOptions, TeamKeys, close_session, open_node_session

__all__ = [
    "ROS_NODE_ID",
    "ROS_PUBLISHER_ID",
    "RobotNode",
    "RobotOptions",
    "diameter_bound",
    "ros_namespace",
    "ros_node_name",
]

#: The ROS 2 node's and its pose publisher's entity ids in the robot's Zenoh session (rmw_zenoh
#: draws both from one counter per context: the node first).
ROS_NODE_ID = 0
ROS_PUBLISHER_ID = 1


def ros_namespace(team: str) -> str:
    """The ROS 2 namespace of a team's robot nodes, ``/anchorcov/<team>``."""
    return f"/anchorcov/{team}"


def ros_node_name(robot: int) -> str:
    """The ROS 2 node name of robot ``robot``, ``robot_<id>``; its pose topic is
    ``<namespace>/robot_<id>/pose``."""
    return f"robot_{robot}"


@dataclass(kw_only=True)
class RobotOptions(NodeOptions):
    """How one robot process runs (from ``anchorcov robot``): :class:`.session.NodeOptions` and
    these (keywords only)."""

    robot_id: int
    #: Probability of losing each of its own round messages at the sender; None: the scenario's
    #: ``network.drop``.
    drop: float | None = None
    #: Seconds to wait for the next observation before giving up (the world may be gone).
    obs_timeout: float = 60.0
    #: Seconds to wait for a round's messages from live neighbours.
    round_timeout: float = 5.0
    #: Seconds between resends of the robot's own round message while it waits for others.
    resend: float = 0.02
    #: Seconds to wait at start for the neighbours the radio reports to be alive.
    startup_timeout: float = 30.0
    #: Seconds between two hellos (the heartbeat the world takes as this robot's presence).
    heartbeat: float = 0.25
    #: Seconds without a fresh hello or a new observation from the world (once one came) after
    #: which it is gone.
    world_silence: float = 10.0


@dataclass
class RobotStats:
    """What the robot reports when it stops (its log and summary)."""

    steps: int = 0
    #: The loss probability in force at the sender (``--drop``, else ``network.drop``).
    drop: float = 0.0
    rounds: int = 0
    sent: int = 0
    dropped_at_sender: int = 0
    round_timeouts: int = 0
    resent: int = 0
    #: Stop notices sent because a late neighbour asked (complete graph; see ``_exchange``).
    notices_on_demand: int = 0
    stale: int = 0
    duplicates: int = 0
    rejected: wire.DropCounter = field(default_factory=wire.DropCounter)
    #: Wall time of each step from taking its observation to publishing its command
    #: (observe, the rounds, act), seconds.
    step_seconds: list[float] = field(default_factory=list)
    #: When (Unix time, s) this robot saw each other robot's token vanish.
    gone_at: dict[int, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        # Step 0 runs consensus to agreement (many rounds, and the processes' start-up): the
        # steady state is after it.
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
            "drop": self.drop,
            "rounds": self.rounds,
            "sent": self.sent,
            "dropped_at_sender": self.dropped_at_sender,
            "round_timeouts": self.round_timeouts,
            "resent": self.resent,
            "notices_on_demand": self.notices_on_demand,
            "stale": self.stale,
            "duplicates": self.duplicates,
            "rejected": self.rejected.as_dict(),
            "rejected_total": self.rejected.total,
            "gone_at": {str(k): v for k, v in sorted(self.gone_at.items())},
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
        self._key = None if opts.key is None else wire.TeamKey(opts.key, opts.team, opts.run_id)
        self.stats = RobotStats()
        #: Loss at the sender: ``--drop`` when given, else the scenario's ``network.drop`` (the
        #: simulator loses each link's copy; a sender-side drop loses every copy of a message).
        self.drop = s.network.drop if opts.drop is None else opts.drop
        self.stats.drop = self.drop
        self._rng = np.random.default_rng([opts.seed, opts.robot_id, 0x5EED])
        self._cv = threading.Condition()
        # (step, round) → sender → envelope; observations by step.
        self._states: dict[tuple[int, int], dict[int, wire.StateEnvelope]] = {}
        #: The latest (step, round) each robot has sent: one that has sent a later round of
        #: this step has finished this round, so its message for it was lost.
        self._newest: dict[int, tuple[int, int]] = {}
        self._obs: dict[int, wire.ObsEnvelope] = {}
        #: step → sender → the round it announced it stopped that step at.
        self._done: dict[int, dict[int, int]] = {}
        #: On a complete graph (D = 1) a stop notice is kept rather than sent (see
        #: ``_exchange``): step → the notice; the steps a late neighbour asked for; who asked.
        self._on_demand = self.depth == 1
        self._kept: dict[int, bytes] = {}
        self._asked: set[int] = set()
        self._answered: set[tuple[int, int]] = set()
        self._alive: set[int] = set()
        #: Robots whose token vanished since the agent last forgot them.
        self._gone: set[int] = set()
        self._first_step = True
        self._world_alive = False
        self._world_seen = False
        #: The world's heartbeat: (incarnation, seq) of the last fresh hello, and when.
        self._world_beat: tuple[int, int] | None = None
        self._world_heard = 0.0
        self._stopping = False
        self._step = 0
        self._ros_seq = 0
        #: Seconds a round's wait usually takes (a moving average; see ``_await_round``).
        self._usual_wait = 0.0
        #: (step, round, heard, silent) of the round the main thread waits for, else None.
        self._awaiting: tuple[int, int, tuple[int, ...], set[int]] | None = None
        keep_local = "--listen tcp/127.0.0.1:PORT or --mode client"
        self.session = open_node_session(opts, log, f"robot {self.id}", keep_local)
        import zenoh

        block = zenoh.CongestionControl.BLOCK
        z = self.session
        self._subs = [
            z.declare_subscriber(self.keys.state("*"), self._on_state),
            z.declare_subscriber(self.keys.obs(self.id), self._on_obs),
            z.declare_subscriber(self.keys.world_hello, self._on_world_hello),
            z.liveliness().declare_subscriber(
                f"{self.keys.prefix}/alive/**", self._on_alive, history=True
            ),
        ]
        # Its own round messages never come back to it: a robot skips them anyway, and each
        # one it received would cost a callback (decoding, a lock) per round.
        self._pub_state = z.declare_publisher(
            self.keys.state(self.id),
            congestion_control=block,
            allowed_destination=zenoh.Locality.REMOTE,
        )
        self._pub_cmd = z.declare_publisher(self.keys.cmd(self.id), congestion_control=block)
        self._heartbeat = Heartbeat(z, self.keys.hello(self.id), self.id, self._key, opts.heartbeat)
        node, namespace = ros_node_name(self.id), ros_namespace(opts.team)
        topic = f"{namespace}/{node}/pose"
        self._ros_key = ros.ros_topic_key(topic)
        self._pub_ros = z.declare_publisher(self._ros_key)
        self._gid = self.id.to_bytes(4, "big") + bytes(12)
        # The ROS 2 graph's view (``ros2 node list``, ``ros2 topic list``): the tokens rmw_zenoh
        # declares for a node and for its PoseStamped publisher, ids unique in this session.
        zid = str(z.zid())
        self._ros_tokens = [
            z.liveliness().declare_token(key)
            for key in (
                ros.ros_node_liveliness_key(zid, ROS_NODE_ID, node, namespace),
                ros.ros_publisher_liveliness_key(
                    zid, ROS_NODE_ID, ROS_PUBLISHER_ID, node, topic, namespace
                ),
            )
        ]
        # Declared last: whoever sees the token can reach this robot's subscribers. The first
        # hello goes out just before it, the rest from the heartbeat's thread.
        self._heartbeat.start()
        self._token = z.liveliness().declare_token(self.keys.alive(self.id))

    # -- callbacks (Zenoh's threads) --------------------------------------------------------
    def _decode(self, sample: Any) -> Any:
        return self._decode_bytes(sample.payload.to_bytes())

    def _decode_bytes(self, data: bytes) -> Any:
        try:
            return wire.decode(data, self._key)
        except wire.WireError as exc:
            with self._cv:
                self.stats.rejected.count(exc.reason)
            return None

    def _on_state(self, sample: Any) -> None:
        data = sample.payload.to_bytes()
        head = wire.peek(data)
        # (A stop notice repeats a round's header: its mask's top bit, the payload's first
        # byte, tells it apart.)
        notice = len(data) > wire.HEADER_BYTES and data[wire.HEADER_BYTES] & 0x80
        if head is not None and head[0] == wire.KIND_STATE and not notice:
            # A copy of a round already accepted (resends are frequent): skip decoding and
            # verifying it again. Only a verified message is ever in a slot.
            with self._cv:
                slot = self._states.get((head[2], head[3]))
                # (A copy from a step this robot has stopped may be a late neighbour asking
                # for the kept notice: it is verified below.)
                if slot is not None and head[1] in slot and head[2] not in self._kept:
                    self.stats.duplicates += 1
                    return
        env = self._decode_bytes(data)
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
            if env.settled & DONE_BIT:
                # A neighbour's "stopped step k at this round" (late ones are harmless).
                if env.step >= self._step:
                    self._done.setdefault(env.step, {})[env.sender] = env.round
                    self._cv.notify_all()
                return
            if env.step in self._kept and (env.step, env.sender) not in self._answered:
                # A neighbour still in the rounds of a step this robot stopped: the main
                # thread sends it the kept notice (never from here: a publish from Zenoh's
                # callback on a key this session subscribes to can wait on itself).
                self._answered.add((env.step, env.sender))
                self._asked.add(env.step)
                self._cv.notify_all()
            if env.step < self._step:
                self.stats.stale += 1  # an old step: a replay or a straggler
                return
            if env.step > self._step + 1 or env.round > self.max_rounds + self.depth:
                # Nobody on the team can be this far ahead: not buffered (bounded memory). A
                # robot that has not had its first observation yet (just restarted) does not
                # know the step: it ignores the team's traffic without counting it.
                if not self._first_step:
                    self.stats.rejected.count("future")
                return
            slot = self._states.setdefault((env.step, env.round), {})
            if env.sender in slot:
                self.stats.duplicates += 1  # a copy of a round (a resend, or a replay of one)
                return
            slot[env.sender] = env
            newest = self._newest.get(env.sender, (-1, -1))
            self._newest[env.sender] = max(newest, (env.step, env.round))
            # Wake the main thread once its round is complete, not for every message: with N
            # robots a wake-up per message is N − 1 thread switches a round per process, which
            # on a few shared cores costs more than the round itself.
            waiting = self._awaiting
            if waiting is None or self._round_complete(*waiting):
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
            # A new step's observation is the world speaking as much as a hello is: a robot
            # that took observations but has not yet had a hello (the world killed within a
            # hello period of its start, on a loaded machine) still sees the world fall silent.
            self._world_heard = time.monotonic()
            self._cv.notify_all()

    def _on_world_hello(self, sample: Any) -> None:
        env = self._decode(sample)
        if env is None:
            return
        with self._cv:
            if not isinstance(env, wire.HelloEnvelope) or env.sender != wire.WORLD_ID:
                self.stats.rejected.count(
                    "kind" if not isinstance(env, wire.HelloEnvelope) else "sender"
                )
                return
            last = self._world_beat
            if last is not None and last[0] == env.incarnation and env.seq <= last[1]:
                self.stats.stale += 1  # a copy proves nothing
                return
            self._world_beat = (env.incarnation, env.seq)
            self._world_heard = time.monotonic()

    def _world_gone(self) -> bool:
        """Whether the world's token vanished (after it was seen) or the world fell silent: no
        hello and no new observation for ``world_silence`` seconds, after one came; call with
        the lock held."""
        if self._world_seen and not self._world_alive:
            return True
        silent = time.monotonic() - self._world_heard > self.opts.world_silence
        if self._world_heard > 0.0 and silent:
            self.log(f"robot {self.id}: no hello from the world for {self.opts.world_silence:g} s")
            self._world_seen, self._world_alive = True, False  # (said once)
            return True
        return False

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
                    if up:
                        self._alive.add(robot)
                        self._gone.discard(robot)
                    else:
                        self._alive.discard(robot)
                        self._gone.add(robot)
                        self.stats.gone_at[robot] = time.time()
                        self.log(f"robot {self.id}: robot {robot} is gone")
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
                if self._world_gone():
                    return None
                left = deadline - time.monotonic()
                if left <= 0:
                    self.log(f"robot {self.id}: no observation for {self.opts.obs_timeout} s")
                    return None
                if self._asked:
                    self._answer_asks()
                    continue
                self._cv.wait(min(left, 0.25))

    def _run_step(self, env: wire.ObsEnvelope) -> None:
        started = time.perf_counter()
        k = env.step
        with self._cv:
            self._step = k
            for key in [key for key in self._states if key[0] < k]:
                del self._states[key]
            for step in [step for step in self._done if step < k]:
                del self._done[step]
        agent = self.agent
        agent.observe(env.observation())
        if self._first_step:
            # Just started (or restarted): give the robots the radio hears time to be seen.
            self._await_neighbours(env.neighbours)
            self._first_step = False
        self._forget_gone()
        used = self._exchange(k, env.neighbours)
        command = agent.act()
        r, theta = agent.boundary
        cx, cy = agent.workspace_centre
        self._pub_cmd.put(
            wire.encode_cmd(
                self.id, k, command, r, theta, agent.converged, used, (cx, cy), self._key
            )
        )
        self.stats.step_seconds.append(time.perf_counter() - started)
        self._publish_ros(env.time)
        self.stats.steps += 1
        with self._cv:
            self._step = k + 1

    def _forget_gone(self) -> None:
        with self._cv:
            gone, self._gone = self._gone, set()
        for j in gone:
            self.agent.forget(j)

    def _await_neighbours(self, heard: tuple[int, ...]) -> None:
        deadline = time.monotonic() + self.opts.startup_timeout
        with self._cv:
            while not set(heard) <= self._alive and time.monotonic() < deadline:
                if self._stopping or self._world_gone():
                    return
                self._cv.wait(0.05)

    def _exchange(self, k: int, heard: tuple[int, ...]) -> int:
        """This step's rounds (:func:`.rounds.exchange` over Zenoh); the rounds the team used."""
        return exchange(self.agent, _StepLink(self, k, heard), self.depth, self.max_rounds)

    def _announce(self, k: int, notice: bytes) -> None:
        """Tell the neighbours this robot stopped step k (never dropped: a control message) so
        that one who missed a message does not wait for rounds that will not come. With D = 1
        every robot that got the last round's messages decides the same from them, so the
        notice is kept and sent only to a neighbour still asking (it resends its round message
        while it waits): nine fewer deliveries per robot and step."""
        if self._on_demand and not self._stopping:
            with self._cv:
                self._kept[k] = notice
                for old in [step for step in self._kept if step < k - 1]:
                    del self._kept[old]
                self._answered = {x for x in self._answered if x[0] >= k - 1}
        else:
            self._pub_state.put(notice)

    def _answer_asks(self) -> None:
        """Send the kept notices that late neighbours asked for (call with the lock held; it
        is released while publishing)."""
        packets = [self._kept[k] for k in sorted(self._asked) if k in self._kept]
        self._asked.clear()
        self._cv.release()
        try:
            for packet in packets:
                self._pub_state.put(packet)
                self.stats.notices_on_demand += 1
        finally:
            self._cv.acquire()

    def _send(self, packet: bytes) -> None:
        """Publish a round's state, or lose it with probability ``drop`` (at the sender)."""
        if self.drop > 0 and self._rng.random() < self.drop:
            self.stats.dropped_at_sender += 1
        else:
            self._pub_state.put(packet)
            self.stats.sent += 1

    def _await_round(
        self, k: int, r: int, heard: tuple[int, ...], silent: set[int], packet: bytes
    ) -> tuple[dict[int, wire.StateEnvelope], list[int], int | None]:
        """Round r's messages of step k from the robots the radio hears; the ones still
        counted (alive, not ``silent``: a neighbour that times out is added there for the rest
        of the step); and the round a neighbour announced it stopped this step at, if any.

        While it waits, the robot sends its own round message again after ``resend`` seconds, or
        after twice the usual wait of a round if that is longer, then after twice as long each
        time (at most 0.5 s): a neighbour missing it may be what everyone waits for (two lost
        messages of one round would otherwise hold both senders until the timeout), and the
        backoff keeps a slow round from filling up with copies. Copies are idempotent; on a
        loaded machine, where every round is slow, resending at a fixed 20 ms would only add
        copies for every process to handle.
        """
        started = time.monotonic()
        deadline = started + self.opts.round_timeout
        backoff = max(self.opts.resend, 2.0 * self._usual_wait)
        resend_at = started + backoff
        resent_any = False
        with self._cv:
            self._awaiting = (k, r, heard, silent)
            try:
                while not self._round_complete(k, r, heard, silent):
                    now = time.monotonic()
                    left = deadline - now
                    if left <= 0:
                        self.stats.round_timeouts += 1
                        slot = self._states.get((k, r), {})
                        silent.update(j for j in heard if j in self._alive and j not in slot)
                        break
                    if self._asked:
                        self._answer_asks()
                        continue
                    if now >= resend_at:
                        self._cv.release()
                        try:
                            self._send(packet)
                            self.stats.resent += 1
                            resent_any = True
                        finally:
                            self._cv.acquire()
                        backoff = min(2.0 * backoff, 0.5)
                        resend_at = now + backoff
                    self._cv.wait(min(left, max(resend_at - now, 1e-3)))
            finally:
                self._awaiting = None
            if not resent_any:
                # The usual wait: a moving average of the rounds that needed no resend (a lost
                # message's wait would count its resend period in).
                waited = time.monotonic() - started
                self._usual_wait += 0.1 * (min(waited, 0.25) - self._usual_wait)
            slot = self._states.get((k, r), {})
            done = self._done.get(k)
            got = {j: slot[j] for j in heard if j in slot}
            live = [j for j in heard if j in self._alive and j not in silent]
            stop = min(done.values()) if done else None
            self._states.pop((k, r - 1), None)
        return got, live, stop

    def _round_complete(self, k: int, r: int, heard: tuple[int, ...], silent: set[int]) -> bool:
        """Whether waiting for round r of step k is over (call with the lock held).

        Waiting for a counted neighbour j ends with its message, or once it has sent a later
        round (it finished this one: its message was lost), or once it is gone; and for all of
        them once a neighbour announced it stopped at an earlier round (this one's messages
        will not all come). A stop at this very round still needs all of this round's
        messages: every robot got to send them.
        """
        if self._stopping:
            return True
        done = self._done.get(k)
        if done and min(done.values()) < r:
            return True
        slot = self._states.get((k, r), {})
        newest, alive, now = self._newest, self._alive, (k, r)
        return all(
            j in slot or newest.get(j, (-1, -1)) > now
            for j in heard
            if j in alive and j not in silent
        )

    def _publish_ros(self, sim_time: float) -> None:
        x, y, heading = self.agent.anchor_relative_pose()
        stamp = max(0, round(sim_time * 1e9))
        data = ros.pose_stamped_cdr(x, y, math.remainder(heading, 2 * math.pi), stamp, "anchor")
        self._ros_seq += 1
        self._pub_ros.put(
            data, attachment=ros.rmw_attachment(self._ros_seq, time.time_ns(), self._gid)
        )

    def close(self, timeout: float = 1.0) -> bool:
        """Stop the heartbeat and close the session within about ``timeout`` seconds (see
        :func:`close_session`); whether the close finished."""
        self._heartbeat.stop(min(timeout, 0.5))
        return close_session(self.session, self._token, [*self._ros_tokens, *self._subs], timeout)

    def summary(self) -> str:
        """The robot's report (one JSON line): its stats, and its safety filter's counts
        (``safety_filtered``, ``safety_infeasible``, ``safety_failures``) when it runs one."""
        report = {"robot": self.id, **self.stats.as_dict()}
        if self.agent.config.safety is not None:
            s = self.agent.safety_stats
            report |= {
                "safety_filtered": s.filtered,
                "safety_infeasible": s.infeasible,
                "safety_failures": s.failures,
            }
        return json.dumps(report)


class _StepLink:
    """One step's :class:`.rounds.RoundLink` over the robot's Zenoh session: round messages are
    state envelopes (dropped at the sender with probability ``drop``, resent while waiting),
    a stop is a state envelope with :data:`.rounds.DONE_BIT` set."""

    def __init__(self, node: RobotNode, step: int, heard: tuple[int, ...]) -> None:
        self._node = node
        self._step = step
        self._heard = heard
        #: Live but timed out this step: finished, or cut off.
        self._silent: set[int] = set()
        self._packet = b""

    @property
    def stopping(self) -> bool:
        return self._node._stopping

    def send(self, round_index: int, message: Any, mask: int) -> None:
        self._packet = wire.encode_state(message, mask, self._node._key)
        self._node._send(self._packet)

    def gather(self, round_index: int) -> Gathered:
        node = self._node
        got, live, done = node._await_round(
            self._step, round_index, self._heard, self._silent, self._packet
        )
        node.stats.rounds += 1
        return Gathered(got, live, done)

    def announce(self, stop: int, message: Any) -> None:
        self._node._announce(self._step, wire.encode_state(message, DONE_BIT, self._node._key))

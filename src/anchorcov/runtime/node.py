"""One robot on a real (or simulated) robot: :class:`~anchorcov.agent.agent.CoverageAgent` on
wall clock, fed by ROS 2 topics in rmw_zenoh's layout, with no world process.

A tick starts when fresh odometry arrives, at most every ``EARLY / rate`` seconds, and
``LATE / rate`` seconds after the last tick when none comes (see :meth:`CoverageNode.run`);
there is no team-wide step or round. Each tick:

1. **Inputs** (ROS 2 topics in the node's namespace, decoded with rosbags, :mod:`.rosmsg`): the
   latest ``nav_msgs/Odometry`` (its odometry pose ``ⁱx_i`` in ``odom_frame``), the latest
   anchor detection ``geometry_msgs/PoseWithCovarianceStamped`` (position only: ``ⁱp_AP`` and
   σ_AP from the covariance's x and y variances, in ``odom_frame`` or in ``base_frame``, which the
   node places with its odometry pose) and the latest ``sensor_msgs/Imu`` (its orientation's yaw
   is the heading in the common reference; σ from the yaw variance).
2. **Watchdog.** Odometry or heading older than ``stale`` seconds, or no anchor detection yet:
   zero velocity on ``cmd_vel``, and the diagnostics say which input is missing. An anchor
   detection older than ``anchor_timeout`` is **held**: the last one, in the odometry frame
   (where a static anchor stays put), with the boundary the team last agreed, and the
   diagnostics say so (level WARN).
3. **Observe → gossip → act**, the agent's own three calls (DESIGN: one brain): its message goes
   out on ``anchorcov/<team>/node/<id>/state`` (wire.py's envelope and HMAC tags, with times in
   place of step numbers: :mod:`.neighbours`); the latest message of every robot heard within
   ``window`` seconds (and within ``neighbour_range`` of its reported anchor offset, if set) is
   one consensus round (``agent.receive``, each sender's own position held as old as its
   message); ``agent.act()`` gives the command, through the safety
   filter when ``[safety]`` is enabled, saturated to the robot's limits, on ``cmd_vel``
   (``geometry_msgs/Twist``).
4. Every ``viz_period`` seconds: its cell, workspace ``ⁱQ`` and centroid as a
   ``visualization_msgs/MarkerArray``, the agreed workspace as ``geometry_msgs/PolygonStamped``
   (both in ``odom_frame``) and a ``diagnostic_msgs/DiagnosticArray`` (boundary, neighbours,
   counts).

The agent's step number is the node's clock in periods (``1 / rate``) since it started, plus
``max_age + 1``, so that every age in steps, whichever event started the tick, is an age in
periods: the unit the gossip's times are converted with (:mod:`.neighbours`) and the safety
filter's margin ``age · v_max / rate`` is written in.

**Threads.** Zenoh's threads write the latest inputs, the neighbour table and the rejection
counts; the tick thread reads the inputs and writes the counters and the status. Every one of
these reads and writes holds ``_lock``, and a tick's counters are written in one block, so a
report or a diagnostics snapshot holds whole ticks (``ticks = commands + zero_commands``).

**Trust.** The robot's own topics (odometry, detection, heading) are trusted input, as on any
ROS 2 robot: whoever can publish on them drives the robot. Team gossip with a key is
authenticated (wire.py's HMAC tags, bound to the team and the run id), and replays of this
run's messages are dropped (:class:`~.neighbours.NeighbourTable` ``guard_replays``); every
refusal is counted in the diagnostics and the report.

Time stamps are wall clock. See docs/robots.md for the topics, frames and failure behaviour.
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..agent.agent import CoverageAgent
from ..agent.consensus import ConsensusMethod
from ..agent.observation import Command, Observation
from ..geometry import SE2, Uniform
from . import rosmsg, wire
from .neighbours import NeighbourTable, clock_ms, to_wire
from .rosgraph import QosProfile, RosGraphNode, resolve_topic
from .session import NodeOptions, TeamKeys, close_session, open_node_session

__all__ = [
    "ANCHOR_TYPE",
    "HEADING_TYPE",
    "NODE_NAME",
    "ODOMETRY_TYPE",
    "CoverageNode",
    "CoverageNodeOptions",
    "RobotTopics",
    "default_namespace",
    "gossip_key",
    "saturate",
]

ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
ANCHOR_TYPE = "geometry_msgs/msg/PoseWithCovarianceStamped"
HEADING_TYPE = "sensor_msgs/msg/Imu"
TWIST_TYPE = "geometry_msgs/msg/Twist"
MARKERS_TYPE = "visualization_msgs/msg/MarkerArray"
BOUNDARY_TYPE = "geometry_msgs/msg/PolygonStamped"
DIAGNOSTICS_TYPE = "diagnostic_msgs/msg/DiagnosticArray"

#: The ROS 2 node's name; its namespace is the robot's (:func:`default_namespace`).
NODE_NAME = "anchorcov_coverage"

#: Consensus methods that need synchronous rounds (consensus.py); a node floods instead.
_ROUND_METHODS = (ConsensusMethod.LINEAR, ConsensusMethod.RATIO)

#: DiagnosticStatus levels.
OK, WARN, ERROR = 0, 1, 2


def default_namespace(team: str, robot_id: int) -> str:
    """A robot's ROS 2 namespace unless told otherwise, ``/anchorcov/<team>/robot_<id>``."""
    return f"/anchorcov/{team}/robot_{robot_id}"


def gossip_key(team: str, robot: int | str) -> str:
    """The Zenoh key of a node's gossip (state envelopes with times, :mod:`.neighbours`)."""
    return f"{TeamKeys(team).prefix}/node/{robot}/state"


def saturate(command: Command, dynamics: str, max_speed: float, max_turn_rate: float) -> Command:
    """The command within the robot's limits, as the world's integrator enforces them: a single
    integrator's speed ‖(vx, vy)‖ ≤ ``max_speed`` (direction kept); a unicycle's
    |v| ≤ ``max_speed``, |ω| ≤ ``max_turn_rate``, no sideways speed."""
    if dynamics == "unicycle":
        v = max(-max_speed, min(max_speed, command.vx))
        w = max(-max_turn_rate, min(max_turn_rate, command.omega))
        return Command(v, 0.0, w)
    speed = math.hypot(command.vx, command.vy)
    scale = 1.0 if speed <= max_speed else max_speed / speed
    return Command(command.vx * scale, command.vy * scale, 0.0)


@dataclass(kw_only=True)
class RobotTopics(NodeOptions):
    """What a robot's node and its driver (``anchorcov sim-robot``) share, so that both speak
    the same topics by default: :class:`.session.NodeOptions`, the robot, its ROS 2 namespace
    and domain, its rate, the driver's topics and frames."""

    robot_id: int
    #: ROS 2 namespace of its topics; None: :func:`default_namespace`.
    namespace: str | None = None
    domain_id: int = 0
    #: Ticks (a node's control steps, a driver's steps and publications) per second; None:
    #: 1 / the scenario's dt.
    rate: float | None = None
    odom_topic: str = "odom"
    anchor_topic: str = "anchor_detection"
    imu_topic: str = "imu"
    cmd_topic: str = "cmd_vel"
    odom_frame: str = "odom"
    base_frame: str = "base_link"
    #: The QoS of every ROS 2 topic it publishes or subscribes to (the gossip is not ROS);
    #: the ROS default profile (reliable, volatile, keep last 10) unless told otherwise.
    qos: QosProfile = field(default_factory=QosProfile)


@dataclass(kw_only=True)
class CoverageNodeOptions(RobotTopics):
    """How one robot node runs (``anchorcov node``): :class:`RobotTopics` and these."""

    markers_topic: str = "coverage/markers"
    boundary_topic: str = "coverage/boundary"
    diagnostics_topic: str = "coverage/diagnostics"
    #: Seconds after which odometry or heading is stale (zero velocity).
    stale: float = 0.5
    #: Seconds after which the anchor detection is held (last one, odometry frame).
    anchor_timeout: float = 2.0
    #: Seconds within which a robot heard is a neighbour.
    window: float = 1.0
    #: Metres: a robot whose reported anchor offset is farther is not a neighbour; None: any.
    neighbour_range: float | None = None
    #: Probability of losing each own gossip message at the sender; None: ``network.drop``.
    drop: float | None = None
    #: Seconds between two publications of the markers, boundary and diagnostics.
    viz_period: float = 0.5


@dataclass
class _Latest:
    """The latest decoded input of one kind and when it came (monotonic s)."""

    value: Any
    received: float


class CoverageNode:
    """One robot node (module docstring). ``run()`` ticks until ``stop()``; ``close()``
    releases the session."""

    def __init__(self, opts: CoverageNodeOptions, log: Callable[[str], None] = lambda _: None):
        from ..experiments.runner import agent_config

        s = opts.scenario
        if s.density.kind != "uniform":
            raise ValueError(
                f"node: density.kind {s.density.kind!r} is not supported; allowed: 'uniform' "
                "(a robot has no density sensor here)"
            )
        if opts.method == "cvt":
            raise ValueError(
                "node: --method cvt needs global positions (GPS); allowed: aoc, aoc-nc"
            )
        self.namespace = opts.namespace or default_namespace(opts.team, opts.robot_id)
        # Every topic name checked before a session opens: a refusal after it would leave the
        # session (and its threads) running, the process alive after its error line.
        for topic in (
            opts.odom_topic, opts.anchor_topic, opts.imu_topic, opts.cmd_topic,
            opts.markers_topic, opts.boundary_topic, opts.diagnostics_topic,
        ):  # fmt: skip
            resolve_topic(topic, self.namespace)
        self.opts = opts
        self.log = log
        self.id = opts.robot_id
        self.rate = 1.0 / s.dt if opts.rate is None else opts.rate
        self.period = 1.0 / self.rate
        config = agent_config(s, opts.method, opts.seed, opts.robot_id)
        if config.estimator.filtering:
            # The node gives the agent its latest detection at every tick, held or new, and
            # the agent's estimator takes each as a fresh measurement: a held detection would
            # pull the estimate to itself and shrink its variance (a predict-only step for
            # ticks without a new detection is still to come, docs/robots.md).
            raise ValueError(
                f"node: estimator.kind {config.estimator.kind!r} (method {opts.method!r}) is "
                "not supported yet; allowed: estimator.kind = 'none' with aoc or aoc-nc"
            )
        if config.safety is not None:
            # The filter's margin for a position heard a ticks ago is a·v_max·dt: a node's
            # tick is its own period, not the scenario's dt.
            config = dataclasses.replace(
                config, safety=dataclasses.replace(config.safety, dt=self.period)
            )
        if config.consensus in _ROUND_METHODS:
            # Their conservation needs both ends of a link to step in the same round; gossip
            # on wall clock has no rounds, so the team would agree on a shifted boundary
            # (measured: r = 1.40 against the weighted mean 1.70 on `small`). Flooding agrees
            # on that mean itself (eq. (7)) and is idempotent: copies, late and lost messages
            # only delay it.
            log(f"node {opts.robot_id}: consensus {config.consensus.value} needs synchronous "
                "rounds; gossiping with flooding (the same weighted mean)")  # fmt: skip
            config = dataclasses.replace(config, consensus=ConsensusMethod.FLOODING)
        self.agent = CoverageAgent(config)
        law = self.agent.config.law
        self._limits = (s.robots.dynamics, law.max_speed, law.max_turn_rate)
        self._density = Uniform()
        self._key = None if opts.key is None else wire.TeamKey(opts.key, opts.team, opts.run_id)
        self.drop = s.network.drop if opts.drop is None else opts.drop
        self._rng = np.random.default_rng([opts.seed, opts.robot_id, 0x90D3])
        # With a key, gossip is authenticated, and a replay of this run's messages can be told
        # from a straggler; without one, anyone can forge a message anyway.
        self.table = NeighbourTable(opts.window, guard_replays=self._key is not None)
        self._lock = threading.Lock()
        self._odom: _Latest | None = None
        self._imu: _Latest | None = None
        self._anchor: _Latest | None = None
        self._stop = threading.Event()
        #: Set by fresh odometry (and by stop()): the tick loop wakes up.
        self._wake = threading.Event()
        #: Odometry messages taken so far, and how many of them the last tick had seen.
        self._odom_count = 0
        self._odom_used = 0
        self._t0 = time.monotonic()
        # Steps start past max_age so that every age the agent uses is a step (neighbours.py).
        self._step0 = self.agent.config.max_age + 1
        self.tick = self._step0
        self.status = "starting"
        self.level = ERROR
        self.counts: dict[str, int] = {
            "ticks": 0, "commands": 0, "zero_commands": 0, "gossip_sent": 0,
            "dropped_at_sender": 0, "gossip_received": 0, "input_rejected": 0,
        }  # fmt: skip
        self.rejected = wire.DropCounter()
        #: Wall-clock times (s) at which its agent's stopping rule (``‖C − p‖ ≤ ε``) began and
        #: stopped holding, alternately: converged after an odd number of them.
        self.converged_changes: list[float] = []
        self._next_viz = 0.0
        self.session = open_node_session(
            opts,
            log,
            f"node {self.id}",
            "--listen tcp/127.0.0.1:PORT or --mode client",
            timestamping=opts.qos.transient_local,  # its advanced publishers order by stamps
        )
        import zenoh

        z = self.session
        self._gossip_sub = z.declare_subscriber(gossip_key(opts.team, "*"), self._on_gossip)
        self._gossip_pub = z.declare_publisher(
            gossip_key(opts.team, self.id),
            congestion_control=zenoh.CongestionControl.DROP,
            allowed_destination=zenoh.Locality.REMOTE,
        )
        self.ros = RosGraphNode(
            z, NODE_NAME, self.namespace, opts.domain_id, self.id.to_bytes(4, "big"), opts.qos
        )
        self.ros.subscription(opts.odom_topic, ODOMETRY_TYPE, self._on_odom)
        self.ros.subscription(opts.anchor_topic, ANCHOR_TYPE, self._on_anchor)
        self.ros.subscription(opts.imu_topic, HEADING_TYPE, self._on_imu)
        self.cmd = self.ros.publisher(opts.cmd_topic, TWIST_TYPE)
        self.markers = self.ros.publisher(opts.markers_topic, MARKERS_TYPE)
        self.boundary = self.ros.publisher(opts.boundary_topic, BOUNDARY_TYPE)
        self.diagnostics = self.ros.publisher(opts.diagnostics_topic, DIAGNOSTICS_TYPE)

    # -- inputs (Zenoh's threads) ------------------------------------------------------------
    def _decoded(self, sample: Any, ros_type: str) -> Any:
        try:
            return rosmsg.decode(sample.payload.to_bytes(), ros_type)
        except ValueError:
            with self._lock:
                self.counts["input_rejected"] += 1
            return None

    def _on_odom(self, sample: Any) -> None:
        msg = self._decoded(sample, ODOMETRY_TYPE)
        if msg is None:
            return
        p = msg.pose.pose
        pose = (float(p.position.x), float(p.position.y), rosmsg.yaw_of(p.orientation))
        if not all(map(math.isfinite, pose)):
            with self._lock:
                self.counts["input_rejected"] += 1
            return
        with self._lock:
            self._odom = _Latest(pose, time.monotonic())
            self._odom_count += 1
        self._wake.set()

    def _on_imu(self, sample: Any) -> None:
        msg = self._decoded(sample, HEADING_TYPE)
        if msg is None:
            return
        cov = msg.orientation_covariance
        yaw = rosmsg.yaw_of(msg.orientation)
        # REP 145: covariance[0] = -1 says the orientation is not estimated.
        if cov[0] < 0 or not math.isfinite(yaw):
            with self._lock:
                self.counts["input_rejected"] += 1
            return
        variance = float(cov[8])
        if not math.isfinite(variance):
            with self._lock:
                self.counts["input_rejected"] += 1
            return
        sigma = math.sqrt(max(variance, 0.0))
        with self._lock:
            self._imu = _Latest((yaw, sigma), time.monotonic())

    def _on_anchor(self, sample: Any) -> None:
        msg = self._decoded(sample, ANCHOR_TYPE)
        if msg is None:
            return
        p = msg.pose.pose.position
        cov = msg.pose.covariance
        x, y = float(p.x), float(p.y)
        sigma = math.sqrt(max(0.5 * (float(cov[0]) + float(cov[7])), 0.0))
        frame = msg.header.frame_id
        with self._lock:
            odom = self._odom
            if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(sigma)):
                self.counts["input_rejected"] += 1
                return
            if frame == self.opts.base_frame:
                if odom is None:
                    return  # nowhere to place it yet
                ox, oy, oth = odom.value
                c, s = math.cos(oth), math.sin(oth)
                x, y = ox + c * x - s * y, oy + s * x + c * y
            elif frame != self.opts.odom_frame:
                self.counts["input_rejected"] += 1
                return
            self._anchor = _Latest((x, y, sigma), time.monotonic())

    def _on_gossip(self, sample: Any) -> None:
        data = sample.payload.to_bytes()
        try:
            env = wire.decode(data, self._key)
        except wire.WireError as exc:
            with self._lock:
                self.rejected.count(exc.reason)
            return
        with self._lock:
            if not isinstance(env, wire.StateEnvelope):
                self.rejected.count("kind")
                return
            if env.sender == self.id:
                return
            parts = str(sample.key_expr).split("/")
            if len(parts) != 5 or not parts[3].isdigit() or int(parts[3]) != env.sender:
                self.rejected.count("sender")
                return
            self.counts["gossip_received"] += 1
            self.table.accept(env.message, time.monotonic())

    # -- the loop ----------------------------------------------------------------------------
    #: A tick starts on fresh odometry once ``EARLY`` periods have passed since the last tick
    #: that odometry started (a faster odometry stream is thinned to at most ``rate / EARLY``
    #: ticks a second), and without it ``LATE`` periods after the last tick of either kind.
    EARLY, LATE = 0.8, 1.2

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()

    def run(self, duration: float | None = None) -> None:
        """Tick until :meth:`stop` (or for ``duration`` seconds), driven by the odometry.

        A tick starts as soon as fresh odometry arrives, so the command answers it within the
        tick's compute time rather than up to a period later (a driver at the node's rate is
        answered at every message, whatever its phase: ``EARLY`` leaves room for 20 % of
        jitter); at most ``rate / EARLY`` times a second, and ``LATE`` periods after the last
        tick when no odometry comes, so that the watchdog, the gossip and the diagnostics go on
        when it stops."""
        start = time.monotonic()
        last_tick = last_odom_tick = -math.inf
        while not self._stop.is_set():
            self._wake.clear()  # before the test: a message after it sets it again
            now = time.monotonic()
            if duration is not None and now - start >= duration:
                return
            with self._lock:
                fresh = self._odom_count != self._odom_used
            odom_due = last_odom_tick + self.EARLY * self.period
            timer_due = last_tick + self.LATE * self.period
            if fresh and now >= odom_due:
                self.step(now)
                last_tick = last_odom_tick = now
            elif now >= timer_due:
                self.step(now)
                last_tick = now
            else:
                until = min(timer_due, odom_due) if fresh else timer_due
                if duration is not None:
                    until = min(until, start + duration)
                self._wake.wait(max(0.0, until - now))

    def step(self, now: float) -> Command:
        """One tick (module docstring); returns the command published."""
        o = self.opts
        with self._lock:
            odom, imu, anchor = self._odom, self._imu, self._anchor
            self._odom_used = self._odom_count
        # The step number is the clock in periods (module docstring), never going back.
        self.tick = max(self.tick, self._step0 + int((now - self._t0) / self.period))
        command = Command(0.0, 0.0, 0.0)
        acted = False
        if odom is None or now - odom.received > o.stale:
            self._say(ERROR, "stale odometry: zero velocity" if odom else "waiting for odometry")
        elif imu is None or now - imu.received > o.stale:
            self._say(ERROR, "stale heading: zero velocity" if imu else "waiting for heading")
        elif anchor is None:
            self._say(ERROR, "waiting for an anchor detection")
        else:
            held = now - anchor.received > o.anchor_timeout
            command = self._act(now, odom.value, imu.value, anchor.value)
            acted = True
            if held:
                age = now - anchor.received
                self._say(WARN, f"anchor lost {age:.1f} s ago: holding the last detection")
            else:
                self._say(OK, "covering")
        self.cmd.publish(self._twist(command))
        key = "commands" if command != Command(0.0, 0.0, 0.0) else "zero_commands"
        converged = acted and self.agent.converged  # a robot that does not act has not
        with self._lock:  # one block: a snapshot holds whole ticks
            self.counts["ticks"] += 1
            self.counts[key] += 1
            if converged != (len(self.converged_changes) % 2 == 1):
                self.converged_changes.append(time.time())
        if now >= self._next_viz:
            self._next_viz = now + o.viz_period
            self._publish_views(odom is not None and anchor is not None)
        return command

    def _say(self, level: int, status: str) -> None:
        if status != self.status:
            self.log(f"node {self.id}: {status}")
        with self._lock:
            self.level, self.status = level, status

    def _act(
        self,
        now: float,
        pose: tuple[float, float, float],
        heading: tuple[float, float],
        anchor: tuple[float, float, float],
    ) -> Command:
        agent = self.agent
        agent.observe(
            Observation(
                step=self.tick,
                time=now - self._t0,
                pose=SE2(*pose),
                anchor=np.array(anchor[:2]),
                anchor_sigma=anchor[2],
                heading=heading[0],
                heading_sigma=heading[1],
                density=self._density,
            )
        )
        with self._lock:
            for j in self.table.silent(now):
                agent.forget(j)  # a dead neighbour leaves the partition now, not at max_age
            heard = self.table.current(now, self.tick, self.period)
            ages = self.table.ages(now, self.tick, self.period)
        if self.opts.neighbour_range is not None:
            ox, oy, _ = agent.anchor_relative_pose()
            heard = [
                m
                for m in heard
                if math.hypot(m.anchor_offset[0] - ox, m.anchor_offset[1] - oy)
                <= self.opts.neighbour_range
            ]
        self._gossip(agent.message(self.tick % 2**16))
        # Each neighbour's own position is as old as its message: the safety margin and the
        # relay count that age, as they do a relayed one's.
        agent.receive(heard, ages)
        dyn, vmax, wmax = self._limits
        return saturate(agent.act(), dyn, vmax, wmax)

    def _gossip(self, msg: Any) -> None:
        """Send this tick's message (lost at the sender with probability ``drop``)."""
        if self.drop > 0 and self._rng.random() < self.drop:
            with self._lock:
                self.counts["dropped_at_sender"] += 1
            return
        packet = wire.encode_state(
            to_wire(msg, clock_ms(time.time_ns()), self.period), 0, self._key
        )
        self._gossip_pub.put(packet)
        with self._lock:
            self.counts["gossip_sent"] += 1

    # -- outputs -----------------------------------------------------------------------------
    @staticmethod
    def _twist(c: Command) -> Any:
        v3 = "geometry_msgs/msg/Vector3"
        return rosmsg.message(
            TWIST_TYPE,
            linear=rosmsg.message(v3, x=float(c.vx), y=float(c.vy)),
            angular=rosmsg.message(v3, z=float(c.omega)),
        )

    def _publish_views(self, observed: bool) -> None:
        stamp_ns = time.time_ns()
        frame = self.opts.odom_frame
        head = rosmsg.header(stamp_ns, frame)
        if observed and self.counts["ticks"] > 0 and self.agent._obs is not None:
            square = self.agent.workspace().vertices
            p32 = "geometry_msgs/msg/Point32"
            polygon = rosmsg.message(
                "geometry_msgs/msg/Polygon",
                points=[rosmsg.message(p32, x=float(x), y=float(y)) for x, y in square],
            )
            self.boundary.publish(rosmsg.message(BOUNDARY_TYPE, header=head, polygon=polygon))
            self.markers.publish(self._marker_array(head, square))
        self.diagnostics.publish(self._diagnostic_array(stamp_ns))

    def _marker_array(self, head: Any, square: Any) -> Any:
        agent = self.agent
        mk = "visualization_msgs/msg/Marker"
        v3, rgba = "geometry_msgs/msg/Vector3", "std_msgs/msg/ColorRGBA"
        ns = f"anchorcov/robot_{self.id}"

        def loop(points: Any) -> list[Any]:
            pts = [rosmsg.point(x, y) for x, y in points]
            return [*pts, pts[0]] if pts else pts

        def marker(i: int, kind: int, **kw: Any) -> Any:
            kw.setdefault("pose", rosmsg.pose(0.0, 0.0, 0.0))
            return rosmsg.message(mk, header=head, ns=ns, id=i, type=kind, action=0, **kw)

        line, sphere = 4, 2  # Marker.LINE_STRIP, Marker.SPHERE
        cx, cy = (float(v) for v in agent.centroid)
        return rosmsg.message(
            MARKERS_TYPE,
            markers=[
                marker(0, line, scale=rosmsg.message(v3, x=0.02), points=loop(agent.cell),
                       color=rosmsg.message(rgba, r=0.1, g=0.5, b=1.0, a=1.0)),
                marker(1, line, scale=rosmsg.message(v3, x=0.03), points=loop(square),
                       color=rosmsg.message(rgba, r=0.2, g=0.8, b=0.2, a=1.0)),
                marker(2, sphere, scale=rosmsg.message(v3, x=0.06, y=0.06, z=0.06),
                       pose=rosmsg.pose(cx, cy, 0.0),
                       color=rosmsg.message(rgba, r=1.0, g=0.3, b=0.1, a=1.0)),
            ],
        )  # fmt: skip

    def _diagnostic_array(self, stamp_ns: int) -> Any:
        agent = self.agent
        r, theta = agent.boundary
        kv = "diagnostic_msgs/msg/KeyValue"
        with self._lock:
            values = {
                "radius_m": f"{r:.6f}",
                "angle_deg": f"{math.degrees(theta):.4f}",
                "consensus_converged": str(agent.consensus_converged).lower(),
                "converged": str(agent.converged).lower(),
                "neighbours": " ".join(map(str, self.table.neighbours(time.monotonic()))),
                "duplicates": str(self.table.duplicates),
                "late": str(self.table.late),
                "replayed": str(self.table.replayed),
                "rejected": str(self.rejected.total),
                **{k: str(v) for k, v in self.counts.items()},
            }
            level, message = self.level, self.status
        status = rosmsg.message(
            "diagnostic_msgs/msg/DiagnosticStatus",
            level=level,
            name=f"anchorcov: {self.namespace}",
            message=message,
            hardware_id=self.namespace,
            values=[rosmsg.message(kv, key=k, value=v) for k, v in values.items()],
        )
        return rosmsg.message(DIAGNOSTICS_TYPE, header=rosmsg.header(stamp_ns, ""), status=[status])

    # -- end ---------------------------------------------------------------------------------
    def summary(self) -> str:
        """The node's report (one JSON line)."""
        r, theta = self.agent.boundary
        with self._lock:
            report = {
                "robot": self.id,
                "status": self.status,
                **self.counts,
                "duplicates": self.table.duplicates,
                "late": self.table.late,
                "replayed": self.table.replayed,
                "rejected": self.rejected.as_dict(),
                "rejected_total": self.rejected.total,
                "neighbours": self.table.neighbours(time.monotonic()),
                "radius": r,
                "angle_deg": math.degrees(theta),
                "consensus_converged": self.agent.consensus_converged,
                "consensus_failed": self.agent.consensus_failed,
                "converged_changes": list(self.converged_changes),
            }
        return json.dumps(report)

    def close(self, timeout: float = 1.0) -> bool:
        """Zero velocity once more (the robot must not keep the last command), then close."""
        try:
            self.cmd.publish(self._twist(Command(0.0, 0.0, 0.0)))
        except Exception:  # the session may already be gone
            pass
        handles = [*self.ros.tokens[1:], *self.ros.handles, self._gossip_sub, self._gossip_pub]
        return close_session(self.session, self.ros.tokens[0], handles, timeout)

"""Zenoh sessions and the team's key expressions (documented for other languages in
``docs/runtime.md``).

Every key lives under one team prefix ``anchorcov/<team>``:

==========================================  ======  ==========================================
key expression                              writer  what
==========================================  ======  ==========================================
``anchorcov/<team>/robot/<id>/state``       robot   one envelope per consensus round
``anchorcov/<team>/robot/<id>/obs``         world   that robot's sensors, once per step
``anchorcov/<team>/robot/<id>/cmd``         robot   its velocity command, once per step
``anchorcov/<team>/robot/<id>/hello``       robot   its heartbeat, a few times a second
``anchorcov/<team>/alive/robot/<id>``       robot   liveliness token while the process lives
``anchorcov/<team>/alive/world``            world   liveliness token of the simulated world
``anchorcov/<team>/world/hello``            world   its heartbeat, a few times a second
``@ros2_lv/0/<zid>/…``                      robot   rmw_zenoh graph tokens of its ROS 2 node
                                                    and pose publisher (``ros.py``)
==========================================  ======  ==========================================

Sessions never scout by multicast: peers are found only through explicit endpoints
(``launch`` and the tests use ``tcp/127.0.0.1:PORT`` only). Without ``--listen``, Zenoh's own
default listeners apply (all interfaces for a router or a peer): pass ``--listen`` to choose;
:func:`exposed_endpoints` names what a node listens on beyond this machine, for its first log
line.
A JSON5 Zenoh configuration file (for TLS, access control, …) can be given; the explicit
options are applied on top of it.
"""

from __future__ import annotations

import json
import re
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ..experiments.config import Scenario

__all__ = [
    "MODES",
    "Heartbeat",
    "NodeOptions",
    "TeamKeys",
    "close_session",
    "exposed_endpoints",
    "listen_endpoints",
    "open_node_session",
    "open_session",
    "session_config",
]

MODES = ("peer", "client", "router")
# A team name is also part of each robot's ROS 2 topic name, so it follows ROS naming.
_TEAM = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,63}")
_ENDPOINT = re.compile(r"(tcp|udp|tls|quic|ws|unixsock-stream)/\S+")


@dataclass(kw_only=True)
class NodeOptions:
    """What a robot and the world process both take: the trial, the team and its key, and the
    Zenoh session (``mode``, ``listen``, ``connect``, ``zenoh_config``: :func:`session_config`)."""

    scenario: Scenario
    method: str = "aoc"
    seed: int = 0
    team: str = "team"
    key: bytes | None = None
    #: This run's id, bound into every HMAC tag with the team name ("" binds no run).
    run_id: str = ""
    mode: str = "peer"
    listen: list[str] | None = None
    connect: list[str] | None = None
    zenoh_config: str | None = None


@dataclass(frozen=True)
class TeamKeys:
    """The key expressions of one team (see the module docstring)."""

    team: str

    def __post_init__(self) -> None:
        if not _TEAM.fullmatch(self.team):
            raise ValueError(
                f"team: {self.team!r} is not allowed; use a letter, then up to 63 letters, "
                "digits or '_' (it is part of ROS 2 topic names)"
            )

    @property
    def prefix(self) -> str:
        return f"anchorcov/{self.team}"

    def state(self, robot: int | str) -> str:
        return f"{self.prefix}/robot/{robot}/state"

    def obs(self, robot: int | str) -> str:
        return f"{self.prefix}/robot/{robot}/obs"

    def cmd(self, robot: int | str) -> str:
        return f"{self.prefix}/robot/{robot}/cmd"

    def hello(self, robot: int | str) -> str:
        return f"{self.prefix}/robot/{robot}/hello"

    def alive(self, robot: int | str) -> str:
        return f"{self.prefix}/alive/robot/{robot}"

    @property
    def alive_world(self) -> str:
        return f"{self.prefix}/alive/world"

    @property
    def world_hello(self) -> str:
        return f"{self.prefix}/world/hello"

    @staticmethod
    def robot_of(key: str) -> int | None:
        """The robot id in ``…/robot/<id>/…`` or ``…/alive/robot/<id>``, else None."""
        parts = str(key).split("/")
        for k in range(len(parts) - 1):
            if parts[k] == "robot" and parts[k + 1].isdigit():
                return int(parts[k + 1])
        return None


def session_config(
    mode: str = "peer",
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    config_file: str | Path | None = None,
    connect_timeout: float = 30.0,
    timestamping: bool = False,
) -> Any:
    """A ``zenoh.Config``: ``mode`` (peer, client or router), explicit endpoints (``connect``
    ones retried for up to ``connect_timeout`` s), multicast scouting off; ``config_file``
    (JSON5) first, for what the options do not cover (TLS …). ``timestamping`` stamps every
    sample with the session's hybrid logical clock, as rmw_zenoh's default configuration does:
    a zenoh-ext advanced publisher without sample-miss detection (a best-effort transient-local
    ROS 2 publisher, :mod:`.rosgraph`) orders its cache by those stamps and is refused without."""
    import zenoh

    if mode not in MODES:
        raise ValueError(f"zenoh mode: {mode!r} is not allowed; allowed: {', '.join(MODES)}")
    for e in [*(listen or []), *(connect or [])]:
        if not _ENDPOINT.fullmatch(e):
            raise ValueError(
                f"zenoh endpoint: {e!r} is not an endpoint; expected e.g. tcp/127.0.0.1:7447"
            )
    if config_file is not None:
        path = Path(config_file)
        if not path.is_file():
            raise ValueError(f"zenoh config: {path} is not a regular file (missing?)")
        try:
            config = zenoh.Config.from_file(str(path))
        except Exception as exc:  # zenoh raises its own error type for a bad file
            raise ValueError(f"zenoh config: {path}: {exc}") from None
    else:
        config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    if timestamping:
        config.insert_json5("timestamping/enabled", "true")
    if listen is not None:
        config.insert_json5("listen/endpoints", json.dumps(listen))
    if connect is not None:
        config.insert_json5("connect/endpoints", json.dumps(connect))
        # Keep trying (briefly, often) rather than fail at once: a robot process may start
        # before the router it connects to is listening.
        config.insert_json5("connect/timeout_ms", str(round(connect_timeout * 1000)))
        config.insert_json5(
            "connect/retry", "{period_init_ms: 50, period_max_ms: 500, period_increase_factor: 2}"
        )
    return config


class Heartbeat:
    """A process's hellos (``wire.encode_hello``: a random incarnation, a rising sequence
    number, tagged under the team key) on ``key``: one at once, then every ``period`` seconds
    from a thread of its own (a long step or a compile does not silence it) until
    :meth:`stop`."""

    def __init__(self, session: Any, key: str, sender: int, team_key: Any, period: float) -> None:
        import secrets

        from . import wire

        self._encode = lambda seq: wire.encode_hello(sender, self.incarnation, seq, team_key)
        self.incarnation = secrets.randbits(64) or 1
        self._publisher = session.declare_publisher(key)
        self._period = period
        self._seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, name="hello", daemon=True)

    def start(self) -> None:
        self.beat()
        self._thread.start()

    def beat(self) -> None:
        self._seq += 1
        self._publisher.put(self._encode(self._seq))

    def _beat(self) -> None:
        while not self._stop.wait(self._period):
            try:
                self.beat()
            except Exception:  # the session is closing under it: nothing left to tell
                return

    def stop(self, timeout: float = 0.5) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)


def listen_endpoints(config: Any, mode: str) -> list[str]:
    """The endpoints a session opened with ``config`` in ``mode`` listens on (Zenoh's default,
    a list per mode, when none are set)."""
    value = json.loads(config.get_json("listen/endpoints"))
    if isinstance(value, dict):
        value = value.get(mode) or []
    return [str(e) for e in value or []]


_WILDCARD_HOSTS = {"0.0.0.0", "[::]", "::", ""}


def exposed_endpoints(config: Any, mode: str) -> list[str]:
    """The listen endpoints of ``config`` that bind every interface (``0.0.0.0``, ``[::]``), so
    that other hosts can reach the session: what a node should say in its first log line."""
    out = []
    for endpoint in listen_endpoints(config, mode):
        proto, _, address = endpoint.partition("/")
        if proto == "unixsock-stream":
            continue
        host = address.split("#", 1)[0].split("?", 1)[0].rpartition(":")[0]
        if host in _WILDCARD_HOSTS:
            out.append(endpoint)
    return out


def open_node_session(
    opts: NodeOptions,
    log: Callable[[str], None],
    who: str,
    keep_local: str,
    timestamping: bool = False,
) -> Any:
    """The Zenoh session of a node from its options (``mode``, ``listen``, ``connect``,
    ``zenoh_config``; ``timestamping`` as :func:`session_config`'s), first saying in one line if
    it listens on every interface: ``who`` names the node, ``keep_local`` the options that would
    keep it on this machine."""
    config = session_config(
        opts.mode, opts.listen, opts.connect, opts.zenoh_config, timestamping=timestamping
    )
    exposed = exposed_endpoints(config, opts.mode)
    if exposed:
        log(
            f"{who}: listening on {', '.join(exposed)}: every interface, so other hosts can "
            f"connect ({keep_local} keeps it on this machine)"
        )
    return open_session(config)


def open_session(config: Any) -> Any:
    """``zenoh.open(config)`` with a one-line error for what cannot be opened.

    The call runs on a thread of its own while this one waits in short, interruptible steps:
    in client mode with no router it blocks for the whole connect timeout (about 30 s) inside
    Zenoh's native code, where no signal handler can run, so SIGTERM and Ctrl-C would wait
    that long. Interrupted, the opening thread is abandoned (a daemon; the process is ending).
    """
    import zenoh

    done = threading.Event()
    outcome: list[Any] = []

    def opener() -> None:
        try:
            outcome.append(("session", zenoh.open(config)))
        except Exception as exc:  # e.g. an endpoint already in use
            outcome.append(("error", exc))
        finally:
            done.set()

    threading.Thread(target=opener, name="zenoh-open", daemon=True).start()
    while not done.wait(0.05):
        pass
    kind, value = outcome[0]
    if kind == "error":
        raise RuntimeError(f"zenoh: cannot open a session: {value}".splitlines()[0]) from None
    return value


def close_session(session: Any, token: Any, subscribers: list[Any], timeout: float = 1.0) -> bool:
    """Undeclare a node's liveliness token and subscribers (each may already be gone with the
    session), then close the session: on a thread of its own, waited for at most ``timeout``
    seconds (with its router gone, or a callback stuck on a full pipe, a close can hang).
    Returns whether it finished; the caller then exits whatever the answer."""

    def close() -> None:
        for closer in (token.undeclare, *(s.undeclare for s in subscribers), session.close):
            try:
                closer()
            except Exception:  # already gone with the session
                pass

    closer = threading.Thread(target=close, name="zenoh-close", daemon=True)
    closer.start()
    closer.join(timeout)
    return not closer.is_alive()

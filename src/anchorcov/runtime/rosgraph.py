"""A ROS 2 node as rmw_zenoh lays it out in one Zenoh session: its publishers, subscriptions
and the liveliness tokens ``ros2 node list`` / ``ros2 topic list`` read.

Keys, tokens and attachments come from :mod:`.ros` (the layout of rmw_zenoh's
``liveliness_utils.cpp`` and ``rmw_publisher_data.cpp``), message bytes from :mod:`.rosmsg`
(rosbags). Entity ids are drawn from one counter per node, the node first (0), as rmw_zenoh
draws them per context; every entity uses the ROS default QoS profile (reliable, volatile,
keep last 10), which is what its token says.
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable
from typing import Any

from . import ros, rosmsg

__all__ = ["RosGraphNode", "RosPublisher", "resolve_topic"]

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def resolve_topic(topic: str, namespace: str) -> str:
    """The fully qualified name of ``topic`` in ``namespace`` (ROS name resolution without
    remapping or ``~``): an absolute name as it is, a relative one under the namespace."""
    name = str(topic)
    if not name or name.endswith("/") or "//" in name:
        raise ValueError(f"topic: {topic!r} is not a ROS name")
    full = name if name.startswith("/") else f"{namespace.rstrip('/')}/{name}"
    if not all(_NAME.fullmatch(part) for part in full[1:].split("/")):
        raise ValueError(
            f"topic: {topic!r} is not a ROS name (parts of letters, digits and '_', no leading "
            "digit, separated by '/')"
        )
    return full


class RosPublisher:
    """One ROS 2 publisher: CDR bytes of ``ros_type`` on its rmw_zenoh key, each with the
    33-byte attachment (sequence number from 1, wall-clock source time, gid)."""

    def __init__(self, session: Any, topic: str, ros_type: str, domain_id: int, gid: bytes):
        self.topic = topic
        self.type = rosmsg.ros_type(ros_type)
        self.key = ros.ros_topic_key(
            topic, domain_id, type_name=self.type.dds_name, type_hash=self.type.hash
        )
        self._pub = session.declare_publisher(self.key)
        self._gid = gid
        self._seq = 0
        self._lock = threading.Lock()
        self.sent = 0

    def publish(self, msg: Any) -> None:
        data = rosmsg.encode(msg, self.type.name)
        with self._lock:
            self._seq += 1
            seq = self._seq
        self._pub.put(data, attachment=ros.rmw_attachment(seq, time.time_ns(), self._gid))
        self.sent += 1

    def undeclare(self) -> None:
        self._pub.undeclare()


class RosGraphNode:
    """A ROS 2 node named ``name`` in ``namespace`` on ``domain_id``, in ``session``.

    ``gid_prefix`` (4 bytes) starts every publisher's gid, the entity id follows (rmw_zenoh
    hashes the token instead; its subscribers only pass the gid up, see :mod:`.ros`)."""

    def __init__(
        self, session: Any, name: str, namespace: str, domain_id: int, gid_prefix: bytes
    ) -> None:
        self.session = session
        self.name = name
        self.namespace = namespace
        self.domain_id = domain_id
        self._gid_prefix = gid_prefix
        self._zid = str(session.zid())
        self._next_id = 1
        self.tokens: list[Any] = []
        self.handles: list[Any] = []
        self.token_keys: list[str] = []
        self._token(ros.ros_node_liveliness_key(self._zid, 0, name, namespace, domain_id=domain_id))

    def _token(self, key: str) -> None:
        self.token_keys.append(key)
        self.tokens.append(self.session.liveliness().declare_token(key))

    def _entity(self) -> int:
        entity, self._next_id = self._next_id, self._next_id + 1
        return entity

    def publisher(self, topic: str, ros_type: str) -> RosPublisher:
        """A publisher on ``topic`` (resolved in the node's namespace) and its ``MP`` token."""
        full = resolve_topic(topic, self.namespace)
        entity = self._entity()
        gid = self._gid_prefix + entity.to_bytes(4, "big") + bytes(8)
        pub = RosPublisher(self.session, full, ros_type, self.domain_id, gid)
        self.handles.append(pub)
        t = pub.type
        self._token(
            ros.ros_publisher_liveliness_key(
                self._zid,
                0,
                entity,
                self.name,
                full,
                self.namespace,
                domain_id=self.domain_id,
                type_name=t.dds_name,
                type_hash=t.hash,
            )
        )
        return pub

    def subscription(self, topic: str, ros_type: str, callback: Callable[[Any], None]) -> str:
        """Subscribe ``callback(sample)`` to ``topic``'s rmw_zenoh key and declare its ``MS``
        token; returns the key."""
        full = resolve_topic(topic, self.namespace)
        t = rosmsg.ros_type(ros_type)
        key = ros.ros_topic_key(full, self.domain_id, type_name=t.dds_name, type_hash=t.hash)
        self.handles.append(self.session.declare_subscriber(key, callback))
        self._token(
            ros.ros_subscription_liveliness_key(
                self._zid,
                0,
                self._entity(),
                self.name,
                full,
                self.namespace,
                domain_id=self.domain_id,
                type_name=t.dds_name,
                type_hash=t.hash,
            )
        )
        return key

"""A ROS 2 node as rmw_zenoh lays it out in one Zenoh session: its publishers, subscriptions
and the liveliness tokens ``ros2 node list`` / ``ros2 topic list`` read.

Keys, tokens and attachments come from :mod:`.ros` (the layout of rmw_zenoh's
``liveliness_utils.cpp`` and ``rmw_publisher_data.cpp``), message bytes from :mod:`.rosmsg`
(rosbags). Entity ids are drawn from one counter per node, the node first (0), as rmw_zenoh
draws them per context. Every entity of a node uses one :class:`QosProfile` (the ROS default
profile, reliable, volatile, keep last 10, unless told otherwise); its token says which, and
its Zenoh publisher or subscriber is declared as rmw_zenoh declares it for that profile
(``rmw_publisher_data.cpp``, ``rmw_subscription_data.cpp``):

* reliability: Zenoh ``Reliability.RELIABLE`` or ``BEST_EFFORT``; congestion control ``BLOCK``
  for reliable keep-all, ``DROP`` otherwise;
* transient local: a zenoh-ext advanced publisher caching the last ``depth`` samples, detectable
  by late subscribers (and, when reliable, announcing its last sequence number every 0.5 s, so
  a subscriber recovers a lost last sample); the subscription an advanced subscriber that
  queries up to ``depth`` cached samples of every publisher it detects, joining early or late.
  Volatile publishers and subscriptions are plain Zenoh ones: nothing is kept for late joiners.
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable
from typing import Any

# The QoS vocabulary lives in .qos, which the command line's parser imports without rosmsg's
# NumPy (about 0.1 s of every command's start-up); it is part of this module's interface too.
from . import ros, rosmsg
from .qos import (
    DURABILITIES,
    HEARTBEAT_PERIOD,
    HISTORIES,
    MAX_QOS_DEPTH,
    RELIABILITIES,
    QosProfile,
)

__all__ = [
    "DURABILITIES",
    "HISTORIES",
    "MAX_QOS_DEPTH",
    "RELIABILITIES",
    "QosProfile",
    "RosGraphNode",
    "RosPublisher",
    "resolve_topic",
]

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

    def __init__(
        self,
        session: Any,
        topic: str,
        ros_type: str,
        domain_id: int,
        gid: bytes,
        qos: QosProfile | None = None,
    ) -> None:
        self.topic = topic
        self.type = rosmsg.ros_type(ros_type)
        self.qos = QosProfile() if qos is None else qos
        self.key = ros.ros_topic_key(
            topic, domain_id, type_name=self.type.dds_name, type_hash=self.type.hash
        )
        options = self.qos.publisher_options()
        if self.qos.transient_local:
            from zenoh import ext

            # rmw_zenoh: a cache of `depth` samples, publisher detection (a late subscriber
            # learns of it and queries the cache), and for reliable ones sporadic heartbeats
            # with the last sequence number so a subscriber can recover a lost last sample.
            miss = (
                ext.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=HEARTBEAT_PERIOD)
                if self.qos.reliable
                else None
            )
            self._pub = ext.declare_advanced_publisher(
                session,
                self.key,
                cache=ext.CacheConfig(self.qos.depth),
                publisher_detection=True,
                sample_miss_detection=miss,
                **options,
            )
        else:
            # rmw_zenoh declares an advanced publisher with no cache here, which is a plain one.
            self._pub = session.declare_publisher(self.key, **options)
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
    hashes the token instead; its subscribers only pass the gid up, see :mod:`.ros`). Every
    publisher and subscription has ``qos`` (the ROS default profile when None)."""

    def __init__(
        self,
        session: Any,
        name: str,
        namespace: str,
        domain_id: int,
        gid_prefix: bytes,
        qos: QosProfile | None = None,
    ) -> None:
        self.session = session
        self.qos = QosProfile() if qos is None else qos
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
        pub = RosPublisher(self.session, full, ros_type, self.domain_id, gid, self.qos)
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
                qos=self.qos.keyexpr(),
            )
        )
        return pub

    def subscription(self, topic: str, ros_type: str, callback: Callable[[Any], None]) -> str:
        """Subscribe ``callback(sample)`` to ``topic``'s rmw_zenoh key and declare its ``MS``
        token; returns the key."""
        full = resolve_topic(topic, self.namespace)
        t = rosmsg.ros_type(ros_type)
        key = ros.ros_topic_key(full, self.domain_id, type_name=t.dds_name, type_hash=t.hash)
        if self.qos.transient_local:
            from zenoh import ext

            # rmw_zenoh: history from every cached publisher it detects, early or late (up
            # to `depth` samples each), and for reliable ones recovery of missed samples on
            # the publishers' heartbeats. Zenoh subscribers have no reliability of their own.
            recovery = ext.RecoveryConfig(periodic_queries=None, heartbeat=True)
            handle = ext.declare_advanced_subscriber(
                self.session,
                key,
                callback,
                history=ext.HistoryConfig(detect_late_publishers=True, max_samples=self.qos.depth),
                recovery=recovery if self.qos.reliable else None,
                subscriber_detection=True,
            )
        else:
            handle = self.session.declare_subscriber(key, callback)
        self.handles.append(handle)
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
                qos=self.qos.keyexpr(),
            )
        )
        return key

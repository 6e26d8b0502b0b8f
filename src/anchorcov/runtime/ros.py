"""A robot's pose as ROS 2 sees it over rmw_zenoh: key expressions, CDR bytes, attachment.

Pure encoding, no Zenoh session: everything here returns ``str`` or ``bytes`` that a Zenoh
publisher puts on the wire so that a ROS 2 system running ``rmw_zenoh_cpp`` (Jazzy, Kilted,
Rolling) sees the robot's anchor-relative pose as a ``geometry_msgs/msg/PoseStamped``.

Sources
-------
Everything below was read from these files (GitHub repository, path):

* ``ros2/rmw_zenoh`` ``rmw_zenoh_cpp/src/detail/liveliness_utils.cpp``: ``TopicInfo``
  builds the data key, ``Entity`` builds the liveliness key and the gid, ``qos_to_keyexpr``,
  ``mangle_name``; and ``docs/design.md`` (section "Topic and Service name mapping to Zenoh key
  expressions" and "Graph Cache"), whose examples the tests reproduce exactly.
* ``ros2/rmw_zenoh`` ``rmw_zenoh_cpp/src/detail/type_support_common.cpp``
  (``_create_type_name``: the DDS type name) and ``rmw_zenoh_cpp/src/detail/cdr.cpp``
  (Fast-CDR with ``DDS_CDR``, native endianness: XCDR1 little endian on every host ROS 2 ships).
* ``ros2/rmw_zenoh`` ``rmw_zenoh_cpp/src/detail/rmw_publisher_data.cpp`` (``publish``: the
  attachment, a per-publisher sequence number starting at 1, the system clock in ns) and
  ``rmw_zenoh_cpp/src/detail/attachment_helpers.cpp`` (``AttachmentData::serialize_to_zbytes``).
* ``rmw_zenoh_cpp/src/detail/qos.cpp``: the defaults that ``qos_to_keyexpr`` leaves out.
* ``eclipse-zenoh/zenoh-cpp`` ``include/zenoh/api/ext/serialization.hxx`` and
  ``eclipse-zenoh/zenoh`` ``zenoh-ext/src/serialization.rs``: integers are written little
  endian, a ``std::array`` / ``[T; N]`` as a LEB128 length then its elements.

Data key
--------
``<domain_id>/<topic without its leading slash>/<DDS type name>/<type hash>``, e.g.::

    0/anchorcov/robot_3/pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_10f3…4cd8

The type hash is the REP-2016 ``RIHS01_`` hash of the type description (ROS 2 Iron and later);
the one for ``geometry_msgs/msg/PoseStamped`` is :data:`POSE_STAMPED_TYPE_HASH`.

Payload (CDR)
-------------
A 4-byte encapsulation header ``00 01 00 00`` (CDR, little endian, no options), then the message
in XCDR1. Alignment is relative to the first byte *after* the header. With ``n`` the byte length
of ``frame_id`` (no NUL) and ``P = 8 * ceil((13 + n) / 8)``:

=========  ==========  ======  ===============================================================
payload    CDR offset  bytes   field
=========  ==========  ======  ===============================================================
0          --          4       encapsulation header ``00 01 00 00``
4          0           4       ``header.stamp.sec`` (int32)
8          4           4       ``header.stamp.nanosec`` (uint32, < 10**9)
12         8           4       ``header.frame_id`` length ``n + 1`` (uint32, counts the NUL)
16         12          n + 1   ``frame_id`` bytes, then NUL
17 + n     13 + n      0..7    padding to an 8-byte boundary (``P``)
4 + P      P           8 x 3   ``pose.position`` x, y, z (float64); z = 0
28 + P     P + 24      8 x 4   ``pose.orientation`` x, y, z, w (float64); 0, 0, sin θ/2, cos θ/2
=========  ==========  ======  ===============================================================

Total ``4 + P + 56`` bytes (76 for ``frame_id`` of up to 3 characters). Nothing trails the
last double. This module writes zero padding; its decoder skips padding unread, since Fast-CDR
(which rmw_zenoh serializes with) advances over it without writing.

Attachment
----------
Every sample rmw_zenoh publishes carries an attachment that its subscriptions require
(a sample without one is dropped with "Unable to obtain attachment"). Since rmw_zenoh_cpp
0.2.4 for Jazzy (ros/rosdistro PR 45285, "Change serialization format in
attachment_helpers.cpp (#605)") and 0.6.0 for Rolling (ros2/rmw_zenoh PR 601), and so in every
Kilted release, it is the zenoh-ext serialization of ``int64 sequence_number, int64
source_timestamp, std::array<uint8_t, 16> source_gid``, 33 bytes:

=======  =====  ==================================================================
offset   bytes  field
=======  =====  ==================================================================
0        8      ``sequence_number``, int64 little endian (1 for the first sample)
8        8      ``source_timestamp``, int64 little endian, ns since the Unix epoch
16       1      ``0x10``: the gid's length, 16, as a LEB128 varint
17       16     ``source_gid``
=======  =====  ==================================================================

Jazzy releases up to 0.2.3 used the older, labelled layout instead: each field preceded by its
name as a zenoh-ext string (varint length, UTF-8): ``"sequence_number"``, ``"source_timestamp"``,
``"source_gid"`` (77 bytes, ``rmw_attachment(..., labelled=True)``). The two layouts are not
compatible; pick the one the ROS 2 side runs.

rmw_zenoh derives a publisher's gid from its liveliness key (XXH3-128, low then high 64-bit half
little endian). Subscribers only pass it up as ``message_info.publisher_gid``, so any 16 bytes
stable per publisher work; this module does not compute the hash.

Publishing
----------
rmw_zenoh puts the payload on the data key with the attachment and no Zenoh encoding, from a
publisher declared with congestion control DROP (BLOCK only for reliable keep-all) and Zenoh
reliability following the QoS; transient-local publishers are zenoh-ext advanced publishers
with a cache of ``depth`` samples (``rmw_publisher_data.cpp``).

Liveliness (graph discovery)
----------------------------
For ``ros2 node list`` / ``ros2 topic list`` a node and each of its publishers hold a Zenoh
liveliness token (``session.liveliness().declare_token(key)``)::

    @ros2_lv/<domain>/<zid>/<node_id>/<node_id>/NN/<enclave>/<namespace>/<node_name>
    @ros2_lv/<domain>/<zid>/<node_id>/<entity_id>/MP/<enclave>/<namespace>/<node_name>/
        <topic>/<DDS type name>/<type hash>/<qos>

(one line, no break), where every ``/`` inside a name is replaced by ``%`` (so the root
namespace and the default enclave ``/`` become ``%``), ``zid`` is the session's Zenoh id as
Zenoh prints it (``str(session.zid())``) and the ids are decimal numbers unique within the
session (rmw_zenoh counts them per context). See :func:`rmw_qos_keyexpr` for ``<qos>``.
"""

from __future__ import annotations

import math
import re
import struct

from ..validate import integer, real

__all__ = [
    "POSE_STAMPED_TYPE",
    "POSE_STAMPED_TYPE_HASH",
    "POSE_STAMPED_TYPE_NAME",
    "RMW_GID_SIZE",
    "decode_pose_stamped",
    "decode_rmw_attachment",
    "pose_stamped_cdr",
    "rmw_attachment",
    "rmw_qos_keyexpr",
    "ros_node_liveliness_key",
    "ros_publisher_liveliness_key",
    "ros_subscription_liveliness_key",
    "ros_topic_key",
]

POSE_STAMPED_TYPE = "geometry_msgs/msg/PoseStamped"
"""The ROS 2 interface name of the message."""

POSE_STAMPED_TYPE_NAME = "geometry_msgs::msg::dds_::PoseStamped_"
"""The DDS type name rmw_zenoh puts in keys (``<package>::msg::dds_::<Name>_``)."""

POSE_STAMPED_TYPE_HASH = "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
"""REP-2016 type hash of ``geometry_msgs/msg/PoseStamped`` (unchanged from Iron to Rolling)."""

RMW_GID_SIZE = 16
"""Bytes in a publisher gid (``RMW_GID_STORAGE_SIZE`` from Iron on)."""

_ENCAPSULATION = b"\x00\x01\x00\x00"
_HEAD = struct.Struct("<iII")  # stamp.sec, stamp.nanosec, frame_id length (incl. NUL)
_POSE = struct.Struct("<7d")  # position x, y, z; orientation x, y, z, w
_INT64 = struct.Struct("<q")
_MAX_FRAME_ID = 255
_INT32_MAX = 2**31 - 1
_INT64_MAX = 2**63 - 1
_NS_PER_S = 1_000_000_000
_PLANAR_TOL = 1e-9
_UNIT_TOL = 1e-6

_TOKEN = r"[A-Za-z_][A-Za-z0-9_]*"
_FULL_NAME = re.compile(rf"(?:/{_TOKEN})+")
_NODE_NAME = re.compile(_TOKEN)
_ZID = re.compile(r"[0-9a-f]{1,32}")
_TYPE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:::[A-Za-z_][A-Za-z0-9_]*)+")
_TYPE_HASH = re.compile(r"RIHS01_[0-9a-f]{64}")

_ATTACHMENT_LABELS = (b"sequence_number", b"source_timestamp", b"source_gid")
_PLAIN_ATTACHMENT_SIZE = 8 + 8 + 1 + RMW_GID_SIZE
_LABELLED_ATTACHMENT_SIZE = _PLAIN_ATTACHMENT_SIZE + sum(1 + len(s) for s in _ATTACHMENT_LABELS)


# --------------------------------------------------------------------------- validation helpers


def _frame_id(value: object) -> bytes:
    """The ASCII bytes of a valid ``frame_id``, or ValueError."""
    if not isinstance(value, str):
        raise ValueError(f"frame_id must be a str, got {type(value).__name__}")
    if len(value) > _MAX_FRAME_ID:
        raise ValueError(f"frame_id must be at most {_MAX_FRAME_ID} characters, got {len(value)}")
    if not value.isascii() or "\x00" in value:
        raise ValueError(f"frame_id must be ASCII without NUL characters, got {value!r}")
    return value.encode("ascii")


def _full_name(name: str, value: object) -> str:
    """A fully qualified ROS 2 name (``/a/b_2``), or ValueError naming ``name``."""
    if not isinstance(value, str) or not _FULL_NAME.fullmatch(value):
        raise ValueError(
            f"{name} must be a fully qualified ROS 2 name like '/anchorcov/robot_3/pose' "
            f"(tokens of letters, digits and '_', none starting with a digit), got {value!r}"
        )
    return value


def _namespace(name: str, value: object) -> str:
    """A ROS 2 namespace: ``/`` or a fully qualified name, or ValueError naming ``name``."""
    if value == "/":
        return "/"
    return _full_name(name, value)


def _pattern(name: str, value: object, pattern: re.Pattern[str], allowed: str) -> str:
    """``value`` if it is a str matching ``pattern``, or ValueError naming ``name``."""
    if not isinstance(value, str) or not pattern.fullmatch(value):
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return value


def _mangle(name: str) -> str:
    """rmw_zenoh's ``mangle_name``: every ``/`` becomes ``%``."""
    return name.replace("/", "%")


def _gid(value: object) -> bytes:
    """A 16-byte gid, or ValueError."""
    if not isinstance(value, bytes | bytearray | memoryview):
        raise ValueError(f"gid must be {RMW_GID_SIZE} bytes, got {type(value).__name__}")
    gid = bytes(value)
    if len(gid) != RMW_GID_SIZE:
        raise ValueError(f"gid must be exactly {RMW_GID_SIZE} bytes, got {len(gid)}")
    return gid


# --------------------------------------------------------------------------------- the message


def pose_stamped_cdr(x: float, y: float, theta: float, stamp_ns: int, frame_id: str) -> bytes:
    """Serialize a planar pose as a ROS 2 ``geometry_msgs/msg/PoseStamped`` (CDR, LE).

    Args:
        x: Position x in metres (finite).
        y: Position y in metres (finite).
        theta: Heading in radians (finite); the orientation is the rotation by ``theta`` about
            z, ``(0, 0, sin(theta/2), cos(theta/2))``, exactly as given (not normalized).
        stamp_ns: Stamp in ns since the epoch of the clock in use, ``>= 0`` with whole seconds
            fitting an int32 (before 2038-01-19 for the Unix epoch).
        frame_id: ASCII without NUL, at most 255 characters; may be empty.

    Returns:
        The serialized message with its 4-byte encapsulation header; see the module docstring
        for the byte layout.

    Raises:
        ValueError: An argument is out of its range; the message names it.
    """
    px = real("x", x)
    py = real("y", y)
    heading = real("theta", theta)
    stamp = integer("stamp_ns", stamp_ns, 0, (_INT32_MAX + 1) * _NS_PER_S - 1)
    name = _frame_id(frame_id) + b"\x00"
    # The bytes come from rosbags' serializer (the table above is what it writes, and what
    # rmw_zenoh's Fast-CDR writes); only the checks are ours.
    from . import rosmsg

    half = 0.5 * heading
    msg = rosmsg.message(
        POSE_STAMPED_TYPE,
        header=rosmsg.header(stamp, name[:-1].decode("ascii")),
        pose=rosmsg.message(
            "geometry_msgs/msg/Pose",
            position=rosmsg.point(px, py),
            orientation=rosmsg.message(
                "geometry_msgs/msg/Quaternion", z=math.sin(half), w=math.cos(half)
            ),
        ),
    )
    return rosmsg.encode(msg, POSE_STAMPED_TYPE)


def decode_pose_stamped(data: bytes) -> tuple[float, float, float, int, str]:
    """Parse what :func:`pose_stamped_cdr` writes, strictly.

    Args:
        data: A serialized ``PoseStamped`` with its encapsulation header (bytes-like).

    Returns:
        ``(x, y, theta, stamp_ns, frame_id)``, with ``theta`` in ``[-pi, pi]`` (the quaternion's
        sign is immaterial).

    Raises:
        ValueError: The header is not ``00 01 00 00``; the data is truncated or has trailing
            bytes; the string is not NUL terminated or holds a NUL or invalid UTF-8; the stamp
            is negative or its nanoseconds exceed a second; a value is not finite; or the pose
            is not planar (position z, orientation x or y nonzero, or not a unit quaternion).
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise ValueError(f"data must be bytes, got {type(data).__name__}")
    raw = bytes(data)
    if len(raw) < len(_ENCAPSULATION):
        raise ValueError(f"data is truncated: {len(raw)} bytes, no room for the CDR header")
    if raw[:4] != _ENCAPSULATION:
        raise ValueError(
            f"data must start with the CDR little-endian header 00 01 00 00, got {raw[:4].hex(' ')}"
        )
    body = raw[4:]
    if len(body) < _HEAD.size:
        raise ValueError(f"data is truncated: {len(raw)} bytes, the header needs 16")
    sec, nanosec, length = _HEAD.unpack_from(body, 0)
    if length < 1:
        raise ValueError("frame_id length must be at least 1 (CDR strings count their NUL)")
    end = _HEAD.size + length
    offset = end + (-end % 8)
    expected = offset + _POSE.size
    if len(body) < expected:
        raise ValueError(f"data is truncated: {len(raw)} bytes, expected {expected + 4}")
    if len(body) > expected:
        raise ValueError(f"data has {len(body) - expected} trailing bytes after the pose")
    text = body[_HEAD.size : end]
    if text[-1] != 0:
        raise ValueError("frame_id must end with a NUL byte")
    if 0 in text[:-1]:
        raise ValueError("frame_id must not contain a NUL byte")
    try:
        frame_id = text[:-1].decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError("frame_id must be valid UTF-8") from None
    if sec < 0:
        raise ValueError(f"header.stamp.sec must be >= 0, got {sec}")
    if nanosec >= _NS_PER_S:
        raise ValueError(f"header.stamp.nanosec must be < 10**9, got {nanosec}")
    px, py, pz, qx, qy, qz, qw = _POSE.unpack_from(body, offset)
    if not all(math.isfinite(v) for v in (px, py, pz, qx, qy, qz, qw)):
        raise ValueError("pose values must be finite")
    if abs(pz) > _PLANAR_TOL or abs(qx) > _PLANAR_TOL or abs(qy) > _PLANAR_TOL:
        raise ValueError(f"pose must be planar (z, qx, qy = 0), got z={pz!r} qx={qx!r} qy={qy!r}")
    if abs(math.hypot(qz, qw) - 1.0) > _UNIT_TOL:
        raise ValueError(f"orientation must be a unit quaternion, got |q|={math.hypot(qz, qw)!r}")
    if qw < 0.0:
        qz, qw = -qz, -qw
    theta = 2.0 * math.atan2(qz, qw)
    return px, py, theta, sec * _NS_PER_S + nanosec, frame_id


# ---------------------------------------------------------------------------------------- keys


def ros_topic_key(
    topic: str,
    domain_id: int = 0,
    *,
    type_name: str = POSE_STAMPED_TYPE_NAME,
    type_hash: str = POSE_STAMPED_TYPE_HASH,
) -> str:
    """The Zenoh key rmw_zenoh publishes and subscribes a topic on.

    ``<domain_id>/<topic without the leading slash>/<type_name>/<type_hash>``, as
    ``TopicInfo`` builds it in rmw_zenoh's ``liveliness_utils.cpp``.

    Args:
        topic: Fully qualified topic name, e.g. ``/anchorcov/robot_3/pose``.
        domain_id: The ROS domain (``ROS_DOMAIN_ID``), ``>= 0``.
        type_name: DDS type name; ``PoseStamped`` by default.
        type_hash: ``RIHS01_`` type hash; ``PoseStamped``'s by default.

    Raises:
        ValueError: An argument is malformed; the message names it.
    """
    name = _full_name("topic", topic)
    domain = integer("domain_id", domain_id, 0, 2**32 - 1)
    dds = _pattern("type_name", type_name, _TYPE_NAME, "a DDS type name like 'pkg::msg::dds_::T_'")
    rihs = _pattern("type_hash", type_hash, _TYPE_HASH, "'RIHS01_' and 64 lowercase hex digits")
    return f"{domain}/{name[1:]}/{dds}/{rihs}"


def rmw_qos_keyexpr(
    *,
    reliable: bool = True,
    transient_local: bool = False,
    keep_all: bool = False,
    depth: int = 10,
) -> str:
    """The QoS part of a liveliness key, as rmw_zenoh's ``qos_to_keyexpr`` writes it.

    ``<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:
    <liveliness>,<lease s>,<ns>`` where every field equal to rmw_zenoh's default (reliable,
    volatile, keep last, depth 42, infinite deadline, lifespan and lease, automatic liveliness)
    is left empty, and the rest are the ``rmw_qos_*`` enum values (reliable 1, best effort 2;
    transient local 1, volatile 2; keep last 1, keep all 2). Deadline, lifespan and liveliness
    are always rmw's defaults here. The ROS default profile gives ``::,10:,:,:,,``.

    Args:
        reliable: RELIABLE (True) or BEST_EFFORT.
        transient_local: TRANSIENT_LOCAL (True) or VOLATILE.
        keep_all: KEEP_ALL (True) or KEEP_LAST.
        depth: History depth, ``>= 1``.

    Raises:
        ValueError: ``depth`` is not a positive integer.
    """
    history_depth = integer("depth", depth, 1, 2**32 - 1)
    reliability = "" if reliable else "2"
    durability = "1" if transient_local else ""
    history = "2" if keep_all else ""
    depth_text = "" if history_depth == 42 else str(history_depth)
    return f"{reliability}:{durability}:{history},{depth_text}:,:,:,,"


def ros_node_liveliness_key(
    zid: str,
    node_id: int,
    node_name: str,
    namespace: str = "/",
    *,
    enclave: str = "/",
    domain_id: int = 0,
) -> str:
    """The liveliness token key rmw_zenoh declares for a node (entity kind ``NN``).

    ``@ros2_lv/<domain>/<zid>/<node_id>/<node_id>/NN/<enclave>/<namespace>/<node_name>`` with
    ``/`` mangled to ``%``.

    Args:
        zid: The session's Zenoh id as printed, ``str(session.zid())`` (lowercase hex).
        node_id: The node's id, unique within the session, ``>= 0``.
        node_name: ROS 2 node name (letters, digits, ``_``; not starting with a digit).
        namespace: ``/`` or a fully qualified namespace such as ``/anchorcov``.
        enclave: SROS enclave, ``/`` when unset.
        domain_id: The ROS domain, ``>= 0``.

    Raises:
        ValueError: An argument is malformed; the message names it.
    """
    return "/".join(
        _node_parts(zid, node_id, node_id, "NN", node_name, namespace, enclave, domain_id)
    )


def ros_publisher_liveliness_key(
    zid: str,
    node_id: int,
    publisher_id: int,
    node_name: str,
    topic: str,
    namespace: str = "/",
    *,
    enclave: str = "/",
    domain_id: int = 0,
    type_name: str = POSE_STAMPED_TYPE_NAME,
    type_hash: str = POSE_STAMPED_TYPE_HASH,
    qos: str | None = None,
) -> str:
    """The liveliness token key rmw_zenoh declares for a publisher (entity kind ``MP``).

    ``@ros2_lv/<domain>/<zid>/<node_id>/<publisher_id>/MP/<enclave>/<namespace>/<node_name>/
    <topic>/<type_name>/<type_hash>/<qos>`` with ``/`` mangled to ``%`` (``/a/b`` -> ``%a%b``).
    Declare the owning node's token (:func:`ros_node_liveliness_key`) too.

    Args:
        zid: The session's Zenoh id as printed, ``str(session.zid())`` (lowercase hex).
        node_id: Id of the owning node.
        publisher_id: The publisher's id, unique within the session (rmw_zenoh draws node and
            entity ids from one counter), ``>= 0``.
        node_name: The owning node's name.
        topic: Fully qualified topic name, e.g. ``/anchorcov/robot_3/pose``.
        namespace: The owning node's namespace, ``/`` or fully qualified.
        enclave: SROS enclave, ``/`` when unset.
        domain_id: The ROS domain, ``>= 0``.
        type_name: DDS type name; ``PoseStamped`` by default.
        type_hash: ``RIHS01_`` type hash; ``PoseStamped``'s by default.
        qos: The QoS field from :func:`rmw_qos_keyexpr`; the ROS default profile
            (reliable, volatile, keep last 10) when None.

    Raises:
        ValueError: An argument is malformed; the message names it.
    """
    parts = _node_parts(zid, node_id, publisher_id, "MP", node_name, namespace, enclave, domain_id)
    name = _full_name("topic", topic)
    dds = _pattern("type_name", type_name, _TYPE_NAME, "a DDS type name like 'pkg::msg::dds_::T_'")
    rihs = _pattern("type_hash", type_hash, _TYPE_HASH, "'RIHS01_' and 64 lowercase hex digits")
    qos_text = rmw_qos_keyexpr() if qos is None else qos
    if not isinstance(qos_text, str) or qos_text.count(":") != 5 or "/" in qos_text:
        raise ValueError(f"qos must be a string from rmw_qos_keyexpr(), got {qos_text!r}")
    return "/".join([*parts, _mangle(name), dds, rihs, qos_text])


def ros_subscription_liveliness_key(
    zid: str,
    node_id: int,
    subscription_id: int,
    node_name: str,
    topic: str,
    namespace: str = "/",
    *,
    enclave: str = "/",
    domain_id: int = 0,
    type_name: str = POSE_STAMPED_TYPE_NAME,
    type_hash: str = POSE_STAMPED_TYPE_HASH,
    qos: str | None = None,
) -> str:
    """The liveliness token key rmw_zenoh declares for a subscription (entity kind ``MS``):
    :func:`ros_publisher_liveliness_key`'s layout with ``MS`` for ``MP`` (``liveliness_utils.cpp``
    writes both from one ``Entity``), so ``ros2 topic info`` counts the subscription."""
    key = ros_publisher_liveliness_key(
        zid, node_id, subscription_id, node_name, topic, namespace, enclave=enclave,
        domain_id=domain_id, type_name=type_name, type_hash=type_hash, qos=qos,
    )  # fmt: skip
    parts = key.split("/")
    parts[5] = "MS"
    return "/".join(parts)


def _node_parts(
    zid: str,
    node_id: int,
    entity_id: int,
    kind: str,
    node_name: str,
    namespace: str,
    enclave: str,
    domain_id: int,
) -> list[str]:
    """The validated chunks of a liveliness key up to and including the node name."""
    session = _pattern("zid", zid, _ZID, "a Zenoh id in lowercase hex (1 to 32 digits)")
    node = integer("node_id", node_id, 0, 2**64 - 1)
    entity = integer("publisher_id" if kind == "MP" else "node_id", entity_id, 0, 2**64 - 1)
    name = _pattern("node_name", node_name, _NODE_NAME, "letters, digits and '_', no leading digit")
    ns = _namespace("namespace", namespace)
    sros = _namespace("enclave", enclave)
    domain = integer("domain_id", domain_id, 0, 2**32 - 1)
    return [
        "@ros2_lv",
        str(domain),
        session,
        str(node),
        str(entity),
        kind,
        _mangle(sros),
        _mangle(ns),
        name,
    ]


# ---------------------------------------------------------------------------------- attachment


def _zenoh_bytes(payload: bytes) -> bytes:
    """zenoh-ext's encoding of a byte string: LEB128 length, then the bytes."""
    length = len(payload)
    prefix = bytearray()
    while True:
        byte = length & 0x7F
        length >>= 7
        if length:
            prefix.append(byte | 0x80)
        else:
            prefix.append(byte)
            return bytes(prefix) + payload


def rmw_attachment(
    sequence_number: int,
    source_timestamp_ns: int,
    gid: bytes,
    *,
    labelled: bool = False,
) -> bytes:
    """The attachment rmw_zenoh sends with (and requires on) every published sample.

    The default is the layout of rmw_zenoh_cpp >= 0.2.4 (Jazzy), every Kilted release and
    Rolling >= 0.6.0: ``int64 LE sequence_number | int64 LE source_timestamp | 0x10 | gid``
    (33 bytes). ``labelled=True`` gives the layout of Jazzy <= 0.2.3, each field preceded by its
    name as a zenoh-ext string (77 bytes). See the module docstring for the sources.

    Args:
        sequence_number: Per-publisher counter; rmw_zenoh starts at 1 and adds 1 per sample.
        source_timestamp_ns: Publish time in ns since the Unix epoch (``time.time_ns()``).
        gid: The publisher's 16-byte gid, the same for all its samples.
        labelled: Write the pre-0.2.4 labelled layout.

    Raises:
        ValueError: A number is not a non-negative int64, or ``gid`` is not 16 bytes.
    """
    seq = _INT64.pack(integer("sequence_number", sequence_number, 0, _INT64_MAX))
    stamp = _INT64.pack(integer("source_timestamp_ns", source_timestamp_ns, 0, _INT64_MAX))
    source = _zenoh_bytes(_gid(gid))
    if not labelled:
        return seq + stamp + source
    seq_label, stamp_label, gid_label = (_zenoh_bytes(s) for s in _ATTACHMENT_LABELS)
    return seq_label + seq + stamp_label + stamp + gid_label + source


def decode_rmw_attachment(data: bytes) -> tuple[int, int, bytes]:
    """Parse an rmw_zenoh attachment in either layout of :func:`rmw_attachment`.

    Returns:
        ``(sequence_number, source_timestamp_ns, gid)``.

    Raises:
        ValueError: ``data`` is neither a 33-byte plain nor a 77-byte labelled attachment.
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise ValueError(f"data must be bytes, got {type(data).__name__}")
    raw = bytes(data)
    if len(raw) == _LABELLED_ATTACHMENT_SIZE:
        fields = []
        position = 0
        for label in _ATTACHMENT_LABELS:
            expected = _zenoh_bytes(label)
            if raw[position : position + len(expected)] != expected:
                raise ValueError(f"labelled attachment lacks the label {label.decode()!r}")
            position += len(expected)
            width = 8 if label != b"source_gid" else 1 + RMW_GID_SIZE
            fields.append(raw[position : position + width])
            position += width
        raw = b"".join(fields)
    elif len(raw) != _PLAIN_ATTACHMENT_SIZE:
        raise ValueError(
            f"attachment must be {_PLAIN_ATTACHMENT_SIZE} bytes (or {_LABELLED_ATTACHMENT_SIZE} "
            f"labelled), got {len(raw)}"
        )
    if raw[16] != RMW_GID_SIZE:
        raise ValueError(f"attachment gid length must be {RMW_GID_SIZE}, got {raw[16]}")
    (sequence_number,) = _INT64.unpack_from(raw, 0)
    (source_timestamp,) = _INT64.unpack_from(raw, 8)
    return sequence_number, source_timestamp, raw[17:]

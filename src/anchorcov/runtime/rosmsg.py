"""Standard ROS 2 messages as bytes, with the rosbags library: build, CDR-encode, decode.

rosbags (a maintained, pure-Python ROS 1/2 message library) carries the standard message
definitions of each ROS 2 distribution, its CDR serializer and the REP-2016 ``RIHS01_`` type
hashes that rmw_zenoh puts in every key (``ros.ros_topic_key``). This module uses its Jazzy
store, so no message layout and no type hash is written by hand here; it adds what rosbags
leaves to the caller: a message with every field at its zero value (:func:`message`, nested
messages filled in), stamps from wall-clock nanoseconds, planar poses as quaternions, and the
DDS type name rmw_zenoh derives from a ROS type (``type_support_common.cpp``:
``pkg::msg::dds_::Type_``). Why rosbags rather than ``pycdr2`` or ``zenoh-ros2-sdk``: the tests
already decode with it against the standard definitions, it ships every distribution's
definitions (pycdr2 would need each type written out as a Python class) and its hashes, and
it needs no ROS 2 installation or native build.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

__all__ = [
    "RosType",
    "decode",
    "encode",
    "message",
    "planar_quaternion",
    "ros_type",
    "stamp",
    "typestore",
    "yaw_of",
]

_NS_PER_S = 1_000_000_000


@functools.cache
def typestore() -> Any:
    """rosbags' type store of ROS 2 Jazzy (the distribution whose definitions are used)."""
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:  # pragma: no cover - rosbags is a dependency
        raise RuntimeError(
            "the ROS 2 topics need the rosbags package (pip install 'rosbags>=0.10')"
        ) from None
    return get_typestore(Stores.ROS2_JAZZY)


class RosType:
    """One ROS 2 message type: its name (``nav_msgs/msg/Odometry``), the DDS type name and the
    ``RIHS01_`` hash that rmw_zenoh's key expressions and liveliness tokens carry."""

    def __init__(self, name: str) -> None:
        ts = typestore()
        if name not in ts.fielddefs:
            raise ValueError(f"ROS type: {name!r} is not a standard ROS 2 Jazzy message")
        package, kind, short = name.split("/")
        self.name = name
        self.dds_name = f"{package}::{kind}::dds_::{short}_"
        self.hash = ts.hash_rihs01(name)

    def __repr__(self) -> str:
        return f"RosType({self.name!r})"


@functools.cache
def ros_type(name: str) -> RosType:
    """The :class:`RosType` of a ROS 2 message name (cached)."""
    return RosType(name)


_ZERO = {
    "bool": False,
    "string": "",
    "float32": 0.0,
    "float64": 0.0,
}
_DTYPES = {
    "float32": np.float32,
    "float64": np.float64,
    "uint8": np.uint8,
    "int8": np.int8,
    "byte": np.uint8,
    "char": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
}


def _zero(spec: Any) -> Any:
    """The zero value of one field of rosbags' ``fielddefs`` (nodetype, details)."""
    node, details = spec
    kind = int(node)
    if kind == 1:  # BASE
        base = details[0]
        return _ZERO.get(base, 0)
    if kind == 2:  # NAME: a nested message
        return message(details)
    (inner_node, inner), length = details
    if kind == 3:  # ARRAY of fixed length
        if int(inner_node) == 1 and inner[0] in _DTYPES:
            return np.zeros(length, dtype=_DTYPES[inner[0]])
        return [_zero((inner_node, inner)) for _ in range(length)]
    # SEQUENCE: empty (a byte sequence is a NumPy array in rosbags)
    if int(inner_node) == 1 and inner[0] in _DTYPES:
        return np.zeros(0, dtype=_DTYPES[inner[0]])
    return []


def message(type_name: str, /, **fields: Any) -> Any:
    """A rosbags message object of type ``type_name`` with ``fields`` set and every other field
    at its zero value (nested messages included)."""
    ts = typestore()
    _, defs = ts.fielddefs[type_name]
    values = {f: fields[f] if f in fields else _zero(spec) for f, spec in defs}
    unknown = set(fields) - set(values)
    if unknown:
        raise ValueError(f"{type_name}: no field {sorted(unknown)[0]!r}")
    return ts.types[type_name](**values)


def encode(msg: Any, name: str) -> bytes:
    """``msg`` as rmw_zenoh sends it: CDR, little endian, with its 4-byte encapsulation."""
    return bytes(typestore().serialize_cdr(msg, name, little_endian=True))


def decode(data: bytes, name: str) -> Any:
    """A message of type ``name`` from its CDR bytes (``ValueError`` if they are not one)."""
    try:
        return typestore().deserialize_cdr(data, name)
    except Exception as exc:  # rosbags raises several kinds on truncated or foreign bytes
        raise ValueError(f"{name}: cannot decode {len(data)} bytes: {exc}") from None


def stamp(time_ns: int) -> Any:
    """A ``builtin_interfaces/msg/Time`` of wall-clock nanoseconds since the Unix epoch."""
    sec, nanosec = divmod(int(time_ns), _NS_PER_S)
    return message("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)


def stamp_ns(time_msg: Any) -> int:
    """Nanoseconds of a ``builtin_interfaces/msg/Time``."""
    return int(time_msg.sec) * _NS_PER_S + int(time_msg.nanosec)


def header(time_ns: int, frame_id: str) -> Any:
    """A ``std_msgs/msg/Header``."""
    return message("std_msgs/msg/Header", stamp=stamp(time_ns), frame_id=frame_id)


def planar_quaternion(yaw: float) -> Any:
    """The ``geometry_msgs/msg/Quaternion`` of a rotation by ``yaw`` about +z."""
    half = 0.5 * math.remainder(yaw, 2.0 * math.pi)
    return message("geometry_msgs/msg/Quaternion", z=math.sin(half), w=math.cos(half))


def yaw_of(q: Any) -> float:
    """The rotation about +z of a quaternion (ZYX yaw; exact for a planar one), in [−π, π]."""
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def point(x: float, y: float, z: float = 0.0) -> Any:
    return message("geometry_msgs/msg/Point", x=float(x), y=float(y), z=float(z))


def pose(x: float, y: float, yaw: float) -> Any:
    """A planar ``geometry_msgs/msg/Pose``."""
    return message(
        "geometry_msgs/msg/Pose", position=point(x, y), orientation=planar_quaternion(yaw)
    )

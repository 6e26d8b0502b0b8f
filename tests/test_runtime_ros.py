"""The ROS 2 (rmw_zenoh) view of a pose: CDR bytes, type hash, keys and attachment.

Independent oracles, no network and no Zenoh session: rosbags (a ROS 2 message library) for the
CDR bytes and the type hash, zenoh-ext's own serializer (``zenoh.ext.z_serialize``) for the
attachment, and the examples of rmw_zenoh's ``docs/design.md`` for the key expressions.
"""

from __future__ import annotations

import math
import struct

# The independent oracles (test dependencies, so never skipped): rosbags for CDR and type
# hashes, zenoh-ext's serializer for the attachment.
import numpy as np
import pytest
import rosbags.typesys as rosbags_typesys
import zenoh
import zenoh.ext as zenoh_ext

from anchorcov.runtime.ros import (
    POSE_STAMPED_TYPE,
    POSE_STAMPED_TYPE_HASH,
    POSE_STAMPED_TYPE_NAME,
    decode_pose_stamped,
    decode_rmw_attachment,
    pose_stamped_cdr,
    rmw_attachment,
    rmw_qos_keyexpr,
    ros_node_liveliness_key,
    ros_publisher_liveliness_key,
    ros_topic_key,
)

# From rmw_zenoh docs/design.md (ros2/rmw_zenoh): the String type hash and the example keys.
STRING_TYPE_NAME = "std_msgs::msg::dds_::String_"
STRING_TYPE_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
ANCHORCOV_POSE_KEY = (
    "0/anchorcov/robot_3/pose/geometry_msgs::msg::dds_::PoseStamped_/"
    "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"
)

POSES = [
    # x, y, theta, stamp_ns, frame_id
    (0.0, 0.0, 0.0, 0, ""),
    (1.5, -2.25, 0.3, 1_700_000_000_123_456_789, "map"),
    (-3.0, 4.0, -1.2, 42, "anchor"),
    (0.25, 0.5, math.pi, 999_999_999, "a"),
    (0.25, 0.5, -math.pi, 1_000_000_000, "ab"),
    (-0.0, -1e-300, -2.5, 2**31 * 10**9 - 1, "abcd"),
    (1e12, -7.5e15, 3.0, 5, "abcde"),
    (-1e300, 1.7976931348623157e308, 1e-12, 7, "abcdefg"),
    (2.0, 3.0, 7.0, 11, "robot_3/anchor_frame"),
    (2.0, 3.0, -100.0, 13, "x" * 255),
]
POSE_IDS = [f"pose{i}" for i in range(len(POSES))]


@pytest.fixture(scope="module")
def typestore() -> object:
    """The rosbags type store of the newest ROS 2 distribution it knows of, Jazzy preferred."""
    stores = rosbags_typesys.Stores
    store = getattr(stores, "ROS2_JAZZY", None) or stores.LATEST
    return rosbags_typesys.get_typestore(store)


def _rosbags_pose(
    ts: object, x: float, y: float, theta: float, stamp_ns: int, frame: str
) -> object:
    """The same pose built as a rosbags message object."""
    types = ts.types  # type: ignore[attr-defined]
    sec, nanosec = divmod(stamp_ns, 10**9)
    return types[POSE_STAMPED_TYPE](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
            frame_id=frame,
        ),
        pose=types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=types["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2)
            ),
        ),
    )


# ------------------------------------------------------------------------------------------ CDR


@pytest.mark.parametrize(("x", "y", "theta", "stamp_ns", "frame"), POSES, ids=POSE_IDS)
def test_rosbags_reads_every_field(
    typestore: object, x: float, y: float, theta: float, stamp_ns: int, frame: str
) -> None:
    data = pose_stamped_cdr(x, y, theta, stamp_ns, frame)
    msg = typestore.deserialize_cdr(data, POSE_STAMPED_TYPE)  # type: ignore[attr-defined]
    assert msg.header.stamp.sec == stamp_ns // 10**9
    assert msg.header.stamp.nanosec == stamp_ns % 10**9
    assert msg.header.frame_id == frame
    p, q = msg.pose.position, msg.pose.orientation
    assert (p.x, p.y, p.z) == (x, y, 0.0)
    assert (q.x, q.y) == (0.0, 0.0)
    assert q.z == math.sin(theta / 2)
    assert q.w == math.cos(theta / 2)
    assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0, rel_tol=1e-15)


@pytest.mark.parametrize(("x", "y", "theta", "stamp_ns", "frame"), POSES, ids=POSE_IDS)
def test_bytes_equal_rosbags_serialization(
    typestore: object, x: float, y: float, theta: float, stamp_ns: int, frame: str
) -> None:
    msg = _rosbags_pose(typestore, x, y, theta, stamp_ns, frame)
    theirs = bytes(
        typestore.serialize_cdr(msg, POSE_STAMPED_TYPE, little_endian=True)  # type: ignore[attr-defined]
    )
    assert pose_stamped_cdr(x, y, theta, stamp_ns, frame) == theirs


def test_documented_layout() -> None:
    data = pose_stamped_cdr(1.0, 2.0, 0.0, 3 * 10**9 + 4, "map")
    assert data[:4] == b"\x00\x01\x00\x00"
    assert struct.unpack_from("<iII", data, 4) == (3, 4, 4)
    assert data[16:20] == b"map\x00"
    assert struct.unpack_from("<7d", data, 20) == (1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    assert len(data) == 76
    # Padding grows the message by 8 bytes once frame_id passes 3, 11, ... characters.
    lengths = [len(pose_stamped_cdr(0.0, 0.0, 0.0, 0, "f" * n)) for n in range(13)]
    assert lengths == [76] * 4 + [84] * 8 + [92]


# ----------------------------------------------------------------------------------- type hash


def test_type_hash_equals_rosbags() -> None:
    stores = rosbags_typesys.Stores
    names = [n for n in ("ROS2_IRON", "ROS2_JAZZY", "ROS2_KILTED", "LATEST") if hasattr(stores, n)]
    assert "ROS2_JAZZY" in names
    for name in names:
        ts = rosbags_typesys.get_typestore(getattr(stores, name))
        assert ts.hash_rihs01(POSE_STAMPED_TYPE) == POSE_STAMPED_TYPE_HASH, name


def test_rosbags_hash_is_the_one_rmw_zenoh_documents(typestore: object) -> None:
    # The oracle checked against a hash printed in rmw_zenoh's design document.
    assert typestore.hash_rihs01("std_msgs/msg/String") == STRING_TYPE_HASH  # type: ignore[attr-defined]


# ------------------------------------------------------------------------------------ decoding


@pytest.mark.parametrize(("x", "y", "theta", "stamp_ns", "frame"), POSES, ids=POSE_IDS)
def test_decode_round_trips(x: float, y: float, theta: float, stamp_ns: int, frame: str) -> None:
    dx, dy, dtheta, dstamp, dframe = decode_pose_stamped(
        pose_stamped_cdr(x, y, theta, stamp_ns, frame)
    )
    assert (dx, dy, dstamp, dframe) == (x, y, stamp_ns, frame)
    assert -math.pi <= dtheta <= math.pi
    wrapped = math.remainder(dtheta - theta, 2 * math.pi)
    assert abs(wrapped) <= 1e-12 * max(1.0, abs(theta))


def test_decode_keeps_the_sign_of_pi() -> None:
    assert decode_pose_stamped(pose_stamped_cdr(0.0, 0.0, math.pi, 0, ""))[2] == math.pi
    assert decode_pose_stamped(pose_stamped_cdr(0.0, 0.0, -math.pi, 0, ""))[2] == -math.pi


def test_decode_accepts_rosbags_bytes(typestore: object) -> None:
    msg = _rosbags_pose(typestore, 0.5, -0.5, 1.0, 12 * 10**9 + 34, "odom")
    data = typestore.serialize_cdr(msg, POSE_STAMPED_TYPE, little_endian=True)  # type: ignore[attr-defined]
    x, y, theta, stamp, frame = decode_pose_stamped(data)
    assert (x, y, stamp, frame) == (0.5, -0.5, 12 * 10**9 + 34, "odom")
    assert math.isclose(theta, 1.0, abs_tol=1e-15)


@pytest.mark.parametrize("frame", ["", "map", "x" * 255])
def test_decode_rejects_every_truncation(frame: str) -> None:
    data = pose_stamped_cdr(1.0, 2.0, 0.5, 10, frame)
    for cut in range(len(data)):
        with pytest.raises(ValueError):
            decode_pose_stamped(data[:cut])


@pytest.mark.parametrize(
    "header", [b"\x00\x00\x00\x00", b"\x01\x01\x00\x00", b"\x00\x01\x00\x01", b"\x00\x03\x00\x00"]
)
def test_decode_rejects_bad_encapsulation(header: bytes) -> None:
    data = pose_stamped_cdr(1.0, 2.0, 0.5, 10, "map")
    with pytest.raises(ValueError, match="header"):
        decode_pose_stamped(header + data[4:])


def _patched(data: bytes, offset: int, fmt: str, *values: object) -> bytes:
    out = bytearray(data)
    struct.pack_into(fmt, out, offset, *values)
    return bytes(out)


GOOD = pose_stamped_cdr(1.0, 2.0, 0.5, 10, "map")  # frame_id at 16..20, the 7 doubles from 20
MALFORMED = {
    "trailing": (GOOD + b"\x00", "trailing"),
    "no NUL": (GOOD[:19] + b"p" + GOOD[20:], "end with a NUL"),
    "inner NUL": (GOOD[:17] + b"\x00" + GOOD[18:], "not contain a NUL"),
    "zero length": (_patched(GOOD, 12, "<I", 0), "at least 1"),
    "length too long": (_patched(GOOD, 12, "<I", 1000), "truncated"),
    "nanosec": (_patched(GOOD, 8, "<I", 10**9), "nanosec"),
    "negative sec": (_patched(GOOD, 4, "<i", -1), "sec must be >= 0"),
    "z": (_patched(GOOD, 36, "<d", 0.5), "planar"),
    "qx": (_patched(GOOD, 44, "<d", 0.1), "planar"),
    "not unit": (_patched(GOOD, 68, "<d", 2.0), "unit quaternion"),
    "nan": (_patched(GOOD, 20, "<d", math.nan), "finite"),
    "utf-8": (GOOD[:16] + b"\xff\xfe\xfd\x00" + GOOD[20:], "UTF-8"),
    "not bytes": ("not bytes", "must be bytes"),
}


@pytest.mark.parametrize(("data", "reason"), MALFORMED.values(), ids=MALFORMED.keys())
def test_decode_rejects_malformed_bodies(data: bytes, reason: str) -> None:
    assert decode_pose_stamped(GOOD)[3:] == (10, "map")
    with pytest.raises(ValueError, match=reason):
        decode_pose_stamped(data)


# ------------------------------------------------------------------------------ input checking


@pytest.mark.parametrize("argument", ["x", "y", "theta"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, 10**400, "1.0", None, True])
def test_encoder_rejects_non_finite(argument: str, value: object) -> None:
    kwargs: dict[str, object] = {"x": 1.0, "y": 2.0, "theta": 0.1, "stamp_ns": 0, "frame_id": ""}
    kwargs[argument] = value
    with pytest.raises(ValueError, match=rf"^{argument} must be (a real number|finite)") as err:
        pose_stamped_cdr(**kwargs)  # type: ignore[arg-type]
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("value", [-1, 2**31 * 10**9, 1.5, 10.0, True, "5", None])
def test_encoder_rejects_bad_stamps(value: object) -> None:
    with pytest.raises(ValueError, match=r"^stamp_ns must be (an integer|in \[0, )") as err:
        pose_stamped_cdr(0.0, 0.0, 0.0, value, "")  # type: ignore[arg-type]
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("value", ["é", "a\x00b", "x" * 256, b"map", None])
def test_encoder_rejects_bad_frame_ids(value: object) -> None:
    with pytest.raises(ValueError, match=r"^frame_id must be ") as err:
        pose_stamped_cdr(0.0, 0.0, 0.0, 0, value)  # type: ignore[arg-type]
    assert "\n" not in str(err.value)


def test_encoder_accepts_numpy_scalars() -> None:
    assert pose_stamped_cdr(
        np.float64(1.5), np.float32(2.0), np.float64(0.5), np.int64(7), "m"
    ) == (pose_stamped_cdr(1.5, 2.0, 0.5, 7, "m"))


# ---------------------------------------------------------------------------------------- keys


def test_topic_key_for_the_anchorcov_pose() -> None:
    assert POSE_STAMPED_TYPE_NAME == "geometry_msgs::msg::dds_::PoseStamped_"
    assert ros_topic_key("/anchorcov/robot_3/pose") == ANCHORCOV_POSE_KEY
    assert ros_topic_key("/anchorcov/robot_3/pose", domain_id=7) == "7" + ANCHORCOV_POSE_KEY[1:]


def test_topic_keys_of_the_design_document() -> None:
    kw = {"type_name": STRING_TYPE_NAME, "type_hash": STRING_TYPE_HASH}
    assert ros_topic_key("/chatter", **kw) == f"0/chatter/{STRING_TYPE_NAME}/{STRING_TYPE_HASH}"
    assert ros_topic_key("/robot1/chatter", **kw) == (
        f"0/robot1/chatter/{STRING_TYPE_NAME}/{STRING_TYPE_HASH}"
    )


@pytest.mark.parametrize(
    "topic", ["anchorcov/pose", "/", "/a//b", "/a/", "/3robot/pose", "/a b", "/a/*", "", None]
)
def test_topic_key_rejects_bad_names(topic: object) -> None:
    with pytest.raises(ValueError, match=r"^topic must be a fully qualified ROS 2 name"):
        ros_topic_key(topic)  # type: ignore[arg-type]


@pytest.mark.parametrize("domain", [-1, 1.0, "0", True])
def test_topic_key_rejects_bad_domains(domain: object) -> None:
    with pytest.raises(ValueError, match=r"^domain_id must be (an integer|in \[0, )"):
        ros_topic_key("/a", domain)  # type: ignore[arg-type]


def test_qos_keyexpr() -> None:
    assert rmw_qos_keyexpr() == "::,10:,:,:,,"
    assert rmw_qos_keyexpr(depth=7) == "::,7:,:,:,,"
    assert rmw_qos_keyexpr(depth=42) == "::,:,:,:,,"
    assert rmw_qos_keyexpr(reliable=False, transient_local=True, depth=1) == "2:1:,1:,:,:,,"
    assert rmw_qos_keyexpr(keep_all=True, depth=5) == "::2,5:,:,:,,"
    with pytest.raises(ValueError, match=r"^depth must be"):
        rmw_qos_keyexpr(depth=0)


def test_liveliness_keys_of_the_design_document() -> None:
    assert ros_node_liveliness_key(
        "aac3178e146ba6f1fc6e6a4085e77f21", 0, "listener", domain_id=2
    ) == ("@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener")
    key = ros_publisher_liveliness_key(
        "8b20917502ee955ac4476e0266340d5c",
        0,
        10,
        "talker",
        "/chatter",
        domain_id=2,
        type_name=STRING_TYPE_NAME,
        type_hash=STRING_TYPE_HASH,
        qos=rmw_qos_keyexpr(depth=7),
    )
    assert key == (
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
        f"{STRING_TYPE_NAME}/{STRING_TYPE_HASH}/::,7:,:,:,,"
    )


def test_liveliness_keys_for_a_robot() -> None:
    zid = "1f2e3d"
    assert ros_node_liveliness_key(zid, 3, "robot_3", "/anchorcov") == (
        "@ros2_lv/0/1f2e3d/3/3/NN/%/%anchorcov/robot_3"
    )
    assert ros_publisher_liveliness_key(
        zid, 3, 4, "robot_3", "/anchorcov/robot_3/pose", "/anchorcov"
    ) == (
        "@ros2_lv/0/1f2e3d/3/4/MP/%/%anchorcov/robot_3/%anchorcov%robot_3%pose/"
        f"{POSE_STAMPED_TYPE_NAME}/{POSE_STAMPED_TYPE_HASH}/::,10:,:,:,,"
    )


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"zid": "ABC"}, "zid"),
        ({"zid": "0" * 33}, "zid"),
        ({"node_id": -1}, "node_id"),
        ({"publisher_id": 1.0}, "publisher_id"),
        ({"node_name": "robot/3"}, "node_name"),
        ({"node_name": "3robot"}, "node_name"),
        ({"namespace": "anchorcov"}, "namespace"),
        ({"enclave": ""}, "enclave"),
        ({"topic": "pose"}, "topic"),
        ({"type_hash": "RIHS01_abc"}, "type_hash"),
        ({"type_name": "PoseStamped"}, "type_name"),
        ({"qos": "reliable"}, "qos"),
    ],
)
def test_liveliness_key_rejects_bad_parts(kwargs: dict[str, object], argument: str) -> None:
    base: dict[str, object] = {
        "zid": "1f2e3d",
        "node_id": 3,
        "publisher_id": 4,
        "node_name": "robot_3",
        "topic": "/anchorcov/robot_3/pose",
        "namespace": "/anchorcov",
    }
    with pytest.raises(ValueError, match=rf"^{argument} must be"):
        ros_publisher_liveliness_key(**{**base, **kwargs})  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------- attachment

GID = bytes(range(0xA0, 0xB0))


def test_attachment_bytes() -> None:
    data = rmw_attachment(1, 1_700_000_000_000_000_000, GID)
    assert data == (
        struct.pack("<q", 1) + struct.pack("<q", 1_700_000_000_000_000_000) + b"\x10" + GID
    )
    assert len(data) == 33
    labelled = rmw_attachment(1, 2, GID, labelled=True)
    assert labelled == (
        b"\x0fsequence_number" + struct.pack("<q", 1)
        + b"\x10source_timestamp" + struct.pack("<q", 2)
        + b"\x0asource_gid" + b"\x10" + GID
    )  # fmt: skip
    assert len(labelled) == 77


@pytest.mark.parametrize(("seq", "stamp"), [(1, 0), (2, 1_757_000_000_123_456_789), (2**63 - 1, 5)])
def test_attachment_equals_zenoh_ext_serializer(seq: int, stamp: int) -> None:
    ext = zenoh_ext
    plain = ext.z_serialize((ext.Int64(seq), ext.Int64(stamp), GID)).to_bytes()
    assert rmw_attachment(seq, stamp, GID) == plain
    labelled = ext.z_serialize(
        ("sequence_number", ext.Int64(seq), "source_timestamp", ext.Int64(stamp), "source_gid", GID)
    ).to_bytes()
    assert rmw_attachment(seq, stamp, GID, labelled=True) == labelled
    # And the C++ reader's view: an int64, an int64, then a 16-element uint8 sequence.
    zbytes = zenoh.ZBytes(plain)
    assert ext.z_deserialize(tuple[ext.Int64, ext.Int64, list[ext.UInt8]], zbytes) == (
        seq,
        stamp,
        list(GID),
    )


def test_attachment_round_trips_and_rejects() -> None:
    for labelled in (False, True):
        data = rmw_attachment(7, 8, bytearray(GID), labelled=labelled)
        assert decode_rmw_attachment(data) == (7, 8, GID)
    with pytest.raises(ValueError, match=r"^gid must be exactly 16 bytes"):
        rmw_attachment(1, 2, GID[:-1])
    with pytest.raises(ValueError, match=r"^gid must be 16 bytes"):
        rmw_attachment(1, 2, "x" * 16)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^sequence_number must be in \[0, "):
        rmw_attachment(-1, 2, GID)
    with pytest.raises(ValueError, match=r"^source_timestamp_ns must be in \[0, "):
        rmw_attachment(1, 2**63, GID)
    with pytest.raises(ValueError):
        decode_rmw_attachment(rmw_attachment(1, 2, GID)[:-1])
    with pytest.raises(ValueError):
        decode_rmw_attachment(
            rmw_attachment(1, 2, GID, labelled=True).replace(b"source_gid", b"source_gxd")
        )
    with pytest.raises(ValueError):
        decode_rmw_attachment(rmw_attachment(1, 2, GID)[:16] + b"\x0f" + GID)

"""One run as an MCAP file that Foxglove opens as it is (docs/export.md).

Every state ``t = 0 … T`` of a :class:`~anchorcov.export.states.RunStates` becomes one message
on each topic of :data:`TOPICS`, logged (and stamped) at the run's simulated time ``t · dt``
counted from the epoch of the file's clock, 0 ns, so that the same task always gives the same
bytes. The well-known schemas are Foxglove's protobuf messages (``foxglove_schemas_protobuf``,
generated and published by Foxglove), stored in the file as
``FileDescriptorSet`` schemas (``mcap_protobuf``); the metrics are JSON messages with a JSON
Schema of their own, which Foxglove plots field by field. Chunks are zstd-compressed.

The packages are the ``mcap`` extra (``pip install 'anchorcov[mcap]'``), imported by
:func:`mcap_bytes` alone: without them it raises :class:`~anchorcov.export.states.ExportError`
with that command.
"""

from __future__ import annotations

import importlib
import io
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import __version__
from ..experiments.results import atomic_write_bytes
from ..geometry.polygon import FloatArray
from .states import ExportError, RunStates

__all__ = [
    "INSTALL_HINT",
    "METRICS_SCHEMA",
    "TOPICS",
    "WORLD_FRAME",
    "load_packages",
    "mcap_bytes",
    "robot_frame",
    "write_mcap",
]

INSTALL_HINT = "pip install 'anchorcov[mcap]'"
WORLD_FRAME = "world"
ANCHOR_FRAME = "anchor"

#: Topic → schema name, in the order each state's messages are written.
TOPICS: dict[str, str] = {
    "/tf": "foxglove.FrameTransforms",
    "/robots": "foxglove.PosesInFrame",
    "/anchor": "foxglove.PoseInFrame",
    "/workspace": "foxglove.SceneUpdate",
    "/cells": "foxglove.SceneUpdate",
    "/squares": "foxglove.SceneUpdate",
    "/metrics": "anchorcov.Metrics",
}

# The per-state metrics (docs/results.md): JSON type and what Foxglove shows as the field's
# description. Foxglove's JSON Schema reader takes "number" and "integer", not "null": a value
# that is not finite (min_distance of a team of one is inf) is left out of its message.
_METRICS: dict[str, tuple[str, str]] = {
    "step": ("integer", "the state's index t"),
    "time": ("number", "t·dt (s)"),
    "cost": ("number", "H(t), the coverage cost of the true positions, eq. (2)"),
    "optimal": ("number", "H*(t), the best global-CVT cost"),
    "regret": ("number", "r(t) = H(t) − H*(t), eq. (17)"),
    "cumulative_regret": ("number", "R(t) = Σ_{s=1}^{t} r(s)"),
    "max_centroid_distance": ("number", "max_i ‖C_i − p_i‖ (m)"),
    "rounds": ("integer", "message rounds of the step that led to state t"),
    "radius_spread": ("number", "max_i r_i − min_i r_i (m)"),
    "mean_radius": ("number", "the robots' mean radius r_i (m)"),
    "anchor_x": ("number", "the true anchor, x (m)"),
    "anchor_y": ("number", "the true anchor, y (m)"),
    "min_distance": ("number", "min_{i<j} ‖p_i − p_j‖ (m); absent for one robot"),
    "contacts": ("integer", "pairs of robots closer than two body radii"),
}

#: The JSON Schema of ``/metrics`` (every field optional: older tables lack some columns).
METRICS_SCHEMA: dict[str, Any] = {
    "title": TOPICS["/metrics"],
    "description": "anchorcov per-state metrics, measured from truth (docs/results.md)",
    "type": "object",
    "properties": {
        name: {"type": kind, "description": text} for name, (kind, text) in _METRICS.items()
    },
}

# Colours (RGB in [0, 1]): robot i draws in _ROBOT_COLOURS[i % 10] (matplotlib's tab10); the
# workspace in black, the anchor in red.
_ROBOT_COLOURS = tuple(
    tuple(int(h[k : k + 2], 16) / 255.0 for k in (0, 2, 4))
    for h in (
        "1f77b4", "ff7f0e", "2ca02c", "d62728", "9467bd",
        "8c564b", "e377c2", "7f7f7f", "bcbd22", "17becf",
    )
)  # fmt: skip
# Line widths in screen pixels (scale-invariant: the same at any zoom and workspace size).
_WORKSPACE_PX, _CELL_PX, _SQUARE_PX = 3.0, 2.0, 1.0


def robot_frame(i: int) -> str:
    """The frame id of robot ``i``'s body frame: ``robot_<i>``."""
    return f"robot_{i}"


@dataclass(frozen=True)
class _Foxglove:
    """The ``mcap`` extra's parts this module uses, imported on first use."""

    writer: type
    zstd: Any
    register_schema: Callable[..., int]
    timestamp: type  # google.protobuf.Timestamp, the schemas' `timestamp` fields
    messages: Mapping[str, Any]  # schema name without "foxglove." → protobuf class


def load_packages() -> _Foxglove:
    """The ``mcap`` extra's packages; :class:`~anchorcov.export.states.ExportError` (one line,
    with the install command) when one is missing or too old. A command calls it first, to
    refuse before reading anything."""
    names = (
        "Color", "FrameTransform", "FrameTransforms", "LinePrimitive", "Pose", "PoseInFrame",
        "PosesInFrame", "Quaternion", "SceneEntity", "SceneUpdate", "SpherePrimitive", "Vector3",
    )  # fmt: skip
    try:
        # mcap imports zstandard only if it can (the chunks' compression needs it here).
        import zstandard  # noqa: F401
        from google.protobuf.timestamp_pb2 import Timestamp
        from mcap.writer import CompressionType, Writer
        from mcap_protobuf.schema import register_schema

        messages = {
            n: getattr(importlib.import_module(f"foxglove_schemas_protobuf.{n}_pb2"), n)
            for n in names
        }
    except ImportError as exc:
        missing = f" ({exc.name} is not installed)" if exc.name else ""
        raise ExportError(
            f"export: writing MCAP needs the mcap extra{missing}; {INSTALL_HINT}"
        ) from None
    except Exception as exc:
        # protobuf's runtime refuses generated code newer than itself (VersionError).
        if type(exc).__name__ != "VersionError":
            raise
        from google.protobuf import __version__ as protobuf

        raise ExportError(
            f"export: protobuf {protobuf} is older than Foxglove's schemas were generated for; "
            f"{INSTALL_HINT}"
        ) from None
    return _Foxglove(Writer, CompressionType.ZSTD, register_schema, Timestamp, messages)


def _nanoseconds(seconds: float) -> int:
    return int(round(seconds * 1e9))


class _Builder:
    """The messages of one state, from the protobuf classes of :class:`_Foxglove`."""

    def __init__(self, fox: _Foxglove) -> None:
        self.m = fox.messages
        self.timestamp = fox.timestamp
        self.identity = self.pose(0.0, 0.0, 0.0)
        colour = self.m["Color"]
        self.robot_colours = [colour(r=r, g=g, b=b, a=1.0) for r, g, b in _ROBOT_COLOURS]
        self.black = colour(r=0.0, g=0.0, b=0.0, a=1.0)
        self.red = colour(r=1.0, g=0.0, b=0.0, a=1.0)

    def stamp(self, ns: int) -> Any:
        seconds, nanos = divmod(ns, 1_000_000_000)
        return self.timestamp(seconds=seconds, nanos=nanos)

    def pose(self, x: float, y: float, yaw: float) -> Any:
        """The pose ``(x, y, 0)`` turned by ``yaw`` about z: the quaternion
        ``(0, 0, sin(yaw/2), cos(yaw/2))``."""
        m = self.m
        return m["Pose"](
            position=m["Vector3"](x=x, y=y, z=0.0),
            orientation=m["Quaternion"](z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw)),
        )

    def loop(self, corners: FloatArray | None, colour: Any, px: float) -> list[Any]:
        """A closed polyline through ``corners`` (k, 2) in the world plane z = 0, as a list of
        one line; none for no corners."""
        if corners is None or len(corners) == 0:
            return []
        m = self.m
        line = m["LinePrimitive"](
            type=m["LinePrimitive"].LINE_LOOP,
            pose=self.identity,
            thickness=px,
            scale_invariant=True,
            # Points as dicts: a quarter of the time of Point3 objects, the same bytes.
            points=[{"x": x, "y": y} for x, y in corners.tolist()],
            color=colour,
        )
        return [line]

    def entity(self, stamp: Any, ident: str, **primitives: Any) -> Any:
        # Lifetime 0: each entity stays until the next state's message of the same id replaces it.
        return self.m["SceneEntity"](timestamp=stamp, frame_id=WORLD_FRAME, id=ident, **primitives)


def _state_messages(b: _Builder, s: RunStates, k: int, ns: int) -> dict[str, Any]:
    """The protobuf messages of state ``k``, by topic."""
    m = b.m
    stamp = b.stamp(ns)
    ax, ay = s.anchor[k].tolist()
    poses = [
        b.pose(x, y, yaw)
        for (x, y), yaw in zip(s.positions[k].tolist(), s.headings[k].tolist(), strict=True)
    ]
    transforms = [
        m["FrameTransform"](
            timestamp=stamp,
            parent_frame_id=WORLD_FRAME,
            child_frame_id=robot_frame(i),
            translation=pose.position,
            rotation=pose.orientation,
        )
        for i, pose in enumerate(poses)
    ]
    anchor = b.pose(ax, ay, 0.0)
    transforms.append(
        m["FrameTransform"](
            timestamp=stamp,
            parent_frame_id=WORLD_FRAME,
            child_frame_id=ANCHOR_FRAME,
            translation=anchor.position,
            rotation=anchor.orientation,
        )
    )
    size = 0.05 * s.boundary[0]
    marker = m["SpherePrimitive"](
        pose=anchor, size=m["Vector3"](x=size, y=size, z=size), color=b.red
    )
    colours = b.robot_colours
    # An empty cell (a robot outside Q, or sharing a point) or a square of no positive radius
    # is an entity without lines: every state has the same N entities.
    cells = [
        b.entity(stamp, f"cell_{i}", lines=b.loop(cell, colours[i % 10], _CELL_PX))
        for i, cell in enumerate(s.cells(k))
    ]
    squares = [
        b.entity(
            stamp, f"square_{i}", lines=b.loop(s.own_square(k, i), colours[i % 10], _SQUARE_PX)
        )
        for i in range(s.robots)
    ]
    workspace = b.loop(s.workspace(k).vertices, b.black, _WORKSPACE_PX)
    return {
        "/tf": m["FrameTransforms"](transforms=transforms),
        "/robots": m["PosesInFrame"](timestamp=stamp, frame_id=WORLD_FRAME, poses=poses),
        "/anchor": m["PoseInFrame"](timestamp=stamp, frame_id=WORLD_FRAME, pose=anchor),
        "/workspace": m["SceneUpdate"](
            entities=[
                b.entity(stamp, "workspace", lines=workspace),
                b.entity(stamp, "anchor", spheres=[marker]),
            ]
        ),
        "/cells": m["SceneUpdate"](entities=cells),
        "/squares": m["SceneUpdate"](entities=squares),
    }


def _metrics_json(s: RunStates, k: int) -> bytes:
    values: dict[str, int | float] = {}
    for name, (kind, _) in _METRICS.items():
        column = s.metrics.get(name)
        if column is None or not math.isfinite(column[k]):
            continue
        values[name] = int(column[k]) if kind == "integer" else float(column[k])
    return json.dumps(values, separators=(",", ":"), allow_nan=False).encode()


def _metadata(s: RunStates) -> dict[str, str]:
    """The file's ``anchorcov`` metadata record: which task, and what its table lacked."""
    t = s.task
    r, theta = s.boundary
    return {
        "scenario": t.scenario,
        "method": t.method,
        "point": str(t.point),
        "point_label": s.point.label or "base",
        "seed": str(t.seed),
        "task_id": s.task_id,
        "config_hash": str(t.summary.get("config_hash", "")),
        "robots": str(s.robots),
        "states": str(s.count),
        "workspace": f"{s.point.get('metrics.workspace', 'nominal')}: r = {r!r} m, "
        f"theta = {theta!r} rad about the true anchor",
        "headings": "recorded" if s.headings_recorded else "not recorded: heading 0",
        "square_centres": "recorded" if s.centres_recorded else "not recorded: the true anchor",
        "clock": "log time = t·dt in ns from 0 (simulated time)",
        "anchorcov": __version__,
    }


def mcap_bytes(states: RunStates) -> bytes:
    """The MCAP file of ``states``: the same states give the same bytes (see the module
    docstring). Raises :class:`~anchorcov.export.states.ExportError` without the extra."""
    fox = load_packages()
    b = _Builder(fox)
    buffer = io.BytesIO()
    writer = fox.writer(buffer, compression=fox.zstd)
    writer.start(profile="", library=f"anchorcov {__version__}")
    schemas: dict[str, tuple[int, str]] = {}  # name → (id, message encoding): one each
    channels: dict[str, int] = {}
    for topic, schema in TOPICS.items():
        if schema not in schemas:
            if topic == "/metrics":
                data = json.dumps(METRICS_SCHEMA, ensure_ascii=False).encode()
                ident = writer.register_schema(name=schema, encoding="jsonschema", data=data)
                schemas[schema] = (ident, "json")
            else:
                message = fox.messages[schema.removeprefix("foxglove.")]
                schemas[schema] = (fox.register_schema(writer, message), "protobuf")
        ident, encoding = schemas[schema]
        channels[topic] = writer.register_channel(
            topic=topic, message_encoding=encoding, schema_id=ident
        )
    writer.add_metadata("anchorcov", _metadata(states))
    for k in range(states.count):
        ns = _nanoseconds(float(states.time[k]))
        payloads = {
            topic: message.SerializeToString(deterministic=True)
            for topic, message in _state_messages(b, states, k, ns).items()
        }
        payloads["/metrics"] = _metrics_json(states, k)
        for topic in TOPICS:
            writer.add_message(
                channel_id=channels[topic],
                log_time=ns,
                publish_time=ns,
                sequence=k,
                data=payloads[topic],
            )
    writer.finish()
    return buffer.getvalue()


def write_mcap(states: RunStates, path: Path) -> Path:
    """Write :func:`mcap_bytes` to ``path`` atomically: a failure leaves no partial file (and
    an older file at ``path`` as it was)."""
    atomic_write_bytes(path, mcap_bytes(states))
    return path

"""The runtime's byte format: authenticated envelopes for the three messages on the team's keys.

Every robot runs as its own process and the processes talk over pub/sub. Four kinds of message
pass on the team's keys, each in one :func:`encode_state` / :func:`encode_obs` /
:func:`encode_cmd` / :func:`encode_hello` envelope:

* ``state`` (robot → robots): a robot's per-round consensus/coverage :class:`AgentMessage`, with
  the ``settled`` bit mask of the robots' distributed termination detection;
* ``obs`` (world → one robot): what that robot's sensors report at a control step, in its own
  frame (the :class:`~anchorcov.agent.observation.Observation`), and who it can hear;
* ``cmd`` (robot → world): the robot's velocity command for the step, with its boundary estimate
  ``(r, θ)``, whether it converged, how many consensus rounds it used and the centre of its
  workspace in its own frame (the world records them, the centre mapped to the world with truth);
* ``hello`` (robot → world, world → robots): a process's heartbeat, a few times a second while it
  lives: with a team key, the proof of presence a receiver takes (a liveliness token is anyone's
  to declare).

:func:`decode` validates everything and raises :class:`WireError` (a :class:`ValueError`) with a
machine-readable :attr:`WireError.reason` and a one-line message naming the field and what is
allowed, for anything the encoders could not have produced. It never raises anything else on
bytes input. Every accepted byte string is canonical: re-encoding the decoded record with the same
key (:func:`encode`) gives the same bytes back, bit for bit (IEEE doubles are carried verbatim).

Envelope (schema 2: the cmd gained the workspace centre), big-endian, no padding::

      offset  size  type     field
           0     4  bytes    magic b"AOCR"
           4     2  uint16   schema (RUNTIME_SCHEMA = 2)
           6     1  uint8    kind: 1 = state, 2 = obs, 3 = cmd, 4 = hello
           7     1  uint8    flags: bit 0 = an HMAC tag follows the payload; other bits 0
           8     4  uint32   sender: a robot 0 … 2**32 − 2, or the world WORLD_ID = 0xFFFFFFFF
          12     4  uint32   step (control step)
          16     2  uint16   round (consensus round; 0 for obs, cmd and hello)
          18     4  uint32   payload length L (at most MAX_PAYLOAD_BYTES)
          22     L  bytes    payload (below)
        22+L    32  bytes    HMAC-SHA256 tag (iff flags bit 0): see :mod:`.auth`

A whole envelope is at most ``MAX_ENVELOPE_BYTES`` = 65536 + 22 + 32 + 4096 = 69686 bytes; longer
input is rejected before any of it is parsed. State and cmd come from robots (``sender <
WORLD_ID``), obs from the world (``sender == WORLD_ID``), hello from either.

The payloads (``docs/runtime.md`` §4 has their tables): a state carries the uint64 ``settled``
mask and ``AgentMessage.to_bytes()`` (whose robot_id, step, round must equal the envelope's); an
obs carries the recipient's id, the time, its odometry pose, anchor estimate and heading with their
sigmas (each ``<= MAX_SIGMA``), the ids it hears (strictly increasing, not its own) and its
density (``Uniform()`` or up to ``MAX_COMPONENTS`` Gaussian components, each positive definite
with variances ``<= MAX_VARIANCE`` and weights in ``(0, MAX_MIXTURE_WEIGHT]``); a cmd carries
``vx, vy, ω`` (``|·| <= MAX_SPEED``), the boundary estimate ``(r, θ)``, ``converged``, the
rounds used (``>= 1``) and the workspace centre ``(x, y)`` in the robot's own frame (each
coordinate ``|·| <= MAX_COORDINATE``); a hello, at step 0, a non-zero random incarnation and a
sequence number from 1. A receiver takes a hello as fresh only if its incarnation is new or its
sequence number is above the last one seen: a copy (a replay) proves nothing.

Every float must be finite (NaN and ±inf are rejected everywhere); angles are not wrapped here
(wrapping is the sender's job: ``anchorcov.geometry.wrap_angle``).

With a team key every envelope is tagged, and an untagged or wrongly tagged one is refused
before its payload is read (:mod:`.auth`: the keys and the tag). What a field may hold, the
reasons of a refusal and their tally are :mod:`.fields`'; every name of both is importable from
here too.
"""

from __future__ import annotations

import hmac
import numbers
import struct
from collections.abc import Iterable, Sequence
from typing import Final

import numpy as np

from ..agent.messages import MAX_MESSAGE_BYTES, AgentMessage, MessageError
from ..agent.observation import Command, Observation
from ..geometry import SE2, Density, GaussianMixture, Uniform
from .auth import (
    MIN_KEY_BYTES,
    RUN_ID_CHARS,
    TAG_BYTES,
    TAG_CONTEXT_MAGIC,
    TeamKey,
    check_run_id,
    key_file_too_open,
    load_key,
    tag_context,
    team_key,
)
from .envelopes import CmdEnvelope, Envelope, HelloEnvelope, ObsEnvelope, StateEnvelope
from .fields import (
    MAX_COMPONENTS,
    MAX_MIXTURE_WEIGHT,
    MAX_SIGMA,
    MAX_SPEED,
    MAX_VARIANCE,
    REASONS,
    WORLD_ID,
    DropCounter,
    WireError,
    _angle,
    _component,
    _coordinate,
    _field,
    _integer,
    _neighbours,
    _radius,
    _real,
    _robot_id,
    _sigma,
    _speed,
    _time,
)

__all__ = [
    "CMD_PAYLOAD_BYTES",
    "FLAG_TAGGED",
    "HEADER_BYTES",
    "KIND_CMD",
    "KIND_HELLO",
    "KIND_OBS",
    "KIND_STATE",
    "MAGIC",
    "MAX_COMPONENTS",
    "MAX_ENVELOPE_BYTES",
    "MAX_MIXTURE_WEIGHT",
    "MAX_PAYLOAD_BYTES",
    "MAX_SIGMA",
    "MAX_SPEED",
    "MAX_VARIANCE",
    "MIN_KEY_BYTES",
    "REASONS",
    "RUNTIME_SCHEMA",
    "RUN_ID_CHARS",
    "TAG_BYTES",
    "TAG_CONTEXT_MAGIC",
    "WORLD_ID",
    "CmdEnvelope",
    "DropCounter",
    "Envelope",
    "HelloEnvelope",
    "ObsEnvelope",
    "StateEnvelope",
    "TeamKey",
    "WireError",
    "check_run_id",
    "decode",
    "encode",
    "encode_cmd",
    "encode_hello",
    "encode_obs",
    "encode_state",
    "key_file_too_open",
    "load_key",
    "peek",
    "tag_context",
]

MAGIC: Final = b"AOCR"
# 2 since the cmd carries the robot's workspace centre: a process of schema 1 is refused by
# its schema, in one line, not by a length that no longer fits.
RUNTIME_SCHEMA: Final = 2
KIND_STATE: Final = 1
KIND_OBS: Final = 2
KIND_CMD: Final = 3
KIND_HELLO: Final = 4
#: Flags bit 0: an HMAC-SHA256 tag follows the payload.
FLAG_TAGGED: Final = 0x01

HEADER_BYTES: Final = 22
#: The largest envelope accepted: a full AgentMessage plus header, tag and 4096 bytes of room.
MAX_ENVELOPE_BYTES: Final = MAX_MESSAGE_BYTES + HEADER_BYTES + TAG_BYTES + 4096
#: The largest payload length field accepted.
MAX_PAYLOAD_BYTES: Final = MAX_ENVELOPE_BYTES - HEADER_BYTES - TAG_BYTES

_KIND_NAMES: Final = {KIND_STATE: "state", KIND_OBS: "obs", KIND_CMD: "cmd", KIND_HELLO: "hello"}
_DENSITY_UNIFORM: Final = 0
_DENSITY_MIXTURE: Final = 1

_HEADER = struct.Struct(">4sHBBIIHI")
_SETTLED = struct.Struct(">Q")
_OBS_FIXED = struct.Struct(">I9dH")
_OBS_KIND = struct.Struct(">B")
_OBS_COUNT = struct.Struct(">H")
_COMPONENT = struct.Struct(">6d")
_CMD = struct.Struct(">5dBH2d")
_HELLO = struct.Struct(">QQ")

CMD_PAYLOAD_BYTES: Final = _CMD.size
_OBS_FIXED_BYTES = _OBS_FIXED.size  # 78: up to and including the neighbour count
_UINT16 = 2**16
_UINT32 = 2**32
_UINT64 = 2**64


# -- envelope -------------------------------------------------------------------------------------


def _seal(kind: int, sender: int, step: int, round_: int, payload: bytes, key: object) -> bytes:
    key = team_key(key)
    size = len(payload)
    if size > MAX_PAYLOAD_BYTES:
        raise WireError(
            "oversize",
            f"{_KIND_NAMES[kind]} payload is {size} bytes; at most MAX_PAYLOAD_BYTES = "
            f"{MAX_PAYLOAD_BYTES} allowed",
        )
    flags = 0 if key is None else FLAG_TAGGED
    body = _HEADER.pack(MAGIC, RUNTIME_SCHEMA, kind, flags, sender, step, round_, size) + payload
    if key is None:
        return body
    return body + key.tag(body)


def _step(value: object) -> int:
    return _integer("envelope.step", value, 0, _UINT32 - 1, "[0, 2**32)")


# -- encoders -------------------------------------------------------------------------------------


def encode_state(msg: AgentMessage, settled: int, key: bytes | TeamKey | None) -> bytes:
    """The state envelope of robot ``msg.robot_id``'s consensus message for ``(msg.step,
    msg.round)``, with the termination-detection mask ``settled`` (``0 <= settled < 2**64``),
    tagged under ``key`` when one is given."""
    if not isinstance(msg, AgentMessage):
        raise _field(f"state message must be an AgentMessage; got {type(msg).__name__}")
    sender = _robot_id("state.message.robot_id", msg.robot_id)
    mask = _integer("state.settled", settled, 0, _UINT64 - 1, "[0, 2**64)")
    payload = _SETTLED.pack(mask) + msg.to_bytes()
    return _seal(KIND_STATE, sender, msg.step, msg.round, payload, key)


def _density_bytes(density: object) -> bytes:
    if isinstance(density, Uniform):
        if density.level != 1.0:
            raise _field(
                f"obs.density: Uniform is carried only with level 1 (the wire has no level "
                f"field); got level {density.level!r}"
            )
        return _OBS_KIND.pack(_DENSITY_UNIFORM)
    if isinstance(density, GaussianMixture):
        means, covs, weights = density.means.tolist(), density.covs.tolist(), density.weights
        count = len(means)
        if not 1 <= count <= MAX_COMPONENTS:
            raise _field(
                f"obs.density must have 1 to MAX_COMPONENTS = {MAX_COMPONENTS} components; "
                f"got {count}"
            )
        parts = [_OBS_KIND.pack(_DENSITY_MIXTURE), _OBS_COUNT.pack(count)]
        for k, ((mx, my), ((xx, xy), (yx, yy)), w) in enumerate(
            zip(means, covs, weights.tolist(), strict=True)
        ):
            if xy != yx:
                raise _field(
                    f"obs.density.component[{k}].cov must be symmetric; got xy={xy!r}, yx={yx!r}"
                )
            _component(k, mx, my, xx, xy, yy, w)
            parts.append(_COMPONENT.pack(mx, my, xx, xy, yy, w))
        return b"".join(parts)
    raise _field(
        f"obs.density must be a Uniform (level 1) or a GaussianMixture; got "
        f"{type(density).__name__} (send a MovingGaussian as .at(t))"
    )


def encode_obs(
    obs: Observation, robot_id: int, neighbours: Iterable[int], key: bytes | TeamKey | None
) -> bytes:
    """The obs envelope (sent by the world, ``sender = WORLD_ID``) carrying robot ``robot_id``'s
    observation ``obs`` and the ids of the robots it can hear (``neighbours``, any order; they are
    sent sorted; duplicates and ``robot_id`` itself are rejected), tagged under ``key`` when one
    is given. The density must be a :class:`Uniform` of level 1 or a :class:`GaussianMixture`
    with 1 to :data:`MAX_COMPONENTS` components and positive weights (send a ``MovingGaussian``
    as its ``.at(t)``)."""
    if not isinstance(obs, Observation):
        raise _field(f"obs must be an Observation; got {type(obs).__name__}")
    pose = obs.pose
    if not isinstance(pose, SE2):
        raise _field(f"obs.pose must be an SE2; got {type(pose).__name__}")
    try:
        anchor = np.asarray(obs.anchor, dtype=np.float64).reshape(-1).tolist()
    except (TypeError, ValueError):
        raise _field("obs.anchor must be 2 real numbers") from None
    if len(anchor) != 2:
        raise _field(f"obs.anchor must have 2 components; got {len(anchor)}")
    return _encode_obs(
        robot_id,
        obs.step,
        obs.time,
        (pose.x, pose.y, pose.theta),
        anchor,
        obs.anchor_sigma,
        obs.heading,
        obs.heading_sigma,
        neighbours,
        obs.density,
        key,
    )


def _encode_obs(
    robot_id: object,
    step: object,
    time: object,
    pose: Sequence[object],
    anchor: Sequence[object],
    anchor_sigma: object,
    heading: object,
    heading_sigma: object,
    neighbours: Iterable[object],
    density: object,
    key: object,
) -> bytes:
    recipient = _robot_id("obs.robot_id", robot_id)
    step = _integer("obs.step", step, 0, _UINT32 - 1, "[0, 2**32)")
    if isinstance(neighbours, str | bytes) or not isinstance(neighbours, Iterable):
        raise _field(
            f"obs.neighbours must be an iterable of robot ids; got {type(neighbours).__name__}"
        )
    ids = sorted(_robot_id(f"obs.neighbours[{k}]", j) for k, j in enumerate(neighbours))
    _neighbours(ids, recipient)
    if len(ids) >= _UINT16:
        raise WireError(
            "oversize", f"obs.neighbours has {len(ids)} entries; the count is a uint16 (< 65536)"
        )
    if len(pose) != 3 or len(anchor) != 2:
        raise _field("obs.pose must be (x, y, theta) and obs.anchor (x, y)")
    px, py, pt = pose
    ax, ay = anchor
    values = (
        _time("obs.time", _real("obs.time", time)),
        _coordinate("obs.pose.x", _real("obs.pose.x", px)),
        _coordinate("obs.pose.y", _real("obs.pose.y", py)),
        _angle("obs.pose.theta", _real("obs.pose.theta", pt)),
        _coordinate("obs.anchor.x", _real("obs.anchor.x", ax)),
        _coordinate("obs.anchor.y", _real("obs.anchor.y", ay)),
        _sigma("obs.anchor_sigma", _real("obs.anchor_sigma", anchor_sigma)),
        _angle("obs.heading", _real("obs.heading", heading)),
        _sigma("obs.heading_sigma", _real("obs.heading_sigma", heading_sigma)),
    )
    payload = b"".join(
        (
            _OBS_FIXED.pack(recipient, *values, len(ids)),
            struct.pack(f">{len(ids)}I", *ids),
            _density_bytes(density),
        )
    )
    return _seal(KIND_OBS, WORLD_ID, step, 0, payload, key)


def encode_cmd(
    sender: int,
    step: int,
    command: Command,
    radius: float,
    angle: float,
    converged: bool,
    rounds: int,
    centre: tuple[float, float],
    key: bytes | TeamKey | None,
) -> bytes:
    """The cmd envelope of robot ``sender`` for ``step``: its velocity ``command``, its boundary
    estimate ``(radius, angle)`` (``angle`` already wrapped to ``[−π, π]``), whether it
    ``converged`` (a bool, or 0/1), the consensus ``rounds`` it used (``>= 1``) and the
    ``centre`` ``(x, y)`` of its workspace ``ⁱQ`` in its own frame (its anchor estimate),
    tagged under ``key`` when one is given."""
    robot = _robot_id("cmd.sender", sender)
    step = _step(step)
    if not isinstance(command, Command):
        raise _field(f"cmd.command must be a Command; got {type(command).__name__}")
    if isinstance(converged, bool | np.bool_):
        flag = 1 if converged else 0
    elif isinstance(converged, numbers.Integral) and int(converged) in (0, 1):
        flag = int(converged)
    else:
        raise _field(f"cmd.converged must be a bool (or 0/1); got {converged!r}")
    try:
        xy = np.asarray(centre, dtype=np.float64).reshape(-1).tolist()
    except (TypeError, ValueError):
        raise _field("cmd.centre must be 2 real numbers") from None
    if len(xy) != 2:
        raise _field(f"cmd.centre must have 2 components; got {len(xy)}")
    cx, cy = xy
    payload = _CMD.pack(
        _speed("cmd.vx", _real("cmd.vx", command.vx)),
        _speed("cmd.vy", _real("cmd.vy", command.vy)),
        _speed("cmd.omega", _real("cmd.omega", command.omega)),
        _radius("cmd.radius", _real("cmd.radius", radius)),
        _angle("cmd.angle", _real("cmd.angle", angle)),
        flag,
        _integer("cmd.rounds", rounds, 1, _UINT16 - 1, "[1, 2**16)"),
        _coordinate("cmd.centre.x", _real("cmd.centre.x", cx)),
        _coordinate("cmd.centre.y", _real("cmd.centre.y", cy)),
    )
    return _seal(KIND_CMD, robot, step, 0, payload, key)


def encode_hello(sender: int, incarnation: int, seq: int, key: bytes | TeamKey | None) -> bytes:
    """Robot ``sender``'s (or the world's, ``WORLD_ID``) hello number ``seq`` (``>= 1``) of its
    process ``incarnation`` (``1 <= incarnation < 2**64``), tagged under ``key`` when one is
    given."""
    robot = _integer("hello.sender", sender, 0, WORLD_ID, "[0, 2**32) (a robot id or WORLD_ID)")
    payload = _HELLO.pack(
        _integer("hello.incarnation", incarnation, 1, _UINT64 - 1, "[1, 2**64)"),
        _integer("hello.seq", seq, 1, _UINT64 - 1, "[1, 2**64)"),
    )
    return _seal(KIND_HELLO, robot, 0, 0, payload, key)


def encode(envelope: Envelope, key: bytes | TeamKey | None) -> bytes:
    """Encode a record as :func:`decode` returns it, tagged under ``key`` when one is given.

    Canonical: ``encode(decode(b, k), k) == b`` for every ``b`` that ``decode`` accepts with a
    key ``k``, and for every untagged ``b`` it accepts without one (a tagged ``b`` decoded
    without a key comes back untagged, or re-tagged under whatever key is passed here).
    """
    if isinstance(envelope, StateEnvelope):
        m = envelope.message
        if (m.robot_id, m.step, m.round) != (envelope.sender, envelope.step, envelope.round):
            raise WireError(
                "mismatch",
                f"state envelope (sender, step, round) = ({envelope.sender}, {envelope.step}, "
                f"{envelope.round}) disagree with its message's ({m.robot_id}, {m.step}, "
                f"{m.round})",
            )
        return encode_state(m, envelope.settled, key)
    if isinstance(envelope, ObsEnvelope):
        e = envelope
        return _encode_obs(
            e.robot_id,
            e.step,
            e.time,
            e.pose,
            e.anchor,
            e.anchor_sigma,
            e.heading,
            e.heading_sigma,
            e.neighbours,
            e.density,
            key,
        )
    if isinstance(envelope, CmdEnvelope):
        return encode_cmd(
            envelope.sender,
            envelope.step,
            envelope.command,
            envelope.radius,
            envelope.angle,
            envelope.converged,
            envelope.rounds,
            envelope.centre,
            key,
        )
    if isinstance(envelope, HelloEnvelope):
        return encode_hello(envelope.sender, envelope.incarnation, envelope.seq, key)
    raise _field(
        f"envelope must be a StateEnvelope, ObsEnvelope, CmdEnvelope or HelloEnvelope; got "
        f"{type(envelope).__name__}"
    )


# -- decoder --------------------------------------------------------------------------------------


def peek(data: bytes) -> tuple[int, int, int, int] | None:
    """``(kind, sender, step, round)`` from an envelope's header, unverified (None if it is not
    even a header): lets a receiver skip decoding a copy of something it has already accepted,
    never to accept anything (that is :func:`decode`'s job)."""
    if len(data) < HEADER_BYTES or data[:4] != MAGIC:
        return None
    _, _, kind, _, sender, step, round_, _ = _HEADER.unpack_from(data)
    return kind, sender, step, round_


def decode(data: bytes, key: bytes | TeamKey | None) -> Envelope:
    """Validate and decode one envelope; raise :class:`WireError` for anything malformed.

    With ``key`` (a :class:`TeamKey`, or bytes: the secret with an empty team and run id), an
    untagged envelope or a tag made for another secret, team or run id is rejected; without
    one, a tag that is present is only required to be complete. Input longer than
    :data:`MAX_ENVELOPE_BYTES` is rejected before it is parsed.
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise WireError("type", f"envelope must be bytes; got {type(data).__name__}")
    size = len(data) if not isinstance(data, memoryview) else data.nbytes
    if size > MAX_ENVELOPE_BYTES:
        raise WireError(
            "oversize",
            f"envelope is {size} bytes; at most MAX_ENVELOPE_BYTES = {MAX_ENVELOPE_BYTES} allowed",
        )
    key = team_key(key)
    data = bytes(data)
    if data[:4] != MAGIC[:size]:
        raise WireError("magic", f"envelope has wrong magic {data[:4]!r}; expected {MAGIC!r}")
    if size >= 6:
        (schema,) = struct.unpack_from(">H", data, 4)
        if schema != RUNTIME_SCHEMA:
            raise WireError(
                "schema",
                f"envelope has unsupported schema {schema}; this reader supports "
                f"RUNTIME_SCHEMA = {RUNTIME_SCHEMA}",
            )
    if size < HEADER_BYTES:
        raise WireError("truncated", f"envelope is {size} bytes; the header needs {HEADER_BYTES}")
    _, _, kind, flags, sender, step, round_, length = _HEADER.unpack_from(data)
    if kind not in _KIND_NAMES:
        raise WireError(
            "kind", f"envelope kind must be 1 (state), 2 (obs), 3 (cmd) or 4 (hello); got {kind}"
        )
    if flags & ~FLAG_TAGGED:
        raise WireError(
            "flags", f"envelope flags 0x{flags:02x} set reserved bits; only bit 0 (tag) is defined"
        )
    name = _KIND_NAMES[kind]
    if length > MAX_PAYLOAD_BYTES:
        raise WireError(
            "oversize",
            f"{name} envelope declares a {length}-byte payload; at most MAX_PAYLOAD_BYTES = "
            f"{MAX_PAYLOAD_BYTES} allowed",
        )
    tagged = bool(flags & FLAG_TAGGED)
    end = HEADER_BYTES + length
    expected = end + (TAG_BYTES if tagged else 0)
    if size != expected:
        what = f"a {length}-byte payload" + (" and a 32-byte tag" if tagged else "")
        text = f"{name} envelope is {size} bytes; its header declares {what}, {expected} in all"
        if size < expected:
            raise WireError("truncated", f"{text} (truncated)")
        raise WireError("length", f"{text} (trailing bytes)")
    if key is not None:
        if not tagged:
            raise WireError("untagged", f"{name} envelope has no tag; this receiver requires one")
        if not hmac.compare_digest(data[end:], key.tag(data[:end])):
            raise WireError(
                "bad-tag", f"{name} envelope tag does not match the team key, team and run id"
            )
    if kind == KIND_STATE:
        return _decode_state(data, sender, step, round_, end)
    if round_ != 0:
        raise _field(f"{name} envelope round must be 0; got {round_}")
    if kind == KIND_OBS:
        if sender != WORLD_ID:
            raise _field(f"obs envelope sender must be WORLD_ID = 0xFFFFFFFF; got {sender}")
        return _decode_obs(data, step, end)
    if kind == KIND_HELLO:
        return _decode_hello(data, sender, step, end)
    return _decode_cmd(data, sender, step, end)


def _decode_state(data: bytes, sender: int, step: int, round_: int, end: int) -> StateEnvelope:
    if sender == WORLD_ID:
        raise _field("state envelope sender must be a robot id in [0, 2**32 - 2]; got WORLD_ID")
    length = end - HEADER_BYTES
    if length < _SETTLED.size:
        raise WireError(
            "length", f"state payload is {length} bytes; settled alone needs {_SETTLED.size}"
        )
    if length - _SETTLED.size > MAX_MESSAGE_BYTES:
        raise WireError(
            "oversize",
            f"state payload carries {length - _SETTLED.size} message bytes; at most "
            f"MAX_MESSAGE_BYTES = {MAX_MESSAGE_BYTES} allowed",
        )
    (settled,) = _SETTLED.unpack_from(data, HEADER_BYTES)
    try:
        message = AgentMessage.from_bytes(data[HEADER_BYTES + _SETTLED.size : end])
    except MessageError as exc:
        raise WireError("message", f"state message: {exc}") from None
    if message.robot_id != sender or message.step != step or message.round != round_:
        raise WireError(
            "mismatch",
            f"state message (robot_id, step, round) = ({message.robot_id}, {message.step}, "
            f"{message.round}) must equal the envelope's ({sender}, {step}, {round_})",
        )
    return StateEnvelope(sender, step, round_, settled, message)


def _decode_obs(data: bytes, step: int, end: int) -> ObsEnvelope:
    length = end - HEADER_BYTES
    minimum = _OBS_FIXED_BYTES + 1
    if length < minimum:
        raise WireError(
            "length",
            f"obs payload is {length} bytes; the fixed fields and density kind need {minimum}",
        )
    fields = _OBS_FIXED.unpack_from(data, HEADER_BYTES)
    robot_id, t, px, py, pt, ax, ay, asig, heading, hsig, count = fields
    if robot_id == WORLD_ID:
        raise _field("obs.robot_id must be a robot id in [0, 2**32 - 2]; got WORLD_ID")
    _time("obs.time", t)
    _coordinate("obs.pose.x", px)
    _coordinate("obs.pose.y", py)
    _angle("obs.pose.theta", pt)
    _coordinate("obs.anchor.x", ax)
    _coordinate("obs.anchor.y", ay)
    _sigma("obs.anchor_sigma", asig)
    _angle("obs.heading", heading)
    _sigma("obs.heading_sigma", hsig)
    at = HEADER_BYTES + _OBS_FIXED_BYTES
    kind_at = at + 4 * count
    if kind_at + 1 > end:
        raise WireError(
            "length",
            f"obs payload is {length} bytes; {count} neighbours and the density kind need "
            f"{kind_at + 1 - HEADER_BYTES}",
        )
    neighbours = struct.unpack_from(f">{count}I", data, at) if count else ()
    _neighbours(neighbours, robot_id)
    (density_kind,) = _OBS_KIND.unpack_from(data, kind_at)
    at = kind_at + 1
    density: Density
    if density_kind == _DENSITY_UNIFORM:
        if at != end:
            raise WireError(
                "length",
                f"obs payload is {length} bytes; with a uniform density it ends at "
                f"{at - HEADER_BYTES}",
            )
        density = Uniform()
    elif density_kind == _DENSITY_MIXTURE:
        if at + 2 > end:
            raise WireError(
                "length",
                f"obs payload is {length} bytes; the mixture component count needs "
                f"{at + 2 - HEADER_BYTES}",
            )
        (components,) = _OBS_COUNT.unpack_from(data, at)
        if not 1 <= components <= MAX_COMPONENTS:
            raise _field(
                f"obs.density component count must be in [1, MAX_COMPONENTS = {MAX_COMPONENTS}]; "
                f"got {components}"
            )
        at += 2
        need = at + components * _COMPONENT.size
        if need != end:
            raise WireError(
                "length",
                f"obs payload is {length} bytes; {count} neighbours and {components} mixture "
                f"components need {need - HEADER_BYTES}",
            )
        rows = list(_COMPONENT.iter_unpack(data[at:end]))
        for k, row in enumerate(rows):
            _component(k, *row)
        means = [(r[0], r[1]) for r in rows]
        covs = [((r[2], r[3]), (r[3], r[4])) for r in rows]
        weights = [r[5] for r in rows]
        try:
            density = GaussianMixture(np.array(means), np.array(covs), np.array(weights))
        except (ValueError, ArithmeticError) as exc:
            raise _field(f"obs.density: {exc}") from None
    else:
        raise _field(
            f"obs.density kind must be 0 (uniform) or 1 (Gaussian mixture); got {density_kind}"
        )
    return ObsEnvelope(
        robot_id,
        step,
        t,
        (px, py, pt),
        (ax, ay),
        asig,
        heading,
        hsig,
        tuple(neighbours),
        density,
    )


def _decode_cmd(data: bytes, sender: int, step: int, end: int) -> CmdEnvelope:
    if sender == WORLD_ID:
        raise _field("cmd envelope sender must be a robot id in [0, 2**32 - 2]; got WORLD_ID")
    length = end - HEADER_BYTES
    if length != _CMD.size:
        raise WireError("length", f"cmd payload is {length} bytes; it must be {_CMD.size}")
    vx, vy, omega, radius, angle, converged, rounds, cx, cy = _CMD.unpack_from(data, HEADER_BYTES)
    _speed("cmd.vx", vx)
    _speed("cmd.vy", vy)
    _speed("cmd.omega", omega)
    _radius("cmd.radius", radius)
    _angle("cmd.angle", angle)
    if converged > 1:
        raise _field(f"cmd.converged must be 0 or 1; got {converged}")
    if rounds < 1:
        raise _field("cmd.rounds must be in [1, 2**16); got 0")
    _coordinate("cmd.centre.x", cx)
    _coordinate("cmd.centre.y", cy)
    return CmdEnvelope(
        sender, step, Command(vx, vy, omega), radius, angle, converged == 1, rounds, (cx, cy)
    )


def _decode_hello(data: bytes, sender: int, step: int, end: int) -> HelloEnvelope:
    if step != 0:
        raise _field(f"hello envelope step must be 0; got {step}")
    length = end - HEADER_BYTES
    if length != _HELLO.size:
        raise WireError("length", f"hello payload is {length} bytes; it must be {_HELLO.size}")
    incarnation, seq = _HELLO.unpack_from(data, HEADER_BYTES)
    if incarnation == 0 or seq == 0:
        raise _field(f"hello incarnation and seq must be >= 1; got {incarnation}, {seq}")
    return HelloEnvelope(sender, incarnation, seq)


# -- key and drop counting ------------------------------------------------------------------------

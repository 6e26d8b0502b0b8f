"""The one message robots send each other, and its binary wire format.

A robot broadcasts one :class:`AgentMessage` per consensus round. It carries what the
anchor-relative coverage needs from a neighbour (its anchor-relative position
``p_i − p_AP`` in the common heading reference, NOTES §2–3) and the boundary-consensus fields of
``anchorcov.agent.consensus`` (the proposal/estimate ``b_i = (r_i, θ_i)`` of eq. ``eq:consensus``
with its inverse-variance weight, the neighbourhood sizes used for symmetric step sizes, the
ratio-consensus numerator/denominator and the flooding table; NOTES §1).

Any transport can carry the bytes of :meth:`AgentMessage.to_bytes`; the receiver decodes them with
:meth:`AgentMessage.from_bytes`, which validates everything and raises :class:`MessageError`
(a :class:`ValueError`) with a one-line reason for anything malformed.

Wire layout (schema 1), big-endian, no padding::

    offset  size  type            field
         0     4  bytes           magic b"AOCM"
         4     2  uint16          schema (SCHEMA_VERSION = 1)
         6     4  uint32          robot_id
        10     4  uint32          step
        14     2  uint16          round
        16    16  2 × float64     anchor_offset (x, y), metres
        32     8  float64         radius, metres (> 0)
        40     8  float64         angle, radians in [−π, π]
        48     8  float64         weight (> 0)
        56     8  float64         resultant in [0, 1]
        64     2  uint16          degree
        66     8  float64         weight_sum (≥ 0)
        74    24  3 × float64     ratio_y
        98     8  float64         ratio_z (≥ 0)
       106     4  uint32          flood count n (≤ MAX_FLOOD)
       110  28·n  n × entry       flood entries, ids strictly increasing
                                  entry: uint32 robot_id, float64 radius, angle, weight

A whole message is at most ``MAX_MESSAGE_BYTES`` = 65536 bytes, so the byte cap binds before
``MAX_FLOOD`` does: at most ``MAX_FLOOD_FITTING`` = 2336 flood entries fit. ``MAX_FLOOD`` bounds
the count field itself so a reader can reject a forged count before looking further.

Every accepted byte string is canonical: ``from_bytes(b).to_bytes() == b``; and every valid message
round-trips bit for bit: ``from_bytes(m.to_bytes()) == m`` (IEEE doubles are carried verbatim,
NaN and ±inf are rejected everywhere, flood entries must already be sorted).
"""

from __future__ import annotations

import math
import numbers
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

__all__ = [
    "FLOOD_ENTRY_BYTES",
    "HEADER_BYTES",
    "MAGIC",
    "MAX_FLOOD",
    "MAX_FLOOD_FITTING",
    "MAX_MESSAGE_BYTES",
    "SCHEMA_VERSION",
    "AgentMessage",
    "FloodEntry",
    "MessageError",
]

MAGIC = b"AOCM"
SCHEMA_VERSION = 1
MAX_MESSAGE_BYTES = 65536
MAX_FLOOD = 4096

_UINT32 = 2**32
_UINT16 = 2**16

# The prefix is read first so a newer schema is reported as such rather than as a size mismatch.
_PREFIX = struct.Struct(">4sH")
_HEADER = struct.Struct(">4sHIIH2d4dHd3ddI")
_ENTRY = struct.Struct(">Iddd")

HEADER_BYTES = _HEADER.size
FLOOD_ENTRY_BYTES = _ENTRY.size
MAX_FLOOD_FITTING = (MAX_MESSAGE_BYTES - HEADER_BYTES) // FLOOD_ENTRY_BYTES

FloodEntry = tuple[int, float, float, float]
"""A known proposal ``(robot_id, radius, angle, weight)`` in a flooding table."""


class MessageError(ValueError):
    """A malformed :class:`AgentMessage` (bad field value or bad bytes); the text names the field
    and what is allowed, on one line."""


def _real(name: str, value: object) -> float:
    # Exact-type checks first: the abstract-class checks below cost most of a message's time.
    if type(value) is float:
        x = value
    else:
        # bool is an Integral; a True radius is a bug, not 1 metre.
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise MessageError(f"{name} must be a real number; got {type(value).__name__}")
        try:
            x = float(value)
        except OverflowError:
            raise MessageError(f"{name} must be finite; got an integer beyond range") from None
    if not math.isfinite(x):
        raise MessageError(f"{name} must be finite; got {x!r}")
    return x


def _positive(name: str, value: object) -> float:
    x = _real(name, value)
    if not x > 0.0:
        raise MessageError(f"{name} must be finite and > 0; got {x!r}")
    return x


def _non_negative(name: str, value: object) -> float:
    x = _real(name, value)
    if not x >= 0.0:
        raise MessageError(f"{name} must be finite and >= 0; got {x!r}")
    return x


def _angle(name: str, value: object) -> float:
    x = _real(name, value)
    if not -math.pi <= x <= math.pi:
        raise MessageError(f"{name} must be in [-pi, pi] radians; got {x!r}")
    return x


def _integer(name: str, value: object, limit: int, limit_text: str) -> int:
    if type(value) is int:
        n = value
    elif isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise MessageError(f"{name} must be an integer; got {type(value).__name__}")
    else:
        n = int(value)
    if not 0 <= n < limit:
        raise MessageError(f"{name} must be in [0, {limit_text}); got {n}")
    return n


def _tuple(name: str, value: object, length: int) -> tuple[object, ...]:
    if type(value) is not tuple:
        if isinstance(value, str | bytes) or not isinstance(value, Sequence):
            raise MessageError(
                f"{name} must be a sequence of {length} numbers; got {type(value).__name__}"
            )
        value = tuple(value)
    if len(value) != length:
        raise MessageError(f"{name} must have {length} components; got {len(value)}")
    return value


@dataclass(frozen=True, kw_only=True)
class AgentMessage:
    """One robot's broadcast for one consensus round (see the module docstring for the layout).

    Fields are validated on construction (:class:`MessageError` names the field and what is
    allowed); numbers are normalised to ``int``/``float`` and sequences to tuples, so equal
    messages encode to equal bytes.

    Attributes:
        schema: wire schema version; only ``SCHEMA_VERSION`` is accepted.
        robot_id: sender id, ``0 <= robot_id < 2**32``.
        step: control step the round belongs to, ``0 <= step < 2**32``.
        round: consensus round within the step, ``0 <= round < 2**16``.
        anchor_offset: ``p_i − p_AP`` in the common heading reference, metres (NOTES §2–3).
        radius: the sender's current half-width estimate r_i, metres, ``> 0``.
        angle: its orientation estimate θ_i in the common heading reference, in ``[−π, π]``.
        weight: its inverse-variance weight ``w_i ∝ 1/σ²_AP,i`` (eq. ``eq:consensus``), ``> 0``.
        resultant: length of the (cos θ, sin θ) part of its consensus state, in ``[0, 1]``
            (1 for a raw proposal; smaller once circular averaging has mixed headings).
        degree: number of neighbours the sender heard in its previous round.
        weight_sum: Σ of those neighbours' weights (symmetric step sizes), ``>= 0``.
        ratio_y: ratio-consensus numerator ``y_i`` (zeros when unused).
        ratio_z: ratio-consensus denominator ``z_i >= 0`` (zero when unused).
        flood: known proposals ``(robot_id, radius, angle, weight)``, ids strictly increasing
            (empty when unused).
    """

    SCHEMA_VERSION: ClassVar[int] = SCHEMA_VERSION

    schema: int = SCHEMA_VERSION
    robot_id: int
    step: int
    round: int
    anchor_offset: tuple[float, float]
    radius: float
    angle: float
    weight: float
    resultant: float = 1.0
    degree: int = 0
    weight_sum: float = 0.0
    ratio_y: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ratio_z: float = 0.0
    flood: tuple[FloodEntry, ...] = ()

    def __post_init__(self) -> None:
        if _is_canonical(self):
            return
        put = object.__setattr__  # the dataclass is frozen; normalise once, here
        schema = _integer("AgentMessage.schema", self.schema, _UINT16, "2**16")
        if schema != SCHEMA_VERSION:
            raise MessageError(
                f"AgentMessage.schema must be {SCHEMA_VERSION} (SCHEMA_VERSION); got {schema}"
            )
        put(self, "schema", schema)
        put(self, "robot_id", _integer("AgentMessage.robot_id", self.robot_id, _UINT32, "2**32"))
        put(self, "step", _integer("AgentMessage.step", self.step, _UINT32, "2**32"))
        put(self, "round", _integer("AgentMessage.round", self.round, _UINT16, "2**16"))
        ox, oy = _tuple("AgentMessage.anchor_offset", self.anchor_offset, 2)
        offset = (
            _real("AgentMessage.anchor_offset[0]", ox),
            _real("AgentMessage.anchor_offset[1]", oy),
        )
        put(self, "anchor_offset", offset)
        put(self, "radius", _positive("AgentMessage.radius", self.radius))
        put(self, "angle", _angle("AgentMessage.angle", self.angle))
        put(self, "weight", _positive("AgentMessage.weight", self.weight))
        resultant = _real("AgentMessage.resultant", self.resultant)
        if not 0.0 <= resultant <= 1.0:
            raise MessageError(f"AgentMessage.resultant must be in [0, 1]; got {resultant!r}")
        put(self, "resultant", resultant)
        put(self, "degree", _integer("AgentMessage.degree", self.degree, _UINT16, "2**16"))
        put(self, "weight_sum", _non_negative("AgentMessage.weight_sum", self.weight_sum))
        y0, y1, y2 = _tuple("AgentMessage.ratio_y", self.ratio_y, 3)
        ratio_y = (
            _real("AgentMessage.ratio_y[0]", y0),
            _real("AgentMessage.ratio_y[1]", y1),
            _real("AgentMessage.ratio_y[2]", y2),
        )
        put(self, "ratio_y", ratio_y)
        put(self, "ratio_z", _non_negative("AgentMessage.ratio_z", self.ratio_z))
        put(self, "flood", _flood(self.flood))

    def to_bytes(self) -> bytes:
        """Encode with the documented big-endian layout (module docstring)."""
        head = _HEADER.pack(
            MAGIC,
            self.schema,
            self.robot_id,
            self.step,
            self.round,
            *self.anchor_offset,
            self.radius,
            self.angle,
            self.weight,
            self.resultant,
            self.degree,
            self.weight_sum,
            *self.ratio_y,
            self.ratio_z,
            len(self.flood),
        )
        return head + b"".join(_ENTRY.pack(*entry) for entry in self.flood)

    @classmethod
    def from_bytes(cls, data: bytes) -> AgentMessage:
        """Decode and validate; raise :class:`MessageError` (one line, naming the problem and
        what is allowed) for anything that :meth:`to_bytes` could not have produced."""
        if not isinstance(data, bytes | bytearray | memoryview):
            raise MessageError(f"AgentMessage data must be bytes; got {type(data).__name__}")
        data = bytes(data)
        size = len(data)
        if size > MAX_MESSAGE_BYTES:
            raise MessageError(
                f"AgentMessage is oversize: {size} bytes; at most MAX_MESSAGE_BYTES = "
                f"{MAX_MESSAGE_BYTES} allowed"
            )
        if size < _PREFIX.size:
            raise MessageError(
                f"AgentMessage bytes too short: {size} bytes; the magic and schema need "
                f"{_PREFIX.size}"
            )
        magic, schema = _PREFIX.unpack_from(data)
        if magic != MAGIC:
            raise MessageError(f"AgentMessage has wrong magic {magic!r}; expected {MAGIC!r}")
        if schema != SCHEMA_VERSION:
            raise MessageError(
                f"AgentMessage has unsupported schema version {schema}; this reader supports "
                f"{SCHEMA_VERSION}"
            )
        if size < HEADER_BYTES:
            raise MessageError(
                f"AgentMessage bytes too short: {size} bytes; the fixed header needs {HEADER_BYTES}"
            )
        fields = _HEADER.unpack_from(data)
        count = fields[-1]
        if count > MAX_FLOOD:
            raise MessageError(
                f"AgentMessage flood count {count} exceeds MAX_FLOOD = {MAX_FLOOD} entries"
            )
        expected = HEADER_BYTES + count * FLOOD_ENTRY_BYTES
        if size != expected:
            which = "too short" if size < expected else "too long"
            raise MessageError(
                f"AgentMessage flood count {count} needs {expected} bytes but got {size} ({which})"
            )
        flood = tuple(_ENTRY.iter_unpack(data[HEADER_BYTES:]))
        return cls(
            schema=fields[1],
            robot_id=fields[2],
            step=fields[3],
            round=fields[4],
            anchor_offset=(fields[5], fields[6]),
            radius=fields[7],
            angle=fields[8],
            weight=fields[9],
            resultant=fields[10],
            degree=fields[11],
            weight_sum=fields[12],
            ratio_y=(fields[13], fields[14], fields[15]),
            ratio_z=fields[16],
            flood=flood,
        )


def _is_canonical(m: AgentMessage) -> bool:
    """True when every field already has its normalised type and an allowed value.

    A fast path for what ``from_bytes`` and the consensus code build every round (no flood
    table): the same conditions as the full checks in ``__post_init__``, without their
    abstract-class tests and error texts. Anything else, valid or not, takes the full checks.
    """
    offset, ratio_y = m.anchor_offset, m.ratio_y
    if (
        type(offset) is not tuple
        or type(ratio_y) is not tuple
        or len(offset) != 2
        or len(ratio_y) != 3
        or m.flood != ()
    ):
        return False
    floats = (*offset, m.radius, m.angle, m.weight, m.resultant, m.weight_sum, *ratio_y, m.ratio_z)
    if not all(type(x) is float for x in floats) or not all(map(math.isfinite, floats)):
        return False
    ints = (m.schema, m.robot_id, m.step, m.round, m.degree)
    if not all(type(n) is int for n in ints):
        return False
    return (
        m.schema == SCHEMA_VERSION
        and 0 <= m.robot_id < _UINT32
        and 0 <= m.step < _UINT32
        and 0 <= m.round < _UINT16
        and 0 <= m.degree < _UINT16
        and m.radius > 0.0
        and -math.pi <= m.angle <= math.pi
        and m.weight > 0.0
        and 0.0 <= m.resultant <= 1.0
        and m.weight_sum >= 0.0
        and m.ratio_z >= 0.0
    )


def _flood(value: object) -> tuple[FloodEntry, ...]:
    is_sequence = type(value) is tuple or (
        isinstance(value, Sequence) and not isinstance(value, str | bytes)
    )
    if not is_sequence:
        raise MessageError(
            f"AgentMessage.flood must be a sequence of (robot_id, radius, angle, weight); "
            f"got {type(value).__name__}"
        )
    if len(value) > MAX_FLOOD:
        raise MessageError(
            f"AgentMessage.flood has {len(value)} entries; at most MAX_FLOOD = {MAX_FLOOD} allowed"
        )
    size = HEADER_BYTES + len(value) * FLOOD_ENTRY_BYTES
    if size > MAX_MESSAGE_BYTES:
        raise MessageError(
            f"AgentMessage.flood has {len(value)} entries, {size} bytes encoded: oversize, at most "
            f"MAX_MESSAGE_BYTES = {MAX_MESSAGE_BYTES} ({MAX_FLOOD_FITTING} entries) allowed"
        )
    entries: list[FloodEntry] = []
    first_index: dict[int, int] = {}
    for k, item in enumerate(value):
        name = f"AgentMessage.flood[{k}]"
        robot_id, radius, angle, weight = _tuple(name, item, 4)
        entry = (
            _integer(f"{name}.robot_id", robot_id, _UINT32, "2**32"),
            _positive(f"{name}.radius", radius),
            _angle(f"{name}.angle", angle),
            _positive(f"{name}.weight", weight),
        )
        if entry[0] in first_index:
            raise MessageError(
                f"AgentMessage.flood has duplicate robot_id {entry[0]} at entries "
                f"{first_index[entry[0]]} and {k}; ids must be unique"
            )
        # Sorted ids make the encoding canonical: one table, one byte string.
        if entries and entry[0] < entries[-1][0]:
            raise MessageError(
                f"AgentMessage.flood ids must be strictly increasing; id {entry[0]} at entry {k} "
                f"follows id {entries[-1][0]}"
            )
        first_index[entry[0]] = k
        entries.append(entry)
    return tuple(entries)

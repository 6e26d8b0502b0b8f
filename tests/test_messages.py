"""AgentMessage: the documented wire layout, bit-exact round trips, and strict validation
(every malformed input raises MessageError naming the problem, never another exception)."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anchorcov.agent.messages import (
    FLOOD_ENTRY_BYTES,
    HEADER_BYTES,
    MAGIC,
    MAX_FLOOD,
    MAX_FLOOD_FITTING,
    MAX_MESSAGE_BYTES,
    SCHEMA_VERSION,
    AgentMessage,
    MessageError,
)

# Offsets of the float64 fields, from the layout table in the module docstring.
FLOAT_OFFSETS = {
    "anchor_offset[0]": 16,
    "anchor_offset[1]": 24,
    "radius": 32,
    "angle": 40,
    "weight": 48,
    "resultant": 56,
    "weight_sum": 66,
    "ratio_y[0]": 74,
    "ratio_y[1]": 82,
    "ratio_y[2]": 90,
    "ratio_z": 98,
    "flood[0].radius": HEADER_BYTES + 4,
    "flood[0].angle": HEADER_BYTES + 12,
    "flood[0].weight": HEADER_BYTES + 20,
}
COUNT_OFFSET = 106


def sample(**overrides: object) -> AgentMessage:
    fields: dict[str, object] = {
        "robot_id": 7,
        "step": 12,
        "round": 3,
        "anchor_offset": (0.25, -1.5),
        "radius": 1.75,
        "angle": -2.5,
        "weight": 4.0,
        "resultant": 0.875,
        "degree": 2,
        "weight_sum": 3.5,
        "ratio_y": (7.0, -1.0, 2.0),
        "ratio_z": 4.0,
        "flood": ((2, 1.0, 0.5, 2.0), (7, 1.75, -2.5, 4.0), (9, 3.0, math.pi, 0.5)),
    }
    fields.update(overrides)
    return AgentMessage(**fields)  # type: ignore[arg-type]


def patched(data: bytes, offset: int, fmt: str, value: object) -> bytes:
    size = struct.calcsize(fmt)
    return data[:offset] + struct.pack(fmt, value) + data[offset + size :]


def assert_rejected(data: object, *words: str) -> MessageError:
    with pytest.raises(MessageError) as info:
        AgentMessage.from_bytes(data)  # type: ignore[arg-type]
    text = str(info.value)
    assert "\n" not in text
    for word in words:
        assert word in text, (word, text)
    return info.value


finite = st.floats(allow_nan=False, allow_infinity=False)
positive = st.floats(min_value=5e-324, allow_infinity=False)
angles = st.floats(min_value=-math.pi, max_value=math.pi)
u32 = st.integers(0, 2**32 - 1)
u16 = st.integers(0, 2**16 - 1)


@st.composite
def messages(draw: st.DrawFn) -> AgentMessage:
    table = draw(st.dictionaries(u32, st.tuples(positive, angles, positive), max_size=12))
    return AgentMessage(
        robot_id=draw(u32),
        step=draw(u32),
        round=draw(u16),
        anchor_offset=(draw(finite), draw(finite)),
        radius=draw(positive),
        angle=draw(angles),
        weight=draw(positive),
        resultant=draw(st.floats(0.0, 1.0)),
        degree=draw(u16),
        weight_sum=draw(st.floats(min_value=0.0, allow_infinity=False)),
        ratio_y=(draw(finite), draw(finite), draw(finite)),
        ratio_z=draw(st.floats(min_value=0.0, allow_infinity=False)),
        flood=tuple((k, *table[k]) for k in sorted(table)),
    )


# -- layout and round trips -----------------------------------------------------------------------


def test_layout_matches_documentation() -> None:
    m = sample()
    data = m.to_bytes()
    assert HEADER_BYTES == 110 and FLOOD_ENTRY_BYTES == 28
    assert len(data) == HEADER_BYTES + 3 * FLOOD_ENTRY_BYTES
    assert data[:4] == MAGIC == b"AOCM"
    assert struct.unpack(">H", data[4:6]) == (SCHEMA_VERSION,) == (1,)
    assert struct.unpack(">IIH", data[6:16]) == (7, 12, 3)
    assert struct.unpack(">H", data[64:66]) == (2,)
    assert struct.unpack(">I", data[COUNT_OFFSET : COUNT_OFFSET + 4]) == (3,)
    for name, offset in FLOAT_OFFSETS.items():
        (value,) = struct.unpack(">d", data[offset : offset + 8])
        if name.startswith("flood"):
            assert value == m.flood[0][{"radius": 1, "angle": 2, "weight": 3}[name[9:]]]
        elif "[" in name:
            assert value == getattr(m, name[:-3])[int(name[-2])]
        else:
            assert value == getattr(m, name)
    assert struct.unpack(">I", data[HEADER_BYTES : HEADER_BYTES + 4]) == (2,)
    assert MAX_FLOOD_FITTING == (MAX_MESSAGE_BYTES - HEADER_BYTES) // FLOOD_ENTRY_BYTES == 2336


def test_defaults_and_normalisation() -> None:
    m = AgentMessage(robot_id=1, step=0, round=0, anchor_offset=[1, 2], radius=2, angle=0, weight=1)
    assert m.schema == AgentMessage.SCHEMA_VERSION == SCHEMA_VERSION
    assert m.anchor_offset == (1.0, 2.0) and type(m.anchor_offset[0]) is float
    assert type(m.radius) is float
    assert (m.resultant, m.degree, m.weight_sum, m.ratio_y, m.ratio_z, m.flood) == (
        1.0,
        0,
        0.0,
        (0.0, 0.0, 0.0),
        0.0,
        (),
    )
    assert AgentMessage.from_bytes(m.to_bytes()) == m


@given(messages())
@settings(max_examples=150)
def test_round_trip_is_bit_exact(m: AgentMessage) -> None:
    data = m.to_bytes()
    back = AgentMessage.from_bytes(data)
    assert back == m
    assert back.to_bytes() == data
    # == treats 0.0 and -0.0 alike; the bytes above do not, nor does this
    for a, b in zip(
        (*back.anchor_offset, back.radius, back.angle, *back.ratio_y),
        (*m.anchor_offset, m.radius, m.angle, *m.ratio_y),
        strict=True,
    ):
        assert math.copysign(1.0, a) == math.copysign(1.0, b)


def test_round_trip_keeps_signed_zero_and_extremes() -> None:
    m = sample(anchor_offset=(-0.0, 5e-324), angle=-math.pi, ratio_y=(-0.0, 1e308, -1e308))
    back = AgentMessage.from_bytes(m.to_bytes())
    assert back.to_bytes() == m.to_bytes()
    assert math.copysign(1.0, back.anchor_offset[0]) == -1.0
    assert back.angle == -math.pi


def test_accepts_bytearray_and_memoryview() -> None:
    data = sample().to_bytes()
    assert AgentMessage.from_bytes(bytearray(data)) == sample()
    assert AgentMessage.from_bytes(memoryview(data)) == sample()


def test_largest_flood_that_fits_round_trips() -> None:
    flood = tuple((k, 1.0, 0.0, 1.0) for k in range(MAX_FLOOD_FITTING))
    m = sample(flood=flood)
    data = m.to_bytes()
    assert len(data) <= MAX_MESSAGE_BYTES
    assert AgentMessage.from_bytes(data) == m


# -- malformed bytes ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("cut", "words"),
    [
        (0, ("too short",)),
        (3, ("too short",)),
        (6, ("too short", "header")),
        (HEADER_BYTES - 1, ("too short", "header")),
        (HEADER_BYTES, ("flood count", "too short")),
        (-1, ("flood count", "too short")),
    ],
)
def test_truncated(cut: int, words: tuple[str, ...]) -> None:
    assert_rejected(sample().to_bytes()[:cut], *words)


def test_extended() -> None:
    assert_rejected(sample().to_bytes() + b"\x00", "flood count", "too long")
    assert_rejected(sample(flood=()).to_bytes() + bytes(FLOOD_ENTRY_BYTES - 1), "too long")


def test_wrong_magic_and_version() -> None:
    data = sample().to_bytes()
    assert_rejected(b"AOCX" + data[4:], "magic", "AOCM")
    assert_rejected(patched(data, 4, ">H", 2), "schema version 2", "supports 1")
    assert_rejected(patched(data, 4, ">H", 0), "schema version 0")


@pytest.mark.parametrize("name", sorted(FLOAT_OFFSETS))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_float_in_each_field(name: str, bad: float) -> None:
    data = sample().to_bytes()
    assert_rejected(patched(data, FLOAT_OFFSETS[name], ">d", bad), f"AgentMessage.{name}", "finite")


def test_nan_payloads_are_rejected_too() -> None:
    data = sample().to_bytes()
    quiet_nan_with_payload = bytes.fromhex("7ff8000000000001")
    assert_rejected(data[:32] + quiet_nan_with_payload + data[40:], "radius")


@pytest.mark.parametrize(
    ("name", "value", "words"),
    [
        ("weight", -1.0, ("AgentMessage.weight", "> 0")),
        ("weight", 0.0, ("AgentMessage.weight", "> 0")),
        ("radius", 0.0, ("AgentMessage.radius", "> 0")),
        ("radius", -0.0, ("AgentMessage.radius", "> 0")),
        ("radius", -2.0, ("AgentMessage.radius", "> 0")),
        ("angle", 3.5, ("AgentMessage.angle", "[-pi, pi]")),
        ("angle", -math.pi - 1e-12, ("AgentMessage.angle", "[-pi, pi]")),
        ("resultant", 1.0000000000000002, ("AgentMessage.resultant", "[0, 1]")),
        ("resultant", -0.5, ("AgentMessage.resultant", "[0, 1]")),
        ("weight_sum", -1.0, ("AgentMessage.weight_sum", ">= 0")),
        ("ratio_z", -1e-300, ("AgentMessage.ratio_z", ">= 0")),
        ("flood[0].radius", 0.0, ("AgentMessage.flood[0].radius", "> 0")),
        ("flood[0].weight", -3.0, ("AgentMessage.flood[0].weight", "> 0")),
        ("flood[0].angle", 7.0, ("AgentMessage.flood[0].angle", "[-pi, pi]")),
    ],
)
def test_out_of_range_values(name: str, value: float, words: tuple[str, ...]) -> None:
    assert_rejected(patched(sample().to_bytes(), FLOAT_OFFSETS[name], ">d", value), *words)


def test_duplicate_and_unsorted_flood_ids() -> None:
    data = sample().to_bytes()
    second = HEADER_BYTES + FLOOD_ENTRY_BYTES
    assert_rejected(patched(data, second, ">I", 2), "duplicate robot_id 2", "entries 0 and 1")
    assert_rejected(patched(data, second, ">I", 1), "strictly increasing")
    third = HEADER_BYTES + 2 * FLOOD_ENTRY_BYTES
    assert_rejected(patched(data, third, ">I", 2), "duplicate robot_id 2", "entries 0 and 2")


def test_flood_count_mismatch_and_limits() -> None:
    data = sample().to_bytes()
    assert_rejected(patched(data, COUNT_OFFSET, ">I", 2), "flood count 2", "too long")
    assert_rejected(patched(data, COUNT_OFFSET, ">I", 4), "flood count 4", "too short")
    assert_rejected(patched(data, COUNT_OFFSET, ">I", MAX_FLOOD + 1), "MAX_FLOOD")
    assert_rejected(patched(data, COUNT_OFFSET, ">I", 2**32 - 1), "MAX_FLOOD")


def test_oversize() -> None:
    assert_rejected(bytes(MAX_MESSAGE_BYTES + 1), "oversize", str(MAX_MESSAGE_BYTES))
    data = sample(flood=()).to_bytes()
    count = MAX_FLOOD_FITTING + 1
    body = b"".join(struct.pack(">Iddd", k, 1.0, 0.0, 1.0) for k in range(count))
    assert_rejected(patched(data, COUNT_OFFSET, ">I", count) + body, "oversize")


def test_not_bytes() -> None:
    assert_rejected("AOCM", "bytes")
    assert_rejected(None, "bytes")
    assert_rejected([65, 79], "bytes")


# -- construction ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("overrides", "words"),
    [
        ({"schema": 2}, ("AgentMessage.schema", "1")),
        ({"robot_id": -1}, ("AgentMessage.robot_id", "[0, 2**32)")),
        ({"robot_id": 2**32}, ("AgentMessage.robot_id", "[0, 2**32)")),
        ({"robot_id": True}, ("AgentMessage.robot_id", "integer")),
        ({"robot_id": 1.0}, ("AgentMessage.robot_id", "integer")),
        ({"step": 2**32}, ("AgentMessage.step",)),
        ({"round": 2**16}, ("AgentMessage.round", "2**16")),
        ({"degree": -1}, ("AgentMessage.degree",)),
        ({"degree": 2**16}, ("AgentMessage.degree",)),
        ({"anchor_offset": (1.0,)}, ("AgentMessage.anchor_offset", "2 components")),
        ({"anchor_offset": "ab"}, ("AgentMessage.anchor_offset", "sequence")),
        ({"anchor_offset": (0.0, math.nan)}, ("AgentMessage.anchor_offset[1]", "finite")),
        ({"radius": 0}, ("AgentMessage.radius", "> 0")),
        ({"radius": math.inf}, ("AgentMessage.radius", "finite")),
        ({"radius": "1"}, ("AgentMessage.radius", "real number")),
        ({"radius": True}, ("AgentMessage.radius", "real number")),
        ({"radius": 10**400}, ("AgentMessage.radius", "finite")),
        ({"weight": -1.0}, ("AgentMessage.weight", "> 0")),
        ({"weight": math.nan}, ("AgentMessage.weight",)),
        ({"angle": 4.0}, ("AgentMessage.angle", "[-pi, pi]")),
        ({"resultant": 1.5}, ("AgentMessage.resultant", "[0, 1]")),
        ({"weight_sum": -0.5}, ("AgentMessage.weight_sum", ">= 0")),
        ({"ratio_y": (1.0, 2.0)}, ("AgentMessage.ratio_y", "3 components")),
        ({"ratio_y": (1.0, 2.0, math.inf)}, ("AgentMessage.ratio_y[2]", "finite")),
        ({"ratio_z": -1.0}, ("AgentMessage.ratio_z", ">= 0")),
        ({"flood": 5}, ("AgentMessage.flood", "sequence")),
        ({"flood": ((1, 1.0, 0.0),)}, ("AgentMessage.flood[0]", "4 components")),
        ({"flood": ((1, 1.0, 0.0, 1.0), (1, 2.0, 0.0, 1.0))}, ("duplicate robot_id 1",)),
        ({"flood": ((3, 1.0, 0.0, 1.0), (1, 2.0, 0.0, 1.0))}, ("strictly increasing",)),
        ({"flood": ((-1, 1.0, 0.0, 1.0),)}, ("AgentMessage.flood[0].robot_id",)),
        ({"flood": ((1, 1.0, 0.0, 0.0),)}, ("AgentMessage.flood[0].weight", "> 0")),
        ({"flood": ((1, 1.0, 0.0, 1.0), (2, 1.0, 9.0, 1.0))}, ("AgentMessage.flood[1].angle",)),
    ],
)
def test_construction_validates(overrides: dict[str, object], words: tuple[str, ...]) -> None:
    with pytest.raises(MessageError) as info:
        sample(**overrides)
    text = str(info.value)
    assert "\n" not in text
    for word in words:
        assert word in text, (word, text)


def test_construction_rejects_oversize_floods() -> None:
    with pytest.raises(MessageError, match="oversize"):
        sample(flood=tuple((k, 1.0, 0.0, 1.0) for k in range(MAX_FLOOD_FITTING + 1)))
    with pytest.raises(MessageError, match="MAX_FLOOD"):
        sample(flood=tuple((k, 1.0, 0.0, 1.0) for k in range(MAX_FLOOD + 1)))


def test_message_error_is_a_value_error_and_message_is_frozen() -> None:
    assert issubclass(MessageError, ValueError)
    m = sample()
    with pytest.raises(AttributeError):
        m.radius = 2.0  # type: ignore[misc]


# -- fuzzing --------------------------------------------------------------------------------------


def decode_or_reject(data: bytes) -> None:
    """Either a MessageError, or an accepted message that re-encodes to exactly these bytes."""
    try:
        m = AgentMessage.from_bytes(data)
    except MessageError as error:
        assert "\n" not in str(error)
        return
    assert m.to_bytes() == data


@given(st.binary(max_size=400))
@settings(max_examples=300)
def test_fuzz_random_bytes(data: bytes) -> None:
    decode_or_reject(data)


@given(st.binary(min_size=HEADER_BYTES - 6, max_size=HEADER_BYTES - 6 + 3 * FLOOD_ENTRY_BYTES + 2))
@settings(max_examples=300)
def test_fuzz_random_bodies_behind_a_valid_prefix(body: bytes) -> None:
    decode_or_reject(MAGIC + struct.pack(">H", SCHEMA_VERSION) + body)


@given(messages(), st.data())
@settings(max_examples=200)
def test_fuzz_single_byte_mutations(m: AgentMessage, data: st.DataObject) -> None:
    raw = bytearray(m.to_bytes())
    position = data.draw(st.integers(0, len(raw) - 1))
    raw[position] = data.draw(st.integers(0, 255).filter(lambda b: b != raw[position]))
    decode_or_reject(bytes(raw))


def test_every_single_byte_mutation_of_one_message() -> None:
    raw = sample().to_bytes()
    for position in range(len(raw)):
        for value in (0x00, 0x7F, 0x80, 0xFF, raw[position] ^ 0x01):
            mutated = raw[:position] + bytes([value]) + raw[position + 1 :]
            decode_or_reject(mutated)

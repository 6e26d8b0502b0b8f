"""AgentMessage: the documented wire layout, bit-exact round trips, and strict validation
(every malformed input raises MessageError naming the problem, never another exception)."""

from __future__ import annotations

import itertools
import math
import struct
import timeit

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anchorcov.agent import messages as messages_module
from anchorcov.agent.messages import (
    FLOOD_ENTRY_BYTES,
    HEADER_BYTES,
    MAGIC,
    MAX_COORDINATE,
    MAX_FLOOD,
    MAX_FLOOD_FITTING,
    MAX_MESSAGE_BYTES,
    MAX_RATIO_Y,
    MAX_RATIO_Z,
    MAX_RELAY,
    MAX_RELAY_FITTING,
    MAX_WEIGHT,
    MAX_WEIGHT_SUM,
    RELAY_ENTRY_BYTES,
    SCHEMA_VERSION,
    AgentMessage,
    MessageError,
)

# Offsets of the float64 fields, from the layout table in the module docstring.
RELAY_OFFSET = HEADER_BYTES + 3 * FLOOD_ENTRY_BYTES  # sample() has three flood entries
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
    "relay[0].ox": RELAY_OFFSET + 8,
    "relay[0].oy": RELAY_OFFSET + 16,
    "relay[1].ox": RELAY_OFFSET + RELAY_ENTRY_BYTES + 8,
}
COUNT_OFFSET = 106
RELAY_COUNT_OFFSET = 110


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
        "relay": ((1, 10, 0.5, -0.5), (4, 12, -3.0, 2.0)),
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


coordinates = st.floats(-MAX_COORDINATE, MAX_COORDINATE)
radii = st.floats(min_value=5e-324, max_value=MAX_COORDINATE)
weights = st.floats(min_value=5e-324, max_value=MAX_WEIGHT)
ratios = st.floats(-MAX_RATIO_Y, MAX_RATIO_Y)
angles = st.floats(min_value=-math.pi, max_value=math.pi)
u32 = st.integers(0, 2**32 - 1)
u16 = st.integers(0, 2**16 - 1)


@st.composite
def messages(draw: st.DrawFn) -> AgentMessage:
    step = draw(u32)
    table = draw(st.dictionaries(u32, st.tuples(radii, angles, weights), max_size=12))
    relay = draw(
        st.dictionaries(u32, st.tuples(st.integers(0, step), coordinates, coordinates), max_size=12)
    )
    return AgentMessage(
        robot_id=draw(u32),
        step=step,
        round=draw(u16),
        anchor_offset=(draw(coordinates), draw(coordinates)),
        radius=draw(radii),
        angle=draw(angles),
        weight=draw(weights),
        resultant=draw(st.floats(0.0, 1.0)),
        degree=draw(u16),
        weight_sum=draw(st.floats(0.0, MAX_WEIGHT_SUM)),
        ratio_y=(draw(ratios), draw(ratios), draw(ratios)),
        ratio_z=draw(st.floats(0.0, MAX_RATIO_Z)),
        flood=tuple((k, *table[k]) for k in sorted(table)),
        relay=tuple((k, *relay[k]) for k in sorted(relay)),
    )


# -- layout and round trips -----------------------------------------------------------------------


def test_layout_matches_documentation() -> None:
    m = sample()
    data = m.to_bytes()
    assert HEADER_BYTES == 114 and FLOOD_ENTRY_BYTES == 28 and RELAY_ENTRY_BYTES == 24
    assert len(data) == HEADER_BYTES + 3 * FLOOD_ENTRY_BYTES + 2 * RELAY_ENTRY_BYTES
    assert data[:4] == MAGIC == b"AOCM"
    assert struct.unpack(">H", data[4:6]) == (SCHEMA_VERSION,) == (1,)
    assert struct.unpack(">IIH", data[6:16]) == (7, 12, 3)
    assert struct.unpack(">H", data[64:66]) == (2,)
    assert struct.unpack(">I", data[COUNT_OFFSET : COUNT_OFFSET + 4]) == (3,)
    assert struct.unpack(">I", data[RELAY_COUNT_OFFSET : RELAY_COUNT_OFFSET + 4]) == (2,)
    for name, offset in FLOAT_OFFSETS.items():
        (value,) = struct.unpack(">d", data[offset : offset + 8])
        if name.startswith("flood"):
            assert value == m.flood[0][{"radius": 1, "angle": 2, "weight": 3}[name[9:]]]
        elif name.startswith("relay"):
            assert value == m.relay[int(name[6])][{"ox": 2, "oy": 3}[name[9:]]]
        elif "[" in name:
            assert value == getattr(m, name[:-3])[int(name[-2])]
        else:
            assert value == getattr(m, name)
    assert struct.unpack(">I", data[HEADER_BYTES : HEADER_BYTES + 4]) == (2,)
    # relay entries follow the flood table: uint32 id, uint32 step, then the two coordinates
    assert struct.unpack(">IIdd", data[RELAY_OFFSET : RELAY_OFFSET + 24]) == m.relay[0]
    assert struct.unpack(">IIdd", data[RELAY_OFFSET + 24 :]) == m.relay[1] == (4, 12, -3.0, 2.0)
    assert MAX_FLOOD_FITTING == (MAX_MESSAGE_BYTES - HEADER_BYTES) // FLOOD_ENTRY_BYTES == 2336
    assert MAX_RELAY_FITTING == (MAX_MESSAGE_BYTES - HEADER_BYTES) // RELAY_ENTRY_BYTES == 2725
    assert (MAX_FLOOD, MAX_RELAY, MAX_MESSAGE_BYTES) == (4096, 4096, 65536)


def test_physical_bounds() -> None:
    assert MAX_COORDINATE == 1e6 and MAX_WEIGHT == 1e12
    assert MAX_WEIGHT_SUM == MAX_WEIGHT * 2**16 == MAX_RATIO_Z
    assert MAX_RATIO_Y == MAX_WEIGHT * MAX_COORDINATE * 2**16
    # the products the consensus forms from bounded values stay far inside float64
    assert math.isfinite(MAX_RATIO_Y * 2**16) and MAX_RATIO_Y < 1e23
    names = set(messages_module.__all__)
    assert {"MAX_COORDINATE", "MAX_WEIGHT", "MAX_WEIGHT_SUM", "MAX_RATIO_Y", "MAX_RATIO_Z"} <= names
    assert {"MAX_RELAY", "MAX_RELAY_FITTING", "RELAY_ENTRY_BYTES", "RelayEntry"} <= names


def test_defaults_and_normalisation() -> None:
    m = AgentMessage(robot_id=1, step=0, round=0, anchor_offset=[1, 2], radius=2, angle=0, weight=1)
    assert m.schema == AgentMessage.SCHEMA_VERSION == SCHEMA_VERSION
    assert m.anchor_offset == (1.0, 2.0) and type(m.anchor_offset[0]) is float
    assert type(m.radius) is float
    assert (m.resultant, m.degree, m.weight_sum, m.ratio_y, m.ratio_z, m.flood, m.relay) == (
        1.0,
        0,
        0.0,
        (0.0, 0.0, 0.0),
        0.0,
        (),
        (),
    )
    assert AgentMessage.from_bytes(m.to_bytes()) == m
    assert len(m.to_bytes()) == HEADER_BYTES
    listed = sample(relay=[[1, 10, 1, -2], (4, 12, 0.5, 0)])
    assert listed.relay == ((1, 10, 1.0, -2.0), (4, 12, 0.5, 0.0))
    assert type(listed.relay[0]) is tuple and type(listed.relay[0][2]) is float


@given(messages())
@settings(max_examples=150)
def test_round_trip_is_bit_exact(m: AgentMessage) -> None:
    data = m.to_bytes()
    back = AgentMessage.from_bytes(data)
    assert back == m
    assert back.to_bytes() == data
    # == treats 0.0 and -0.0 alike; the bytes above do not, nor does this
    for a, b in zip(
        (*back.anchor_offset, back.radius, back.angle, *back.ratio_y, *(e[2] for e in back.relay)),
        (*m.anchor_offset, m.radius, m.angle, *m.ratio_y, *(e[2] for e in m.relay)),
        strict=True,
    ):
        assert math.copysign(1.0, a) == math.copysign(1.0, b)


def test_round_trip_keeps_signed_zero_and_extremes() -> None:
    m = sample(
        anchor_offset=(-0.0, 5e-324),
        angle=-math.pi,
        ratio_y=(-0.0, MAX_RATIO_Y, -MAX_RATIO_Y),
        relay=((0, 0, -0.0, -MAX_COORDINATE), (2**32 - 1, 12, MAX_COORDINATE, 5e-324)),
    )
    back = AgentMessage.from_bytes(m.to_bytes())
    assert back.to_bytes() == m.to_bytes()
    assert math.copysign(1.0, back.anchor_offset[0]) == -1.0
    assert math.copysign(1.0, back.relay[0][2]) == -1.0
    assert back.angle == -math.pi


def test_values_at_the_bounds_are_accepted() -> None:
    m = sample(
        anchor_offset=(MAX_COORDINATE, -MAX_COORDINATE),
        radius=MAX_COORDINATE,
        weight=MAX_WEIGHT,
        weight_sum=MAX_WEIGHT_SUM,
        ratio_y=(MAX_RATIO_Y, -MAX_RATIO_Y, 0.0),
        ratio_z=MAX_RATIO_Z,
        flood=((0, MAX_COORDINATE, math.pi, MAX_WEIGHT),),
        relay=((3, 12, -MAX_COORDINATE, MAX_COORDINATE),),
    )
    assert AgentMessage.from_bytes(m.to_bytes()) == m


def test_accepts_bytearray_and_memoryview() -> None:
    data = sample().to_bytes()
    assert AgentMessage.from_bytes(bytearray(data)) == sample()
    assert AgentMessage.from_bytes(memoryview(data)) == sample()


def test_largest_tables_that_fit_round_trip() -> None:
    flood = tuple((k, 1.0, 0.0, 1.0) for k in range(MAX_FLOOD_FITTING))
    m = sample(flood=flood, relay=())
    data = m.to_bytes()
    assert len(data) <= MAX_MESSAGE_BYTES
    assert AgentMessage.from_bytes(data) == m
    relay = tuple((k, 12, 1.0, -1.0) for k in range(MAX_RELAY_FITTING))
    m = sample(flood=(), relay=relay)
    data = m.to_bytes()
    assert len(data) <= MAX_MESSAGE_BYTES
    assert AgentMessage.from_bytes(data) == m
    # both tables together: what is left after 1000 flood entries
    left = (MAX_MESSAGE_BYTES - HEADER_BYTES - 1000 * FLOOD_ENTRY_BYTES) // RELAY_ENTRY_BYTES
    m = sample(flood=flood[:1000], relay=relay[:left])
    assert len(m.to_bytes()) <= MAX_MESSAGE_BYTES
    assert AgentMessage.from_bytes(m.to_bytes()) == m


def test_a_robots_round_message_takes_the_fast_path() -> None:
    """What the robots send every round (a relay table, no flood) decodes without the per-field
    checks, and stays cheap: the time budget is ~100 µs for 50 relay entries (well under on a
    workstation; asserted loosely here so a loaded machine does not fail it)."""
    relay = tuple((k, 100 - k % 7, 0.5 * k, -0.25 * k) for k in range(50))
    m = sample(step=100, flood=(), relay=relay)
    back = AgentMessage.from_bytes(m.to_bytes())
    assert back == m
    assert messages_module._is_canonical(back)
    assert messages_module._relay_entries_ok(back.relay, back.step)
    data = m.to_bytes()
    best = min(timeit.repeat(lambda: AgentMessage.from_bytes(data), number=200, repeat=5)) / 200
    assert best < 1e-3, f"{best * 1e6:.0f} µs per decode"


# -- malformed bytes ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("cut", "words"),
    [
        (0, ("too short",)),
        (3, ("too short",)),
        (6, ("too short", "header")),
        (HEADER_BYTES - 1, ("too short", "header")),
        (HEADER_BYTES, ("flood count 3", "relay count 2", "too short")),
        (RELAY_OFFSET, ("relay count 2", "too short")),
        (-1, ("flood count", "too short")),
    ],
)
def test_truncated(cut: int, words: tuple[str, ...]) -> None:
    assert_rejected(sample().to_bytes()[:cut], *words)


def test_extended() -> None:
    assert_rejected(sample().to_bytes() + b"\x00", "flood count", "too long")
    assert_rejected(sample(flood=()).to_bytes() + bytes(FLOOD_ENTRY_BYTES - 1), "too long")
    assert_rejected(sample(relay=()).to_bytes() + bytes(RELAY_ENTRY_BYTES), "relay count 0")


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


BEYOND_COORDINATE = math.nextafter(MAX_COORDINATE, math.inf)
BEYOND_WEIGHT = math.nextafter(MAX_WEIGHT, math.inf)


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
        ("radius", BEYOND_COORDINATE, ("AgentMessage.radius", "MAX_COORDINATE = 1e+06")),
        ("weight", BEYOND_WEIGHT, ("AgentMessage.weight", "MAX_WEIGHT = 1e+12")),
        ("weight", 1e300, ("AgentMessage.weight", "MAX_WEIGHT")),
        ("anchor_offset[0]", -BEYOND_COORDINATE, ("AgentMessage.anchor_offset[0]", "MAX_COORD")),
        ("anchor_offset[1]", 1e300, ("AgentMessage.anchor_offset[1]", "MAX_COORDINATE")),
        ("weight_sum", MAX_WEIGHT_SUM * 1.0000001, ("AgentMessage.weight_sum", "MAX_WEIGHT_SUM")),
        ("ratio_y[1]", -MAX_RATIO_Y * 1.0000001, ("AgentMessage.ratio_y[1]", "MAX_RATIO_Y")),
        ("ratio_z", MAX_RATIO_Z * 2, ("AgentMessage.ratio_z", "MAX_RATIO_Z")),
        ("resultant", 1.0000000000000002, ("AgentMessage.resultant", "[0, 1]")),
        ("resultant", -0.5, ("AgentMessage.resultant", "[0, 1]")),
        ("weight_sum", -1.0, ("AgentMessage.weight_sum", ">= 0")),
        ("ratio_z", -1e-300, ("AgentMessage.ratio_z", ">= 0")),
        ("flood[0].radius", 0.0, ("AgentMessage.flood[0].radius", "> 0")),
        ("flood[0].weight", -3.0, ("AgentMessage.flood[0].weight", "> 0")),
        ("flood[0].angle", 7.0, ("AgentMessage.flood[0].angle", "[-pi, pi]")),
        ("flood[0].radius", 1e300, ("AgentMessage.flood[0].radius", "MAX_COORDINATE")),
        ("flood[0].weight", 1e300, ("AgentMessage.flood[0].weight", "MAX_WEIGHT")),
        ("relay[0].ox", BEYOND_COORDINATE, ("AgentMessage.relay[0].ox", "MAX_COORDINATE")),
        ("relay[0].oy", -1e300, ("AgentMessage.relay[0].oy", "MAX_COORDINATE")),
        ("relay[1].ox", -BEYOND_COORDINATE, ("AgentMessage.relay[1].ox", "MAX_COORDINATE")),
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


def test_duplicate_and_unsorted_relay_ids() -> None:
    data = sample(relay=((1, 10, 0.5, -0.5), (4, 12, -3.0, 2.0), (6, 0, 1.0, 1.0))).to_bytes()
    second = RELAY_OFFSET + RELAY_ENTRY_BYTES
    third = RELAY_OFFSET + 2 * RELAY_ENTRY_BYTES
    assert_rejected(patched(data, second, ">I", 1), "AgentMessage.relay", "duplicate robot_id 1")
    assert_rejected(patched(data, second, ">I", 0), "AgentMessage.relay", "strictly increasing")
    assert_rejected(patched(data, third, ">I", 1), "duplicate robot_id 1", "entries 0 and 2")
    assert_rejected(patched(data, third, ">I", 3), "relay ids must be strictly increasing")


def test_relay_step_must_not_exceed_the_message_step() -> None:
    data = sample().to_bytes()  # message step 12; relay steps 10 and 12
    assert AgentMessage.from_bytes(patched(data, RELAY_OFFSET + 4, ">I", 12)).relay[0][1] == 12
    assert AgentMessage.from_bytes(patched(data, RELAY_OFFSET + 4, ">I", 0)).relay[0][1] == 0
    assert_rejected(patched(data, RELAY_OFFSET + 4, ">I", 13), "AgentMessage.relay[0].step", "12")
    assert_rejected(patched(data, RELAY_OFFSET + 4, ">I", 2**32 - 1), "relay[0].step", "<=")
    # lowering the message's own step below an entry's is caught as well
    assert_rejected(patched(data, 10, ">I", 11), "AgentMessage.relay[1].step", "11")


def test_flood_and_relay_count_mismatch_and_limits() -> None:
    data = sample().to_bytes()
    assert_rejected(patched(data, COUNT_OFFSET, ">I", 2), "flood count 2", "too long")
    assert_rejected(patched(data, COUNT_OFFSET, ">I", 4), "flood count 4", "too short")
    assert_rejected(patched(data, COUNT_OFFSET, ">I", MAX_FLOOD + 1), "MAX_FLOOD")
    assert_rejected(patched(data, COUNT_OFFSET, ">I", 2**32 - 1), "MAX_FLOOD")
    assert_rejected(patched(data, RELAY_COUNT_OFFSET, ">I", 1), "relay count 1", "too long")
    assert_rejected(patched(data, RELAY_COUNT_OFFSET, ">I", 3), "relay count 3", "too short")
    assert_rejected(patched(data, RELAY_COUNT_OFFSET, ">I", MAX_RELAY + 1), "MAX_RELAY")
    assert_rejected(patched(data, RELAY_COUNT_OFFSET, ">I", 2**32 - 1), "MAX_RELAY")
    # a flood count one higher swallows 28 of the relay bytes: the sizes no longer add up
    assert_rejected(patched(data, COUNT_OFFSET, ">I", 4), "relay count 2")


def test_oversize() -> None:
    assert_rejected(bytes(MAX_MESSAGE_BYTES + 1), "oversize", str(MAX_MESSAGE_BYTES))
    data = sample(flood=(), relay=()).to_bytes()
    count = MAX_FLOOD_FITTING + 1
    body = b"".join(struct.pack(">Iddd", k, 1.0, 0.0, 1.0) for k in range(count))
    error = assert_rejected(patched(data, COUNT_OFFSET, ">I", count) + body, "oversize")
    assert "flood table" in str(error)


def test_oversize_from_the_relay_table() -> None:
    data = sample(flood=(), relay=()).to_bytes()
    # the relay table alone
    count = MAX_RELAY_FITTING + 1
    body = b"".join(struct.pack(">IIdd", k, 0, 1.0, 0.0) for k in range(count))
    error = assert_rejected(patched(data, RELAY_COUNT_OFFSET, ">I", count) + body, "oversize")
    assert f"relay table ({count} entries" in str(error)
    # flood and relay tables that fit one by one but not together
    flood = b"".join(struct.pack(">Iddd", k, 1.0, 0.0, 1.0) for k in range(2000))
    relay = b"".join(struct.pack(">IIdd", k, 0, 1.0, 0.0) for k in range(500))
    head = patched(patched(data, COUNT_OFFSET, ">I", 2000), RELAY_COUNT_OFFSET, ">I", 500)
    assert HEADER_BYTES + len(flood) <= MAX_MESSAGE_BYTES
    assert HEADER_BYTES + len(relay) <= MAX_MESSAGE_BYTES
    error = assert_rejected(head + flood + relay, "oversize", "relay table (500 entries")
    # counts that claim an oversize message in a short byte string: oversize, not a mismatch
    error = assert_rejected(head, "oversize", "relay count 500", "relay table")
    assert "too short" not in str(error)
    error = assert_rejected(patched(data, COUNT_OFFSET, ">I", MAX_FLOOD), "oversize")
    assert "flood table (4096 entries) alone" in str(error)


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
        ({"flood": ((1, 2e6, 0.0, 1.0),)}, ("AgentMessage.flood[0].radius", "MAX_COORDINATE")),
        ({"flood": ((1, 1.0, 0.0, 2e12),)}, ("AgentMessage.flood[0].weight", "MAX_WEIGHT")),
        ({"anchor_offset": (2e6, 0.0)}, ("AgentMessage.anchor_offset[0]", "MAX_COORDINATE")),
        ({"radius": 10**7}, ("AgentMessage.radius", "MAX_COORDINATE = 1e+06")),
        ({"weight": 10**13}, ("AgentMessage.weight", "MAX_WEIGHT = 1e+12")),
        ({"weight_sum": 1e17}, ("AgentMessage.weight_sum", "MAX_WEIGHT_SUM = 6.5536e+16")),
        ({"ratio_y": (1e23, 0.0, 0.0)}, ("AgentMessage.ratio_y[0]", "MAX_RATIO_Y = 6.5536e+22")),
        ({"ratio_z": 1e17}, ("AgentMessage.ratio_z", "MAX_RATIO_Z")),
        ({"relay": 5}, ("AgentMessage.relay", "sequence", "(robot_id, step, ox, oy)")),
        ({"relay": "ab"}, ("AgentMessage.relay", "sequence")),
        ({"relay": ((1, 0, 0.0),)}, ("AgentMessage.relay[0]", "4 components")),
        ({"relay": ((1, 0, 0.0, 0.0), (1, 0, 1.0, 1.0))}, ("relay", "duplicate robot_id 1")),
        ({"relay": ((3, 0, 0.0, 0.0), (1, 0, 1.0, 1.0))}, ("relay", "strictly increasing")),
        ({"relay": ((-1, 0, 0.0, 0.0),)}, ("AgentMessage.relay[0].robot_id", "[0, 2**32)")),
        ({"relay": ((2**32, 0, 0.0, 0.0),)}, ("AgentMessage.relay[0].robot_id", "[0, 2**32)")),
        ({"relay": ((True, 0, 0.0, 0.0),)}, ("AgentMessage.relay[0].robot_id", "integer")),
        ({"relay": ((1, -1, 0.0, 0.0),)}, ("AgentMessage.relay[0].step", "[0, 2**32)")),
        ({"relay": ((1, 13, 0.0, 0.0),)}, ("AgentMessage.relay[0].step", "<= the message step 12")),
        ({"relay": ((1, 1.0, 0.0, 0.0),)}, ("AgentMessage.relay[0].step", "integer")),
        ({"relay": ((1, 0, math.nan, 0.0),)}, ("AgentMessage.relay[0].ox", "finite")),
        ({"relay": ((1, 0, 0.0, -math.inf),)}, ("AgentMessage.relay[0].oy", "finite")),
        ({"relay": ((1, 0, 0.0, 1e6 + 1),)}, ("AgentMessage.relay[0].oy", "MAX_COORDINATE")),
        ({"relay": ((1, 0, "0", 0.0),)}, ("AgentMessage.relay[0].ox", "real number")),
        ({"relay": ((1, 0, 0, 0), (2, 0, 0.0, math.nan))}, ("AgentMessage.relay[1].oy",)),
    ],
)
def test_construction_validates(overrides: dict[str, object], words: tuple[str, ...]) -> None:
    with pytest.raises(MessageError) as info:
        sample(**overrides)
    text = str(info.value)
    assert "\n" not in text
    for word in words:
        assert word in text, (word, text)


def test_construction_rejects_oversize_tables() -> None:
    with pytest.raises(MessageError, match=r"AgentMessage\.flood .*oversize"):
        sample(flood=tuple((k, 1.0, 0.0, 1.0) for k in range(MAX_FLOOD_FITTING + 1)), relay=())
    with pytest.raises(MessageError, match="MAX_FLOOD"):
        sample(flood=tuple((k, 1.0, 0.0, 1.0) for k in range(MAX_FLOOD + 1)))
    with pytest.raises(MessageError, match=r"AgentMessage\.relay .*oversize"):
        sample(flood=(), relay=tuple((k, 0, 1.0, 1.0) for k in range(MAX_RELAY_FITTING + 1)))
    with pytest.raises(MessageError, match="MAX_RELAY = 4096"):
        sample(flood=(), relay=tuple((k, 0, 1.0, 1.0) for k in range(MAX_RELAY + 1)))
    # each table fits alone; together they do not, and the relay table is named
    flood = tuple((k, 1.0, 0.0, 1.0) for k in range(2000))
    relay = tuple((k, 0, 1.0, 1.0) for k in range(500))
    pattern = r"AgentMessage\.relay has 500 entries.*2000 flood.*oversize"
    with pytest.raises(MessageError, match=pattern):
        sample(flood=flood, relay=relay)


def test_message_error_is_a_value_error_and_message_is_frozen() -> None:
    assert issubclass(MessageError, ValueError)
    m = sample()
    with pytest.raises(AttributeError):
        m.radius = 2.0  # type: ignore[misc]


@st.composite
def relay_tables(draw: st.DrawFn) -> tuple[int, tuple[tuple[int, int, float, float], ...]]:
    """A message step and a relay table of exact-typed entries, valid or not: values are drawn
    around every bound (ids out of order, steps past the message step, NaN, ±inf, |x| > 1e6)."""
    step = draw(st.integers(0, 20))
    near = st.sampled_from([MAX_COORDINATE, BEYOND_COORDINATE, math.inf, math.nan, 0.0, -0.0])
    coordinate = st.one_of(coordinates, near, near.map(lambda x: -x))
    entry = st.tuples(st.integers(-1, 8), st.integers(-1, 22), coordinate, coordinate)
    return step, tuple(draw(st.lists(entry, max_size=6)))


@given(relay_tables())
@settings(max_examples=300)
def test_relay_fast_path_accepts_exactly_the_valid_tables(case: tuple[int, tuple]) -> None:
    step, relay = case
    valid = all(0 <= e[0] < 2**32 and 0 <= e[1] <= step for e in relay) and all(
        math.isfinite(x) and abs(x) <= MAX_COORDINATE for e in relay for x in e[2:]
    )
    ids = [e[0] for e in relay]
    valid = valid and all(a < b for a, b in itertools.pairwise(ids))
    assert messages_module._relay_entries_ok(relay, step) == valid
    try:
        m = sample(step=step, relay=relay)
    except MessageError as error:
        assert not valid and "\n" not in str(error) and "AgentMessage.relay" in str(error)
    else:
        assert valid and m.relay == relay
        # the full checks (list input skips the fast path) accept the same table
        assert sample(step=step, relay=[list(e) for e in relay]) == m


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


@given(
    st.integers(0, 3),
    st.integers(0, 3),
    st.binary(min_size=HEADER_BYTES - 14, max_size=HEADER_BYTES - 14),
    st.binary(max_size=3 * FLOOD_ENTRY_BYTES + 3 * RELAY_ENTRY_BYTES + 2),
)
@settings(max_examples=300)
def test_fuzz_random_tables_behind_a_valid_header(
    flood: int, relay: int, fixed: bytes, tables: bytes
) -> None:
    """Small, plausible counts so the random tables are actually parsed."""
    head = MAGIC + struct.pack(">H", SCHEMA_VERSION) + fixed + struct.pack(">II", flood, relay)
    decode_or_reject(head + tables)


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

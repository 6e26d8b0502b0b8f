"""The runtime wire format: the documented envelope and payload layouts, bit-exact round trips,
HMAC authentication, and strict validation (malformed bytes raise WireError with the right
reason, never another exception)."""

from __future__ import annotations

import hashlib
import hmac
import math
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from anchorcov.agent.messages import MAX_COORDINATE, MAX_MESSAGE_BYTES, AgentMessage
from anchorcov.agent.observation import Command, Observation
from anchorcov.geometry import SE2, GaussianMixture, GridDensity, MovingGaussian, Uniform
from anchorcov.runtime import wire
from anchorcov.runtime.wire import (
    HEADER_BYTES,
    MAGIC,
    MAX_COMPONENTS,
    MAX_ENVELOPE_BYTES,
    MAX_PAYLOAD_BYTES,
    MAX_SIGMA,
    MAX_SPEED,
    REASONS,
    RUNTIME_SCHEMA,
    TAG_BYTES,
    WORLD_ID,
    CmdEnvelope,
    DropCounter,
    ObsEnvelope,
    StateEnvelope,
    TeamKey,
    WireError,
    check_run_id,
    decode,
    encode,
    encode_cmd,
    encode_obs,
    encode_state,
    load_key,
    tag_context,
)

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
KEYS = [None, KEY]

# -- reference packers, written from the layout tables in the module docstring ------------------


def envelope(
    kind: int,
    sender: int,
    step: int,
    round_: int,
    payload: bytes,
    key: bytes | None = None,
    *,
    flags: int | None = None,
    length: int | None = None,
    magic: bytes = b"AOCR",
    schema: int = 2,
) -> bytes:
    """An envelope packed by hand (tagged under ``key`` when given)."""
    if flags is None:
        flags = 0 if key is None else 1
    if length is None:
        length = len(payload)
    body = struct.pack(">4sHBBIIHI", magic, schema, kind, flags, sender, step, round_, length)
    body += payload
    if key is not None:
        body += reference_tag(key, body)
    return body


def reference_tag(key: bytes, body: bytes, team: bytes = b"", run_id: bytes = b"") -> bytes:
    """The tag as the module docstring and docs/runtime.md spell it out, byte by byte."""
    context = b"AOCR-ctx" + struct.pack(">H", len(team)) + team
    context += struct.pack(">H", len(run_id)) + run_id
    return hmac.new(key, context + body, hashlib.sha256).digest()


def retag(data: bytes, key: bytes) -> bytes:
    """``data`` (tagged) with its tag recomputed: for edits below the tag check."""
    return data[:-TAG_BYTES] + reference_tag(key, data[:-TAG_BYTES])


MIXTURE_ROWS = [
    (0.3, 0.2, 0.1, 0.02, 0.05, 1.0),
    (-1.0, 0.5, 0.2, -0.01, 0.3, 0.5),
]


def obs_payload(
    robot_id: int = 4,
    time: float = 0.35,
    pose: tuple[float, float, float] = (1.0, -2.0, 0.5),
    anchor: tuple[float, float] = (0.25, -0.75),
    anchor_sigma: float = 0.05,
    heading: float = -1.25,
    heading_sigma: float = 0.01,
    neighbours: tuple[int, ...] = (1, 3, 9),
    density_kind: int = 1,
    rows: list[tuple[float, ...]] | None = None,
    count: int | None = None,
) -> bytes:
    rows = MIXTURE_ROWS if rows is None else rows
    out = struct.pack(
        ">I9dH",
        robot_id,
        time,
        *pose,
        *anchor,
        anchor_sigma,
        heading,
        heading_sigma,
        len(neighbours),
    )
    out += struct.pack(f">{len(neighbours)}I", *neighbours) + struct.pack(">B", density_kind)
    if density_kind == 1:
        out += struct.pack(">H", len(rows) if count is None else count)
        out += b"".join(struct.pack(">6d", *row) for row in rows)
    return out


def cmd_payload(
    vx: float = 0.1,
    vy: float = -0.2,
    omega: float = 0.3,
    radius: float = 1.5,
    angle: float = -0.4,
    converged: int = 1,
    rounds: int = 12,
    centre: tuple[float, float] = (0.75, -2.5),
) -> bytes:
    return struct.pack(">5dBH2d", vx, vy, omega, radius, angle, converged, rounds, *centre)


# Offsets of the float64 fields inside the payloads (layout tables in the module docstring).
OBS_FLOATS = {
    "time": 4,
    "pose.x": 12,
    "pose.y": 20,
    "pose.theta": 28,
    "anchor.x": 36,
    "anchor.y": 44,
    "anchor_sigma": 52,
    "heading": 60,
    "heading_sigma": 68,
}
_MIX0 = 78 + 4 * 3 + 1 + 2  # three neighbours, kind byte, K
for _j, _name in enumerate(("mean.x", "mean.y", "cov.xx", "cov.xy", "cov.yy", "weight")):
    OBS_FLOATS[f"component[0].{_name}"] = _MIX0 + 8 * _j
    OBS_FLOATS[f"component[1].{_name}"] = _MIX0 + 48 + 8 * _j
CMD_FLOATS = {
    "vx": 0, "vy": 8, "omega": 16, "radius": 24, "angle": 32, "centre.x": 43, "centre.y": 51,
}  # fmt: skip


# -- samples --------------------------------------------------------------------------------------


def sample_message(robot_id: int = 3, step: int = 7, round_: int = 2) -> AgentMessage:
    return AgentMessage(
        robot_id=robot_id,
        step=step,
        round=round_,
        anchor_offset=(0.5, -1.25),
        radius=2.0,
        angle=0.3,
        weight=400.0,
        resultant=0.99,
        degree=2,
        weight_sum=800.0,
        ratio_y=(1.0, 2.0, 3.0),
        ratio_z=4.0,
        flood=((1, 2.0, 0.1, 100.0), (5, 2.1, -0.2, 50.0)),
        relay=((0, 6, 0.1, 0.2), (8, 7, -3.0, 4.0)),
    )


def sample_mixture() -> GaussianMixture:
    rows = np.array(MIXTURE_ROWS)
    covs = np.stack([[[r[2], r[3]], [r[3], r[4]]] for r in rows])
    return GaussianMixture(rows[:, :2], covs, rows[:, 5])


def sample_observation(density=None) -> Observation:
    return Observation(
        step=7,
        time=0.35,
        pose=SE2(1.0, -2.0, 0.5),
        anchor=np.array([0.25, -0.75]),
        anchor_sigma=0.05,
        heading=-1.25,
        heading_sigma=0.01,
        density=sample_mixture() if density is None else density,
    )


SETTLED = 0x8000_0000_0000_0005


def state_bytes(key: bytes | TeamKey | None = None) -> bytes:
    return encode_state(sample_message(), SETTLED, key)


def obs_bytes(key: bytes | TeamKey | None = None, density=None) -> bytes:
    return encode_obs(sample_observation(density), 4, [9, 1, 3], key)


def cmd_bytes(key: bytes | TeamKey | None = None) -> bytes:
    return encode_cmd(5, 7, Command(0.1, -0.2, 0.3), 1.5, -0.4, True, 12, (0.75, -2.5), key)


def hello_bytes(key: bytes | TeamKey | None = None) -> bytes:
    return wire.encode_hello(3, 0xDEADBEEF12345678, 41, key)


SAMPLES = {"state": state_bytes, "obs": obs_bytes, "cmd": cmd_bytes, "hello": hello_bytes}


def reason(data: bytes, key: bytes | TeamKey | None = None) -> str:
    with pytest.raises(WireError) as info:
        decode(data, key)
    message = str(info.value)
    assert "\n" not in message and message
    assert info.value.reason in REASONS
    return info.value.reason


# -- layout ---------------------------------------------------------------------------------------


def test_envelope_header_and_state_payload_follow_the_documented_layout() -> None:
    data = state_bytes(KEY)
    msg = sample_message().to_bytes()
    length = 8 + len(msg)
    assert struct.unpack_from(">4sHBBIIHI", data) == (MAGIC, 2, 1, 1, 3, 7, 2, length)
    assert HEADER_BYTES == 22 and RUNTIME_SCHEMA == 2 and MAGIC == b"AOCR"
    assert data[22:30] == SETTLED.to_bytes(8, "big")
    assert data[30 : 22 + length] == msg
    assert data[22 + length :] == reference_tag(KEY, data[: 22 + length])
    assert data == envelope(1, 3, 7, 2, SETTLED.to_bytes(8, "big") + msg, KEY)
    assert state_bytes(None) == envelope(1, 3, 7, 2, SETTLED.to_bytes(8, "big") + msg)
    assert MAX_ENVELOPE_BYTES == 65536 + 22 + 32 + 4096


def test_obs_and_cmd_payloads_follow_the_documented_layout() -> None:
    assert obs_bytes() == envelope(2, WORLD_ID, 7, 0, obs_payload())
    assert obs_bytes(KEY) == envelope(2, WORLD_ID, 7, 0, obs_payload(), KEY)
    uniform = obs_payload(density_kind=0)
    assert obs_bytes(density=Uniform()) == envelope(2, WORLD_ID, 7, 0, uniform)
    assert cmd_bytes() == envelope(3, 5, 7, 0, cmd_payload())
    assert cmd_bytes(KEY) == envelope(3, 5, 7, 0, cmd_payload(), KEY)
    assert len(cmd_payload()) == 59


# -- round trips ----------------------------------------------------------------------------------


@pytest.mark.parametrize("key", KEYS)
@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_every_kind_round_trips_bit_for_bit(kind: str, key: bytes | None) -> None:
    data = SAMPLES[kind](key)
    assert encode(decode(data, key), key) == data
    assert encode(decode(bytearray(data), key), key) == data
    assert encode(decode(memoryview(data), key), key) == data


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_tagged_messages_decode_without_a_key(kind: str) -> None:
    tagged, plain = SAMPLES[kind](KEY), SAMPLES[kind](None)
    assert encode(decode(tagged, None), None) == plain
    assert encode(decode(tagged, None), KEY) == tagged


def test_state_envelope_fields() -> None:
    env = decode(state_bytes(KEY), KEY)
    assert isinstance(env, StateEnvelope)
    assert (env.sender, env.step, env.round, env.settled) == (3, 7, 2, SETTLED)
    assert env.message == sample_message()
    for settled in (0, 2**64 - 1):
        data = encode_state(sample_message(), settled, None)
        assert decode(data, None).settled == settled


def test_obs_envelope_rebuilds_the_observation_field_by_field() -> None:
    obs = sample_observation()
    env = decode(encode_obs(obs, 4, (3, 1, 9), KEY), KEY)
    assert isinstance(env, ObsEnvelope)
    assert (env.robot_id, env.step, env.neighbours) == (4, 7, (1, 3, 9))
    back = env.observation()
    assert isinstance(back, Observation)
    assert back.step == obs.step and back.time == obs.time
    assert back.pose == obs.pose and isinstance(back.pose, SE2)
    assert np.array_equal(back.anchor, obs.anchor) and back.anchor.dtype == np.float64
    assert back.anchor_sigma == obs.anchor_sigma
    assert back.heading == obs.heading and back.heading_sigma == obs.heading_sigma
    d, ref = back.density, obs.density
    assert isinstance(d, GaussianMixture)
    assert d.means.tobytes() == ref.means.tobytes()
    assert d.covs.tobytes() == ref.covs.tobytes()
    assert d.weights.tobytes() == ref.weights.tobytes()
    assert encode_obs(back, 4, env.neighbours, KEY) == encode_obs(obs, 4, (1, 3, 9), KEY)


def test_transformed_mixture_and_uniform_round_trip() -> None:
    mixture = sample_mixture().transformed(SE2(0.3, -0.2, 2.5))
    env = decode(obs_bytes(density=mixture), None)
    assert env.density.covs.tobytes() == mixture.covs.tobytes()
    assert env.density.means.tobytes() == mixture.means.tobytes()
    env = decode(obs_bytes(density=Uniform()), None)
    assert isinstance(env.density, Uniform) and env.density.level == 1.0
    assert env.neighbours == (1, 3, 9)


def test_obs_with_no_neighbours_and_boundary_values_round_trips() -> None:
    rows = [(MAX_COORDINATE, -MAX_COORDINATE, 1e-3, 0.0, 1e12, 1e12)] * MAX_COMPONENTS
    payload = obs_payload(
        time=0.0,
        pose=(-0.0, MAX_COORDINATE, math.pi),
        anchor=(-MAX_COORDINATE, 0.0),
        anchor_sigma=MAX_SIGMA,
        heading=-math.pi,
        heading_sigma=0.0,
        neighbours=(),
        rows=rows,
    )
    data = envelope(2, WORLD_ID, 2**32 - 1, 0, payload, KEY)
    env = decode(data, KEY)
    assert env.neighbours == () and env.pose[2] == math.pi
    assert math.copysign(1.0, env.pose[0]) == -1.0
    assert encode(env, KEY) == data


def test_cmd_envelope_fields() -> None:
    env = decode(cmd_bytes(KEY), KEY)
    assert isinstance(env, CmdEnvelope)
    assert env.command == Command(0.1, -0.2, 0.3)
    assert (env.sender, env.step, env.radius, env.angle) == (5, 7, 1.5, -0.4)
    assert env.converged is True and env.rounds == 12 and env.centre == (0.75, -2.5)
    edge = (-MAX_COORDINATE, -0.0)
    data = encode_cmd(
        0, 0, Command(-MAX_SPEED, MAX_SPEED, 0.0), 1e-9, math.pi, 0, 65535, edge, None
    )
    env = decode(data, None)
    assert env.converged is False and env.rounds == 65535 and env.centre == edge
    assert math.copysign(1.0, env.centre[1]) == -1.0  # carried verbatim
    assert encode(env, None) == data
    # A centre given as an array (the agent's) encodes as its two floats.
    assert encode_cmd(0, 0, Command(-MAX_SPEED, MAX_SPEED, 0.0), 1e-9, math.pi, 0, 65535,
                      np.array(edge), None) == data  # fmt: skip


@pytest.mark.parametrize(
    ("centre", "words"),
    [((1.0,), "2 components"), ((1.0, 2.0, 3.0), "2 components"), ("ab", "2 real numbers")],
)
def test_a_cmd_centre_must_be_two_numbers(centre: object, words: str) -> None:
    with pytest.raises(WireError, match=words) as info:
        encode_cmd(5, 7, Command(0.0, 0.0, 0.0), 1.0, 0.0, False, 1, centre, None)  # type: ignore[arg-type]
    assert info.value.reason == "field" and "cmd.centre" in str(info.value)


# -- malformed bytes ------------------------------------------------------------------------------


@given(st.binary(max_size=400))
def test_random_bytes_raise_only_wire_errors(data: bytes) -> None:
    for key in KEYS:
        with pytest.raises(WireError):
            decode(data, key)


@given(
    st.sampled_from([1, 2, 3]),
    st.sampled_from([0, WORLD_ID, 3]),
    st.integers(0, 3),
    st.binary(max_size=300),
)
def test_random_payloads_raise_only_wire_errors(kind, sender, round_, payload) -> None:
    data = envelope(kind, sender, 7, round_, payload)
    try:
        env = decode(data, None)
    except WireError:
        return
    assert encode(env, None) == data  # whatever is accepted is canonical


@given(st.sampled_from(sorted(SAMPLES)), st.data())
def test_mutated_messages_are_rejected_or_canonical(kind: str, data: st.DataObject) -> None:
    blob = bytearray(SAMPLES[kind](None))
    for _ in range(data.draw(st.integers(1, 4))):
        at = data.draw(st.integers(HEADER_BYTES, len(blob) - 1))
        blob[at] = data.draw(st.integers(0, 255))
    try:
        env = decode(bytes(blob), None)
    except WireError:
        return
    assert encode(env, None) == bytes(blob)


@pytest.mark.parametrize("key", KEYS)
@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_every_truncation_is_rejected_as_truncated(kind: str, key: bytes | None) -> None:
    data = SAMPLES[kind](key)
    for cut in range(len(data)):
        assert reason(data[:cut], key) == "truncated", cut


def test_wrong_magic_schema_kind_and_flags() -> None:
    payload = cmd_payload()
    assert reason(envelope(3, 5, 7, 0, payload, magic=b"AOCM")) == "magic"
    assert reason(b"X") == "magic"
    # Schema 1 is the cmd without the workspace centre (an older process), 3 one to come.
    for schema in (1, 3):
        assert reason(envelope(3, 5, 7, 0, payload, schema=schema)) == "schema"
        assert reason(envelope(3, 5, 7, 0, payload, schema=schema)[:10]) == "schema"
    for kind in (0, 5, 255):
        assert reason(envelope(kind, 5, 7, 0, payload)) == "kind"
    for flags in (0x02, 0x80, 0xFF):
        assert reason(envelope(3, 5, 7, 0, payload, flags=flags)) == "flags"


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_length_field_mismatch(kind: str) -> None:
    data = SAMPLES[kind](None)
    (length,) = struct.unpack_from(">I", data, 18)
    longer = data[:18] + struct.pack(">I", length + 1) + data[22:]
    shorter = data[:18] + struct.pack(">I", length - 1) + data[22:]
    assert reason(longer) == "truncated"
    assert reason(shorter) == "length"
    assert reason(data + b"\x00") == "length"
    # Flags say "tagged" but no tag follows / flags say "untagged" but one does.
    assert reason(data[:7] + b"\x01" + data[8:]) == "truncated"
    tagged = SAMPLES[kind](KEY)
    assert reason(tagged[:7] + b"\x00" + tagged[8:]) == "length"


def test_payload_counts_that_disagree_with_the_length() -> None:
    assert reason(envelope(3, 5, 7, 0, cmd_payload()[:-1])) == "length"
    assert reason(envelope(3, 5, 7, 0, cmd_payload() + b"\x00")) == "length"
    assert reason(envelope(1, 3, 7, 2, b"\x00" * 7)) == "length"
    full = obs_payload()
    assert reason(envelope(2, WORLD_ID, 7, 0, full[:-1])) == "length"
    assert reason(envelope(2, WORLD_ID, 7, 0, full + b"\x00")) == "length"
    assert reason(envelope(2, WORLD_ID, 7, 0, full[:78])) == "length"
    uniform = obs_payload(density_kind=0)
    assert reason(envelope(2, WORLD_ID, 7, 0, uniform + b"\x00")) == "length"
    assert reason(envelope(2, WORLD_ID, 7, 0, obs_payload(count=3))) == "length"
    many = obs_payload(neighbours=(), density_kind=0)
    forged = many[:76] + struct.pack(">H", 65535) + many[78:]
    assert reason(envelope(2, WORLD_ID, 7, 0, forged)) == "length"


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", sorted(OBS_FLOATS))
def test_non_finite_obs_floats_are_rejected(field: str, bad: float) -> None:
    payload = bytearray(obs_payload())
    struct.pack_into(">d", payload, OBS_FLOATS[field], bad)
    data = envelope(2, WORLD_ID, 7, 0, bytes(payload), KEY)
    assert reason(data, KEY) == "field"
    with pytest.raises(WireError) as info:
        decode(data, KEY)
    assert field.split(".")[-1] in str(info.value)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", sorted(CMD_FLOATS))
def test_non_finite_cmd_floats_are_rejected(field: str, bad: float) -> None:
    payload = bytearray(cmd_payload())
    struct.pack_into(">d", payload, CMD_FLOATS[field], bad)
    assert reason(envelope(3, 5, 7, 0, bytes(payload))) == "field"
    values = {"vx": 0.1, "vy": 0.0, "omega": 0.0, "radius": 1.0, "angle": 0.0, field: bad}
    values.setdefault("centre.x", 0.0)
    values.setdefault("centre.y", 0.0)
    with pytest.raises(WireError, match=rf"cmd\.{field}"):
        encode_cmd(
            5,
            7,
            Command(values["vx"], values["vy"], values["omega"]),
            values["radius"],
            values["angle"],
            False,
            1,
            (values["centre.x"], values["centre.y"]),
            None,
        )


def test_non_finite_agent_message_float_is_rejected() -> None:
    data = bytearray(state_bytes(None))
    struct.pack_into(">d", data, 22 + 8 + 32, math.nan)  # AgentMessage.radius
    assert reason(bytes(data)) == "message"
    tagged = bytearray(state_bytes(KEY))
    struct.pack_into(">d", tagged, 22 + 8 + 32, math.inf)
    assert reason(retag(bytes(tagged), KEY), KEY) == "message"


OBS_OUT_OF_RANGE = {
    "time": [dict(time=-1e-9)],
    "pose.x": [dict(pose=(MAX_COORDINATE * 1.0000001, 0.0, 0.0))],
    "pose.y": [dict(pose=(0.0, -2e6, 0.0))],
    "pose.theta": [dict(pose=(0.0, 0.0, 3.2)), dict(pose=(0.0, 0.0, -math.pi - 1e-15))],
    "anchor.x": [dict(anchor=(1.5e6, 0.0))],
    "anchor.y": [dict(anchor=(0.0, -1.5e6))],
    "anchor_sigma": [dict(anchor_sigma=-1e-3), dict(anchor_sigma=MAX_SIGMA * 2)],
    "heading": [dict(heading=-3.2), dict(heading=2 * math.pi)],
    "heading_sigma": [dict(heading_sigma=-0.0 - 1e-300), dict(heading_sigma=1e7)],
    "mean": [dict(rows=[(2e6, 0.0, 1.0, 0.0, 1.0, 1.0)])],
    "cov.xx": [dict(rows=[(0.0, 0.0, 0.0, 0.0, 1.0, 1.0)]), dict(rows=[(0, 0, -1, 0, 1, 1)])],
    "cov.yy": [dict(rows=[(0.0, 0.0, 1.0, 0.0, 0.0, 1.0)]), dict(rows=[(0, 0, 1, 0, 2e12, 1)])],
    "positive definite": [
        dict(rows=[(0.0, 0.0, 1.0, 1.0, 1.0, 1.0)]),
        dict(rows=[(0.0, 0.0, 1.0, -2.0, 1.0, 1.0)]),
    ],
    "weight": [
        dict(rows=[(0.0, 0.0, 1.0, 0.0, 1.0, 0.0)]),
        dict(rows=[(0.0, 0.0, 1.0, 0.0, 1.0, -1.0)]),
        dict(rows=[(0.0, 0.0, 1.0, 0.0, 1.0, 1e13)]),
    ],
    "component count": [dict(rows=[]), dict(rows=[(0, 0, 1, 0, 1, 1)] * (MAX_COMPONENTS + 1))],
    "density kind": [dict(density_kind=2, rows=[]), dict(density_kind=255)],
    "increasing": [dict(neighbours=(3, 1)), dict(neighbours=(1, 9, 3))],
    "repeat": [dict(neighbours=(1, 1)), dict(neighbours=(1, 3, 3))],
    "recipient": [dict(neighbours=(4,)), dict(neighbours=(1, 4, 9))],
    "neighbours[": [dict(neighbours=(1, WORLD_ID))],
    "robot_id": [dict(robot_id=WORLD_ID)],
}


@pytest.mark.parametrize(
    ("words", "change"),
    [(words, change) for words, changes in OBS_OUT_OF_RANGE.items() for change in changes],
)
def test_out_of_range_obs_fields_are_rejected(words: str, change: dict) -> None:
    payload = obs_payload(**change)
    if change.get("density_kind") == 2:
        payload += b"\x00"  # no longer a matter of length
    with pytest.raises(WireError) as info:
        decode(envelope(2, WORLD_ID, 7, 0, payload), None)
    assert info.value.reason == "field", str(info.value)
    assert words in str(info.value)


@pytest.mark.parametrize(
    ("words", "change"),
    [
        ("vx", dict(vx=MAX_SPEED * 1.01)),
        ("vy", dict(vy=-2e3)),
        ("omega", dict(omega=1e4)),
        ("radius", dict(radius=0.0)),
        ("radius", dict(radius=-1.0)),
        ("radius", dict(radius=2e6)),
        ("angle", dict(angle=4.0)),
        ("angle", dict(angle=-math.pi * 1.0000001)),
        ("converged", dict(converged=2)),
        ("converged", dict(converged=255)),
        ("rounds", dict(rounds=0)),
        ("centre.x", dict(centre=(2e6, 0.0))),
        ("centre.y", dict(centre=(0.0, -MAX_COORDINATE * 1.0000001))),
    ],
)
def test_out_of_range_cmd_fields_are_rejected(words: str, change: dict) -> None:
    with pytest.raises(WireError, match=words) as info:
        decode(envelope(3, 5, 7, 0, cmd_payload(**change)), None)
    assert info.value.reason == "field"
    args = dict(
        vx=0.1, vy=-0.2, omega=0.3, radius=1.5, angle=-0.4, converged=1, rounds=12,
        centre=(0.75, -2.5),
    )  # fmt: skip
    args.update(change)
    with pytest.raises(WireError, match=words):
        encode_cmd(
            5,
            7,
            Command(args["vx"], args["vy"], args["omega"]),
            args["radius"],
            args["angle"],
            args["converged"],
            args["rounds"],
            args["centre"],
            None,
        )


def test_senders_and_rounds_must_fit_the_kind() -> None:
    msg = sample_message(robot_id=WORLD_ID)
    payload = SETTLED.to_bytes(8, "big") + msg.to_bytes()
    assert reason(envelope(1, WORLD_ID, 7, 2, payload)) == "field"
    with pytest.raises(WireError, match="robot_id"):
        encode_state(msg, 0, None)
    assert reason(envelope(2, 4, 7, 0, obs_payload())) == "field"
    assert reason(envelope(2, WORLD_ID, 7, 1, obs_payload())) == "field"
    assert reason(envelope(3, WORLD_ID, 7, 0, cmd_payload())) == "field"
    assert reason(envelope(3, 5, 7, 1, cmd_payload())) == "field"


@pytest.mark.parametrize(("sender", "step", "round_"), [(4, 7, 2), (3, 8, 2), (3, 7, 0), (3, 6, 3)])
def test_agent_message_must_agree_with_the_envelope(sender: int, step: int, round_: int) -> None:
    payload = SETTLED.to_bytes(8, "big") + sample_message(3, 7, 2).to_bytes()
    data = envelope(1, sender, step, round_, payload, KEY)
    assert reason(data, KEY) == "mismatch"
    forged = StateEnvelope(sender, step, round_, 0, sample_message(3, 7, 2))
    with pytest.raises(WireError) as info:
        encode(forged, KEY)
    assert info.value.reason == "mismatch"


def test_invalid_agent_message_bytes() -> None:
    msg = sample_message().to_bytes()
    assert reason(envelope(1, 3, 7, 2, bytes(8) + msg[:-1])) == "message"
    assert reason(envelope(1, 3, 7, 2, bytes(8) + b"AOCX" + msg[4:])) == "message"
    assert reason(envelope(1, 3, 7, 2, bytes(8))) == "message"


def test_oversize_is_rejected_before_parsing() -> None:
    assert reason(b"\x00" * (MAX_ENVELOPE_BYTES + 1)) == "oversize"
    assert reason(b"\x00" * (MAX_ENVELOPE_BYTES + 1), KEY) == "oversize"
    huge = state_bytes(None) + b"\x00" * MAX_ENVELOPE_BYTES
    assert reason(huge) == "oversize"
    assert reason(memoryview(huge)) == "oversize"
    # A declared payload over the cap, whatever follows.
    assert reason(envelope(3, 5, 7, 0, b"", length=MAX_PAYLOAD_BYTES + 1)) == "oversize"
    assert reason(envelope(3, 5, 7, 0, b"", length=2**32 - 1)) == "oversize"
    # A state payload carrying more than an AgentMessage can be.
    padded = bytes(8) + b"\x00" * (MAX_MESSAGE_BYTES + 1)
    assert reason(envelope(1, 3, 7, 2, padded)) == "oversize"
    with pytest.raises(WireError) as info:
        encode_obs(sample_observation(), 0, range(1, 20_000), None)
    assert info.value.reason == "oversize"


def test_largest_state_envelope_fits() -> None:
    from anchorcov.agent.messages import MAX_RELAY_FITTING

    relay = tuple((k, 0, 0.0, 0.0) for k in range(MAX_RELAY_FITTING))
    msg = AgentMessage(
        robot_id=1, step=0, round=0, anchor_offset=(0, 0), radius=1, angle=0, weight=1, relay=relay
    )
    data = encode_state(msg, 0, KEY)
    assert len(data) <= MAX_ENVELOPE_BYTES
    assert decode(data, KEY).message == msg


# -- authentication -------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_keys_are_enforced(kind: str) -> None:
    assert reason(SAMPLES[kind](None), KEY) == "untagged"
    assert reason(SAMPLES[kind](OTHER_KEY), KEY) == "bad-tag"
    tagged = SAMPLES[kind](KEY)
    assert reason(tagged[:-1] + bytes([tagged[-1] ^ 1]), KEY) == "bad-tag"
    assert decode(SAMPLES[kind](OTHER_KEY), None) is not None  # no key: tag not checked


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_every_flipped_bit_of_a_tagged_message_is_rejected(kind: str) -> None:
    data = SAMPLES[kind](KEY)
    for at in range(len(data)):
        for bit in range(8):
            flipped = bytearray(data)
            flipped[at] ^= 1 << bit
            got = reason(bytes(flipped), KEY)
            if 8 <= at < 18 or at >= HEADER_BYTES:  # sender, step, round, payload, tag
                assert got == "bad-tag", (at, bit, got)


def test_the_tag_binds_the_team_and_the_run_id() -> None:
    ours = TeamKey(KEY, "team", "run-1")
    for kind in sorted(SAMPLES):
        data = SAMPLES[kind](ours)
        assert encode(decode(data, ours), ours) == data
        # The documented construction, computed independently.
        assert data[-TAG_BYTES:] == reference_tag(KEY, data[:-TAG_BYTES], b"team", b"run-1")
        for other in (
            TeamKey(KEY, "rival", "run-1"),  # the same key, another team
            TeamKey(KEY, "team", "run-2"),  # a recording of another run
            TeamKey(KEY, "team"),  # no run id
            KEY,  # bytes: no team, no run id
            TeamKey(OTHER_KEY, "team", "run-1"),
        ):
            assert reason(data, other) == "bad-tag", (kind, other)
            assert reason(SAMPLES[kind](other), ours) == "bad-tag", (kind, other)
    # A bytes key is the secret in the empty context.
    assert cmd_bytes(KEY) == cmd_bytes(TeamKey(KEY, "", ""))
    # The lengths keep the team and run id apart: ("ab", "c") is not ("a", "bc").
    assert tag_context("ab", "c") != tag_context("a", "bc")
    assert tag_context("team", "r1") == b"AOCR-ctx\x00\x04team\x00\x02r1"
    assert "secret" not in repr(TeamKey(b"a-very-secret-key-0123", "team", "r1")).lower()


@pytest.mark.parametrize("run_id", ["", "a" * 65, "run id", "run/1", "über", None, 7])
def test_bad_run_ids_are_refused_in_one_line(run_id: object) -> None:
    with pytest.raises(ValueError, match=r"^run id: .* is not allowed; use 1 to 64 letters") as e:
        check_run_id(run_id)
    assert "\n" not in str(e.value)
    if run_id != "":  # "" is the empty context: no run bound
        with pytest.raises(ValueError, match="run id"):
            TeamKey(KEY, "team", run_id)  # type: ignore[arg-type]
    assert check_run_id("0f3a-run_ID") == "0f3a-run_ID"


def test_unusable_keys_and_inputs() -> None:
    data = cmd_bytes(KEY)
    for bad in (b"", b"short", bytes(15)):
        with pytest.raises(WireError) as info:
            decode(data, bad)
        assert info.value.reason == "key"
        with pytest.raises(WireError):
            cmd_bytes(bad)
    with pytest.raises(WireError) as info:
        decode("not bytes", None)  # type: ignore[arg-type]
    assert info.value.reason == "type"


def test_load_key(tmp_path) -> None:
    path = tmp_path / "team.key"
    path.write_bytes(KEY + b"\n")
    assert load_key(path) == KEY
    assert load_key(str(path)) == KEY
    path.write_bytes(KEY + b"\n\n")
    assert load_key(path) == KEY + b"\n"  # only one newline is stripped
    path.write_bytes(bytes(16))
    assert load_key(path) == bytes(16)
    for short in (b"", b"\n", bytes(15) + b"\n", b"0123456789abcde"):
        path.write_bytes(short)
        with pytest.raises(WireError, match="16") as info:
            load_key(path)
        assert info.value.reason == "key"
        assert str(path) in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(WireError, match=r"missing\.key"):
        load_key(tmp_path / "missing.key")
    with pytest.raises(WireError, match="not a regular file"):
        load_key(tmp_path)  # a directory (a FIFO would block the read)


def test_hello_envelope_layout_and_checks() -> None:
    data = wire.encode_hello(7, 5, 9, None)
    assert data[6] == wire.KIND_HELLO and len(data) == wire.HEADER_BYTES + 16
    assert data[wire.HEADER_BYTES :] == (5).to_bytes(8, "big") + (9).to_bytes(8, "big")
    assert decode(data, None) == wire.HelloEnvelope(7, 5, 9)
    assert reason(envelope(4, 7, 1, 0, data[wire.HEADER_BYTES :])) == "field"  # step must be 0
    assert reason(envelope(4, 7, 0, 0, bytes(16))) == "field"  # incarnation and seq >= 1
    assert reason(envelope(4, 7, 0, 0, bytes(15))) == "length"
    world = envelope(4, wire.WORLD_ID, 0, 0, data[wire.HEADER_BYTES :])  # the world beats too
    assert decode(world, None) == wire.HelloEnvelope(wire.WORLD_ID, 5, 9)
    assert reason(data, KEY) == "untagged"
    with pytest.raises(WireError, match=r"hello\.seq"):
        wire.encode_hello(7, 5, 0, None)


def test_a_key_file_readable_by_others_is_named(tmp_path) -> None:
    path = tmp_path / "team.key"
    path.write_bytes(KEY)
    path.chmod(0o600)
    assert wire.key_file_too_open(path) is None
    for mode in (0o644, 0o640, 0o604):
        path.chmod(mode)
        warning = wire.key_file_too_open(path)
        assert warning is not None and f"permissions {mode:04o}" in warning
        assert "too open" in warning and str(path) in warning


# -- encoders reject what the wire cannot carry ---------------------------------------------------


def test_unsupported_densities_are_named() -> None:
    moving = MovingGaussian(sample_mixture(), velocity=np.array([0.1, 0.0]))
    grid = GridDensity(np.ones((2, 2)), (0.0, 1.0, 0.0, 1.0))
    for density in (moving, grid):
        with pytest.raises(WireError, match=r"Uniform.*GaussianMixture"):
            obs_bytes(density=density)
    with pytest.raises(WireError, match="level"):
        obs_bytes(density=Uniform(2.0))
    zero = GaussianMixture([[0, 0], [1, 1]], [np.eye(2), np.eye(2)], [1.0, 0.0])
    with pytest.raises(WireError, match="weight"):
        obs_bytes(density=zero)
    big = GaussianMixture(np.zeros((65, 2)), np.tile(np.eye(2), (65, 1, 1)), np.ones(65))
    with pytest.raises(WireError, match="MAX_COMPONENTS"):
        obs_bytes(density=big)


def test_obs_encoder_checks_ids_and_neighbours() -> None:
    obs = sample_observation(Uniform())
    for neighbours, words in (
        ((1, 4), "recipient"),
        ((1, 1), "repeat"),
        ((1, -1), "robot id"),
        ((WORLD_ID,), "robot id"),
        ((1.0,), "integer"),
    ):
        with pytest.raises(WireError, match=words):
            encode_obs(obs, 4, neighbours, None)
    with pytest.raises(WireError, match=r"obs\.robot_id"):
        encode_obs(obs, WORLD_ID, (), None)
    with pytest.raises(WireError, match=r"obs\.time"):
        encode_obs(Observation(0, -1.0, SE2(), np.zeros(2), 0.0, 0.0, 0.0, Uniform()), 0, (), None)


def test_state_encoder_checks_settled() -> None:
    for bad in (-1, 2**64, True, 1.0):
        with pytest.raises(WireError, match="settled"):
            encode_state(sample_message(), bad, None)  # type: ignore[arg-type]


# -- drop counter and speed -----------------------------------------------------------------------


def test_drop_counter() -> None:
    drops = DropCounter()
    assert drops.total == 0 and drops.as_dict() == {} and drops["bad-tag"] == 0
    for data in (b"junk", cmd_bytes(None), cmd_bytes(OTHER_KEY), cmd_bytes(OTHER_KEY)):
        try:
            decode(data, KEY)
        except WireError as error:
            drops.count(error)
    assert drops.count("oversize") == 1
    assert drops.as_dict() == {"bad-tag": 2, "magic": 1, "oversize": 1, "untagged": 1}
    assert drops.total == 5 and drops["bad-tag"] == 2
    assert "total=5" in repr(drops)


def test_state_envelope_round_trips_under_a_team_key() -> None:
    # (How long encode + decode take is the benchmark's business, not a test's: on a shared
    # machine a wall-clock bound only measures the neighbours.)
    msg = sample_message()
    key = TeamKey(KEY, "team", "run-1")
    data = encode_state(msg, SETTLED, key)
    assert decode(data, key).message == msg
    assert encode_state(decode(data, key).message, SETTLED, key) == data

"""STANAG codec: §1.3 golden vector, round trips of every registered message (strategies built
from the tables), presence-vector semantics, range errors, BAM wrapping, registry rules."""

from __future__ import annotations

import math
import struct
from datetime import UTC, datetime

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uastb.stanag import (
    REGISTRY,
    Envelope,
    StanagDecodeError,
    StanagDefinitionError,
    StanagEncodeError,
    StanagError,
    decode_body,
    decode_datagram,
    encode_body,
    encode_datagram,
    message_def,
    registered_numbers,
    s2000_to_unix,
)
from uastb.stanag.codec import CompiledMessage, Registry
from uastb.stanag.tables import ALL_MESSAGES, INERTIAL_STATES
from uastb.stanag.types import (
    I2,
    I3,
    U2,
    U4,
    Field,
    MessageDef,
    Provenance,
    Semantic,
    bam,
    integer,
    time_field,
)

# reference §1.3: 16-byte wrapper, 32 data bytes (PV 00 38 FF), 2-byte checksum 0x1176
GOLDEN = bytes.fromhex(
    "ffff0020070001010700ff010fa01e40"
    "0038ff"
    "c16d0ea360"  # time stamp 830758364000 ms
    "28e5bd76"  # latitude BAM32 686144886
    "0f8fdc52"  # longitude BAM32 261086290
    "0124f8"  # altitude I3 75000
    "03"  # altitude type
    "04d802bcffce"  # U/V/W 1240 / 700 / −50
    "0222011114e8"  # roll / pitch / heading BAM16 546 / 273 / 5352
    "1176"  # checksum
)
BAM16 = math.pi / 2**15
BAM32 = math.pi / 2**31


# --- strategies generated from the tables ----------------------------------------------------


def field_strategy(f: Field) -> st.SearchStrategy:
    """Values within the field's representable range (continuous for scaled/angle fields)."""
    sem = f.semantic
    if sem in (Semantic.SCALED, Semantic.TIME):
        return st.floats(f.value_min, f.value_max, allow_nan=False)
    if sem is Semantic.BAM:
        if f.wire.raw_min < 0:
            return st.floats(-math.pi, math.pi, exclude_max=True)
        return st.floats(0.0, 2 * math.pi, exclude_max=True)
    if sem is Semantic.FLOAT:
        return st.floats(width=32, allow_nan=False, allow_infinity=False)
    if sem is Semantic.STR:
        return st.text(st.characters(min_codepoint=1, max_codepoint=127), max_size=f.wire.size - 1)
    if sem is Semantic.BYTES:
        return st.binary(min_size=f.wire.size, max_size=f.wire.size)
    return st.integers(f.wire.raw_min, f.wire.raw_max)


def values_strategy(defn: MessageDef) -> st.SearchStrategy[dict]:
    """Any subset of the message's fields with in-range values."""
    return st.fixed_dictionaries({}, optional={f.name: field_strategy(f) for f in defn.fields})


def assert_close(f: Field, got: object, want: object) -> None:
    """decode(encode(v)) equals v within half an LSB (angles modulo 2π); exact otherwise."""
    sem = f.semantic
    if sem in (Semantic.SCALED, Semantic.TIME):
        assert abs(got - want) <= 0.5 * f.scale * (1 + 1e-9) + 1e-9 * abs(want), f.name
    elif sem is Semantic.BAM:
        d = (got - want + math.pi) % (2 * math.pi) - math.pi
        assert abs(d) <= 0.5 * f.scale * (1 + 1e-6), f.name
        lo = -math.pi if f.wire.raw_min < 0 else 0.0
        assert lo <= got < lo + 2 * math.pi, f.name
    else:
        assert got == want and type(got) is type(want), f.name


# --- golden vector -------------------------------------------------------------------------------


def test_golden_vector_decodes_to_reference_values():
    assert len(GOLDEN) == 50 and sum(GOLDEN[:-2]) & 0xFFFF == 0x1176
    (env,) = decode_datagram(GOLDEN)
    assert (env.source_id, env.destination_id, env.number) == (0x07000101, 0x0700FF01, 4000)
    assert env.ack_requested is False
    v = env.values
    assert set(v) == {
        "time_stamp_s",
        "latitude_rad",
        "longitude_rad",
        "altitude_m",
        "altitude_type",
        "u_speed_mps",
        "v_speed_mps",
        "w_speed_mps",
        "roll_rad",
        "pitch_rad",
        "heading_rad",
    }
    assert v["time_stamp_s"] == 830_758_364.0
    when = datetime.fromtimestamp(s2000_to_unix(v["time_stamp_s"]), UTC)
    assert when == datetime(2026, 4, 29, 6, 12, 44, tzinfo=UTC)
    assert v["latitude_rad"] == pytest.approx(686144886 * BAM32) == pytest.approx(1.00377, abs=5e-6)
    assert math.degrees(v["latitude_rad"]) == pytest.approx(57.512, abs=5e-4)
    assert v["longitude_rad"] == pytest.approx(0.38195, abs=5e-6)
    assert v["altitude_m"] == 1500.0 and v["altitude_type"] == 3
    assert (v["u_speed_mps"], v["v_speed_mps"], v["w_speed_mps"]) == (62.0, 35.0, -2.5)
    assert v["roll_rad"] == pytest.approx(546 * BAM16)
    assert v["pitch_rad"] == pytest.approx(273 * BAM16)
    assert v["heading_rad"] == pytest.approx(5352 * BAM16)


def test_golden_vector_reencodes_identically():
    (env,) = decode_datagram(GOLDEN)
    assert encode_datagram([env], checksum_bytes=2) == GOLDEN
    values = {
        "time_stamp_s": 830_758_364.0,
        "latitude_rad": 686144886 * BAM32,
        "longitude_rad": 261086290 * BAM32,
        "altitude_m": 1500.0,
        "altitude_type": 3,
        "u_speed_mps": 62.0,
        "v_speed_mps": 35.0,
        "w_speed_mps": -2.5,
        "roll_rad": math.radians(546 * 180 / 2**15),
        "pitch_rad": 273 * BAM16,
        "heading_rad": 5352 * BAM16,
    }
    assert encode_body(4000, values) == GOLDEN[16:48]
    assert encode_datagram([Envelope(0x07000101, 0x0700FF01, 4000, values)]) == GOLDEN


# --- round trips ---------------------------------------------------------------------------------


@pytest.mark.parametrize("number", registered_numbers())
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_round_trip_every_registered_message(number, data):
    defn = message_def(number)
    values = data.draw(values_strategy(defn))
    body = encode_body(number, values)
    out = decode_body(number, body)
    assert set(out) == set(values)
    for name, want in values.items():
        assert_close(defn.by_name[name], out[name], want)
    assert encode_body(number, out) == body  # quantised values are a fixed point


@pytest.mark.parametrize("number", registered_numbers())
@settings(max_examples=20, deadline=None)
@given(data=st.data())
def test_presence_vector_lists_exactly_the_present_fields(number, data):
    defn = message_def(number)
    values = data.draw(values_strategy(defn))
    body = encode_body(number, values)
    pv = int.from_bytes(body[: defn.pv_bytes], "big")
    assert pv == sum(1 << defn.by_name[n].bit for n in values)
    assert set(decode_body(number, body)) == set(values)
    reordered = dict(reversed(list(values.items())))
    assert encode_body(number, reordered) == body


def test_field_k_is_pv_bit_k_minus_1_and_time_stamp_is_bit_0():
    for defn in ALL_MESSAGES:
        assert defn.fields[0].name.startswith("time_stamp") and defn.fields[0].bit == 0
        assert [f.number for f in defn.fields] == list(range(1, len(defn.fields) + 1))
        assert len(defn.fields) <= 8 * defn.pv_bytes
        assert encode_body(defn.number, {}) == bytes(defn.pv_bytes)
        assert encode_body(defn.number, {"time_stamp_s": 1.0}) == (
            (1).to_bytes(defn.pv_bytes, "big") + (1000).to_bytes(5, "big")
        )


def test_inertial_states_table_matches_ed3():
    d = message_def(4000)
    assert d is INERTIAL_STATES and d.provenance is Provenance.ED3_STD and d.pv_bytes == 3
    assert len(d.fields) == 18
    codes = [f.wire.code for f in d.fields]
    assert codes == ["U5", "I4", "I4", "I3", "U1", *["I2"] * 13]
    assert d.by_name["altitude_m"].scale == 0.02 and d.by_name["u_accel_mps2"].scale == 0.005
    assert d.by_name["magnetic_variation_rad"].semantic is Semantic.BAM


def test_provenance_and_numbers():
    by = {d.number: d.provenance for d in ALL_MESSAGES}
    assert by[4000] is by[3002] is by[3009] is Provenance.ED3_STD
    assert {n for n, p in by.items() if p is Provenance.PRIVATE} == set(range(50001, 50013))
    assert {n for n, p in by.items() if p is Provenance.ED4_IN_ED3} == {16002, 17000}
    ed2 = {1, 20, 21, 41, 42, 43, 110, 200, 201, 302, 800, 801, 802, 803, 900}
    assert {n for n, p in by.items() if p is Provenance.ED2_IN_ED3} == ed2


# --- scaled values, BAM, types --------------------------------------------------------------------


def test_scaled_quantisation_and_time_rounding():
    body = encode_body(4000, {"altitude_m": 1500.011, "time_stamp_s": 12.3456})
    out = decode_body(4000, body)
    assert out["altitude_m"] == 1500.02 and out["time_stamp_s"] == 12.346


def test_bam_wraps_instead_of_raising():
    a = encode_body(4000, {"heading_rad": 1.5 * math.pi})
    b = encode_body(4000, {"heading_rad": -0.5 * math.pi})
    assert a == b and decode_body(4000, a)["heading_rad"] == pytest.approx(-0.5 * math.pi)
    assert decode_body(4000, encode_body(4000, {"roll_rad": math.pi}))["roll_rad"] == -math.pi
    big = decode_body(4000, encode_body(4000, {"latitude_rad": 1.0 + 8 * math.pi}))
    assert big["latitude_rad"] == pytest.approx(1.0, abs=BAM32)


def _private(*fields: Field, number: int = 60000) -> CompiledMessage:
    return CompiledMessage(MessageDef(number, "Test", (time_field(), *fields), 1, "private"))


def test_unsigned_and_three_byte_bam():
    cm = _private(bam("u16_rad", U2), bam("i3_rad", I3))
    out = cm.decode(cm.encode({"u16_rad": -0.5 * math.pi, "i3_rad": 3.0}))
    assert out["u16_rad"] == pytest.approx(1.5 * math.pi)
    assert out["i3_rad"] == pytest.approx(3.0, abs=math.pi / 2**23)
    assert cm.encode({"u16_rad": 2 * math.pi}) == cm.encode({"u16_rad": 0.0})


def test_three_and_five_byte_integers_big_endian():
    cm = _private(integer("a", I3), integer("b", U4))
    body = cm.encode({"time_stamp_s": 1.099511627775e9, "a": -2, "b": 0xDEADBEEF})
    assert body == bytes.fromhex("07fffffffffffffffedeadbeef")
    assert cm.decode(body) == {"time_stamp_s": 1099511627.775, "a": -2, "b": 0xDEADBEEF}


@pytest.mark.parametrize(
    ("number", "values"),
    [
        (4000, {"altitude_m": 200_000.0}),  # I3 × 0.02 m: max 167772.14 m
        (4000, {"altitude_m": -167_772.2}),
        (4000, {"u_speed_mps": 1638.4}),  # I2 × 0.05: max 1638.35
        (4000, {"time_stamp_s": -0.001}),
        (4000, {"time_stamp_s": 2.0**40 / 1000}),
        (4000, {"altitude_type": 256}),
        (4000, {"altitude_type": -1}),
        (4000, {"altitude_type": 1.0}),  # enums are ints
        (4000, {"altitude_m": "12"}),
        (4000, {"altitude_m": float("nan")}),
        (4000, {"latitude_rad": float("inf")}),
        (4000, {"no_such_field": 1}),
        (41, {"loiter_radius_m": 1e39}),  # beyond float32
        (20, {"tail_number": "X" * 16}),  # C16 holds 15 characters + NUL
        (20, {"tail_number": "Zürich"}),
        (20, {"tail_number": "a\0b"}),
        (20, {"tail_number": 5}),
        (1, {"vsm_id": 2**32}),
        (12345, {}),
    ],
)
def test_out_of_range_or_wrong_type_raises_encode_error(number, values):
    with pytest.raises(StanagEncodeError):
        encode_body(number, values)


def test_limits_are_inclusive():
    out = decode_body(4000, encode_body(4000, {"altitude_m": 167_772.14, "u_speed_mps": -1638.4}))
    assert out == {"altitude_m": 167_772.14, "u_speed_mps": -1638.4}
    assert decode_body(20, encode_body(20, {"tail_number": "X" * 15}))["tail_number"] == "X" * 15


@pytest.mark.parametrize(
    ("number", "body"),
    [
        (4000, b""),
        (4000, b"\x00\x00"),  # shorter than the 3-byte PV
        (4000, b"\x00\x00\x01"),  # time stamp missing
        (4000, b"\x00\x00\x00\x00"),  # trailing byte
        (4000, b"\x04\x00\x00"),  # bit 18 = field 19, undefined
        (42, b"\x04"),  # bit 2 of a 2-field message
        (20, b"\x00\x20" + b"A" * 16),  # C16 without NUL
        (20, b"\x00\x20" + b"\xff" + bytes(15)),  # non-ASCII
        (999, b"\x00"),
    ],
)
def test_malformed_bodies_raise_decode_error(number, body):
    with pytest.raises(StanagDecodeError):
        decode_body(number, body)


# --- registry -----------------------------------------------------------------------------------


def test_duplicate_registration_raises():
    with pytest.raises(StanagDefinitionError, match="already registered"):
        REGISTRY.register(INERTIAL_STATES)
    reg = Registry()
    reg.register(MessageDef(60001, "A", (time_field(),), 1, Provenance.PRIVATE))
    with pytest.raises(StanagDefinitionError):
        reg.register(MessageDef(60001, "B", (time_field(),), 1, Provenance.PRIVATE))
    assert issubclass(StanagDefinitionError, StanagError)


def test_import_time_registration_rejects_duplicate_tables():
    reg = Registry()
    with pytest.raises(StanagDefinitionError):
        for d in (*ALL_MESSAGES, ALL_MESSAGES[3]):
            reg.register(d)


def test_message_def_unknown_raises_stanag_error_not_key_error():
    for bad in (7, 65536, -1, "4000", None, 4000.0):
        with pytest.raises(StanagError):
            message_def(bad)


@pytest.mark.parametrize(
    "make",
    [
        lambda: MessageDef(49999, "x", (time_field(),), 1, Provenance.PRIVATE),
        lambda: MessageDef(50001, "x", (time_field(),), 1, Provenance.ED3_STD),
        lambda: MessageDef(60000, "x", (time_field(),) * 2, 1, Provenance.PRIVATE),
        lambda: MessageDef(
            60000, "x", tuple(integer(f"f{i}", U4) for i in range(9)), 1, Provenance.PRIVATE
        ),
        lambda: MessageDef(60000, "x", (integer("Bad Name", U4),), 1, Provenance.PRIVATE),
        lambda: MessageDef(60000, "x", (Field("t", I2, Semantic.TIME),), 1, Provenance.PRIVATE),
        lambda: MessageDef(70000, "x", (time_field(),), 1, Provenance.ED3_STD),
    ],
)
def test_invalid_definitions_raise(make):
    with pytest.raises(StanagDefinitionError):
        make()


def test_field_names_carry_units():
    suffixes = ("_m", "_mps", "_mps2", "_rad", "_radps", "_s", "_pa", "_k", "_pct", "_pctps")
    for d in ALL_MESSAGES:
        for f in d.fields:
            if f.semantic in (Semantic.SCALED, Semantic.BAM, Semantic.TIME, Semantic.FLOAT):
                assert f.name.endswith(suffixes) or f.name == "consensus_gain_per_s", f.name


def test_float_fields_are_float32():
    v = decode_body(41, encode_body(41, {"loiter_radius_m": 0.1}))["loiter_radius_m"]
    assert v == struct.unpack(">f", struct.pack(">f", 0.1))[0] != 0.1
    assert I2.raw_min == -32768 and U4.raw_max == 2**32 - 1

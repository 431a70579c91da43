"""Fuzzing the decoder: random bytes, random wrappers around random bodies, and mutated valid
datagrams only ever raise StanagDecodeError (or decode), never anything else, never hang."""

from __future__ import annotations

import array
import math
import random
import struct
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uastb.domain.messages import (
    ENV_ID,
    GCS_ID,
    AgentTick,
    AgentTickDone,
    FlightMode,
    LoiterCommand,
    ObstacleTracks,
    ReferenceBeacon,
    SearchCommand,
    StateReport,
)
from uastb.geo import LocalFrame
from uastb.stanag import (
    Envelope,
    StanagDecodeError,
    StanagEncodeError,
    decode_body,
    decode_datagram,
    encode_body,
    encode_datagram,
    fuzz,
    message_def,
    registered_numbers,
)
from uastb.stanag.adapters import WireAdapter
from uastb.stanag.pcap import read_pcap
from uastb.stanag.types import Field, Semantic
from uastb.stanag.wrapper import decode_message

NUMBERS = registered_numbers()
FUZZ = settings(
    max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)


def sample_value(f: Field) -> object:
    """A deterministic in-range value for any field."""
    if f.semantic in (Semantic.SCALED, Semantic.TIME):
        return f.value_min + (f.value_max - f.value_min) / 3
    if f.semantic is Semantic.BAM:
        return 0.75
    if f.semantic is Semantic.FLOAT:
        return 1.5
    if f.semantic is Semantic.STR:
        return "ID-" + "x" * min(4, f.wire.size - 4)
    if f.semantic is Semantic.BYTES:
        return bytes(range(f.wire.size))
    return f.wire.raw_max // 2


def full_envelope(number: int) -> Envelope:
    defn = message_def(number)
    return Envelope(0x07000101, 0x0700FF01, number, {f.name: sample_value(f) for f in defn.fields})


def decode_or_stanag_error(data: bytes) -> list[Envelope] | None:
    """decode_datagram must succeed or raise a StanagDecodeError; a success must re-encode."""
    try:
        out = decode_datagram(data)
    except StanagDecodeError:
        return None
    assert out and all(isinstance(e, Envelope) for e in out)
    floats = [v for e in out for v in e.values.values() if isinstance(v, float)]
    assert all(math.isfinite(v) for v in floats)  # NaN/inf are refused, never delivered
    assert decode_datagram(encode_datagram(out, checksum_bytes=0)) == out
    return out


datagrams = st.lists(st.sampled_from(NUMBERS), min_size=1, max_size=6).flatmap(
    lambda nums: st.sampled_from([0, 2, 4]).map(
        lambda ck: encode_datagram([full_envelope(n) for n in nums], checksum_bytes=ck)
    )
)


@pytest.mark.timeout(60)
@FUZZ
@given(st.binary(max_size=700))
def test_random_bytes(data):
    decode_or_stanag_error(data)


@pytest.mark.timeout(60)
@FUZZ
@given(
    st.sampled_from(NUMBERS),
    st.binary(min_size=1, max_size=120),
    st.sampled_from([0x1E00, 0x1E40, 0x1E80, 0x9E00]),
)
def test_valid_wrapper_around_random_body(number, body, props):
    """Headers and checksums right, so the body decoder itself is fuzzed."""
    header = struct.pack(">HHIIHH", 0xFFFF, len(body), 1, 2, number, props)
    msg = header + body
    nck = {0x00: 0, 0x40: 2, 0x80: 4}[props & 0xC0]
    if nck:
        msg += (sum(msg) & ((1 << (8 * nck)) - 1)).to_bytes(nck, "big")
    decode_or_stanag_error(msg)
    try:
        decode_body(number, body)
    except StanagDecodeError:
        pass


@pytest.mark.timeout(60)
@FUZZ
@given(datagrams, st.data())
def test_mutated_valid_datagrams(data, draw):
    assert decode_or_stanag_error(data) is not None
    kind = draw.draw(st.sampled_from(["flip", "truncate", "extend", "splice", "zero"]))
    buf = bytearray(data)
    if kind == "flip":
        for pos in draw.draw(st.lists(st.integers(0, 8 * len(buf) - 1), min_size=1, max_size=8)):
            buf[pos // 8] ^= 1 << (pos % 8)
    elif kind == "truncate":
        del buf[draw.draw(st.integers(0, len(buf) - 1)) :]
    elif kind == "extend":
        buf += draw.draw(st.binary(min_size=1, max_size=40))
    elif kind == "splice":
        at = draw.draw(st.integers(0, len(buf)))
        buf[at:at] = draw.draw(st.binary(min_size=1, max_size=8))
    else:
        at, k = draw.draw(st.integers(0, len(buf) - 1)), draw.draw(st.integers(1, 6))
        buf[at : at + k] = bytes(len(buf[at : at + k]))
    decode_or_stanag_error(bytes(buf))


@pytest.mark.parametrize("number", NUMBERS)
def test_every_single_bit_flip_of_every_message(number):
    """Exhaustive: every bit flip of a full unchecked message decodes or raises the decode error."""
    data = encode_datagram([full_envelope(number)], checksum_bytes=0)
    for pos in range(8 * len(data)):
        buf = bytearray(data)
        buf[pos // 8] ^= 1 << (pos % 8)
        decode_or_stanag_error(bytes(buf))
    for cut in range(len(data)):
        with pytest.raises(StanagDecodeError):
            decode_datagram(data[:cut])


@pytest.mark.timeout(30)
def test_large_input_is_linear_time():
    one = encode_datagram([full_envelope(n) for n in NUMBERS], checksum_bytes=2)
    big = one * (65536 // len(one) + 1)
    t0 = time.perf_counter()
    assert len(decode_datagram(big)) == len(NUMBERS) * (65536 // len(one) + 1)
    with pytest.raises(StanagDecodeError):
        decode_datagram(big + b"\x00")
    assert time.perf_counter() - t0 < 5.0


# --- decoder leaks (issue 14, item 6) ------------------------------------------------------------

FRAME = LocalFrame(69.184143, 34.537651)
ADAPTER = WireAdapter(FRAME)
STATE = StateReport(1, 5.0, 10.0, 20.0, 0.3, 30.0, 0.01, FlightMode.SEARCH)


def _messages(datagram: bytes) -> list[bytes]:
    parts = fuzz.split_messages(datagram)
    assert parts is not None
    return parts


def _reencode(datagram: bytes, **changes: dict) -> bytes:
    """The datagram with some fields of message #number changed (key "n<number>")."""
    envs = decode_datagram(datagram)
    out = []
    for e in envs:
        values = {**e.values, **changes.get(f"n{e.number}", {})}
        out.append(Envelope(e.source_id, e.destination_id, e.number, values))
    return encode_datagram(out)


def test_inertial_states_without_operating_states_is_a_decode_error():
    """The reported leak: #4000 alone (its #3002 dropped) raised StopIteration."""
    inertial, operating = _messages(ADAPTER.encode(1, GCS_ID, STATE))
    for datagram in (inertial, inertial + inertial, inertial + inertial + operating):
        with pytest.raises(StanagDecodeError, match=r"expected 1×#4000 \+ 1×#3002"):
            ADAPTER.decode(datagram)
    with pytest.raises(StanagDecodeError, match="#3002 does not start"):
        ADAPTER.decode(operating + inertial)


def test_every_companion_message_is_required_and_nothing_extra_is_accepted():
    tick = AgentTick(1.0, 3, 0.0, 0.0, 0.0, 20.0, 0.0, 2, 7)
    done = AgentTickDone(1.0, 3, 20.0, 0.0, FlightMode.SEARCH, 2, 0, 1000.0, 7)
    search = SearchCommand(0.0, ((0.0, 0.0), (10.0, 10.0)), 100.0)
    loiter = LoiterCommand(0.0, (5.0, 5.0), 300.0, 1, None)
    beacon = _messages(ADAPTER.encode(GCS_ID, 1, ReferenceBeacon(1.0)))
    for msg in (STATE, tick, done, search, loiter):
        parts = _messages(ADAPTER.encode(GCS_ID, 1, msg))
        assert type(ADAPTER.decode(b"".join(parts)).message) is type(msg)
        for k in range(1, len(parts)):  # drop any companion
            with pytest.raises(StanagDecodeError):
                ADAPTER.decode(b"".join(parts[:k] + parts[k + 1 :]))
        with pytest.raises(StanagDecodeError):  # or append a stray message
            ADAPTER.decode(b"".join(parts + beacon))
    with pytest.raises(StanagDecodeError):
        ADAPTER.decode(b"".join(beacon * 2))


def test_absurd_field_values_are_refused():
    state = ADAPTER.encode(1, GCS_ID, STATE)
    for av_state in (0, 9, 10 + len(FlightMode)):  # 9 used to wrap to the last mode
        with pytest.raises(StanagDecodeError, match="AV State"):
            ADAPTER.decode(_reencode(state, n3002={"av_state": av_state}))
    with pytest.raises(StanagDecodeError, match="latitude"):
        ADAPTER.decode(_reencode(state, n4000={"latitude_rad": 2.0}))
    search = ADAPTER.encode(GCS_ID, 1, SearchCommand(0.0, ((0.0, 0.0), (9.0, 9.0)), 100.0))
    with pytest.raises(StanagDecodeError, match="numbered"):
        ADAPTER.decode(_reencode(search, n802={"waypoint_number": 1}))
    with pytest.raises(StanagDecodeError):  # a huge count never allocates or matches
        ADAPTER.decode(_reencode(search, n50008={"waypoint_count": 65535}))
    tracks = ADAPTER.encode(ENV_ID, 1, ObstacleTracks(1.0, ()))
    with pytest.raises(StanagDecodeError):
        ADAPTER.decode(_reencode(tracks, n50009={"track_count": 65535}))


@pytest.mark.parametrize("bits", [0x7FC00000, 0x7F800000, 0xFF800000])
def test_non_finite_floats_are_refused_both_ways(bits):
    value = struct.unpack(">f", bits.to_bytes(4, "big"))[0]
    body = encode_body(43, {"commanded_heading_rad": 1.0})  # PV + one float32, the last 4 B
    bad = body[:-4] + bits.to_bytes(4, "big")
    with pytest.raises(StanagDecodeError, match="not finite"):
        decode_body(43, bad)
    with pytest.raises(StanagEncodeError, match="not finite"):
        encode_body(43, {"commanded_heading_rad": value})


def test_odd_buffers_and_offsets_are_decode_errors():
    data = encode_datagram([fuzz.full_envelope(3002, random.Random(1))])
    as_words = memoryview(array.array("B", data[16:-2]).tobytes()).cast("H")
    assert decode_body(3002, bytes(as_words)) == decode_body(3002, as_words)  # bytes, not items
    for bad in ("text", 5, None):
        with pytest.raises(StanagDecodeError):
            read_pcap(bad)
        with pytest.raises(StanagDecodeError):
            ADAPTER.decode(bad)
    for offset in (-1, -16, 1.0):
        with pytest.raises(StanagDecodeError):
            decode_message(data, offset)


def _only_decode_errors(data: bytes) -> None:
    for name, (prepare, decode) in fuzz.ENTRY_POINTS.items():
        try:
            decode(*prepare(data))
        except StanagDecodeError:
            pass
        except Exception as exc:  # the property under test
            pytest.fail(f"{name} raised {exc!r} for {data.hex()}")


PROPERTY = settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)


@pytest.mark.timeout(60)
@PROPERTY
@given(st.randoms(use_true_random=False))
def test_random_and_mutated_inputs_raise_only_the_decode_error(rnd):
    _only_decode_errors(fuzz.fuzz_input(rnd)[1])


@pytest.mark.timeout(60)
@PROPERTY
@given(
    st.integers(0, len(fuzz.domain_messages(random.Random(0))) - 1),
    st.sampled_from(fuzz.MUTATIONS),
    st.randoms(use_true_random=False),
)
def test_every_domain_message_under_every_mutation(index, kind, rnd):
    """Valid encodings of every domain message, bit-flipped, cut, extended, with random PVs..."""
    datagram = ADAPTER.encode(*fuzz.domain_messages(rnd)[index])
    _only_decode_errors(fuzz.mutate(datagram, rnd, kind)[1])


@pytest.mark.timeout(60)
@PROPERTY
@given(st.sampled_from(NUMBERS), st.randoms(use_true_random=False))
def test_every_message_type_with_random_presence_vectors(number, rnd):
    body = fuzz.random_pv_body(number, rnd)
    try:
        values = decode_body(number, body)
    except StanagDecodeError:
        return
    assert all(math.isfinite(v) for v in values.values() if isinstance(v, float))

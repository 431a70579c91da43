"""Fuzzing the decoder: random bytes, random wrappers around random bodies, and mutated valid
datagrams only ever raise StanagError (or decode), never anything else, never hang."""

from __future__ import annotations

import math
import struct
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uastb.stanag import (
    Envelope,
    StanagError,
    decode_body,
    decode_datagram,
    encode_datagram,
    message_def,
    registered_numbers,
)
from uastb.stanag.types import Field, Semantic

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
    """decode_datagram must succeed or raise a StanagError; a success must re-encode."""
    try:
        out = decode_datagram(data)
    except StanagError:
        return None
    assert out and all(isinstance(e, Envelope) for e in out)
    if not any(isinstance(v, float) and math.isnan(v) for e in out for v in e.values.values()):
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
    except StanagError:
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
    """Exhaustive: every bit flip of a full unchecked message decodes or raises StanagError."""
    data = encode_datagram([full_envelope(number)], checksum_bytes=0)
    for pos in range(8 * len(data)):
        buf = bytearray(data)
        buf[pos // 8] ^= 1 << (pos % 8)
        decode_or_stanag_error(bytes(buf))
    for cut in range(len(data)):
        with pytest.raises(StanagError):
            decode_datagram(data[:cut])


@pytest.mark.timeout(30)
def test_large_input_is_linear_time():
    one = encode_datagram([full_envelope(n) for n in NUMBERS], checksum_bytes=2)
    big = one * (65536 // len(one) + 1)
    t0 = time.perf_counter()
    assert len(decode_datagram(big)) == len(NUMBERS) * (65536 // len(one) + 1)
    with pytest.raises(StanagError):
        decode_datagram(big + b"\x00")
    assert time.perf_counter() - t0 < 5.0

"""Ed 3 wrapper: datagrams of several messages, checksum 0/2/4, property word, length limits,
ID helpers, and rejection of corrupted or non-conforming wrappers."""

from __future__ import annotations

import struct

import pytest

from uastb.stanag import (
    BROADCAST_ID,
    Envelope,
    StanagDecodeError,
    StanagEncodeError,
    compose_id,
    decode_datagram,
    encode_datagram,
    format_id,
    split_id,
)
from uastb.stanag.codec import Registry
from uastb.stanag.types import MessageDef, Provenance, raw_bytes, time_field
from uastb.stanag.wrapper import checksum, decode_message, encode_message, message_properties

UAV = compose_id(7, 0x000101)
GCS = compose_id(7, 0x00FF01)

ENVELOPES = [
    Envelope(UAV, GCS, 4000, {"time_stamp_s": 10.0, "altitude_m": 1500.0, "heading_rad": 0.5}),
    Envelope(UAV, GCS, 16002, {"time_stamp_s": 10.0}),
    Envelope(GCS, UAV, 43, {"commanded_speed_mps": 30.0, "speed_type": 1}, ack_requested=True),
    Envelope(GCS, BROADCAST_ID, 1, {"vsm_id": BROADCAST_ID, "controlled_station_mode": 1}),
    Envelope(UAV, GCS, 50003, {"target_id": "T-07", "latitude_rad": 0.6, "longitude_rad": 1.2}),
    Envelope(UAV, GCS, 801, {"route_id": "formation-loop", "initial_waypoint_number": 1}),
]


def _approx_values(got: dict, want: dict) -> None:
    assert set(got) == set(want)
    for k, v in want.items():
        assert got[k] == pytest.approx(v, abs=1e-4) if isinstance(v, float) else got[k] == v


@pytest.mark.parametrize("checksum_bytes", [0, 2, 4])
def test_several_messages_per_datagram_round_trip(checksum_bytes):
    data = encode_datagram(ENVELOPES, checksum_bytes=checksum_bytes)
    out = decode_datagram(data)
    assert [e.number for e in out] == [e.number for e in ENVELOPES]
    for got, want in zip(out, ENVELOPES, strict=True):
        assert (got.source_id, got.destination_id) == (want.source_id, want.destination_id)
        assert got.ack_requested == want.ack_requested
        _approx_values(got.values, want.values)
    assert decode_datagram(bytearray(data)) == out == decode_datagram(memoryview(data))


@pytest.mark.parametrize(("checksum_bytes", "props"), [(0, 0x1E00), (2, 0x1E40), (4, 0x1E80)])
def test_wrapper_layout_and_properties(checksum_bytes, props):
    env = Envelope(UAV, GCS, 16002, {"time_stamp_s": 1.0})
    msg = encode_message(env, checksum_bytes)
    body = b"\x01" + (1000).to_bytes(5, "big")
    header = struct.pack(">HHIIHH", 0xFFFF, 6, UAV, GCS, 16002, props)
    ck = (sum(header + body) & ((1 << (8 * checksum_bytes)) - 1)).to_bytes(checksum_bytes, "big")
    assert msg == header + body + (ck if checksum_bytes else b"")
    assert message_properties(True, checksum_bytes) == props | 0x8000
    envelope, nck, nxt = decode_message(msg)
    assert (nck, nxt) == (checksum_bytes, len(msg)) and envelope == env


def test_checksum_is_truncated_byte_sum():
    data = bytes(range(256)) * 3
    assert checksum(data, 2) == (3 * 255 * 128) & 0xFFFF
    assert checksum(b"\xff" * 70000, 2) == (255 * 70000) & 0xFFFF
    assert checksum(b"\xff" * 70000, 4) == 255 * 70000


@pytest.mark.parametrize("checksum_bytes", [2, 4])
def test_corrupted_checksum_or_data_rejected(checksum_bytes):
    msg = bytearray(encode_datagram(ENVELOPES[:1], checksum_bytes))
    bad_ck = bytearray(msg)
    bad_ck[-1] ^= 0x01
    with pytest.raises(StanagDecodeError, match="checksum"):
        decode_datagram(bytes(bad_ck))
    bad_data = bytearray(msg)
    bad_data[20] ^= 0x10
    with pytest.raises(StanagDecodeError, match="checksum"):
        decode_datagram(bytes(bad_data))


def _with_header(msg: bytes, **fields: int) -> bytes:
    names = ("seq", "length", "src", "dst", "number", "props")
    vals = dict(zip(names, struct.unpack_from(">HHIIHH", msg), strict=True))
    vals.update(fields)
    return struct.pack(">HHIIHH", *(vals[n] for n in names)) + msg[16:]


@pytest.mark.parametrize(
    "mutate",
    [
        lambda m: _with_header(m, seq=0),  # sequence must be 0xFFFF
        lambda m: _with_header(m, props=0x1D00),  # IDD 29
        lambda m: _with_header(m, props=0x1EC0),  # checksum code 11 unassigned
        lambda m: _with_header(m, props=0x1E01),  # reserved bits
        lambda m: _with_header(m, length=0),
        lambda m: _with_header(m, length=529),
        lambda m: _with_header(m, length=200),  # beyond the datagram
        lambda m: _with_header(m, number=7),  # unregistered message
        lambda m: _with_header(m, length=5),  # shorter than the fields in the PV
        lambda m: m[:15],
        lambda m: m[:-1],
        lambda m: m + b"\xff",  # trailing garbage: an incomplete second wrapper
        lambda m: b"",
    ],
)
def test_non_conforming_wrappers_rejected(mutate):
    msg = encode_datagram(ENVELOPES[:1], checksum_bytes=0)
    decode_datagram(msg)
    with pytest.raises(StanagDecodeError):
        decode_datagram(mutate(msg))


def test_message_length_limit_enforced_on_encode():
    reg = Registry()
    for n, size in ((60000, 527), (60001, 528)):
        reg.register(
            MessageDef(n, "big", (time_field(), raw_bytes("blob", size)), 1, Provenance.PRIVATE)
        )
    ok = Envelope(1, 2, 60000, {"blob": bytes(527)})  # 1 + 527 = 528 data bytes
    assert decode_datagram(encode_datagram([ok], registry=reg), registry=reg) == [ok]
    with pytest.raises(StanagEncodeError, match="528"):
        encode_datagram([Envelope(1, 2, 60001, {"blob": bytes(528)})], registry=reg)


@pytest.mark.parametrize(
    "env",
    [
        Envelope(-1, GCS, 16002, {}),
        Envelope(UAV, 2**32, 16002, {}),
        Envelope(UAV, GCS, 7, {}),
        Envelope(UAV, GCS, 4000, {"altitude_m": 1e9}),
    ],
)
def test_bad_envelopes_raise_encode_error(env):
    with pytest.raises(StanagEncodeError):
        encode_datagram([env])


def test_encode_rejects_bad_checksum_length_and_empty_datagram():
    with pytest.raises(StanagEncodeError):
        encode_datagram(ENVELOPES[:1], checksum_bytes=1)
    with pytest.raises(StanagEncodeError):
        encode_datagram([])
    with pytest.raises(StanagDecodeError):
        decode_datagram("not bytes")  # type: ignore[arg-type]


def test_id_helpers():
    assert UAV == 0x07000101 and split_id(UAV) == (7, 0x000101)
    assert format_id(UAV) == "7:0.1.1" and format_id(BROADCAST_ID) == "broadcast"
    assert compose_id(0, 0) == 0 and compose_id(254, 0xFFFFFF) == 0xFEFFFFFF
    for bad in ((255, 1), (-1, 1), (7, 1 << 24)):
        with pytest.raises(StanagEncodeError):
            compose_id(*bad)

"""Ed 3 message wrapper (16 B header + data + 0/2/4 B checksum), IDs, datagrams of messages.

Wrapper (reference §1.1): Sequence U2 = 0xFFFF; Message Length U2 (data bytes, 1…528);
Source ID U4; Destination ID U4; Message Type U2; Message Properties U2 (bit 15 ACK requested,
bits 14:8 IDD version = 30, bits 7:6 checksum length 00 none / 01 2 B / 10 4 B, bits 5:0
reserved = 0); data; checksum = unsigned sum of all preceding bytes of this message (wrapper +
data) truncated to 2 or 4 bytes. A datagram is one or more such messages back to back.
IDs: 4 bytes, MSB = Owning ID (255 reserved), broadcast 0xFFFFFFFF.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

from uastb.stanag.codec import REGISTRY, Registry
from uastb.stanag.types import StanagDecodeError, StanagEncodeError, StanagError

IDD_VERSION = 30
SEQUENCE_UNUSED = 0xFFFF
WRAPPER_BYTES = 16
MAX_DATA_BYTES = 528
BROADCAST_ID = 0xFFFFFFFF
RESERVED_OWNING_ID = 255

_ACK_BIT = 1 << 15
_CHECKSUM_CODE = {0: 0b00, 2: 0b01, 4: 0b10}
_CHECKSUM_LEN = {v: k for k, v in _CHECKSUM_CODE.items()}
_HEADER = struct.Struct(">HHIIHH")


@dataclass(frozen=True)
class Envelope:
    """One wrapped message: wrapper IDs, message number, field values (engineering units)."""

    source_id: int
    destination_id: int
    number: int
    values: dict = field(default_factory=dict)
    ack_requested: bool = False


# --- IDs ----------------------------------------------------------------------------------------


def compose_id(owning_id: int, local_id: int) -> int:
    """STANAG ID = Owning ID (MSB, 0…254) · 2^24 + local 24-bit ID (e.g. vehicle 0.1.1)."""
    if not 0 <= owning_id < RESERVED_OWNING_ID or not 0 <= local_id < 1 << 24:
        raise StanagEncodeError(f"bad ID parts owning={owning_id} local={local_id}")
    return (owning_id << 24) | local_id


def split_id(stanag_id: int) -> tuple[int, int]:
    """(owning_id, local 24-bit id) of a 4-byte STANAG ID."""
    _check_u4("ID", stanag_id)
    return stanag_id >> 24, stanag_id & 0xFFFFFF


def format_id(stanag_id: int) -> str:
    """Human-readable ID: 'broadcast' or 'owning:a.b.c' (bytes 2–4)."""
    if stanag_id == BROADCAST_ID:
        return "broadcast"
    owning, local = split_id(stanag_id)
    return f"{owning}:{local >> 16}.{(local >> 8) & 0xFF}.{local & 0xFF}"


def _check_u4(what: str, value: object) -> None:
    if not isinstance(value, int) or not 0 <= value <= 0xFFFFFFFF:
        raise StanagEncodeError(f"{what} {value!r} is not a 4-byte unsigned ID")


# --- properties and checksum ------------------------------------------------------------------


def message_properties(ack_requested: bool, checksum_bytes: int) -> int:
    """Message Properties word: ACK bit 15, IDD version 30 in 14:8, checksum code in 7:6."""
    if checksum_bytes not in _CHECKSUM_CODE:
        raise StanagEncodeError(f"checksum_bytes must be 0, 2 or 4, not {checksum_bytes!r}")
    ack = _ACK_BIT if ack_requested else 0
    return ack | IDD_VERSION << 8 | _CHECKSUM_CODE[checksum_bytes] << 6


def checksum(data: bytes | bytearray | memoryview, checksum_bytes: int) -> int:
    """Unsigned byte-wise sum of `data`, truncated to 2 or 4 bytes (§3.3.1.11)."""
    return sum(data) & ((1 << (8 * checksum_bytes)) - 1)


# --- encode ---------------------------------------------------------------------------------------


def encode_message(
    envelope: Envelope, checksum_bytes: int = 2, registry: Registry = REGISTRY
) -> bytes:
    """One wrapped message: 16-byte wrapper + data (+ checksum)."""
    _check_u4("source_id", envelope.source_id)
    _check_u4("destination_id", envelope.destination_id)
    props = message_properties(bool(envelope.ack_requested), checksum_bytes)
    try:
        compiled = registry.compiled(envelope.number)
    except StanagError as exc:
        raise StanagEncodeError(str(exc)) from None
    data = compiled.encode(envelope.values)
    if not 1 <= len(data) <= MAX_DATA_BYTES:
        raise StanagEncodeError(f"#{envelope.number}: {len(data)} data bytes outside 1…528")
    header = _HEADER.pack(
        SEQUENCE_UNUSED,
        len(data),
        envelope.source_id,
        envelope.destination_id,
        envelope.number,
        props,
    )
    message = header + data
    if checksum_bytes == 0:
        return message
    return message + checksum(message, checksum_bytes).to_bytes(checksum_bytes, "big")


def encode_datagram(
    envelopes: Sequence[Envelope], checksum_bytes: int = 2, registry: Registry = REGISTRY
) -> bytes:
    """Several messages back to back, each with its own wrapper and checksum (§3.3.1.6)."""
    if not envelopes:
        raise StanagEncodeError("a datagram needs at least one message")
    return b"".join(encode_message(e, checksum_bytes, registry) for e in envelopes)


# --- decode ---------------------------------------------------------------------------------------


def decode_message(
    data: bytes | bytearray | memoryview, offset: int = 0, registry: Registry = REGISTRY
) -> tuple[Envelope, int, int]:
    """Decode the message at `offset`: (envelope, checksum bytes used, offset of the next one)."""
    try:
        view = memoryview(data).cast("B")
    except (TypeError, ValueError) as exc:
        raise StanagDecodeError(f"datagram is not a contiguous byte buffer: {exc}") from None
    if type(offset) is not int or offset < 0:
        raise StanagDecodeError(f"offset must be an int ≥ 0, not {offset!r}")
    if len(view) - offset < WRAPPER_BYTES:
        raise StanagDecodeError(f"offset {offset}: {len(view) - offset} B left, wrapper needs 16")
    seq, length, src, dst, number, props = _HEADER.unpack_from(view, offset)
    if seq != SEQUENCE_UNUSED:
        raise StanagDecodeError(f"offset {offset}: sequence 0x{seq:04x}, expected 0xFFFF")
    if not 1 <= length <= MAX_DATA_BYTES:
        raise StanagDecodeError(f"offset {offset}: message length {length} outside 1…528")
    version, code = (props >> 8) & 0x7F, (props >> 6) & 0b11
    if version != IDD_VERSION or code not in _CHECKSUM_LEN or props & 0x3F:
        raise StanagDecodeError(f"offset {offset}: bad message properties 0x{props:04x}")
    nck = _CHECKSUM_LEN[code]
    data_start = offset + WRAPPER_BYTES
    end = data_start + length
    if len(view) < end + nck:
        raise StanagDecodeError(f"offset {offset}: truncated message #{number}")
    if nck:
        expected = int.from_bytes(view[end : end + nck], "big")
        if checksum(view[offset:end], nck) != expected:
            raise StanagDecodeError(f"offset {offset}: checksum mismatch in message #{number}")
    try:
        compiled = registry.compiled(number)
    except StanagError as exc:
        raise StanagDecodeError(f"offset {offset}: {exc}") from None
    values = compiled.decode(view[data_start:end])
    return Envelope(src, dst, number, values, bool(props & _ACK_BIT)), nck, end + nck


def decode_datagram(
    data: bytes | bytearray | memoryview, registry: Registry = REGISTRY
) -> list[Envelope]:
    """All messages of a datagram; StanagDecodeError on any malformation (nothing partial)."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise StanagDecodeError(f"datagram must be bytes, not {type(data).__name__}")
    size = memoryview(data).nbytes
    if size == 0:
        raise StanagDecodeError("empty datagram")
    out: list[Envelope] = []
    offset = 0
    while offset < size:
        envelope, _, offset = decode_message(data, offset, registry)
        out.append(envelope)
    return out

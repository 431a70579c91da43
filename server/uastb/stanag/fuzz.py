"""Decoder fuzzing inputs: valid datagrams of every message, random and mutated bytes, entry points.

Shared by tests/stanag/test_fuzz.py (driven by hypothesis' Random) and benchmarks/fuzz_stanag.py
(10⁶ inputs). Every function takes a ``random.Random`` so a run is reproducible from its seed.
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Callable

from uastb.domain import messages as m
from uastb.geo import LocalFrame
from uastb.stanag.adapters import WireAdapter
from uastb.stanag.codec import decode_body, message_def, registered_numbers
from uastb.stanag.pcap import read_pcap, write_pcap
from uastb.stanag.types import Field, Semantic
from uastb.stanag.wrapper import (
    WRAPPER_BYTES,
    Envelope,
    decode_datagram,
    decode_message,
    encode_datagram,
)

NUMBERS = registered_numbers()
ADAPTER = WireAdapter(LocalFrame(69.184143, 34.537651))
_HEADER = struct.Struct(">HHIIHH")
_CK_LEN = {0: 0, 1: 2, 2: 4}


# --- valid inputs -------------------------------------------------------------------------------


def _sample_value(f: Field, rng: random.Random) -> object:
    """An in-range value for any field."""
    if f.semantic in (Semantic.SCALED, Semantic.TIME):
        return rng.uniform(f.value_min, f.value_max)
    if f.semantic is Semantic.BAM:
        return rng.uniform(-math.pi, math.pi)
    if f.semantic is Semantic.FLOAT:
        return rng.uniform(-1e4, 1e4)
    if f.semantic is Semantic.STR:
        return "".join(rng.choice("ABCxyz019-") for _ in range(rng.randrange(f.wire.size)))
    if f.semantic is Semantic.BYTES:
        return rng.randbytes(f.wire.size)
    return rng.randint(f.wire.raw_min, f.wire.raw_max)


def full_envelope(number: int, rng: random.Random) -> Envelope:
    """Message `number` with every field present, random in-range values."""
    values = {f.name: _sample_value(f, rng) for f in message_def(number).fields}
    return Envelope(0x07000101, 0x0700FF01, number, values)


def domain_messages(rng: random.Random) -> list[tuple[int, int, m.Message]]:
    """(source, destination, message): one of every domain message type the adapter maps."""
    u = rng.uniform
    t = round(u(0, 10_000), 3)

    def xy() -> tuple[float, float]:
        return (u(-20_000, 20_000), u(-20_000, 20_000))

    wps = tuple(xy() for _ in range(rng.randint(1, 12)))
    tracks = tuple(
        m.ObstacleTrack(f"O{k}", t, *xy(), u(-20, 20), u(-20, 20), u(1, 900), rng.random() < 0.5)
        for k in range(rng.randint(0, 4))
    )
    slots = tuple((k, u(-500, 500), u(-500, 500)) for k in range(1, rng.randint(1, 5)))
    mode = rng.choice(list(m.FlightMode))
    uav = rng.randint(1, 40)
    gcs = m.GCS_ID
    return [
        (uav, gcs, m.StateReport(uav, t, *xy(), u(-3, 3), u(0, 60), u(-0.5, 0.5), mode)),
        (m.ENV_ID, uav, m.ObstacleTracks(t, tracks)),
        (m.ENV_ID, uav, m.TargetDetection(t, "T1", *xy())),
        (uav, gcs, m.TargetReport(uav, t, "T2", *xy())),
        (gcs, uav, m.SearchCommand(t, wps, u(10, 500))),
        (gcs, uav, m.LoiterCommand(t, xy(), u(50, 2000), rng.choice((-1, 1)), None)),
        (
            gcs,
            uav,
            m.FormationCommand(t, "R1", wps, True, 2, u(0, 5000), t, u(10, 40), slots),
        ),
        (uav, gcs, m.TourComplete(uav, t)),
        (gcs, uav, m.ReferenceBeacon(t)),
        (gcs, uav, m.Heartbeat(t)),
        (
            gcs,
            uav,
            m.LostLinkCommand(t, rng.choice(m.LOST_LINK_BEHAVIOURS), float(rng.randint(5, 120))),
        ),
        (gcs, uav, m.SteeringCommand(t, u(-3, 3), u(10, 50), u(100, 3000))),
        (gcs, uav, m.ModeCommand(t, 12)),
        (gcs, uav, m.PayloadCommand(t, u(-3, 3), u(-1.5, 0), u(0.05, 1.5), xy())),
        (gcs, uav, m.SensorCommand(t, "ir", "black_hot")),
        (uav, gcs, m.PayloadStatus(uav, t, 0.1, -0.2, 0.5, xy(), "eo", "white_hot")),
        (gcs, uav, m.AuthorisationRequest(t, uav, 0, 4, 1)),
        (uav, gcs, m.AuthorisationResponse(t, uav, 0, 5, 4, True)),
        (uav, gcs, m.CommandAck(t, 43, t, 0)),
        (gcs, uav, m.AgentTick(t, 7, *xy(), u(-3, 3), u(0, 60), u(-0.5, 0.5), 3, 99)),
        (uav, gcs, m.AgentTickDone(t, 7, u(0, 60), u(-0.5, 0.5), mode, 3, 0, 1000.0, 99)),
    ]


def valid_datagram(rng: random.Random) -> bytes:
    """A valid datagram: a domain message's (¾) or 1…4 full messages of any type (¼)."""
    if rng.random() < 0.75:
        return ADAPTER.encode(*rng.choice(domain_messages(rng)))
    envs = [full_envelope(rng.choice(NUMBERS), rng) for _ in range(rng.randint(1, 4))]
    return encode_datagram(envs, checksum_bytes=rng.choice((0, 2, 4)))


# --- random inputs -------------------------------------------------------------------------------


def _wrap(number: int, body: bytes, rng: random.Random, length: int | None = None) -> bytes:
    """A wrapper around `body` (correct checksum, so the body decoder is reached)."""
    props = rng.choice((0x1E00, 0x1E40, 0x1E80, 0x9E40))
    n = len(body) if length is None else length
    msg = _HEADER.pack(0xFFFF, n & 0xFFFF, 0x01000001, 0x0100FF00, number, props) + body
    nck = _CK_LEN[(props >> 6) & 3]
    return msg + (sum(msg) & ((1 << (8 * nck)) - 1)).to_bytes(nck, "big") if nck else msg


def random_pv_body(number: int, rng: random.Random) -> bytes:
    """A body with a random presence vector and random bytes of exactly the length it needs."""
    d = message_def(number)
    pv = rng.getrandbits(len(d.fields))
    if rng.random() < 0.05:
        pv = rng.getrandbits(8 * d.pv_bytes)  # may name undefined fields
    size = sum(f.wire.size for f in d.fields if pv >> f.bit & 1)
    return pv.to_bytes(d.pv_bytes, "big") + rng.randbytes(size)


def random_input(rng: random.Random) -> tuple[str, bytes]:
    """(kind, bytes): raw random bytes, or wrappers around random or random-PV bodies."""
    r = rng.random()
    if r < 0.4:
        return "random-bytes", rng.randbytes(rng.randrange(0, 600))
    if r < 0.6:
        body = rng.randbytes(rng.randint(1, 120))
        return "random-body", _wrap(rng.choice(NUMBERS), body, rng)
    count = rng.randint(1, 4)
    msgs = [
        _wrap(n, random_pv_body(n, rng), rng) for n in (rng.choice(NUMBERS) for _ in range(count))
    ]
    return "random-pv", b"".join(msgs)


# --- mutations -----------------------------------------------------------------------------------


def refix_checksums(buf: bytearray) -> None:
    """Recompute each message's checksum where its wrapper can still be walked."""
    off = 0
    while len(buf) - off >= WRAPPER_BYTES:
        _seq, length, _s, _d, _n, props = _HEADER.unpack_from(buf, off)
        nck = _CK_LEN.get((props >> 6) & 3)
        end = off + WRAPPER_BYTES + length
        if nck is None or end + nck > len(buf):
            return
        if nck:
            value = sum(buf[off:end]) & ((1 << (8 * nck)) - 1)
            buf[end : end + nck] = value.to_bytes(nck, "big")
        off = end + nck


def split_messages(data: bytes) -> list[bytes] | None:
    """The wrapped messages of a valid datagram, each with its own wrapper and checksum (None
    when it is not valid)."""
    try:
        out, off = [], 0
        while off < len(data):
            _env, _nck, nxt = decode_message(data, off)
            out.append(data[off:nxt])
            off = nxt
        return out
    except ValueError:
        return None


def _mutate_messages(kind: str, data: bytes, rng: random.Random) -> bytes:
    parts = split_messages(data) or [data]
    k = rng.randrange(len(parts))
    if kind == "drop-msg" and len(parts) > 1:
        del parts[k]
    elif kind == "dup-msg":
        parts.insert(k, parts[k])
    elif kind == "swap-msg":
        rng.shuffle(parts)
    elif kind == "pv-replace":
        number = int.from_bytes(parts[k][12:14], "big")
        if number in NUMBERS:
            parts[k] = _wrap(number, random_pv_body(number, rng), rng)
    return b"".join(parts)


_BYTE_MUTATIONS = ("flip", "truncate", "extend", "splice", "zero", "set-length")
_MESSAGE_MUTATIONS = ("drop-msg", "dup-msg", "swap-msg", "pv-replace")
MUTATIONS = _BYTE_MUTATIONS + _MESSAGE_MUTATIONS


def mutate(data: bytes, rng: random.Random, kind: str | None = None) -> tuple[str, bytes]:
    """(kind, mutated bytes) of a valid datagram; byte mutations mostly get fixed checksums."""
    kind = kind or rng.choice(MUTATIONS)
    if kind in _MESSAGE_MUTATIONS:
        return kind, _mutate_messages(kind, data, rng)
    buf = bytearray(data)
    if kind == "flip":
        for _ in range(rng.randint(1, 8)):
            pos = rng.randrange(8 * len(buf))
            buf[pos // 8] ^= 1 << (pos % 8)
    elif kind == "truncate":
        del buf[rng.randrange(len(buf)) :]
    elif kind == "extend":
        buf += rng.randbytes(rng.randint(1, 40))
    elif kind == "splice":
        at = rng.randrange(len(buf) + 1)
        buf[at:at] = rng.randbytes(rng.randint(1, 8))
    elif kind == "zero":
        at = rng.randrange(len(buf))
        buf[at : at + rng.randint(1, 6)] = bytes(min(6, len(buf) - at))
    else:  # set-length: an absurd Message Length in the first wrapper
        buf[2:4] = rng.choice((0, 1, 528, 529, 0xFFFF, rng.randrange(0x10000))).to_bytes(2, "big")
    if rng.random() < 0.8:
        refix_checksums(buf)
    return kind, bytes(buf)


def fuzz_input(rng: random.Random) -> tuple[str, bytes]:
    """Half random inputs, half mutated valid datagrams."""
    if rng.random() < 0.5:
        return random_input(rng)
    return mutate(valid_datagram(rng), rng)


# --- entry points ------------------------------------------------------------------------------


def _body(data: bytes) -> tuple[int, bytes]:
    """(message number, body) as a receiver would cut them from a wrapper, or a guess."""
    if len(data) >= WRAPPER_BYTES:
        number = int.from_bytes(data[12:14], "big")
        length = int.from_bytes(data[2:4], "big")
        return number, data[WRAPPER_BYTES : WRAPPER_BYTES + length]
    return NUMBERS[len(data) % len(NUMBERS)], data


def _pcap_input(data: bytes) -> bytes:
    """A capture of `data`; its bytes mutated (deterministically from `data`) half the time."""
    capture = write_pcap([(1.5, 0x01000001, 0x0100FF00, data)])
    if not data or data[0] & 1:
        return capture
    rng = random.Random(data)
    return mutate(capture, rng, rng.choice(_BYTE_MUTATIONS[:-1]))[1]


def _one(data: bytes) -> tuple[bytes]:
    return (data,)


Prepare = Callable[[bytes], tuple]
ENTRY_POINTS: dict[str, tuple[Prepare, Callable[..., object]]] = {
    "decode_datagram": (_one, decode_datagram),
    "decode_message": (lambda data: (data, 0), decode_message),
    "decode_body": (_body, decode_body),
    "WireAdapter.decode": (_one, ADAPTER.decode),
    "read_pcap": (lambda data: (_pcap_input(data),), read_pcap),
}
"""Every decoder entry point as (prepare, decode): ``decode(*prepare(fuzz_bytes))``. decode_body
gets the body cut from the input; read_pcap a capture of it (the capture mutated for half)."""

"""libpcap capture files of STANAG datagrams as UDP/IPv4 on port 4586 (pure bytes, no sockets).

Format: classic libpcap (magic 0xa1b2c3d4 big-endian, version 2.4, snaplen 65535, linktype 1 =
Ethernet), which tcpdump and Wireshark open. Each record is a synthetic Ethernet II frame
(EtherType 0x0800) → IPv4 (no options, DF, TTL 64, valid header checksum, identification =
record index mod 2^16) → UDP 4586 → 4586 (valid checksum) → the datagram.

Address mapping (deterministic and reversible): the IPv4 address *is* the 4-byte STANAG ID,
e.g. ID 0x07000101 (Owning ID 7, vehicle 0.1.1) ↔ 7.0.1.1, broadcast 0xFFFFFFFF ↔
255.255.255.255. MAC = 02:00:<IPv4 bytes> (locally administered), broadcast ff:ff:ff:ff:ff:ff.
Timestamps are the given seconds (simulation time; t = 0 shows as 1970-01-01 in viewers).
The reader accepts both byte orders, µs and ns magics, and linktypes 1 (Ethernet) and 228
(raw IPv4); frames that are not IPv4/UDP with port 4586 are skipped, malformed ones raise.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable
from typing import BinaryIO, NamedTuple

from uastb.stanag.types import StanagDecodeError, StanagEncodeError

PORT = 4586
LINKTYPE_ETHERNET = 1
LINKTYPE_IPV4 = 228
SNAPLEN = 65535
MAX_DATAGRAM = 65535 - 20 - 8

_GLOBAL = struct.Struct(">IHHiIII")
_MAGIC_US, _MAGIC_NS = 0xA1B2C3D4, 0xA1B23C4D
_IPV4 = struct.Struct(">BBHHHBBH4s4s")
_UDP = struct.Struct(">HHHH")
_ETH_BROADCAST = b"\xff" * 6

Address = int | str | bytes


class PcapRecord(NamedTuple):
    """One captured datagram: time (s), dotted source/destination IPv4, UDP payload."""

    t_s: float
    src_ip: str
    dst_ip: str
    datagram: bytes


def id_to_ip(stanag_id: int) -> str:
    """Dotted IPv4 address of a 4-byte STANAG ID (the same 32 bits)."""
    if not isinstance(stanag_id, int) or not 0 <= stanag_id <= 0xFFFFFFFF:
        raise StanagEncodeError(f"{stanag_id!r} is not a 4-byte STANAG ID")
    return ".".join(str(b) for b in stanag_id.to_bytes(4, "big"))


def ip_to_id(ip: str | bytes) -> int:
    """STANAG ID of a dotted or 4-byte IPv4 address."""
    return int.from_bytes(_ip_bytes(ip), "big")


def _ip_bytes(addr: Address) -> bytes:
    if isinstance(addr, int) and not isinstance(addr, bool):
        addr = id_to_ip(addr)
    if isinstance(addr, bytes | bytearray):
        if len(addr) != 4:
            raise StanagEncodeError(f"IPv4 address needs 4 bytes, got {len(addr)}")
        return bytes(addr)
    if isinstance(addr, str):
        parts = addr.split(".")
        if len(parts) == 4 and all(p.isdigit() and int(p) < 256 for p in parts):
            return bytes(int(p) for p in parts)
    raise StanagEncodeError(f"not an IPv4 address or STANAG ID: {addr!r}")


def _ones_complement_sum(data: bytes) -> int:
    if len(data) % 2:
        data += b"\0"
    total = sum(struct.unpack(f">{len(data) // 2}H", data))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return total


def _internet_checksum(data: bytes) -> int:
    """RFC 1071 checksum (one's complement of the one's complement sum of 16-bit words)."""
    return ~_ones_complement_sum(data) & 0xFFFF


def _udp_checksum(src: bytes, dst: bytes, udp: bytes) -> int:
    pseudo = src + dst + struct.pack(">BBH", 0, 17, len(udp))
    value = _internet_checksum(pseudo + udp)
    return value or 0xFFFF


def _mac(ip: bytes) -> bytes:
    return _ETH_BROADCAST if ip == b"\xff\xff\xff\xff" else b"\x02\x00" + ip


def _frame(index: int, src: bytes, dst: bytes, datagram: bytes) -> bytes:
    udp_len = 8 + len(datagram)
    udp0 = _UDP.pack(PORT, PORT, udp_len, 0) + datagram
    udp = _UDP.pack(PORT, PORT, udp_len, _udp_checksum(src, dst, udp0)) + datagram
    ip0 = _IPV4.pack(0x45, 0, 20 + udp_len, index & 0xFFFF, 0x4000, 64, 17, 0, src, dst)
    ip = ip0[:10] + _internet_checksum(ip0).to_bytes(2, "big") + ip0[12:]
    return _mac(dst) + _mac(src) + b"\x08\x00" + ip + udp


def _timestamp(t_s: float) -> tuple[int, int]:
    if not isinstance(t_s, int | float) or not math.isfinite(t_s) or t_s < 0:
        raise StanagEncodeError(f"pcap time must be finite and ≥ 0, got {t_s!r}")
    sec = math.floor(t_s)
    usec = round((t_s - sec) * 1e6)
    if usec >= 1_000_000:
        sec, usec = sec + 1, usec - 1_000_000
    if sec > 0xFFFFFFFF:
        raise StanagEncodeError(f"pcap time {t_s} beyond 2^32 s")
    return sec, usec


class PcapWriter:
    """Streams a libpcap file to a binary file object (global header written at construction)."""

    def __init__(self, fileobj: BinaryIO) -> None:
        self._f = fileobj
        self._count = 0
        self._f.write(_GLOBAL.pack(_MAGIC_US, 2, 4, 0, 0, SNAPLEN, LINKTYPE_ETHERNET))

    def write(self, t_s: float, src: Address, dst: Address, datagram: bytes) -> None:
        """One datagram from src to dst (STANAG IDs as int, or IPv4 as dotted str / 4 bytes)."""
        if not isinstance(datagram, bytes | bytearray) or len(datagram) > MAX_DATAGRAM:
            raise StanagEncodeError("datagram must be bytes of at most 65507 B")
        sec, usec = _timestamp(t_s)
        frame = _frame(self._count, _ip_bytes(src), _ip_bytes(dst), bytes(datagram))
        self._f.write(struct.pack(">IIII", sec, usec, len(frame), len(frame)) + frame)
        self._count += 1

    @property
    def count(self) -> int:
        """Records written so far."""
        return self._count


class _Buffer:
    def __init__(self) -> None:
        self.parts: list[bytes] = []

    def write(self, b: bytes) -> int:
        self.parts.append(b)
        return len(b)


def write_pcap(records: Iterable[tuple[float, Address, Address, bytes]]) -> bytes:
    """A whole libpcap file for (t_s, src, dst, datagram) records."""
    buf = _Buffer()
    writer = PcapWriter(buf)  # type: ignore[arg-type]
    for t_s, src, dst, datagram in records:
        writer.write(t_s, src, dst, datagram)
    return b"".join(buf.parts)


# --- reading -------------------------------------------------------------------------------------


def _global_header(data: bytes) -> tuple[str, float, int, int]:
    """(byte-order prefix, fraction unit in s, snaplen, linktype)."""
    if len(data) < _GLOBAL.size:
        raise StanagDecodeError("pcap shorter than its 24-byte global header")
    for order in (">", "<"):
        magic, major, _minor, _tz, _sig, snaplen, linktype = struct.unpack_from(
            order + "IHHiIII", data
        )
        if magic in (_MAGIC_US, _MAGIC_NS):
            if major != 2:
                raise StanagDecodeError(f"pcap version {major} unsupported")
            if linktype not in (LINKTYPE_ETHERNET, LINKTYPE_IPV4):
                raise StanagDecodeError(f"pcap linktype {linktype} unsupported")
            return order, (1e-6 if magic == _MAGIC_US else 1e-9), snaplen, linktype
    raise StanagDecodeError("not a libpcap file (bad magic)")


def _parse_ipv4(packet: bytes) -> tuple[str, str, bytes] | None:
    """(src, dst, UDP payload) for UDP port 4586, None for other traffic; raises if malformed."""
    if len(packet) < 20:
        raise StanagDecodeError("IPv4 header truncated")
    vihl, _tos, total, _ident, frag, _ttl, proto, _ck, src, dst = _IPV4.unpack_from(packet)
    ihl = 4 * (vihl & 0x0F)
    if vihl >> 4 != 4 or ihl < 20 or total < ihl or total > len(packet):
        raise StanagDecodeError("malformed IPv4 header")
    if _ones_complement_sum(packet[:ihl]) != 0xFFFF:
        raise StanagDecodeError("IPv4 header checksum mismatch")
    if proto != 17:
        return None
    if frag & 0x3FFF:
        raise StanagDecodeError("fragmented IPv4 packet")
    udp = packet[ihl:total]
    if len(udp) < 8:
        raise StanagDecodeError("UDP header truncated")
    sport, dport, ulen, uck = _UDP.unpack_from(udp)
    if ulen < 8 or ulen > len(udp):
        raise StanagDecodeError("bad UDP length")
    if PORT not in (sport, dport):
        return None
    udp = udp[:ulen]
    if uck and _ones_complement_sum(src + dst + struct.pack(">BBH", 0, 17, ulen) + udp) != 0xFFFF:
        raise StanagDecodeError("UDP checksum mismatch")
    return ".".join(map(str, src)), ".".join(map(str, dst)), udp[8:]


def _payload(frame: bytes, linktype: int) -> tuple[str, str, bytes] | None:
    if linktype == LINKTYPE_IPV4:
        return _parse_ipv4(frame)
    if len(frame) < 14:
        raise StanagDecodeError("Ethernet header truncated")
    if frame[12:14] != b"\x08\x00":
        return None
    return _parse_ipv4(frame[14:])


def read_pcap(data: bytes | bytearray | memoryview) -> list[PcapRecord]:
    """All UDP/IPv4 port-4586 datagrams of a libpcap file, in file order.

    Any malformed capture raises StanagDecodeError (and only that)."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise StanagDecodeError(f"pcap must be bytes, not {type(data).__name__}")
    try:
        data = memoryview(data).tobytes()
    except (TypeError, ValueError, BufferError) as exc:
        raise StanagDecodeError(f"pcap is not a readable byte buffer: {exc}") from None
    order, unit, snaplen, linktype = _global_header(data)
    rec = struct.Struct(order + "IIII")
    out: list[PcapRecord] = []
    pos = _GLOBAL.size
    while pos < len(data):
        if len(data) - pos < rec.size:
            raise StanagDecodeError(f"pcap record header truncated at byte {pos}")
        sec, frac, caplen, origlen = rec.unpack_from(data, pos)
        pos += rec.size
        if caplen != origlen or caplen > max(snaplen, SNAPLEN) or pos + caplen > len(data):
            raise StanagDecodeError(f"pcap record at byte {pos} truncated or oversized")
        parsed = _payload(data[pos : pos + caplen], linktype)
        pos += caplen
        if parsed is not None:
            src, dst, datagram = parsed
            out.append(PcapRecord(sec + frac * unit, src, dst, datagram))
    return out

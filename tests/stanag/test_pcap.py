"""pcap writer/reader: round trip, header/IPv4/UDP layout and checksums, ID ↔ address mapping,
rejection of malformed captures, and (only if installed) tcpdump/tshark can read the file."""

from __future__ import annotations

import io
import shutil
import struct
import subprocess

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uastb.stanag import (
    BROADCAST_ID,
    Envelope,
    StanagDecodeError,
    StanagEncodeError,
    decode_datagram,
    encode_datagram,
)
from uastb.stanag.pcap import PcapWriter, id_to_ip, ip_to_id, read_pcap, write_pcap

UAV, GCS = 0x07000101, 0x0700FF01


def _datagram(t_s: float) -> bytes:
    return encode_datagram([Envelope(UAV, GCS, 4000, {"time_stamp_s": t_s, "altitude_m": 100.0})])


def _ones_sum(data: bytes) -> int:
    data += b"\0" * (len(data) % 2)
    total = sum(struct.unpack(f">{len(data) // 2}H", data))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return total


def test_round_trip_with_ids_and_decodable_payloads():
    buf = io.BytesIO()
    w = PcapWriter(buf)
    times = [0.0, 0.1, 1.234567, 3600.5]
    for t in times:
        w.write(t, UAV, GCS, _datagram(t))
    w.write(4000.0, GCS, BROADCAST_ID, _datagram(1.0))
    assert w.count == 5
    recs = read_pcap(buf.getvalue())
    assert [r.t_s for r in recs[:4]] == pytest.approx(times, abs=1e-6)
    assert (recs[0].src_ip, recs[0].dst_ip) == ("7.0.1.1", "7.0.255.1")
    assert recs[4].dst_ip == "255.255.255.255" and ip_to_id(recs[4].dst_ip) == BROADCAST_ID
    for r, t in zip(recs, times, strict=False):
        assert r.datagram == _datagram(t)
        assert decode_datagram(r.datagram)[0].values["time_stamp_s"] == pytest.approx(t, abs=1e-3)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(0, 1e8, allow_nan=False),
            st.integers(0, 2**32 - 1),
            st.integers(0, 2**32 - 1),
            st.binary(max_size=600),
        ),
        max_size=5,
    )
)
def test_round_trip_property(records):
    out = read_pcap(write_pcap(records))
    assert len(out) == len(records)
    for (t, src, dst, payload), r in zip(records, out, strict=True):
        assert r.t_s == pytest.approx(t, abs=1e-6)
        assert (ip_to_id(r.src_ip), ip_to_id(r.dst_ip), r.datagram) == (src, dst, payload)


def test_file_layout_and_checksums():
    payload = _datagram(5.0)
    data = write_pcap([(5.25, "10.0.0.1", b"\x0a\x00\x00\x02", payload)])
    magic, major, minor, _, _, snaplen, linktype = struct.unpack_from(">IHHiIII", data)
    assert (magic, major, minor, snaplen, linktype) == (0xA1B2C3D4, 2, 4, 65535, 1)
    sec, usec, caplen, origlen = struct.unpack_from(">IIII", data, 24)
    assert (sec, usec) == (5, 250000) and caplen == origlen == 14 + 20 + 8 + len(payload)
    frame = data[40:]
    assert frame[12:14] == b"\x08\x00" and frame[:6] == b"\x02\x00\x0a\x00\x00\x02"
    ip = frame[14:34]
    assert ip[0] == 0x45 and ip[9] == 17 and _ones_sum(ip) == 0xFFFF
    assert struct.unpack_from(">H", ip, 2)[0] == 20 + 8 + len(payload)
    udp = frame[34:]
    assert struct.unpack_from(">HHH", udp) == (4586, 4586, 8 + len(payload))
    pseudo = ip[12:20] + struct.pack(">BBH", 0, 17, len(udp))
    assert _ones_sum(pseudo + udp) == 0xFFFF and udp[8:] == payload


def test_id_to_ip_mapping():
    assert id_to_ip(UAV) == "7.0.1.1" and id_to_ip(BROADCAST_ID) == "255.255.255.255"
    assert ip_to_id("7.0.1.1") == UAV and ip_to_id(b"\x07\x00\x01\x01") == UAV
    for bad in (-1, 2**32, "1.2.3", "1.2.3.256", b"\x01\x02", 1.5):
        with pytest.raises(StanagEncodeError):
            write_pcap([(0.0, bad, 1, b"x")])


def test_little_endian_nanosecond_capture_and_raw_ipv4_linktype():
    data = write_pcap([(2.5, UAV, GCS, b"hello")])
    frame = data[40:]
    le = struct.pack("<IHHiIII", 0xA1B23C4D, 2, 4, 0, 0, 65535, 228)
    le += struct.pack("<IIII", 2, 500_000_000, len(frame) - 14, len(frame) - 14) + frame[14:]
    (rec,) = read_pcap(le)
    assert rec.t_s == pytest.approx(2.5) and rec.datagram == b"hello"


def test_other_traffic_skipped():
    data = bytearray(write_pcap([(1.0, UAV, GCS, b"a"), (2.0, UAV, GCS, b"b")]))
    first = 40
    data[first + 12 : first + 14] = b"\x08\x06"  # ARP frame: not IPv4
    assert [r.datagram for r in read_pcap(bytes(data))] == [b"b"]


@pytest.mark.parametrize(
    "mutate",
    [
        lambda d: d[:20],
        lambda d: b"\x00\x00\x00\x00" + d[4:],
        lambda d: d[:-1],
        lambda d: d + b"\x00" * 5,
        lambda d: d[: 24 + 16 + 14 + 10] + bytes([d[64] ^ 1]) + d[65:],  # IP checksum byte
        lambda d: d[:-1] + bytes([d[-1] ^ 1]),  # payload → UDP checksum
        lambda d: d[:20] + struct.pack(">I", 105) + d[24:],  # linktype 105
    ],
)
def test_malformed_captures_rejected(mutate):
    data = write_pcap([(1.0, UAV, GCS, b"payload")])
    read_pcap(data)
    with pytest.raises(StanagDecodeError):
        read_pcap(mutate(data))


def test_bad_times_and_payloads_rejected():
    for bad in (-1.0, float("nan"), float("inf"), 2.0**33):
        with pytest.raises(StanagEncodeError):
            write_pcap([(bad, UAV, GCS, b"x")])
    with pytest.raises(StanagEncodeError):
        write_pcap([(0.0, UAV, GCS, "text")])


@pytest.mark.skipif(
    not (shutil.which("tcpdump") or shutil.which("tshark")), reason="tcpdump/tshark not installed"
)
def test_external_reader_opens_capture(tmp_path):
    path = tmp_path / "dli.pcap"
    path.write_bytes(write_pcap([(float(i), UAV, GCS, _datagram(float(i))) for i in range(3)]))
    tool = shutil.which("tcpdump")
    cmd = [tool, "-nn", "-r", str(path)] if tool else [shutil.which("tshark"), "-r", str(path)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=30, check=True).stdout
    assert out.count("4586") >= 3

"""A listen-only peer's session descriptions receive only: every audio section's direction loses
sending (sendrecv → recvonly, sendonly → inactive, none → recvonly), nothing else changes."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from uastb.comms.sdp import DIRECTIONS, listen_only, sends_audio

# an offer as Chromium writes it for one audio transceiver plus a data channel (trimmed)
OFFER = "\r\n".join(
    [
        "v=0",
        "o=- 4611731400430051336 2 IN IP4 127.0.0.1",
        "s=-",
        "t=0 0",
        "a=group:BUNDLE 0 1",
        "a=msid-semantic: WMS",
        "m=audio 9 UDP/TLS/RTP/SAVPF 111 63",
        "c=IN IP4 0.0.0.0",
        "a=rtcp:9 IN IP4 0.0.0.0",
        "a=ice-ufrag:abcd",
        "a=mid:0",
        "a=sendrecv",
        "a=rtpmap:111 opus/48000/2",
        "m=application 9 UDP/DTLS/SCTP webrtc-datachannel",
        "c=IN IP4 0.0.0.0",
        "a=mid:1",
        "a=sctp-port:5000",
        "",
    ]
)


def test_an_offer_to_send_and_receive_becomes_receive_only():
    out = listen_only(OFFER)
    assert sends_audio(OFFER) and not sends_audio(out)
    assert "a=recvonly" in out.split("\r\n") and "a=sendrecv" not in out
    before, after = OFFER.split("\r\n"), out.split("\r\n")
    assert len(before) == len(after)
    assert [a for a, b in zip(before, after, strict=True) if a != b] == ["a=sendrecv"]
    assert out.endswith("\r\n")  # line endings kept


def test_send_only_becomes_inactive_and_a_missing_direction_is_added():
    sdp = "v=0\ns=-\nm=audio 9 RTP/AVP 0\na=sendonly\nm=audio 9 RTP/AVP 0\na=mid:2\n"
    out = listen_only(sdp).split("\n")
    assert out[3] == "a=inactive"
    assert out[4:7] == ["m=audio 9 RTP/AVP 0", "a=mid:2", "a=recvonly"]  # default was sendrecv
    assert not sends_audio("\n".join(out))


def test_receiving_directions_and_other_media_are_left_alone():
    for d in ("recvonly", "inactive"):
        sdp = f"v=0\r\nm=audio 9 RTP/AVP 0\r\na={d}\r\n"
        assert listen_only(sdp) == sdp
    video = "v=0\r\nm=video 9 RTP/AVP 96\r\na=sendrecv\r\n"
    assert listen_only(video) == video  # only audio is voice


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(st.sampled_from(["audio", "video", "application"]), st.sampled_from(DIRECTIONS)),
        max_size=5,
    ),
    st.sampled_from(["\r\n", "\n"]),
)
def test_no_audio_section_sends_after_the_rewrite_and_it_is_idempotent(sections, nl):
    sdp = nl.join(["v=0", "s=-", *(f"m={m} 9 RTP/AVP 0{nl}a={d}" for m, d in sections)]) + nl
    out = listen_only(sdp)
    assert not sends_audio(out)
    assert listen_only(out) == out
    assert out.count(nl) == sdp.count(nl)  # every section had a direction: no line added

"""Voice rights in WebRTC session descriptions: a listen-only peer's SDP may only receive.

Voice is peer to peer, so the portal cannot stop a browser from sending audio; what it can do is
relay every offer and answer of a peer without the talk right with each audio section marked to
receive only (RFC 8866 §6.7 direction attributes, RFC 3264 offer/answer). The other side then
negotiates "send only" towards that peer and drops any audio the peer sends anyway, whatever
its browser runs. Pure text in, text out.
"""

from __future__ import annotations

DIRECTIONS = ("sendrecv", "sendonly", "recvonly", "inactive")
RECEIVE_ONLY = {"sendrecv": "recvonly", "sendonly": "inactive"}
"""A direction → the same direction with sending taken away."""


def _restrict(lines: list[str], restrict: bool) -> list[str]:
    """One section (session or media): its direction attribute without sending, if ``restrict``.
    A media section with no direction attribute is sendrecv by default (RFC 8866 §6.7): one is
    added."""
    if not restrict:
        return lines
    out, seen = [], False
    for line in lines:
        name = line[2:] if line.startswith("a=") else ""
        if name in DIRECTIONS:
            seen = True
            line = "a=" + RECEIVE_ONLY.get(name, name)
        out.append(line)
    if not seen and out and out[0].startswith("m="):
        out.append("a=recvonly")
    return out


def listen_only(sdp: str) -> str:
    """``sdp`` with every audio media section (and the session level) receiving only; other media
    sections (e.g. a data channel) are left as they are. Line endings are kept (CRLF or LF)."""
    newline = "\r\n" if "\r\n" in sdp else "\n"
    lines = sdp.split(newline)
    trailing = lines and lines[-1] == ""
    if trailing:
        lines = lines[:-1]
    sections: list[list[str]] = [[]]
    for line in lines:
        if line.startswith("m="):
            sections.append([])
        sections[-1].append(line)
    out: list[str] = []
    for k, section in enumerate(sections):
        audio = bool(section) and section[0].startswith("m=audio")
        out += _restrict(section, restrict=(k == 0) or audio)
    return newline.join(out) + (newline if trailing else "")


def sends_audio(sdp: str) -> bool:
    """Whether any audio section of ``sdp`` offers or agrees to send (sendrecv/sendonly)."""
    section_audio = False
    direction = None
    result = False
    for line in [*sdp.splitlines(), "m=end"]:
        if line.startswith("m="):
            if section_audio and direction in (None, "sendrecv", "sendonly"):
                result = True
            section_audio, direction = line.startswith("m=audio"), None
        elif line.startswith("a=") and line[2:] in DIRECTIONS:
            direction = line[2:]
    return result

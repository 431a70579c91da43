"""Operator comms as a service: its settings (chat server, ICE servers), the portal side of the
chat service (``PortalDirectory``: accounts, channel tables, the chat_messages table), the voice
relay (``VoiceHub``: who is in which voice channel, SDP/ICE between them) and ``Comms``, which
holds them at run time on ``PortalState.comms``; ``running(state)`` starts and stops it (the
app's lifespan, portal.app). The routes are in portal.routers.comms.

Voice is peer to peer (a mesh per channel): the portal only relays SDP/ICE between the
websockets of users who may listen on the channel, and marks a listener's session descriptions
receive-only (comms.sdp), so the talk right holds for the audio itself; by default no STUN/TURN
server is offered (host candidates, loopback/LAN), a TURN server comes from ``VoiceSettings``
(env ``UASTB_TURN_*``).
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import hashlib
import hmac
import itertools
import json
import os
import time
from collections.abc import AsyncIterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from fastapi import FastAPI, WebSocket
from sqlalchemy import func, select

from uastb.comms import sdp
from uastb.comms.chat import ChatError, ChatService, ChatSettings, body_problem, xmpp_localpart
from uastb.portal import channels as chan
from uastb.portal.db import ChatMessage, Database, User
from uastb.portal.state import PortalState
from uastb.record.events import EventKind

_TURN_TTL_S = 12 * 3600
MAX_ID = 2**62
"""Message ids and read marks above this cannot be SQLite integers: refused (422)."""


# -- settings -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class VoiceSettings:
    """ICE servers offered to browsers. None by default: host candidates only (loopback, LAN).

    ``turn_url`` (e.g. ``turn:turn.example:3478``) with either a static ``turn_username`` /
    ``turn_credential`` or a ``turn_secret`` shared with the TURN server (coturn
    ``use-auth-secret``: the portal hands out credentials valid for 12 h). ``relay_only`` forces
    all media through TURN. Env: UASTB_TURN_URL, _USERNAME, _CREDENTIAL, _SECRET, _RELAY_ONLY."""

    turn_url: str | None = None
    turn_username: str | None = None
    turn_credential: str | None = field(default=None, repr=False)
    turn_secret: str | None = field(default=None, repr=False)
    relay_only: bool = False

    @classmethod
    def from_env(cls, env: Mapping[str, str] = os.environ) -> VoiceSettings:
        def get(name: str) -> str | None:
            return env.get(f"UASTB_TURN_{name}") or None

        return cls(
            turn_url=get("URL"),
            turn_username=get("USERNAME"),
            turn_credential=get("CREDENTIAL"),
            turn_secret=get("SECRET"),
            relay_only=(get("RELAY_ONLY") or "").lower() in {"1", "true", "yes", "on"},
        )

    def rtc_config(self, user: str, now_s: float | None = None) -> dict:
        """The RTCPeerConnection configuration for ``user`` (iceServers, iceTransportPolicy)."""
        servers = []
        if self.turn_url:
            entry: dict[str, Any] = {"urls": [u.strip() for u in self.turn_url.split(",")]}
            if self.turn_secret:
                expiry = int((now_s if now_s is not None else time.time()) + _TURN_TTL_S)
                name = f"{expiry}:{user}"
                mac = hmac.new(self.turn_secret.encode(), name.encode(), hashlib.sha1).digest()
                entry |= {"username": name, "credential": base64.b64encode(mac).decode()}
            elif self.turn_username:
                entry |= {"username": self.turn_username, "credential": self.turn_credential or ""}
            servers.append(entry)
        policy = "relay" if self.relay_only and servers else "all"
        return {"iceServers": servers, "iceTransportPolicy": policy}


@dataclass(frozen=True)
class CommsSettings:
    """Chat (the test bed's Prosody) and voice (ICE servers) settings; defaults from env."""

    chat: ChatSettings = field(default_factory=ChatSettings.from_env)
    voice: VoiceSettings = field(default_factory=VoiceSettings.from_env)


# -- the portal side of the chat service ----------------------------------------------------------


def _row(m: ChatMessage) -> dict:
    return {
        "id": m.id,
        "session": m.session_id,
        "channel": m.channel,
        "sender": m.sender,
        "body": m.body,
        "via": m.via,
        "sent_at": m.sent_at.isoformat(),
    }


class PortalDirectory:
    """Accounts, channel tables and the chat_messages table, for the ChatService and routes."""

    def __init__(self, db: Database, sessions: Any = None) -> None:
        """``sessions``: the SessionManager, whose sessions record every message (replay)."""
        self.db = db
        self.sessions = sessions

    def accounts(self) -> dict[str, tuple[int, str, str]]:
        """Enabled accounts whose XMPP name is unique (names differing only in case get none):
        name → (id, role, stamp), the stamp a digest of the password hash (it changes with
        the portal password, so the XMPP password does too)."""
        cols = (User.id, User.name, User.role, User.password_hash)
        with self.db.session() as s:
            rows = s.execute(select(*cols).where(~User.disabled)).all()
        count: dict[str, int] = {}
        for _i, name, _r, _h in rows:
            count[xmpp_localpart(name)] = count.get(xmpp_localpart(name), 0) + 1
        return {
            n: (i, str(r), hashlib.sha256(h.encode()).hexdigest()[:32])
            for i, n, r, h in rows
            if count[xmpp_localpart(n)] == 1
        }

    @staticmethod
    def uavs(sess: Any) -> list[int]:
        return [u.id for u in sess.scenario.uavs]

    def channel_ids(self, sess: Any) -> list[str]:
        return [c.id for c in chan.channels(self.uavs(sess))]

    def rights(self, sess: Any, user: str, role: str, channel_id: str) -> tuple[bool, bool]:
        try:
            ch = chan.find(self.uavs(sess), channel_id)
        except KeyError:
            return (False, False)
        r = chan.rights(ch, user, role, sess.positions)
        return (r.listen, r.talk)

    def store_message(self, sid: int, channel: str, sender: str, body: str, via: str) -> dict:
        with self.db.session() as s:
            m = ChatMessage(session_id=sid, channel=channel, sender=sender, body=body, via=via)
            s.add(m)
            s.flush()
            row = _row(m)
        sess = self.sessions.sessions.get(sid) if self.sessions is not None else None
        if sess is not None:  # on the session's recording, on the sim-time axis
            sess.note(EventKind.CHAT, sender, channel=channel, text=body, via=via, id=row["id"])
        return row

    def history(self, sid: int, channel: str, after_id: int = 0, limit: int = 500) -> list[dict]:
        """The channel's messages since the session started, oldest first (the last ``limit``)."""
        q = (
            select(ChatMessage)
            .where(
                ChatMessage.session_id == sid,
                ChatMessage.channel == channel,
                ChatMessage.id > after_id,
            )
            .order_by(ChatMessage.id.desc())
            .limit(limit)
        )
        with self.db.session() as s:
            return [_row(m) for m in reversed(s.scalars(q).all())]

    def unread(self, sid: int, user: str, marks: Mapping[str, int]) -> dict[str, int]:
        """Per channel: messages by others above the user's read mark."""
        out = {}
        with self.db.session() as s:
            for channel, mark in marks.items():
                q = (
                    select(func.count())
                    .select_from(ChatMessage)
                    .where(
                        ChatMessage.session_id == sid,
                        ChatMessage.channel == channel,
                        ChatMessage.id > mark,
                        ChatMessage.sender != user,
                    )
                )
                out[channel] = s.scalar(q) or 0
        return out


# -- websocket connections and voice rooms --------------------------------------------------------

_conn_ids = itertools.count(1)


@dataclass(eq=False)
class Conn:
    """One comms websocket: its user, outgoing queue and the voice channel it is in."""

    user: str
    role: str
    sid: int
    queue: asyncio.Queue = field(default_factory=lambda: asyncio.Queue(maxsize=1000))
    id: str = field(default_factory=lambda: f"p{next(_conn_ids)}")
    voice: str | None = None  # channel id
    talk: bool = False
    ptt: bool = False
    tasks: set = field(default_factory=set)  # sends in flight

    def send(self, message: dict) -> None:
        with contextlib.suppress(asyncio.QueueFull):  # a stalled client loses messages
            self.queue.put_nowait(message)

    def peer(self) -> dict:
        return {"id": self.id, "user": self.user, "talk": self.talk, "ptt": self.ptt}


def _listen_only(data: Any) -> Any:
    """A listener's signalling data with its session description receiving only (comms.sdp):
    the talk right holds whatever the listener's browser runs."""
    desc = data.get("sdp") if isinstance(data, dict) else None
    if isinstance(desc, dict) and isinstance(desc.get("sdp"), str):
        return data | {"sdp": desc | {"sdp": sdp.listen_only(desc["sdp"])}}
    return data


class VoiceHub:
    """Who is in which voice channel (a mesh per session channel) and signalling between them."""

    def __init__(self) -> None:
        self.rooms: dict[tuple[int, str], dict[str, Conn]] = {}

    def members(self, sid: int, channel: str) -> list[Conn]:
        return list(self.rooms.get((sid, channel), {}).values())

    def join(self, conn: Conn, channel: str, talk: bool) -> None:
        """Enter ``channel``; the newcomer offers to everyone already there."""
        self.leave(conn)
        room = self.rooms.setdefault((conn.sid, channel), {})
        conn.voice, conn.talk, conn.ptt = channel, talk, False
        existing = [c.peer() for c in room.values()]
        room[conn.id] = conn
        conn.send({"type": "voice_joined", "channel": channel, "you": conn.id, "peers": existing})
        for other in room.values():
            if other is not conn:
                other.send({"type": "voice_peer_joined", "channel": channel, "peer": conn.peer()})

    def leave(self, conn: Conn, reason: str = "") -> None:
        if conn.voice is None:
            return
        room = self.rooms.get((conn.sid, conn.voice), {})
        room.pop(conn.id, None)
        for other in room.values():
            other.send({"type": "voice_peer_left", "channel": conn.voice, "peer": conn.id})
        conn.send({"type": "voice_left", "channel": conn.voice, "reason": reason})
        if not room:
            self.rooms.pop((conn.sid, conn.voice), None)
        conn.voice, conn.ptt = None, False

    def relay(self, conn: Conn, to: str, data: Any) -> bool:
        """Pass SDP/ICE ``data`` to peer ``to`` if both are in the same voice channel."""
        if conn.voice is None:
            return False
        target = self.rooms.get((conn.sid, conn.voice), {}).get(to)
        if target is None:
            return False
        if not conn.talk:
            data = _listen_only(data)
        target.send({"type": "rtc", "from": conn.id, "channel": conn.voice, "data": data})
        return True

    def set_ptt(self, conn: Conn, on: bool) -> None:
        conn.ptt = bool(on) and conn.talk
        for other in self.members(conn.sid, conn.voice or ""):
            other.send({"type": "ptt", "channel": conn.voice, "peer": conn.id, "on": conn.ptt})


# -- the comms state on PortalState.comms ---------------------------------------------------------


class Comms:
    """Everything comms needs at run time: chat service, directory, voice hub, read marks."""

    def __init__(self, state: PortalState, settings: CommsSettings) -> None:
        portal = state.settings
        self.settings = settings
        self.directory = PortalDirectory(state.db, state.sessions)
        self.chat = ChatService(
            self.directory,
            portal.secret_key,
            lambda: state.sessions.sessions,
            portal.data_dir,
            settings.chat,
            supervisor=state.supervisor,
        )
        self.voice = VoiceHub()
        self.read: dict[tuple[int, str, str], int] = {}
        self._start: asyncio.Task | None = None

    async def start(self) -> None:
        """Start the chat service in the background (the portal serves meanwhile)."""
        self._start = asyncio.create_task(self.chat.start(), name="chat-start")

    async def stop(self) -> None:
        if self._start is not None and not self._start.done():
            self._start.cancel()
        if self._start is not None:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._start
        await self.chat.stop()

    async def channels(self, sess: Any, name: str, role: str) -> list[dict]:
        """The session's channels with the user's rights, unread counts and room JIDs."""
        table = chan.channels(PortalDirectory.uavs(sess))
        rights = {c.id: self.directory.rights(sess, name, role, c.id) for c in table}
        marks = {c: self.read.get((sess.id, name, c), 0) for c, r in rights.items() if r[0]}
        unread = await asyncio.to_thread(self.directory.unread, sess.id, name, marks)
        return [
            {
                "id": c.id,
                "title": c.title,
                "uav_id": c.uav_id,
                "listen": rights[c.id][0],
                "talk": rights[c.id][1],
                "unread": unread.get(c.id, 0),
                "room": self.chat.room_jid(sess.id, c.id),
            }
            for c in table
        ]

    def mark_read(self, sid: int, user: str, channel: str, upto: int) -> None:
        key = (sid, user, channel)
        self.read[key] = min(MAX_ID, max(self.read.get(key, 0), int(upto)))


@contextlib.asynccontextmanager
async def running(state: PortalState) -> AsyncIterator[Comms]:
    """The comms service for the app's lifetime (one of the app's lifespan steps): made with
    ``state.comms_settings`` (defaults from env), started in the background, on
    ``state.comms`` until it is stopped. Needs the accounts layer and the session manager."""
    comms = Comms(state, state.comms_settings or CommsSettings())
    state.comms = comms
    await comms.start()
    try:
        yield comms
    finally:
        await comms.stop()


def install_comms(app: FastAPI, settings: CommsSettings | None = None) -> None:
    """Set the settings the comms service of an app from ``create_app`` starts with (which runs
    it in its lifespan and serves its routes): call before the app starts (a test replacing
    the chat server's or the ICE servers' settings)."""
    PortalState.of(app).comms_settings = settings


# -- the comms websocket's messages (portal.routers.comms.comms_socket) ---------------------------


async def writer(websocket: WebSocket, conn: Conn) -> None:
    """Send the connection's queued messages, in order, until cancelled."""
    while True:
        message = await conn.queue.get()
        await websocket.send_text(json.dumps(message, separators=(",", ":")))


async def watch_rights(comms: Comms, sess: Any, conn: Conn, last: list[dict]) -> None:
    """Re-send the channel list when seats change rights; leave voice that is no longer allowed."""
    key = [(c["id"], c["listen"], c["talk"]) for c in last]
    while True:
        await asyncio.sleep(1.0)
        now = [(cid, *comms.directory.rights(sess, conn.user, conn.role, cid)) for cid, *_ in key]
        if now == key:
            continue
        key = now
        channels = await comms.channels(sess, conn.user, conn.role)
        conn.send({"type": "channels", "channels": channels})
        if conn.voice is not None:
            listen, talk = comms.directory.rights(sess, conn.user, conn.role, conn.voice)
            if not listen:
                comms.voice.leave(conn, "you may no longer listen on this channel")
            elif talk != conn.talk:
                comms.voice.join(conn, conn.voice, talk)


def send_error(conn: Conn, msg: dict, status: int, reason: str) -> None:
    """Answer the client's message ``msg`` with an error (its ``ref`` echoed)."""
    conn.send({"type": "error", "status": status, "reason": reason, "ref": msg.get("ref")})


async def handle(comms: Comms, sess: Any, conn: Conn, msg: dict) -> None:
    """One client message: send, read, voice_join, voice_leave, rtc, ptt or ping."""
    kind, channel = msg.get("type"), str(msg.get("channel", ""))
    if kind == "ping":
        conn.send({"type": "pong"})
        return
    if kind in ("send", "read", "voice_join"):
        if channel not in comms.directory.channel_ids(sess):
            send_error(conn, msg, 404, f"no channel {channel!r} in session {sess.id}")
            return
        listen, talk = comms.directory.rights(sess, conn.user, conn.role, channel)
        if not (talk if kind == "send" else listen):
            verb = "talk" if kind == "send" else "listen"
            send_error(conn, msg, 403, f"a {conn.role} in this seat may not {verb} on {channel!r}")
            return
        if kind == "send":
            task = asyncio.create_task(_send(comms, sess, conn, channel, msg))
            conn.tasks.add(task)
            task.add_done_callback(conn.tasks.discard)
        elif kind == "read":
            upto = msg.get("upto") or 0
            if isinstance(upto, bool) or not isinstance(upto, int) or not 0 <= upto <= MAX_ID:
                send_error(conn, msg, 422, f"upto must be a message id (an integer 0…{MAX_ID})")
                return
            comms.mark_read(sess.id, conn.user, channel, upto)
        else:
            comms.voice.join(conn, channel, talk)
    elif kind == "voice_leave":
        comms.voice.leave(conn)
    elif kind == "rtc":
        if not comms.voice.relay(conn, str(msg.get("to", "")), msg.get("data")):
            send_error(conn, msg, 409, "that peer is not in your voice channel")
    elif kind == "ptt":
        if conn.voice is None or not conn.talk:
            send_error(conn, msg, 403, "you may not talk on this voice channel")
            return
        comms.voice.set_ptt(conn, bool(msg.get("on")))
    else:
        send_error(conn, msg, 400, f"unknown message type {kind!r}")


async def _send(comms: Comms, sess: Any, conn: Conn, channel: str, msg: dict) -> None:
    body = msg.get("body", "")
    problem = body_problem(body) if isinstance(body, str) else "body must be a string"
    if problem is not None:
        send_error(conn, msg, 422, problem)
        return
    try:
        stored = await comms.chat.post(sess, conn.user, channel, body)
    except ChatError as exc:
        send_error(conn, msg, 503, str(exc))
        return
    conn.send({"type": "sent", "ref": msg.get("ref"), "id": stored["id"]})

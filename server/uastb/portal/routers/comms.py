"""Operator comms routes: session channels, chat history and posting, XMPP accounts, and the
comms websocket (text chat plus WebRTC push-to-talk signalling).

Rights come from the channel table (portal.channels); every route states ``Perm.CHAT`` in its
signature and checks the per-channel right before acting (403 with a reason otherwise). The
service behind them (chat, directory, voice relay, settings) is portal.comms_service, run by the
app's lifespan.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Response, WebSocket, WebSocketDisconnect
from pydantic import Field, field_validator

from uastb.comms.chat import MAX_BODY, ChatError, Listener, body_problem
from uastb.portal import comms_service as svc
from uastb.portal.comms_service import MAX_ID, Comms, Conn
from uastb.portal.deps import (
    ApiModel,
    AuthUser,
    BodyModel,
    SessionDep,
    require,
    websocket_user,
)
from uastb.portal.errors import Forbidden, NotFound, Unavailable
from uastb.portal.roles import Perm
from uastb.portal.sessions import TrainingSession
from uastb.portal.state import PortalState, StateDep

router = APIRouter(prefix="/api/comms", tags=["comms"])

# -- models ---------------------------------------------------------------------------------------


class ChannelOut(ApiModel):
    id: str
    title: str
    uav_id: int | None
    listen: bool
    talk: bool
    unread: int = Field(description="messages by others since the caller last read the channel")
    room: str = Field(description="the channel's XMPP MUC room JID")


class MessageOut(ApiModel):
    id: int
    session: int
    channel: str
    sender: str
    body: str
    via: str = Field(description='"portal" (sent from the HCI) or "xmpp" (an XMPP client)')
    sent_at: str


class PostIn(BodyModel):
    body: str = Field(description=f"at most {MAX_BODY} characters, no control characters")

    @field_validator("body")
    @classmethod
    def _sendable(cls, body: str) -> str:
        problem = body_problem(body)
        if problem is not None:
            raise ValueError(problem)
        return body


class ReadIn(BodyModel):
    upto: int = Field(ge=0, le=MAX_ID)


class XmppStatus(ApiModel):
    available: bool
    reason: str
    domain: str
    muc_domain: str
    host: str
    port: int | None
    tls: bool = Field(description="the server requires STARTTLS")
    fingerprint_sha256: str | None = Field(
        description="SHA-256 fingerprint of the server's certificate, to compare with the "
        "one an XMPP client shows"
    )


class StatusOut(ApiModel):
    xmpp: XmppStatus
    turn: bool = Field(description="a TURN server is configured")
    relay_only: bool


class XmppAccountOut(XmppStatus):
    """The caller's own XMPP account (shown to them only; not stored by the portal)."""

    jid: str
    password: str
    rooms: list[str] = Field(description="rooms the caller may join now")


# -- dependencies ---------------------------------------------------------------------------------

Chatter = Annotated[AuthUser, Depends(require(Perm.CHAT))]


def get_comms(state: StateDep) -> Comms:
    """The running comms service; 503 while it is not running."""
    if state.comms is None:
        raise Unavailable("comms not running")
    return state.comms


CommsDep = Annotated[Comms, Depends(get_comms)]


def _check(comms: Comms, sess: TrainingSession, user: AuthUser, channel: str, need: str) -> None:
    """404 for an unknown channel, 403 (with the reason) without the right ``need``."""
    if channel not in comms.directory.channel_ids(sess):
        raise NotFound(f"session {sess.id} has no {channel}")
    listen, talk = comms.directory.rights(sess, user.name, str(user.role), channel)
    if (listen, talk)[need == "talk"]:
        return
    raise Forbidden(
        f"a {user.role} in this seat may not {need} on channel {channel!r}",
        required=f"{need} on {channel}",
    )


# -- REST -----------------------------------------------------------------------------------------


@router.get("/status", response_model=StatusOut)
async def comms_status(user: Chatter, comms: CommsDep):
    """Whether the test bed's XMPP chat server runs (and where), and the voice settings."""
    v = comms.settings.voice
    return {"xmpp": comms.chat.status(), "turn": bool(v.turn_url), "relay_only": v.relay_only}


@router.get("/xmpp-account", response_model=XmppAccountOut)
async def xmpp_account(response: Response, user: Chatter, comms: CommsDep, state: StateDep):
    """The caller's XMPP account on the chat server (made on first request), for a standard
    XMPP client: JID, password, server, and the session rooms they may join."""
    try:
        creds = await comms.chat.provision(user.name)
    except ChatError as exc:
        raise Unavailable(str(exc)) from None
    rooms = []
    for sess in state.sessions.sessions.values():
        for cid in comms.directory.channel_ids(sess):
            if comms.directory.rights(sess, user.name, str(user.role), cid)[0]:
                rooms.append(comms.chat.room_jid(sess.id, cid))
    response.headers["Cache-Control"] = "no-store"
    return creds | {"rooms": rooms}


@router.get("/{session_id}/channels", response_model=list[ChannelOut])
async def list_channels(user: Chatter, comms: CommsDep, sess: SessionDep):
    """The session's channels with the caller's rights and unread counts."""
    return await comms.channels(sess, user.name, str(user.role))


@router.get("/{session_id}/channels/{channel}/messages", response_model=list[MessageOut])
async def channel_history(
    channel: str,
    user: Chatter,
    comms: CommsDep,
    sess: SessionDep,
    after_id: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
    limit: Annotated[int, Query(ge=1, le=2000)] = 500,
):
    """The channel's messages since the session started (needs the listen right)."""
    _check(comms, sess, user, channel, "listen")
    return await asyncio.to_thread(comms.directory.history, sess.id, channel, after_id, limit)


@router.post(
    "/{session_id}/channels/{channel}/messages", response_model=MessageOut, status_code=201
)
async def post_message(
    channel: str, body: PostIn, user: Chatter, comms: CommsDep, sess: SessionDep
):
    """Say something on the channel (needs the talk right); it goes to the XMPP room too."""
    _check(comms, sess, user, channel, "talk")
    try:
        return await comms.chat.post(sess, user.name, channel, body.body)
    except ChatError as exc:
        raise Unavailable(str(exc)) from None


@router.post("/{session_id}/channels/{channel}/read", status_code=204)
async def mark_read(channel: str, body: ReadIn, user: Chatter, comms: CommsDep, sess: SessionDep):
    """The caller has read the channel up to message ``upto`` (unread counts start after it)."""
    _check(comms, sess, user, channel, "listen")
    comms.mark_read(sess.id, user.name, channel, body.upto)
    return Response(status_code=204)


# -- the websocket --------------------------------------------------------------------------------


@router.websocket("/{sid}/ws")
async def comms_socket(websocket: WebSocket, sid: int):
    """Chat and voice signalling for one session (cookie, bearer header or ``?token=``).

    Server → client: hello, message, channels, voice_joined, voice_peer_joined, voice_peer_left,
    voice_left, rtc, ptt, sent, error. Client → server: send {channel, body, ref}, read
    {channel, upto}, voice_join {channel}, voice_leave, rtc {to, data}, ptt {on}, ping."""
    user = await websocket_user(websocket, Perm.CHAT, "use comms")
    if user is None:
        return
    state = PortalState.of(websocket.app)
    comms = state.comms
    sess = state.sessions.sessions.get(sid)
    if comms is None or sess is None:
        await websocket.close(code=4404, reason=f"no session {sid} (or comms not running)")
        return
    await websocket.accept()
    conn = Conn(user.name, str(user.role), sid)
    listener = Listener(user.name, str(user.role), lambda m: conn.send({"type": "message", **m}))
    comms.chat.subscribe(sid, listener)
    channels = await comms.channels(sess, conn.user, conn.role)
    conn.send(
        {
            "type": "hello",
            "me": {"name": user.name, "role": str(user.role), "peer": conn.id},
            "channels": channels,
            "rtc": comms.settings.voice.rtc_config(user.name),
            "xmpp": comms.chat.status(),
        }
    )
    tasks = [
        asyncio.create_task(svc.writer(websocket, conn)),
        asyncio.create_task(svc.watch_rights(comms, sess, conn, channels)),
    ]
    holding = asyncio.create_task(comms.chat.hold(user.name))  # log the user in to XMPP
    try:
        while True:
            raw = await websocket.receive_text()
            try:
                msg = json.loads(raw)
            except ValueError:
                conn.send({"type": "error", "reason": "not JSON"})
                continue
            if not isinstance(msg, dict):
                conn.send({"type": "error", "status": 400, "reason": "not a JSON object"})
                continue
            try:
                await svc.handle(comms, sess, conn, msg)
            except (ValueError, TypeError) as exc:  # a field of the wrong kind: say so, go on
                svc.send_error(conn, msg, 400, f"bad {msg.get('type')!r} message: {exc}")
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        comms.chat.unsubscribe(sid, listener)
        comms.voice.leave(conn)
        holding.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            if await holding:
                comms.chat.release(user.name)
        tasks += list(conn.tasks)
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        with contextlib.suppress(Exception):
            await websocket.close()

"""The 3D view as a service: who may see which 3D view of a session (``access``: seat and role
checks), the loopback viser server (``running``: started and stopped by the app's lifespan, on
``PortalState.view3d``), its client page and the websocket proxy to it, and the scene of a
recording at a sim time (replay). The routes are in portal.routers.view3d.

viser has no authentication, so it listens on 127.0.0.1 only (uastb.viz.server) and every
browser reaches it through the portal's routes, which check the user, the session and the seat:

* instructors and mission commanders see every session (with ground truth for VIEW_TRUTH);
* anyone else needs a seat in that session, and the seat's permissions (the position's, within
  the role's) decide: VIEW_MAP for the 3D situational view, VIEW_SENSOR for payload frustums
  and for the sensor camera. A planner's seat gets the map view without sensor data.

Replays have no seats: VIEW_MAP of the role for the 3D view, VIEW_SENSOR for the sensor camera;
a session of before a restart works (its recording outlives it).
"""

from __future__ import annotations

import asyncio
import contextlib
import re
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Literal

from fastapi import FastAPI, WebSocket
from starlette.concurrency import run_in_threadpool

from uastb.portal.deps import AuthUser
from uastb.portal.errors import Forbidden, Invalid, NotFound
from uastb.portal.roles import COMMAND_ROLES, Role
from uastb.portal.sessions import SessionError, TrainingSession
from uastb.portal.state import PortalState
from uastb.record.store import Recording, RecordingError
from uastb.scenario.schema import Scenario
from uastb.views.flags import ViewFlags
from uastb.viz.server import View3DServer

KEY_RE = re.compile(r"^[A-Za-z0-9_-]{8,64}$")
Kind = Literal["map", "sensor"]
PAGE_HEADERS = {
    "Cache-Control": "private, max-age=600",
    "X-Frame-Options": "SAMEORIGIN",
    "Content-Security-Policy": "frame-ancestors 'self'",
    "Referrer-Policy": "same-origin",
}


# -- access ---------------------------------------------------------------------------------------
def view_flags(user_name: str, role: Role | str, sess: TrainingSession, kind: str) -> ViewFlags:
    """What this user may see of the session in a view of ``kind``; raises Forbidden otherwise."""
    role = Role(role)
    seat = sess.seats.seat_of(user_name)
    if role not in COMMAND_ROLES and seat is None:
        raise Forbidden(f"{user_name} holds no seat in session {sess.id}")
    return _allowed(ViewFlags.of(role, None if seat is None else seat.position), kind, "seat")


def replay_flags(role: Role | str, kind: str) -> ViewFlags:
    """What a role may see of a recording in a view of ``kind`` (no seats in a replay)."""
    return _allowed(ViewFlags.of(role), kind, "role")


def _allowed(flags: ViewFlags, kind: str, who: str) -> ViewFlags:
    if not flags.map:
        raise Forbidden(f"this {who} may not view the map")
    if kind == "sensor" and not flags.sensor:
        raise Forbidden(f"this {who} may not view sensor output")
    return flags


def recording_path(state: PortalState, session_id: int) -> Path | None:
    """The session's recording file, if there is one."""
    path = state.sessions.recording_path(session_id)
    return path if path is not None and path.is_file() else None


def is_replay(state: PortalState, user: AuthUser, session_id: int, key: str) -> bool:
    """The key was put in replay mode, by this user, for this session."""
    view = server(state).state_of(key)
    return (
        view is not None
        and view.replay_t_s is not None
        and view.user == user.name
        and view.session_id == session_id
    )


def access(
    state: PortalState,
    user: AuthUser,
    session_id: int,
    kind: str,
    key: str | None,
    replay: bool = False,
) -> tuple[TrainingSession | None, ViewFlags]:
    """(live session or None, view flags) of a view; raises NotFound or Forbidden."""
    if kind not in ("map", "sensor"):
        raise NotFound(f"no 3D view {kind!r}")
    if key is not None and not KEY_RE.match(key):
        raise NotFound("a view key is 8–64 letters, digits, '-' or '_'")
    if replay:
        flags = replay_flags(user.role, kind)
        if recording_path(state, session_id) is None:
            raise NotFound(f"no recording of session {session_id}")
        return None, flags
    try:
        sess = state.sessions.get(session_id)
    except SessionError as exc:
        raise NotFound(str(exc)) from None
    return sess, view_flags(user.name, user.role, sess, kind)


def replay_scene(state: PortalState, session_id: int, t_s: float) -> tuple[Scenario, object]:
    """The recorded scenario and the snapshot of the frame at ``t_s`` (None before any)."""
    path = recording_path(state, session_id)
    if path is None:
        raise NotFound(f"no recording of session {session_id}")
    try:
        with Recording(path) as rec:
            scenario = Scenario.model_validate(rec.meta["scenario"])
            got = rec.frame_at(t_s)
    except (RecordingError, KeyError, ValueError) as exc:
        raise Invalid(str(exc)) from None
    if got is None:
        return scenario, None
    return scenario, got[1]


# -- the viser server -----------------------------------------------------------------------------
def server(state: PortalState) -> View3DServer:
    """The app's viser server (made by ``make_server``)."""
    viz = state.view3d
    if viz is None:
        raise RuntimeError("the 3D view is not installed (portal.app.create_app installs it)")
    return viz


def started(state: PortalState) -> View3DServer:
    """The viser server, started if it was not (blocking: call in a thread)."""
    viz = server(state)
    if not viz.running:
        viz.start()
    return viz


def make_server(
    state: PortalState, rate_hz: float = 10.0, extrapolate: bool = True
) -> View3DServer:
    """The loopback viser server of the app's sessions and recordings, on ``state.view3d``."""

    def source(session_id: int):
        sess = state.sessions.sessions.get(session_id)
        return None if sess is None else (sess.snapshot, sess.scenario)

    viz = View3DServer(
        source,
        rate_hz=rate_hz,
        extrapolate=extrapolate,
        recording=lambda session_id: state.sessions.recording_path(session_id),
    )
    state.view3d = viz
    state.view3d_pages = {}
    return viz


@contextlib.asynccontextmanager
async def running(state: PortalState) -> AsyncIterator[View3DServer]:
    """The viser server for the app's lifetime (one of the app's lifespan steps)."""
    viz = server(state)
    await run_in_threadpool(viz.start)
    try:
        yield viz
    finally:
        await run_in_threadpool(viz.stop)


def install_view3d(app: FastAPI, rate_hz: float = 10.0, extrapolate: bool = True) -> View3DServer:
    """The app's viser server: the one ``create_app`` made and runs in its lifespan (a test's
    handle on it); on an app without one, a server made here, started by the first page."""
    state = PortalState.of(app)
    if state.view3d is not None:
        return state.view3d
    return make_server(state, rate_hz, extrapolate)


# -- the viser client page (HTTP proxy) and the websocket proxy -----------------------------------
async def fetch_page(port: int, gzip: bool, timeout_s: float = 10.0) -> tuple[bytes, str]:
    """GET / from the loopback viser server: (body, content-encoding)."""
    reader, writer = await asyncio.wait_for(asyncio.open_connection("127.0.0.1", port), timeout_s)
    try:
        enc = "gzip" if gzip else "identity"
        writer.write(
            f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nAccept-Encoding: {enc}\r\n"
            "Connection: close\r\n\r\n".encode()
        )
        await writer.drain()
        head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), timeout_s)
        lines = head.decode("latin-1").split("\r\n")
        if " 200 " not in lines[0] + " ":
            raise RuntimeError(f"viser answered {lines[0]!r}")
        headers = {
            k.lower(): v.strip() for k, _, v in (ln.partition(":") for ln in lines[1:] if ln)
        }
        body = await asyncio.wait_for(reader.readexactly(int(headers["content-length"])), timeout_s)
        return body, headers.get("content-encoding", "identity")
    finally:
        writer.close()
        with contextlib.suppress(Exception):
            await writer.wait_closed()


async def page(state: PortalState, viz: View3DServer, gzip: bool) -> tuple[bytes, str]:
    """The viser client page (fetched once per server port and encoding)."""
    cache = state.view3d_pages
    entry = cache.get((viz.port, gzip))
    if entry is None:
        entry = cache[(viz.port, gzip)] = await fetch_page(viz.port, gzip)
    return entry


async def pump(websocket: WebSocket, upstream_url: str) -> None:
    """Relay the browser's websocket to viser's (``upstream_url``) until either side closes."""
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed

    offered = [p for p in websocket.scope.get("subprotocols", []) if p.startswith("viser-v")]
    try:
        upstream = await connect(
            upstream_url,
            subprotocols=offered or None,
            max_size=None,
            compression=None,
            open_timeout=5,
            ping_interval=None,
        )
    except (OSError, TimeoutError, ConnectionClosed) as exc:
        await websocket.close(code=1011, reason=f"3D view unavailable: {type(exc).__name__}")
        return
    await websocket.accept(subprotocol=upstream.subprotocol)

    async def down() -> None:  # viser → browser
        async for msg in upstream:
            if isinstance(msg, bytes):
                await websocket.send_bytes(msg)
            else:
                await websocket.send_text(msg)

    async def up() -> None:  # browser → viser
        while True:
            msg = await websocket.receive()
            if msg["type"] == "websocket.disconnect":
                return
            if msg.get("bytes") is not None:
                await upstream.send(msg["bytes"])
            elif msg.get("text") is not None:
                await upstream.send(msg["text"])

    tasks = [asyncio.ensure_future(down()), asyncio.ensure_future(up())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        code = upstream.close_code if upstream.close_code and upstream.close_code >= 4000 else 1000
        reason = upstream.close_reason or ""
        await upstream.close()
        with contextlib.suppress(Exception):
            await websocket.close(code=code, reason=reason)

"""The 3D view's door: an access-checked HTTP and websocket reverse proxy to the loopback viser.

viser has no authentication, so it listens on 127.0.0.1 only (uastb.viz.server) and every browser
reaches it through these routes, which check the user (cookie or bearer; a cookie request from
another Origin than the Host is refused by deps.check_same_origin), the session and the seat:

* instructors and mission commanders see every session (with ground truth for VIEW_TRUTH);
* anyone else needs a seat in that session, and the seat's permissions (the position's, within
  the role's) decide: VIEW_MAP for the 3D situational view, VIEW_SENSOR for payload frustums
  and for the sensor camera. A planner's seat gets the map view without sensor data.

``/view3d/{sid}/{kind}/{key}/`` serves the viser client page; the page opens its websocket on the
same path without the slash, which is proxied to viser with a single-use ticket naming the
binding. ``key`` is the browser view's own random id: ``PUT /api/sessions/{sid}/view3d/{key}``
chooses the UAV it follows (the scene switches without a reload), ``GET`` reports what the
sensor camera shows. The viser server starts and stops with the app (``install_view3d``).

Replay: ``PUT`` with ``replay_t_s`` puts a key in replay mode (before its page is opened); its
view then shows the session's recording at that sim time (PUT again to move it), tailored to
the role as live. Replays have no seats: VIEW_MAP of the role for the 3D view, VIEW_SENSOR for
the sensor camera; a session of before a restart works (its recording outlives it).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import re
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, FastAPI, HTTPException, Request, WebSocket
from fastapi.responses import RedirectResponse, Response
from pydantic import Field
from starlette.concurrency import run_in_threadpool

from uastb.portal.deps import ApiModel, AuthUser, BodyModel, current_user, user_from_websocket
from uastb.portal.roles import PERMISSIONS, Perm, Role, position_perms
from uastb.portal.sessions import SessionError, TrainingSession
from uastb.record.store import Recording, RecordingError
from uastb.scenario.schema import Scenario
from uastb.viz import replay as rp
from uastb.viz import scene as sc
from uastb.viz.server import Binding, View3DServer

router = APIRouter(tags=["view3d"])
KEY_RE = re.compile(r"^[A-Za-z0-9_-]{8,64}$")
Kind = Literal["map", "sensor"]
COMMAND_ROLES = frozenset({Role.INSTRUCTOR, Role.MISSION_COMMANDER})
PAGE_HEADERS = {
    "Cache-Control": "private, max-age=600",
    "X-Frame-Options": "SAMEORIGIN",
    "Content-Security-Policy": "frame-ancestors 'self'",
    "Referrer-Policy": "same-origin",
}


class Refused(Exception):
    """Access to a 3D view refused: ``code`` is the HTTP status (websocket close code 4000+)."""

    def __init__(self, code: int, reason: str) -> None:
        super().__init__(reason)
        self.code = code
        self.reason = reason


def seat_of(sess: TrainingSession, user: str) -> str | None:
    """The position kind ("observer", "sensor_operator" …) the user holds in the session."""
    for key, holder in sess.positions.items():
        if holder == user:
            return key.split(":", 1)[0]
    return None


def view_flags(user_name: str, role: Role | str, sess: TrainingSession, kind: str) -> sc.ViewFlags:
    """What this user may see of the session in a view of ``kind``; raises Refused otherwise."""
    role = Role(role)
    if role in COMMAND_ROLES:
        perms = PERMISSIONS[role]
    else:
        seat = seat_of(sess, user_name)
        if seat is None:
            raise Refused(403, f"{user_name} holds no seat in session {sess.id}")
        perms = PERMISSIONS[role] & position_perms(seat)
    if Perm.VIEW_MAP not in perms:
        raise Refused(403, "this seat may not view the map")
    if kind == "sensor" and Perm.VIEW_SENSOR not in perms:
        raise Refused(403, "this seat may not view sensor output")
    return sc.ViewFlags(sensor=Perm.VIEW_SENSOR in perms, truth=Perm.VIEW_TRUTH in perms)


def replay_flags(role: Role | str, kind: str) -> sc.ViewFlags:
    """What a role may see of a recording in a view of ``kind`` (no seats in a replay)."""
    perms = PERMISSIONS[Role(role)]
    if Perm.VIEW_MAP not in perms:
        raise Refused(403, "this role may not view the map")
    if kind == "sensor" and Perm.VIEW_SENSOR not in perms:
        raise Refused(403, "this role may not view sensor output")
    return sc.ViewFlags(sensor=Perm.VIEW_SENSOR in perms, truth=Perm.VIEW_TRUTH in perms)


def _recording_path(conn, session_id: int):
    path = conn.app.state.sessions.recording_path(session_id)
    return path if path is not None and path.is_file() else None


def _is_replay(conn, user: AuthUser, session_id: int, key: str) -> bool:
    """The key was put in replay mode, by this user, for this session."""
    state = conn.app.state.view3d.state_of(key)
    return (
        state is not None
        and state.replay_t_s is not None
        and state.user == user.name
        and state.session_id == session_id
    )


def _viz(conn) -> View3DServer:
    viz: View3DServer = conn.app.state.view3d
    if not viz.running:
        viz.start()
    return viz


def _check(conn, user: AuthUser, session_id: int, kind: str, key: str | None, replay: bool = False):
    """(live session or None, view flags) of a view; raises Refused."""
    if kind not in ("map", "sensor"):
        raise Refused(404, f"no 3D view {kind!r}")
    if key is not None and not KEY_RE.match(key):
        raise Refused(404, "a view key is 8–64 letters, digits, '-' or '_'")
    if replay:
        flags = replay_flags(user.role, kind)
        if _recording_path(conn, session_id) is None:
            raise Refused(404, f"no recording of session {session_id}")
        return None, flags
    try:
        sess = conn.app.state.sessions.get(session_id)
    except SessionError as exc:
        raise Refused(404, str(exc)) from None
    return sess, view_flags(user.name, user.role, sess, kind)


def _http(exc: Refused) -> HTTPException:
    err = {403: "forbidden", 404: "not_found"}.get(exc.code, "refused")
    return HTTPException(exc.code, detail={"error": err, "reason": exc.reason})


# -- the viser client page (HTTP proxy) -----------------------------------------------------------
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


async def _page(request: Request, viz: View3DServer, gzip: bool) -> tuple[bytes, str]:
    cache = request.app.state.view3d_pages
    entry = cache.get((viz.port, gzip))
    if entry is None:
        entry = cache[(viz.port, gzip)] = await fetch_page(viz.port, gzip)
    return entry


@router.get("/view3d/{session_id}/{kind}/{key}", include_in_schema=False)
async def view_page_redirect(session_id: int, kind: str, key: str):
    return RedirectResponse(f"/view3d/{session_id}/{kind}/{key}/", status_code=307)


@router.get("/view3d/{session_id}/{kind}/{key}/")
async def view_page(
    request: Request,
    session_id: int,
    kind: str,
    key: str,
    user: Annotated[AuthUser, Depends(current_user)],
) -> Response:
    """The viser client page of one 3D view (the seat is checked here and on the websocket)."""
    try:
        _check(request, user, session_id, kind, key, _is_replay(request, user, session_id, key))
    except Refused as exc:
        raise _http(exc) from None
    viz = await run_in_threadpool(_viz, request)
    gzip = "gzip" in request.headers.get("accept-encoding", "")
    body, encoding = await _page(request, viz, gzip)
    headers = dict(PAGE_HEADERS)
    if encoding != "identity":
        headers["Content-Encoding"] = encoding
    headers["Vary"] = "Accept-Encoding, Cookie"
    return Response(body, media_type="text/html; charset=utf-8", headers=headers)


# -- the websocket proxy --------------------------------------------------------------------------
@router.websocket("/view3d/{session_id}/{kind}/{key}")
async def view_socket(websocket: WebSocket, session_id: int, kind: str, key: str):
    """Proxy the viser websocket of one view, after the same checks as the page."""
    user = await user_from_websocket(websocket)
    if user is None:
        await websocket.close(code=4401, reason="not authenticated")
        return
    replay = KEY_RE.match(key) is not None and _is_replay(websocket, user, session_id, key)
    try:
        sess, flags = _check(websocket, user, session_id, kind, key, replay)
    except Refused as exc:
        await websocket.close(code=4000 + exc.code, reason=exc.reason)
        return
    viz = await run_in_threadpool(_viz, websocket)
    manager = websocket.app.state.sessions
    if replay:

        def still_replay() -> bool:
            return _is_replay(websocket, user, session_id, key) and (
                _recording_path(websocket, session_id) is not None
            )

        binding = Binding(session_id, user.name, kind, key, flags, still_replay, replay=True)
        await _pump(websocket, f"ws://127.0.0.1:{viz.port}/t/{viz.issue_ticket(binding)}")
        return

    def allowed() -> bool:
        current = manager.sessions.get(session_id)
        if current is None:
            return False
        try:
            return view_flags(user.name, user.role, current, kind) == flags
        except Refused:
            return False

    ticket = viz.issue_ticket(Binding(sess.id, user.name, kind, key, flags, allowed))
    await _pump(websocket, f"ws://127.0.0.1:{viz.port}/t/{ticket}")


async def _pump(websocket: WebSocket, upstream_url: str) -> None:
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


# -- view state (the UAV a view follows; what the sensor camera shows) ----------------------------
class Select(BodyModel):
    kind: Kind = "map"
    uav: int | None = Field(None, description="the UAV the view follows (sensor) or highlights")
    replay_t_s: float | None = Field(
        None, ge=0, description="replay mode: show the session's recording at this sim time"
    )


class SensorOut(ApiModel):
    uav: int
    sensor: str
    polarity: str
    reported: bool = Field(description="a payload status (#302) has arrived")
    azimuth_deg: float
    elevation_deg: float
    hfov_deg: float
    vfov_deg: float
    position_m: list[float]
    forward: list[float]
    in_view: list[str] = Field(description="targets inside the field of view (labelled)")


class ViewOut(ApiModel):
    key: str
    session_id: int
    kind: str
    uav: int | None
    clients: int = Field(description="viser clients connected under this key")
    nodes: list[str] = Field(default=[], description="scene nodes of the first client")
    sensor: SensorOut | None = None
    replay_t_s: float | None = Field(None, description="the sim time a replay view shows")


def _view_out(request: Request, session_id: int, key: str, kind: str, snap, scenario) -> ViewOut:
    viz: View3DServer = request.app.state.view3d
    state = viz.state_of(key)
    mine = state is not None and state.session_id == session_id
    uav = state.uav if mine else None
    clients = [c for c in viz.clients(session_id) if c.binding.key == key]
    out = ViewOut(
        key=key,
        session_id=session_id,
        kind=kind,
        uav=uav,
        clients=len(clients),
        nodes=clients[0].names() if clients else [],
        replay_t_s=state.replay_t_s if mine else None,
    )
    if kind == "sensor" and snap is not None and snap.uav_ids:
        uid = uav if uav in snap.uav_ids else snap.uav_ids[0]
        aspect = 4 / 3
        with contextlib.suppress(Exception):
            aspect = clients[0].client.camera.aspect
        spec = sc.sensor_spec(snap, sc.static_scene(scenario), uid, aspect)
        if spec is not None:
            az, el, fov, *_ = sc.payload_of(snap, uid)
            out.sensor = SensorOut(
                uav=uid,
                sensor=spec.sensor,
                polarity=spec.polarity,
                reported=spec.reported,
                azimuth_deg=round(math.degrees(az), 2),
                elevation_deg=round(math.degrees(el), 2),
                hfov_deg=round(math.degrees(fov), 2),
                vfov_deg=round(math.degrees(spec.pose.vfov_rad), 2),
                position_m=[round(float(v), 1) for v in spec.pose.position],
                forward=[round(float(v), 4) for v in spec.pose.forward],
                in_view=[t.tid for t in spec.in_view],
            )
    return out


@router.put("/api/sessions/{session_id}/view3d/{key}", response_model=ViewOut)
async def select_view(
    request: Request,
    session_id: int,
    key: str,
    body: Select,
    user: Annotated[AuthUser, Depends(current_user)],
) -> ViewOut:
    """Choose the UAV a view follows (and, with ``replay_t_s``, the recorded time it shows);
    its connected viser clients switch at the next frame."""
    replay = body.replay_t_s is not None
    try:
        sess, _flags = _check(request, user, session_id, body.kind, key, replay)
    except Refused as exc:
        raise _http(exc) from None
    if replay:
        got = await run_in_threadpool(_replay_scene, request, session_id, body.replay_t_s)
        scenario, snap = got
    else:
        scenario, snap = sess.scenario, sess.snapshot
    if body.uav is not None and body.uav not in {u.id for u in scenario.uavs}:
        raise HTTPException(404, detail={"error": "not_found", "reason": f"no UAV {body.uav}"})
    request.app.state.view3d.select(
        key, user.name, session_id, body.kind, body.uav, body.replay_t_s
    )
    return _view_out(request, session_id, key, body.kind, snap, scenario)


def _replay_scene(conn, session_id: int, t_s: float) -> tuple[Scenario, object]:
    """The recorded scenario and the snapshot of the frame at ``t_s`` (None before any)."""
    path = _recording_path(conn, session_id)
    if path is None:
        raise _http(Refused(404, f"no recording of session {session_id}"))
    try:
        with Recording(path) as rec:
            scenario = Scenario.model_validate(rec.meta["scenario"])
            got = rec.frame_at(t_s)
    except (RecordingError, KeyError, ValueError) as exc:
        raise HTTPException(422, detail={"error": "invalid", "reason": str(exc)}) from None
    if got is None:
        return scenario, None
    t, picture, truth = got
    return scenario, rp.snapshot_of(t, picture, truth, scenario.frame())


@router.get("/api/sessions/{session_id}/view3d/{key}", response_model=ViewOut)
async def get_view(
    request: Request,
    session_id: int,
    key: str,
    user: Annotated[AuthUser, Depends(current_user)],
    kind: Kind = "map",
) -> ViewOut:
    """What a view shows: its UAV and, for the sensor camera, pose, FOV and targets in view."""
    replay = KEY_RE.match(key) is not None and _is_replay(request, user, session_id, key)
    try:
        sess, _flags = _check(request, user, session_id, kind, key, replay)
    except Refused as exc:
        raise _http(exc) from None
    if replay:
        t_s = request.app.state.view3d.state_of(key).replay_t_s or 0.0
        scenario, snap = await run_in_threadpool(_replay_scene, request, session_id, t_s)
    else:
        scenario, snap = sess.scenario, sess.snapshot
    return _view_out(request, session_id, key, kind, snap, scenario)


# -- wiring ---------------------------------------------------------------------------------------
def install_view3d(app: FastAPI, rate_hz: float = 10.0, extrapolate: bool = True) -> View3DServer:
    """Add the 3D-view routes and run a loopback viser server for the app's lifetime
    (idempotent: a second call returns the installed server)."""
    if getattr(app.state, "view3d", None) is not None:
        return app.state.view3d

    def source(session_id: int):
        sess = app.state.sessions.sessions.get(session_id)
        return None if sess is None else (sess.snapshot, sess.scenario)

    viz = View3DServer(
        source,
        rate_hz=rate_hz,
        extrapolate=extrapolate,
        recording=lambda session_id: app.state.sessions.recording_path(session_id),
    )
    app.state.view3d = viz
    app.state.view3d_pages = {}
    app.include_router(router)
    inner = app.router.lifespan_context

    @contextlib.asynccontextmanager
    async def lifespan(a):
        await run_in_threadpool(viz.start)
        try:
            async with inner(a) as state:
                yield state
        finally:
            await run_in_threadpool(viz.stop)

    app.router.lifespan_context = lifespan
    return viz

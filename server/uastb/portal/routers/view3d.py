"""The 3D view's door: an access-checked HTTP and websocket reverse proxy to the loopback viser
(portal.view3d_service holds the access rules, the server and the proxy).

``/view3d/{sid}/{kind}/{key}/`` serves the viser client page; the page opens its websocket on the
same path without the slash, which is proxied to viser with a single-use ticket naming the
binding. ``key`` is the browser view's own random id: ``PUT /api/sessions/{sid}/view3d/{key}``
chooses the UAV it follows (the scene switches without a reload), ``GET`` reports what the
sensor camera shows. Every route checks the user (cookie or bearer; a cookie request from
another Origin than the Host is refused by deps.check_same_origin), the session and the seat.

Replay: ``PUT`` with ``replay_t_s`` puts a key in replay mode (before its page is opened); its
view then shows the session's recording at that sim time (PUT again to move it), tailored to
the role as live.
"""

from __future__ import annotations

import contextlib
import math

from fastapi import APIRouter, Request, WebSocket
from fastapi.responses import RedirectResponse, Response
from pydantic import Field
from starlette.concurrency import run_in_threadpool

from uastb.portal import view3d_service as v3
from uastb.portal.deps import ApiModel, BodyModel, CurrentUser, user_from_websocket
from uastb.portal.errors import NotFound, PortalError
from uastb.portal.state import PortalState, StateDep
from uastb.portal.view3d_service import KEY_RE, PAGE_HEADERS, Kind
from uastb.views import scene as sc
from uastb.viz.server import Binding

router = APIRouter(tags=["view3d"])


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


def _view_out(state: PortalState, session_id: int, key: str, kind: str, snap, scenario) -> ViewOut:
    viz = v3.server(state)
    view = viz.state_of(key)
    mine = view is not None and view.session_id == session_id
    uav = view.uav if mine else None
    clients = [c for c in viz.clients(session_id) if c.binding.key == key]
    out = ViewOut(
        key=key,
        session_id=session_id,
        kind=kind,
        uav=uav,
        clients=len(clients),
        nodes=clients[0].names() if clients else [],
        replay_t_s=view.replay_t_s if mine else None,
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


# -- the viser client page (HTTP proxy) -----------------------------------------------------------
@router.get("/view3d/{session_id}/{kind}/{key}", include_in_schema=False)
async def view_page_redirect(session_id: int, kind: str, key: str):
    return RedirectResponse(f"/view3d/{session_id}/{kind}/{key}/", status_code=307)


@router.get("/view3d/{session_id}/{kind}/{key}/")
async def view_page(
    request: Request, session_id: int, kind: str, key: str, user: CurrentUser, state: StateDep
) -> Response:
    """The viser client page of one 3D view (the seat is checked here and on the websocket)."""
    v3.access(state, user, session_id, kind, key, v3.is_replay(state, user, session_id, key))
    viz = await run_in_threadpool(v3.started, state)
    gzip = "gzip" in request.headers.get("accept-encoding", "")
    body, encoding = await v3.page(state, viz, gzip)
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
    state = PortalState.of(websocket.app)
    replay = KEY_RE.match(key) is not None and v3.is_replay(state, user, session_id, key)
    try:
        sess, flags = v3.access(state, user, session_id, kind, key, replay)
    except PortalError as exc:
        await websocket.close(code=4000 + exc.status, reason=exc.reason)
        return
    viz = await run_in_threadpool(v3.started, state)
    if replay:

        def still_replay() -> bool:
            return v3.is_replay(state, user, session_id, key) and (
                v3.recording_path(state, session_id) is not None
            )

        binding = Binding(session_id, user.name, kind, key, flags, still_replay, replay=True)
        await v3.pump(websocket, f"ws://127.0.0.1:{viz.port}/t/{viz.issue_ticket(binding)}")
        return
    manager = state.sessions

    def allowed() -> bool:
        current = manager.sessions.get(session_id)
        if current is None:
            return False
        try:
            return v3.view_flags(user.name, user.role, current, kind) == flags
        except PortalError:
            return False

    ticket = viz.issue_ticket(Binding(sess.id, user.name, kind, key, flags, allowed))
    await v3.pump(websocket, f"ws://127.0.0.1:{viz.port}/t/{ticket}")


# -- view state (the UAV a view follows; what the sensor camera shows) ----------------------------
@router.put("/api/sessions/{session_id}/view3d/{key}", response_model=ViewOut)
async def select_view(
    session_id: int, key: str, body: Select, user: CurrentUser, state: StateDep
) -> ViewOut:
    """Choose the UAV a view follows (and, with ``replay_t_s``, the recorded time it shows);
    its connected viser clients switch at the next frame."""
    replay = body.replay_t_s is not None
    sess, _flags = v3.access(state, user, session_id, body.kind, key, replay)
    if replay:
        got = await run_in_threadpool(v3.replay_scene, state, session_id, body.replay_t_s)
        scenario, snap = got
    else:
        scenario, snap = sess.scenario, sess.snapshot
    if body.uav is not None and body.uav not in {u.id for u in scenario.uavs}:
        raise NotFound(f"no UAV {body.uav}")
    v3.server(state).select(key, user.name, session_id, body.kind, body.uav, body.replay_t_s)
    return _view_out(state, session_id, key, body.kind, snap, scenario)


@router.get("/api/sessions/{session_id}/view3d/{key}", response_model=ViewOut)
async def get_view(
    session_id: int, key: str, user: CurrentUser, state: StateDep, kind: Kind = "map"
) -> ViewOut:
    """What a view shows: its UAV and, for the sensor camera, pose, FOV and targets in view."""
    replay = KEY_RE.match(key) is not None and v3.is_replay(state, user, session_id, key)
    sess, _flags = v3.access(state, user, session_id, kind, key, replay)
    if replay:
        t_s = v3.server(state).state_of(key).replay_t_s or 0.0
        scenario, snap = await run_in_threadpool(v3.replay_scene, state, session_id, t_s)
    else:
        scenario, snap = sess.scenario, sess.snapshot
    return _view_out(state, session_id, key, kind, snap, scenario)

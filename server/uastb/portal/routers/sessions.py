"""Training-session routes: list, create, start/pause/resume/stop, time scale, join, live picture.

The permission each route needs is in its signature; a refused action is a 403 with a reason
and changes nothing. The websocket streams the GCS picture tailored to the caller's role at a
configurable rate; a late joiner gets the full current picture first.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Annotated

from fastapi import APIRouter, Depends, Query, WebSocket, WebSocketDisconnect
from pydantic import Field

from uastb.portal.deps import (
    ApiModel,
    AuthUser,
    BodyModel,
    CurrentUser,
    SessionDep,
    require,
    seat_refusal,
    websocket_user,
)
from uastb.portal.errors import Forbidden, NotFound, Refused
from uastb.portal.livehub import LiveHub, Subscriber
from uastb.portal.models import ControlOut, SessionOut
from uastb.portal.roles import COMMAND_ROLES, Perm, Role, has_perm
from uastb.portal.sessions import (
    RESUMABLE,
    SessionError,
    SessionManager,
    SessionParams,
    TrainingSession,
)
from uastb.portal.state import PortalState, StateDep
from uastb.views import picture
from uastb.views.flags import ViewFlags

router = APIRouter(prefix="/api/sessions", tags=["sessions"])


class CreateSession(BodyModel):
    scenario: str = "kabul"
    name: str = Field("", max_length=80)
    n_uavs: int | None = Field(None, ge=1, le=64)
    cruise_mps: float | None = Field(None, gt=5, lt=100)
    sensor_radius_m: float | None = Field(None, gt=10, lt=20000)
    time_scale: float = Field(1.0, ge=0.1, le=1000)
    transport: str = Field("inproc", pattern="^(inproc|xmpp)$")
    practice: bool = False
    telemetry_rate_hz: float | None = Field(None, gt=0.1, le=20, description="GCS link rate")
    link_latency_s: float | None = Field(None, ge=0, le=5)
    link_loss: float | None = Field(None, ge=0, lt=1)


class JoinOut(ApiModel):
    position: str
    session: SessionOut
    control: list[ControlOut] = Field(default_factory=list)


class RecordOut(ApiModel):
    id: int
    name: str
    scenario: str
    owner: str
    state: str
    sim_time_s: float
    params: dict
    created_at: str
    updated_at: str


class TimeScale(BodyModel):
    time_scale: float = Field(..., ge=0.1, le=1000)


class Join(BodyModel):
    position: str
    uav_id: int | None = None


def _may_control(user, sess: TrainingSession) -> None:
    """Instructors control any session; a trainee only the practice session they created."""
    if has_perm(Role(user.role), Perm.CONTROL_SESSION):
        return
    if sess.params.practice and sess.owner == user.name:
        return
    raise Forbidden(f"a {user.role} may control only practice sessions of their own")


Viewer = Annotated[AuthUser, Depends(require(Perm.VIEW_MAP))]


@router.get("", response_model=list[SessionOut])
async def list_sessions(user: Viewer, state: StateDep):
    return [s.summary() for s in state.sessions.sessions.values()]


@router.get("/history", response_model=list[RecordOut])
async def session_history(user: Viewer, state: StateDep):
    """Records of every session, including those of before a server restart."""
    return state.sessions.history()


@router.get("/scenarios", response_model=list[str])
async def list_scenarios(user: Viewer, state: StateDep):
    return state.sessions.scenario_names()


@router.post("", status_code=201, response_model=SessionOut)
async def create_session(
    body: CreateSession,
    user: Annotated[AuthUser, Depends(require(Perm.CREATE_SESSION))],
    state: StateDep,
):
    role = Role(user.role)
    if not body.practice and not has_perm(role, Perm.CONTROL_SESSION):
        raise Forbidden(f"a {role} may create practice sessions only (practice: true)")
    try:
        sess = state.sessions.create(user.name, SessionParams(**body.model_dump()))
    except SessionError as exc:
        raise Refused(str(exc), status=422) from None
    return sess.summary()


@router.get("/{session_id}", response_model=SessionOut)
async def get_session(user: Viewer, sess: SessionDep):
    return sess.summary()


async def _control(sess: TrainingSession, user: AuthUser, action) -> dict:
    """Apply a life-cycle action to a session the user may control; 409 if the state forbids it."""
    _may_control(user, sess)
    try:
        result = action(sess)
        if asyncio.iscoroutine(result):
            await result
    except SessionError as exc:
        raise Refused(str(exc)) from None
    return sess.summary()


class SceneObstacle(ApiModel):
    id: str
    lon_deg: float
    lat_deg: float
    radius_m: float
    moving: bool
    appears_at_s: float | None = None


class SceneRoute(ApiModel):
    id: str
    name: str
    closed: bool
    waypoints: list[list[float]] = Field(description="[lon, lat] pairs")


class SceneSlot(ApiModel):
    uav_id: int
    along_m: float
    cross_m: float


class SceneFormation(ApiModel):
    id: str
    slots: list[SceneSlot]


class SceneUav(ApiModel):
    id: int
    name: str
    alt_m: float
    sensor_radius_m: float
    cruise_mps: float
    v_min_mps: float
    v_max_mps: float
    min_turn_radius_m: float


class SceneOut(ApiModel):
    """Static map layers of a session: area, obstacles as planned, routes, formations, UAVs."""

    name: str
    description: str
    area: list[list[float]] = Field(description="search-area polygon, [lon, lat] pairs")
    obstacles: list[SceneObstacle]
    routes: list[SceneRoute]
    formations: list[SceneFormation]
    uavs: list[SceneUav]
    loiter_radius_m: float
    duration_s: float


@router.get("/{session_id}/scene", response_model=SceneOut)
async def get_scene(session_id: int, user: Viewer, state: StateDep):
    """The static layers of the session's map (the live picture carries what moves); for a
    session of before a restart, from the scenario its recording kept."""
    manager = state.sessions
    if session_id in manager.sessions:
        return picture.scene(manager.sessions[session_id].scenario)
    from uastb.record.store import Recording, RecordingError
    from uastb.scenario.schema import Scenario

    path = manager.recording_path(session_id)
    try:
        with Recording(path) as rec:
            scenario = Scenario.model_validate(rec.meta["scenario"])
    except (RecordingError, KeyError, TypeError, ValueError):
        manager.get(session_id)  # the 404 of an unknown session (SessionError)
        raise
    return picture.scene(scenario)


@router.post("/{session_id}/start", response_model=SessionOut)
async def start_session(user: CurrentUser, sess: SessionDep):
    return await _control(sess, user, lambda s: s.start())


@router.post("/{session_id}/pause", response_model=SessionOut)
async def pause_session(user: CurrentUser, sess: SessionDep):
    return await _control(sess, user, lambda s: s.pause())


@router.post("/{session_id}/resume", response_model=SessionOut)
async def resume_session(session_id: int, user: CurrentUser, state: StateDep):
    """A paused session runs on; an interrupted one (the server went down under it) or one in
    error (its data-link server could not be restarted) goes on from its last checkpoint, with
    its seats."""
    manager = state.sessions
    live = manager.sessions.get(session_id)
    if live is not None and live.state.value not in RESUMABLE:
        return await _control(live, user, lambda s: s.resume())
    return await _resume_interrupted(manager, session_id, user)


async def _resume_interrupted(manager: SessionManager, session_id: int, user: AuthUser) -> dict:
    record = manager.records.get(session_id) if manager.records is not None else None
    if record is None:
        raise NotFound(f"no session {session_id}")
    practice_of_own = record["params"].get("practice") and record["owner"] == user.name
    if not (has_perm(Role(user.role), Perm.CONTROL_SESSION) or practice_of_own):
        raise Forbidden(f"a {user.role} may resume only practice sessions of their own")
    try:
        sess = await manager.resume_interrupted(session_id)
    except SessionError as exc:
        raise Refused(str(exc)) from None
    return sess.summary()


@router.post("/{session_id}/stop", response_model=SessionOut)
async def stop_session(user: CurrentUser, sess: SessionDep):
    return await _control(sess, user, lambda s: s.stop())


@router.put("/{session_id}/time_scale", response_model=SessionOut)
async def set_time_scale(body: TimeScale, user: CurrentUser, sess: SessionDep):
    return await _control(sess, user, lambda s: s.set_time_scale(body.time_scale))


@router.post("/{session_id}/join", response_model=JoinOut)
async def join_session(body: Join, user: CurrentUser, sess: SessionDep):
    try:
        key = sess.seats.join(user.name, Role(user.role), body.position, body.uav_id)
    except SessionError as exc:
        raise Refused(str(exc)) from None
    control = await sess.sync_control()  # the seat's UAV station moves to the user's station
    mine = [c for c in control if c["uav"] == body.uav_id and c["holder"] == user.name]
    return {"position": key, "session": sess.summary(), "control": mine}


class Assign(BodyModel):
    user: str
    position: str
    uav_id: int | None = None


class AssignOut(JoinOut):
    previous: str | None = Field(None, description="who sat in the seat before (lost it)")


@router.post("/{session_id}/assign", response_model=AssignOut)
async def assign_position(
    body: Assign,
    user: Annotated[AuthUser, Depends(require(Perm.ASSIGN_POSITIONS))],
    sess: SessionDep,
    state: StateDep,
):
    """Put a trainee in a seat (instructors); its previous holder loses it, control follows."""
    from uastb.portal.db import find_user

    with state.db.session() as s:
        target = find_user(s, body.user)
        role = Role(target.role) if target is not None else None
    if role is None:
        raise NotFound(f"no user {body.user}")
    try:
        out = sess.seats.assign(body.user, role, body.position, body.uav_id, by=user.name)
    except SessionError as exc:
        raise Refused(str(exc)) from None
    control = await sess.sync_control()
    mine = [c for c in control if c["uav"] == body.uav_id and c["holder"] == body.user]
    return out | {"session": sess.summary(), "control": mine}


@router.post("/{session_id}/leave", response_model=SessionOut)
async def leave_session(user: CurrentUser, sess: SessionDep):
    sess.seats.leave(user.name)
    await sess.sync_control()  # control of a seat left empty goes back to the GCS
    return sess.summary()


class AlertOut(ApiModel):
    id: int
    kind: str = Field(description="separation, obstacle, link, energy, area, handoff")
    severity: str = Field(description="caution or warning")
    uavs: list[int]
    text: str
    start_s: float
    end_s: float | None = None
    obstacle: str | None = None
    to: str | None = Field(None, description="who must answer (a handoff request's holder)")
    by: str | None = Field(None, description="who raised it (a handoff request's requester)")
    acked_by: str | None = None
    acked_s: float | None = None


@router.get("/{session_id}/alerts", response_model=list[AlertOut])
async def list_alerts(user: CurrentUser, sess: SessionDep):
    """The session's active alerts, newest first (the live picture carries them too)."""
    _may_watch(user, sess)
    return sess.alerts.listing()


@router.post("/{session_id}/alerts/{alert_id}/ack", response_model=AlertOut)
async def acknowledge_alert(alert_id: int, user: CurrentUser, sess: SessionDep):
    """Acknowledge an active alert (recorded with who and when); anyone watching the session
    live may (instructors and commanders, or a trainee holding a seat in it)."""
    _may_watch(user, sess)
    try:
        return sess.acknowledge_alert(alert_id, user.name)
    except SessionError as exc:
        raise NotFound(str(exc)) from None


def _may_watch(user: AuthUser, sess: TrainingSession) -> None:
    if not has_perm(user.role, Perm.VIEW_MAP):
        raise Forbidden(f"a {user.role} may not view the map", required=str(Perm.VIEW_MAP))
    why = seat_refusal(user, sess)
    if why is not None:
        raise Forbidden(why, required="a seat in the session")


def _live_hub(websocket: WebSocket, sess: TrainingSession) -> LiveHub:
    """The session's broadcast hub on this loop (made on the first subscriber)."""
    registry = PortalState.of(websocket.app).hubs()

    def make(on_empty) -> LiveHub:
        def version() -> tuple:
            snap = sess.snapshot
            return (snap.seq if snap is not None else -1, sess.state, sess.alerts.version)

        return LiveHub(
            version,
            sess.picture_json,
            on_empty=on_empty,
            watch=sess.watch_publish,
            unwatch=sess.unwatch_publish,
        )

    return registry.hub(id(sess), make)


async def _until_disconnect(websocket: WebSocket, sub: Subscriber) -> None:
    """Read (and ignore) what the client sends until it leaves or the hub gives up on it."""
    closed = asyncio.ensure_future(sub.closed.wait())
    try:
        while True:
            receive = asyncio.ensure_future(websocket.receive())
            await asyncio.wait((receive, closed), return_when=asyncio.FIRST_COMPLETED)
            if not receive.done():
                receive.cancel()
                return
            if receive.result()["type"] == "websocket.disconnect":
                return
    finally:
        closed.cancel()


@router.websocket("/{session_id}/live")
async def live(websocket: WebSocket, session_id: int, rate_hz: float = Query(2.0, ge=0.2, le=20.0)):
    """Stream the session's picture for the caller's role (cookie or ?token= bearer).

    The client subscribes to the session's hub (portal.livehub), which sends each fresh picture
    of the caller's view at ``rate_hz``; a late joiner gets the full current picture first.
    Instructors and mission commanders watch any session; everyone else needs a seat in it,
    and the stream ends (4403, within the 2 s re-check of portal.deps.OpenSockets) when the seat
    is given up, handed over or taken away."""
    user = await websocket_user(websocket, Perm.VIEW_MAP, "view the map")
    if user is None:
        return
    role = Role(user.role)
    state = PortalState.of(websocket.app)
    try:
        sess = state.sessions.get(session_id)
    except SessionError as exc:
        await websocket.close(code=4404, reason=str(exc))
        return
    refusal = seat_refusal(user, sess)  # trainees watch the sessions they sit in
    if refusal is not None:
        await websocket.close(code=4403, reason=refusal)
        return
    await websocket.accept()
    if role not in COMMAND_ROLES:

        def still_seated() -> str | None:
            if user.name in sess.positions.values():
                return None
            return f"{user.name} no longer holds a seat in session {sess.id}; join it again"

        state.sockets().require(websocket, still_seated)
    hub = _live_hub(websocket, sess)
    seat = sess.seats.seat_of(user.name)
    view = ViewFlags.of(role, None if seat is None else seat.position)
    sub = hub.subscribe(view, 1.0 / rate_hz, websocket.send_text)
    try:
        await _until_disconnect(websocket, sub)
    except (WebSocketDisconnect, RuntimeError, OSError):
        pass
    finally:
        hub.unsubscribe(sub)
        with contextlib.suppress(Exception):
            await websocket.close()

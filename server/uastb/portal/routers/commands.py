"""Operator commands to a session's UAVs and handoff between operators.

Every command becomes a STANAG message (#43 steering, #42 flight mode, #800/#802/#803 loiter zone
and routes, #200 payload steering, #201 EO/IR selection, #50001 formation) — from the operator's
own control station when they hold the UAV's seat, else from the GCS — and the answer is the
UAV's #17000 acknowledgement (accepted, or rejected with the reason), "refused" with the holder's
name when another station holds the UAV, "pending" while the session is paused (answered on
resume), or "no_answer" when none came in time (link or UAV lost). A vehicle
operator commands only the UAV whose position they hold; instructors and mission commanders
command any UAV and the swarm.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.routing import APIRoute
from pydantic import Field, model_validator

from uastb.domain.messages import (
    FLIGHT_MODE_AUTOPILOT,
    FLIGHT_MODE_LOITER,
    FLIGHT_MODE_WAYPOINT,
    FormationCommand,
    LoiterCommand,
    LostLinkCommand,
    ModeCommand,
    PayloadCommand,
    SearchCommand,
    SensorCommand,
    SteeringCommand,
)
from uastb.geo import bearing_deg_to_theta_rad
from uastb.portal.deps import (
    ApiModel,
    AuthUser,
    BodyModel,
    CurrentUser,
    SessionDep,
    require,
    seat_refusal,
)
from uastb.portal.errors import Forbidden, Invalid, NotFound, PortalError, Refused
from uastb.portal.models import ControlOut
from uastb.portal.roles import Perm, Role, has_perm
from uastb.portal.sessions import Position, SessionError, TrainingSession
from uastb.portal.state import PortalState, StateDep
from uastb.record.events import EventKind
from uastb.scenario.routes import point_problems


class RecordsRefusals(APIRoute):
    """A command route whose refusals (403 forbidden, 409 refused, 422 invalid) are recorded in
    the session's recording (``refused`` events: who tried what, and why), so the timeline and
    the after-action review count the attempts that never reached a UAV."""

    RECORDED = frozenset({403, 409, 422})

    def get_route_handler(self):
        handler = super().get_route_handler()
        name = self.name

        async def recorded(request: Request):
            try:
                return await handler(request)
            except (PortalError, HTTPException, RequestValidationError) as exc:
                _note_refusal(request, name, exc, self.RECORDED)
                raise

        return recorded


def _note_refusal(request: Request, what: str, exc: Exception, statuses) -> None:
    if isinstance(exc, PortalError):
        status, reason = exc.status, exc.reason
    elif isinstance(exc, HTTPException):
        status, reason = exc.status_code, str(exc.detail)
    else:  # RequestValidationError
        status = 422
        reason = "; ".join(
            f"{'.'.join(str(x) for x in e.get('loc', ())[1:])}: {e.get('msg')}"
            for e in exc.errors()[:3]
        )
    user = getattr(request.state, "user", None)
    if status not in statuses or user is None:
        return
    try:
        sid = int(request.path_params.get("session_id"))
        sess = PortalState.of(request.app).sessions.sessions.get(sid)
    except (TypeError, ValueError):
        return
    if sess is None:
        return
    data = {"what": what, "reason": str(reason)[:300], "status": status, "via": "portal"}
    uav = request.path_params.get("uav_id")
    if uav is not None:
        data["uav"] = int(uav) if str(uav).isdigit() else str(uav)[:20]
    note_refused(sess, user.name, data)


REFUSALS_RECORDED = 200  # [PROP] per user and session: a flood of refusals cannot bloat it


def note_refused(sess: TrainingSession, user: str, data: dict) -> None:
    """Record a refused attempt of ``user`` (the first REFUSALS_RECORDED of each user; the
    last one recorded says that later ones are not)."""
    counts = sess.refusals_noted
    n = counts[user] = counts.get(user, 0) + 1
    if n > REFUSALS_RECORDED:
        return
    if n == REFUSALS_RECORDED:
        data = data | {"more": "later refusals of this user are not recorded"}
    sess.note(EventKind.REFUSED, user, **data)


router = APIRouter(
    prefix="/api/sessions/{session_id}", tags=["commands"], route_class=RecordsRefusals
)


class PageRefusal(BodyModel):
    what: str = Field(min_length=1, max_length=120, description="what the trainee tried")
    reason: str = Field(min_length=1, max_length=300, description="why the page refused it")
    uav: int | None = None


@router.post("/refusals", status_code=204)
async def page_refusal(body: PageRefusal, user: CurrentUser, sess: SessionDep):
    """The page refused an attempt by its own checks (an out-of-range field, a map point off
    the area …): recorded like the portal's refusals (``via: page``) for the timeline and AAR.
    Only from someone watching the session live (a seat, or a command role)."""
    why = seat_refusal(user, sess)
    if why is not None:
        raise Forbidden(why)
    data = {"what": body.what, "reason": body.reason, "via": "page"}
    if body.uav is not None:
        data["uav"] = body.uav
    note_refused(sess, user.name, data)


LonLat = tuple[Annotated[float, Field(ge=-180, le=180)], Annotated[float, Field(ge=-90, le=90)]]
"""A point as [lon_deg, lat_deg]."""


class Steer(BodyModel):
    heading_deg: float | None = Field(None, ge=0, lt=360, description="bearing, clockwise from N")
    speed_mps: float | None = Field(None, gt=0, lt=100)
    altitude_m: float | None = Field(
        None, ge=100, le=10000, description="held by the autopilot; climbs at 5 m/s"
    )


class Mode(BodyModel):
    mode: Literal["waypoint", "loiter", "autopilot"]


class Loiter(BodyModel):
    lon_deg: float = Field(..., ge=-180, le=180)
    lat_deg: float = Field(..., ge=-90, le=90)
    radius_m: float = Field(450.0, ge=100, le=5000)
    direction: Literal["ccw", "cw"] = "ccw"


class Route(BodyModel):
    waypoints: list[LonLat] = Field(..., min_length=1, max_length=200)
    accept_radius_m: float = Field(100.0, ge=10, le=2000)


class SwarmFormation(BodyModel):
    waypoints: list[LonLat] = Field(..., min_length=2, max_length=200)
    formation: str | None = None
    speed_mps: float = Field(30.0, gt=5, lt=100)
    closed: bool = False
    laps: int = Field(1, ge=1, le=100)
    lead_in_m: float = Field(3000.0, ge=0, le=20000)


class Handoff(BodyModel):
    action: Literal["request", "grant", "deny", "release"]
    to: str | None = Field(None, description="grant / deny: the requesting user")
    position: Literal["vehicle_operator", "sensor_operator"] = "vehicle_operator"


class HandoffOut(ApiModel):
    granted: bool
    position: str | None = None
    previous: str | None = None
    holder: str | None = None
    denied: str | None = None
    pending: list[str] = Field(default_factory=list)
    control: list[ControlOut] = Field(default_factory=list)
    watching: str | None = Field(
        None, description="the observer seat the previous holder sits on in (their page stays)"
    )


class Payload(BodyModel):
    azimuth_deg: float | None = Field(None, ge=-180, le=180, description="from the nose, cw +")
    elevation_deg: float | None = Field(None, ge=-90, le=0, description="-90 = straight down")
    hfov_deg: float | None = Field(None, ge=0.5, le=90, description="zoom as field of view")
    look_at: LonLat | None = Field(None, description="point the payload at [lon, lat]")


class Answer(ApiModel):
    """A UAV's answer to one command (its #17000), or why it was not sent."""

    uav: int
    message: int = Field(description="STANAG message number sent")
    t_s: float
    result: str = Field(
        description="accepted / rejected / not_authorised / refused (another station holds the"
        " UAV) / pending (session paused: answered on resume) / no_answer (none in time: link"
        " or UAV lost?)"
    )
    reason: str | None = None
    station: str | None = Field(None, description='sent from: "gcs" or the operator')


def _holds_position(
    sess: TrainingSession, uav_id: int, user: AuthUser, position: Position
) -> AuthUser:
    """The user commands the swarm, or holds ``position`` of this UAV; else 403 with a reason."""
    if has_perm(Role(user.role), Perm.COMMAND_SWARM):
        return user
    if not sess.seats.holds(user.name, position, uav_id):
        holder = sess.seats.holder(position, uav_id) or "nobody"
        name = position.value.replace("_", "-")
        raise Forbidden(
            f"{user.name} does not hold the {name} position of UAV {uav_id} (held by {holder})"
        )
    return user


def vehicle_commander(
    uav_id: int,
    user: Annotated[AuthUser, Depends(require(Perm.STEER_VEHICLE))],
    sess: SessionDep,
) -> AuthUser:
    """STEER_VEHICLE, scoped: the vehicle-operator position of this UAV, or swarm command."""
    return _holds_position(sess, uav_id, user, Position.VEHICLE_OPERATOR)


def payload_commander(
    uav_id: int,
    user: Annotated[AuthUser, Depends(require(Perm.STEER_PAYLOAD))],
    sess: SessionDep,
) -> AuthUser:
    """STEER_PAYLOAD, scoped: the sensor-operator position of this UAV, or swarm command."""
    return _holds_position(sess, uav_id, user, Position.SENSOR_OPERATOR)


async def _send(sess: TrainingSession, uav_ids: list[int], make, user: AuthUser) -> list[dict]:
    try:
        return await sess.command(uav_ids, make, user=user.name)
    except SessionError as exc:
        raise Refused(str(exc)) from None


def _on_the_map(sess: TrainingSession, lonlat, what: str, obstacles: bool = True) -> None:
    """422 with the reasons when points lie outside the session's area (or in an obstacle)."""
    problems = point_problems(np.asarray(lonlat, dtype=float), sess.scenario, what, obstacles)
    if problems:
        raise Invalid("; ".join(problems))


NEAR_THE_MAP_M = 20_000.0
"""Injects and look-at points may lie outside the search area, but not farther than this."""


def _near_the_map(sess: TrainingSession, lon: float, lat: float, what: str) -> None:
    """422 when a point lies more than NEAR_THE_MAP_M outside the session area's bounds."""
    poly = sess.scenario.area.lonlat_array()
    frame = sess.scenario.frame()
    px, py = frame.to_local(poly[:, 0], poly[:, 1])
    x, y = frame.to_local(lon, lat)
    off = max(px.min() - x, x - px.max(), py.min() - y, y - py.max(), 0.0)
    if off > NEAR_THE_MAP_M:
        reason = f"{what} is {off / 1000:.0f} km outside the search area (at most 20 km)"
        raise Invalid(reason)


def _speed_in_limits(sess: TrainingSession, uav_id: int, speed_mps: float | None) -> None:
    """422 when a commanded speed is outside the UAV's flight envelope (it would be clamped)."""
    spec = next((u for u in sess.scenario.uavs if u.id == uav_id), None)
    if speed_mps is None or spec is None:
        return
    lo, hi = spec.limits.v_min_mps, spec.limits.v_max_mps
    if not lo <= speed_mps <= hi:
        reason = f"UAV {uav_id} flies {lo:g}–{hi:g} m/s; {speed_mps:g} m/s is outside its limits"
        raise Invalid(reason)


def _local(sess: TrainingSession, lon: float, lat: float) -> tuple[float, float]:
    x, y = sess.mission.sim.frame.to_local(lon, lat) if sess.mission else (0.0, 0.0)
    return float(x), float(y)


@router.post("/uavs/{uav_id}/steer", response_model=list[Answer])
async def steer(
    uav_id: int,
    body: Steer,
    user: Annotated[AuthUser, Depends(vehicle_commander)],
    sess: SessionDep,
):
    heading = (
        None if body.heading_deg is None else float(bearing_deg_to_theta_rad(body.heading_deg))
    )
    _speed_in_limits(sess, uav_id, body.speed_mps)
    return await _send(
        sess, [uav_id], lambda t: SteeringCommand(t, heading, body.speed_mps, body.altitude_m), user
    )


@router.post("/uavs/{uav_id}/mode", response_model=list[Answer])
async def mode(
    uav_id: int,
    body: Mode,
    user: Annotated[AuthUser, Depends(vehicle_commander)],
    sess: SessionDep,
):
    value = {
        "waypoint": FLIGHT_MODE_WAYPOINT,
        "loiter": FLIGHT_MODE_LOITER,
        "autopilot": FLIGHT_MODE_AUTOPILOT,
    }[body.mode]
    return await _send(sess, [uav_id], lambda t: ModeCommand(t, value), user)


@router.post("/uavs/{uav_id}/loiter", response_model=list[Answer])
async def loiter(
    uav_id: int,
    body: Loiter,
    user: Annotated[AuthUser, Depends(vehicle_commander)],
    sess: SessionDep,
):
    _on_the_map(sess, [(body.lon_deg, body.lat_deg)], "loiter centre", obstacles=False)
    centre = _local(sess, body.lon_deg, body.lat_deg)
    direction = 1 if body.direction == "ccw" else -1
    return await _send(
        sess, [uav_id], lambda t: LoiterCommand(t, centre, body.radius_m, direction, None), user
    )


@router.post("/uavs/{uav_id}/return", response_model=list[Answer])
async def return_to_launch(
    uav_id: int,
    user: Annotated[AuthUser, Depends(vehicle_commander)],
    sess: SessionDep,
):
    """Return to launch: the UAV flies back to where it started and loiters there (a #800
    loiter at its scenario start point, the scenario's loiter radius)."""
    spec = next((u for u in sess.scenario.uavs if u.id == uav_id), None)
    if spec is None:
        raise NotFound(f"no UAV {uav_id}")
    home = _local(sess, spec.start.lon_deg, spec.start.lat_deg)
    radius = sess.scenario.control.loiter_radius_m
    return await _send(sess, [uav_id], lambda t: LoiterCommand(t, home, radius, 1, None), user)


class LostLink(BodyModel):
    behaviour: Literal["continue", "loiter", "return"] = Field(
        description="after timeout_s without the GCS: fly on, orbit here, or fly home and orbit"
    )
    timeout_s: float = Field(10.0, ge=3, le=600)


@router.post("/uavs/{uav_id}/lost_link", response_model=list[Answer])
async def lost_link(
    uav_id: int,
    body: LostLink,
    user: Annotated[AuthUser, Depends(vehicle_commander)],
    sess: SessionDep,
):
    """The UAV's lost-link behaviour (#50012): what it does after ``timeout_s`` without a
    #16002 heartbeat from the GCS, which the GCS sends it once a second from now on (none for
    "continue")."""
    return await _send(
        sess, [uav_id], lambda t: LostLinkCommand(t, body.behaviour, body.timeout_s), user
    )


@router.post("/uavs/{uav_id}/route", response_model=list[Answer])
async def execute_route(
    uav_id: int,
    body: Route,
    user: Annotated[AuthUser, Depends(vehicle_commander)],
    sess: SessionDep,
):
    _on_the_map(sess, body.waypoints, "waypoint")
    wps = tuple(_local(sess, lon, lat) for lon, lat in body.waypoints)
    return await _send(sess, [uav_id], lambda t: SearchCommand(t, wps, body.accept_radius_m), user)


@router.post("/uavs/{uav_id}/payload", response_model=list[Answer])
async def steer_payload(
    uav_id: int,
    body: Payload,
    user: Annotated[AuthUser, Depends(payload_commander)],
    sess: SessionDep,
):
    """Payload steering and zoom (#200), or look at a ground point."""
    if body.look_at is not None:
        _near_the_map(sess, *body.look_at, "the look-at point")
    look = _local(sess, *body.look_at) if body.look_at is not None else None

    def rad(d: float | None) -> float | None:
        return None if d is None else math.radians(d)

    return await _send(
        sess,
        [uav_id],
        lambda t: PayloadCommand(
            t, rad(body.azimuth_deg), rad(body.elevation_deg), rad(body.hfov_deg), look
        ),
        user,
    )


class Sensor(BodyModel):
    sensor: Literal["eo", "ir"] = Field(description="EO (day camera) or IR (thermal)")
    ir_polarity: Literal["white_hot", "black_hot"] = "white_hot"


@router.post("/uavs/{uav_id}/sensor", response_model=list[Answer])
async def select_sensor(
    uav_id: int,
    body: Sensor,
    user: Annotated[AuthUser, Depends(payload_commander)],
    sess: SessionDep,
):
    """EO/IR sensor selection and IR polarity (#201); the #302 status reports what is active."""
    return await _send(
        sess,
        [uav_id],
        lambda t: SensorCommand(t, body.sensor, body.ir_polarity),
        user,
    )


@router.post("/formation", response_model=list[Answer])
async def formation(
    body: SwarmFormation,
    user: Annotated[AuthUser, Depends(require(Perm.COMMAND_SWARM))],
    sess: SessionDep,
):
    """Formation waypoints to the swarm (the seed's cooperative phase)."""
    forms = {f.id: f for f in sess.scenario.formations}
    if not forms:
        raise Invalid("scenario has no formation")
    form = forms.get(body.formation or next(iter(forms)))
    if form is None:
        raise Invalid(f"unknown formation; have {sorted(forms)}")
    _on_the_map(sess, body.waypoints, "formation waypoint")
    wps = tuple(_local(sess, lon, lat) for lon, lat in body.waypoints)
    if body.closed and len(wps) < 3:
        raise Invalid("a loop needs 3 points")
    slots = tuple((s.uav_id, s.along_m, s.cross_m) for s in form.slots)
    uavs = [s[0] for s in slots]

    def make(t: float) -> FormationCommand:
        # the GCS flies it (on the simulation's thread): the nearest UAVs take the slots, and
        # the virtual leader's beacons give the formation its reference
        cmd = FormationCommand(
            t, "operator", wps, body.closed, body.laps, body.lead_in_m, t, body.speed_mps, slots
        )
        return sess.mission.sim.gcs.fly_formation(t, cmd)

    return await _send(sess, uavs, make, user)


@router.post("/uavs/{uav_id}/handoff", response_model=HandoffOut)
async def handoff(
    uav_id: int,
    body: Handoff,
    user: CurrentUser,
    sess: SessionDep,
    state: StateDep,
):
    """request (REQUEST_HANDOFF); grant / deny / release by the holder (GRANT_HANDOFF) or an
    instructor. Control of the UAV's station follows the seat over the data link: the previous
    holder's station releases it (#1), the new holder's requests it, the UAV answers (#21)."""
    role = Role(user.role)
    need = Perm.REQUEST_HANDOFF if body.action == "request" else Perm.GRANT_HANDOFF
    override = has_perm(role, Perm.CONTROL_SESSION)
    if not has_perm(role, need) and not override:
        raise Forbidden(f"a {role} may not {body.action} a handoff")
    if uav_id not in {u.id for u in sess.scenario.uavs}:
        raise NotFound(f"no UAV {uav_id}")
    db = state.db
    position = Position(body.position)

    def role_of(name: str | None) -> Role | None:
        from uastb.portal.db import find_user

        if name is None:
            return None
        with db.session() as s:
            found = find_user(s, name)
            return Role(found.role) if found is not None else None

    try:
        holder_role = role_of(sess.seats.holder(position, uav_id))  # sits on as an observer
        if body.action == "request":
            out = sess.seats.request_handoff(user.name, role, uav_id, position)
        elif body.action == "release":
            out = sess.seats.revoke(user.name, override, uav_id, position, holder_role)
        elif not body.to:
            raise SessionError("grant/deny need 'to': the requesting user")
        elif body.action == "grant":
            to_role = role_of(body.to)
            if to_role is None:
                raise SessionError(f"no user {body.to}")
            out = sess.seats.grant_handoff(
                user.name, override, uav_id, body.to, to_role, position, holder_role
            )
        else:
            out = sess.seats.deny_handoff(user.name, override, uav_id, body.to, position)
    except SessionError as exc:
        raise Refused(str(exc)) from None
    if body.action != "deny":
        # the seat changed hands: STANAG release by the previous holder, request by the next
        out["control"] = [c for c in await sess.sync_control() if c["uav"] == uav_id]
    return out


class InjectObstacle(BodyModel):
    kind: Literal["obstacle"]
    lon_deg: float = Field(..., ge=-180, le=180)
    lat_deg: float = Field(..., ge=-90, le=90)
    radius_m: float = Field(600.0, gt=0, le=20000)
    velocity_east_mps: float = Field(0.0, ge=-100, le=100)
    velocity_north_mps: float = Field(0.0, ge=-100, le=100)


class InjectTarget(BodyModel):
    kind: Literal["target"]
    lon_deg: float = Field(..., ge=-180, le=180)
    lat_deg: float = Field(..., ge=-90, le=90)


class InjectLink(BodyModel):
    kind: Literal["link_down", "link_up"]
    uavs: tuple[int, int] = Field(..., description="two UAV ids, or a UAV and 0 for the GCS link")


class InjectUavLost(BodyModel):
    kind: Literal["uav_lost"]
    uav: int


class InjectWind(BodyModel):
    kind: Literal["wind"]
    east_mps: float = Field(0.0, ge=-60, le=60, description="air moving towards the east")
    north_mps: float = Field(0.0, ge=-60, le=60, description="air moving towards the north")

    @model_validator(mode="after")
    def _speed(self) -> InjectWind:
        speed = math.hypot(self.east_mps, self.north_mps)
        if speed > 60.0:
            raise ValueError(f"wind speed must be at most 60 m/s (this is {speed:.1f} m/s)")
        return self


InjectIn = Annotated[
    InjectObstacle | InjectTarget | InjectLink | InjectUavLost | InjectWind,
    Field(discriminator="kind"),
]


class InjectOut(ApiModel):
    kind: str
    t_s: float
    id: str | None = None
    detail: str


@router.post("/inject", response_model=InjectOut)
async def inject(
    body: InjectIn,
    user: Annotated[AuthUser, Depends(require(Perm.INJECT_EVENTS))],
    sess: SessionDep,
):
    """An instructor inject: a pop-up (moving) obstacle, a new target, a link cut or restored
    (between two UAVs — an S(t) override — or a UAV and the GCS), a UAV lost, wind."""
    args = body.model_dump(exclude={"kind"})
    if body.kind in ("obstacle", "target"):
        _near_the_map(sess, body.lon_deg, body.lat_deg, f"the {body.kind}")
    try:
        rec = await sess.inject(body.kind, user.name, **args)
    except SessionError as exc:
        raise Refused(str(exc)) from None
    return {"kind": rec.kind, "t_s": rec.t_s, "id": rec.id, "detail": rec.detail}

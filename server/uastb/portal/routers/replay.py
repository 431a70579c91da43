"""Replay and review of recorded sessions: timeline, frames by sim time, a replay clock over a
websocket (play, pause, seek, 0.25–32× forwards or backwards), bookmarks, the after-action
review (JSON and an HTML hand-out) and track exports (CSV, KML).

Recordings outlive the server process: a session of before a restart is replayed from its file.
A replay builds each frame's picture from the recorded snapshot with the live code
(views.picture) for the caller's view (views.flags: planners get no sensor data, only roles with
VIEW_TRUTH get ground truth and the truth exports). While a session has not ended, its
recording is its current picture: every read of it follows the live stream's seat rule
(``deps.seat_refusal``: a trainee needs a seat in the session); after the end, the role alone.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import math
import time
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request, WebSocket
from fastapi.responses import HTMLResponse, PlainTextResponse, Response
from pydantic import Field
from starlette.requests import HTTPConnection
from starlette.websockets import WebSocketDisconnect

from uastb.geo import FastLocalMap
from uastb.portal.deps import (
    ApiModel,
    AuthUser,
    require,
    seat_refusal,
    websocket_user,
)
from uastb.portal.errors import Forbidden, Invalid, NotFound, PortalError, Refused
from uastb.portal.models import SessionOut
from uastb.portal.roles import Perm, Role, has_perm
from uastb.portal.sessions import ENDED, SessionError, TrainingSession
from uastb.portal.state import PortalState, StateDep
from uastb.record import aar
from uastb.record.store import Recorder, Recording, RecordingError
from uastb.scenario.schema import Scenario
from uastb.views import picture
from uastb.views.flags import ViewFlags

router = APIRouter(prefix="/api/sessions", tags=["replay"])
SPEEDS = (0.25, 32.0)  # |speed| bounds of the replay clock
TICK_S = 0.1  # the replay websocket sends a frame every 100 ms of wall time


class EventOut(ApiModel):
    seq: int
    t_s: float
    wall: float
    kind: str = Field(
        description="state, join, leave, assign, handoff_*, control, command, "
        "inject, sim (detections, phases), chat, bookmark …"
    )
    actor: str | None = None
    data: dict[str, Any]


class RecordingOut(ApiModel):
    session: int
    name: str
    scenario: str
    span_s: tuple[float, float]
    frames: int
    datagrams: int
    live: bool = Field(description="the session is still running (the recording grows)")
    events: list[EventOut]
    checkpoints: list[float] = Field(
        default_factory=list, description="sim times a live session can be branched from"
    )
    parent: dict | None = Field(None, description="a branch's origin: session and sim time")


class BookmarkIn(ApiModel):
    t_s: float = Field(ge=0)
    label: str = Field(min_length=1, max_length=200)


def _path(conn: HTTPConnection, session_id: int) -> Path:
    path = PortalState.of(conn.app).sessions.recording_path(session_id)
    if path is None or not path.is_file():
        raise NotFound(f"no recording of session {session_id}")
    return path


def _open(conn: HTTPConnection, session_id: int) -> Recording:
    try:
        return Recording(_path(conn, session_id))
    except RecordingError as exc:
        raise Invalid(str(exc)) from None


def _live(conn: HTTPConnection, session_id: int) -> bool:
    sess = PortalState.of(conn.app).sessions.sessions.get(session_id)
    return sess is not None and sess.state.value in ("running", "paused")


def _current(conn: HTTPConnection, session_id: int) -> TrainingSession | None:
    """The session while it has not ended (created, running, paused), else None."""
    sess = PortalState.of(conn.app).sessions.sessions.get(session_id)
    return sess if sess is not None and sess.state not in ENDED else None


@cache
def seated_while_live(perm: Perm) -> Callable[..., AuthUser]:
    """A dependency: the user holds ``perm`` and, while the session has not ended, passes the
    live stream's seat rule (``deps.seat_refusal``); else 403 with the reason."""
    holder = require(perm)

    def dependency(session_id: int, request: Request, user: AuthUser) -> AuthUser:
        sess = _current(request, session_id)
        why = seat_refusal(user, sess) if sess is not None else None
        if why is not None:
            raise Forbidden(why, required=f"{perm} and, while the session runs, a seat in it")
        return user

    # a real object, not a string FastAPI would look up in this module (``holder`` is local)
    dependency.__annotations__["user"] = Annotated[AuthUser, Depends(holder)]
    dependency.__name__ = f"seated_while_live_{perm}"
    return dependency


Watcher = Annotated[AuthUser, Depends(seated_while_live(Perm.VIEW_MAP))]
Reviewer = Annotated[AuthUser, Depends(seated_while_live(Perm.VIEW_TRUTH))]


def _may_see(role: Role, kind: str, data: dict) -> bool:
    """Events of the recording a role may read. Chat: the "all" channel for everyone, the other
    channels (crews, operations, instructors) for instructors and mission commanders only.
    Injects are ground truth (where a pop-up target really is, that a UAV was lost rather than
    out of touch): for roles with VIEW_TRUTH only."""
    if kind == "inject":
        return has_perm(role, Perm.VIEW_TRUTH)
    if kind != "chat":
        return True
    return data.get("channel") == "all" or has_perm(role, Perm.VIEW_TRUTH)


@functools.lru_cache(maxsize=16)
def _scenario_of(path: str, meta_scenario: str) -> tuple[Scenario, FastLocalMap]:
    """A recording's scenario and its map projection (built once per recording)."""
    scenario = Scenario.model_validate(json.loads(meta_scenario))
    return scenario, FastLocalMap(scenario.frame())


def _frame(rec: Recording, t_s: float, view: ViewFlags, span: tuple[float, float]) -> dict:
    """The picture of the recorded frame at ``t_s`` for ``view``, built like the live one."""
    try:
        got = rec.frame_at(t_s)
    except RecordingError as exc:
        raise Invalid(str(exc)) from None
    if got is None:
        return {"type": "picture", "replay": {"t_s": t_s, "span_s": list(span)}}
    t, snap, context = got
    scenario, local = _scenario_of(str(rec.path), json.dumps(rec.meta["scenario"]))
    stations = {int(k): str(v) for k, v in (context.get("stations") or {}).items()}
    summary, alerts = context.get("session", {}), context.get("alerts", [])
    out = picture.build(snap, scenario, local, summary, view, stations, alerts)
    out["replay"] = {"t_s": round(t_s, 3), "frame_t_s": t, "span_s": list(span)}
    return out


@router.get("/{session_id}/recording", response_model=RecordingOut)
def recording(
    session_id: int,
    request: Request,
    user: Watcher,
):
    """What was recorded: span, counts, and the timeline of events."""
    with _open(request, session_id) as rec:
        span = rec.span()
        return {
            "session": session_id,
            "name": str(rec.meta.get("name", "")),
            "scenario": (rec.meta.get("scenario") or {}).get("name", ""),
            "span_s": span,
            "frames": rec.frame_count(),
            "datagrams": rec.datagram_count(),
            "live": _live(request, session_id),
            "events": [
                e.as_dict() for e in rec.events() if _may_see(Role(user.role), e.kind, e.data)
            ],
            "checkpoints": [c["t_s"] for c in rec.checkpoints()],
            "parent": rec.meta.get("parent"),
        }


@router.get("/{session_id}/recording/frame")
def recording_frame(
    session_id: int,
    request: Request,
    user: Watcher,
    t_s: float = Query(0.0, description="sim time; the last frame at or before it"),
) -> Response:
    """The recorded picture at a sim time, tailored to the caller's role."""
    with _open(request, session_id) as rec:
        frame = _frame(rec, t_s, ViewFlags.of(Role(user.role)), rec.span())
    return Response(picture.to_json(frame), media_type="application/json")


@router.post("/{session_id}/bookmarks", response_model=EventOut, status_code=201)
def add_bookmark(
    session_id: int,
    body: BookmarkIn,
    request: Request,
    user: Annotated[AuthUser, Depends(require(Perm.CONTROL_SESSION))],
):
    """An instructor's bookmark on the recording's timeline (replay can jump to it)."""
    path = _path(request, session_id)
    with Recording(path) as rec:
        t0, t1 = rec.span()
    if not t0 - 1.0 <= body.t_s <= t1 + 1.0:
        reason = f"t_s {body.t_s:g} is outside the recording ({t0:g}–{t1:g} s of sim time)"
        raise Invalid(reason)
    wall = time.time()
    writer = Recorder(path, {})
    try:
        writer.event(body.t_s, "bookmark", user.name, {"label": body.label}, wall)
        writer.commit()
    finally:
        writer.close()
    with Recording(path) as rec:
        mine = [e for e in rec.events(("bookmark",)) if e.wall == wall and e.actor == user.name]
    return mine[-1].as_dict()


class BranchIn(ApiModel):
    t_s: float = Field(
        ge=0, description="sim time; the branch starts at the checkpoint at or before"
    )


@router.post("/{session_id}/recording/branch", response_model=SessionOut, status_code=201)
async def branch(
    session_id: int,
    body: BranchIn,
    request: Request,
    user: Annotated[AuthUser, Depends(require(Perm.CONTROL_SESSION))],
    state: StateDep,
):
    """Take over from here: a new live session from the recording's checkpoint at or before
    ``t_s`` (the world as it was, the seats as they were); its recording names its parent."""
    _path(request, session_id)
    try:
        sess = await state.sessions.branch(session_id, body.t_s, user.name)
    except SessionError as exc:
        raise Refused(str(exc)) from None
    return sess.summary()


@router.get("/{session_id}/recording/aar")
def after_action_review(
    session_id: int,
    request: Request,
    user: Reviewer,
) -> dict[str, Any]:
    """The after-action review (per session and per trainee) as data."""
    with _open(request, session_id) as rec:
        return aar.review(rec)


@router.get("/{session_id}/recording/aar.html", response_class=HTMLResponse)
def after_action_report(
    session_id: int,
    request: Request,
    user: Reviewer,
):
    """The review as a self-contained HTML hand-out (print it to PDF from the browser)."""
    with _open(request, session_id) as rec:
        body = aar.report_html(aar.review(rec))
    name = f"aar-session-{session_id}.html"
    return HTMLResponse(body, headers={"Content-Disposition": f'inline; filename="{name}"'})


def _download(request, session_id: int, render, media_type: str, ext: str):
    with _open(request, session_id) as rec:
        body = render(rec)
    return PlainTextResponse(
        body,
        media_type=media_type,
        headers={"Content-Disposition": f'attachment; filename="tracks-{session_id}.{ext}"'},
    )


@router.get("/{session_id}/recording/tracks.csv", response_class=PlainTextResponse)
def tracks_csv(
    session_id: int,
    request: Request,
    user: Reviewer,
):
    return _download(request, session_id, aar.tracks_csv, "text/csv", "csv")


@router.get("/{session_id}/recording/tracks.kml", response_class=PlainTextResponse)
def tracks_kml(
    session_id: int,
    request: Request,
    user: Reviewer,
):
    kml = "application/vnd.google-earth.kml+xml"
    return _download(request, session_id, aar.tracks_kml, kml, "kml")


# -- the replay clock -------------------------------------------------------------------------
class ReplayClock:
    """Sim time of a replay: advances at ``speed`` × wall time while playing (negative =
    backwards), stops at either end of the span."""

    def __init__(self, span: tuple[float, float], t_s: float, speed: float = 1.0) -> None:
        self.span = span
        self.t_s = min(max(t_s, span[0]), span[1])
        self.speed = speed
        self.playing = False

    def command(self, msg: dict) -> None:
        if not isinstance(msg, dict):
            raise ValueError("a command is a JSON object")
        cmd = msg.get("cmd")
        if cmd == "play":
            self.playing = True
        elif cmd == "pause":
            self.playing = False
        elif cmd == "seek":
            t_s = float(msg["t_s"])
            if not math.isfinite(t_s):
                raise ValueError("t_s must be a finite number of seconds")
            self.t_s = min(max(t_s, self.span[0]), self.span[1])
        elif cmd == "speed":
            speed = float(msg["speed"])
            if not (SPEEDS[0] <= abs(speed) <= SPEEDS[1]) or not math.isfinite(speed):
                raise ValueError(f"speed must be ±{SPEEDS[0]:g}…{SPEEDS[1]:g}")
            self.speed = speed
        else:
            raise ValueError(f"unknown command {cmd!r}")

    def advance(self, wall_s: float) -> None:
        if not self.playing:
            return
        t = self.t_s + self.speed * wall_s
        if t <= self.span[0] or t >= self.span[1]:
            t = min(max(t, self.span[0]), self.span[1])
            self.playing = False
        self.t_s = t


@router.websocket("/{session_id}/replay")
async def replay(
    websocket: WebSocket,
    session_id: int,
    t_s: float = Query(0.0),
    speed: float = Query(1.0),
):
    """Stream the recording on a replay clock; send {"cmd": "play"|"pause"|"seek"|"speed"}."""
    user = await websocket_user(websocket, Perm.VIEW_MAP, "view the map")
    if user is None:
        return
    role = Role(user.role)
    sess = _current(websocket, session_id)
    if sess is not None and (why := seat_refusal(user, sess)) is not None:
        await websocket.close(code=4403, reason=why[:120])
        return
    try:
        rec = Recording(_path(websocket, session_id))
    except (PortalError, RecordingError) as exc:
        why = exc.detail() if isinstance(exc, PortalError) else exc
        await websocket.close(code=4404, reason=str(why)[:120])
        return
    await websocket.accept()
    if sess is not None:  # the seat rule holds until the session ends (re-checked every 2 s)
        PortalState.of(websocket.app).sockets().require(
            websocket, lambda: seat_refusal(user, sess) if sess.state not in ENDED else None
        )
    view = ViewFlags.of(role)
    clock = ReplayClock(rec.span(), t_s, speed if SPEEDS[0] <= abs(speed) <= SPEEDS[1] else 1.0)
    loop = asyncio.get_running_loop()
    receiver = asyncio.ensure_future(websocket.receive_text())
    last = loop.time()
    try:
        while True:
            clock.span = await asyncio.to_thread(rec.span)  # a live recording grows
            frame = await asyncio.to_thread(_frame, rec, clock.t_s, view, clock.span)
            frame["replay"] |= {"speed": clock.speed, "playing": clock.playing}
            await websocket.send_text(picture.to_json(frame))
            done, _ = await asyncio.wait({receiver}, timeout=TICK_S)
            if receiver in done:
                text = receiver.result()
                receiver = asyncio.ensure_future(websocket.receive_text())
                try:
                    clock.command(json.loads(text))
                except (ValueError, KeyError, TypeError) as exc:
                    await websocket.send_text(json.dumps({"type": "error", "reason": str(exc)}))
            now = loop.time()
            clock.advance(now - last)
            last = now
    except PortalError as exc:  # a damaged frame: say so and end the replay
        with contextlib.suppress(Exception):
            await websocket.send_text(json.dumps({"type": "error", "reason": exc.detail()}))
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        receiver.cancel()
        rec.close()
        with contextlib.suppress(Exception):
            await websocket.close()

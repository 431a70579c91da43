"""Route XML uploads: the route library (files under data_dir/routes) and per-session routes.

Uploads need upload_routes, reads view_map (in each signature). A route is validated against a
bundled scenario (library) or the session's scenario before anything is stored, so a rejected
upload changes nothing. Errors: 413 oversize, 400 malformed XML or DOCTYPE, 422 schema or
semantic problems; each body is {"error": "invalid_route", "kind", "reason", "line", "column"}.

A session takes uploads only from those seated in it (the seat rule of its live picture,
``deps.seat_refusal``; instructors and mission commanders always), within caps per user and per
session (``PortalSettings.session_route*``): over a count 429, over the bytes 413, each body
{"error": "limit", "limit", "max", "reason"}.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import re
import threading
import time
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from uastb.portal.deps import ApiModel, AuthUser, PortalSettings, SessionDep, require, seat_refusal
from uastb.portal.errors import (
    Exists,
    Forbidden,
    InvalidRoute,
    NotFound,
    OverLimit,
    ScenarioBroken,
    UnsupportedMedia,
)
from uastb.portal.roles import Perm, Role, has_perm
from uastb.portal.state import PortalState, StateDep
from uastb.scenario.loader import ScenarioError, load_scenario
from uastb.scenario.routes import MAX_BYTES, RouteDoc, RouteError, validate_route
from uastb.scenario.schema import Scenario

router = APIRouter(prefix="/api", tags=["routes"])

INDEX_FILE = "index.json"
_MULTIPART_OVERHEAD = 16 * 1024
_STATUS = {"size": 413, "syntax": 400, "doctype": 400, "schema": 422, "semantic": 422}
_XML_TYPES = ("application/xml", "text/xml", "application/octet-stream", "text/plain")
_LOCK = threading.Lock()

Uploader = Annotated[AuthUser, Depends(require(Perm.UPLOAD_ROUTES))]
Viewer = Annotated[AuthUser, Depends(require(Perm.VIEW_MAP))]


class LoiterOut(ApiModel):
    lon_deg: float
    lat_deg: float
    radius_m: float
    direction: str
    duration_s: float | None


class RouteOut(ApiModel):
    """A stored route as the API shows it."""

    id: str
    name: str
    scenario: str
    closed: bool
    speed_mps: float
    waypoint_count: int
    waypoints: list[tuple[float, float]]
    loiters: list[LoiterOut]
    formation: str | None

    @classmethod
    def of(cls, route_id: str, route: RouteDoc, scenario: str) -> RouteOut:
        return cls(
            id=route_id,
            name=route.name,
            scenario=scenario,
            closed=route.closed,
            speed_mps=route.speed_mps,
            waypoint_count=len(route.waypoints),
            waypoints=[(w.lon_deg, w.lat_deg) for w in route.waypoints],
            loiters=[LoiterOut(**z.model_dump()) for z in route.loiters],
            formation=route.formation_id,
        )


def route_id(name: str) -> str:
    """File-safe id of a route name: lower-case [a-z0-9_-], at most 64 characters."""
    slug = re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")[:64].strip("-")
    return slug or "route-" + hashlib.sha256(name.encode()).hexdigest()[:12]


# ---------------------------------------------------------------------------------- errors
def _invalid(status: int, kind: str, reason: str, line=None, column=None, **extra) -> InvalidRoute:
    return InvalidRoute(reason, status=status, kind=kind, line=line, column=column, **extra)


def _route_error(exc: RouteError) -> InvalidRoute:
    problems = [{"line": ln, "column": col, "reason": r} for ln, col, r in exc.problems]
    return _invalid(
        _STATUS[exc.kind], exc.kind, exc.reason, exc.line, exc.column, problems=problems
    )


# ---------------------------------------------------------------------------------- body
async def _read_capped(request: Request, cap: int) -> bytes:
    """The request body, refused with 413 as soon as it exceeds `cap` bytes."""
    declared = request.headers.get("content-length", "")
    too_big = _invalid(413, "size", f"upload larger than {MAX_BYTES} bytes")
    if declared.isdigit() and int(declared) > cap:
        raise too_big
    buf = bytearray()
    async for chunk in request.stream():
        buf += chunk
        if len(buf) > cap:
            raise too_big
    return bytes(buf)


async def _upload_bytes(request: Request) -> bytes:
    """Route XML from a raw XML body or from the multipart field "file"."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype == "multipart/form-data":
        return await _multipart_file(request)
    if ctype and ctype not in _XML_TYPES and not ctype.endswith("+xml"):
        raise UnsupportedMedia(f"send application/xml or multipart/form-data, not {ctype}")
    return await _read_capped(request, MAX_BYTES)


async def _multipart_file(request: Request) -> bytes:
    body = await _read_capped(request, MAX_BYTES + _MULTIPART_OVERHEAD)

    async def replay() -> dict[str, Any]:
        return {"type": "http.request", "body": body, "more_body": False}

    try:
        form = await Request(request.scope, replay).form(max_files=1, max_fields=8)
    except Exception as exc:  # starlette raises several types for bad multipart bodies
        raise _invalid(400, "request", f"unreadable multipart body: {exc}") from None
    try:
        item = form.get("file")
        if item is None:
            raise _invalid(400, "request", "multipart upload needs a 'file' field")
        if isinstance(item, str):
            return item.encode("utf-8")
        return await item.read(MAX_BYTES + 1)
    finally:
        await form.close()


# ---------------------------------------------------------------------------------- scenarios
def _bundled_scenario(state: PortalState, name: str) -> Scenario:
    manager = state.sessions
    if name not in manager.scenario_names():
        raise NotFound(f"no scenario {name!r}; have {manager.scenario_names()}")
    path = Path(manager.scenarios_dir) / f"{name}.xml"
    try:
        return _load_cached(str(path), path.stat().st_mtime_ns)
    except (ScenarioError, OSError) as exc:
        raise ScenarioBroken(str(exc)) from None


@functools.lru_cache(maxsize=16)
def _load_cached(path: str, _mtime_ns: int) -> Scenario:
    return load_scenario(path)


async def _validated(data: bytes, scenario: Scenario, source: str) -> RouteDoc:
    try:
        return await run_in_threadpool(validate_route, data, scenario, source)
    except RouteError as exc:
        raise _route_error(exc) from None


# ---------------------------------------------------------------------------------- library
class RouteLibrary:
    """Route XML files plus index.json under one directory; writes are atomic and serialised."""

    def __init__(self, directory: Path) -> None:
        self.dir = Path(directory)

    def index(self) -> dict[str, dict[str, Any]]:
        try:
            return json.loads((self.dir / INDEX_FILE).read_text("utf-8"))["routes"]
        except FileNotFoundError:
            return {}

    def get(self, key: str) -> dict[str, Any] | None:
        idx = self.index()
        if key in idx:
            return idx[key]
        return next((e for e in idx.values() if e["route"]["name"] == key), None)

    def xml(self, entry: dict[str, Any]) -> bytes:
        return (self.dir / f"{entry['route']['id']}.xml").read_bytes()

    def add(self, out: RouteOut, data: bytes, user: str) -> None:
        """Store a validated route (XML first, then the index); 409 if its id or name is taken."""
        with _LOCK:
            idx = self.index()
            clash = out.id in idx or any(e["route"]["name"] == out.name for e in idx.values())
            if clash:
                raise Exists(f"route {out.name!r} ({out.id}) exists")
            self.dir.mkdir(parents=True, exist_ok=True)
            xml_path = self.dir / f"{out.id}.xml"
            _atomic_write(xml_path, data)
            idx[out.id] = {
                "route": out.model_dump(mode="json"),
                "uploaded_by": user,
                "uploaded_at": time.time(),
                "sha256": hashlib.sha256(data).hexdigest(),
            }
            try:
                _atomic_write(self.dir / INDEX_FILE, json.dumps({"routes": idx}).encode())
            except OSError:
                xml_path.unlink(missing_ok=True)
                raise

    def remove(self, key: str) -> dict[str, Any] | None:
        """Take a route out of the library (index first, then its XML); the entry, or None."""
        with _LOCK:
            idx = self.index()
            entry = idx.get(key) or next(
                (e for e in idx.values() if e["route"]["name"] == key), None
            )
            if entry is None:
                return None
            del idx[entry["route"]["id"]]
            _atomic_write(self.dir / INDEX_FILE, json.dumps({"routes": idx}).encode())
            (self.dir / f"{entry['route']['id']}.xml").unlink(missing_ok=True)
            return entry


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _library(state: PortalState) -> RouteLibrary:
    return RouteLibrary(Path(state.settings.data_dir) / "routes")


def _entry(state: PortalState, name: str) -> dict[str, Any]:
    entry = _library(state).get(name)
    if entry is None:
        raise NotFound(f"no route {name!r} in the library")
    return entry


# ---------------------------------------------------------------------------------- session caps
def seated_uploader(
    user: Annotated[AuthUser, Depends(require(Perm.UPLOAD_ROUTES))], sess: SessionDep
) -> AuthUser:
    """UPLOAD_ROUTES, and a seat in the session (instructors and mission commanders: any)."""
    why = seat_refusal(user, sess)
    if why is not None:
        raise Forbidden(why, required=f"{Perm.UPLOAD_ROUTES} and a seat in the session")
    return user


SessionUploader = Annotated[AuthUser, Depends(seated_uploader)]


def _within_caps(routes: dict[str, dict[str, Any]], user: str, size: int, cfg: PortalSettings):
    """Refuse a further upload of ``size`` bytes by ``user`` over a cap: 429 count, 413 bytes."""
    mine = [e for e in routes.values() if e["uploaded_by"] == user]
    caps = (
        ("session_routes_per_user", cfg.session_routes_per_user, len(mine) + 1, "routes by you"),
        ("session_routes_per_session", cfg.session_routes_per_session, len(routes) + 1, "routes"),
        (
            "session_route_bytes_per_user",
            cfg.session_route_bytes_per_user,
            sum(len(e["xml"]) for e in mine) + size,
            "bytes of routes by you",
        ),
        (
            "session_route_bytes_per_session",
            cfg.session_route_bytes_per_session,
            sum(len(e["xml"]) for e in routes.values()) + size,
            "bytes of routes",
        ),
    )
    for limit, most, would_be, what in caps:
        if would_be > most:
            reason = f"this session takes at most {most} {what} ({limit}); this would be {would_be}"
            status = 413 if "bytes" in limit else 429
            raise OverLimit(reason, status=status, limit=limit, max=most)


# ---------------------------------------------------------------------------------- endpoints
@router.post("/routes", status_code=201, response_model=RouteOut)
async def upload_route(
    request: Request,
    user: Uploader,
    state: StateDep,
    scenario: Annotated[str, Query(pattern=r"^[A-Za-z0-9_.\-]{1,64}$")] = "kabul",
) -> RouteOut:
    """Validate route XML against a bundled scenario and add it to the route library."""
    data = await _upload_bytes(request)
    sc = _bundled_scenario(state, scenario)
    route = await _validated(data, sc, "upload")
    out = RouteOut.of(route_id(route.name), route, scenario)
    await run_in_threadpool(_library(state).add, out, data, user.name)
    return out


@router.get("/routes", response_model=list[RouteOut])
async def list_routes(user: Viewer, state: StateDep) -> list[dict]:
    """Every route in the library, by id."""
    idx = await run_in_threadpool(_library(state).index)
    return [idx[k]["route"] for k in sorted(idx)]


@router.get("/routes/{name}", response_model=RouteOut)
async def get_route(name: str, user: Viewer, state: StateDep) -> dict:
    """One library route (by id or by exact name)."""
    return _entry(state, name)["route"]


@router.get("/routes/{name}/xml")
async def get_route_xml(name: str, user: Viewer, state: StateDep) -> Response:
    """The stored XML of a library route, byte for byte."""
    entry = _entry(state, name)
    data = await run_in_threadpool(_library(state).xml, entry)
    return Response(data, media_type="application/xml")


@router.delete("/routes/{name}", status_code=204)
async def delete_route(name: str, user: Uploader, state: StateDep) -> Response:
    """Remove a library route: whoever uploaded it, or an instructor / mission commander."""
    entry = _entry(state, name)
    if entry.get("uploaded_by") != user.name and not has_perm(Role(user.role), Perm.COMMAND_SWARM):
        reason = f"only {entry.get('uploaded_by')} (who uploaded it) or an instructor may delete it"
        raise Forbidden(reason)
    await run_in_threadpool(_library(state).remove, entry["route"]["id"])
    return Response(status_code=204)


@router.post("/sessions/{session_id}/routes", status_code=201, response_model=RouteOut)
async def upload_session_route(
    request: Request, user: SessionUploader, sess: SessionDep, state: StateDep
) -> RouteOut:
    """Validate route XML against the session's scenario and attach it to the session (within
    the caps per user and per session)."""
    cfg = state.settings
    data = await _upload_bytes(request)
    _within_caps(getattr(sess, "routes", None) or {}, user.name, len(data), cfg)  # before parsing
    route = await _validated(data, sess.scenario, f"session {sess.id}")
    out = RouteOut.of(route_id(route.name), route, sess.scenario.name)
    routes: dict[str, dict[str, Any]] = getattr(sess, "routes", None) or {}
    if out.id in routes:
        raise Exists(f"session route {out.name!r} exists")
    _within_caps(routes, user.name, len(data), cfg)  # again: others may have uploaded meanwhile
    routes[out.id] = {"route": route, "out": out, "xml": data, "uploaded_by": user.name}
    sess.routes = routes
    return out


@router.get("/sessions/{session_id}/routes", response_model=list[RouteOut])
async def list_session_routes(user: Viewer, sess: SessionDep) -> list[RouteOut]:
    """Routes uploaded to a session."""
    routes = getattr(sess, "routes", None) or {}
    return [routes[k]["out"] for k in sorted(routes)]

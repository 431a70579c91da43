"""Portal dependencies: settings, database, the authenticated user, permission checks, the
session of a path (``SessionDep``), install()."""

from __future__ import annotations

import asyncio
import contextlib
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Annotated, Literal
from urllib.parse import urlsplit

from argon2 import PasswordHasher
from fastapi import Depends, FastAPI, HTTPException, status
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.concurrency import run_in_threadpool
from starlette.requests import HTTPConnection
from starlette.websockets import WebSocket, WebSocketState

from uastb.portal import security
from uastb.portal.bodylimit import MAX_BODY_BYTES
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.errors import Forbidden, NotFound, PortalError, install_error_handlers
from uastb.portal.jsonsafe import replace_non_finite
from uastb.portal.roles import COMMAND_ROLES, Perm, Role, explain, has_perm
from uastb.portal.sessions import SessionError, TrainingSession
from uastb.portal.state import PortalState, StateDep


class ApiModel(BaseModel):
    """Base of every API body and answer: NaN and ±Infinity are refused (JSON allows neither;
    a NaN that got into a command would reach the picture every client parses)."""

    model_config = ConfigDict(allow_inf_nan=False)


class BodyModel(ApiModel):
    """Base of every request body: a field the route does not know is refused (422) rather
    than ignored — ``{"kind": "wind", "speed_mps": 1e308}`` is not a calm wind."""

    model_config = ConfigDict(allow_inf_nan=False, extra="forbid")


class PortalSettings(BaseModel):
    """Settings of the accounts layer (built from the project Settings by the app factory)."""

    data_dir: Path
    secret_key: str = Field(min_length=16, repr=False)
    cookie_name: str = "uastb_session"
    cookie_secure: bool = False
    token_ttl_s: int = Field(default=43200, gt=0)
    # login throttle (see uastb.portal.security)
    throttle_free_failures: int = 3
    throttle_lockout_failures: int = 10
    throttle_ip_free_failures: int = 30
    throttle_ip_lockout_failures: int = 100
    throttle_window_s: float = 600.0
    throttle_base_delay_s: float = 0.5
    throttle_max_delay_s: float = 5.0
    # argon2id cost (argon2-cffi defaults); stored hashes with other costs are rehashed on login
    argon2_time_cost: int = 3
    argon2_memory_kib: int = 65536
    argon2_parallelism: int = 4
    max_body_bytes: int = Field(default=MAX_BODY_BYTES, ge=1)  # any request body (413 over it)
    # routes uploaded to one session (portal.routers.routes): count and bytes of XML, per user
    # and in all; over a count 429, over bytes 413, the limit named
    session_routes_per_user: int = Field(default=20, ge=0)
    session_route_bytes_per_user: int = Field(default=2_000_000, ge=0)
    session_routes_per_session: int = Field(default=100, ge=0)
    session_route_bytes_per_session: int = Field(default=10_000_000, ge=0)

    @property
    def db_path(self) -> Path:
        """Where the portal database lives: data_dir / DB_FILENAME."""
        return self.data_dir / DB_FILENAME

    def hasher(self) -> PasswordHasher:
        """The argon2 hasher with these costs."""
        return security.make_hasher(
            self.argon2_time_cost, self.argon2_memory_kib, self.argon2_parallelism
        )

    def throttle(self) -> security.LoginThrottle:
        """A fresh login throttle with these figures."""
        return security.LoginThrottle(
            free_failures=self.throttle_free_failures,
            lockout_failures=self.throttle_lockout_failures,
            ip_free_failures=self.throttle_ip_free_failures,
            ip_lockout_failures=self.throttle_ip_lockout_failures,
            window_s=self.throttle_window_s,
            base_delay_s=self.throttle_base_delay_s,
            max_delay_s=self.throttle_max_delay_s,
        )


@dataclass(frozen=True)
class AuthUser:
    """The authenticated caller: who, which role, and which credential was presented."""

    id: int
    name: str
    role: Role
    token_id: int
    via: Literal["bearer", "cookie"]

    def can(self, perm: Perm) -> bool:
        """True when the user's role holds `perm`."""
        return has_perm(self.role, perm)


def get_settings(conn: HTTPConnection) -> PortalSettings:
    """The PortalSettings put on the portal state by install()."""
    return PortalState(conn.app.state).settings


def get_db(conn: HTTPConnection) -> Database:
    """The Database put on the portal state by install()."""
    return PortalState(conn.app.state).db


def get_hasher(conn: HTTPConnection) -> PasswordHasher:
    """The argon2 hasher put on the portal state by install()."""
    return PortalState(conn.app.state).password_hasher


def get_throttle(conn: HTTPConnection) -> security.LoginThrottle:
    """The login throttle put on the portal state by install()."""
    return PortalState(conn.app.state).login_throttle


def unauthorized(reason: str) -> HTTPException:
    """A 401 with `WWW-Authenticate: Bearer`."""
    return HTTPException(
        status.HTTP_401_UNAUTHORIZED,
        detail={"error": "unauthorized", "reason": reason},
        headers={"WWW-Authenticate": "Bearer"},
    )


def _credential(
    conn: HTTPConnection, settings: PortalSettings, query_token: bool = False
) -> tuple[str, str]:
    """(kind, raw token) from `Authorization: Bearer` (preferred) or the session cookie; with
    query_token (websockets, where browsers cannot set headers) also from `?token=`."""
    auth = conn.headers.get("authorization")
    if auth:
        scheme, _, value = auth.partition(" ")
        if scheme.lower() != "bearer" or not value.strip():
            raise unauthorized("malformed Authorization header")
        return "bearer", value.strip()
    cookie = conn.cookies.get(settings.cookie_name)
    if cookie:
        raw = security.read_cookie(settings.secret_key, cookie, settings.token_ttl_s)
        if raw is None:
            raise unauthorized("invalid or expired session cookie")
        return "cookie", raw
    if query_token and conn.query_params.get("token"):
        return "bearer", conn.query_params["token"]
    raise unauthorized("not authenticated")


SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


def check_same_origin(conn: HTTPConnection) -> None:
    """Cross-site request forgery guard for cookie-authenticated requests.

    A browser sends ``Origin`` with every websocket handshake and every cross-origin (and most
    same-origin) state-changing request; when it names another site than the one addressed
    (``Host``), the request is refused, whatever SameSite did. Safe methods (GET, HEAD) and
    requests without an Origin (non-browser clients) pass; bearer tokens are never sent by a
    browser on its own, so they need no such check."""
    is_ws = conn.scope.get("type") == "websocket"
    if not is_ws and conn.scope.get("method", "GET") in SAFE_METHODS:
        return
    origin = conn.headers.get("origin")
    if origin is None:
        return
    host = conn.headers.get("host", "")
    if origin == "null" or urlsplit(origin).netloc.lower() != host.lower():
        raise Forbidden(f"cross-site request from {origin} refused (cookie authentication)")


def authenticate(
    conn: HTTPConnection, settings: PortalSettings, db: Database, query_token: bool = False
) -> AuthUser:
    """The user behind the presented credential; raises the 401 HTTPException otherwise (and
    Forbidden for a cookie sent from another site)."""
    kind, raw = _credential(conn, settings, query_token)
    if kind == "cookie":
        check_same_origin(conn)
    with db.session() as s:
        found = security.lookup_token(s, raw, kind)
        if found is None:
            raise unauthorized("invalid, expired or revoked credentials")
        tok, user = found
        via: Literal["bearer", "cookie"] = "bearer" if kind == "bearer" else "cookie"
        return AuthUser(id=user.id, name=user.name, role=user.role, token_id=tok.id, via=via)


def seat_refusal(user: AuthUser, sess) -> str | None:
    """The seat rule of a session's current picture (the live stream, and the recording while
    the session has not ended): instructors and mission commanders see any session, everyone
    else only one they hold a seat in (``sess.positions``). None when ``user`` may; else why not."""
    if Role(user.role) in COMMAND_ROLES or user.name in sess.positions.values():
        return None
    return f"{user.name} holds no seat in session {sess.id}; join it first"


def current_user(
    conn: HTTPConnection,
    settings: Annotated[PortalSettings, Depends(get_settings)],
    db: Annotated[Database, Depends(get_db)],
) -> AuthUser:
    """Dependency: the user behind the bearer token or session cookie; 401 if none is valid.
    Kept on the request's state too (routes that record refusals name who tried)."""
    user = authenticate(conn, settings, db)
    conn.state.user = user
    return user


@dataclass
class _SocketGrant:
    """What an open websocket was accepted on: the credential, the role, and (for some streams)
    a check of a right that can lapse while it is open (a seat)."""

    name: str
    token_id: int
    role: str
    still_allowed: Callable[[], str | None] | None = None


class OpenSockets:
    """The authenticated websockets of each account, so that disabling, deleting, demoting or
    re-passwording it ends them too (a stream keeps the role it was opened with).

    The API's account changes close them at once (``close_user``). Besides, every
    ``recheck_s`` while any is open, each socket's credential is looked up again in the
    database — so a change made elsewhere (``uastb users passwd`` in another process, a token
    expiring, a sign-out) ends it too (4401) — and a stream's ``still_allowed`` check, when it
    has one, is asked again: a reason closes the socket with 4403 (a trainee who lost the seat
    the stream needed)."""

    def __init__(self, db: Database | None = None, recheck_s: float = 2.0) -> None:
        self._grants: weakref.WeakKeyDictionary[WebSocket, _SocketGrant] = (
            weakref.WeakKeyDictionary()
        )
        self._db = db
        self.recheck_s = recheck_s
        self._task: asyncio.Task | None = None

    def add(self, ws: WebSocket, user: AuthUser) -> None:
        self._grants[ws] = _SocketGrant(user.name, user.token_id, str(user.role))
        self._ensure_rechecks()

    def require(self, ws: WebSocket, still_allowed: Callable[[], str | None]) -> None:
        """Keep ``ws`` open only while ``still_allowed()`` returns None (else: the reason)."""
        grant = self._grants.get(ws)
        if grant is not None:
            grant.still_allowed = still_allowed

    def of(self, name: str) -> list[WebSocket]:
        """The account's websockets still registered."""
        return [ws for ws, g in list(self._grants.items()) if g.name == name]

    async def close_user(self, name: str, reason: str, code: int = 4401) -> int:
        """Close the account's open websockets; how many were closed."""
        closed = 0
        for ws in self.of(name):
            self._grants.pop(ws, None)
            if await _close(ws, code, reason):
                closed += 1
        return closed

    def _ensure_rechecks(self) -> None:
        if self._db is None or (self._task is not None and not self._task.done()):
            return
        try:
            self._task = asyncio.get_running_loop().create_task(self._rechecks())
        except RuntimeError:  # no running loop (a synchronous caller): nothing to watch from
            self._task = None

    async def _rechecks(self) -> None:
        while len(self._grants):
            await asyncio.sleep(self.recheck_s)
            with contextlib.suppress(Exception):  # a busy database: try again next period
                await self.recheck()

    async def recheck(self) -> int:
        """Look every open socket's credential up again and ask its lapsing rights; close those
        that lost them. How many were closed."""
        open_ = [
            (ws, g)
            for ws, g in list(self._grants.items())
            if ws.application_state is WebSocketState.CONNECTED
        ]
        if not open_ or self._db is None:
            return 0
        roles = await run_in_threadpool(self._live_roles, {g.token_id for _, g in open_})
        closed = 0
        for ws, grant in open_:
            role = roles.get(grant.token_id)
            if role is None:
                why, code = "your sign-in ended (signed out, expired, or the account changed)", 4401
            elif role != grant.role:
                why, code = f"your role is now {role}; sign in again", 4401
            elif grant.still_allowed is not None:
                why, code = grant.still_allowed(), 4403
            else:
                why = None
            if why is not None and await _close(ws, code, why):
                closed += 1
        return closed

    def _live_roles(self, token_ids: set[int]) -> dict[int, str]:
        with self._db.session() as s:
            return security.live_token_roles(s, token_ids)


async def _close(ws: WebSocket, code: int, reason: str) -> bool:
    """Close an accepted, open websocket (one not accepted yet, or closing, is left to its
    handler); whether it was closed here."""
    if ws.application_state is not WebSocketState.CONNECTED:
        return False
    try:
        await ws.close(code=code, reason=reason[:120])
    except Exception:
        return False
    return True


def open_sockets(app: FastAPI) -> OpenSockets:
    """The app's registry of authenticated websockets (PortalState.sockets)."""
    return PortalState.of(app).sockets()


async def user_from_websocket(ws: WebSocket) -> AuthUser | None:
    """The user of a websocket before accept(): cookie, bearer header or `?token=`; else None.
    The socket is remembered for the account (OpenSockets)."""
    try:
        user = await run_in_threadpool(
            authenticate, ws, get_settings(ws), get_db(ws), query_token=True
        )
    except (HTTPException, PortalError):
        return None
    open_sockets(ws.app).add(ws, user)
    return user


async def websocket_user(ws: WebSocket, perm: Perm, doing: str) -> AuthUser | None:
    """The websocket's user when authenticated and holding ``perm``; otherwise the socket is
    closed (4401 not authenticated, 4403 "a ROLE may not DOING") and None is returned."""
    user = await user_from_websocket(ws)
    if user is None:
        await ws.close(code=4401, reason="not authenticated")
        return None
    if not has_perm(user.role, perm):
        await ws.close(code=4403, reason=f"a {Role(user.role)} may not {doing}")
        return None
    return user


@cache
def require(perm: Perm) -> Callable[..., AuthUser]:
    """A dependency yielding the current user if their role holds `perm`, else a 403 with reason.

    Cached, so `require(Perm.X)` is the same object everywhere (usable in dependency_overrides).
    """

    def dependency(user: Annotated[AuthUser, Depends(current_user)]) -> AuthUser:
        if not has_perm(user.role, perm):
            raise Forbidden(explain(user.role, perm), required=str(perm))
        return user

    dependency.__name__ = f"require_{perm}"
    return dependency


CurrentUser = Annotated[AuthUser, Depends(current_user)]


def live_session(session_id: int, state: StateDep) -> TrainingSession:
    """Dependency: the live session named by the path's ``session_id``; 404 when there is none.

    Declare it after the user dependency of a route, so that 401/403 come before the 404."""
    try:
        return state.sessions.get(session_id)
    except SessionError as exc:
        raise NotFound(str(exc)) from None


SessionDep = Annotated[TrainingSession, Depends(live_session)]
"""The live session of a route's ``{session_id}`` (404 ``no session N`` otherwise)."""


def install(app: FastAPI, settings: PortalSettings, db: Database) -> None:
    """Put settings, db, hasher and throttle on the portal state, create the schema, add the
    routers of accounts (auth, users)."""
    from uastb.portal.routers import auth, users  # routers import this module

    db.create_all()
    state = PortalState.of(app)
    state.settings = settings
    state.db = db
    state.password_hasher = settings.hasher()
    state.login_throttle = settings.throttle()
    app.include_router(auth.router)
    app.include_router(users.router)
    app.add_exception_handler(RequestValidationError, invalid_request)
    install_error_handlers(app)  # PortalError → its status and {"detail": {error, reason, …}}


def json_safe(value):
    """``value`` with every non-finite float replaced by its name ("nan", "inf", "-inf"), so it
    can be echoed as JSON (which has neither)."""
    return replace_non_finite(value, str)


async def invalid_request(_request, exc: RequestValidationError) -> JSONResponse:
    """422 with FastAPI's usual detail — also when the rejected input holds NaN or Infinity
    (FastAPI's own handler would fail to encode it and answer 500)."""
    return JSONResponse(
        status_code=422, content={"detail": json_safe(jsonable_encoder(exc.errors()))}
    )

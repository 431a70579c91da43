"""Auth resource: bearer-token and cookie login, logout, and who-am-I."""

from __future__ import annotations

import asyncio
from typing import Annotated, Literal

from argon2 import PasswordHasher
from fastapi import APIRouter, Depends, Request, Response, status
from fastapi.security import OAuth2PasswordRequestForm
from pydantic import ConfigDict, Field
from starlette.concurrency import run_in_threadpool

from uastb.portal import security
from uastb.portal.db import Database, User, find_user
from uastb.portal.deps import (
    ApiModel,
    BodyModel,
    CurrentUser,
    PortalSettings,
    check_same_origin,
    get_db,
    get_hasher,
    get_settings,
    get_throttle,
    unauthorized,
)
from uastb.portal.errors import TooManyAttempts
from uastb.portal.models import UserOut
from uastb.portal.roles import PERMISSIONS, Perm

router = APIRouter(prefix="/api/auth", tags=["auth"])


class LoginIn(BodyModel):
    """Cookie login body."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(max_length=64)
    password: str = Field(max_length=security.MAX_PASSWORD_LEN)


class TokenOut(ApiModel):
    """OAuth2 token response."""

    access_token: str
    token_type: Literal["bearer"] = "bearer"
    expires_in: int


class MeOut(UserOut):
    """The caller, with the permissions of their role and how they authenticated."""

    permissions: list[Perm]
    via: Literal["bearer", "cookie"]


Settings = Annotated[PortalSettings, Depends(get_settings)]
Db = Annotated[Database, Depends(get_db)]
Hasher = Annotated[PasswordHasher, Depends(get_hasher)]
Throttle = Annotated[security.LoginThrottle, Depends(get_throttle)]


def _check_and_issue(
    db: Database, hasher: PasswordHasher, name: str, password: str, kind: str, ttl_s: int
) -> tuple[str, UserOut] | None:
    """Verify the password (rehashing if the cost changed) and issue a token; None on failure."""
    if len(password) > security.MAX_PASSWORD_LEN:
        return None
    with db.session() as s:
        user: User | None = find_user(s, name)
        if user is None:
            security.dummy_verify(password, hasher)
            return None
        ok, new_hash = security.verify_password(user.password_hash, password, hasher)
        if not ok or user.disabled:
            return None
        if new_hash is not None:
            user.password_hash = new_hash
        raw = security.issue_token(s, user, kind, ttl_s)
        return raw, UserOut.model_validate(user)


async def _login(
    request: Request,
    name: str,
    password: str,
    kind: str,
    settings: PortalSettings,
    db: Database,
    hasher: PasswordHasher,
    throttle: security.LoginThrottle,
) -> tuple[str, UserOut]:
    ip = request.client.host if request.client else None
    decision = throttle.attempt(name, ip)
    if decision.retry_after_s is not None:
        raise TooManyAttempts(
            "too many failed logins; try again later", retry_after_s=decision.retry_after_s
        )
    if decision.delay_s > 0:
        await asyncio.sleep(decision.delay_s)
    result = await run_in_threadpool(
        _check_and_issue, db, hasher, name, password, kind, settings.token_ttl_s
    )
    if result is None:
        raise unauthorized("wrong name or password, or account disabled")
    throttle.succeeded(name, ip)
    return result


def cookie_secure(request: Request, settings: PortalSettings) -> bool:
    """Whether the session cookie is marked Secure (sent back over https only): always when
    the settings say so (``uastb serve`` with TLS), and whenever the request came over https
    (uvicorn's scheme; behind a proxy its X-Forwarded-Proto, with --forwarded-allow-ips)."""
    return settings.cookie_secure or request.url.scheme == "https"


@router.post("/token", response_model=TokenOut)
async def token(
    request: Request,
    form: Annotated[OAuth2PasswordRequestForm, Depends()],
    settings: Settings,
    db: Db,
    hasher: Hasher,
    throttle: Throttle,
) -> TokenOut:
    """OAuth2 password flow: a bearer token valid for token_ttl_s."""
    raw, _ = await _login(
        request, form.username, form.password, "bearer", settings, db, hasher, throttle
    )
    return TokenOut(access_token=raw, expires_in=settings.token_ttl_s)


@router.post("/login", response_model=UserOut)
async def login(
    request: Request,
    body: LoginIn,
    response: Response,
    settings: Settings,
    db: Db,
    hasher: Hasher,
    throttle: Throttle,
) -> UserOut:
    """Browser login: sets the signed HttpOnly SameSite=Lax session cookie (same origin only:
    a login from another site's page is refused, so nobody is logged in behind their back)."""
    check_same_origin(request)
    raw, user = await _login(
        request, body.name, body.password, "cookie", settings, db, hasher, throttle
    )
    response.set_cookie(
        settings.cookie_name,
        security.sign_cookie(settings.secret_key, raw),
        max_age=settings.token_ttl_s,
        path="/",
        secure=cookie_secure(request, settings),
        httponly=True,
        samesite="lax",
    )
    return user


@router.post("/logout", status_code=status.HTTP_204_NO_CONTENT)
def logout(request: Request, user: CurrentUser, settings: Settings, db: Db) -> Response:
    """Revoke the credential used (bearer token or cookie session) and clear the cookie."""
    with db.session() as s:
        security.revoke_token(s, user.token_id)
    response = Response(status_code=status.HTTP_204_NO_CONTENT)
    response.delete_cookie(
        settings.cookie_name,
        path="/",
        secure=cookie_secure(request, settings),
        httponly=True,
        samesite="lax",
    )
    return response


@router.get("/me", response_model=MeOut)
def me(user: CurrentUser, db: Db) -> MeOut:
    """The authenticated caller."""
    with db.session() as s:
        row = s.get(User, user.id)
        if row is None:
            raise unauthorized("account no longer exists")
        out = UserOut.model_validate(row)
    perms = sorted(PERMISSIONS[user.role])
    return MeOut(**out.model_dump(), permissions=perms, via=user.via)

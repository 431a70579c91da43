"""Users resource: list, create, update and delete portal accounts (manage_users)."""

from __future__ import annotations

import asyncio
import logging
from typing import Annotated

from argon2 import PasswordHasher
from fastapi import APIRouter, Depends, Request, Response, status
from pydantic import ConfigDict, Field, model_validator
from sqlalchemy import select
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from uastb.portal import security
from uastb.portal.db import NAME_PATTERN, Database, User, enabled_instructor_count, find_user
from uastb.portal.deps import (
    AuthUser,
    BodyModel,
    get_db,
    get_hasher,
    open_sockets,
    require,
)
from uastb.portal.errors import Exists, Forbidden, LastInstructor, NotFound
from uastb.portal.models import UserOut
from uastb.portal.roles import Perm, Role, can_take, may_manage_account
from uastb.portal.state import PortalState

log = logging.getLogger(__name__)
CHAT_RECONCILE_TIMEOUT_S = 10.0

router = APIRouter(prefix="/api/users", tags=["users"])

Password = Annotated[
    str, Field(min_length=security.MIN_PASSWORD_LEN, max_length=security.MAX_PASSWORD_LEN)
]


class UserWithPassword(UserOut):
    """A user plus the password the server generated for it, shown in this one response only."""

    generated_password: str | None = None


class UserCreate(BodyModel):
    """New account; without `password` the server generates one."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(pattern=NAME_PATTERN)
    role: Role
    password: Password | None = None


class UserPatch(BodyModel):
    """Changes to an account: role, disabled, a new password or a generated one (reset)."""

    model_config = ConfigDict(extra="forbid")
    role: Role | None = None
    disabled: bool | None = None
    password: Password | None = None
    reset_password: bool = False

    @model_validator(mode="after")
    def _one_password_source(self) -> UserPatch:
        if self.password is not None and self.reset_password:
            raise ValueError("give either password or reset_password, not both")
        return self


ManageUsers = Annotated[AuthUser, Depends(require(Perm.MANAGE_USERS))]
Db = Annotated[Database, Depends(get_db)]
Hasher = Annotated[PasswordHasher, Depends(get_hasher)]


def _get(s: Session, name: str) -> User:
    user = find_user(s, name)
    if user is None:
        raise NotFound(f"no user '{name}'")
    return user


def _guard_last_instructor(s: Session, user: User, action: str) -> None:
    if user.role is Role.INSTRUCTOR and not user.disabled and enabled_instructor_count(s) <= 1:
        raise LastInstructor(f"cannot {action} '{user.name}': it is the last enabled instructor")


def _may_manage(who: AuthUser, current: Role | None, new: Role | None, name: str) -> None:
    """403 unless ``who`` may manage that account (roles.may_manage_account)."""
    if not may_manage_account(who.role, current, new):
        raise Forbidden(
            f"only an instructor may create, promote, change or delete an "
            f"instructor account ('{name}')"
        )


@router.get("", response_model=list[UserOut])
def list_users(_: ManageUsers, db: Db) -> list[UserOut]:
    """All accounts, by name."""
    with db.session() as s:
        rows = s.scalars(select(User).order_by(User.name)).all()
        return [UserOut.model_validate(u) for u in rows]


@router.post("", response_model=UserWithPassword, status_code=status.HTTP_201_CREATED)
def create_user(body: UserCreate, who: ManageUsers, db: Db, hasher: Hasher) -> UserWithPassword:
    """Create an account; a generated password is returned once, in this response."""
    _may_manage(who, None, body.role, body.name)
    generated = None if body.password is not None else security.new_password()
    pw_hash = security.hash_password(body.password or generated or "", hasher)
    with db.session() as s:
        if find_user(s, body.name) is not None:
            raise Exists(f"user '{body.name}' exists")
        user = User(name=body.name, role=body.role, password_hash=pw_hash)
        s.add(user)
        s.flush()
        out = UserOut.model_validate(user)
    return UserWithPassword(**out.model_dump(), generated_password=generated)


@router.patch("/{name}", response_model=UserWithPassword)
async def update_user(
    name: str, body: UserPatch, request: Request, who: ManageUsers, db: Db, hasher: Hasher
) -> UserWithPassword:
    """Change role / disabled / password; a password change or disabling revokes all logins,
    and any change ends the account's open websockets (they reconnect with the new role)."""
    out = await run_in_threadpool(_update_user, name, body, db, hasher, who)
    await open_sockets(request.app).close_user(out.name, "your account was changed; sign in again")
    await _chat_accounts_follow(request.app)
    if out.disabled:
        await _unseat(request.app, out.name)
    elif body.role is not None:
        await _unseat(request.app, out.name, lambda position: can_take(out.role, position))
    return out


async def _chat_accounts_follow(app) -> None:
    """The chat server's XMPP accounts follow the change before the answer goes out: a new
    password replaces the old XMPP one, a disabled or deleted account logs in no more, and
    their XMPP sessions end (comms.chat.ChatService.reconcile_accounts)."""
    comms = PortalState.of(app).comms
    if comms is None:
        return
    try:
        await asyncio.wait_for(comms.chat.reconcile_accounts(), CHAT_RECONCILE_TIMEOUT_S)
    except Exception:  # the chat's own sync loop tries again within a second
        log.exception("users: the chat server's accounts did not follow at once")


async def _unseat(app, name: str, keep=lambda position: False) -> None:
    """The account leaves the session seats it may no longer hold (all of them when disabled
    or deleted); their UAVs go back to the GCS."""
    manager = getattr(PortalState.of(app), "sessions", None)  # none: the accounts layer alone
    if manager is None:
        return
    left = [sess for sess in list(manager.sessions.values()) if sess.seats.remove_user(name, keep)]
    await asyncio.gather(*(sess.sync_control() for sess in left), return_exceptions=True)


def _update_user(name: str, body: UserPatch, db: Database, hasher, who) -> UserWithPassword:
    generated = security.new_password() if body.reset_password else None
    new_pw = body.password or generated
    pw_hash = security.hash_password(new_pw, hasher) if new_pw else None
    with db.session() as s:
        user = _get(s, name)
        _may_manage(who, user.role, body.role, user.name)
        demoted = body.role is not None and body.role is not Role.INSTRUCTOR
        if demoted or body.disabled is True:
            _guard_last_instructor(s, user, "demote or disable")
        if body.role is not None:
            user.role = body.role
        if body.disabled is not None:
            user.disabled = body.disabled
        if pw_hash is not None:
            user.password_hash = pw_hash
        if pw_hash is not None or body.disabled is True:
            security.revoke_all(s, user.id)
        s.flush()
        out = UserOut.model_validate(user)
    return UserWithPassword(**out.model_dump(), generated_password=generated)


@router.delete("/{name}", status_code=status.HTTP_204_NO_CONTENT)
async def delete_user(name: str, request: Request, who: ManageUsers, db: Db) -> Response:
    """Delete an account, its tokens and its open websockets."""
    real = await run_in_threadpool(_delete_user, name, db, who)
    await open_sockets(request.app).close_user(real, "your account was deleted")
    await _chat_accounts_follow(request.app)
    await _unseat(request.app, real)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


def _delete_user(name: str, db: Database, who) -> str:
    with db.session() as s:
        user = _get(s, name)
        _may_manage(who, user.role, None, user.name)
        _guard_last_instructor(s, user, "delete")
        real = user.name
        s.delete(user)
    return real

"""The portal's run-time state, typed: one ``PortalState`` over ``app.state``.

Starlette's ``app.state`` is an untyped bag; ``PortalState`` names each thing the portal keeps
there (settings, database, session manager, supervisor, comms, 3D view …) with its type, and
routes get it as a dependency (``StateDep``) instead of reading ``request.app.state.X``. The
storage stays on ``app.state`` (an entry replaced there — a test changing the settings — is what
the next request sees), so ``PortalState`` costs one small object per request.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, Generic, TypeVar, overload

from fastapi import Depends, FastAPI
from starlette.datastructures import State
from starlette.requests import HTTPConnection

if TYPE_CHECKING:
    from argon2 import PasswordHasher

    from uastb.comms.supervisor import Supervisor
    from uastb.portal.comms_service import Comms, CommsSettings
    from uastb.portal.db import Database
    from uastb.portal.deps import OpenSockets, PortalSettings
    from uastb.portal.livehub import HubRegistry
    from uastb.portal.security import LoginThrottle
    from uastb.portal.sessions import SessionManager
    from uastb.viz.server import View3DServer

T = TypeVar("T")
_REQUIRED: Any = object()


class _Entry(Generic[T]):
    """One typed attribute of PortalState, kept on ``app.state`` under the same name. Without a
    default, reading it before it was set raises AttributeError (as ``app.state`` does)."""

    def __init__(self, default: Any = _REQUIRED) -> None:
        self.default = default
        self.name = ""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, obj: None, objtype: type | None = None) -> _Entry[T]: ...
    @overload
    def __get__(self, obj: PortalState, objtype: type | None = None) -> T: ...
    def __get__(self, obj, objtype=None):
        if obj is None:
            return self
        value = getattr(obj.store, self.name, self.default)
        if value is _REQUIRED:
            raise AttributeError(f"the portal state has no {self.name} (not installed)")
        return value

    def __set__(self, obj: PortalState, value: T) -> None:
        setattr(obj.store, self.name, value)


class PortalState:
    """What the portal keeps for its lifetime (set by ``create_app`` and ``deps.install``)."""

    # the accounts layer (deps.install)
    settings: _Entry[PortalSettings] = _Entry()
    db: _Entry[Database] = _Entry()
    password_hasher: _Entry[PasswordHasher] = _Entry()
    login_throttle: _Entry[LoginThrottle] = _Entry()
    open_sockets: _Entry[OpenSockets | None] = _Entry(None)  # made on the first websocket
    # training sessions (create_app)
    sessions: _Entry[SessionManager] = _Entry()
    supervisor: _Entry[Supervisor | None] = _Entry(None)
    live_hubs: _Entry[HubRegistry | None] = _Entry(None)  # made on the first live subscriber
    # operator comms (portal.comms_service): settings before start-up, the service while running
    comms_settings: _Entry[CommsSettings | None] = _Entry(None)
    comms: _Entry[Comms | None] = _Entry(None)
    # the 3D view (portal.view3d_service) and the viser client pages fetched from it
    view3d: _Entry[View3DServer | None] = _Entry(None)
    view3d_pages: _Entry[dict[tuple[int, bool], tuple[bytes, str]]] = _Entry(None)

    __slots__ = ("store",)

    def __init__(self, store: State) -> None:
        self.store = store

    @classmethod
    def of(cls, app: FastAPI) -> PortalState:
        return cls(app.state)

    def has(self, name: str) -> bool:
        """Whether ``name`` was set (a bare app with the accounts layer only has no sessions)."""
        return getattr(self.store, name, None) is not None

    def hubs(self) -> HubRegistry:
        """The live pictures' broadcast hubs (made on first use)."""
        from uastb.portal.livehub import HubRegistry

        registry = self.live_hubs
        if registry is None:
            registry = self.live_hubs = HubRegistry()
        return registry

    def sockets(self) -> OpenSockets:
        """The authenticated websockets of each account (made on first use)."""
        from uastb.portal.deps import OpenSockets

        registry = self.open_sockets
        if registry is None:
            registry = self.open_sockets = OpenSockets(getattr(self.store, "db", None))
        return registry


def portal_state(conn: HTTPConnection) -> PortalState:
    """Dependency: the app's PortalState (HTTP requests and websockets alike)."""
    return PortalState(conn.app.state)


StateDep = Annotated[PortalState, Depends(portal_state)]

"""The portal's FastAPI app factory: accounts and roles, training sessions, live picture."""

from __future__ import annotations

import contextlib
import gc
import sys
from pathlib import Path

from fastapi import FastAPI

from uastb.comms.supervisor import Supervisor
from uastb.portal import comms_service, view3d_service
from uastb.portal.bodylimit import BodyLimit
from uastb.portal.comms_service import CommsSettings
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.deps import PortalSettings, install
from uastb.portal.routers import commands as commands_router
from uastb.portal.routers import comms as comms_router
from uastb.portal.routers import meta as meta_router
from uastb.portal.routers import replay as replay_router
from uastb.portal.routers import routes as routes_router
from uastb.portal.routers import sessions as sessions_router
from uastb.portal.routers import view3d as view3d_router
from uastb.portal.sessions import SessionManager
from uastb.portal.state import PortalState
from uastb.portal.web import router as web_router
from uastb.resources import scenarios_dir as bundled_scenarios_dir


def pid_dir(data_dir: Path) -> Path:
    """Where the portal's supervisor keeps the pid files of its children."""
    return Path(data_dir) / "run" / "pids"


def sessions_scratch_dir(data_dir: Path) -> Path:
    """Where the sessions' data-link servers live while they run (stale after a crash)."""
    return Path(data_dir) / "run" / "sessions"


def tune_interpreter() -> None:
    """Settings for a long-running server whose simulation thread shares the GIL with the portal.

    - GIL switch interval 1 ms (default 5 ms): the portal's loop, woken by a socket, waits for
      the GIL at most that long while a world ticks on the simulation thread;
    - the start-up heap is frozen out of the cyclic collector and collections are rarer, so a
      full collection (tens of ms on this heap, both threads stopped) stays rare.
    Measured with benchmarks/bench_live.py (100 clients at 10 Hz)."""
    sys.setswitchinterval(0.001)
    gc.collect()
    gc.freeze()
    gc.set_threshold(10_000, 50, 100)


def create_app(
    settings: PortalSettings,
    manager: SessionManager | None = None,
    scenarios_dir: Path | None = None,
    comms: CommsSettings | None = None,
) -> FastAPI:
    """Build the portal; sessions are stopped (their worlds and data links torn down) on exit.

    One Supervisor (comms.supervisor) watches every child process the portal starts (the chat
    Prosody, the sessions' Prosody), with its pid files in ``DATA/run/pids``. The app's one
    lifespan enters, in order, the supervisor, the session manager, the comms service (chat
    and voice, ``comms`` or defaults from env; ``comms_service.install_comms`` replaces them
    before start-up) and the 3D view (viser on loopback), and leaves them in reverse order."""
    data_dir = Path(settings.data_dir)
    db = Database(data_dir / DB_FILENAME)
    supervisor = Supervisor(pid_dir(data_dir))
    if manager is None:
        from uastb.portal.records import SessionRecords

        manager = SessionManager(
            scenarios_dir or bundled_scenarios_dir(),
            SessionRecords(db),
            recordings_dir=data_dir / "recordings",
            supervisor=supervisor,
            link_dir=sessions_scratch_dir(data_dir),
        )

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        state = PortalState.of(app)
        async with contextlib.AsyncExitStack() as stack:
            stack.callback(supervisor.close)  # after every child's owner has stopped it
            stack.push_async_callback(manager.shutdown)
            await stack.enter_async_context(comms_service.running(state))
            await stack.enter_async_context(view3d_service.running(state))
            yield

    app = FastAPI(
        title="UAS Cooperative Control Test Bed",
        description="Training portal: accounts and roles, training sessions, live GCS picture.",
        lifespan=lifespan,
        docs_url=None,  # /docs and /redoc are served from vendored assets (portal.web):
        redoc_url=None,  # FastAPI's own pages load them from a CDN, blank on a closed network
    )
    install(app, settings, db)  # accounts; PortalError → its status and {"detail": {…}}
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)  # 413 over 1 MiB
    state = PortalState.of(app)
    state.supervisor = supervisor
    state.sessions = manager
    state.comms_settings = comms
    view3d_service.make_server(state)
    app.include_router(sessions_router.router)
    app.include_router(commands_router.router)
    app.include_router(routes_router.router)
    app.include_router(replay_router.router)
    # text and voice channels (chat on the test bed's Prosody)
    app.include_router(comms_router.router)
    # the 3D view and sensor camera (viser on loopback, behind the portal)
    app.include_router(view3d_router.router)
    app.include_router(meta_router.router)  # static facts for the pages (public)
    app.include_router(web_router)

    @app.get("/api/health", tags=["meta"])
    async def health() -> dict:
        return {"ok": True, "sessions": len(manager.sessions)}

    return app

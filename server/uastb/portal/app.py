"""The portal's FastAPI app factory: accounts and roles, training sessions, live picture."""

from __future__ import annotations

import contextlib
import gc
import sys
from pathlib import Path

from fastapi import FastAPI

from uastb.comms.supervisor import Supervisor
from uastb.portal.bodylimit import BodyLimit
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.deps import PortalSettings, install
from uastb.portal.errors import install_error_handlers
from uastb.portal.routers import commands as commands_router
from uastb.portal.routers import replay as replay_router
from uastb.portal.routers import routes as routes_router
from uastb.portal.routers import sessions as sessions_router
from uastb.portal.routers.comms import CommsSettings, install_comms
from uastb.portal.routers.view3d import install_view3d
from uastb.portal.sessions import SessionManager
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
    Prosody, the sessions' Prosody), with its pid files in ``DATA/run/pids``."""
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
    async def lifespan(_app: FastAPI):
        yield
        await manager.shutdown()
        supervisor.close()  # after every child's owner has stopped it

    app = FastAPI(
        title="UAS Cooperative Control Test Bed",
        description="Training portal: accounts and roles, training sessions, live GCS picture.",
        lifespan=lifespan,
        docs_url=None,  # /docs and /redoc are served from vendored assets (portal.web):
        redoc_url=None,  # FastAPI's own pages load them from a CDN, blank on a closed network
    )
    install(app, settings, db)
    install_error_handlers(app)  # PortalError → its status and {"detail": {error, reason}}
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)  # 413 over 1 MiB
    app.state.supervisor = supervisor
    app.state.sessions = manager
    app.include_router(sessions_router.router)
    app.include_router(commands_router.router)
    app.include_router(routes_router.router)
    app.include_router(replay_router.router)
    install_comms(app, comms)  # text and voice channels (chat on the test bed's Prosody)
    install_view3d(app)  # the 3D view and sensor camera (viser on loopback, behind the portal)
    app.include_router(web_router)

    @app.get("/api/health", tags=["meta"])
    async def health() -> dict:
        return {"ok": True, "sessions": len(manager.sessions)}

    return app

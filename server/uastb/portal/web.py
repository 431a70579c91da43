"""The browser HCI's pages and static assets (web/), served by the portal at / and /static/."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles

WEB_DIR = Path(__file__).resolve().parents[3] / "web"
"""The static HCI: pages (*.html), js/, css/, vendor/ (Leaflet with its licence)."""

_NO_CACHE = {"Cache-Control": "no-cache"}
_static = StaticFiles(directory=WEB_DIR, check_dir=False)

router = APIRouter(include_in_schema=False)


def _page(name: str) -> FileResponse:
    """One HTML page; pages are static and fetch everything from the JSON API."""
    return FileResponse(WEB_DIR / f"{name}.html", media_type="text/html", headers=_NO_CACHE)


@router.get("/")
async def root() -> RedirectResponse:
    return RedirectResponse("/lobby", status_code=303)


@router.get("/login")
async def login_page() -> FileResponse:
    return _page("login")


@router.get("/lobby")
async def lobby_page() -> FileResponse:
    return _page("lobby")


@router.get("/hci/{session_id}")
async def hci_page(session_id: int) -> FileResponse:
    return _page("hci")


@router.get("/replay/{session_id}")
async def replay_page(session_id: int) -> FileResponse:
    """The replay of a session's recording (finished, stopped or still running)."""
    return _page("replay")


@router.get("/instructor")
async def instructor_page() -> FileResponse:
    return _page("instructor")


@router.get("/favicon.ico")
async def favicon() -> Response:
    return FileResponse(WEB_DIR / "img" / "favicon.svg", media_type="image/svg+xml")


@router.get("/static/{path:path}")
async def static(path: str, request: Request) -> Response:
    """Files under web/ (path traversal and conditional requests handled by StaticFiles)."""
    response = await _static.get_response(path, request.scope)
    response.headers.setdefault("Cache-Control", "no-cache")
    return response

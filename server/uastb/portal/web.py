"""The browser HCI's pages and static assets (web/), served by the portal at / and /static/."""

from __future__ import annotations

from urllib.parse import quote

from fastapi import APIRouter, HTTPException, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import FileResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.concurrency import run_in_threadpool

from uastb.portal.deps import authenticate, get_db, get_settings
from uastb.resources import web_dir

WEB_DIR = web_dir()
"""The static HCI: pages (*.html), js/, css/, vendor/ (Leaflet with its licence)."""

_NO_CACHE = {"Cache-Control": "no-cache"}
_static = StaticFiles(directory=WEB_DIR, check_dir=False)

router = APIRouter(include_in_schema=False)


def _page(name: str) -> FileResponse:
    """One HTML page; pages are static and fetch everything from the JSON API."""
    return FileResponse(WEB_DIR / f"{name}.html", media_type="text/html", headers=_NO_CACHE)


async def _signed_in_page(request: Request, name: str) -> Response:
    """A page for signed-in users; without a valid session a redirect to the login page that
    comes back here (the page would only fetch /api/auth/me, get 401 and go there itself)."""
    try:
        await run_in_threadpool(authenticate, request, get_settings(request), get_db(request))
    except HTTPException:
        target = request.url.path + (f"?{request.url.query}" if request.url.query else "")
        return RedirectResponse(f"/login?next={quote(target, safe='')}", status_code=303)
    return _page(name)


@router.get("/")
async def root() -> RedirectResponse:
    return RedirectResponse("/lobby", status_code=303)


@router.get("/login")
async def login_page() -> FileResponse:
    return _page("login")


@router.get("/lobby")
async def lobby_page(request: Request) -> Response:
    return await _signed_in_page(request, "lobby")


@router.get("/hci/{session_id}")
async def hci_page(session_id: int, request: Request) -> Response:
    return await _signed_in_page(request, "hci")


@router.get("/replay/{session_id}")
async def replay_page(session_id: int, request: Request) -> Response:
    """The replay of a session's recording (finished, stopped or still running)."""
    return await _signed_in_page(request, "replay")


@router.get("/instructor")
async def instructor_page(request: Request) -> Response:
    return await _signed_in_page(request, "instructor")


@router.get("/docs")
async def api_docs(request: Request) -> Response:
    """The API's Swagger UI, from the vendored copy (works with no internet: no CDN)."""
    return get_swagger_ui_html(
        openapi_url=request.app.openapi_url,
        title=f"{request.app.title} — API",
        swagger_js_url="/static/vendor/swagger-ui/swagger-ui-bundle.js",
        swagger_css_url="/static/vendor/swagger-ui/swagger-ui.css",
        swagger_favicon_url="/static/vendor/swagger-ui/favicon-32x32.png",
    )


@router.get("/redoc")
async def api_redoc(request: Request) -> Response:
    """The API's reference (ReDoc), from the vendored copy, without Google fonts."""
    return get_redoc_html(
        openapi_url=request.app.openapi_url,
        title=f"{request.app.title} — API reference",
        redoc_js_url="/static/vendor/redoc/redoc.standalone.js",
        redoc_favicon_url="/favicon.ico",
        with_google_fonts=False,
    )


@router.get("/favicon.ico")
async def favicon() -> Response:
    return FileResponse(WEB_DIR / "img" / "favicon.svg", media_type="image/svg+xml")


@router.get("/static/{path:path}")
async def static(path: str, request: Request) -> Response:
    """Files under web/ (path traversal and conditional requests handled by StaticFiles)."""
    response = await _static.get_response(path, request.scope)
    response.headers.setdefault("Cache-Control", "no-cache")
    return response

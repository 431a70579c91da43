"""The portal's refusals: one error type, raised by routes and by the session logic alike, and
turned into HTTP answers in one place (``install_error_handlers``).

Every refusal answers ``{"detail": {"error": <kind>, "reason": <what to do>, …extra}}`` with the
status of its kind — the shape the HCI and the API's users already read. A kind whose status
depends on the case (an invalid route: 400, 413 or 422) takes ``status=`` when raised.

The 401 of a missing or bad credential stays a FastAPI ``HTTPException`` (deps.unauthorized, with
``WWW-Authenticate: Bearer``): portal.web catches it to redirect a browser to the login page.
"""

from __future__ import annotations

from typing import Any, ClassVar

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse


class PortalError(Exception):
    """A request the portal refuses: ``status`` and ``error`` come from the subclass, ``reason``
    says why in words a user can act on, ``extra`` adds fields (e.g. ``required``)."""

    status: int = 400
    error: ClassVar[str] = "invalid"

    def __init__(self, reason: str, *, status: int | None = None, **extra: Any) -> None:
        super().__init__(reason)
        self.reason = reason
        self.extra = extra
        if status is not None:
            self.status = status

    def headers(self) -> dict[str, str] | None:
        """Response headers of the answer (none by default)."""
        return None

    def detail(self) -> dict[str, Any]:
        return {"error": self.error, "reason": self.reason, **self.extra}


class Invalid(PortalError):
    """The request cannot be carried out as asked (422)."""

    status = 422
    error = "invalid"


class Forbidden(PortalError):
    """The caller's role or seat does not permit this (403)."""

    status = 403
    error = "forbidden"


class NotFound(PortalError):
    """No such session, route, user … (404)."""

    status = 404
    error = "not_found"


class Conflict(PortalError):
    """The resource's state forbids it now (409): e.g. a seat taken, a session not running."""

    status = 409
    error = "conflict"


class Refused(Conflict):
    """The session (or the rules of what is asked) refuses it now (409; 422 for parameters a
    new session cannot have)."""

    error = "refused"


class Exists(Conflict):
    """The name is taken (409)."""

    error = "exists"


class LastInstructor(Conflict):
    """The change would leave no enabled instructor (409)."""

    error = "last_instructor"


class TooManyAttempts(PortalError):
    """Login throttled (429, with ``Retry-After``); ``retry_after_s`` in the body too."""

    status = 429
    error = "too_many_attempts"

    def headers(self) -> dict[str, str] | None:
        return {"Retry-After": str(self.extra["retry_after_s"])}


class InvalidRoute(PortalError):
    """A route XML refused (status by kind: 413 size, 400 syntax or DOCTYPE, 422 schema or
    semantics); ``kind``, ``line``, ``column`` (and ``problems``) in the body."""

    status = 422
    error = "invalid_route"


class OverLimit(PortalError):
    """Over an upload cap (429 a count, 413 bytes); ``limit`` and ``max`` in the body."""

    status = 429
    error = "limit"


class UnsupportedMedia(PortalError):
    """The body's content type is not one the route reads (415)."""

    status = 415
    error = "unsupported_media_type"


class ScenarioBroken(PortalError):
    """A bundled scenario the request needs does not load (500)."""

    status = 500
    error = "scenario"


class Unavailable(PortalError):
    """A part the request needs is not running (503)."""

    status = 503
    error = "unavailable"


async def _answer(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, PortalError)
    return JSONResponse({"detail": exc.detail()}, status_code=exc.status, headers=exc.headers())


def install_error_handlers(app: FastAPI) -> None:
    """Answer every PortalError raised in a route or a dependency with its status and detail."""
    app.add_exception_handler(PortalError, _answer)

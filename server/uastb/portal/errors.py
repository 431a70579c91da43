"""The portal's refusals: one error type, raised by routes and by the session logic alike, and
turned into HTTP answers in one place (``install_error_handlers``).

Every refusal answers ``{"detail": {"error": <kind>, "reason": <what to do>, …extra}}`` with the
status of its kind — the shape the HCI and the API's users already read.
"""

from __future__ import annotations

from typing import Any, ClassVar

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse


class PortalError(Exception):
    """A request the portal refuses: ``status`` and ``error`` come from the subclass, ``reason``
    says why in words a user can act on, ``extra`` adds fields (e.g. ``required``)."""

    status: ClassVar[int] = 400
    error: ClassVar[str] = "invalid"

    def __init__(self, reason: str, **extra: Any) -> None:
        super().__init__(reason)
        self.reason = reason
        self.extra = extra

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


class Unavailable(PortalError):
    """A part the request needs is not running (503)."""

    status = 503
    error = "unavailable"


async def _answer(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, PortalError)
    return JSONResponse({"detail": exc.detail()}, status_code=exc.status)


def install_error_handlers(app: FastAPI) -> None:
    """Answer every PortalError raised in a route or a dependency with its status and detail."""
    app.add_exception_handler(PortalError, _answer)

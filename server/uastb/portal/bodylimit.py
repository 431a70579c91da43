"""A request-body limit for every HTTP route: a body over the limit is refused with 413 before any
route reads it (a 20 MB steer body was accepted and parsed before this)."""

from __future__ import annotations

import json
from collections import deque

MAX_BODY_BYTES = 1 << 20
"""[PROP] 1 MiB: the largest legitimate body (a drawn route, a scenario's formation) is far
smaller; XML route uploads have their own, lower limit."""


class BodyLimit:
    """ASGI middleware: HTTP request bodies larger than ``max_bytes`` get 413 (JSON detail naming
    the limit). A declared Content-Length is checked at once; a chunked body is read up to the
    limit and then handed to the route unchanged. WebSockets pass through."""

    def __init__(self, app, max_bytes: int = MAX_BODY_BYTES) -> None:
        self.app = app
        self.max_bytes = int(max_bytes)

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers") or ()).get(b"content-length")
        if declared is not None:
            if not declared.isdigit() or int(declared) > self.max_bytes:
                await self._refuse(send)
                return
        buffered: deque = deque()
        total, more = 0, True
        while more:
            message = await receive()
            buffered.append(message)
            if message["type"] != "http.request":
                break  # (a disconnect: the route sees it)
            total += len(message.get("body", b""))
            if total > self.max_bytes:
                await self._refuse(send)
                return
            more = message.get("more_body", False)

        async def replay():
            return buffered.popleft() if buffered else await receive()

        await self.app(scope, replay, send)

    async def _refuse(self, send) -> None:
        body = json.dumps(
            {
                "detail": {
                    "error": "too_large",
                    "limit": "max_body_bytes",
                    "max": self.max_bytes,
                    "reason": f"request bodies are limited to {self.max_bytes} bytes",
                }
            }
        ).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})

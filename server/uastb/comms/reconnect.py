"""The one reconnect policy of every XMPP client of the test bed: one loop, bounded back-off.

slixmpp has reconnect logic of its own in three places — ``connect()`` reschedules a failed
attempt with a back-off that grows to 300 s, the keepalive plugin (XEP-0199) and stream errors
call ``reconnect()``. Two policies on one client fight (the chat bridge once spun its loop
starting a reconnect per "disconnected" event). Here ``KeptConnection`` owns the client's
connection: it calls ``connect()`` once per attempt, cancels slixmpp's own rescheduling, and
``PolicyClient.reconnect`` turns slixmpp's internal calls into "connection lost" so that this
loop alone decides when to try again: after ``Backoff`` delays (first 0.1 s, doubling, at most
1 s), so a client is back within about a second of its server's return.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from slixmpp import ClientXMPP

log = logging.getLogger(__name__)

NEGOTIATION_TIMEOUT_S = 5.0
"""TCP up but no session after this long (a hung server, a refused login): abort, try again."""


@dataclass
class Backoff:
    """Delays between attempts: ``first_s``, then × ``factor`` each time, never over ``max_s``."""

    first_s: float = 0.1
    factor: float = 2.0
    max_s: float = 1.0
    _next_s: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not 0 < self.first_s <= self.max_s or self.factor < 1.0:
            raise ValueError("back-off needs 0 < first_s <= max_s and factor >= 1")
        self._next_s = self.first_s

    def next_delay_s(self) -> float:
        delay = self._next_s
        self._next_s = min(self.max_s, delay * self.factor)
        return delay

    def reset(self) -> None:
        self._next_s = self.first_s


class PolicyClient(ClientXMPP):
    """A ClientXMPP whose internal reconnects (keepalive timeout, stream errors) only drop the
    connection: KeptConnection's loop is the one that connects again."""

    def reconnect(self, wait: float = 2.0, reason: str = "Reconnecting") -> None:
        log.debug("%s: %s; dropping the connection", self.boundjid, reason)
        self.abort()


async def finish_filter_task(client: ClientXMPP, timeout_s: float = 1.0) -> None:
    """Cancel slixmpp's outgoing-filter task, which outlives abort(), and let it finish
    cancelling (≤ ``timeout_s``) — left pending it is "destroyed but pending" when its loop
    ends."""
    task = getattr(client, "_run_out_filters", None)
    if task is not None and not task.done():
        task.cancel()
        with contextlib.suppress(Exception):
            await asyncio.wait({task}, timeout=timeout_s)


class KeptConnection:
    """Keeps one slixmpp client connected to (host, port) until ``stop()``.

    ``start(timeout_s)`` returns once the first session is up (ConnectionError if it is not
    within ``timeout_s``; the loop is then stopped). ``on_up``/``on_down`` are called on the
    client's loop when a session starts and when it is lost. Each outage is logged once, as is
    the return.
    """

    def __init__(
        self,
        client: ClientXMPP,
        host: str,
        port: int,
        *,
        backoff: Backoff | None = None,
        negotiation_timeout_s: float = NEGOTIATION_TIMEOUT_S,
        on_up: Callable[[], None] | None = None,
        on_down: Callable[[], None] | None = None,
    ) -> None:
        self.client = client
        self.host, self.port = host, int(port)
        self.backoff = backoff or Backoff()
        self.negotiation_timeout_s = negotiation_timeout_s
        self.on_up, self.on_down = on_up, on_down
        self.online = False
        self.connects = 0  # connect() calls made, the first one included
        self.sessions = 0  # sessions started (the first one included)
        self.session_started_at: float | None = None  # time.monotonic()
        self.down_since: float | None = None  # time.monotonic() of the last loss, while down
        self.last_error = ""
        self._session = asyncio.Event()
        self._lost = asyncio.Event()
        self._up = asyncio.Event()  # set while a session is up (for wait_online)
        self._first: asyncio.Future | None = None
        self._task: asyncio.Task | None = None
        self._stopping = False
        client.add_event_handler("session_start", self._on_session)
        client.add_event_handler("disconnected", self._on_lost)
        client.add_event_handler("connection_failed", self._on_failed)
        client.add_event_handler("failed_auth", self._on_failed_auth)

    @property
    def attempts(self) -> int:
        """connect() calls made after the first (by the policy)."""
        return max(0, self.connects - 1)

    @property
    def reconnects(self) -> int:
        """Sessions re-established after a loss."""
        return max(0, self.sessions - 1)

    async def start(self, timeout_s: float) -> None:
        if self._task is not None:
            raise RuntimeError(f"{self.client.boundjid} is already kept connected")
        self._stopping = False
        self._first = asyncio.get_running_loop().create_future()
        self._task = asyncio.create_task(self._run(), name=f"xmpp-{self.client.boundjid}")
        try:
            await asyncio.wait_for(asyncio.shield(self._first), timeout_s)
        except TimeoutError:
            why = f": {self.last_error}" if self.last_error else ""
            await self.stop()
            raise ConnectionError(
                f"no XMPP session for {self.client.boundjid} within {timeout_s} s{why}"
            ) from None
        except BaseException:  # cancelled while waiting: no loop may outlive its caller
            await asyncio.shield(self.stop())
            raise

    async def wait_online(self, timeout_s: float) -> None:
        """Return once a session is up (at once if it is); TimeoutError after ``timeout_s``."""
        if self.online:
            return
        if self._task is None:
            raise ConnectionError(f"{self.client.boundjid} is not kept connected")
        await asyncio.wait_for(self._up.wait(), timeout_s)

    async def stop(self) -> None:
        """Stop the loop, close the stream, end the client's tasks. Idempotent."""
        self._stopping = True
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        client = self.client
        client.cancel_connection_attempt()
        if client.is_connected():
            with contextlib.suppress(Exception):
                await asyncio.wait_for(client.disconnect(wait=1.0), 2.0)
        client.abort()
        await finish_filter_task(client)
        self.online = False
        self._up.clear()

    # -- slixmpp events ------------------------------------------------------------------------
    def _on_session(self, _event: object) -> None:
        self._session.set()

    def _on_lost(self, event: object) -> None:
        if event:
            self.last_error = str(event)
        self._lost.set()

    def _on_failed(self, event: object) -> None:
        self.last_error = str(event or "connection failed")
        self._lost.set()

    def _on_failed_auth(self, _event: object) -> None:
        self.last_error = "authentication failed (account registered? password right?)"
        self._lost.set()

    # -- the loop --------------------------------------------------------------------------------
    async def _run(self) -> None:
        client = self.client
        while not self._stopping:
            self._session.clear()
            self._lost.clear()
            self.connects += 1
            client.connect(self.host, self.port)
            if await self._session_started():
                await self._serve_session()
            # a failed attempt or a lost session: no retry of slixmpp's own, then back off
            client.cancel_connection_attempt()
            client.abort()
            if self._stopping:
                return
            await asyncio.sleep(self.backoff.next_delay_s())

    async def _session_started(self) -> bool:
        session = asyncio.ensure_future(self._session.wait())
        lost = asyncio.ensure_future(self._lost.wait())
        try:
            await asyncio.wait(
                {session, lost},
                timeout=self.negotiation_timeout_s,
                return_when=asyncio.FIRST_COMPLETED,
            )
        finally:
            session.cancel()
            lost.cancel()
        if self._session.is_set() and not self._lost.is_set():
            return True
        if not self._session.is_set() and not self._lost.is_set():
            self.last_error = f"connected but no session within {self.negotiation_timeout_s} s"
        return False

    async def _serve_session(self) -> None:
        self.online = True
        self._up.set()
        self.sessions += 1
        self.session_started_at = time.monotonic()
        self.backoff.reset()
        if self.down_since is not None:
            log.info(
                "%s: back on %s:%s after %.1f s",
                self.client.boundjid,
                self.host,
                self.port,
                self.session_started_at - self.down_since,
            )
        self.down_since = None
        if self._first is not None and not self._first.done():
            self._first.set_result(True)
        self._call(self.on_up)
        await self._lost.wait()
        self.online = False
        self._up.clear()
        self.down_since = time.monotonic()
        if not self._stopping:
            log.warning(
                "%s: connection to %s:%s lost (%s); reconnecting",
                self.client.boundjid,
                self.host,
                self.port,
                self.last_error or "closed",
            )
            self._call(self.on_down)

    def _call(self, fn: Callable[[], None] | None) -> None:
        if fn is None:
            return
        try:
            fn()
        except Exception:
            log.exception("%s: connection callback failed", self.client.boundjid)

"""In-process bus: a Transport for tests and headless runs, delivering through the event loop."""

from __future__ import annotations

import asyncio
import logging
from collections import deque

from uastb.comms.transport import Receiver, TransportStats, check_datagram, ignore

log = logging.getLogger(__name__)


class InProcessBus:
    """Routes datagrams between named endpoints in one event loop.

    Delivery is always asynchronous (``loop.call_soon``, or ``call_later`` with ``latency_s``)
    and first-in first-out for every (source, destination) pair. A datagram whose destination
    is unknown or not started is counted in the sender's ``stats.undeliverable``.
    """

    def __init__(self, latency_s: float = 0.0) -> None:
        if latency_s < 0:
            raise ValueError("latency_s must be >= 0")
        self.latency_s = float(latency_s)
        self._endpoints: dict[str, InProcessEndpoint] = {}

    def endpoint(self, name: str) -> InProcessEndpoint:
        """Create the endpoint for entity ``name`` (names are unique on a bus)."""
        if name in self._endpoints:
            raise ValueError(f"endpoint {name!r} already exists on this bus")
        ep = InProcessEndpoint(self, name)
        self._endpoints[name] = ep
        return ep

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._endpoints)

    def _online(self, name: str) -> InProcessEndpoint | None:
        ep = self._endpoints.get(name)
        return ep if ep is not None and ep.online else None


class InProcessEndpoint:
    """One entity's Transport on an :class:`InProcessBus`."""

    def __init__(self, bus: InProcessBus, name: str) -> None:
        self.name = name
        self.stats = TransportStats()
        self._bus = bus
        self._receiver: Receiver = ignore
        self._loop: asyncio.AbstractEventLoop | None = None
        self._queues: dict[str, deque[bytes]] = {}
        self.online = False

    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self.online = True

    async def stop(self) -> None:
        self.online = False

    def set_receiver(self, receiver: Receiver) -> None:
        self._receiver = receiver

    def send(self, dest: str, datagram: bytes) -> None:
        data = check_datagram(datagram)
        if not self.online or self._loop is None:
            self.stats.lost += 1
            return
        self.stats.sent += 1
        if self._bus._online(dest) is None:
            self.stats.undeliverable += 1
            return
        self._queues.setdefault(dest, deque()).append(data)
        if self._bus.latency_s > 0:
            self._loop.call_later(self._bus.latency_s, self._deliver_head, dest)
        else:
            self._loop.call_soon(self._deliver_head, dest)

    def _deliver_head(self, dest: str) -> None:
        # Every scheduled call pops the head of the pair's queue, so order is FIFO per pair
        # whatever order equal-time callbacks run in.
        data = self._queues[dest].popleft()
        target = self._bus._online(dest)
        if target is None:
            self.stats.undeliverable += 1
            return
        target._receive(self.name, data)

    def _receive(self, source: str, data: bytes) -> None:
        self.stats.received += 1
        try:
            self._receiver(source, data)
        except Exception:
            log.exception("receiver of %s raised on a datagram from %s", self.name, source)

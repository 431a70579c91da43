"""The link model carried over a real data link: admitted messages travel as STANAG datagrams.

``WireLinks`` makes exactly the link model's decisions (S(t), range, loss, cut links) and then,
instead of queueing the domain message, encodes it (uastb.stanag.adapters), sends the datagram
from the sender's transport to the addressee's, and queues what the addressee's transport
actually received and decoded. The engine runs in lockstep with the wire: after each phase of a
tick it awaits ``flush()``, which waits until every datagram sent has arrived (or counts the
missing ones as lost after a timeout). Garbage on the wire is dropped, counted and logged once per
sender. An optional pcap capture records every datagram that crossed the link.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable

import numpy as np

from uastb.comms.transport import Transport
from uastb.sim.links import LinkModel, SensingLookup
from uastb.sim.messages import ENV_ID, GCS_ID, STATION_BASE, Message
from uastb.stanag.adapters import WireAdapter, stanag_id
from uastb.stanag.codec import StanagError
from uastb.stanag.pcap import PcapWriter

log = logging.getLogger(__name__)


def entity_name(entity: int) -> str:
    """Transport (XMPP account) name of a domain entity: uav1…, gcs, env."""
    if entity == GCS_ID:
        return "gcs"
    if entity == ENV_ID:
        return "env"
    if entity > STATION_BASE:
        return f"cucs{entity - STATION_BASE}"
    return f"uav{entity}"


class WireLinks(LinkModel):
    """LinkModel whose admitted messages cross real transports as STANAG 4586 datagrams."""

    def __init__(
        self,
        uav_ids: tuple[int, ...],
        sensing: SensingLookup | None,
        rng: np.random.Generator,
        *,
        adapter: WireAdapter,
        transports: dict[int, Transport],
        capture: PcapWriter | None = None,
        flush_timeout_s: float = 2.0,
        **kw,
    ) -> None:
        super().__init__(uav_ids, sensing, rng, **kw)
        self.adapter = adapter
        self.transports = transports
        self.capture = capture
        self.flush_timeout_s = flush_timeout_s
        self.now_s = 0.0
        self.in_flight = 0
        self.sent_datagrams = 0
        self.lost = 0
        self.malformed = 0
        self.late = 0
        self._names = {entity: entity_name(entity) for entity in transports}
        self._by_name = {name: entity for entity, name in self._names.items()}
        self._warned: set[str] = set()
        self._arrived: asyncio.Event | None = None
        for entity, tr in transports.items():
            tr.set_receiver(self._receiver_for(entity))

    @classmethod
    def factory(cls, **wire_kw) -> Callable[..., WireLinks]:
        """A ``link_factory`` for Simulation with the wire arguments bound."""

        def make(uav_ids, sensing, rng, **kw):
            return cls(uav_ids, sensing, rng, **wire_kw, **kw)

        return make

    # -- sending --------------------------------------------------------------------------------
    def carry(self, t_s: float, source: int, dest: int, msg: Message) -> None:
        datagram = self.adapter.encode(source, dest, msg)
        tr = self.transports[source]
        before = tr.stats.lost
        tr.send(self._names[dest], datagram)
        if tr.stats.lost != before:  # the sender's session was down: the datagram is gone
            self.lost += 1
            return
        self.in_flight += 1
        self.sent_datagrams += 1
        if self.capture is not None:
            self.capture.write(t_s, stanag_id(source), stanag_id(dest), datagram)

    # -- receiving ------------------------------------------------------------------------------
    def _receiver_for(self, entity: int):
        def receive(source_name: str, datagram: bytes) -> None:
            if self.in_flight > 0:
                self.in_flight -= 1
            else:  # arrived after its flush gave up on it: counted lost, delivered late anyway
                self.late += 1
            try:
                delivered = self.adapter.decode(datagram)
            except StanagError as exc:
                self.malformed += 1
                if source_name not in self._warned:
                    self._warned.add(source_name)
                    log.warning("dropping malformed datagram from %s: %s", source_name, exc)
                self._wake()
                return
            if delivered.destination == entity:
                self.enqueue(
                    self.now_s + self.latency_s, delivered.source, entity, delivered.message
                )
            self._wake()

        return receive

    def _wake(self) -> None:
        if self._arrived is not None and self.in_flight <= 0:
            self._arrived.set()

    async def flush(self, now_s: float) -> None:
        """Wait until every datagram sent so far has arrived (lockstep with the wire)."""
        self.now_s = now_s
        if self.in_flight <= 0:
            return
        self._arrived = asyncio.Event()
        try:
            await asyncio.wait_for(self._arrived.wait(), self.flush_timeout_s)
        except TimeoutError:
            self.lost += self.in_flight
            log.warning(
                "%d datagram(s) did not arrive within %.1f s", self.in_flight, self.flush_timeout_s
            )
            self.in_flight = 0
        finally:
            self._arrived = None

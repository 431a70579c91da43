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
from dataclasses import replace

import numpy as np

from uastb.comms.transport import Transport
from uastb.sim.links import LinkModel, SensingLookup
from uastb.sim.messages import ENV_ID, GCS_ID, STATION_BASE, AgentTick, AgentTickDone, Message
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
        remote: dict[int, object] | None = None,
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
        # UAV agents running in other processes (uastb.comms.remote): their stand-ins by id
        self.remote = dict(remote or {})
        self.relay = transports.get(ENV_ID)  # sends on behalf of remote UAVs (state reports)
        self._to_remote: dict[int, int] = {}
        self._from_remote_data = 0
        self._remote_expected = 0
        self._replies: dict[int, object] = {}
        self._tick = 0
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
        tr = self.transports.get(source) or self.relay
        before = tr.stats.lost
        tr.send(entity_name(dest), datagram)
        if tr.stats.lost != before:  # the sender's session was down: the datagram is gone
            self.lost += 1
            return
        if dest in self.remote:  # arrives in another process: its agent counts it
            self._to_remote[dest] = self._to_remote.get(dest, 0) + 1
            self.remote[dest].observe(msg)
        else:
            self.in_flight += 1
        self.sent_datagrams += 1
        if self.capture is not None:
            self.capture.write(t_s, stanag_id(source), stanag_id(dest), datagram)

    # -- receiving ------------------------------------------------------------------------------
    def _receiver_for(self, entity: int):
        def receive(source_name: str, datagram: bytes) -> None:
            try:
                delivered = self.adapter.decode(datagram)
            except StanagError as exc:
                self._count_arrival()
                self.malformed += 1
                if source_name not in self._warned:
                    self._warned.add(source_name)
                    log.warning("dropping malformed datagram from %s: %s", source_name, exc)
                self._wake()
                return
            if delivered.source in self.remote and source_name == entity_name(delivered.source):
                if isinstance(delivered.message, AgentTickDone):  # sent by an agent process
                    if delivered.message.tick == self._tick:
                        self._replies[delivered.source] = delivered.message
                        self._remote_expected += delivered.message.sent
                    self._wake()
                    return
                self._from_remote_data += 1
            else:
                self._count_arrival()
            if delivered.destination == entity:
                self.enqueue(
                    self.now_s + (0.0 if delivered.source == ENV_ID else self.latency_s),
                    delivered.source,
                    entity,
                    delivered.message,
                )
            self._wake()

        return receive

    def _count_arrival(self) -> None:
        if self.in_flight > 0:
            self.in_flight -= 1
        else:  # arrived after its flush gave up on it: counted lost, delivered late anyway
            self.late += 1

    def _wake(self) -> None:
        if self._arrived is not None:
            self._arrived.set()

    async def flush(self, now_s: float) -> None:
        """Wait until every datagram sent so far has arrived (lockstep with the wire)."""
        self.now_s = now_s
        if not await self._until(lambda: self.in_flight <= 0, self.flush_timeout_s):
            self.lost += self.in_flight
            log.warning(
                "%d datagram(s) did not arrive within %.1f s", self.in_flight, self.flush_timeout_s
            )
            self.in_flight = 0

    async def _until(self, done, timeout_s: float) -> bool:
        """Wait until ``done()`` holds (re-checked on every arrival); False on timeout."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not done():
            left = deadline - loop.time()
            if left <= 0:
                return False
            self._arrived = asyncio.Event()
            try:
                await asyncio.wait_for(self._arrived.wait(), left)
            except TimeoutError:
                return done()
            finally:
                self._arrived = None
        return True

    async def exchange(self, sim, first_timeout_s: float = 60.0) -> None:
        """Lockstep with the agent processes: send each its AgentTick, await its AgentTickDone.

        The first tick is re-sent every second (with nothing expected) until the agent processes
        are up, for at most ``first_timeout_s``.
        """
        if not self.remote:
            return
        self.now_s = sim.t_s
        self._tick += 1
        self._replies.clear()
        u = sim.world.uav
        ticks = {}
        for k, uid in enumerate(sim.uav_ids):
            if uid in self.remote:
                ticks[uid] = AgentTick(
                    sim.t_s,
                    self._tick,
                    float(u.x_m[k]),
                    float(u.y_m[k]),
                    float(u.theta_rad[k]),
                    float(u.speed_mps[k]),
                    float(u.turn_rate_rps[k]),
                    self._to_remote.pop(uid, 0),
                )
        first = self._tick == 1
        limit = first_timeout_s if first else self.flush_timeout_s
        step = 1.0 if first else limit
        waited = 0.0
        pending = set(ticks)
        while pending and waited < limit:
            for uid in pending:
                self.relay.send(entity_name(uid), self.adapter.encode(ENV_ID, uid, ticks[uid]))
                if first:  # a repeat must not make the agent wait for the datagrams twice
                    ticks[uid] = replace(ticks[uid], expected=0)
            await self._until(lambda p=pending: p <= set(self._replies), step)
            waited += step
            pending -= set(self._replies)
        if pending:
            raise RuntimeError(
                f"agent process(es) {sorted(pending)} did not answer tick {self._tick} "
                f"within {limit:.0f} s"
            )
        expected = self._remote_expected
        if not await self._until(lambda: self._from_remote_data >= expected, self.flush_timeout_s):
            log.warning("datagrams from agent processes missing at tick %d", self._tick)
        for uid, done in self._replies.items():
            self.remote[uid].apply(done)

    def stop_remote(self) -> None:
        """Tell every agent process the run is over (AgentTick 0)."""
        for uid in self.remote:
            stop = AgentTick(self.now_s, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0)
            self.relay.send(entity_name(uid), self.adapter.encode(ENV_ID, uid, stop))

    # -- checkpoints (uastb.sim.checkpoint): the link model without its I/O parts ---------------
    # Pickling keeps the link model's decisions and counters (queue, cut links, rng …) and leaves
    # out what belongs to one run's wire: the adapter, the transports (and the relay), the capture
    # and the wake-up event. ``rebind`` attaches a restored model to the transports of a new run.
    _IO_PARTS = ("adapter", "capture", "relay", "_arrived")

    def __getstate__(self) -> dict:
        """Datagrams still in flight (a command sent between ticks) belong to the old wire: a
        resumed run has lost them, as after a crash. After a flush there are none."""
        state = self.__dict__.copy()
        state.update(dict.fromkeys(self._IO_PARTS), transports={}, in_flight=0)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)

    def rebind(
        self,
        *,
        adapter: WireAdapter,
        transports: dict[int, Transport],
        capture: PcapWriter | None = None,
    ) -> None:
        """Carry a restored link model's messages over ``transports`` (a checkpoint's resume)."""
        self.adapter, self.transports, self.capture = adapter, transports, capture
        self.relay = transports.get(ENV_ID)
        self._arrived = None
        self._names = {entity: entity_name(entity) for entity in transports}
        self._by_name = {name: entity for entity, name in self._names.items()}
        for entity, tr in transports.items():
            tr.set_receiver(self._receiver_for(entity))

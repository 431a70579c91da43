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
from collections.abc import Callable, Container

import numpy as np

from uastb.comms.transport import Transport
from uastb.domain.messages import (
    ENV_ID,
    GCS_ID,
    STATION_BASE,
    AgentTick,
    AgentTickDone,
    Message,
    StateReport,
)
from uastb.sim.links import LinkModel, SensingLookup
from uastb.stanag.adapters import WireAdapter, stanag_id
from uastb.stanag.codec import StanagError
from uastb.stanag.pcap import PcapWriter

log = logging.getLogger(__name__)
_RECHECK_S = 0.1

AGENT_HELLO_TICK = 0
"""AgentTickDone with this tick: an agent process asks to fly its UAV (carrying its key)."""
AGENT_STOP_TICK = 0
"""AgentTick with this tick: the run is over."""
AGENT_REFUSED_TICK = 0xFFFFFFFF
"""AgentTick with this tick: the UAV already has an agent; the one with this key must exit."""


def entity_name(entity: int) -> str:
    """Transport (XMPP account) name of a domain entity: uav1…, gcs, env."""
    if entity == GCS_ID:
        return "gcs"
    if entity == ENV_ID:
        return "env"
    if entity > STATION_BASE:
        return f"cucs{entity - STATION_BASE}"
    return f"uav{entity}"


def source_bound(account: str, source: int, msg: Message, relayed: Container[int]) -> bool:
    """Whether the account that sent a datagram may speak for the STANAG source it claims.

    Each entity's ID belongs to one account (``entity_name``: the GCS's is "gcs", UAV 3's
    "uav3", station 2's "cucs2"); the transport names the authenticated sender (XMPP: the
    localpart the server stamped on the stanza, which no client can set). The one exception is
    the simulation's relay: the environment's account ("env", the simulator itself) sends the
    vehicle state reports of the UAVs in ``relayed`` — those whose agents run in other
    processes, whose airframes the simulator flies."""
    if account == entity_name(source):
        return True
    return account == entity_name(ENV_ID) and source in relayed and isinstance(msg, StateReport)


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
        self.forged: dict[str, int] = {}  # datagrams dropped per sender: a source not its own
        self._arrived: asyncio.Event | None = None
        # UAV agents running in other processes (uastb.comms.remote): their stand-ins by id
        self.remote = dict(remote or {})
        self.relay = transports.get(ENV_ID)  # sends on behalf of remote UAVs (state reports)
        self._to_remote: dict[int, int] = {}  # datagrams sent to each since its previous tick
        self._from_remote: dict[int, int] = {}  # data datagrams from each since it was admitted
        self._remote_expected: dict[int, int] = {}  # … and how many it said it sent
        self._replies: dict[int, object] = {}
        self._agent_key: dict[int, int] = {}  # UAV → key of the agent process admitted for it
        self._hellos: dict[int, list[int]] = {}  # UAV → keys of agents that asked to fly it
        self._ever_admitted: set[int] = set()
        self._fresh: set[int] = set()  # admitted this tick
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
            if dest in self._agent_key:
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
            uid = delivered.source
            if not source_bound(source_name, uid, delivered.message, self.remote.keys()):
                self._forged(source_name, uid)
                return
            if uid in self.remote and source_name == entity_name(uid):  # an agent process's
                if isinstance(delivered.message, AgentTickDone):
                    self._on_tick_done(uid, delivered.message)
                    return
                if uid in self._agent_key:
                    self._from_remote[uid] = self._from_remote.get(uid, 0) + 1
                if self.capture is not None:  # it crossed the link: the simulator did not send it
                    self.capture.write(
                        self.now_s, stanag_id(uid), stanag_id(delivered.destination), datagram
                    )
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

    def _forged(self, account: str, claimed: int) -> None:
        """Drop a datagram whose claimed source is not the sender's: counted, logged once."""
        self.forged[account] = self.forged.get(account, 0) + 1
        if self.forged[account] == 1:
            log.warning(
                "dropping a datagram from %s claiming to be %s (further ones from it are "
                "dropped silently)",
                account,
                entity_name(claimed),
            )

    def _on_tick_done(self, uid: int, done: AgentTickDone) -> None:
        if done.tick == AGENT_HELLO_TICK:
            keys = self._hellos.setdefault(uid, [])
            if done.agent_key not in keys:
                keys.append(done.agent_key)
        elif done.tick == self._tick and done.agent_key == self._agent_key.get(uid):
            self._replies[uid] = done
            self._remote_expected[uid] = self._remote_expected.get(uid, 0) + done.sent
        self._wake()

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
        arrived = await self._until(
            lambda: self.in_flight <= 0 or bool(self.endpoints_down()), self.flush_timeout_s
        )
        if self.in_flight > 0:  # the wait timed out, or an endpoint lost its session
            self.lost += self.in_flight
            if arrived:
                log.info("%d datagram(s) lost: the data link is down", self.in_flight)
            else:
                log.warning(
                    "%d datagram(s) did not arrive within %.1f s",
                    self.in_flight,
                    self.flush_timeout_s,
                )
            self.in_flight = 0

    def endpoints_down(self) -> list[str]:
        """The endpoints whose transport has no session now (a dead or restarting server)."""
        return [
            n for e, n in self._names.items() if not getattr(self.transports[e], "online", True)
        ]

    async def _until(self, done, timeout_s: float) -> bool:
        """Wait until ``done()`` holds (re-checked on every arrival); False on timeout."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not done():
            left = deadline - loop.time()
            if left <= 0:
                return False
            self._arrived = asyncio.Event()
            try:  # re-checked at least every 0.1 s: ``done`` may watch more than arrivals
                await asyncio.wait_for(self._arrived.wait(), min(left, _RECHECK_S))
            except TimeoutError:
                if loop.time() >= deadline:
                    return done()
            finally:
                self._arrived = None
        return True

    # -- agent processes (uastb.comms.remote) ---------------------------------------------------
    async def exchange(self, sim, first_timeout_s: float = 60.0) -> None:
        """Lockstep with the agent processes: send each its AgentTick, await its AgentTickDone.

        Before the first tick every remote UAV must have an agent (one that said hello), for at
        most ``first_timeout_s``. Later, an agent that does not answer within
        ``flush_timeout_s`` is gone: its UAV's vehicle flies its failsafe (RemoteAgent.lose) and
        later ticks do not wait for it. A new agent for that UAV (its hello) is admitted at the
        next tick; a hello for a UAV that has an agent is refused.
        """
        if not self.remote:
            return
        self.now_s = sim.t_s
        if self._tick == 0:
            await self._await_agents(first_timeout_s)
        self._tick += 1
        self._replies.clear()
        self._admit(sim)
        ticks = {uid: self._agent_tick(sim, uid) for uid in self._agent_key}
        for uid, tick in ticks.items():
            self.relay.send(entity_name(uid), self.adapter.encode(ENV_ID, uid, tick))
        await self._until(lambda: set(ticks) <= set(self._replies), self.flush_timeout_s)
        for uid in sorted(set(ticks) - set(self._replies)):
            self._agent_gone(sim, uid)
        got, want = self._from_remote, self._remote_expected
        replied = list(self._replies)
        if not await self._until(
            lambda: all(got.get(u, 0) >= want.get(u, 0) for u in replied), self.flush_timeout_s
        ):
            log.warning("datagrams from agent processes missing at tick %d", self._tick)
        for uid, done in self._replies.items():
            self.remote[uid].apply(done)

    async def _await_agents(self, timeout_s: float) -> None:
        if not await self._until(lambda: set(self.remote) <= set(self._hellos), timeout_s):
            missing = sorted(set(self.remote) - set(self._hellos))
            raise RuntimeError(f"no agent process for UAV(s) {missing} within {timeout_s:.0f} s")

    def _agent_tick(self, sim, uid: int) -> AgentTick:
        u, k = sim.world.uav, sim.uav_ids.index(uid)
        expected = self._to_remote.pop(uid, 0)
        if uid in self._fresh:  # it counts what reaches it from its first tick on
            self._fresh.discard(uid)
            expected = 0
        return AgentTick(
            sim.t_s,
            self._tick,
            float(u.x_m[k]),
            float(u.y_m[k]),
            float(u.theta_rad[k]),
            float(u.speed_mps[k]),
            float(u.turn_rate_rps[k]),
            expected,
            self._agent_key[uid],
        )

    def _admit(self, sim) -> None:
        """Give each UAV without an agent the first agent that asked; refuse the others."""
        hellos, self._hellos = self._hellos, {}
        for uid, keys in hellos.items():
            for key in keys:
                held = self._agent_key.get(uid)
                if held == key:
                    continue  # a repeated hello of the admitted agent
                if held is not None:
                    self._refuse(uid, key)
                    continue
                rejoined = uid in self._ever_admitted
                self._agent_key[uid] = key
                self._ever_admitted.add(uid)
                self._fresh.add(uid)
                self._to_remote[uid] = self._from_remote[uid] = self._remote_expected[uid] = 0
                self.remote[uid].rejoin()
                if rejoined:
                    log.warning("UAV %d: a new agent process joined at t=%.1f s", uid, sim.t_s)
                    sim.events.append((sim.t_s, f"UAV {uid}: a new agent process joined"))

    def _refuse(self, uid: int, key: int) -> None:
        log.warning("UAV %d already has an agent process; refused another (key %08x)", uid, key)
        no = AgentTick(self.now_s, AGENT_REFUSED_TICK, 0.0, 0.0, 0.0, 0.0, 0.0, 0, key)
        self.relay.send(entity_name(uid), self.adapter.encode(ENV_ID, uid, no))

    def _agent_gone(self, sim, uid: int) -> None:
        """The agent did not answer: its UAV is without its mission computer from now on."""
        del self._agent_key[uid]
        for counter in (self._to_remote, self._from_remote, self._remote_expected):
            counter.pop(uid, None)
        spec = next(s for s in sim.scenario.uavs if s.id == uid)
        k = sim.uav_ids.index(uid)
        self.remote[uid].lose(
            spec.limits, sim.scenario.control.loiter_radius_m, float(sim.world.uav.turn_rate_rps[k])
        )
        log.warning(
            "UAV %d: its agent process did not answer tick %d within %.0f s; the vehicle flies "
            "its failsafe orbit (t=%.1f s)",
            uid,
            self._tick,
            self.flush_timeout_s,
            sim.t_s,
        )
        sim.events.append((sim.t_s, f"UAV {uid}: its agent process stopped answering"))

    @property
    def agents(self) -> dict[int, int]:
        """Remote UAV id → the key of the agent process flying it now (those that have one)."""
        return dict(self._agent_key)

    def stop_remote(self) -> None:
        """Tell every agent process the run is over (AgentTick 0)."""
        for uid, key in self._agent_key.items():
            stop = AgentTick(self.now_s, AGENT_STOP_TICK, 0.0, 0.0, 0.0, 0.0, 0.0, 0, key)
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

"""UAV agents in their own processes: the simulator-side stand-in and the agent-process loop.

An agent process (``uastb agent``) holds the XMPP account of its UAV and the same onboard agent
as an in-process run. Everything addressed to the UAV (obstacle tracks, neighbours' states that
S(t) lets through, GCS commands) reaches that process directly over XMPP. Lockstep across
processes: each tick the simulator sends the agent an AgentTick — its vehicle's state (#4000)
and how many datagrams it was sent since the previous tick — and the agent, once all of those
have arrived, acts and answers with an AgentTickDone (#43 speed and turn rate, #3002 mode, the
number of datagrams it sent itself). The simulator integrates that command like any other.
An AgentTick with tick 0 tells the agent the run is over.
"""

from __future__ import annotations

import asyncio
import logging
import time

from uastb.comms.transport import Transport
from uastb.comms.wire import entity_name
from uastb.scenario.schema import Scenario
from uastb.sim.formation_task import FormationTask
from uastb.sim.messages import (
    ENV_ID,
    AgentTick,
    AgentTickDone,
    FlightMode,
    FormationCommand,
    Message,
    StateReport,
)
from uastb.sim.simulation import make_agent
from uastb.stanag.adapters import WireAdapter
from uastb.stanag.codec import StanagError

log = logging.getLogger(__name__)
STOP_TICK = 0


class RemoteAgent:
    """Stands in, inside the simulator, for a UAV agent that runs in another process."""

    def __init__(self, uav_id: int, alt_m: float = 1000.0) -> None:
        self.uav_id = uav_id
        self.alt_m = alt_m
        self.mode = FlightMode.IDLE
        self.formation: FormationTask | None = None
        self.fallbacks = 0
        self.reflex_count = 0
        self.outbox: list[tuple[int, Message]] = []  # the remote agent sends its own
        self.neighbours: dict = {}
        self.command = (0.0, 0.0)

    def observe(self, msg: Message) -> None:
        """See a message the simulator sent the remote agent (for the simulator's metrics)."""
        if isinstance(msg, FormationCommand):
            self.formation = FormationTask.from_command(msg)

    def receive(self, t_s: float, msg: Message, source: int = 0) -> None:
        self.observe(msg)

    def apply(self, done: AgentTickDone) -> None:
        self.command = (done.v1_mps, done.v2_rps)
        self.mode = done.mode
        self.alt_m = done.alt_m
        self.fallbacks = done.fallbacks

    def control(self, t_s: float, x: float, y: float, theta: float) -> tuple[float, float]:
        return self.command

    def state_report(self, t_s, x, y, theta, v1, v2) -> StateReport:
        return StateReport(self.uav_id, t_s, x, y, theta, v1, v2, self.mode, alt_m=self.alt_m)


async def run_agent(
    scenario: Scenario,
    uav_id: int,
    transport: Transport,
    *,
    stations: dict[int, tuple[int, bool]] | None = None,
    idle_timeout_s: float = 120.0,
    inbox_timeout_s: float = 2.0,
) -> dict:
    """The agent-process loop; returns counters when the simulator says stop or goes silent."""
    spec = next(u for u in scenario.uavs if u.id == uav_id)
    adapter = WireAdapter(scenario.frame(), {u.id: u.alt_m for u in scenario.uavs})
    agent = make_agent(scenario, spec, {0: (5, True), **(stations or {})})
    ticks: asyncio.Queue[AgentTick] = asyncio.Queue()
    inbox: list[tuple[int, Message]] = []
    stats = {"ticks": 0, "received": 0, "malformed": 0, "sent": 0, "late_ticks": 0}
    arrived = asyncio.Event()

    def on_datagram(source_name: str, datagram: bytes) -> None:
        try:
            got = adapter.decode(datagram)
        except StanagError as exc:
            stats["malformed"] += 1
            if stats["malformed"] == 1:
                log.warning(
                    "uav%d: dropping malformed datagram from %s: %s", uav_id, source_name, exc
                )
            return
        if isinstance(got.message, AgentTick):
            ticks.put_nowait(got.message)
        else:
            inbox.append((got.source, got.message))
            stats["received"] += 1
            arrived.set()

    transport.set_receiver(on_datagram)
    await transport.start()
    expected = 0
    try:
        while True:
            try:
                tick = await asyncio.wait_for(ticks.get(), idle_timeout_s)
            except TimeoutError:
                log.warning("uav%d: simulator silent for %.0f s; stopping", uav_id, idle_timeout_s)
                break
            if tick.tick == STOP_TICK:
                break
            expected += tick.expected
            deadline = time.monotonic() + inbox_timeout_s
            while stats["received"] < expected and time.monotonic() < deadline:
                arrived.clear()
                try:
                    await asyncio.wait_for(arrived.wait(), max(deadline - time.monotonic(), 0.0))
                except TimeoutError:
                    break
            if stats["received"] < expected:
                stats["late_ticks"] += 1
                expected = stats["received"]  # what is missing is lost
            for source, msg in inbox:
                agent.receive(tick.t_s, msg, source)
            inbox.clear()
            v1, v2 = agent.control(tick.t_s, tick.x_m, tick.y_m, tick.theta_rad)
            sent = 0
            for dest, msg in agent.outbox:
                transport.send(entity_name(dest), adapter.encode(uav_id, dest, msg))
                sent += 1
            agent.outbox.clear()
            stats["sent"] += sent
            done = AgentTickDone(
                tick.t_s, tick.tick, v1, v2, agent.mode, sent, agent.fallbacks, agent.alt_m
            )
            transport.send(entity_name(ENV_ID), adapter.encode(uav_id, ENV_ID, done))
            stats["ticks"] += 1
    finally:
        await transport.stop()
    return stats

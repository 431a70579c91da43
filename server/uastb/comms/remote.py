"""UAV agents in their own processes: the simulator-side stand-in and the agent-process loop.

An agent process (``uastb agent``) holds the XMPP account of its UAV and the same onboard agent
as an in-process run. Everything addressed to the UAV (obstacle tracks, neighbours' states that
S(t) lets through, GCS commands) reaches that process directly over XMPP. Lockstep across
processes: each tick the simulator sends the agent an AgentTick — its vehicle's state (#4000)
and how many datagrams it was sent since the previous tick — and the agent, once all of those
have arrived, acts and answers with an AgentTickDone (#43 speed and turn rate, #3002 mode, the
number of datagrams it sent itself). The simulator integrates that command like any other.
An AgentTick with tick 0 tells the agent the run is over.

Agents may die. Each agent process draws a random key and logs in under a resource of its own
(``agent-<key>``), so a second process for the same UAV never kicks the first off the server.
It says hello (an AgentTickDone with tick 0 and its key) until the simulator answers: the
simulator admits the first agent of a UAV that has none — its ticks then carry that key — and
refuses any other (an AgentTick "refused" with the asker's key; the asker exits). An agent that
stops answering is gone (WireLinks.exchange): the vehicle loses its mission computer, its flight
controller flies the failsafe orbit below (``RemoteAgent.lose``), and no state reports come from
it, so the GCS marks it lost after its lost-link time. A new agent for it is admitted, starts
from the pose its first tick carries, with a fresh planner, and the GCS gives it its task again.
Everything an agent sends goes to the simulator's entities (the GCS, control stations), which is
where the capture records it.
"""

from __future__ import annotations

import asyncio
import logging
import math
import secrets
import sys
import time

from uastb.comms.transport import Transport
from uastb.comms.wire import (
    AGENT_HELLO_TICK,
    AGENT_REFUSED_TICK,
    AGENT_STOP_TICK,
    entity_name,
    source_bound,
)
from uastb.domain.defaults import DEFAULT_ALT_M
from uastb.domain.messages import (
    ENV_ID,
    AgentTick,
    AgentTickDone,
    FlightMode,
    FormationCommand,
    Message,
    StateReport,
)
from uastb.scenario.schema import Scenario, UavLimitsSpec
from uastb.sim.formation_task import FormationTask
from uastb.sim.simulation import make_agent
from uastb.stanag.adapters import WireAdapter
from uastb.stanag.codec import StanagError

log = logging.getLogger(__name__)
HELLO_PERIOD_S = 1.0
"""How often an agent says hello until the simulator admits or refuses it."""
FAILSAFE_BANK_FRACTION = 0.5
"""The failsafe orbit banks at most this fraction of the airframe's bank limit [PROP]."""


class AgentRefused(RuntimeError):
    """The simulator refused this agent process: its UAV already has one."""


def new_agent_key() -> int:
    """A random key naming one agent process (never 0, never the "refused" tick value)."""
    return 1 + secrets.randbelow(0xFFFFFFFD)


def failsafe_command(
    limits: UavLimitsSpec, radius_m: float, turn_rate_rps: float
) -> tuple[float, float]:
    """Speed (m/s) and turn rate (rad/s) of the flight controller's failsafe orbit.

    A fixed-wing airframe whose mission computer stops commanding it does what autopilots do on
    loss of offboard control: hold cruise speed and altitude and orbit where it is — ω = V/R
    (eq. 1 with constant inputs), R the mission's loiter radius, ω capped at
    ``FAILSAFE_BANK_FRACTION``·ω_max, turning the way it was turning (left when flying straight).
    An orbit stays near the point of loss, unlike the last command held for ever (a straight
    leg flies off the map) or no command at all (not a thing a flying airframe can do).
    """
    v = limits.cruise_mps
    omega = min(v / radius_m, FAILSAFE_BANK_FRACTION * limits.omega_max_rps)
    return v, math.copysign(omega, turn_rate_rps if turn_rate_rps != 0.0 else 1.0)


class RemoteAgent:
    """Stands in, inside the simulator, for a UAV agent that runs in another process."""

    def __init__(self, uav_id: int, alt_m: float = DEFAULT_ALT_M) -> None:
        self.uav_id = uav_id
        self.alt_m = alt_m
        self.mode = FlightMode.IDLE
        self.formation: FormationTask | None = None
        self.fallbacks = 0
        self.reflex_count = 0
        self.outbox: list[tuple[int, Message]] = []  # the remote agent sends its own
        self.neighbours: dict = {}
        self.command = (0.0, 0.0)
        self.agent_up = True  # False while no agent process flies it (its vehicle's failsafe)

    def lose(self, limits: UavLimitsSpec, radius_m: float, turn_rate_rps: float) -> None:
        """Its agent process is gone: the flight controller flies the failsafe orbit."""
        self.agent_up = False
        self.mode = FlightMode.LOST
        self.formation = None
        self.command = failsafe_command(limits, radius_m, turn_rate_rps)

    def rejoin(self) -> None:
        """A new agent process flies it (its first answer sets the command and mode)."""
        self.agent_up = True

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

    def state_report(self, t_s, x, y, theta, v1, v2) -> StateReport | None:
        if not self.agent_up:
            return None  # no mission computer, no telemetry
        return StateReport(self.uav_id, t_s, x, y, theta, v1, v2, self.mode, alt_m=self.alt_m)


async def run_agent(
    scenario: Scenario,
    uav_id: int,
    transport: Transport,
    *,
    key: int | None = None,
    stations: dict[int, tuple[int, bool]] | None = None,
    idle_timeout_s: float = 120.0,
    inbox_timeout_s: float = 2.0,
    rejoin_after_s: float = 5.0,
) -> dict:
    """The agent-process loop; returns counters when the simulator says stop or goes silent.

    ``key`` names this process to the simulator (random by default). Raises AgentRefused when
    the simulator says the UAV already has an agent. With no tick for ``rejoin_after_s`` it
    says hello again (a simulator that took it for dead admits it anew)."""
    key = new_agent_key() if key is None else key
    spec = next(u for u in scenario.uavs if u.id == uav_id)
    adapter = WireAdapter(scenario.frame(), {u.id: u.alt_m for u in scenario.uavs})
    agent = make_agent(scenario, spec, {0: (5, True), **(stations or {})})
    ticks: asyncio.Queue[AgentTick] = asyncio.Queue()
    inbox: list[tuple[int, Message]] = []
    stats = {"ticks": 0, "received": 0, "malformed": 0, "sent": 0, "late_ticks": 0, "joins": 0}
    stats["forged"] = 0  # datagrams whose claimed source was not their sender's (dropped)
    uav_ids = {u.id for u in scenario.uavs}  # the simulator's env relays their vehicle states
    arrived = asyncio.Event()
    admitted = False  # its ticks carry our key: what arrives from now on is for this agent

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
        if not source_bound(source_name, got.source, got.message, uav_ids):
            stats["forged"] += 1
            if stats["forged"] == 1:
                log.warning(
                    "uav%d: dropping a datagram from %s claiming to be %s",
                    uav_id,
                    source_name,
                    entity_name(got.source),
                )
            return
        if isinstance(got.message, AgentTick):
            tick = got.message
            if tick.agent_key == key or tick.tick == AGENT_STOP_TICK:
                ticks.put_nowait(tick)
        elif admitted:
            inbox.append((got.source, got.message))
            stats["received"] += 1
            arrived.set()

    def hello() -> None:
        done = AgentTickDone(0.0, AGENT_HELLO_TICK, 0.0, 0.0, agent.mode, 0, 0, agent.alt_m, key)
        transport.send(entity_name(ENV_ID), adapter.encode(uav_id, ENV_ID, done))

    transport.set_receiver(on_datagram)
    await transport.start()
    expected = 0
    rejoining = False
    silent_since = time.monotonic()
    try:
        while True:
            if not admitted or time.monotonic() - silent_since >= rejoin_after_s:
                rejoining = admitted
                hello()
            wait = HELLO_PERIOD_S if not admitted else rejoin_after_s
            try:
                tick = await asyncio.wait_for(ticks.get(), wait)
            except TimeoutError:
                if time.monotonic() - silent_since >= idle_timeout_s:
                    log.warning(
                        "uav%d: simulator silent for %.0f s; stopping", uav_id, idle_timeout_s
                    )
                    break
                continue
            silent_since = time.monotonic()
            if tick.tick == AGENT_STOP_TICK:
                break
            if tick.tick == AGENT_REFUSED_TICK:
                raise AgentRefused(f"UAV {uav_id} already has an agent; this one is not needed")
            if not admitted or (rejoining and tick.expected == 0):  # (re)admitted: it counts
                admitted, rejoining = True, False  # what reaches it from this tick on
                stats["joins"] += 1
                expected = stats["received"]
            rejoining = False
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
                tick.t_s, tick.tick, v1, v2, agent.mode, sent, agent.fallbacks, agent.alt_m, key
            )
            transport.send(entity_name(ENV_ID), adapter.encode(uav_id, ENV_ID, done))
            stats["ticks"] += 1
    finally:
        await transport.stop()
    return stats


def agent_argv(
    scenario_path: str,
    uav_id: int,
    port: int,
    *,
    host: str = "127.0.0.1",
    idle_timeout_s: float,
    accounts_file: str | None = None,
    tls_mode: str = "auto",
    ca_file: str | None = None,
) -> list[str]:
    """Command line of a ``uastb agent`` process. It holds no secret: the password comes from
    ``accounts_file`` (mode 0600, a ``uav<N> PASSWORD`` line) or env UASTB_XMPP_PASSWORD."""
    argv = [
        sys.executable,
        "-m",
        "uastb.cli",
        "agent",
        "--scenario",
        str(scenario_path),
        "--uav",
        str(uav_id),
        "--xmpp-host",
        host,
        "--xmpp-port",
        str(port),
        "--idle-timeout",
        str(idle_timeout_s),
    ]
    if accounts_file is not None:
        argv += ["--xmpp-accounts", str(accounts_file)]
    argv += ["--xmpp-tls", tls_mode]
    if ca_file is not None:
        argv += ["--xmpp-ca", str(ca_file)]
    return argv

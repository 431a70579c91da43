"""Composition root: runs a mission with its entities on a real data link (in-process or XMPP).

``run_mission`` builds the simulation, gives every entity (each UAV, the GCS, the environment)
its own transport endpoint — an in-process bus or its own XMPP account on a Prosody server that
it starts and stops itself (or an external one) — and steps the world in lockstep with the wire,
so the run is deterministic whatever the transport. Messages are STANAG 4586 datagrams.
"""

from __future__ import annotations

import asyncio
import contextlib
import secrets
import tempfile
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path

from uastb.comms.inproc import InProcessBus
from uastb.comms.prosody import ManagedProsody, prosody_available
from uastb.comms.remote import RemoteAgent
from uastb.comms.wire import WireLinks, entity_name
from uastb.comms.xmpp import XmppSettings, XmppTransport
from uastb.scenario.schema import Scenario
from uastb.sim.messages import ENV_ID, GCS_ID
from uastb.sim.simulation import RunSummary, Simulation
from uastb.stanag.adapters import WireAdapter
from uastb.stanag.pcap import PcapWriter


@dataclass(frozen=True)
class ExternalXmpp:
    """An XMPP server run by somebody else; accounts ``{entity}@{domain}`` must exist."""

    host: str
    port: int
    domain: str
    password: str


class TransportUnavailable(RuntimeError):
    """The requested transport cannot be had (e.g. no Prosody installed)."""


def entities(scenario: Scenario) -> list[int]:
    return [u.id for u in scenario.uavs] + [GCS_ID, ENV_ID]


async def run_mission(
    scenario: Scenario,
    *,
    transport: str = "inproc",
    seed: int | None = None,
    until_s: float | None = None,
    capture: Path | None = None,
    run_dir: Path | None = None,
    external: ExternalXmpp | None = None,
    progress: Callable[[float, float, Simulation], None] | None = None,
    tick_hook: Callable[[Simulation, dict], Awaitable[None]] | None = None,
    stations: dict[int, tuple[int, bool]] | None = None,
    remote_agents: set[int] | frozenset[int] = frozenset(),
) -> tuple[Simulation, RunSummary, dict]:
    """Fly ``scenario`` with STANAG datagrams over ``transport`` ("inproc" or "xmpp").

    ``tick_hook(sim, link_info)`` is awaited after every tick (tests use it to inject faults;
    ``link_info["prosody"]`` is the ManagedProsody when one was started). ``stations`` adds
    control stations (entity id → (authorised LOI, may override)), each with its own endpoint.
    ``remote_agents``: UAVs whose agents run in their own processes (``uastb agent``) on the same
    XMPP server; the simulator then holds no endpoint for them and ticks them in lockstep.
    """
    async with contextlib.AsyncExitStack() as stack:
        if remote_agents and transport != "xmpp":
            raise ValueError("agents in their own processes need --transport xmpp")
        ids = [e for e in entities(scenario) if e not in remote_agents] + sorted(stations or {})
        link_info: dict = {"transport": transport}
        if transport == "xmpp":
            settings = await _xmpp_settings(stack, ids, run_dir, external, link_info)
            transports = {e: XmppTransport(entity_name(e), settings) for e in ids}
        elif transport == "inproc":
            bus = InProcessBus()
            transports = {e: bus.endpoint(entity_name(e)) for e in ids}
        else:
            raise ValueError(f"unknown transport {transport!r}")
        await asyncio.gather(*(t.start() for t in transports.values()))
        for t in transports.values():
            stack.push_async_callback(t.stop)
        writer = None
        if capture is not None:
            fh = stack.enter_context(Path(capture).open("wb"))
            writer = PcapWriter(fh)
        alt = {u.id: u.alt_m for u in scenario.uavs}
        stand_ins = {uid: RemoteAgent(uid) for uid in remote_agents}
        factory = WireLinks.factory(
            adapter=WireAdapter(scenario.frame(), alt),
            transports=transports,
            capture=writer,
            remote=stand_ins,
        )
        sim = Simulation(
            scenario, seed=seed, link_factory=factory, stations=stations, remote_agents=stand_ins
        )
        summary = await _lockstep(sim, until_s, progress, tick_hook, link_info)
        links: WireLinks = sim.links  # type: ignore[assignment]
        summary.metrics.update(
            transport=transport,
            datagrams_sent=links.sent_datagrams,
            datagrams_lost=links.lost,
            datagrams_malformed=links.malformed,
            reconnects=sum(t.stats.reconnects for t in transports.values()),
        )
        return sim, summary, link_info


async def _lockstep(sim: Simulation, until_s, progress, tick_hook=None, info=None) -> RunSummary:
    import time

    links: WireLinks = sim.links  # type: ignore[assignment]
    limit = sim.scenario.sim.duration_s if until_s is None else until_s
    wall0 = time.perf_counter()
    await links.flush(sim.t_s)  # the initial state reports
    last = 0.0
    while sim.t_s < limit - 1e-9 and not sim.gcs.done:
        sim.sense()
        await links.flush(sim.t_s)
        sim.deliver()
        await links.exchange(sim)
        sim.act()
        await links.flush(sim.t_s)
        if tick_hook is not None:
            await tick_hook(sim, info)
        if progress is not None and sim.t_s - last >= 10.0:
            progress(sim.t_s, limit, sim)
            last = sim.t_s
    links.stop_remote()
    return sim.summary(time.perf_counter() - wall0)


async def _xmpp_settings(stack, ids, run_dir, external, info) -> XmppSettings:
    names = [entity_name(e) for e in ids]
    if external is not None:
        info.update(server=f"{external.host}:{external.port}", managed=False)
        return XmppSettings(
            host=external.host,
            port=external.port,
            domain=external.domain,
            password_for=lambda _n: external.password,
        )
    if not prosody_available():
        raise TransportUnavailable(
            "no Prosody installed (Debian package 'prosody'); use --transport inproc or point "
            "--xmpp-host/--xmpp-port at a server"
        )
    if run_dir is None:
        run_dir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="uastb-xmpp-")))
    server = ManagedProsody(Path(run_dir))
    passwords = {n: secrets.token_urlsafe(12) for n in names}
    await server.register_many(passwords)
    await stack.enter_async_context(server)
    info.update(server=f"{server.host}:{server.port}", managed=True, prosody=server)
    return XmppSettings(port=server.port, domain=server.domain, password_for=passwords)

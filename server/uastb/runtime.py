"""Composition root: runs a mission with its entities on a real data link (in-process or XMPP).

``run_mission`` builds the simulation, gives every entity (each UAV, the GCS, the environment)
its own transport endpoint — an in-process bus or its own XMPP account on a Prosody server that
it starts and stops itself (or an external one) — and steps the world in lockstep with the wire,
so the run is deterministic whatever the transport. Messages are STANAG 4586 datagrams.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import secrets
import stat
import tempfile
from collections.abc import Awaitable, Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from uastb.comms.clienttls import ClientTls
from uastb.comms.inproc import InProcessBus
from uastb.comms.prosody import ManagedProsody, prosody_available
from uastb.comms.remote import RemoteAgent
from uastb.comms.supervisor import ChildEvent, Supervisor
from uastb.comms.wire import WireLinks, entity_name
from uastb.comms.xmpp import XmppSettings, XmppTransport
from uastb.domain.defaults import DEFAULT_ALT_M
from uastb.domain.messages import ENV_ID, GCS_ID
from uastb.private import write_private
from uastb.scenario.schema import Scenario
from uastb.sim.checkpoint import Checkpoint
from uastb.sim.checkpoint import dumps as checkpoint_dumps
from uastb.sim.simulation import RunSummary, Simulation
from uastb.stanag.adapters import WireAdapter
from uastb.stanag.pcap import PcapWriter

ACCOUNTS_ENV = "UASTB_XMPP_ACCOUNTS"
"""Environment variable naming an accounts file (what ``--xmpp-accounts FILE`` gives)."""
PASSWORD_ENV = "UASTB_XMPP_PASSWORD"
"""Environment variable holding one password for every account an accounts file does not name."""


class CredentialsError(ValueError):
    """XMPP credentials cannot be had: an accounts file unsafe, unreadable or malformed, or a
    needed account without a password. The message is one line and never holds a secret."""


def read_accounts_file(path: str | os.PathLike[str]) -> dict[str, str]:
    """``{entity: password}`` from an accounts file: one ``entity password`` line each (e.g.
    ``uav1 s3cret``), blank lines and ``#`` comments skipped. Refused, like ssh refuses a key,
    when group or others may read or write it (it must be 0600 or 0400)."""
    try:
        st = os.stat(path)
        if st.st_mode & 0o077:
            raise CredentialsError(
                f"{path}: permissions {stat.S_IMODE(st.st_mode):04o} are too open; an accounts "
                f"file must be its owner's alone (chmod 600 {path})"
            )
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise CredentialsError(f"{path}: {exc.strerror or exc}") from None
    accounts: dict[str, str] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split(None, 1)
        if len(parts) != 2:  # (the line itself is not shown: it may be a password)
            raise CredentialsError(f"{path}:{number}: expected 'entity password'")
        accounts[parts[0]] = parts[1].strip()
    return accounts


def write_accounts_file(path: str | os.PathLike[str], passwords: Mapping[str, str]) -> Path:
    """Write ``passwords`` as an accounts file (mode 0600) for ``uastb agent``/``simulate``."""
    target = Path(path)
    write_private(target, "".join(f"{name} {pw}\n" for name, pw in passwords.items()))
    return target


@dataclass(frozen=True)
class ExternalXmpp:
    """An XMPP server run by somebody else; accounts ``{entity}@{domain}`` must exist.

    ``passwords`` are per entity (an accounts file); ``password``, if any, is for every account
    they do not name (env UASTB_XMPP_PASSWORD)."""

    host: str
    port: int
    domain: str
    passwords: Mapping[str, str] = field(default_factory=dict, repr=False)
    password: str | None = field(default=None, repr=False)
    tls: ClientTls = field(default_factory=ClientTls)

    @classmethod
    def from_credentials(
        cls,
        host: str,
        port: int,
        domain: str,
        accounts_file: str | os.PathLike[str] | None = None,
        environ: Mapping[str, str] = os.environ,
        *,
        tls_mode: str = "auto",
        ca_file: str | os.PathLike[str] | None = None,
    ) -> ExternalXmpp:
        """Credentials from ``accounts_file`` (else the file $UASTB_XMPP_ACCOUNTS names) and
        $UASTB_XMPP_PASSWORD; CredentialsError when the file is unsafe or malformed. TLS
        (comms.clienttls): ``auto`` is plaintext on loopback and STARTTLS required elsewhere;
        ``ca_file`` is the certificate (or CA) to trust instead of the system's CAs."""
        path = accounts_file or environ.get(ACCOUNTS_ENV) or None
        passwords = read_accounts_file(path) if path else {}
        if ca_file is not None and not Path(ca_file).is_file():
            raise CredentialsError(f"--xmpp-ca {ca_file}: no such file")
        tls = ClientTls.for_server(host, tls_mode, Path(ca_file) if ca_file else None)
        return cls(host, port, domain, passwords, environ.get(PASSWORD_ENV) or None, tls)

    def password_for(self, name: str) -> str:
        password = self.passwords.get(name, self.password)
        if password is None:
            raise CredentialsError(f"no XMPP password for {name}")
        return password

    def missing(self, names: Iterable[str]) -> list[str]:
        """The accounts among ``names`` that have no password here."""
        return [n for n in names if n not in self.passwords and self.password is None]


class TransportUnavailable(RuntimeError):
    """The requested transport cannot be had (e.g. no Prosody installed)."""


def entities(scenario: Scenario) -> list[int]:
    return [u.id for u in scenario.uavs] + [GCS_ID, ENV_ID]


class WireMission:
    """A mission whose entities talk over a real data link; set up, ticked and torn down.

    ``async with WireMission(scenario, ...) as m:`` starts the transports (and a managed
    Prosody for "xmpp" unless ``external``) and builds the simulation; ``await m.tick()``
    advances one lockstep tick; leaving the block stops everything it started.
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        transport: str = "inproc",
        seed: int | None = None,
        capture: Path | None = None,
        run_dir: Path | None = None,
        supervisor: Supervisor | None = None,
        on_server_event: Callable[[ChildEvent], None] | None = None,
        external: ExternalXmpp | None = None,
        stations: dict[int, tuple[int, bool]] | None = None,
        remote_agents: set[int] | frozenset[int] = frozenset(),
        checkpoint: Checkpoint | None = None,
    ) -> None:
        """``checkpoint`` (uastb.sim.checkpoint): start from its restored simulation instead of
        a new one — its scenario, seed and stations; transports are new, the world goes on."""
        if checkpoint is not None:
            scenario = checkpoint.sim.scenario
            stations = {k: v for k, v in checkpoint.sim.stations.items() if k != GCS_ID}
        if remote_agents and transport != "xmpp":
            raise ValueError("agents in their own processes need --transport xmpp")
        if transport not in ("inproc", "xmpp"):
            raise ValueError(f"unknown transport {transport!r}")
        self.scenario, self.transport, self.seed = scenario, transport, seed
        self.capture, self.run_dir, self.external = capture, run_dir, external
        self.supervisor, self.on_server_event = supervisor, on_server_event
        self.stations, self.remote_agents = stations, remote_agents
        self._checkpoint = checkpoint
        self.ticking = False  # inside tick(): the world is between two phases of a tick
        self.info: dict = {"transport": transport}
        self.sim: Simulation | None = None
        self.transports: dict = {}
        self._stack = contextlib.AsyncExitStack()

    async def __aenter__(self) -> WireMission:
        stack = self._stack
        await stack.__aenter__()
        try:
            await self._build(stack)
        except BaseException:
            await stack.aclose()
            raise
        return self

    async def __aexit__(self, *exc) -> None:
        if self.sim is not None:
            self.links.stop_remote()
        await self._stack.aclose()

    async def _build(self, stack: contextlib.AsyncExitStack) -> None:
        scenario, remote = self.scenario, self.remote_agents
        ids = [e for e in entities(scenario) if e not in remote] + sorted(self.stations or {})
        if self.transport == "xmpp":
            settings = await _xmpp_settings(
                stack, ids, self.run_dir, self.external, self.info, self._supervised
            )
            transports = {e: XmppTransport(entity_name(e), settings) for e in ids}
        else:
            bus = InProcessBus()
            transports = {e: bus.endpoint(entity_name(e)) for e in ids}
        await asyncio.gather(*(t.start() for t in transports.values()))
        for t in transports.values():
            stack.push_async_callback(t.stop)
        self.transports = transports
        writer = None
        if self.capture is not None:
            writer = PcapWriter(stack.enter_context(Path(self.capture).open("wb")))
        alt = {u.id: u.alt_m for u in scenario.uavs}
        if self._checkpoint is not None:
            self._restore(transports, writer, WireAdapter(scenario.frame(), alt))
            return
        stand_ins = {uid: RemoteAgent(uid, alt.get(uid, DEFAULT_ALT_M)) for uid in remote}
        factory = WireLinks.factory(
            adapter=WireAdapter(scenario.frame(), alt),
            transports=transports,
            capture=writer,
            remote=stand_ins,
        )
        self.sim = Simulation(
            scenario,
            seed=self.seed,
            link_factory=factory,
            stations=self.stations,
            remote_agents=stand_ins,
        )
        await self.links.flush(self.sim.t_s)  # the initial state reports

    def _restore(self, transports: dict, writer, adapter: WireAdapter) -> None:
        """The checkpoint's simulation, its link model rebound to this run's transports."""
        sim, self._checkpoint = self._checkpoint.sim, None
        sim.links.rebind(adapter=adapter, transports=transports, capture=writer)
        self.sim = sim

    def checkpoint(self, extra: dict | None = None, *, tracks: bool = True) -> bytes:
        """A checkpoint of the simulation between ticks (uastb.sim.checkpoint.dumps)."""
        if self.ticking:
            raise RuntimeError("a checkpoint is taken between ticks, not inside one")
        return checkpoint_dumps(self.sim, extra, tracks=tracks)

    @property
    def links(self) -> WireLinks:
        return self.sim.links  # type: ignore[return-value]

    async def tick(self) -> None:
        """One lockstep tick: sense, deliver, tick agent processes, act, deliver what was sent."""
        sim, links = self.sim, self.links
        self.ticking = True  # stays so if the tick is cancelled or fails: no checkpoint then
        sim.sense()
        await links.flush(sim.t_s)
        sim.deliver()
        await links.exchange(sim)
        sim.act()
        await links.flush(sim.t_s)
        self.ticking = False

    @property
    def _supervised(self) -> dict:
        """ManagedProsody's supervision arguments (comms.supervisor)."""
        return {"supervisor": self.supervisor, "on_event": self.on_server_event}

    def wire_metrics(self) -> dict:
        links = self.links
        return {
            "transport": self.transport,
            "datagrams_sent": links.sent_datagrams,
            "datagrams_lost": links.lost,
            "datagrams_malformed": links.malformed,
            "datagrams_forged": sum(links.forged.values()),
            "reconnects": sum(t.stats.reconnects for t in self.transports.values()),
        }


async def run_mission(
    scenario: Scenario,
    *,
    until_s: float | None = None,
    progress: Callable[[float, float, Simulation], None] | None = None,
    tick_hook: Callable[[Simulation, dict], Awaitable[None]] | None = None,
    **mission_kw,
) -> tuple[Simulation, RunSummary, dict]:
    """Fly ``scenario`` headless over a data link as fast as the wire allows (WireMission).

    ``tick_hook(sim, link_info)`` is awaited after every tick (tests use it to inject faults;
    ``link_info["prosody"]`` is the ManagedProsody when one was started). ``stations`` adds
    control stations (entity id → (authorised LOI, may override)), each with its own endpoint.
    ``remote_agents``: UAVs whose agents run in their own processes (``uastb agent``) on the same
    XMPP server; the simulator then holds no endpoint for them and ticks them in lockstep.
    """
    import time

    async with WireMission(scenario, **mission_kw) as mission:
        sim = mission.sim
        limit = sim.scenario.sim.duration_s if until_s is None else until_s
        wall0 = time.perf_counter()
        last = 0.0
        while sim.t_s < limit - 1e-9 and not sim.gcs.done:
            await mission.tick()
            if tick_hook is not None:
                await tick_hook(sim, mission.info)
            if progress is not None and sim.t_s - last >= 10.0:
                progress(sim.t_s, limit, sim)
                last = sim.t_s
        summary = sim.summary(time.perf_counter() - wall0)
        summary.metrics.update(mission.wire_metrics())
        return sim, summary, mission.info


async def _xmpp_settings(stack, ids, run_dir, external, info, supervised) -> XmppSettings:
    names = [entity_name(e) for e in ids]
    if external is not None:
        missing = external.missing(names)
        if missing:
            raise TransportUnavailable(
                f"no XMPP password for {', '.join(missing)}: name them in the accounts file "
                f"(--xmpp-accounts FILE or ${ACCOUNTS_ENV}) or set ${PASSWORD_ENV}"
            )
        info.update(server=f"{external.host}:{external.port}", managed=False)
        return XmppSettings(
            host=external.host,
            port=external.port,
            domain=external.domain,
            password_for=external.password_for,
            tls=external.tls,
        )
    if not prosody_available():
        raise TransportUnavailable(
            "no Prosody installed (Debian package 'prosody'); use --transport inproc or point "
            "--xmpp-host/--xmpp-port at a server"
        )
    if run_dir is None:
        run_dir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="uastb-xmpp-")))
    server = ManagedProsody(Path(run_dir), **supervised)  # (run dir 0700, account files 0600)
    passwords = {n: secrets.token_urlsafe(16) for n in names}  # per entity, never in an argv
    await server.register_many(passwords)
    await stack.enter_async_context(server)
    info.update(server=f"{server.host}:{server.port}", managed=True, prosody=server)
    return XmppSettings(port=server.port, domain=server.domain, password_for=passwords)

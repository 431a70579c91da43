"""ManagedProsody: generated config, fast account creation, life cycle, side-by-side instances."""

from __future__ import annotations

import asyncio
import os
import socket
import subprocess
import time
from pathlib import Path

import pytest

import uastb.comms.prosody as prosody_mod
from bounded import bounded
from uastb.comms import ManagedProsody, ProsodyNotFound, XmppSettings, XmppTransport, connect_all


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


async def _transports(server: ManagedProsody, names: list[str], pw: str) -> list[XmppTransport]:
    settings = XmppSettings(port=server.port, password_for=lambda _: pw, start_timeout_s=5.0)
    ts = [XmppTransport(n, settings) for n in names]
    await connect_all(ts, 10.0)
    return ts


def test_missing_prosody_names_the_debian_package(monkeypatch, tmp_path):
    monkeypatch.setattr(prosody_mod.shutil, "which", lambda _name: None)
    assert not prosody_mod.prosody_available()
    with pytest.raises(ProsodyNotFound, match="apt-get install prosody"):
        ManagedProsody(tmp_path)


def test_config_is_self_contained_and_passes_prosodyctl_check(needs_prosody, tmp_path):
    server = ManagedProsody(tmp_path / "run")
    assert 1024 <= server.port <= 65535
    cfg = server.config_path.read_text()
    assert server.config_path.parent == (tmp_path / "run").resolve()
    for must in (
        f"c2s_ports = {{ {server.port} }}",
        'interfaces = { "127.0.0.1" }',
        "nagle = false",
        "c2s_require_encryption = false",
        "s2s_ports = { }",
        'Component "conference.localhost" "muc"',
        str((tmp_path / "run" / "data").resolve()),
    ):
        assert must in cfg, must
    assert "/etc/prosody" not in cfg and "/var/lib/prosody" not in cfg
    assert ("run_as_root = true" in cfg) == (os.geteuid() == 0)
    check = subprocess.run(
        ["prosodyctl", "--config", str(server.config_path), "check", "config"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert check.returncode == 0, check.stdout + check.stderr
    assert ManagedProsody(tmp_path / "fixed", port=15299).port == 15299


@bounded(30)
async def test_sixty_accounts_register_and_log_in(needs_prosody, tmp_path):
    """(How fast: benchmarks/bench_xmpp.py prints the registration time of its cases.)"""
    server = ManagedProsody(tmp_path / "run")
    accounts = {f"uav{i}": f"pw{i}" for i in range(60)}
    await server.register_many(accounts)
    async with server:
        await server.register("late", "late-pw")  # while running, too
        settings = XmppSettings(port=server.port, password_for={**accounts, "late": "late-pw"})
        ts = [XmppTransport(n, settings) for n in ("uav0", "uav59", "late")]
        await connect_all(ts, 10.0)
        assert all(t.online for t in ts)
        for t in ts:
            await t.stop()


@bounded(30)
async def test_two_instances_run_side_by_side_independently(needs_prosody, tmp_path):
    s1, s2 = ManagedProsody(tmp_path / "one"), ManagedProsody(tmp_path / "two")
    assert s1.port != s2.port
    await s1.register_many({"a": "pw", "b": "pw"})
    await s2.register_many({"a": "pw", "b": "pw"})
    async with s1, s2:
        assert s1.pid != s2.pid
        a1, b1 = await _transports(s1, ["a", "b"], "pw")
        a2, b2 = await _transports(s2, ["a", "b"], "pw")
        got1: list[bytes] = []
        got2: list[bytes] = []
        b1.set_receiver(lambda _s, d: got1.append(d))
        b2.set_receiver(lambda _s, d: got2.append(d))
        a1.send("b", b"one")
        a2.send("b", b"two")
        await asyncio.sleep(0.2)
        assert (got1, got2) == ([b"one"], [b"two"])  # same JIDs, separate worlds
        await s1.kill()
        a2.send("b", b"still")
        await asyncio.sleep(0.2)
        assert got2 == [b"two", b"still"]
        for t in (a1, b1, a2, b2):
            await t.stop()


@bounded(30)
async def test_life_cycle_stop_kill_restart(needs_prosody, tmp_path):
    server = ManagedProsody(tmp_path / "run")
    await server.register("uav1", "pw")
    await server.start()
    pid = server.pid
    await server.stop()  # straight after start: the SIGTERM-safe delay makes this a clean exit
    assert server.returncode == 0 and not server.running
    assert not (server.run_dir / "prosody.pid").exists()
    assert not _port_open(server.port)
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # reaped, not a zombie

    await server.start()
    await server.kill()
    assert server.returncode == -9
    assert (server.run_dir / "prosody.pid").exists()  # stale pidfile ...
    await server.start()  # ... does not prevent a new start
    (t,) = await _transports(server, ["uav1"], "pw")
    await server.restart()  # graceful stop + start; accounts persist in run_dir
    assert server.returncode == 0 and server.running
    deadline = time.monotonic() + 3.0
    while not (t.online and t.stats.reconnects == 1) and time.monotonic() < deadline:
        await asyncio.sleep(0.02)
    assert t.online and t.stats.reconnects == 1
    await t.stop()
    await server.stop()
    await server.stop()  # idempotent
    assert "Shutdown complete" in Path(server.log_path).read_text()

"""The data link over TLS: a client speaks STARTTLS to a server that requires it (a real Prosody
with ``c2s_require_encryption = true``, as ejabberd does by default), and every mismatch of TLS
policy fails at once with a message that says what to change — never a bare time-out."""

from __future__ import annotations

import asyncio
import os
import secrets
import subprocess
import sys
import time
from pathlib import Path

import pytest
from xmpp_support import require_prosody

from bounded import bounded
from uastb import tlscert
from uastb.comms import ManagedProsody, XmppSettings, XmppTransport
from uastb.comms.clienttls import ClientTls
from uastb.comms.prosody import TlsFiles
from uastb.comms.remote import agent_argv
from uastb.comms.xmpp import XmppConnectError
from uastb.runtime import write_accounts_file

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "crossing.xml"
NAMES = ("gcs", "env", "uav1", "uav2", "uav3", "uav4")


def _server(tmp_path: Path, tls: bool) -> tuple[ManagedProsody, Path]:
    identity = tlscert.kept_self_signed(tmp_path / "tls", ["localhost", "127.0.0.1"])
    files = TlsFiles(identity.cert_path, identity.key_path) if tls else None
    return ManagedProsody(tmp_path / "xmpp", tls=files), identity.cert_path


def _settings(server: ManagedProsody, passwords: dict, tls: ClientTls) -> XmppSettings:
    return XmppSettings(
        port=server.port, domain=server.domain, password_for=passwords, tls=tls, start_timeout_s=30
    )


@bounded(60)
async def test_starttls_to_a_server_that_requires_it(tmp_path):
    require_prosody()
    server, cert = _server(tmp_path, tls=True)
    assert "c2s_require_encryption = true" in server.config_path.read_text()
    passwords = {n: secrets.token_urlsafe(12) for n in NAMES}
    await server.register_many(passwords)
    async with server:
        settings = _settings(server, passwords, ClientTls("required", cert))
        a, b = XmppTransport("gcs", settings), XmppTransport("uav1", settings)
        got: list[tuple[str, bytes]] = []
        b.set_receiver(lambda src, data: got.append((src, data)))
        await a.start()
        await b.start()
        try:
            a.send("uav1", b"\x01\x02hello over TLS")
            deadline = time.monotonic() + 5
            while not got and time.monotonic() < deadline:
                await asyncio.sleep(0.02)
            assert got == [("gcs", b"\x01\x02hello over TLS")]
        finally:
            await a.stop()
            await b.stop()

        # a client told not to use TLS is told the server requires it, at once
        t0 = time.monotonic()
        plain = XmppTransport("uav2", _settings(server, passwords, ClientTls("off")))
        with pytest.raises(XmppConnectError, match="requires STARTTLS"):
            await plain.start()
        assert time.monotonic() - t0 < 15  # at once, not after the 30 s start time-out

        # a certificate nobody said to trust is refused with what to do about it
        untrusted = XmppTransport("uav2", _settings(server, passwords, ClientTls("required")))
        with pytest.raises(XmppConnectError, match=r"not trusted.*--xmpp-ca"):
            await untrusted.start()


@bounded(40)
async def test_required_tls_refuses_a_server_that_offers_none(tmp_path):
    require_prosody()
    server, cert = _server(tmp_path, tls=False)
    passwords = {n: secrets.token_urlsafe(12) for n in NAMES}
    await server.register_many(passwords)
    async with server:
        t = XmppTransport("gcs", _settings(server, passwords, ClientTls("required", cert)))
        with pytest.raises(XmppConnectError, match="does not offer STARTTLS"):
            await t.start()


def test_auto_is_plaintext_on_loopback_only():
    assert ClientTls.for_server("127.0.0.1").mode == "off"
    assert ClientTls.for_server("localhost").mode == "off"
    assert ClientTls.for_server("::1").mode == "off"
    assert ClientTls.for_server("192.168.1.20").mode == "required"
    assert ClientTls.for_server("xmpp.example.org").mode == "required"
    assert ClientTls.for_server("10.0.0.5", "optional").mode == "optional"
    with pytest.raises(ValueError):
        ClientTls("sometimes")  # type: ignore[arg-type]


@bounded(120)
async def test_agent_and_simulate_processes_speak_starttls_to_an_external_server(tmp_path):
    """``uastb agent`` and ``uastb simulate --xmpp-host`` with ``--xmpp-tls required
    --xmpp-ca``: the agent's hello reaches the environment's account, a short simulate runs
    to its end; without the certificate the agent exits 2 naming --xmpp-ca."""
    require_prosody()
    server, cert = _server(tmp_path, tls=True)
    passwords = {n: secrets.token_urlsafe(12) for n in NAMES}
    await server.register_many(passwords)
    accounts = write_accounts_file(tmp_path / "accounts", passwords)
    async with server:
        tls = ClientTls("required", cert)
        env = XmppTransport("env", _settings(server, passwords, tls))
        heard: set[str] = set()
        env.set_receiver(lambda source, _d: heard.add(source))
        await env.start()
        common = {"idle_timeout_s": 5, "accounts_file": str(accounts), "tls_mode": "required"}
        good = agent_argv(str(SCENARIO), 1, server.port, ca_file=str(cert), **common)
        bad = agent_argv(str(SCENARIO), 2, server.port, **common)
        procs = [
            await asyncio.create_subprocess_exec(*a, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            for a in (good, bad)
        ]
        try:
            deadline = time.monotonic() + 20
            while "uav1" not in heard and time.monotonic() < deadline:
                await asyncio.sleep(0.05)
            assert "uav1" in heard
            _, err = await asyncio.wait_for(procs[1].communicate(), 30)
            assert procs[1].returncode == 2 and b"--xmpp-ca" in err, err.decode()
        finally:
            for p in procs:
                if p.returncode is None:
                    p.kill()
                await p.wait()
            await env.stop()
        simulate = [
            sys.executable,
            "-m",
            "uastb.cli",
            "simulate",
            str(SCENARIO),
            "--out",
            str(tmp_path / "out"),
            "--until",
            "5",
            "--quiet",
            "--transport",
            "xmpp",
            "--xmpp-host",
            "127.0.0.1",
            "--xmpp-port",
            str(server.port),
            "--xmpp-accounts",
            str(accounts),
            "--xmpp-tls",
            "required",
            "--xmpp-ca",
            str(cert),
        ]
        proc = await asyncio.create_subprocess_exec(
            *simulate,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env={**os.environ, "UASTB_XMPP_PASSWORD": ""},
        )
        _out, err = await asyncio.wait_for(proc.communicate(), 90)
        assert proc.returncode == 0, err.decode()[-2000:]
        assert (tmp_path / "out").is_dir() and any((tmp_path / "out").iterdir())

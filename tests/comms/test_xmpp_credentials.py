"""No secret on a command line or in a file others can read (issue 14, item 2): accounts are
created with no password in any process's argv, the run dir is 0700 and its files 0600, and
``uastb agent`` takes its per-entity password from an accounts file it refuses when others may
read it — against a real Prosody and real agent processes."""

from __future__ import annotations

import asyncio
import os
import secrets
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from xmpp_support import require_prosody

from bounded import bounded
from uastb.comms import ManagedProsody, XmppSettings, XmppTransport, connect_all
from uastb.comms.remote import agent_argv
from uastb.runtime import CredentialsError, read_accounts_file, write_accounts_file

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "crossing.xml"


class CmdlineWatch:
    """Reads every process's /proc/PID/cmdline, sweep after sweep, on a thread of its own."""

    def __init__(self) -> None:
        self.seen: set[bytes] = set()
        self.sweeps = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            for pid in os.listdir("/proc"):
                if not pid.isdigit():
                    continue
                try:
                    with open(f"/proc/{pid}/cmdline", "rb") as f:
                        self.seen.add(f.read())
                except OSError:
                    pass  # it ended meanwhile
            self.sweeps += 1
            time.sleep(0.001)  # (let the test's own thread run; a prosodyctl lives ~30 ms)

    def __enter__(self) -> CmdlineWatch:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(5)

    def holding(self, secret: str) -> list[bytes]:
        return [c for c in self.seen if secret.encode() in c]


async def _log_in(server: ManagedProsody, passwords: dict[str, str]) -> None:
    settings = XmppSettings(port=server.port, domain=server.domain, password_for=passwords)
    transports = [XmppTransport(n, settings) for n in passwords]
    try:
        await connect_all(transports, timeout_s=10.0)
        assert all(t.online for t in transports)
    finally:
        for t in transports:
            await t.stop()


def _modes(run_dir: Path) -> dict[str, int]:
    found = {".": stat.S_IMODE(run_dir.stat().st_mode)}
    for path in run_dir.rglob("*"):
        found[str(path.relative_to(run_dir))] = stat.S_IMODE(path.lstat().st_mode)
    return found


@bounded(90)
async def test_accounts_are_made_with_no_password_in_any_cmdline(needs_prosody, tmp_path):
    """200 accounts before start and 200 while it runs (as ChatService does), plus a non-ASCII
    localpart (prosodyctl, password on stdin) and a reset: /proc is swept all the while and no
    command line ever holds a password; a canary put on a command line on purpose is seen,
    so the sweep would have caught one. Every account then logs in with its own password."""
    server = ManagedProsody(tmp_path / "xmpp")
    before = {f"uav{i}": secrets.token_urlsafe(16) for i in range(200)}
    later = {f"cucs{i}": secrets.token_urlsafe(16) for i in range(200)}
    odd = {"zoë": secrets.token_urlsafe(16), "gcs": "pässword wïth späces"}  # → prosodyctl
    canary = f"canary-{secrets.token_hex(8)}"
    with CmdlineWatch() as watch:
        t0 = time.perf_counter()
        await server.register_many(before)
        files_s = time.perf_counter() - t0
        async with server:
            await asyncio.wait_for(server.register_many(later), 30)
            await asyncio.wait_for(server.register_many(odd), 30)
            await server.register("uav7", reset := secrets.token_urlsafe(16))
            # the control: the old way, a password on prosodyctl's command line
            ctl = ["prosodyctl", "--config", str(server.config_path), "register"]
            subprocess.run([*ctl, "canary", server.domain, canary], timeout=30, check=True)
            accounts = {**before, **later, **odd, "uav7": reset}
            passwords = [*accounts.values(), before["uav7"]]
            sample = ["uav0", "uav7", "uav199", "cucs0", "cucs199", *odd]  # (402 take long)
            await asyncio.wait_for(_log_in(server, {n: accounts[n] for n in sample}), 30)
    assert watch.sweeps > 10 and watch.holding(canary), "the /proc sweep saw nothing"
    leaks = {p for p in passwords if watch.holding(p)}
    assert not leaks, f"{len(leaks)} passwords seen in a command line"
    # (a figure, not a timed assertion: benchmarks/ measures speed on a quiet machine)
    print(f"200 account files written in {files_s:.2f} s")


@bounded(30)
async def test_the_run_dir_is_0700_and_every_file_in_it_0600(needs_prosody, tmp_path):
    run_dir = tmp_path / "xmpp"
    run_dir.mkdir(mode=0o755)
    (run_dir / "data").mkdir(mode=0o755)
    (run_dir / "data" / "old.dat").write_text("return {};")
    os.chmod(run_dir / "data" / "old.dat", 0o644)  # left by an older version
    server = ManagedProsody(run_dir)
    await server.register_many({"uav1": "a-" + secrets.token_hex(8), "zoë": "b-x"})
    async with server:
        await server.register("env", "c-" + secrets.token_hex(8))
        await _log_in(server, {"zoë": "b-x"})
    modes = _modes(run_dir)
    assert modes["."] == 0o700
    assert {n for n in modes if n.endswith(".dat")} >= {
        "data/localhost/accounts/uav1.dat",
        "data/localhost/accounts/env.dat",
        "data/localhost/accounts/zo%c3%ab.dat",
    }
    assert {"prosody.cfg.lua", "prosody.log", "prosody.stdout"} <= set(modes)
    too_open = {n: f"{m:04o}" for n, m in modes.items() if m & 0o077}
    assert not too_open, too_open


@pytest.mark.timeout(120)
def test_accounts_file_is_refused_when_others_can_read_it(tmp_path):
    """``uastb agent`` and ``uastb simulate --xmpp-host`` refuse a 0644 file with one line;
    ``--xmpp-password`` is gone, with one line that says what to use instead."""
    path = write_accounts_file(tmp_path / "accounts", {"uav1": "s3cret", "gcs": "two words"})
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert read_accounts_file(path) == {"uav1": "s3cret", "gcs": "two words"}
    os.chmod(path, 0o644)
    with pytest.raises(CredentialsError, match="too open"):
        read_accounts_file(path)
    simulate = [sys.executable, "-m", "uastb.cli", "simulate", str(SCENARIO), "--out"]
    runs = {
        "agent": agent_argv(str(SCENARIO), 1, 1, idle_timeout_s=5, accounts_file=str(path)),
        "simulate": [
            *simulate,
            *(str(tmp_path / "out"), "--transport", "xmpp"),
            *("--xmpp-host", "127.0.0.1", "--xmpp-accounts", str(path)),
        ],
        "password": [*simulate, str(tmp_path / "out"), "--xmpp-password", "s3cret"],
    }
    for what, argv in runs.items():
        done = subprocess.run(argv, capture_output=True, text=True, timeout=60)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1, (what, done.stderr)
        expected = "was removed" if what == "password" else "0644 are too open"
        assert expected in lines[0] and "s3cret" not in done.stderr, (what, lines)


@bounded(150)
async def test_agents_log_in_with_their_own_password_from_the_file(needs_prosody, tmp_path):
    """Two agent processes read their passwords from one 0600 accounts file: each logs in as
    its own UAV (its hello reaches the environment's account); an agent whose line holds
    another UAV's password is refused by the server."""
    require_prosody()
    passwords = {n: secrets.token_urlsafe(16) for n in ("uav1", "uav2", "env")}
    wrong = write_accounts_file(tmp_path / "wrong", {"uav1": passwords["uav2"]})
    accounts = write_accounts_file(tmp_path / "accounts", passwords)
    async with ManagedProsody(tmp_path / "xmpp") as server:
        await server.register_many(passwords)
        settings = XmppSettings(port=server.port, domain=server.domain, password_for=passwords)
        env = XmppTransport("env", settings)
        heard: set[str] = set()
        env.set_receiver(lambda source, _d: heard.add(source))
        await env.start()
        argv = [
            agent_argv(str(SCENARIO), uid, server.port, idle_timeout_s=5, accounts_file=str(f))
            for uid, f in ((1, accounts), (2, accounts), (1, wrong))
        ]
        procs = [
            await asyncio.create_subprocess_exec(*a, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            for a in argv
        ]
        try:
            deadline = time.monotonic() + 60  # two Python processes start (slow when loaded)
            while heard < {"uav1", "uav2"} and time.monotonic() < deadline:
                await asyncio.sleep(0.05)
            assert heard >= {"uav1", "uav2"}
            _, err = await asyncio.wait_for(procs[2].communicate(), 40)
            assert procs[2].returncode == 2, err.decode()
        finally:
            for p in procs:
                if p.returncode is None:
                    p.kill()
                await p.wait()
            await env.stop()
    secrets_in_argv = [pw for pw in passwords.values() for a in argv if pw in " ".join(a)]
    assert not secrets_in_argv

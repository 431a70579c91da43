"""The supervisor with real Prosody processes: kill -9, restart in place, give up, no orphans."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from xmpp_support import require_prosody, start_xmpp

from bounded import bounded
from serve_process import pid_alive
from uastb.comms.prosody import ManagedProsody
from uastb.comms.reconnect import Backoff
from uastb.comms.supervisor import PidFiles, Supervisor, reap_orphans


@pytest.fixture
def supervisor(tmp_path: Path):
    sup = Supervisor(tmp_path / "run")
    yield sup
    sup.close()


@bounded(40)
async def test_a_killed_server_is_restarted_in_place_and_clients_come_back(
    tmp_path, supervisor, eventually
):
    require_prosody()
    events = []
    server = ManagedProsody(tmp_path / "xmpp", supervisor=supervisor, on_event=events.append)
    await server.start()
    try:
        (a, b) = await start_xmpp(server, ["sa", "sb"])
        got: list[bytes] = []
        b.set_receiver(lambda _src, data: got.append(data))
        port, first_pid = server.port, server.pid
        assert PidFiles(tmp_path / "run").records()[0][1]["pid"] == first_pid
        killed = time.monotonic()
        os.kill(first_pid, signal.SIGKILL)
        await eventually(lambda: [e.kind for e in events] == ["exited"], 1.5)
        noticed = events[0].at - killed
        await eventually(lambda: [e.kind for e in events] == ["exited", "restarted"], 10)
        assert not pid_alive(first_pid)  # reaped, not a zombie
        assert server.port == port and server.pid != first_pid
        assert PidFiles(tmp_path / "run").records()[0][1]["pid"] == server.pid
        await eventually(lambda: a.online and b.online, 5)  # same accounts: they log in again
        back = max(a.session_started_at, b.session_started_at) - server.ready_at
        print(f"exit noticed after {noticed:.3f} s; clients back {back:.3f} s after the restart")
        assert noticed <= 1.0 and back <= 2.0
        a.send("sb", b"after the restart")
        await eventually(lambda: got == [b"after the restart"])
        await a.stop()
        await b.stop()
    finally:
        await server.stop()
    assert PidFiles(tmp_path / "run").records() == []


@bounded(40)
async def test_after_three_failed_restarts_the_owner_is_told_and_nothing_is_left_running(
    tmp_path, eventually
):
    require_prosody()
    sup = Supervisor(tmp_path / "run", backoff=lambda: Backoff(first_s=0.1, max_s=0.2))
    events = []
    server = ManagedProsody(tmp_path / "xmpp", supervisor=sup, on_event=events.append)
    await server.start()
    try:
        server.config_path.write_text("this is not lua {{{\n")  # every restart now fails
        os.kill(server.pid, signal.SIGKILL)
        await eventually(lambda: any(e.kind == "failed" for e in events), 20)
        assert [e.kind for e in events] == ["exited", "failed"]
        assert "3 restarts failed" in events[-1].detail
        assert not server.running
    finally:
        await server.stop()
        sup.close()


def test_children_die_with_the_server_process(tmp_path):
    """A process that started a supervised Prosody is killed with SIGKILL: Prosody goes too."""
    require_prosody()
    script = textwrap.dedent(
        f"""
        import asyncio, sys
        from pathlib import Path
        from uastb.comms.prosody import ManagedProsody
        from uastb.comms.supervisor import Supervisor
        async def main():
            s = ManagedProsody(Path({str(tmp_path / "xmpp")!r}),
                               supervisor=Supervisor(Path({str(tmp_path / "run")!r})))
            await s.start()
            print(s.pid, flush=True)
            await asyncio.sleep(60)
        asyncio.run(main())
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        child = int(proc.stdout.readline())
        assert pid_alive(child)
        proc.kill()
        proc.wait(5)
        deadline = time.monotonic() + 5
        while pid_alive(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not pid_alive(child)
    finally:
        proc.kill()
        proc.wait(5)


def test_orphans_of_a_crashed_run_are_ended_only_when_really_ours(tmp_path):
    data = tmp_path / "data"
    (data / "run").mkdir(parents=True)
    config = data / "x.cfg"
    config.write_text("")
    sleeper = [sys.executable, "-c", "import time; time.sleep(60)"]
    ours_argv = [*sleeper, str(config)]  # names a file under the data dir, as Prosody's does
    other_argv = [*sleeper, str(tmp_path / "elsewhere.cfg")]
    ours, other = subprocess.Popen(ours_argv), subprocess.Popen(other_argv)
    try:
        pids = PidFiles(data / "run")
        pids.write("ours", ours.pid, ours_argv)
        pids.write("other", other.pid, other_argv)
        pids.write("recycled", other.pid, ours_argv)  # a pid now used by another command
        pids.write("gone", 999_999_999, ["prosody", str(config)])
        scratch = data / "run" / "sessions"
        (scratch / "session-3-xmpp").mkdir(parents=True)
        done = reap_orphans(data / "run", data, [scratch])
        assert ours.wait(5) is not None
        assert other.poll() is None  # not under the data dir, or not the recorded command line
        assert any("ours" in line for line in done) and not any("other" in line for line in done)
        assert pids.records() == [] and not scratch.exists()
    finally:
        for p in (ours, other):
            p.kill()
            p.wait(5)


def test_backoff_doubles_up_to_its_bound_and_resets():
    b = Backoff(first_s=0.1, max_s=1.0)
    assert [round(b.next_delay_s(), 3) for _ in range(6)] == [0.1, 0.2, 0.4, 0.8, 1.0, 1.0]
    b.reset()
    assert b.next_delay_s() == 0.1
    with pytest.raises(ValueError):
        Backoff(first_s=2.0, max_s=1.0)


@bounded(30)
async def test_a_real_prosody_left_running_is_recognised_and_ended(tmp_path, eventually):
    """The pid file of a running Prosody (a Lua script: its command line starts with the
    interpreter) matches, so a new server ends what a crashed one left."""
    require_prosody()
    sup = Supervisor(tmp_path / "run")
    server = ManagedProsody(tmp_path / "data" / "xmpp", supervisor=sup)
    await server.start()
    try:
        sup.release(server)  # nobody watches it any more: as after a crash of its server
        pid = server.pid
        done = reap_orphans(tmp_path / "run", tmp_path / "data")
        assert any(f"pid {pid}" in line for line in done), done
        await eventually(lambda: not server.running, 5)
    finally:
        await server.stop()
        sup.close()


class _Child:
    """A supervised child that is a real process: ``python -c`` living ``life_s``, then exit 1;
    its readiness takes ``ready_s``."""

    def __init__(self, name: str, life_s: float, ready_s: float = 0.05) -> None:
        self.name, self.life_s, self.ready_s = name, life_s, ready_s
        self.proc = self._spawn()

    def _spawn(self) -> subprocess.Popen:
        code = f"import time, sys; time.sleep({self.life_s}); sys.exit(1)"
        return subprocess.Popen([sys.executable, "-c", code])

    def exit_status(self):
        return self.proc.poll()

    def respawn(self) -> None:
        self.proc = self._spawn()

    def wait_ready_blocking(self) -> None:
        time.sleep(self.ready_s)

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait(5)


def test_a_child_that_keeps_dying_after_its_restarts_is_given_up(tmp_path):
    sup = Supervisor(backoff=lambda: Backoff(first_s=0.05, max_s=0.1))
    events = []
    child = _Child("crashy", life_s=0.4)
    sup.adopt(child, events.append)
    try:
        deadline = time.monotonic() + 15
        while not any(e.kind == "failed" for e in events) and time.monotonic() < deadline:
            time.sleep(0.05)
        kinds = [e.kind for e in events]
        assert kinds == ["exited", "restarted"] * 3 + ["failed"], kinds
    finally:
        child.kill()
        sup.close()


def test_a_slow_restart_does_not_delay_noticing_another_child(tmp_path):
    sup = Supervisor(backoff=lambda: Backoff(first_s=0.05, max_s=0.1))
    events = []
    slow = _Child("slow", life_s=0.1, ready_s=4.0)  # its restart takes 4 s to be ready
    other = _Child("other", life_s=60)
    sup.adopt(slow, events.append)
    sup.adopt(other, events.append)
    try:
        time.sleep(0.6)  # slow has died and its restart is under way
        killed = time.monotonic()
        other.proc.kill()
        deadline = killed + 3
        while not any(e.child == "other" for e in events) and time.monotonic() < deadline:
            time.sleep(0.02)
        (seen,) = [e for e in events if e.child == "other"][:1]
        assert seen.kind == "exited" and seen.at - killed <= 1.0
        assert not any(e.child == "slow" and e.kind == "restarted" for e in events)
    finally:
        slow.kill()
        other.kill()
        sup.close()

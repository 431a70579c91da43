"""kill -9 of a real `uastb serve` with a session flying, a restart on the same data dir, and a
resume: the session comes back interrupted at its last checkpoint (≤ 10 s of sim time lost), the
recording kept every frame up to ≤ 1 s before the kill, and restart + resume take ≤ 30 s."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from portal_server import free_port

pytestmark = pytest.mark.timeout(150)
SCALE = 4.0  # sim seconds per wall second (wall time of the figures = sim time / SCALE)


def _serve(data: Path, port: int, scenario: str | None) -> subprocess.Popen:
    env = os.environ | {"UASTB_CHAT_XMPP": "0", "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "uastb.cli", "serve", "--data-dir", str(data), "--port", str(port)]
    if scenario is not None:
        cmd += ["--scenario", scenario, "--transport", "inproc"]
    return subprocess.Popen(
        cmd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _until_url(proc: subprocess.Popen, timeout_s: float = 60.0) -> list[str]:
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line.rstrip("\n"))
        if "portal at http://" in line:
            return lines
    proc.kill()
    pytest.fail(f"no URL printed: {lines} {proc.stderr.read()}")


def _end(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)


def _sim_time(base: str, h: dict, sid: int) -> float:
    return httpx.get(f"{base}/api/sessions/{sid}", headers=h).json()["sim_time_s"]


def test_kill_9_restart_and_resume(tmp_path):
    data = tmp_path / "data"
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    first = _serve(data, port, "crossing")
    try:
        lines = _until_url(first)
        (line,) = [ln for ln in lines if ln.startswith("first run:")]
        password = line.split("password ")[1].split()[0]
        token = httpx.post(
            f"{base}/api/auth/token", data={"username": "instructor", "password": password}
        ).json()["access_token"]
        h = {"Authorization": f"Bearer {token}"}
        (sess,) = httpx.get(f"{base}/api/sessions", headers=h).json()
        sid = sess["id"]
        r = httpx.put(
            f"{base}/api/sessions/{sid}/time_scale", headers=h, json={"time_scale": SCALE}
        )
        assert r.status_code == 200, r.text
        deadline = time.monotonic() + 60
        while (t_poll := _sim_time(base, h, sid)) < 25.0:
            assert time.monotonic() < deadline
            time.sleep(0.1)
        wall_poll = time.monotonic()
        os.killpg(first.pid, signal.SIGKILL)
        wall_kill = time.monotonic()
        first.wait(10)
    finally:
        _end(first)
    kill_sim = t_poll + (wall_kill - wall_poll) * SCALE  # sim time when the server died
    path = data / "recordings" / f"session-{sid}.sqlite3"
    db = sqlite3.connect(path)  # read-write: recovers the killed writer's WAL
    (last_frame,) = db.execute("SELECT MAX(t_s) FROM frames").fetchone()
    db.close()
    frames_lost_s = (kill_sim - last_frame) / SCALE

    restart = time.monotonic()
    second = _serve(data, port, None)
    try:
        _until_url(second)
        token = httpx.post(
            f"{base}/api/auth/token", data={"username": "instructor", "password": password}
        ).json()["access_token"]
        h = {"Authorization": f"Bearer {token}"}
        history = httpx.get(f"{base}/api/sessions/history", headers=h).json()
        (rec,) = [r for r in history if r["id"] == sid]
        assert rec["state"] == "interrupted"
        ckpt_t = rec["sim_time_s"]
        r = httpx.post(f"{base}/api/sessions/{sid}/resume", headers=h, timeout=30)
        assert r.status_code == 200, r.text
        resumed_in = time.monotonic() - restart
        out = r.json()
        assert out["state"] == "running" and ckpt_t <= out["sim_time_s"] < ckpt_t + 5.0
        deadline = time.monotonic() + 30
        while _sim_time(base, h, sid) < ckpt_t + 2.0:
            assert time.monotonic() < deadline, "the resumed world does not run"
            time.sleep(0.1)
        print(
            f"\nkill at sim {kill_sim:.2f} s; last checkpoint {ckpt_t:.2f} s "
            f"(sim time lost {kill_sim - ckpt_t:.2f} s); last frame {last_frame:.2f} s "
            f"(recording lost {frames_lost_s:.2f} s of wall time); restart + resume "
            f"{resumed_in:.2f} s"
        )
        assert kill_sim - ckpt_t <= 10.0 + SCALE * 0.5
        assert frames_lost_s <= 1.0
        assert resumed_in <= 30.0
        os.killpg(second.pid, signal.SIGINT)
        assert second.wait(30) == 0
    finally:
        _end(second)

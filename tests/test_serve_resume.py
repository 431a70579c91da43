"""kill -9 of a real `uastb serve` with a session flying, a restart on the same data dir, and a
resume: the session comes back interrupted at its last checkpoint (≤ 10 s of sim time lost), the
recording kept every frame up to ≤ 1 s before the kill, and restart + resume take ≤ 30 s."""

from __future__ import annotations

import sqlite3
import time

import httpx
import pytest

from serve_process import ServeProcess

pytestmark = pytest.mark.timeout(150)
SCALE = 4.0  # sim seconds per wall second (wall time of the figures = sim time / SCALE)


def _sim_time(base: str, h: dict, sid: int) -> float:
    return httpx.get(f"{base}/api/sessions/{sid}", headers=h).json()["sim_time_s"]


def test_kill_9_restart_and_resume(tmp_path):
    data = tmp_path / "data"
    first = ServeProcess(data, ["--scenario", "crossing", "--transport", "inproc"]).start()
    base, password = first.url, first.password
    try:
        h = {"Authorization": first.login().headers["Authorization"]}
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
        first.kill()
        wall_kill = time.monotonic()
    finally:
        first.stop()
    kill_sim = t_poll + (wall_kill - wall_poll) * SCALE  # sim time when the server died
    path = data / "recordings" / f"session-{sid}.sqlite3"
    db = sqlite3.connect(path)  # read-write: recovers the killed writer's WAL
    (last_frame,) = db.execute("SELECT MAX(t_s) FROM frames").fetchone()
    db.close()
    frames_lost_s = (kill_sim - last_frame) / SCALE

    restart = time.monotonic()
    second = ServeProcess(data, port=first.port).start()
    try:
        h = {"Authorization": second.login(password=password).headers["Authorization"]}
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
        assert second.stop() == 0  # Ctrl-C: a clean end
    finally:
        second.stop()

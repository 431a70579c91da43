"""Every session records (one SQLite file on the sim-time axis): frames at a fixed sim rate with
the snapshot (GCS knowledge and truth), every STANAG datagram, operator actions with their
acknowledgements, seats, injects, life cycle. Seeking lands on the right frame, recorded
positions are the world's, and a server killed with SIGKILL mid-session leaves a readable file
missing at most ~1 s."""

from __future__ import annotations

import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from uastb.portal.app import create_app
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.deps import PortalSettings
from uastb.portal.users_cli import add_user, bootstrap_instructor
from uastb.record.store import Recording, RecordingError
from uastb.stanag.adapters import WireAdapter

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def client(tmp_path: Path):
    settings = PortalSettings(
        data_dir=tmp_path, secret_key="k" * 32, throttle_base_delay_s=0.0, throttle_max_delay_s=0.0
    )
    pw = bootstrap_instructor(Database(tmp_path / DB_FILENAME))
    add_user(tmp_path, "op", "vehicle_operator", "pw-op-123456")
    with TestClient(create_app(settings)) as c:
        tok = c.post("/api/auth/token", data={"username": "instructor", "password": pw})
        c.inst = {"Authorization": f"Bearer {tok.json()['access_token']}"}
        tok = c.post("/api/auth/token", data={"username": "op", "password": "pw-op-123456"})
        c.op = {"Authorization": f"Bearer {tok.json()['access_token']}"}
        yield c


def _wait(pred, timeout_s=15.0):
    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout_s, "condition not met in time"
        time.sleep(0.05)


def test_a_session_records_frames_traffic_and_actions(client, tmp_path):
    h = client.inst
    sid = client.post(
        "/api/sessions", headers=h, json={"scenario": "crossing", "time_scale": 20}
    ).json()["id"]
    client.post(f"/api/sessions/{sid}/start", headers=h)
    sess = client.app.state.sessions.get(sid)
    sim = sess.mission.sim
    truth_at: dict[float, tuple[float, float]] = {}
    act = sim.act

    def recording_act():  # what the world really was, to compare with the recording
        act()
        truth_at[round(sim.t_s, 2)] = (float(sim.world.uav.x_m[0]), float(sim.world.uav.y_m[0]))

    sim.act = recording_act
    _wait(lambda: client.get(f"/api/sessions/{sid}", headers=h).json()["sim_time_s"] > 5)
    client.post(
        f"/api/sessions/{sid}/join",
        headers=client.op,
        json={"position": "vehicle_operator", "uav_id": 1},
    )
    r = client.post(f"/api/sessions/{sid}/uavs/1/steer", headers=client.op, json={"speed_mps": 25})
    assert r.json()[0]["result"] == "accepted"
    client.post(f"/api/sessions/{sid}/inject", headers=h, json={"kind": "uav_lost", "uav": 2})
    client.post(f"/api/sessions/{sid}/pause", headers=h)
    client.post(f"/api/sessions/{sid}/resume", headers=h)
    _wait(lambda: client.get(f"/api/sessions/{sid}", headers=h).json()["sim_time_s"] > 40)
    client.post(f"/api/sessions/{sid}/stop", headers=h)

    path = tmp_path / "recordings" / f"session-{sid}.sqlite3"
    with Recording(path) as rec:
        assert rec.meta["session"] == sid and rec.meta["scenario"]["name"] == "crossing"
        t0, t1 = rec.span()
        assert t0 == 0.0 and t1 > 40
        n = rec.frame_count()
        assert abs(n - (t1 - t0) / 0.5) <= 3  # one frame per 0.5 s of sim time
        # seek: the frame at t is the last one at or before t
        for q in (0.0, 7.3, 20.0, 33.9):
            t, snap, context = rec.frame_at(q)
            assert t <= q + 1e-9 and q - t < 0.5 + 1e-6 and snap.t_s == t
            assert context["session"]["id"] == sid  # the summary a replayed picture carries
            assert snap.truth_xy_m.shape == (len(snap.uav_ids), 2)  # the truth is recorded
            if round(t, 2) in truth_at:  # positions are the world's at that instant
                x, y = truth_at[round(t, 2)]
                assert snap.truth_xy_m[0].tolist() == pytest.approx([x, y], abs=0.01)
        kinds = [e.kind for e in rec.events()]
        for k in ("state", "join", "command", "inject", "control"):
            assert k in kinds, k
        states = [e.data["state"] for e in rec.events(("state",))]
        assert states[:4] == ["running", "paused", "running", "stopped"]
        cmd = rec.events(("command",))[-1]
        assert cmd.actor == "op" and cmd.data["type"] == "SteeringCommand"
        answer = cmd.data["answers"]["1"]
        assert answer["result"] == "accepted" and 0 < answer["latency_s"] < 3
        assert cmd.data["fields"]["speed_mps"] == 25
        assert rec.events(("inject",))[0].data["inject"] == "uav_lost"
        assert any("phase" in e.data.get("text", "") for e in rec.events(("sim",)))
        # the STANAG traffic is there and decodes
        assert rec.datagram_count() > 100
        adapter = WireAdapter(sess.scenario.frame(), {u.id: u.alt_m for u in sess.scenario.uavs})
        decoded = [adapter.decode(d) for _t, _s, _d, d in rec.datagrams(10.0, 11.0)]
        assert any(type(m.message).__name__ == "StateReport" for m in decoded)


def test_not_a_recording_is_refused_clearly(tmp_path):
    bad = tmp_path / "x.sqlite3"
    bad.write_bytes(b"garbage" * 100)
    with pytest.raises(RecordingError):
        Recording(bad)
    with pytest.raises(RecordingError):
        Recording(tmp_path / "missing.sqlite3")


def test_a_recording_of_an_older_version_is_refused_saying_why(tmp_path):
    """Recordings of before snapshots were recorded (format 1: frames of pictures) are refused
    with the format, what it held and what to do — not a KeyError on a missing column."""
    old = tmp_path / "session-1.sqlite3"
    with sqlite3.connect(old) as db:
        db.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
        db.execute("INSERT INTO meta VALUES ('format', 'uastb-recording-1')")
        db.execute(
            "CREATE TABLE frames (seq INTEGER PRIMARY KEY, t_s REAL, picture BLOB, truth TEXT)"
        )
    with pytest.raises(RecordingError) as got:
        Recording(old)
    text = str(got.value)
    assert "older version" in text and "uastb-recording-1" in text
    assert "uastb-recording-2" in text and "frames of the instructors' picture" in text


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_kill_9_mid_session_leaves_a_readable_recording(tmp_path):
    port = _free_port()
    scale = 10.0
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "uastb.cli",
            "serve",
            "--data-dir",
            str(tmp_path),
            "--port",
            str(port),
            "--scenario",
            "kabul",
            "--transport",
            "inproc",
            "--time-scale",
            str(scale),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=ROOT,
        env=os.environ | {"PYTHONUNBUFFERED": "1"},
    )
    try:
        password = None
        deadline = time.monotonic() + 90  # (a loaded machine starts serve slowly)
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if "password" in line:
                password = line.split("password ")[1].split()[0]
            if "portal at" in line:
                break
        assert password, "serve did not print the first-run password"
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 30
        while True:  # the URL is printed before uvicorn has bound its socket
            try:
                tok = httpx.post(
                    f"{base}/api/auth/token",
                    data={"username": "instructor", "password": password},
                ).json()["access_token"]
                break
            except httpx.ConnectError:
                assert time.monotonic() < deadline, "serve never accepted connections"
                time.sleep(0.2)
        h = {"Authorization": f"Bearer {tok}"}
        seen = 0.0
        while seen < 60.0:
            seen = httpx.get(f"{base}/api/sessions/1", headers=h).json()["sim_time_s"]
            time.sleep(0.1)
        os.kill(proc.pid, signal.SIGKILL)  # no shutdown, no final commit
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    with Recording(tmp_path / "recordings" / "session-1.sqlite3") as rec:
        _t0, t1 = rec.span()
        # committed at least every 0.5 s of wall time: at most ~1 s of wall (× the scale) lost
        assert t1 >= seen - scale * 1.0 - 0.5, (t1, seen)
        _t, snap, _context = rec.frame_at(t1)
        assert len(snap.reports) == 6 and len(snap.uav_ids) == 6
        assert json.dumps(rec.meta["params"])


def test_chat_is_on_the_recording_and_replayed_to_those_who_may_read_it(client, tmp_path):
    h = client.inst
    sid = client.post(
        "/api/sessions", headers=h, json={"scenario": "crossing", "time_scale": 20}
    ).json()["id"]
    client.post(f"/api/sessions/{sid}/start", headers=h)
    for channel, body in (("all", "good morning"), ("instructors", "watch UAV 2")):
        r = client.post(
            f"/api/comms/{sid}/channels/{channel}/messages", headers=h, json={"body": body}
        )
        assert r.status_code in (200, 201), r.text
    _wait(lambda: client.get(f"/api/sessions/{sid}", headers=h).json()["sim_time_s"] > 5)
    client.post(f"/api/sessions/{sid}/stop", headers=h)
    with Recording(tmp_path / "recordings" / f"session-{sid}.sqlite3") as rec:
        chat = [(e.actor, e.data["channel"], e.data["text"]) for e in rec.events(("chat",))]
    assert chat == [
        ("instructor", "all", "good morning"),
        ("instructor", "instructors", "watch UAV 2"),
    ]
    seen = {
        who: [
            e["data"]["text"]
            for e in client.get(f"/api/sessions/{sid}/recording", headers=hdr).json()["events"]
            if e["kind"] == "chat"
        ]
        for who, hdr in (("instructor", h), ("op", client.op))
    }
    assert seen == {"instructor": ["good morning", "watch UAV 2"], "op": ["good morning"]}

"""Checkpoints through the real app on a real SQLite data dir: a server that goes down lists its
flying session as interrupted at its last checkpoint; an instructor resumes it (same id, seats
kept, the recording appended to) or branches a new live session from any checkpoint."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from uastb.portal.app import create_app
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.deps import PortalSettings
from uastb.portal.users_cli import add_user, bootstrap_instructor
from uastb.record.store import Recording


def _auth(client, name: str, password: str) -> dict:
    r = client.post("/api/auth/token", data={"username": name, "password": password})
    assert r.status_code == 200, r.text
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


def _until(pred, timeout_s: float = 20.0):
    deadline = time.monotonic() + timeout_s
    while not (got := pred()):
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.05)
    return got


@pytest.fixture
def data_dir(tmp_path: Path):
    """A data dir whose server went down with a crossing session flown to ≥ 25 s of sim time
    at 50x, a vehicle operator seated on UAV 1: (dir, settings, passwords, session id)."""
    settings = PortalSettings(
        data_dir=tmp_path, secret_key="k" * 32, throttle_base_delay_s=0.0, throttle_max_delay_s=0.0
    )
    pw = {"instructor": bootstrap_instructor(Database(tmp_path / DB_FILENAME))}
    for name, role in (("op", "vehicle_operator"), ("obs", "observer")):
        add_user(tmp_path, name, role, f"pw-{name}-12345")
        pw[name] = f"pw-{name}-12345"
    with TestClient(create_app(settings)) as c:
        h = _auth(c, "instructor", pw["instructor"])
        sid = c.post(
            "/api/sessions", headers=h, json={"scenario": "crossing", "time_scale": 50}
        ).json()["id"]
        assert c.post(f"/api/sessions/{sid}/start", headers=h).status_code == 200
        op = _auth(c, "op", pw["op"])
        r = c.post(
            f"/api/sessions/{sid}/join",
            headers=op,
            json={"position": "vehicle_operator", "uav_id": 1},
        )
        assert r.status_code == 200, r.text
        _until(lambda: c.get(f"/api/sessions/{sid}", headers=h).json()["sim_time_s"] >= 25.0)
    return tmp_path, settings, pw, sid


def test_interrupted_session_resumes_from_its_last_checkpoint(data_dir):
    path, settings, pw, sid = data_dir
    with Recording(path / "recordings" / f"session-{sid}.sqlite3") as rec:
        stored = [c["t_s"] for c in rec.checkpoints()]
    assert stored[:3] == pytest.approx([0.0, 10.0, 20.0])
    assert stored[-1] >= 25.0  # the last one was written when the server went down
    with TestClient(create_app(settings)) as c:
        h = _auth(c, "instructor", pw["instructor"])
        (record,) = c.get("/api/sessions/history", headers=h).json()
        assert record["state"] == "interrupted"
        assert record["sim_time_s"] == pytest.approx(stored[-1])
        obs = _auth(c, "obs", pw["obs"])
        r = c.post(f"/api/sessions/{sid}/resume", headers=obs)
        assert r.status_code == 403 and "practice sessions of their own" in r.text
        r = c.post(f"/api/sessions/{sid}/resume", headers=h)
        assert r.status_code == 200, r.text
        out = r.json()
        assert out["id"] == sid and out["state"] == "running"
        assert out["positions"] == {"vehicle_operator:1": "op"}
        assert out["sim_time_s"] >= stored[-1] - 1e-6
        t = _until(lambda: c.get(f"/api/sessions/{sid}", headers=h).json()["sim_time_s"])
        assert t >= stored[-1]
        r = c.post(f"/api/sessions/{sid}/resume", headers=h)  # running, not paused
        assert r.status_code == 409
        resumes = _until(
            lambda: [
                e
                for e in c.get(f"/api/sessions/{sid}/recording", headers=h).json()["events"]
                if e["kind"] == "resume"
            ]
        )
        assert [e["data"]["from_t_s"] for e in resumes] == pytest.approx([stored[-1]])
        assert c.post(f"/api/sessions/{sid}/stop", headers=h).json()["state"] == "stopped"
        r = c.post(f"/api/sessions/{sid}/resume", headers=h)
        assert r.status_code == 409 and "stopped" in r.json()["detail"]["reason"]


def test_branch_from_a_checkpoint_names_its_parent(data_dir):
    _path, settings, pw, sid = data_dir
    with TestClient(create_app(settings)) as c:
        h = _auth(c, "instructor", pw["instructor"])
        rec = c.get(f"/api/sessions/{sid}/recording", headers=h).json()
        assert rec["checkpoints"][:3] == pytest.approx([0.0, 10.0, 20.0])
        obs = _auth(c, "obs", pw["obs"])
        r = c.post(f"/api/sessions/{sid}/recording/branch", headers=obs, json={"t_s": 15.0})
        assert r.status_code == 403
        r = c.post(f"/api/sessions/{sid}/recording/branch", headers=h, json={"t_s": 15.0})
        assert r.status_code == 201, r.text
        out = r.json()
        bid = out["id"]
        assert bid == sid + 1 and out["state"] == "running"
        assert "branch at 00:10" in out["name"]
        assert 10.0 <= out["sim_time_s"] < 15.0
        _until(lambda: c.get(f"/api/sessions/{bid}/recording", headers=h).json()["frames"] > 2)
        branch = c.get(f"/api/sessions/{bid}/recording", headers=h).json()
        assert branch["parent"] == {"session": sid, "t_s": pytest.approx(10.0)}
        assert branch["span_s"][0] == pytest.approx(10.0)
        assert c.post(f"/api/sessions/{bid}/stop", headers=h).status_code == 200
        # the parent is untouched: still interrupted, still resumable
        hist = {r["id"]: r["state"] for r in c.get("/api/sessions/history", headers=h).json()}
        assert hist == {sid: "interrupted", bid: "stopped"}
        r = c.post(f"/api/sessions/{sid}/recording/branch", headers=h, json={"t_s": 1e6})
        assert r.status_code == 201  # from the last checkpoint, the seats as they were then
        assert r.json()["positions"] == {"vehicle_operator:1": "op"}
        assert c.post(f"/api/sessions/{r.json()['id']}/stop", headers=h).status_code == 200


def test_two_resumes_at_once_start_one_world(data_dir):
    """A double click on Resume: one request resumes it, the other is refused; one world."""
    from concurrent.futures import ThreadPoolExecutor

    _path, settings, pw, sid = data_dir
    with TestClient(create_app(settings)) as c:
        h = _auth(c, "instructor", pw["instructor"])
        with ThreadPoolExecutor(2) as pool:
            answers = list(
                pool.map(lambda _: c.post(f"/api/sessions/{sid}/resume", headers=h), range(2))
            )
        assert sorted(r.status_code for r in answers) == [200, 409], [r.text for r in answers]
        manager = c.app.state.sessions
        assert [s.id for s in manager.sessions.values()] == [sid]
        assert manager.sessions[sid].state.value == "running"
        c.post(f"/api/sessions/{sid}/stop", headers=h)

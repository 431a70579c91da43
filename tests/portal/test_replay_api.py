"""Replay and review through the real app: the timeline, frames by sim time tailored by role,
the replay clock over a websocket (play, pause, seek, speeds, backwards), bookmarks, the
after-action review and its hand-out, track exports — also after a server restart."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from lxml import etree

from uastb.portal.app import create_app
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.deps import PortalSettings
from uastb.portal.users_cli import add_user, bootstrap_instructor

USERS = {"op": "vehicle_operator", "watch": "observer", "plan": "planner"}


def _settings(tmp_path: Path) -> PortalSettings:
    return PortalSettings(
        data_dir=tmp_path, secret_key="k" * 32, throttle_base_delay_s=0.0, throttle_max_delay_s=0.0
    )


def _login(c, name, pw):
    tok = c.post("/api/auth/token", data={"username": name, "password": pw}).json()
    return {"Authorization": f"Bearer {tok['access_token']}"}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A crossing session flown 60 s of sim time with an operator's commands, then stopped."""
    data = tmp_path_factory.mktemp("replay")
    pw = bootstrap_instructor(Database(data / DB_FILENAME))
    for name, role in USERS.items():
        add_user(data, name, role, f"pw-{name}-12345")
    with TestClient(create_app(_settings(data))) as c:
        c.h = {"instructor": _login(c, "instructor", pw)} | {
            n: _login(c, n, f"pw-{n}-12345") for n in USERS
        }
        inst = c.h["instructor"]
        sid = c.post(
            "/api/sessions", headers=inst, json={"scenario": "crossing", "time_scale": 40}
        ).json()["id"]
        c.post(f"/api/sessions/{sid}/start", headers=inst)
        c.post(
            f"/api/sessions/{sid}/join",
            headers=c.h["op"],
            json={"position": "vehicle_operator", "uav_id": 1},
        )
        for speed in (25, 35):
            c.post(
                f"/api/sessions/{sid}/uavs/1/steer", headers=c.h["op"], json={"speed_mps": speed}
            )
        r = c.post(
            f"/api/sessions/{sid}/inject",
            headers=inst,
            json={"kind": "target", "lon_deg": 69.18, "lat_deg": 34.54},
        )
        assert r.status_code == 200, r.text
        deadline = time.monotonic() + 20
        while c.get(f"/api/sessions/{sid}", headers=inst).json()["sim_time_s"] < 60:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        c.post(f"/api/sessions/{sid}/stop", headers=inst)
        c.sid, c.data = sid, data
        yield c


def test_timeline_and_frames_tailored_by_role(recorded):
    c, sid = recorded, recorded.sid
    r = c.get(f"/api/sessions/{sid}/recording", headers=c.h["plan"])
    assert r.status_code == 200, r.text
    meta = r.json()
    assert meta["scenario"] == "crossing" and not meta["live"]
    assert meta["span_s"][0] == 0.0 and meta["span_s"][1] >= 60 and meta["frames"] >= 120
    assert {"state", "join", "command"} <= {e["kind"] for e in meta["events"]}
    assert "inject" not in {e["kind"] for e in meta["events"]}  # ground truth: not for planners
    inst = c.get(f"/api/sessions/{sid}/recording", headers=c.h["instructor"]).json()
    assert "inject" in {e["kind"] for e in inst["events"]}
    url = f"/api/sessions/{sid}/recording/frame"
    inst = c.get(url, headers=c.h["instructor"], params={"t_s": 30.2}).json()
    watch = c.get(url, headers=c.h["watch"], params={"t_s": 30.2}).json()
    plan = c.get(url, headers=c.h["plan"], params={"t_s": 30.2}).json()
    assert inst["replay"]["frame_t_s"] == 30.0  # the last frame at or before 30.2
    assert "truth" in inst and "truth" not in watch and "truth" not in plan
    assert any("payload" in u for u in watch["uavs"])
    assert not any("payload" in u for u in plan["uavs"])
    assert c.get(url, params={"t_s": 1}).status_code == 401
    assert c.get("/api/sessions/999/recording", headers=c.h["plan"]).status_code == 404


def test_replay_clock_plays_seeks_and_runs_backwards(recorded):
    c, sid = recorded, recorded.sid
    token = c.h["watch"]["Authorization"].split()[1]
    with c.websocket_connect(f"/api/sessions/{sid}/replay?token={token}&t_s=10") as ws:
        first = ws.receive_json()
        assert first["replay"]["t_s"] == 10.0 and not first["replay"]["playing"]
        ws.send_json({"cmd": "speed", "speed": 20})
        ws.send_json({"cmd": "play"})
        ts = [ws.receive_json()["replay"]["t_s"] for _ in range(8)]
        assert ts[-1] > ts[0] + 5  # ~2 s of sim per 100 ms frame at 20×
        ws.send_json({"cmd": "speed", "speed": -20})
        back = [ws.receive_json()["replay"]["t_s"] for _ in range(6)]
        assert back[-1] < back[1]  # backwards
        ws.send_json({"cmd": "pause"})
        ws.send_json({"cmd": "seek", "t_s": 42.7})
        frames = [ws.receive_json() for _ in range(4)]
        assert frames[-1]["replay"]["t_s"] == 42.7 and frames[-1]["replay"]["frame_t_s"] == 42.5
        assert frames[-1]["replay"]["t_s"] == frames[-2]["replay"]["t_s"]  # paused
        ws.send_json({"cmd": "speed", "speed": 1000})
        for _ in range(5):
            msg = ws.receive_json()
            if msg["type"] == "error":
                break
        assert msg["type"] == "error" and "speed" in msg["reason"]
        # garbage on the wire: an error each, the clock unharmed, the stream goes on
        for junk in ("[1]", "not json", '{"cmd": "seek", "t_s": NaN}', '{"cmd": "seek"}'):
            ws.send_text(junk)
            for _ in range(5):
                msg = ws.receive_json()
                if msg["type"] == "error":
                    break
            assert msg["type"] == "error" and msg["reason"], junk
        after = ws.receive_json()
        assert after["type"] != "error" and after["replay"]["t_s"] == 42.7


def test_bookmarks_review_and_exports(recorded):
    c, sid = recorded, recorded.sid
    inst = c.h["instructor"]
    r = c.post(f"/api/sessions/{sid}/bookmarks", headers=inst, json={"t_s": 33, "label": "turn"})
    assert r.status_code == 201 and r.json()["kind"] == "bookmark"
    far = {"t_s": 1e308, "label": "far"}
    r = c.post(f"/api/sessions/{sid}/bookmarks", headers=inst, json=far)
    assert r.status_code == 422 and "outside the recording" in r.text
    assert (
        c.post(
            f"/api/sessions/{sid}/bookmarks", headers=c.h["watch"], json={"t_s": 1, "label": "x"}
        ).status_code
        == 403
    )
    review = c.get(f"/api/sessions/{sid}/recording/aar", headers=inst).json()
    assert review["bookmarks"][0]["data"]["label"] == "turn"
    assert 0 < review["coverage"]["final"] <= 1
    assert review["separation"]["overall_min_m"] > 0
    op = review["trainees"]["op"]
    assert op["commands"] == 2 and op["accepted"] == 2
    assert 0 < op["latency_s"]["median"] < 3 and op["seat_time_s"] > 50
    assert op["by_type"] == {"SteeringCommand": 2}
    assert c.get(f"/api/sessions/{sid}/recording/aar", headers=c.h["plan"]).status_code == 403
    page = c.get(f"/api/sessions/{sid}/recording/aar.html", headers=inst)
    assert page.status_code == 200 and "<img" in page.text and "op" in page.text
    assert "None" not in page.text  # a missing figure says why (e.g. no formation flown)
    if review["formation"]["final_rms_m"] is None:
        assert "— (no formation flown)" in page.text
    csv = c.get(f"/api/sessions/{sid}/recording/tracks.csv", headers=inst).text.splitlines()
    frames = c.get(f"/api/sessions/{sid}/recording", headers=inst).json()["frames"]
    assert len(csv) - 1 == frames * len(review["planner_fallbacks"])
    assert csv[0].startswith("t_s,uav,lon_deg,lat_deg")
    kml = c.get(f"/api/sessions/{sid}/recording/tracks.kml", headers=inst).text
    root = etree.fromstring(kml.encode(), etree.XMLParser(resolve_entities=False))
    marks = root.findall(".//{http://www.opengis.net/kml/2.2}Placemark")
    assert len(marks) == len(review["planner_fallbacks"])


def test_recordings_outlive_the_server(recorded):
    with TestClient(create_app(_settings(recorded.data))) as c2:
        pw = recorded.h["instructor"]
        r = c2.get(f"/api/sessions/{recorded.sid}/recording", headers=pw)
        assert r.status_code == 200 and r.json()["frames"] >= 120

"""Operator alerts through the real app: a pop-up obstacle on a UAV's course raises an obstacle
alert on the live picture, an operator acknowledges it, and the recording and the after-action
review keep which UAV, which obstacle, when, for how long and who acknowledged."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from portal_server import started_session
from uastb.portal.app import create_app
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.deps import PortalSettings
from uastb.portal.users_cli import add_user, bootstrap_instructor

USERS = {"op1": "vehicle_operator", "watcher": "observer"}


@pytest.fixture
def client(tmp_path: Path):
    settings = PortalSettings(
        data_dir=tmp_path, secret_key="k" * 32, throttle_base_delay_s=0.0, throttle_max_delay_s=0.0
    )
    pw = bootstrap_instructor(Database(tmp_path / DB_FILENAME))
    for name, role in USERS.items():
        add_user(tmp_path, name, role, f"pw-{name}-123")
    with TestClient(create_app(settings)) as c:
        c.pw = {"instructor": pw} | {n: f"pw-{n}-123" for n in USERS}
        yield c


def h(client, name):
    r = client.post("/api/auth/token", data={"username": name, "password": client.pw[name]})
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


def pictures(client, sid, headers, timeout_s=20.0):
    token = headers["Authorization"].split()[1]
    deadline = time.monotonic() + timeout_s
    with client.websocket_connect(f"/api/sessions/{sid}/live?token={token}&rate_hz=20") as ws:
        while time.monotonic() < deadline:
            yield ws.receive_json()
    raise AssertionError("the condition was not met in time")


def test_a_popup_obstacle_on_the_course_alerts_and_is_acknowledged(client):
    inst, op1 = h(client, "instructor"), h(client, "op1")
    with started_session(client, inst, time_scale=2.0) as sid:
        client.post(
            f"/api/sessions/{sid}/join",
            headers=op1,
            json={"position": "vehicle_operator", "uav_id": 1},
        )
        u1 = next(u for p in pictures(client, sid, op1) for u in p.get("uavs", []) if u["id"] == 1)
        ahead_m, b = 900.0, math.radians(u1["bearing_deg"])
        lat = u1["lat_deg"] + ahead_m * math.cos(b) / 111_320.0
        lon = u1["lon_deg"] + ahead_m * math.sin(b) / (111_320.0 * math.cos(math.radians(lat)))
        r = client.post(
            f"/api/sessions/{sid}/inject",
            headers=inst,
            json={"kind": "obstacle", "lon_deg": lon, "lat_deg": lat, "radius_m": 300},
        )
        assert r.status_code == 200, r.text
        pop = r.json()["id"]
        t0 = time.monotonic()
        alert = next(
            a
            for p in pictures(client, sid, op1)
            for a in p.get("alerts", [])
            if a["kind"] == "obstacle" and a["obstacle"] == pop
        )
        assert time.monotonic() - t0 < 2.0  # on the operator's picture within 2 s
        assert alert["uavs"] == [1] and alert["severity"] in ("caution", "warning")
        assert pop in alert["text"] and alert["acked_by"] is None
        url = f"/api/sessions/{sid}/alerts/{alert['id']}/ack"
        assert client.post(url, headers=h(client, "watcher")).status_code == 403  # no seat
        assert client.post(f"/api/sessions/{sid}/alerts/99999/ack", headers=op1).status_code == 404
        acked = client.post(url, headers=op1)
        if acked.status_code == 404:  # it ended already (the UAV turned away): still recorded
            pytest.fail(f"the alert ended within a second: {acked.json()}")
        assert acked.status_code == 200 and acked.json()["acked_by"] == "op1"
        listed = client.get(f"/api/sessions/{sid}/alerts", headers=op1).json()
        assert any(a["id"] == alert["id"] and a["acked_by"] == "op1" for a in listed)
    review = client.get(f"/api/sessions/{sid}/recording/aar", headers=inst).json()
    mine = [a for a in review["alerts"] if a["id"] == alert["id"]]
    assert mine and mine[0]["obstacle"] == pop and mine[0]["uavs"] == [1]
    assert mine[0]["acked_by"] == "op1" and mine[0]["duration_s"] >= 0
    html = client.get(f"/api/sessions/{sid}/recording/aar.html", headers=inst).text
    assert "Alerts (" in html and pop in html
    timeline = client.get(f"/api/sessions/{sid}/recording", headers=inst).json()["events"]
    assert {"alert", "alert_ack"} <= {e["kind"] for e in timeline}

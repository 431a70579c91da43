"""Attempts refused before they reach a UAV — by the portal (403 another UAV's seat, 422 a speed
outside the envelope or a malformed body) or by the page's own checks — are recorded, so the
timeline and the after-action review count them per trainee."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from portal_server import started_session
from uastb.portal.app import create_app
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.deps import PortalSettings
from uastb.portal.users_cli import add_user, bootstrap_instructor


@pytest.fixture
def client(tmp_path: Path):
    settings = PortalSettings(
        data_dir=tmp_path, secret_key="k" * 32, throttle_base_delay_s=0.0, throttle_max_delay_s=0.0
    )
    pw = bootstrap_instructor(Database(tmp_path / DB_FILENAME))
    add_user(tmp_path, "op1", "vehicle_operator", "pw-op1-123")
    add_user(tmp_path, "eve", "observer", "pw-eve-123")
    with TestClient(create_app(settings)) as c:
        c.pw = {"instructor": pw, "op1": "pw-op1-123", "eve": "pw-eve-123"}
        yield c


def h(client, name):
    r = client.post("/api/auth/token", data={"username": name, "password": client.pw[name]})
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


def test_refused_attempts_reach_the_timeline_and_the_review(client):
    inst, op1 = h(client, "instructor"), h(client, "op1")
    with started_session(client, inst) as sid:
        base = f"/api/sessions/{sid}"
        seat = {"position": "vehicle_operator", "uav_id": 1}
        assert client.post(f"{base}/join", headers=op1, json=seat).status_code == 200
        assert (
            client.post(f"{base}/uavs/2/steer", headers=op1, json={"speed_mps": 25}).status_code
            == 403
        )
        assert (
            client.post(f"{base}/uavs/1/steer", headers=op1, json={"speed_mps": 999}).status_code
            == 422
        )
        bad = client.post(f"{base}/uavs/1/steer", headers=op1, json={"heading_deg": "north"})
        assert bad.status_code == 422
        ok = client.post(f"{base}/uavs/1/steer", headers=op1, json={"speed_mps": 25})
        assert ok.status_code == 200
        page = {"what": "heading 400", "reason": "a heading is 0–359°", "uav": 1}
        assert client.post(f"{base}/refusals", headers=op1, json=page).status_code == 204
        eve = h(client, "eve")
        assert client.post(f"{base}/refusals", headers=eve, json=page).status_code == 403  # no seat
        assert client.post(f"{base}/refusals", headers=op1, json={"what": ""}).status_code == 422
    events = client.get(f"/api/sessions/{sid}/recording", headers=inst).json()["events"]
    refused = [e for e in events if e["kind"] == "refused" and e["actor"] == "op1"]
    got = [(e["data"]["what"], e["data"].get("status"), e["data"]["via"]) for e in refused]
    assert ("steer", 403, "portal") in got and got.count(("steer", 422, "portal")) == 2
    assert ("heading 400", None, "page") in got
    assert ("page_refusal", 422, "portal") in got  # an empty page refusal is itself refused
    steer_403 = next(e for e in refused if e["data"].get("status") == 403)
    assert steer_403["data"]["uav"] == 2 and "held by nobody" in steer_403["data"]["reason"]
    # eve, with no seat, may not report refusals: that attempt is itself a refusal of hers
    eves = [e["data"] for e in events if e["kind"] == "refused" and e["actor"] == "eve"]
    assert [(d["what"], d["status"]) for d in eves] == [("page_refusal", 403)]
    review = client.get(f"/api/sessions/{sid}/recording/aar", headers=inst).json()
    me = review["trainees"]["op1"]
    assert me["refused"] >= 5 and me["accepted"] >= 1
    assert {a["what"] for a in me["attempts_refused"]} >= {"steer", "heading 400"}

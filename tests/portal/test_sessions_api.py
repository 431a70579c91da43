"""Training sessions through the real app: create with initial parameters, run paced in real time
× scale, pause/resume/stop, positions by role, role-tailored live picture over a websocket,
several sessions at once, and refusals (403 with a reason, 409 for illegal transitions)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from portal_server import started_session
from uastb.portal.app import create_app
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.deps import PortalSettings
from uastb.portal.users_cli import add_user, bootstrap_instructor

ROLES = ["mission_commander", "vehicle_operator", "sensor_operator", "observer", "planner"]


@pytest.fixture
def client(tmp_path: Path):
    settings = PortalSettings(
        data_dir=tmp_path, secret_key="k" * 32, throttle_base_delay_s=0.0, throttle_max_delay_s=0.0
    )
    password = bootstrap_instructor(Database(tmp_path / DB_FILENAME))
    for role in ROLES:
        add_user(tmp_path, role.replace("_", ""), role, f"pw-{role}-12345")
    with TestClient(create_app(settings)) as c:
        c.passwords = {"instructor": password} | {
            r.replace("_", ""): f"pw-{r}-12345" for r in ROLES
        }
        yield c


def auth(client, name: str) -> dict:
    r = client.post("/api/auth/token", data={"username": name, "password": client.passwords[name]})
    assert r.status_code == 200, r.text
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


def wait_until(pred, timeout_s=10.0):
    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout_s, "condition not met in time"
        time.sleep(0.05)


def test_session_life_cycle_and_pacing(client):
    h = auth(client, "instructor")
    r = client.post(
        "/api/sessions",
        headers=h,
        json={"scenario": "crossing", "n_uavs": 3, "cruise_mps": 28, "time_scale": 50},
    )
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert r.json()["uavs"] == [1, 2, 3] and r.json()["state"] == "created"
    assert client.post(f"/api/sessions/{sid}/pause", headers=h).status_code == 409  # not running
    assert client.post(f"/api/sessions/{sid}/start", headers=h).json()["state"] == "running"
    t0 = time.monotonic()
    wait_until(lambda: client.get(f"/api/sessions/{sid}", headers=h).json()["sim_time_s"] > 20)
    elapsed = time.monotonic() - t0
    assert elapsed > 0.2  # paced: 20 sim s at 50x take ≥ 0.4 s of wall time
    paused = client.post(f"/api/sessions/{sid}/pause", headers=h).json()
    t_paused = paused["sim_time_s"]
    time.sleep(0.4)
    assert client.get(f"/api/sessions/{sid}", headers=h).json()["sim_time_s"] <= t_paused + 0.5
    client.put(f"/api/sessions/{sid}/time_scale", headers=h, json={"time_scale": 200})
    assert client.post(f"/api/sessions/{sid}/resume", headers=h).json()["time_scale"] == 200
    wait_until(
        lambda: client.get(f"/api/sessions/{sid}", headers=h).json()["sim_time_s"] > t_paused + 20
    )
    assert client.post(f"/api/sessions/{sid}/stop", headers=h).json()["state"] == "stopped"
    assert client.post(f"/api/sessions/{sid}/resume", headers=h).status_code == 409


def test_trainees_create_practice_sessions_only_and_control_only_their_own(client):
    op, obs, inst = (
        auth(client, "vehicleoperator"),
        auth(client, "observer"),
        auth(client, "instructor"),
    )
    r = client.post("/api/sessions", headers=op, json={"scenario": "crossing"})
    assert r.status_code == 403 and "practice" in r.json()["detail"]["reason"]
    r = client.post("/api/sessions", headers=obs, json={"scenario": "crossing", "practice": True})
    assert r.status_code == 403 and r.json()["detail"]["reason"]
    own = client.post(
        "/api/sessions",
        headers=op,
        json={"scenario": "crossing", "practice": True, "time_scale": 100},
    ).json()["id"]
    other = client.post("/api/sessions", headers=inst, json={"scenario": "crossing"}).json()["id"]
    assert client.post(f"/api/sessions/{own}/start", headers=op).status_code == 200
    refused = client.post(f"/api/sessions/{other}/start", headers=op)
    assert refused.status_code == 403 and refused.json()["detail"]["reason"]
    assert client.get(f"/api/sessions/{other}", headers=op).json()["state"] == "created"
    client.post(f"/api/sessions/{own}/stop", headers=op)


def test_positions_follow_the_role_table(client):
    inst = auth(client, "instructor")
    sid = client.post("/api/sessions", headers=inst, json={"scenario": "crossing"}).json()["id"]
    op, sens, plan = (
        auth(client, "vehicleoperator"),
        auth(client, "sensoroperator"),
        auth(client, "planner"),
    )
    ok = client.post(
        f"/api/sessions/{sid}/join", headers=op, json={"position": "vehicle_operator", "uav_id": 2}
    )
    assert ok.status_code == 200 and ok.json()["position"] == "vehicle_operator:2"
    taken = client.post(
        f"/api/sessions/{sid}/join",
        headers=inst,
        json={"position": "vehicle_operator", "uav_id": 2},
    )
    assert taken.status_code == 409 and "taken" in taken.json()["detail"]["reason"]
    bad = client.post(
        f"/api/sessions/{sid}/join",
        headers=sens,
        json={"position": "vehicle_operator", "uav_id": 1},
    )
    assert bad.status_code == 403
    assert (
        client.post(
            f"/api/sessions/{sid}/join",
            headers=sens,
            json={"position": "sensor_operator", "uav_id": 2},
        ).status_code
        == 200
    )
    assert (
        client.post(
            f"/api/sessions/{sid}/join", headers=plan, json={"position": "observer"}
        ).status_code
        == 403
    )
    assert (
        client.post(
            f"/api/sessions/{sid}/join", headers=plan, json={"position": "planner"}
        ).status_code
        == 200
    )
    nouav = client.post(
        f"/api/sessions/{sid}/join", headers=op, json={"position": "vehicle_operator", "uav_id": 9}
    )
    assert nouav.status_code == 409


def test_live_picture_is_tailored_by_role_and_needs_credentials(client):
    inst = auth(client, "instructor")
    sid = client.post(
        "/api/sessions", headers=inst, json={"scenario": "crossing", "time_scale": 50}
    ).json()["id"]
    client.post(f"/api/sessions/{sid}/start", headers=inst)
    token = inst["Authorization"].split()[1]
    with client.websocket_connect(f"/api/sessions/{sid}/live?token={token}&rate_hz=10") as ws:
        first = ws.receive_json()
        assert first["type"] == "picture" and first["session"]["id"] == sid
        for _ in range(30):
            pic = ws.receive_json()
            if pic.get("uavs"):
                break
        assert {u["id"] for u in pic["uavs"]} == {1, 2, 3, 4}
        assert all(69.0 < u["lon_deg"] < 69.4 and u["link_age_s"] >= 0 for u in pic["uavs"])
        assert all(0 < u["health"]["link_quality"] <= 1 for u in pic["uavs"])
        assert all("route" in u or "loiter" in u for u in pic["uavs"])  # what the GCS assigned
        assert "truth" in pic  # instructors see ground truth beside the GCS picture
    planner = auth(client, "planner")
    ptoken = planner["Authorization"].split()[1]
    with pytest.raises(WebSocketDisconnect) as refused:  # a trainee watches from a seat
        with client.websocket_connect(f"/api/sessions/{sid}/live?token={ptoken}") as ws:
            ws.receive_json()
    assert refused.value.code == 4403 and "join it first" in refused.value.reason
    client.post(f"/api/sessions/{sid}/join", headers=planner, json={"position": "planner"})
    with client.websocket_connect(f"/api/sessions/{sid}/live?token={ptoken}") as ws:
        pic = ws.receive_json()
        assert "truth" not in pic
    with pytest.raises(WebSocketDisconnect) as refused:
        with client.websocket_connect(f"/api/sessions/{sid}/live") as ws:
            ws.receive_json()
    assert refused.value.code == 4401
    client.post(f"/api/sessions/{sid}/stop", headers=inst)


def test_several_sessions_run_at_once_isolated(client):
    h = auth(client, "instructor")
    ids = [
        client.post(
            "/api/sessions",
            headers=h,
            json={"scenario": "crossing", "time_scale": 100, "n_uavs": n},
        ).json()["id"]
        for n in (2, 4)
    ]
    for sid in ids:
        client.post(f"/api/sessions/{sid}/start", headers=h)
    wait_until(
        lambda: all(
            client.get(f"/api/sessions/{s}", headers=h).json()["sim_time_s"] > 10 for s in ids
        )
    )
    a, b = (client.get(f"/api/sessions/{s}", headers=h).json() for s in ids)
    assert a["uavs"] == [1, 2] and b["uavs"] == [1, 2, 3, 4]
    for sid in ids:
        client.post(f"/api/sessions/{sid}/stop", headers=h)


def test_bad_parameters_are_refused_clearly(client):
    h = auth(client, "instructor")
    r = client.post("/api/sessions", headers=h, json={"scenario": "nowhere"})
    assert r.status_code == 422 and "no scenario" in r.json()["detail"]["reason"]
    r = client.post("/api/sessions", headers=h, json={"scenario": "kabul", "n_uavs": 9})
    assert r.status_code == 422 and "n_uavs" in r.json()["detail"]["reason"]
    assert client.get("/api/sessions").status_code == 401


def test_restart_keeps_users_and_session_records(tmp_path: Path):
    settings = PortalSettings(
        data_dir=tmp_path, secret_key="k" * 32, throttle_base_delay_s=0.0, throttle_max_delay_s=0.0
    )
    pw = bootstrap_instructor(Database(tmp_path / DB_FILENAME))
    with TestClient(create_app(settings)) as c:
        c.passwords = {"instructor": pw}
        h = auth(c, "instructor")
        sid = c.post(
            "/api/sessions", headers=h, json={"scenario": "crossing", "time_scale": 50}
        ).json()["id"]
        c.post(f"/api/sessions/{sid}/start", headers=h)
        c.post(
            "/api/users",
            headers=h,
            json={"name": "newbie", "role": "observer", "password": "pw-newbie-123"},
        )
    # the server went down with the session running; a new one starts on the same data dir
    with TestClient(create_app(settings)) as c:
        c.passwords = {"instructor": pw, "newbie": "pw-newbie-123"}
        h = auth(c, "instructor")
        assert auth(c, "newbie")  # the account survived
        history = c.get("/api/sessions/history", headers=h).json()
        assert [(r["id"], r["scenario"], r["state"]) for r in history] == [
            (sid, "crossing", "interrupted")
        ]
        assert history[0]["params"]["time_scale"] == 50
        nxt = c.post("/api/sessions", headers=h, json={"scenario": "crossing"}).json()["id"]
        assert nxt == sid + 1


def test_session_over_its_own_managed_prosody(client):
    import os

    from uastb.comms.prosody import prosody_available

    if not prosody_available():
        if os.environ.get("CI"):
            pytest.fail("Prosody is not installed; CI must install it", pytrace=False)
        pytest.skip("Prosody is not installed")
    h = auth(client, "instructor")
    sid = client.post(
        "/api/sessions",
        headers=h,
        json={"scenario": "crossing", "transport": "xmpp", "time_scale": 50},
    ).json()["id"]
    assert client.post(f"/api/sessions/{sid}/start", headers=h).json()["transport"] == "xmpp"
    wait_until(lambda: client.get(f"/api/sessions/{sid}", headers=h).json()["sim_time_s"] > 10)
    r = client.post(f"/api/sessions/{sid}/uavs/1/mode", headers=h, json={"mode": "loiter"})
    assert r.json()[0]["result"] == "accepted"  # a #42 over XMPP, its #17000 back
    sess = client.app.state.sessions.get(sid)
    server = sess.mission.info["prosody"]
    assert server.running
    client.post(f"/api/sessions/{sid}/stop", headers=h)
    assert not server.running  # the session's own Prosody went with it


def test_gcs_link_settings_are_session_parameters(client):
    h = auth(client, "instructor")
    r = client.post(
        "/api/sessions",
        headers=h,
        json={
            "scenario": "crossing",
            "telemetry_rate_hz": 2,
            "link_latency_s": 0.5,
            "link_loss": 0.2,
            "time_scale": 50,
        },
    )
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    client.post(f"/api/sessions/{sid}/start", headers=h)
    sess = client.app.state.sessions.get(sid)
    assert sess.scenario.sim.state_rate_hz == 2.0
    links = sess.mission.sim.links
    assert (links.latency_s, links.loss) == (0.5, 0.2)
    wait_until(lambda: client.get(f"/api/sessions/{sid}", headers=h).json()["sim_time_s"] > 20)
    assert links.dropped > 0  # telemetry is being lost as configured
    client.post(f"/api/sessions/{sid}/stop", headers=h)
    bad = client.post("/api/sessions", headers=h, json={"scenario": "crossing", "link_loss": 1.5})
    assert bad.status_code == 422


def test_worlds_tick_on_the_simulation_thread_and_the_scene_is_served(client):
    import threading

    h = auth(client, "instructor")
    sid = client.post("/api/sessions", headers=h, json={"scenario": "crossing"}).json()["id"]
    client.post(f"/api/sessions/{sid}/start", headers=h)
    sim = client.app.state.sessions.get(sid).mission.sim
    threads: set[str] = set()
    act = sim.act

    def recording_act() -> None:
        threads.add(threading.current_thread().name)
        act()

    sim.act = recording_act
    wait_until(lambda: threads)
    assert threads == {"simulation"}  # not the thread serving HTTP and websockets
    scene = client.get(f"/api/sessions/{sid}/scene", headers=auth(client, "planner"))
    assert scene.status_code == 200
    assert scene.json()["name"] == "crossing" and len(scene.json()["area"]) >= 3
    assert client.get(f"/api/sessions/{sid}/scene").status_code == 401
    client.post(f"/api/sessions/{sid}/stop", headers=h)


def test_cross_site_websocket_with_the_cookie_is_refused(client):
    h = auth(client, "instructor")
    sid = client.post("/api/sessions", headers=h, json={"scenario": "crossing"}).json()["id"]
    r = client.post(
        "/api/auth/login", json={"name": "observer", "password": client.passwords["observer"]}
    )
    assert r.status_code == 200  # the client now holds the session cookie
    assert client.post(f"/api/sessions/{sid}/join", json={"position": "observer"}).is_success
    with pytest.raises(WebSocketDisconnect) as refused:
        with client.websocket_connect(
            f"/api/sessions/{sid}/live", headers={"Origin": "http://evil.example"}
        ) as ws:
            ws.receive_json()
    assert refused.value.code == 4401  # cross-site websocket hijacking refused
    with client.websocket_connect(
        f"/api/sessions/{sid}/live", headers={"Origin": "http://testserver"}
    ) as ws:
        assert ws.receive_json()["type"] == "picture"


@pytest.fixture
def running(client):
    """A started crossing session at 20× (its id, the instructor's headers); stopped after."""
    inst = auth(client, "instructor")
    with started_session(client, inst) as sid:
        yield sid, inst


def _closed(ws, timeout_s: float = 10.0) -> WebSocketDisconnect:
    """Read the stream until the server closes it (within ``timeout_s``); the close."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        try:
            ws.receive_text()
        except WebSocketDisconnect as closed:
            return closed
    raise AssertionError("the stream stayed open")


def test_a_trainee_who_leaves_the_seat_loses_the_live_stream(client, running):
    sid, inst = running
    obs = auth(client, "observer")
    token = obs["Authorization"].split()[1]
    client.post(f"/api/sessions/{sid}/join", headers=obs, json={"position": "observer"})
    with client.websocket_connect(f"/api/sessions/{sid}/live?token={token}&rate_hz=10") as ws:
        ws.receive_json()
        t0 = time.monotonic()
        assert client.post(f"/api/sessions/{sid}/leave", headers=obs).status_code == 200
        closed = _closed(ws)
        assert closed.code == 4403 and "no longer holds a seat" in closed.reason
        assert time.monotonic() - t0 < 5.0  # the 2 s re-check
    # the instructor's own stream (no seat needed) stays open meanwhile
    itoken = inst["Authorization"].split()[1]
    with client.websocket_connect(f"/api/sessions/{sid}/live?token={itoken}&rate_hz=10") as ws:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3.0:
            assert ws.receive_json()["type"] == "picture"


def test_a_password_changed_in_another_process_ends_the_open_streams(client, running, tmp_path):
    """`uastb users passwd` writes the database from another process: the portal cannot be told,
    so it looks the open sockets' credentials up again (every 2 s) and ends theirs."""
    from uastb.portal.users_cli import set_password

    sid, _ = running
    mc = auth(client, "missioncommander")
    token = mc["Authorization"].split()[1]
    with client.websocket_connect(f"/api/sessions/{sid}/live?token={token}&rate_hz=10") as ws:
        ws.receive_json()
        set_password(tmp_path, "missioncommander", "a-new-password-123")
        closed = _closed(ws)
        assert closed.code == 4401 and "sign-in ended" in closed.reason
    assert client.get("/api/auth/me", headers=mc).status_code == 401

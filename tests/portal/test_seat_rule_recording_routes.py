"""Issue 14, item 5 (in part), through the real app on a real SQLite file: while a session runs,
its recording (timeline, frames, replay websocket) follows the live stream's seat rule; route
uploads to a session need a seat in it and stay within caps per user and per session (429 for
a count, 413 for bytes, the limit named); the replay of an ended session is unchanged."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from uastb.portal.app import create_app
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.deps import PortalSettings
from uastb.portal.users_cli import add_user, bootstrap_instructor

ROOT = Path(__file__).resolve().parents[2]
ROUTE_A = (ROOT / "xml_routes" / "kabul_route_a.xml").read_bytes()
USERS = {"op1": "vehicle_operator", "op2": "vehicle_operator", "op3": "vehicle_operator"}
USERS |= {"plan": "planner"}
XML = {"Content-Type": "application/xml"}
FAST = {"argon2_time_cost": 1, "argon2_memory_kib": 1024, "argon2_parallelism": 1}


def _login(c, name, pw):
    r = c.post("/api/auth/token", data={"username": name, "password": pw})
    assert r.status_code == 200, r.text
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


def _route(name: str) -> bytes:
    return ROUTE_A.replace(b'name="Kabul route A"', f'name="{name}"'.encode())


def _wait_frames(c, sid, h, n=1):
    deadline = time.monotonic() + 20
    while c.get(f"/api/sessions/{sid}/recording", headers=h).json().get("frames", 0) < n:
        r = c.get(f"/api/sessions/{sid}/recording", headers=h)
        assert time.monotonic() < deadline, r.text
        time.sleep(0.05)


@pytest.fixture(scope="module")
def portal(tmp_path_factory):
    """A running kabul session (op1 and op3 seated, op2 and plan not) and one ended session."""
    data = tmp_path_factory.mktemp("seat-rule")
    settings = PortalSettings(
        data_dir=data,
        secret_key="k" * 32,
        throttle_base_delay_s=0.0,
        throttle_max_delay_s=0.0,
        **FAST,
    )
    hasher = settings.hasher()
    pw = bootstrap_instructor(Database(data / DB_FILENAME), hasher)
    for name, role in USERS.items():
        add_user(data, name, role, f"pw-{name}-12345", hasher)
    with TestClient(create_app(settings)) as c:
        c.h = {"inst": _login(c, "instructor", pw)} | {
            n: _login(c, n, f"pw-{n}-12345") for n in USERS
        }
        inst = c.h["inst"]
        body = {"scenario": "kabul", "time_scale": 20}
        ended = c.post("/api/sessions", headers=inst, json=body).json()["id"]
        c.post(f"/api/sessions/{ended}/start", headers=inst)
        _wait_frames(c, ended, inst, 3)
        c.post(f"/api/sessions/{ended}/stop", headers=inst)
        sid = c.post("/api/sessions", headers=inst, json=body).json()["id"]
        assert c.post(f"/api/sessions/{sid}/start", headers=inst).status_code == 200
        for name, uav in (("op1", 1), ("op3", 2)):
            seat = {"position": "vehicle_operator", "uav_id": uav}
            r = c.post(f"/api/sessions/{sid}/join", headers=c.h[name], json=seat)
            assert r.status_code == 200, r.text
        _wait_frames(c, sid, inst)
        c.sid, c.ended, c.settings = sid, ended, settings
        yield c


def _token(h: dict) -> str:
    return h["Authorization"].split()[1]


def _replay_close_code(c, sid, h) -> int | None:
    """The close code of the replay websocket, or None when it streams a frame."""
    try:
        with c.websocket_connect(f"/api/sessions/{sid}/replay?token={_token(h)}") as ws:
            ws.receive_json()
            return None
    except WebSocketDisconnect as exc:
        return exc.code


def test_not_seated_is_refused_the_running_sessions_recording(portal):
    c, sid = portal, portal.sid
    for who in ("op2", "plan"):
        for url in (f"/api/sessions/{sid}/recording", f"/api/sessions/{sid}/recording/frame"):
            r = c.get(url, headers=c.h[who], params={"t_s": 1e9} if "frame" in url else None)
            assert r.status_code == 403, (who, url, r.text)
            assert f"{who} holds no seat in session {sid}" in r.json()["detail"]["reason"]
        assert _replay_close_code(c, sid, c.h[who]) == 4403
    with pytest.raises(WebSocketDisconnect) as live:  # the live stream says the same
        with c.websocket_connect(f"/api/sessions/{sid}/live?token={_token(c.h['op2'])}") as ws:
            ws.receive_json()
    assert live.value.code == 4403


def test_seated_and_commanders_get_the_running_sessions_recording(portal):
    c, sid = portal, portal.sid
    for who in ("op1", "inst"):
        meta = c.get(f"/api/sessions/{sid}/recording", headers=c.h[who])
        assert meta.status_code == 200 and meta.json()["live"], meta.text
        frame = c.get(f"/api/sessions/{sid}/recording/frame?t_s=1e9", headers=c.h[who])
        assert frame.status_code == 200 and frame.json()["type"] == "picture"
        assert "uavs" in frame.json()
        assert _replay_close_code(c, sid, c.h[who]) is None


def test_the_replay_stream_ends_when_the_seat_is_given_up(portal):
    c, sid = portal, portal.sid
    h = c.h["op3"]
    with c.websocket_connect(f"/api/sessions/{sid}/replay?token={_token(h)}") as ws:
        ws.receive_json()
        assert c.post(f"/api/sessions/{sid}/leave", headers=h).status_code == 200
        deadline = time.monotonic() + 8
        with pytest.raises(WebSocketDisconnect) as gone:
            while time.monotonic() < deadline:
                ws.receive_json()
        assert gone.value.code == 4403
    seat = {"position": "vehicle_operator", "uav_id": 2}
    assert c.post(f"/api/sessions/{sid}/join", headers=h, json=seat).status_code == 200


def test_the_replay_of_an_ended_session_is_unchanged(portal):
    c, sid = portal, portal.ended
    for who in ("op2", "plan", "inst"):
        meta = c.get(f"/api/sessions/{sid}/recording", headers=c.h[who])
        assert meta.status_code == 200 and not meta.json()["live"], meta.text
        frame = c.get(f"/api/sessions/{sid}/recording/frame?t_s=1e9", headers=c.h[who])
        assert frame.status_code == 200 and frame.json()["type"] == "picture"
        assert _replay_close_code(c, sid, c.h[who]) is None
    assert c.get(f"/api/sessions/{sid}/recording/aar", headers=c.h["op2"]).status_code == 403


def _upload(c, who, name, sid=None):
    sid = sid or c.sid
    return c.post(f"/api/sessions/{sid}/routes", headers=c.h[who] | XML, content=_route(name))


def _stored(c) -> list[str]:
    return sorted(c.app.state.sessions.get(c.sid).routes or {})


def test_route_upload_needs_a_seat_in_the_session(portal):
    c = portal
    r = _upload(c, "op2", "not seated")
    assert r.status_code == 403, r.text
    assert "op2 holds no seat" in r.json()["detail"]["reason"]
    assert "not-seated" not in (getattr(c.app.state.sessions.get(c.sid), "routes", None) or {})
    assert _upload(c, "op2", "elsewhere", sid=c.ended).status_code == 403
    assert _upload(c, "op1", "seated one").status_code == 201
    assert _upload(c, "inst", "by the instructor").status_code == 201


def _caps(c, **caps) -> None:
    c.app.state.settings = c.settings.model_copy(update=caps)


def test_route_caps_per_user_and_per_session(portal):
    c = portal
    c.app.state.sessions.get(c.sid).routes = {}
    try:
        _caps(c, session_routes_per_user=2, session_routes_per_session=3)
        assert [_upload(c, "op1", f"a{i}").status_code for i in (1, 2)] == [201, 201]
        r = _upload(c, "op1", "a3")
        assert r.status_code == 429, r.text
        assert r.json()["detail"]["limit"] == "session_routes_per_user"
        assert r.json()["detail"]["max"] == 2 and "at most 2" in r.json()["detail"]["reason"]
        assert _upload(c, "op3", "b1").status_code == 201
        r = _upload(c, "op3", "b2")
        assert r.status_code == 429 and r.json()["detail"]["limit"] == "session_routes_per_session"
        assert _stored(c) == ["a1", "a2", "b1"]

        size = len(_route("c1"))
        mine = sum(len(_route(n)) for n in ("a1", "a2"))
        _caps(c, session_route_bytes_per_user=mine + size - 1)
        r = _upload(c, "op1", "c1")
        assert r.status_code == 413, r.text
        assert r.json()["detail"]["limit"] == "session_route_bytes_per_user"
        assert r.json()["detail"]["max"] == mine + size - 1
        _caps(c, session_route_bytes_per_user=mine + size)
        assert _upload(c, "op1", "c1").status_code == 201  # exactly at the limit

        total = sum(len(e["xml"]) for e in c.app.state.sessions.get(c.sid).routes.values())
        _caps(c, session_route_bytes_per_session=total + size - 1)
        r = _upload(c, "inst", "d1")
        assert r.status_code == 413
        assert r.json()["detail"]["limit"] == "session_route_bytes_per_session"
        assert _stored(c) == ["a1", "a2", "b1", "c1"]
    finally:
        c.app.state.settings = c.settings

"""Operator commands become STANAG messages from the GCS and come back acknowledged by the UAV;
per-UAV scoping of vehicle operators; swarm formation commands; handoff between operators."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from portal_server import started_session
from uastb.portal.app import create_app
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.deps import PortalSettings
from uastb.portal.users_cli import add_user, bootstrap_instructor

USERS = {
    "op1": "vehicle_operator",
    "op2": "vehicle_operator",
    "op3": "vehicle_operator",
    "watcher": "observer",
}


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


@pytest.fixture
def running(client):
    inst = h(client, "instructor")
    with started_session(client, inst) as sid:
        yield sid, inst


def uav(client, sid, headers, uid):
    token = headers["Authorization"].split()[1]
    with client.websocket_connect(f"/api/sessions/{sid}/live?token={token}&rate_hz=20") as ws:
        for _ in range(40):
            pic = ws.receive_json()
            found = [u for u in pic.get("uavs", []) if u["id"] == uid]
            if found:
                return found[0]
    raise AssertionError("no picture of the UAV")


def test_steering_is_acknowledged_and_flown(client, running):
    sid, inst = running
    r = client.post(
        f"/api/sessions/{sid}/uavs/1/steer", headers=inst, json={"heading_deg": 0, "speed_mps": 25}
    )
    assert r.status_code == 200, r.text
    assert r.json() == [
        {
            "uav": 1,
            "message": 43,
            "t_s": r.json()[0]["t_s"],
            "result": "accepted",
            "reason": None,
            "station": "gcs",
        }
    ]
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        u = uav(client, sid, inst, 1)
        if u["mode"] == "manual" and min(u["bearing_deg"], 360 - u["bearing_deg"]) < 3:
            break
        time.sleep(0.2)
    assert u["mode"] == "manual" and min(u["bearing_deg"], 360 - u["bearing_deg"]) < 3
    assert abs(u["speed_mps"] - 25) < 0.5
    # altitude: climbs at the climb rate (5 m/s) to what was steered, as reported in #4000
    start = u["alt_m"]
    r = client.post(f"/api/sessions/{sid}/uavs/1/steer", headers=inst, json={"altitude_m": 1100})
    assert r.json()[0]["result"] == "accepted"
    deadline = time.monotonic() + 15
    seen = [start]
    while time.monotonic() < deadline and seen[-1] < 1100:
        u = uav(client, sid, inst, 1)
        seen.append(u["alt_m"])
        time.sleep(0.2)
    assert seen[-1] == 1100 and start < 1100, seen
    assert any(start < a < 1100 for a in seen)  # climbed through, did not jump


def test_loiter_route_and_mode_commands(client, running):
    sid, inst = running
    r = client.post(
        f"/api/sessions/{sid}/uavs/2/loiter",
        headers=inst,
        json={"lon_deg": 69.184, "lat_deg": 34.54, "radius_m": 500},
    )
    assert r.json()[0]["result"] == "accepted" and r.json()[0]["message"] == 800
    r = client.post(
        f"/api/sessions/{sid}/uavs/3/route",
        headers=inst,
        json={"waypoints": [[69.17, 34.53], [69.19, 34.55]]},
    )
    assert r.json()[0]["result"] == "accepted"
    r = client.post(f"/api/sessions/{sid}/uavs/3/mode", headers=inst, json={"mode": "loiter"})
    assert r.json()[0] == r.json()[0] | {"message": 42, "result": "accepted"}
    r = client.post(
        f"/api/sessions/{sid}/formation",
        headers=inst,
        json={"waypoints": [[69.16, 34.53], [69.21, 34.535]]},
    )
    assert [a["result"] for a in r.json()] == ["accepted"] * 4
    gcs = client.app.state.sessions.get(sid).mission.sim.gcs  # the GCS flies it (beacons, slots)
    assert gcs.formation_command.route_id == "operator" and gcs._formation_task is not None
    assert (
        client.post(
            f"/api/sessions/{sid}/uavs/9/mode", headers=inst, json={"mode": "loiter"}
        ).status_code
        == 409
    )


def test_vehicle_operators_command_only_the_uav_they_hold(client, running):
    sid, _ = running
    op1, watcher = h(client, "op1"), h(client, "watcher")
    refused = client.post(f"/api/sessions/{sid}/uavs/2/steer", headers=op1, json={"speed_mps": 25})
    assert refused.status_code == 403 and "does not hold" in refused.json()["detail"]["reason"]
    client.post(
        f"/api/sessions/{sid}/join", headers=op1, json={"position": "vehicle_operator", "uav_id": 2}
    )
    ok = client.post(f"/api/sessions/{sid}/uavs/2/steer", headers=op1, json={"speed_mps": 25})
    assert ok.status_code == 200 and ok.json()[0]["result"] == "accepted"
    assert (
        client.post(
            f"/api/sessions/{sid}/uavs/3/steer", headers=op1, json={"speed_mps": 25}
        ).status_code
        == 403
    )
    obs = client.post(f"/api/sessions/{sid}/uavs/2/steer", headers=watcher, json={"speed_mps": 25})
    assert obs.status_code == 403 and obs.json()["detail"]["reason"]
    swarm = client.post(
        f"/api/sessions/{sid}/formation",
        headers=op1,
        json={"waypoints": [[69.16, 34.53], [69.21, 34.535]]},
    )
    assert swarm.status_code == 403


def test_handoff_between_operators(client, running):
    sid, inst = running
    op1, op2, op3 = h(client, "op1"), h(client, "op2"), h(client, "op3")
    first = client.post(
        f"/api/sessions/{sid}/uavs/2/handoff", headers=op1, json={"action": "request"}
    ).json()
    assert first["granted"] and first["position"] == "vehicle_operator:2"  # nobody held it
    p2 = client.post(f"/api/sessions/{sid}/uavs/2/handoff", headers=op2, json={"action": "request"})
    p3 = client.post(f"/api/sessions/{sid}/uavs/2/handoff", headers=op3, json={"action": "request"})
    assert not p2.json()["granted"] and p3.json()["pending"] == ["op2", "op3"]
    stolen = client.post(
        f"/api/sessions/{sid}/uavs/2/handoff", headers=op3, json={"action": "grant", "to": "op3"}
    )
    assert stolen.status_code == 403  # only the holder or an instructor grants
    g = client.post(
        f"/api/sessions/{sid}/uavs/2/handoff", headers=op1, json={"action": "grant", "to": "op2"}
    ).json()
    assert g["granted"] and g["previous"] == "op1" and g["pending"] == ["op3"]
    assert g["watching"] == "observer:op1"  # the giver sits on as an observer (page stays)
    positions = client.get(f"/api/sessions/{sid}", headers=op1).json()["positions"]
    assert positions["observer:op1"] == "op1" and positions["vehicle_operator:2"] == "op2"
    assert (
        client.post(
            f"/api/sessions/{sid}/uavs/2/steer", headers=op1, json={"speed_mps": 25}
        ).status_code
        == 403
    )  # op1 lost it
    assert (
        client.post(
            f"/api/sessions/{sid}/uavs/2/steer", headers=op2, json={"speed_mps": 25}
        ).status_code
        == 200
    )
    d = client.post(
        f"/api/sessions/{sid}/uavs/2/handoff", headers=inst, json={"action": "deny", "to": "op3"}
    ).json()
    assert d["denied"] == "op3" and d["pending"] == []


def test_unanswered_commands_say_why(client, running):
    """A lost UAV does not answer: "no_answer" with a reason; while paused: "pending" (it is
    answered on resume)."""
    sid, inst = running
    base = f"/api/sessions/{sid}"
    r = client.post(f"{base}/inject", headers=inst, json={"kind": "uav_lost", "uav": 4})
    assert r.status_code == 200, r.text
    (lost,) = client.post(f"{base}/uavs/4/steer", headers=inst, json={"speed_mps": 25}).json()
    assert lost["result"] == "no_answer" and "did not answer" in lost["reason"]
    assert client.post(f"{base}/pause", headers=inst).status_code == 200
    (held,) = client.post(f"{base}/uavs/1/steer", headers=inst, json={"speed_mps": 25}).json()
    assert held["result"] == "pending" and "paused" in held["reason"]
    assert client.post(f"{base}/resume", headers=inst).status_code == 200


def test_a_requester_seated_by_one_grant_cannot_be_granted_another_seat(client, running):
    """op3 queued for UAV 1 and UAV 2; both holders grant at once: the first seats op3 and
    withdraws the other request, so the second is refused and UAV 2 keeps its operator."""
    sid, _inst = running
    ops = {n: h(client, n) for n in ("op1", "op2", "op3")}
    base = f"/api/sessions/{sid}/uavs"
    for n, uav_id in (("op1", 1), ("op2", 2)):
        r = client.post(f"{base}/{uav_id}/handoff", headers=ops[n], json={"action": "request"})
        assert r.json()["granted"]
    for uav_id in (1, 2):
        r = client.post(f"{base}/{uav_id}/handoff", headers=ops["op3"], json={"action": "request"})
        assert r.json()["pending"] == ["op3"]
    grant = {"action": "grant", "to": "op3"}
    assert client.post(f"{base}/1/handoff", headers=ops["op1"], json=grant).json()["granted"]
    late = client.post(f"{base}/2/handoff", headers=ops["op2"], json=grant)
    assert late.status_code == 409 and "has not requested" in late.text
    positions = client.get(f"/api/sessions/{sid}", headers=ops["op1"]).json()["positions"]
    assert positions["vehicle_operator:1"] == "op3" and positions["vehicle_operator:2"] == "op2"


def test_a_disabled_or_demoted_account_leaves_its_seats(client, running):
    sid, inst = running
    base = f"/api/sessions/{sid}"
    for n, uav_id in (("op1", 1), ("op2", 2)):
        body = {"position": "vehicle_operator", "uav_id": uav_id}
        assert client.post(f"{base}/join", headers=h(client, n), json=body).status_code == 200
    assert client.patch("/api/users/op1", headers=inst, json={"disabled": True}).status_code == 200
    assert client.patch("/api/users/op2", headers=inst, json={"role": "planner"}).status_code == 200
    positions = client.get(base, headers=inst).json()["positions"]
    assert "vehicle_operator:1" not in positions and "vehicle_operator:2" not in positions
    u1 = uav(client, sid, inst, 1)
    assert u1["vehicle_holder"] != "op1"
    r = client.post(f"{base}/uavs/1/steer", headers=inst, json={"speed_mps": 25})
    assert r.json()[0]["result"] == "accepted"  # the instructor has the UAV again


def test_bad_numbers_and_points_off_the_map_are_refused_and_change_nothing(client, running):
    """NaN/Infinity (which JSON has not, but Python's parser takes), points outside the session's
    area or out of range, speeds outside the UAV's envelope: 422 with a reason, nothing sent, the
    picture stays valid JSON."""
    sid, inst = running
    base = f"/api/sessions/{sid}"
    raw = {"headers": inst | {"Content-Type": "application/json"}}
    for path, body in (
        ("/uavs/3/route", '{"waypoints": [[NaN, 34.5]]}'),
        ("/uavs/3/route", '{"waypoints": [[Infinity, 34.5]]}'),
        ("/uavs/3/steer", '{"heading_deg": NaN}'),
        ("/uavs/3/loiter", '{"lon_deg": 69.18, "lat_deg": NaN}'),
        ("/uavs/3/payload", '{"look_at": [69.18, -Infinity]}'),
        ("/inject", '{"kind": "wind", "east_mps": NaN}'),
    ):
        r = client.post(base + path, content=body, **raw)
        assert r.status_code == 422, (path, body, r.status_code, r.text)
        assert "finite number" in r.text, r.text  # and the NaN echoed back as a string
    bad = (
        ("/uavs/3/route", {"waypoints": [[500, 500]]}, "less than or equal to 180"),
        ("/uavs/3/route", {"waypoints": [[69.17, 34.53], [60.0, 34.5]]}, "waypoint 2 is outside"),
        ("/uavs/3/loiter", {"lon_deg": 60.0, "lat_deg": 34.5}, "loiter centre 1 is outside"),
        ("/formation", {"waypoints": [[69.16, 34.53], [60, 34]]}, "formation waypoint 2 is out"),
        ("/uavs/3/steer", {"speed_mps": 10}, "outside its limits"),
        ("/inject", {"kind": "target", "lon_deg": 10, "lat_deg": 10}, "km outside the search"),
        ("/inject", {"kind": "wind", "east_mps": 50, "north_mps": 50}, "at most 60 m/s"),
        ("/inject", {"kind": "obstacle", "lon_deg": -170, "lat_deg": 80}, "km outside"),
        ("/uavs/3/payload", {"look_at": [180, 89.9]}, "look-at point is"),
        # unknown fields are refused, not ignored (issue 14: this was answered "calm")
        ("/inject", {"kind": "wind", "speed_mps": 1e308}, "Extra inputs are not permitted"),
        ("/uavs/3/steer", {"heading_deg": 90, "uav": 1}, "Extra inputs are not permitted"),
    )
    for path, body, reason in bad:
        r = client.post(base + path, headers=inst, json=body)
        assert r.status_code == 422 and reason in r.text, (path, r.text)
    me = uav(client, sid, inst, 3)  # the picture still parses, with no route of those
    assert all(abs(lon) <= 180 for lon, _lat in me.get("route", []))
    r = client.post(base + "/uavs/3/steer", headers=inst, json={"speed_mps": 25})
    assert r.status_code == 200 and r.json()[0]["result"] == "accepted"


def test_commands_need_a_running_session(client):
    inst = h(client, "instructor")
    sid = client.post("/api/sessions", headers=inst, json={"scenario": "crossing"}).json()["id"]
    r = client.post(f"/api/sessions/{sid}/uavs/1/steer", headers=inst, json={"speed_mps": 25})
    assert r.status_code == 409 and "start it first" in r.json()["detail"]["reason"]
    assert client.post(f"/api/sessions/{sid}/stop", headers=inst).status_code == 200
    r = client.post(f"/api/sessions/{sid}/uavs/1/steer", headers=inst, json={"speed_mps": 25})
    reason = r.json()["detail"]["reason"]
    assert r.status_code == 409 and "has ended" in reason and "start it first" not in reason


def test_payload_steering_scoped_to_the_sensor_operator_and_hidden_from_planners(client, running):
    sid, _ = running
    add_user(client.app.state.settings.data_dir, "eye", "sensor_operator", "pw-eye-12345")
    add_user(client.app.state.settings.data_dir, "map", "planner", "pw-map-12345")
    client.pw |= {"eye": "pw-eye-12345", "map": "pw-map-12345"}
    eye, op1, plan = h(client, "eye"), h(client, "op1"), h(client, "map")
    body = {"azimuth_deg": 90, "elevation_deg": -45, "hfov_deg": 20}
    refused = client.post(f"/api/sessions/{sid}/uavs/2/payload", headers=eye, json=body)
    assert refused.status_code == 403 and "sensor-operator" in refused.json()["detail"]["reason"]
    client.post(
        f"/api/sessions/{sid}/join", headers=eye, json={"position": "sensor_operator", "uav_id": 2}
    )
    r = client.post(f"/api/sessions/{sid}/uavs/2/payload", headers=eye, json=body)
    assert r.status_code == 200 and r.json()[0] | {"t_s": 0} == {
        "uav": 2,
        "message": 200,
        "t_s": 0,
        "result": "accepted",
        "reason": None,
        "station": "eye",  # from the sensor operator's own control station (LOI 3)
    }
    assert (
        client.post(f"/api/sessions/{sid}/uavs/2/payload", headers=op1, json=body).status_code
        == 403
    )  # vehicle operators do not steer payloads
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        p = uav(client, sid, eye, 2).get("payload", {})
        if p.get("azimuth_deg") == 90.0:
            break
        time.sleep(0.2)
    assert p["azimuth_deg"] == 90.0 and p["elevation_deg"] == -45.0 and p["hfov_deg"] == 20.0
    # at 45° down from 1000 m the boresight meets the ground ~1 km abeam, FOV 20° → ~250 m radius
    assert 240 < p["footprint"]["radius_m"] < 260
    look = client.post(
        f"/api/sessions/{sid}/uavs/2/payload", headers=eye, json={"look_at": [69.184, 34.5376]}
    )
    assert look.json()[0]["result"] == "accepted"
    client.post(f"/api/sessions/{sid}/join", headers=plan, json={"position": "planner"})
    assert "payload" not in uav(client, sid, plan, 2)  # a planner gets no sensor data
    ir = client.post(f"/api/sessions/{sid}/uavs/2/sensor", headers=eye, json={"sensor": "ir"})
    assert ir.status_code == 200 and ir.json()[0]["message"] == 201
    assert ir.json()[0]["result"] == "accepted"
    assert (
        client.post(
            f"/api/sessions/{sid}/uavs/2/sensor", headers=op1, json={"sensor": "ir"}
        ).status_code
        == 403
    )
    deadline = time.monotonic() + 10
    while uav(client, sid, eye, 2)["payload"].get("sensor") != "ir":
        assert time.monotonic() < deadline, "the #302 status never reported the IR sensor"
        time.sleep(0.2)


def test_instructor_injects_reach_the_world_and_others_are_refused(client, running):
    sid, inst = running
    url = f"/api/sessions/{sid}/inject"
    pic = uav(client, sid, inst, 1)
    n_obs = len(client.app.state.sessions.get(sid).mission.sim.world.obstacle_ids)
    body = {"kind": "obstacle", "lon_deg": pic["lon_deg"] + 0.02, "lat_deg": pic["lat_deg"]}
    r = client.post(url, headers=h(client, "watcher"), json=body)
    assert r.status_code == 403  # observers may not inject …
    r = client.post(url, headers=h(client, "op1"), json=body)
    assert r.status_code == 403  # … nor vehicle operators
    assert len(client.app.state.sessions.get(sid).mission.sim.world.obstacle_ids) == n_obs
    r = client.post(url, headers=inst, json=body | {"radius_m": 400})
    assert r.status_code == 200, r.text
    assert r.json()["kind"] == "obstacle" and r.json()["id"].startswith("pop-")
    token = inst["Authorization"].split()[1]
    with client.websocket_connect(f"/api/sessions/{sid}/live?token={token}") as ws:
        obstacles = ws.receive_json()["obstacles"]
    assert any(o["radius_m"] == 400.0 for o in obstacles)  # on the map at once
    assert client.post(url, headers=inst, json={"kind": "uav_lost", "uav": 2}).status_code == 200
    again = client.post(url, headers=inst, json={"kind": "uav_lost", "uav": 2})
    assert again.status_code == 409 and "already lost" in again.json()["detail"]["reason"]
    r = client.post(url, headers=inst, json={"kind": "link_down", "uavs": [1, 3]})
    assert r.status_code == 200 and "cut" in r.json()["detail"]
    assert (
        client.post(url, headers=inst, json={"kind": "link_up", "uavs": [1, 99]}).status_code == 409
    )
    wind = client.post(url, headers=inst, json={"kind": "wind", "east_mps": 5, "north_mps": 5})
    assert wind.status_code == 200 and "from 225" in wind.json()["detail"]
    assert client.post(url, headers=inst, json={"kind": "rain"}).status_code == 422
    sess = client.app.state.sessions.get(sid)
    assert [i.kind for i in sess.injects] == ["obstacle", "uav_lost", "link_down", "wind"]


def test_handoff_moves_stanag_control_between_operator_stations(client, running):
    """Seats are STANAG control: the seat's operator station holds the UAV (#1 request, #21
    grant); a handoff releases it from the previous holder's station; an empty seat goes back
    to the GCS; a station that lost control is refused by the UAV itself."""
    from uastb.domain.messages import STATION_BASE, AuthorisationResponse, SteeringCommand

    sid, inst = running
    op1, op2 = h(client, "op1"), h(client, "op2")
    url = f"/api/sessions/{sid}/uavs/2"
    joined = client.post(
        f"/api/sessions/{sid}/join", headers=op1, json={"position": "vehicle_operator", "uav_id": 2}
    ).json()
    assert joined["control"] == [{"uav": 2, "station": 0, "holder": "op1", "result": "granted"}]
    assert uav(client, sid, inst, 2)["vehicle_holder"] == "op1"
    assert uav(client, sid, inst, 3)["vehicle_holder"] == "gcs"
    held = client.post(f"{url}/steer", headers=inst, json={"speed_mps": 26}).json()[0]
    assert held["result"] == "refused" and "held by op1" in held["reason"]  # not sent at all
    sess = client.app.state.sessions.get(sid)
    sim = sess.mission.sim
    op1_station = sess.desk.stations["op1"]
    assert op1_station > STATION_BASE and sim.controllers[(2, 0)] == op1_station

    client.post(f"{url}/handoff", headers=op2, json={"action": "request"})
    g = client.post(f"{url}/handoff", headers=op1, json={"action": "grant", "to": "op2"}).json()
    assert g["control"] == [{"uav": 2, "station": 0, "holder": "op2", "result": "granted"}]
    op2_station = sess.desk.stations["op2"]
    agent = next(a for a in sim.agents if a.uav_id == 2)
    assert agent.authority.holder(2, 0) == op2_station  # the UAV's VSM says so too
    told = [m for _t, _s, m in sim.inboxes[op1_station] if isinstance(m, AuthorisationResponse)]
    assert told[-1].in_control is False  # op1's station was told it released the UAV
    ok = client.post(f"{url}/steer", headers=op2, json={"speed_mps": 27}).json()[0]
    assert ok["result"] == "accepted" and ok["station"] == "op2"

    # op1's station, bypassing the portal, is refused by the UAV (#17000 not authorised)
    rejected = len(agent.rejected)

    async def rogue():
        sim.links.send(sim.t_s, op1_station, 2, SteeringCommand(sim.t_s, None, 30.0, None))

    client.portal.call(sess.sim_thread.run, rogue())
    deadline = time.monotonic() + 5
    while len(agent.rejected) == rejected and time.monotonic() < deadline:
        time.sleep(0.05)
    assert agent.rejected[-1][1] == op1_station and agent.rejected[-1][2] == 43

    left = client.post(f"{url}/handoff", headers=op2, json={"action": "release"}).json()
    assert left["previous"] == "op2" and left["control"][0]["holder"] == "gcs"
    assert left["control"][0]["result"] == "granted"
    back = client.post(f"{url}/steer", headers=inst, json={"speed_mps": 28}).json()[0]
    assert back["result"] == "accepted" and back["station"] == "gcs"


def test_instructors_assign_seats_and_control_follows(client, running):
    sid, inst = running
    url = f"/api/sessions/{sid}/assign"
    a = client.post(
        url, headers=inst, json={"user": "op1", "position": "vehicle_operator", "uav_id": 1}
    )
    assert a.status_code == 200, a.text
    assert a.json()["control"] == [{"uav": 1, "station": 0, "holder": "op1", "result": "granted"}]
    b = client.post(
        url, headers=inst, json={"user": "op2", "position": "vehicle_operator", "uav_id": 1}
    )
    assert b.json()["previous"] == "op1" and b.json()["control"][0]["holder"] == "op2"
    assert uav(client, sid, inst, 1)["vehicle_holder"] == "op2"
    refused = client.post(
        url, headers=inst, json={"user": "watcher", "position": "vehicle_operator", "uav_id": 1}
    )
    assert refused.status_code == 403  # an observer may not sit there; op2 keeps the seat
    assert client.get(f"/api/sessions/{sid}", headers=inst).json()["positions"] == {
        "vehicle_operator:1": "op2"
    }
    by_op = client.post(
        url,
        headers=h(client, "op1"),
        json={"user": "op1", "position": "vehicle_operator", "uav_id": 1},
    )
    assert by_op.status_code == 403  # trainees do not assign
    nobody = client.post(url, headers=inst, json={"user": "ghost", "position": "observer"})
    assert nobody.status_code == 404


def test_return_to_launch_loiters_over_the_start_point(client, running):
    sid, _inst = running
    op1 = h(client, "op1")
    seat = {"position": "vehicle_operator", "uav_id": 1}
    assert client.post(f"/api/sessions/{sid}/join", headers=op1, json=seat).status_code == 200
    assert client.post(f"/api/sessions/{sid}/uavs/2/return", headers=op1).status_code == 403
    (answer,) = client.post(f"/api/sessions/{sid}/uavs/1/return", headers=op1).json()
    assert answer["result"] == "accepted" and answer["message"] == 800
    sess = client.app.state.sessions.get(sid)
    start = next(u for u in sess.scenario.uavs if u.id == 1).start
    loiter = uav(client, sid, op1, 1)["loiter"]
    assert loiter["centre"] == pytest.approx([start.lon_deg, start.lat_deg], abs=1e-5)
    assert loiter["radius_m"] == sess.scenario.control.loiter_radius_m


def test_lost_link_behaviour_is_sent_and_starts_the_heartbeats(client, running):
    sid, _inst = running
    op1 = h(client, "op1")
    seat = {"position": "vehicle_operator", "uav_id": 1}
    assert client.post(f"/api/sessions/{sid}/join", headers=op1, json=seat).status_code == 200
    url = f"/api/sessions/{sid}/uavs/1/lost_link"
    bad = client.post(url, headers=op1, json={"behaviour": "explode"})
    assert bad.status_code == 422
    (answer,) = client.post(url, headers=op1, json={"behaviour": "return", "timeout_s": 12}).json()
    assert answer["result"] == "accepted" and answer["message"] == 50012
    sim = client.app.state.sessions.get(sid).mission.sim
    assert 1 in sim.gcs.heartbeat_uavs
    agent = next(a for a in sim.agents if a.uav_id == 1)
    assert agent.lost_link == ("return", 12.0)
    (off,) = client.post(url, headers=op1, json={"behaviour": "continue"}).json()
    assert off["result"] == "accepted" and 1 not in sim.gcs.heartbeat_uavs

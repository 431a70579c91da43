"""The full role × action permission matrix through the real app, with refusals changing nothing.

Every (role, action) cell below is requested over HTTP (or the live websocket) of the real
portal on a real SQLite database. An allowed action must succeed with its exact 2xx code and
have its effect; a refused one must be a 403 whose detail carries a non-empty reason, and leave
sessions and accounts as they were; without credentials every action is a 401 (4401 on the
websocket). The expected table is written out here from seed §5, not derived from roles.py.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from uastb.portal.app import create_app
from uastb.portal.deps import PortalSettings
from uastb.portal.users_cli import add_user

PASSWORD = "matrix-password-1234"
ROLES = (
    "instructor",
    "mission_commander",
    "vehicle_operator",
    "sensor_operator",
    "observer",
    "planner",
)
OWNER = "owner"  # an instructor who owns the sessions the actors act on
VO_OWNER = "vo_owner"  # a vehicle operator who owns a practice session

# Seed §5: instructors and mission commanders manipulate everything; vehicle operators view map
# and sensor, run practice sessions of their own and take the vehicle-operator seat; sensor
# operators likewise with the sensor-operator seat; observers view map and sensor; planners view
# the map only. Trainees "join as any position they are permitted": a view seat is open to every
# role holding what it shows (observer: map + sensor; planner: map).
#                                  inst mc  vo  so  obs plan
# fmt: off
MATRIX: dict[str, tuple[int, ...]] = {
    "list_sessions":              (1,   1,  1,  1,  1,  1),
    "get_session":                (1,   1,  1,  1,  1,  1),
    "create_session":             (1,   1,  0,  0,  0,  0),
    "create_practice_session":    (1,   1,  1,  1,  0,  0),
    "start_others_session":       (1,   1,  0,  0,  0,  0),
    "pause_others_session":       (1,   1,  0,  0,  0,  0),
    "resume_others_session":      (1,   1,  0,  0,  0,  0),
    "stop_others_session":        (1,   1,  0,  0,  0,  0),
    "set_time_scale":             (1,   1,  0,  0,  0,  0),
    "start_others_practice":      (1,   1,  0,  0,  0,  0),
    "run_own_practice":           (1,   1,  1,  1,  0,  0),
    "join_vehicle_operator":      (1,   1,  1,  0,  0,  0),
    "join_sensor_operator":       (1,   1,  0,  1,  0,  0),
    "join_observer":              (1,   1,  1,  1,  1,  0),
    "join_planner":               (1,   1,  1,  1,  1,  1),
    "live_websocket_seated":      (1,   1,  1,  1,  1,  1),
    "live_websocket_unseated":    (1,   1,  0,  0,  0,  0),
    "list_users":                 (1,   1,  0,  0,  0,  0),
    "create_user":                (1,   1,  0,  0,  0,  0),
    "patch_user":                 (1,   1,  0,  0,  0,  0),
    "delete_user":                (1,   1,  0,  0,  0,  0),
    # commands to a running session's UAVs (seat-scoped for operators)
    "get_scene":                  (1,   1,  1,  1,  1,  1),
    "steer_held_uav":             (1,   1,  1,  0,  0,  0),
    "steer_unheld_uav":           (1,   1,  0,  0,  0,  0),
    "payload_held_uav":           (1,   1,  0,  1,  0,  0),
    "sensor_select_held_uav":     (1,   1,  0,  1,  0,  0),
    "formation_to_swarm":         (1,   1,  0,  0,  0,  0),
    "inject_event":               (1,   1,  0,  0,  0,  0),
    "request_handoff":            (1,   1,  1,  1,  0,  0),
    "upload_session_route":       (1,   1,  1,  0,  0,  0),
    "assign_seat":                (1,   1,  0,  0,  0,  0),
}
# fmt: on


def expected(role: str, action: str) -> int:
    """401 without credentials; else the success code class (200) or 403 from MATRIX."""
    if role == "anonymous":
        return 401
    return 200 if MATRIX[action][ROLES.index(role)] else 403


# -- the portal --------------------------------------------------------------------------------
@dataclass
class Portal:
    client: TestClient
    headers: dict[str, dict[str, str]]  # account name → Authorization header ({} = anonymous)
    tokens: dict[str, str]

    @property
    def owner(self) -> dict[str, str]:
        return self.headers[OWNER]

    def session(self, sid: int) -> dict:
        r = self.client.get(f"/api/sessions/{sid}", headers=self.owner)
        assert r.status_code == 200, r.text
        return r.json()

    def new_session(self, state: str = "created", practice: bool = False, by: str = OWNER) -> int:
        body = {"scenario": "crossing", "practice": practice, "time_scale": 1.0}
        r = self.client.post("/api/sessions", headers=self.headers[by], json=body)
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        if state in ("running", "paused"):
            assert self.client.post(f"/api/sessions/{sid}/start", headers=self.owner).is_success
        if state == "paused":
            assert self.client.post(f"/api/sessions/{sid}/pause", headers=self.owner).is_success
        assert self.session(sid)["state"] == state
        return sid

    def users(self) -> dict[str, str]:
        r = self.client.get("/api/users", headers=self.owner)
        assert r.status_code == 200, r.text
        return {u["name"]: u["role"] for u in r.json()}

    def new_user(self, name: str, role: str = "observer") -> str:
        body = {"name": name, "role": role, "password": PASSWORD}
        assert self.client.post("/api/users", headers=self.owner, json=body).status_code == 201
        return name

    def stop_all(self) -> None:
        for s in self.client.get("/api/sessions", headers=self.owner).json():
            if s["state"] in ("running", "paused"):
                self.client.post(f"/api/sessions/{s['id']}/stop", headers=self.owner)


@pytest.fixture(scope="module")
def portal(tmp_path_factory) -> Portal:
    data: Path = tmp_path_factory.mktemp("matrix")
    settings = PortalSettings(
        data_dir=data,
        secret_key="matrix-secret-key-0123456789",
        throttle_base_delay_s=0.0,
        throttle_max_delay_s=0.0,
        argon2_time_cost=1,
        argon2_memory_kib=1024,
        argon2_parallelism=1,
    )
    accounts = {role: role for role in ROLES} | {OWNER: "instructor", VO_OWNER: "vehicle_operator"}
    for name, role in accounts.items():
        add_user(data, name, role, PASSWORD, hasher=settings.hasher())
    with TestClient(create_app(settings)) as client:
        tokens = {}
        for name in accounts:
            r = client.post("/api/auth/token", data={"username": name, "password": PASSWORD})
            assert r.status_code == 200, r.text
            tokens[name] = r.json()["access_token"]
        headers = {n: {"Authorization": f"Bearer {t}"} for n, t in tokens.items()}
        p = Portal(client, headers | {"anonymous": {}}, tokens)
        yield p
        p.stop_all()


@pytest.fixture(autouse=True)
def _stop_sessions(portal):
    yield
    portal.stop_all()


# -- the actions ---------------------------------------------------------------------------------
@dataclass
class Outcome:
    """What an action returned, and whether its intended effect is now visible."""

    status: int
    detail: object
    applied: Callable[[], bool]


def _outcome(r, applied: Callable[[], bool]) -> Outcome:
    try:
        detail = r.json().get("detail") if r.content else None
    except (ValueError, AttributeError):
        detail = None
    return Outcome(r.status_code, detail, applied)


def act_list_sessions(p: Portal, who: str) -> Outcome:
    sid = p.new_session()
    r = p.client.get("/api/sessions", headers=p.headers[who])
    return _outcome(r, lambda: r.is_success and sid in [s["id"] for s in r.json()])


def act_get_session(p: Portal, who: str) -> Outcome:
    sid = p.new_session()
    r = p.client.get(f"/api/sessions/{sid}", headers=p.headers[who])
    return _outcome(
        r, lambda: r.is_success and r.json()["id"] == sid and r.json()["state"] == "created"
    )


def _create(p: Portal, who: str, practice: bool) -> Outcome:
    before = {s["id"] for s in p.client.get("/api/sessions", headers=p.owner).json()}
    body = {"scenario": "crossing", "practice": practice, "n_uavs": 2}
    r = p.client.post("/api/sessions", headers=p.headers[who], json=body)

    def applied() -> bool:
        now = p.client.get("/api/sessions", headers=p.owner).json()
        new = [s for s in now if s["id"] not in before]
        return len(new) == 1 and new[0]["owner"] == who and new[0]["practice"] is practice

    return _outcome(r, applied)


def act_create_session(p: Portal, who: str) -> Outcome:
    return _create(p, who, practice=False)


def act_create_practice_session(p: Portal, who: str) -> Outcome:
    return _create(p, who, practice=True)


def _control(
    p: Portal, who: str, verb: str, state: str, after: str, practice_by: str = ""
) -> Outcome:
    sid = p.new_session(state, practice=bool(practice_by), by=practice_by or OWNER)
    r = p.client.post(f"/api/sessions/{sid}/{verb}", headers=p.headers[who])
    return _outcome(r, lambda: p.session(sid)["state"] == after)


def act_start_others_session(p: Portal, who: str) -> Outcome:
    return _control(p, who, "start", "created", "running")


def act_pause_others_session(p: Portal, who: str) -> Outcome:
    return _control(p, who, "pause", "running", "paused")


def act_resume_others_session(p: Portal, who: str) -> Outcome:
    return _control(p, who, "resume", "paused", "running")


def act_stop_others_session(p: Portal, who: str) -> Outcome:
    return _control(p, who, "stop", "running", "stopped")


def act_start_others_practice(p: Portal, who: str) -> Outcome:
    return _control(p, who, "start", "created", "running", practice_by=VO_OWNER)


def act_set_time_scale(p: Portal, who: str) -> Outcome:
    sid = p.new_session("running")
    r = p.client.put(
        f"/api/sessions/{sid}/time_scale", headers=p.headers[who], json={"time_scale": 5.0}
    )
    return _outcome(r, lambda: p.session(sid)["time_scale"] == 5.0)


def act_run_own_practice(p: Portal, who: str) -> Outcome:
    """Create a practice session, then start, pause, resume, re-scale and stop it."""
    h = p.headers[who]
    body = {"scenario": "crossing", "practice": True, "n_uavs": 2}
    r = p.client.post("/api/sessions", headers=h, json=body)
    if r.status_code != 201:
        n = len(p.client.get("/api/sessions", headers=p.owner).json())
        return _outcome(r, lambda: len(p.client.get("/api/sessions", headers=p.owner).json()) != n)
    sid = r.json()["id"]
    steps = [("post", "start"), ("post", "pause"), ("post", "resume")]
    steps += [("put", "time_scale"), ("post", "stop")]
    for method, verb in steps:
        kw = {"json": {"time_scale": 3.0}} if verb == "time_scale" else {}
        r = getattr(p.client, method)(f"/api/sessions/{sid}/{verb}", headers=h, **kw)
        assert r.status_code == 200, (verb, r.text)
    s = p.session(sid)
    return _outcome(r, lambda: s["state"] == "stopped" and s["time_scale"] == 3.0)


def _join(p: Portal, who: str, position: str) -> Outcome:
    sid = p.new_session()
    body = {"position": position, "uav_id": 1 if position.endswith("_operator") else None}
    r = p.client.post(f"/api/sessions/{sid}/join", headers=p.headers[who], json=body)
    key = f"{position}:1" if body["uav_id"] else f"{position}:{who}"
    return _outcome(r, lambda: p.session(sid)["positions"] == {key: who})


def act_join_vehicle_operator(p: Portal, who: str) -> Outcome:
    return _join(p, who, "vehicle_operator")


def act_join_sensor_operator(p: Portal, who: str) -> Outcome:
    return _join(p, who, "sensor_operator")


def act_join_observer(p: Portal, who: str) -> Outcome:
    return _join(p, who, "observer")


def act_join_planner(p: Portal, who: str) -> Outcome:
    return _join(p, who, "planner")


SEAT_OF = {
    "vehicle_operator": "vehicle_operator",
    "sensor_operator": "sensor_operator",
    "observer": "observer",
    "planner": "planner",
}
"""The seat each trainee role takes before watching (commanders watch without one)."""


def act_live_websocket_seated(p: Portal, who: str) -> Outcome:
    """A trainee in a seat of the session (commanders without one) watches it."""
    return _watch(p, who, seated=True)


def act_live_websocket_unseated(p: Portal, who: str) -> Outcome:
    """Without a seat: commanders still watch; trainees are refused (4403)."""
    return _watch(p, who, seated=False)


def _watch(p: Portal, who: str, seated: bool) -> Outcome:
    """Websocket close codes 4401/4403 stand for the HTTP statuses; accepted counts as 200."""
    sid = p.new_session()
    if seated and who in SEAT_OF:
        position = SEAT_OF[who]
        body = {"position": position, "uav_id": 1 if position.endswith("_operator") else None}
        r = p.client.post(f"/api/sessions/{sid}/join", headers=p.headers[who], json=body)
        assert r.status_code == 200, r.text
    token = f"token={p.tokens[who]}&" if who in p.tokens else ""
    url = f"/api/sessions/{sid}/live?{token}rate_hz=5"
    try:
        with p.client.websocket_connect(url) as ws:
            first = ws.receive_json()
    except WebSocketDisconnect as exc:
        return Outcome(exc.code - 4000, {"reason": exc.reason}, lambda: False)
    ok = first["type"] == "picture" and first["session"]["id"] == sid
    return Outcome(200, None, lambda: ok)


def act_list_users(p: Portal, who: str) -> Outcome:
    r = p.client.get("/api/users", headers=p.headers[who])
    return _outcome(
        r, lambda: r.is_success and {OWNER, VO_OWNER, *ROLES} <= {u["name"] for u in r.json()}
    )


def act_create_user(p: Portal, who: str) -> Outcome:
    name = f"new-{who}"
    body = {"name": name, "role": "planner", "password": PASSWORD}
    r = p.client.post("/api/users", headers=p.headers[who], json=body)
    return _outcome(r, lambda: p.users().get(name) == "planner")


def act_patch_user(p: Portal, who: str) -> Outcome:
    victim = p.new_user(f"patched-by-{who}", "observer")
    r = p.client.patch(f"/api/users/{victim}", headers=p.headers[who], json={"role": "planner"})
    return _outcome(r, lambda: p.users()[victim] == "planner")


def act_delete_user(p: Portal, who: str) -> Outcome:
    victim = p.new_user(f"deleted-by-{who}", "observer")
    r = p.client.delete(f"/api/users/{victim}", headers=p.headers[who])
    return _outcome(r, lambda: victim not in p.users())


# -- commands on one shared running Kabul session -------------------------------------------------
_LIVE: dict[int, int] = {}
ROUTE_XML = (Path(__file__).resolve().parents[2] / "xml_routes" / "kabul_route_a.xml").read_text()


def _live(p: Portal) -> int:
    """The running session command actions act on (created once per portal)."""
    key = id(p)
    if key not in _LIVE or p.session(_LIVE[key])["state"] != "running":  # others stop sessions
        body = {"scenario": "kabul", "time_scale": 2.0, "transport": "inproc"}
        r = p.client.post("/api/sessions", headers=p.owner, json=body)
        sid = r.json()["id"]
        assert p.client.post(f"/api/sessions/{sid}/start", headers=p.owner).is_success
        sim = _sim(p, sid)
        deadline = time.monotonic() + 20
        while len(sim.gcs.commanded) < len(sim.uav_ids):  # search tours sent; then it waits
            assert time.monotonic() < deadline, "the mission did not start"
            time.sleep(0.05)
        _LIVE[key] = sid
    return _LIVE[key]


def _sim(p: Portal, sid: int):
    return p.client.app.state.sessions.get(sid).mission.sim


def _seated_command(p: Portal, who: str, seat: str | None, uid: int, verb: str, body) -> Outcome:
    """Take ``seat`` of UAV ``uid`` when the role may (ignored otherwise), send the command, and
    judge it now: applied = the UAV accepted it; refused = the GCS noted no new command."""
    sid = _live(p)
    h = p.headers[who]
    if seat is not None:
        p.client.post(
            f"/api/sessions/{sid}/join", headers=h, json={"position": seat, "uav_id": uid}
        )
    sim = _sim(p, sid)
    before = sim.gcs.commanded.get(uid)
    r = p.client.post(f"/api/sessions/{sid}/uavs/{uid}/{verb}", headers=h, json=body)
    accepted = r.status_code == 200 and r.json()[0]["result"] == "accepted"
    untouched = sim.gcs.commanded.get(uid) is before
    p.client.post(f"/api/sessions/{sid}/leave", headers=h)
    return _outcome(r, lambda: accepted or not untouched)


def act_get_scene(p: Portal, who: str) -> Outcome:
    r = p.client.get(f"/api/sessions/{_live(p)}/scene", headers=p.headers[who])
    return _outcome(r, lambda: r.is_success and r.json()["name"] == "kabul")


def act_steer_held_uav(p: Portal, who: str) -> Outcome:
    return _seated_command(p, who, "vehicle_operator", 1, "steer", {"speed_mps": 31})


def act_steer_unheld_uav(p: Portal, who: str) -> Outcome:
    return _seated_command(p, who, None, 2, "steer", {"speed_mps": 32})


def act_payload_held_uav(p: Portal, who: str) -> Outcome:
    body = {"azimuth_deg": 30, "elevation_deg": -60}
    return _seated_command(p, who, "sensor_operator", 3, "payload", body)


def act_sensor_select_held_uav(p: Portal, who: str) -> Outcome:
    return _seated_command(p, who, "sensor_operator", 4, "sensor", {"sensor": "ir"})


def act_formation_to_swarm(p: Portal, who: str) -> Outcome:
    sid = _live(p)
    sim = _sim(p, sid)
    before = sim.gcs.commanded.get(5)
    body = {"waypoints": [[69.14, 34.55], [69.23, 34.54]], "lead_in_m": 1500}
    r = p.client.post(f"/api/sessions/{sid}/formation", headers=p.headers[who], json=body)
    ok = r.status_code == 200 and all(a["result"] == "accepted" for a in r.json())
    untouched = sim.gcs.commanded.get(5) is before
    return _outcome(r, lambda: ok or not untouched)


def act_inject_event(p: Portal, who: str) -> Outcome:
    sid = _live(p)
    injects = p.client.app.state.sessions.get(sid).injects
    n = len(injects)
    body = {"kind": "link_down", "uavs": [5, 6]}
    r = p.client.post(f"/api/sessions/{sid}/inject", headers=p.headers[who], json=body)
    return _outcome(r, lambda: len(injects) == n + 1)


def act_request_handoff(p: Portal, who: str) -> Outcome:
    sid = _live(p)
    seat = "sensor_operator" if who == "sensor_operator" else "vehicle_operator"
    body = {"action": "request", "position": seat}
    r = p.client.post(f"/api/sessions/{sid}/uavs/6/handoff", headers=p.headers[who], json=body)
    seated = p.session(sid)["positions"].get(f"{seat}:6") == who
    p.client.post(f"/api/sessions/{sid}/leave", headers=p.headers[who])
    return _outcome(r, lambda: seated)


def act_upload_session_route(p: Portal, who: str) -> Outcome:
    sid = _live(p)
    xml = ROUTE_XML.replace('name="Kabul route A"', f'name="route by {who}"')
    h = p.headers[who] | {"Content-Type": "application/xml"}
    if who == "vehicle_operator":  # a trainee uploads only to a session it is seated in
        seat = {"position": "vehicle_operator", "uav_id": 6}
        p.client.post(f"/api/sessions/{sid}/join", headers=p.headers[who], json=seat)
    r = p.client.post(f"/api/sessions/{sid}/routes", headers=h, content=xml.encode())
    p.client.post(f"/api/sessions/{sid}/leave", headers=p.headers[who])

    def listed() -> bool:
        got = p.client.get(f"/api/sessions/{sid}/routes", headers=p.owner).json()
        return f"route by {who}" in [x["name"] for x in got]

    return _outcome(r, listed)


def act_assign_seat(p: Portal, who: str) -> Outcome:
    sid = _live(p)
    body = {"user": VO_OWNER, "position": "vehicle_operator", "uav_id": 5}
    r = p.client.post(f"/api/sessions/{sid}/assign", headers=p.headers[who], json=body)
    seated = p.session(sid)["positions"].get("vehicle_operator:5") == VO_OWNER
    p.client.post(f"/api/sessions/{sid}/leave", headers=p.headers[VO_OWNER])
    return _outcome(r, lambda: seated)


ACTIONS: dict[str, Callable[[Portal, str], Outcome]] = {
    name: globals()[f"act_{name}"] for name in MATRIX
}
SUCCESS = {"create_session": 201, "create_practice_session": 201, "create_user": 201}
SUCCESS["upload_session_route"] = 201
SUCCESS["delete_user"] = 204


# -- the matrix ----------------------------------------------------------------------------------
def test_matrix_is_complete():
    assert set(ACTIONS) == set(MATRIX)
    assert all(len(row) == len(ROLES) for row in MATRIX.values())


@pytest.mark.parametrize("role", [*ROLES, "anonymous"])
@pytest.mark.parametrize("action", list(MATRIX))
def test_role_action(portal: Portal, role: str, action: str):
    want = expected(role, action)
    out = ACTIONS[action](portal, role)
    if want == 200:
        assert out.status == SUCCESS.get(action, 200), (out.status, out.detail)
        assert out.applied(), "allowed action had no effect"
        return
    assert out.status == want, (out.status, out.detail)
    if want == 403:
        assert isinstance(out.detail, dict) and out.detail.get("reason"), out.detail
    assert not out.applied(), "refused action changed something"


def test_refused_start_leaves_the_session_created_and_untouched(portal: Portal):
    sid = portal.new_session()
    before = portal.session(sid)
    for who in ("vehicle_operator", "sensor_operator", "observer", "planner", "anonymous"):
        h = portal.headers[who]
        for verb in ("start", "stop", "pause", "resume"):
            assert portal.client.post(f"/api/sessions/{sid}/{verb}", headers=h).status_code in (
                401,
                403,
            )
        r = portal.client.put(f"/api/sessions/{sid}/time_scale", headers=h, json={"time_scale": 7})
        assert r.status_code in (401, 403)
    assert portal.session(sid) == before  # still "created", scale 1, nobody seated

"""Route uploads through the real app: library and session uploads, duplicates, hostile and
infeasible documents (400/413/422 with line and column), refusals by role, and the guarantee
that a rejected upload stores nothing."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from uastb.portal.app import create_app
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.deps import PortalSettings
from uastb.portal.routers import routes
from uastb.portal.users_cli import add_user, bootstrap_instructor
from uastb.scenario.routes import MAX_BYTES

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "xml_routes"
ROLES = ["vehicle_operator", "sensor_operator", "observer", "planner"]
XML = {"Content-Type": "application/xml"}


FAST_ARGON2 = {"argon2_time_cost": 1, "argon2_memory_kib": 1024, "argon2_parallelism": 1}


@pytest.fixture
def client(tmp_path: Path):
    settings = PortalSettings(
        data_dir=tmp_path,
        secret_key="k" * 32,
        throttle_base_delay_s=0.0,
        throttle_max_delay_s=0.0,
        **FAST_ARGON2,
    )
    hasher = settings.hasher()
    password = bootstrap_instructor(Database(tmp_path / DB_FILENAME), hasher)
    for role in ROLES:
        add_user(tmp_path, role.replace("_", ""), role, f"pw-{role}-12345", hasher)
    app = create_app(settings)
    if not any(getattr(r, "path", "") == "/api/routes" for r in app.routes):
        app.include_router(routes.router)  # until app.py includes it
    with TestClient(app) as c:
        c.passwords = {"instructor": password} | {
            r.replace("_", ""): f"pw-{r}-12345" for r in ROLES
        }
        c.data_dir = tmp_path
        c.tokens = {}
        yield c


def auth(client, name: str) -> dict:
    if name not in client.tokens:
        r = client.post(
            "/api/auth/token", data={"username": name, "password": client.passwords[name]}
        )
        assert r.status_code == 200, r.text
        client.tokens[name] = {"Authorization": f"Bearer {r.json()['access_token']}"}
    return client.tokens[name]


def sample(name: str) -> bytes:
    return (SAMPLES / name).read_bytes()


def upload(client, h, data: bytes, scenario: str = "kabul"):
    return client.post(f"/api/routes?scenario={scenario}", headers=h | XML, content=data)


def library_state(client) -> tuple[list, list]:
    """The listing as the API shows it, and the files on disk."""
    h = auth(client, "observer")
    listing = client.get("/api/routes", headers=h).json()
    d = client.data_dir / "routes"
    return listing, sorted(p.name for p in d.iterdir()) if d.exists() else []


def test_upload_list_get_and_xml(client):
    h = auth(client, "instructor")
    data = sample("kabul_route_a.xml")
    r = upload(client, h, data)
    assert r.status_code == 201, r.text
    out = r.json()
    assert out["id"] == "kabul-route-a" and out["name"] == "Kabul route A"
    assert out["scenario"] == "kabul" and out["waypoint_count"] == 4 and out["closed"] is False
    assert out["formation"] == "triangle6" and out["loiters"] == []
    assert out["waypoints"][0] == [69.13512, 34.55117]
    viewer = auth(client, "planner")  # view_map is enough to read
    assert [x["id"] for x in client.get("/api/routes", headers=viewer).json()] == ["kabul-route-a"]
    assert client.get("/api/routes/kabul-route-a", headers=viewer).json() == out
    assert client.get("/api/routes/Kabul route A", headers=viewer).json() == out
    x = client.get("/api/routes/kabul-route-a/xml", headers=viewer)
    assert x.status_code == 200 and x.content == data
    assert x.headers["content-type"].startswith("application/xml")
    assert client.get("/api/routes/nope", headers=viewer).status_code == 404
    assert (client.data_dir / "routes" / "kabul-route-a.xml").read_bytes() == data


def test_every_sample_uploads_and_multipart_works(client):
    h = auth(client, "vehicleoperator")
    for name in ("kabul_route_b.xml", "kabul_loop.xml"):
        assert upload(client, h, sample(name)).status_code == 201
    files = {"file": ("patrol.xml", sample("kabul_patrol_with_loiter.xml"), "application/xml")}
    r = client.post("/api/routes?scenario=kabul", headers=h, files=files)
    assert r.status_code == 201, r.text
    assert [z["radius_m"] for z in r.json()["loiters"]] == [450, 450]
    listing, files_on_disk = library_state(client)
    assert [x["id"] for x in listing] == ["kabul-loop", "kabul-route-b", "kabul-west-patrol"]
    assert "index.json" in files_on_disk and len(files_on_disk) == 4
    r = client.post("/api/routes", headers=h, files={"other": ("x.xml", b"<r/>", "text/xml")})
    assert r.status_code == 400 and "'file'" in r.json()["detail"]["reason"]


def test_duplicate_name_is_409_and_changes_nothing(client):
    h = auth(client, "instructor")
    assert upload(client, h, sample("kabul_route_a.xml")).status_code == 201
    before = library_state(client)
    again = sample("kabul_route_a.xml").replace(b'alt_m="1000"', b'alt_m="1200"')
    r = upload(client, h, again)
    assert r.status_code == 409 and r.json()["detail"]["error"] == "exists"
    assert library_state(client) == before
    assert client.get("/api/routes/kabul-route-a/xml", headers=h).content == sample(
        "kabul_route_a.xml"
    )


BAD = sample("kabul_route_a.xml")


@pytest.mark.parametrize(
    ("data", "status", "kind", "line", "column"),
    [
        (b'<route xmlns="urn:uastb:route:1" name="x">\n  <waypoint\n</route>', 400, "syntax", 3, 1),
        (
            b'<?xml version="1.0"?>\n<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>\n'
            b"<r>&x;</r>",
            400,
            "doctype",
            2,
            1,
        ),
        (BAD.replace(b'lat_deg="34.55388"', b'lat_deg="x"'), 422, "schema", 7, 32),
        (BAD.replace(b"69.20048", b"69.40048"), 422, "semantic", 8, 3),
        (BAD.replace(b"triangle6", b"diamond"), 422, "semantic", 10, 14),
        (BAD.replace(b'speed_mps="30"', b'speed_mps="50"'), 422, "semantic", 5, 70),
    ],
    ids=["malformed", "xxe", "schema", "outside", "formation", "speed"],
)
def test_hostile_and_invalid_uploads_are_refused_with_position(
    client, data, status, kind, line, column
):
    h = auth(client, "instructor")
    before = library_state(client)
    r = upload(client, h, data)
    assert r.status_code == status, r.text
    d = r.json()["detail"]
    assert d["error"] == "invalid_route" and d["kind"] == kind
    assert (d["line"], d["column"]) == (line, column) and d["reason"]
    assert library_state(client) == before


def test_oversize_is_413(client):
    h = auth(client, "instructor")
    before = library_state(client)
    big = BAD.replace(b"<route ", b"<!--" + b"x" * MAX_BYTES + b"-->\n<route ")
    r = upload(client, h, big)
    assert r.status_code == 413 and r.json()["detail"]["kind"] == "size"
    files = {"file": ("big.xml", big, "application/xml")}
    assert client.post("/api/routes", headers=h, files=files).status_code == 413
    chunks = (big[i : i + 65536] for i in range(0, len(big), 65536))  # chunked, no length
    r = client.post("/api/routes", headers=h | XML, content=chunks)
    assert r.status_code == 413 and "content-length" not in r.request.headers
    assert library_state(client) == before


def test_unknown_scenario_and_media_type(client):
    h = auth(client, "instructor")
    assert upload(client, h, BAD, scenario="atlantis").status_code == 404
    r = client.post("/api/routes", headers=h | {"Content-Type": "application/json"}, content=b"{}")
    assert r.status_code == 415


def test_validated_against_the_chosen_scenario(client):
    h = auth(client, "instructor")
    r = upload(client, h, BAD, scenario="crossing")  # Kabul coordinates, other scenario
    assert r.status_code == 422 and r.json()["detail"]["kind"] == "semantic"


@pytest.mark.parametrize("who", ["observer", "planner", "sensoroperator"])
def test_roles_without_upload_routes_get_403_with_reason(client, who):
    h = auth(client, who)
    r = upload(client, h, BAD)
    assert r.status_code == 403
    d = r.json()["detail"]
    assert d["required"] == "upload_routes" and "lacks permission 'upload_routes'" in d["reason"]
    assert library_state(client) == ([], [])


def test_no_credentials_is_401(client):
    assert upload(client, {}, BAD).status_code == 401
    assert client.get("/api/routes").status_code == 401
    assert client.post("/api/sessions/1/routes", headers=XML, content=BAD).status_code == 401


def test_session_upload(client):
    h = auth(client, "instructor")
    sid = client.post("/api/sessions", headers=h, json={"scenario": "kabul"}).json()["id"]
    r = client.post(
        f"/api/sessions/{sid}/routes", headers=h | XML, content=sample("kabul_loop.xml")
    )
    assert r.status_code == 201, r.text
    assert r.json()["closed"] is True and r.json()["waypoint_count"] == 8
    sess = client.app.state.sessions.get(sid)
    assert list(sess.routes) == ["kabul-loop"] and sess.routes["kabul-loop"]["route"].closed
    listed = client.get(f"/api/sessions/{sid}/routes", headers=auth(client, "planner")).json()
    assert listed == [r.json()]
    dup = client.post(
        f"/api/sessions/{sid}/routes", headers=h | XML, content=sample("kabul_loop.xml")
    )
    assert dup.status_code == 409
    bad = BAD.replace(b"69.20048", b"69.40048")
    r = client.post(f"/api/sessions/{sid}/routes", headers=h | XML, content=bad)
    assert r.status_code == 422 and r.json()["detail"]["line"] == 8
    assert list(sess.routes) == ["kabul-loop"]
    assert library_state(client) == ([], [])  # session uploads do not enter the library
    obs = auth(client, "observer")
    assert (
        client.post(f"/api/sessions/{sid}/routes", headers=obs | XML, content=BAD).status_code
        == 403
    )
    assert client.post("/api/sessions/999/routes", headers=h | XML, content=BAD).status_code == 404


def test_session_routes_respect_the_session_scenario(client):
    h = auth(client, "instructor")
    body = {"scenario": "kabul", "n_uavs": 3}  # triangle6 then has slots for UAVs 1-3 only
    sid = client.post("/api/sessions", headers=h, json=body).json()["id"]
    inline = BAD.replace(
        b'<formation ref="triangle6"/>',
        b'<formation id="wide">\n    <slot uav="1" along_m="0" cross_m="0"/>\n'
        b'    <slot uav="5" along_m="-200" cross_m="0"/>\n  </formation>',
    )
    r = client.post(f"/api/sessions/{sid}/routes", headers=h | XML, content=inline)
    assert r.status_code == 422 and "unknown UAV 5" in r.json()["detail"]["reason"]
    assert r.json()["detail"]["line"] == 12
    assert upload(client, h, inline).status_code == 201  # fine for the full scenario


def test_a_library_route_is_deleted_by_its_uploader_or_an_instructor_only(client):
    vo = auth(client, "vehicleoperator")
    assert upload(client, vo, sample("kabul_route_a.xml")).status_code == 201
    assert (
        upload(client, auth(client, "instructor"), sample("kabul_route_b.xml")).status_code == 201
    )
    refused = client.delete("/api/routes/kabul-route-b", headers=vo)  # not theirs
    assert refused.status_code == 403 and "who uploaded it" in refused.json()["detail"]["reason"]
    assert (
        client.delete("/api/routes/kabul-route-a", headers=auth(client, "observer")).status_code
        == 403
    )
    assert client.delete("/api/routes/kabul-route-a", headers=vo).status_code == 204
    assert (
        client.delete("/api/routes/Kabul route B", headers=auth(client, "instructor")).status_code
        == 204
    )
    listing, files = library_state(client)
    assert listing == [] and files == ["index.json"]
    assert client.delete("/api/routes/kabul-route-a", headers=vo).status_code == 404

"""Login by bearer token and by cookie, /me, logout, 401s, token storage, throttle, websockets."""

from __future__ import annotations

import contextlib
import time
from datetime import timedelta

import pytest
from fastapi import FastAPI, WebSocket
from fastapi.testclient import TestClient
from sqlalchemy import select, update

from uastb.portal import security
from uastb.portal.db import SCHEMA_VERSION, Database, SchemaMismatch, SchemaVersion, Token, User
from uastb.portal.deps import PortalSettings, install, user_from_websocket, websocket_user
from uastb.portal.roles import PERMISSIONS, Perm, Role

PASSWORD = "correct-horse-battery"  # the default of the make_user fixture (conftest)


def _form(name, password=PASSWORD):
    return {"username": name, "password": password}


def test_token_flow_and_me(client, make_user):
    make_user("vic", Role.VEHICLE_OPERATOR)
    r = client.post("/api/auth/token", data=_form("vic"))
    assert r.status_code == 200
    body = r.json()
    assert body["token_type"] == "bearer" and body["expires_in"] == 43200
    assert len(body["access_token"]) >= 43
    me = client.get("/api/auth/me", headers={"Authorization": f"Bearer {body['access_token']}"})
    assert me.status_code == 200
    m = me.json()
    assert (m["name"], m["role"], m["via"], m["disabled"]) == (
        "vic",
        "vehicle_operator",
        "bearer",
        False,
    )
    assert set(m["permissions"]) == set(PERMISSIONS[Role.VEHICLE_OPERATOR])
    assert "hash" not in me.text and "hash" not in r.text


def test_cookie_flow_and_me(client, make_user, settings):
    make_user("sam", Role.SENSOR_OPERATOR)
    r = client.post("/api/auth/login", json={"name": "sam", "password": PASSWORD})
    assert r.status_code == 200
    assert r.json()["name"] == "sam" and r.json()["role"] == "sensor_operator"
    set_cookie = r.headers["set-cookie"]
    assert set_cookie.startswith(f"{settings.cookie_name}=")
    assert "HttpOnly" in set_cookie
    assert "samesite=lax" in set_cookie.lower()
    assert "Max-Age=43200" in set_cookie and "Path=/" in set_cookie
    assert "secure" not in set_cookie.lower()
    me = client.get("/api/auth/me")  # the client's cookie jar sends the cookie
    assert me.status_code == 200 and me.json()["via"] == "cookie" and me.json()["name"] == "sam"
    assert "hash" not in r.text and "hash" not in me.text


def test_secure_cookie_flag(tmp_path, make_user):
    s = PortalSettings(data_dir=tmp_path / "x", secret_key="k" * 32, cookie_secure=True)
    app = FastAPI()
    db = Database(s.db_path)
    install(app, s, db)
    with db.session() as ses:
        ses.add(User(name="a", role=Role.OBSERVER, password_hash=security.hash_password(PASSWORD)))
    with TestClient(app) as c:
        r = c.post("/api/auth/login", json={"name": "a", "password": PASSWORD})
    assert r.status_code == 200 and "; Secure" in r.headers["set-cookie"]
    db.dispose()


def test_cookie_over_https_is_secure_without_the_setting(client, make_user):
    """A request that came over https (uvicorn's TLS, or X-Forwarded-Proto of a trusted proxy)
    gets a Secure cookie, set and cleared, whatever cookie_secure says."""
    make_user("h", Role.OBSERVER)
    client.base_url = "https://testserver"
    r = client.post("/api/auth/login", json={"name": "h", "password": PASSWORD})
    assert r.status_code == 200 and "; Secure" in r.headers["set-cookie"]
    r = client.post("/api/auth/logout")
    assert r.status_code == 204 and "; Secure" in r.headers["set-cookie"]


def test_no_credentials_is_401_with_bearer_challenge(client):
    r = client.get("/api/auth/me")
    assert r.status_code == 401
    assert r.headers["www-authenticate"] == "Bearer"
    assert r.json()["detail"]["error"] == "unauthorized"


@pytest.mark.parametrize("header", ["Bearer nope", "Basic dXNlcjpwYXNz", "Bearer", "Bearer  "])
def test_bad_authorization_header_is_401(client, header):
    r = client.get("/api/auth/me", headers={"Authorization": header})
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"


def test_tampered_cookie_is_401(client, settings):
    client.cookies.set(settings.cookie_name, "abc.def.ghi")
    assert client.get("/api/auth/me").status_code == 401


def test_cookie_signature_and_age():
    value = security.sign_cookie("s" * 32, "tok")
    assert security.read_cookie("s" * 32, value, 60) == "tok"
    assert security.read_cookie("t" * 32, value, 60) is None  # other key
    assert security.read_cookie("s" * 32, value, -1) is None  # older than max age


def test_wrong_password_and_unknown_name_look_the_same(client, make_user):
    make_user("obs", Role.OBSERVER)
    wrong = client.post("/api/auth/token", data=_form("obs", "not-the-password"))
    unknown = client.post("/api/auth/token", data=_form("nobody", PASSWORD))
    cookie = client.post("/api/auth/login", json={"name": "obs", "password": "bad-password"})
    for r in (wrong, unknown, cookie):
        assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    assert wrong.json() == unknown.json()
    assert "set-cookie" not in cookie.headers


def test_disabled_user_cannot_log_in(client, make_user):
    make_user("off", Role.PLANNER, disabled=True)
    assert client.post("/api/auth/token", data=_form("off")).status_code == 401
    r = client.post("/api/auth/login", json={"name": "off", "password": PASSWORD})
    assert r.status_code == 401


def test_disabled_users_existing_token_stops_working(client, make_user, bearer, db):
    make_user("pl", Role.PLANNER)
    h = bearer("pl")
    assert client.get("/api/auth/me", headers=h).status_code == 200
    with db.session() as s:
        s.execute(update(User).where(User.name == "pl").values(disabled=True))
    assert client.get("/api/auth/me", headers=h).status_code == 401


def test_logout_revokes_bearer_token(client, make_user, bearer, db):
    make_user("o", Role.OBSERVER)
    h = bearer("o")
    r = client.post("/api/auth/logout", headers=h)
    assert r.status_code == 204
    assert client.get("/api/auth/me", headers=h).status_code == 401
    with db.session() as s:
        assert s.scalars(select(Token)).all() == []


def test_logout_clears_and_revokes_cookie(client, make_user, settings):
    make_user("c", Role.OBSERVER)
    client.post("/api/auth/login", json={"name": "c", "password": PASSWORD})
    old = client.cookies.get(settings.cookie_name)
    r = client.post("/api/auth/logout")
    assert r.status_code == 204
    sc = r.headers["set-cookie"].lower()
    assert sc.startswith(f"{settings.cookie_name}=") and "max-age=0" in sc
    assert client.get("/api/auth/me").status_code == 401  # jar cleared
    client.cookies.set(settings.cookie_name, old)  # replaying the old cookie fails too
    assert client.get("/api/auth/me").status_code == 401


def test_logout_needs_credentials(client):
    assert client.post("/api/auth/logout").status_code == 401


def test_tokens_stored_as_sha256_only(client, make_user, settings, db):
    make_user("t", Role.OBSERVER)
    raw = client.post("/api/auth/token", data=_form("t")).json()["access_token"]
    with db.session() as s:
        tok = s.scalars(select(Token)).one()
        assert tok.token_hash == security.token_digest(raw) and tok.kind == "bearer"
        assert tok.expires_at - tok.created_at == timedelta(seconds=43200)
    db.dispose()  # checkpoint the WAL so the main file holds everything
    blob = b"".join(p.read_bytes() for p in settings.data_dir.glob("portal.sqlite3*"))
    assert raw.encode() not in blob and PASSWORD.encode() not in blob


def test_expired_token_is_401(client, make_user, bearer, db):
    make_user("e", Role.OBSERVER)
    h = bearer("e")
    with db.session() as s:
        s.execute(update(Token).values(expires_at=security.utcnow() - timedelta(seconds=1)))
    assert client.get("/api/auth/me", headers=h).status_code == 401


def test_passwords_stored_as_argon2(client, make_user, db):
    make_user("a", Role.OBSERVER)
    with db.session() as s:
        stored = s.scalars(select(User.password_hash)).one()
    assert stored.startswith("$argon2id$") and PASSWORD not in stored


def test_rehash_on_login_when_cost_changed(client, db):
    slow = security.make_hasher(time_cost=2, memory_kib=2048, parallelism=1)
    with db.session() as s:
        s.add(User(name="r", role=Role.OBSERVER, password_hash=slow.hash(PASSWORD)))
    assert client.post("/api/auth/token", data=_form("r")).status_code == 200
    with db.session() as s:
        stored = s.scalars(select(User.password_hash)).one()
    assert stored.startswith("$argon2id$v=19$m=1024,t=1,p=1$")
    assert client.post("/api/auth/token", data=_form("r")).status_code == 200


def test_verify_password_reports_rehash():
    fast = security.make_hasher(1, 1024, 1)
    other = security.make_hasher(1, 2048, 1)
    h = fast.hash("pw-123456")
    assert security.verify_password(h, "pw-123456", fast) == (True, None)
    assert security.verify_password(h, "wrong", fast) == (False, None)
    assert security.verify_password("not-a-hash", "x", fast) == (False, None)
    ok, new = security.verify_password(h, "pw-123456", other)
    assert ok and new is not None and new.startswith("$argon2id$v=19$m=2048")


def test_new_password_and_tokens_are_random():
    pws = {security.new_password() for _ in range(50)}
    assert len(pws) == 50 and all(len(p) == 16 and p.isalnum() for p in pws)
    assert security.new_token() != security.new_token()


def test_database_is_wal_and_versioned(db):
    db.create_all()
    db.create_all()  # idempotent
    assert db.journal_mode() == "wal"
    with db.session() as s:
        assert s.scalars(select(SchemaVersion.version)).all() == [SCHEMA_VERSION]
        s.execute(update(SchemaVersion).values(version=SCHEMA_VERSION + 1))
    with pytest.raises(SchemaMismatch):
        db.create_all()


# -- throttle ---------------------------------------------------------------------------------


def test_throttle_delays_the_fourth_failure_and_refuses_the_eleventh(client, app, make_user):
    make_user("victim", Role.OBSERVER)
    decisions = []
    throttle = app.state.login_throttle
    real_attempt = throttle.attempt

    def spy(name, ip):
        decisions.append(real_attempt(name, ip))
        return decisions[-1]

    throttle.attempt = spy
    elapsed = []
    codes = []
    for _ in range(11):
        t0 = time.perf_counter()
        r = client.post("/api/auth/token", data=_form("victim", "wrong-password"))
        elapsed.append(time.perf_counter() - t0)
        codes.append(r.status_code)
    assert codes == [401] * 10 + [429]
    assert [d.delay_s for d in decisions[:3]] == [0.0, 0.0, 0.0]
    # 4th..10th: 0.05 s doubling, capped at 0.2 s
    assert [d.delay_s for d in decisions[3:10]] == [0.05, 0.1, 0.2, 0.2, 0.2, 0.2, 0.2]
    assert elapsed[3] >= 0.05 and elapsed[5] >= 0.2
    assert r.headers["retry-after"].isdigit() and 1 <= int(r.headers["retry-after"]) <= 600
    assert r.json()["detail"]["error"] == "too_many_attempts"
    # locked out: even the right password is refused
    assert client.post("/api/auth/token", data=_form("victim")).status_code == 429


def test_success_clears_the_names_failures(client, make_user, app):
    make_user("u", Role.OBSERVER)
    for _ in range(3):
        client.post("/api/auth/login", json={"name": "u", "password": "wrong-pass"})
    assert app.state.login_throttle.check("u", None).delay_s == 0.05
    assert (
        client.post("/api/auth/login", json={"name": "u", "password": PASSWORD}).status_code == 200
    )
    assert app.state.login_throttle.check("u", None).delay_s == 0.0


class FakeClock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


def test_throttle_policy_unit():
    clock = FakeClock()
    th = security.LoginThrottle(clock=clock)
    assert th.check("x", "1.2.3.4") == security.ThrottleDecision()
    delays = []
    for _ in range(10):
        delays.append(th.attempt("x", "1.2.3.4").delay_s)
        clock.t += 1.0
    assert delays == [0, 0, 0, 0.5, 1.0, 2.0, 4.0, 5.0, 5.0, 5.0]
    d = th.attempt("x", "1.2.3.4")
    # oldest of the 10 failures was at t=1000; the window frees it at 1600; now is 1010
    assert d.retry_after_s == 590
    clock.t = 1600.0
    assert th.check("x", None).retry_after_s is None and th.check("x", None).delay_s == 5.0
    clock.t = 2000.0  # all failures left the window
    assert th.check("x", "1.2.3.4") == security.ThrottleDecision()


def test_throttle_counts_per_ip_across_names():
    clock = FakeClock()
    th = security.LoginThrottle(clock=clock)
    for i in range(100):  # guessing across accounts from one address
        th.attempt(f"user{i}", "9.9.9.9")
    assert th.check("fresh", "9.9.9.9").retry_after_s is not None
    assert th.check("fresh", "8.8.8.8") == security.ThrottleDecision()
    th.succeeded("user99", "9.9.9.9")  # withdraws one IP failure only
    assert th.check("fresh", "9.9.9.9").delay_s == 5.0


def test_one_trainee_locked_out_does_not_lock_the_classroom_address():
    """A classroom behind one address: ten wrong passwords lock that account only; the
    instructor at the same address logs in without delay; the address slows down only after
    30 failures (spread over accounts)."""
    clock = FakeClock()
    th = security.LoginThrottle(clock=clock)
    for _ in range(10):
        th.attempt("vop2", "10.0.0.1")
    assert th.check("vop2", "10.0.0.1").retry_after_s is not None
    assert th.check("instructor", "10.0.0.1") == security.ThrottleDecision()
    for i in range(20):
        th.attempt(f"other{i}", "10.0.0.1")
    assert th.check("instructor", "10.0.0.1").delay_s == 0.5  # 30 from the address: slowed


# -- websockets -----------------------------------------------------------------------------


@pytest.fixture
def ws_app(app):
    @app.websocket("/ws/whoami")
    async def whoami(websocket: WebSocket):
        user = await user_from_websocket(websocket)
        if user is None:
            await websocket.close(code=4401)
            return
        await websocket.accept()
        await websocket.send_json({"name": user.name, "via": user.via})
        await websocket.close()

    return app


def test_websocket_user_by_cookie_or_query_token(ws_app, make_user, bearer):
    make_user("w", Role.OBSERVER)
    token = bearer("w")["Authorization"].split()[1]
    with TestClient(ws_app) as c:
        with c.websocket_connect(f"/ws/whoami?token={token}") as ws:
            assert ws.receive_json() == {"name": "w", "via": "bearer"}
        c.post("/api/auth/login", json={"name": "w", "password": PASSWORD})
        with c.websocket_connect("/ws/whoami") as ws:
            assert ws.receive_json() == {"name": "w", "via": "cookie"}


def test_websocket_without_credentials_is_closed(ws_app):
    from starlette.websockets import WebSocketDisconnect

    with TestClient(ws_app) as c, pytest.raises(WebSocketDisconnect) as exc:
        with c.websocket_connect("/ws/whoami?token=bogus") as ws:
            ws.receive_json()
    assert exc.value.code == 4401


def test_cookie_requests_from_another_site_are_refused(client, make_user):
    """CSRF guard: a state-changing cookie request whose Origin names another site is a 403;
    the same origin, no Origin (non-browser clients) and bearer tokens pass."""
    make_user("carol", "instructor")
    cross = {"Origin": "http://evil.example"}
    r = client.post("/api/auth/login", json={"name": "carol", "password": PASSWORD}, headers=cross)
    assert r.status_code == 403 and "cross-site" in r.json()["detail"]["reason"]
    assert "uastb_session" not in r.cookies  # no session was opened
    same = {"Origin": "http://testserver"}
    r = client.post("/api/auth/login", json={"name": "carol", "password": PASSWORD}, headers=same)
    assert r.status_code == 200
    body = {"name": "mallory", "role": "instructor", "password": "mallory-password-1"}
    r = client.post("/api/users", json=body, headers=cross)
    assert r.status_code == 403  # the forged account creation did not happen …
    assert "mallory" not in [u["name"] for u in client.get("/api/users").json()]
    r = client.post("/api/users", json=body | {"role": "observer"}, headers={"Origin": "null"})
    assert r.status_code == 403
    assert client.get("/api/users", headers=cross).status_code == 200  # reads are harmless
    r = client.post("/api/users", json=body | {"role": "observer"}, headers=same)
    assert r.status_code == 201  # … while the portal's own pages may


@pytest.mark.timeout(30)  # a socket left open would block receive_json for ever
@pytest.mark.parametrize(
    "change",
    [{"disabled": True}, {"role": "planner"}, {"reset_password": True}, None],
    ids=["disabled", "demoted", "new-password", "deleted"],
)
def test_an_account_change_ends_its_open_websockets(app, make_user, instructor, change):
    """A stream keeps the role it was opened with, so changing the account ends it (4401)."""
    from starlette.websockets import WebSocketDisconnect

    @app.websocket("/ws/stream")
    async def stream(websocket: WebSocket):
        user = await websocket_user(websocket, Perm.VIEW_MAP, "view the map")
        if user is None:
            return
        await websocket.accept()
        await websocket.send_json({"name": user.name})
        with contextlib.suppress(WebSocketDisconnect, RuntimeError):
            while True:
                await websocket.receive_text()

    make_user("watch", Role.OBSERVER)
    make_user("other", Role.OBSERVER)
    with TestClient(app) as c:
        token = c.post("/api/auth/token", data={"username": "watch", "password": PASSWORD})
        other = c.post("/api/auth/token", data={"username": "other", "password": PASSWORD})
        with (
            c.websocket_connect(f"/ws/stream?token={token.json()['access_token']}") as ws,
            c.websocket_connect(f"/ws/stream?token={other.json()['access_token']}") as ws2,
        ):
            assert ws.receive_json() == {"name": "watch"} and ws2.receive_json()["name"] == "other"
            if change is None:
                r = c.delete("/api/users/watch", headers=instructor)
            else:
                r = c.patch("/api/users/watch", headers=instructor, json=change)
            assert r.status_code in (200, 204), r.text
            with pytest.raises(WebSocketDisconnect) as closed:
                ws.receive_json()
            assert closed.value.code == 4401 and "account" in closed.value.reason
            ws2.send_text("still here")  # another account's stream goes on
            assert app.state.open_sockets.of("other")

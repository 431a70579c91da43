"""Users CRUD (manage_users), 403 reasons per role, last-instructor guard, CLI and bootstrap."""

from __future__ import annotations

import io

import pytest
from sqlalchemy import select

from uastb.portal.db import Database, User
from uastb.portal.roles import Perm, Role, explain, has_perm
from uastb.portal.users_cli import add_user, bootstrap_instructor, users_main

PASSWORD = "correct-horse-battery"  # the default of the make_user fixture (conftest)

ROUTES = [
    ("GET", "/api/users", None),
    ("POST", "/api/users", {"name": "newbie", "role": "observer"}),
    ("PATCH", "/api/users/ina", {"role": "planner"}),
    ("DELETE", "/api/users/ina", None),
]
NON_MANAGERS = [r for r in Role if not has_perm(r, Perm.MANAGE_USERS)]


def _call(client, method, url, body, headers):
    return client.request(method, url, json=body, headers=headers)


def test_crud_as_instructor(client, instructor, bearer):
    r = client.post(
        "/api/users",
        json={"name": "vic", "role": "vehicle_operator", "password": "vic-pass-1"},
        headers=instructor,
    )
    assert r.status_code == 201
    assert r.json()["generated_password"] is None and "vic-pass-1" not in r.text
    r = client.post("/api/users", json={"name": "obs", "role": "observer"}, headers=instructor)
    assert r.status_code == 201
    generated = r.json()["generated_password"]
    assert isinstance(generated, str) and len(generated) == 16
    bearer("obs", generated)  # the generated password works

    listed = client.get("/api/users", headers=instructor)
    assert listed.status_code == 200
    assert [(u["name"], u["role"]) for u in listed.json()] == [
        ("ina", "instructor"),
        ("obs", "observer"),
        ("vic", "vehicle_operator"),
    ]
    assert generated not in listed.text  # shown once only

    r = client.patch("/api/users/vic", json={"role": "sensor_operator"}, headers=instructor)
    assert r.status_code == 200 and r.json()["role"] == "sensor_operator"
    assert client.get("/api/auth/me", headers=bearer("vic", "vic-pass-1")).json()["role"] == (
        "sensor_operator"
    )

    r = client.delete("/api/users/vic", headers=instructor)
    assert r.status_code == 204
    assert client.delete("/api/users/vic", headers=instructor).status_code == 404
    assert client.patch("/api/users/vic", json={}, headers=instructor).status_code == 404
    assert [u["name"] for u in client.get("/api/users", headers=instructor).json()] == [
        "ina",
        "obs",
    ]


def test_password_reset_revokes_logins(client, instructor, make_user, bearer):
    make_user("pat", Role.PLANNER)
    old = bearer("pat")
    r = client.patch("/api/users/pat", json={"reset_password": True}, headers=instructor)
    assert r.status_code == 200
    new_pw = r.json()["generated_password"]
    assert len(new_pw) == 16
    assert client.get("/api/auth/me", headers=old).status_code == 401
    assert (
        client.post("/api/auth/token", data={"username": "pat", "password": PASSWORD}).status_code
        == 401
    )
    bearer("pat", new_pw)
    r = client.patch("/api/users/pat", json={"password": "chosen-pw-99"}, headers=instructor)
    assert r.status_code == 200 and r.json()["generated_password"] is None
    bearer("pat", "chosen-pw-99")


def test_disable_and_enable(client, instructor, make_user, bearer):
    make_user("d", Role.OBSERVER)
    h = bearer("d")
    r = client.patch("/api/users/d", json={"disabled": True}, headers=instructor)
    assert r.status_code == 200 and r.json()["disabled"] is True
    assert client.get("/api/auth/me", headers=h).status_code == 401
    client.patch("/api/users/d", json={"disabled": False}, headers=instructor)
    bearer("d")


@pytest.mark.parametrize(
    "body",
    [
        {"name": "bad name", "role": "observer"},
        {"name": "", "role": "observer"},
        {"name": "x" * 65, "role": "observer"},
        {"name": "ok", "role": "pilot"},
        {"name": "ok", "role": "observer", "password": "short"},
        {"name": "ok", "role": "observer", "password_hash": "$argon2id$..."},
    ],
)
def test_create_validation(client, instructor, body):
    assert client.post("/api/users", json=body, headers=instructor).status_code == 422


def test_create_duplicate_is_409(client, instructor):
    body = {"name": "ina", "role": "observer"}
    r = client.post("/api/users", json=body, headers=instructor)
    assert r.status_code == 409 and r.json()["detail"]["error"] == "exists"


def test_patch_rejects_two_password_sources(client, instructor):
    body = {"password": "abcdefgh1", "reset_password": True}
    assert client.patch("/api/users/ina", json=body, headers=instructor).status_code == 422


@pytest.mark.parametrize("role", NON_MANAGERS)
@pytest.mark.parametrize(("method", "url", "body"), ROUTES)
def test_non_managers_get_403_with_reason(
    client, instructor, make_user, bearer, role, method, url, body
):
    make_user("someone", role)
    r = _call(client, method, url, body, bearer("someone"))
    assert r.status_code == 403
    detail = r.json()["detail"]
    assert detail["error"] == "forbidden" and detail["required"] == "manage_users"
    assert detail["reason"] == explain(role, Perm.MANAGE_USERS)
    assert f"role '{role}' lacks permission 'manage_users'" in detail["reason"]


def test_non_managers_are_the_four_trainee_roles():
    assert set(NON_MANAGERS) == {
        Role.VEHICLE_OPERATOR,
        Role.SENSOR_OPERATOR,
        Role.OBSERVER,
        Role.PLANNER,
    }


@pytest.mark.parametrize(("method", "url", "body"), ROUTES)
def test_users_routes_need_authentication(client, method, url, body):
    r = _call(client, method, url, body, {})
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"


def test_mission_commander_manages_users(client, instructor, make_user, bearer):
    make_user("mc", Role.MISSION_COMMANDER)
    h = bearer("mc")
    assert client.get("/api/users", headers=h).status_code == 200
    assert (
        client.post("/api/users", json={"name": "n", "role": "observer"}, headers=h).status_code
        == 201
    )


def test_a_mission_commander_cannot_make_or_touch_instructors(
    client, instructor, make_user, bearer
):
    """It manages trainees, but creating, promoting (itself too), editing or deleting an
    instructor account is refused with the reason; the instructor's account is unchanged."""
    make_user("mc2", Role.MISSION_COMMANDER)
    make_user("trainee", Role.OBSERVER)
    h = bearer("mc2")
    refused = [
        client.post("/api/users", json={"name": "boss", "role": "instructor"}, headers=h),
        client.patch("/api/users/mc2", json={"role": "instructor"}, headers=h),
        client.patch("/api/users/trainee", json={"role": "instructor"}, headers=h),
        client.patch("/api/users/ina", json={"disabled": True}, headers=h),
        client.patch("/api/users/ina", json={"reset_password": True}, headers=h),
        client.delete("/api/users/ina", headers=h),
    ]
    for r in refused:
        assert r.status_code == 403, r.text
        assert "only an instructor may" in r.json()["detail"]["reason"]
    users = {u["name"]: u for u in client.get("/api/users", headers=h).json()}
    assert "boss" not in users and users["mc2"]["role"] == "mission_commander"
    assert users["ina"]["disabled"] is False and users["trainee"]["role"] == "observer"
    ok = client.patch("/api/users/trainee", json={"role": "vehicle_operator"}, headers=h)
    assert ok.status_code == 200  # trainees it still manages
    # an instructor may do all of it
    r = client.patch("/api/users/mc2", json={"role": "instructor"}, headers=instructor)
    assert r.status_code == 200


def test_unknown_fields_in_a_body_are_refused(client, instructor):
    body = {"name": "x", "role": "observer", "admin": True}
    r = client.post("/api/users", json=body, headers=instructor)
    assert r.status_code == 422 and "admin" in r.text


def test_last_instructor_is_protected(client, instructor, make_user, bearer):
    for body in ({"role": "observer"}, {"disabled": True}):
        r = client.patch("/api/users/ina", json=body, headers=instructor)
        assert r.status_code == 409 and r.json()["detail"]["error"] == "last_instructor"
    r = client.delete("/api/users/ina", headers=instructor)
    assert r.status_code == 409 and "last enabled instructor" in r.json()["detail"]["reason"]
    # a second instructor lets one go, then the other is the last again
    make_user("ivy", Role.INSTRUCTOR)
    assert (
        client.patch("/api/users/ivy", json={"role": "observer"}, headers=instructor).status_code
        == 200
    )
    assert client.delete("/api/users/ina", headers=instructor).status_code == 409
    make_user("ian", Role.INSTRUCTOR)
    assert client.delete("/api/users/ina", headers=instructor).status_code == 204
    # a disabled instructor does not count
    make_user("old", Role.INSTRUCTOR, disabled=True)
    h = bearer("ian")
    assert client.delete("/api/users/ian", headers=h).status_code == 409
    assert client.patch("/api/users/ian", json={"role": "instructor"}, headers=h).status_code == 200


def test_no_secret_in_any_response(client, instructor, make_user, bearer):
    make_user("vo", Role.VEHICLE_OPERATOR)
    texts = [
        client.get("/api/users", headers=instructor).text,
        client.post("/api/users", json={"name": "a", "role": "observer"}, headers=instructor).text,
        client.post(
            "/api/users",
            json={"name": "b", "role": "planner", "password": "given-pass-1"},
            headers=instructor,
        ).text,
        client.patch("/api/users/a", json={"reset_password": True}, headers=instructor).text,
        client.patch("/api/users/b", json={"password": "other-pass-2"}, headers=instructor).text,
        client.get("/api/auth/me", headers=instructor).text,
        client.post("/api/auth/login", json={"name": "vo", "password": PASSWORD}).text,
        client.post("/api/auth/token", data={"username": "vo", "password": "nope"}).text,
        client.get("/api/users", headers=bearer("vo")).text,
        client.delete("/api/users/a", headers=instructor).text,
    ]
    for text in texts:
        assert "hash" not in text and "$argon2" not in text
        assert PASSWORD not in text and "given-pass-1" not in text and "other-pass-2" not in text


# -- CLI and bootstrap --------------------------------------------------------------------------


def _run(argv, data_dir, stdin=""):
    out = io.StringIO()
    rc = users_main(argv, data_dir=data_dir, stdin=io.StringIO(stdin), stdout=out)
    return rc, out.getvalue()


def test_users_main_add_list_passwd(tmp_path, client, bearer):
    rc, out = _run(
        ["users", "add", "vic", "--role", "vehicle_operator"], tmp_path, "  pw-from-stdin \n"
    )
    assert rc == 0 and "added vic" in out
    rc, out = _run(["add", "olga", "--role", "observer"], tmp_path, "olga-pass-1\n")
    assert rc == 0
    rc, out = _run(["list"], tmp_path)
    assert rc == 0 and out.splitlines() == ["olga\tobserver", "vic\tvehicle_operator"]
    bearer("vic", "pw-from-stdin")  # stripped
    rc, _ = _run(["passwd", "vic"], tmp_path, "brand-new-pw\n")
    assert rc == 0
    assert (
        client.post(
            "/api/auth/token", data={"username": "vic", "password": "pw-from-stdin"}
        ).status_code
        == 401
    )
    bearer("vic", "brand-new-pw")


@pytest.mark.parametrize(
    ("argv", "stdin", "rc"),
    [
        (["add", "x", "--role", "observer"], "\n", 1),  # empty password
        (["add", "x", "--role", "observer"], "   \n", 1),  # blank after strip
        (["add", "x", "--role", "observer"], "short\n", 1),
        (["add", "x", "--role", "pilot"], "long-enough-1\n", 2),  # argparse choices
        (["add", "bad name", "--role", "observer"], "long-enough-1\n", 1),
        (["passwd", "ghost"], "long-enough-1\n", 2),  # no database here at all
        (["frobnicate"], "", 2),
        (["add", "x"], "long-enough-1\n", 2),  # --role missing
    ],
)
def test_users_main_refuses(tmp_path, argv, stdin, rc):
    assert _run(argv, tmp_path, stdin)[0] == rc
    listed, out = _run(["list"], tmp_path)
    assert out == "" and listed in (0, 2)  # nothing added (2: not even a database made)


def test_users_main_duplicate(tmp_path):
    assert _run(["add", "x", "--role", "observer"], tmp_path, "long-enough-1\n")[0] == 0
    assert _run(["add", "x", "--role", "planner"], tmp_path, "long-enough-2\n")[0] == 1


def test_users_main_data_dir_option(tmp_path):
    d = tmp_path / "elsewhere"
    rc = users_main(
        ["--data-dir", str(d), "add", "z", "--role", "planner"],
        stdin=io.StringIO("long-enough-1\n"),
        stdout=io.StringIO(),
    )
    assert rc == 0 and (d / "portal.sqlite3").exists()


def test_add_user_hashes_with_argon2(tmp_path):
    add_user(tmp_path, "h", "observer", "long-enough-1")
    db = Database.in_dir(tmp_path)
    with db.session() as s:
        stored = s.scalars(select(User.password_hash)).one()
    db.dispose()
    assert stored.startswith("$argon2")


def test_bootstrap_creates_one_instructor_once(db, client, bearer):
    pw = bootstrap_instructor(db)
    assert isinstance(pw, str) and len(pw) == 16
    assert bootstrap_instructor(db) is None
    with db.session() as s:
        users = s.scalars(select(User)).all()
        assert [(u.name, u.role, u.disabled) for u in users] == [
            ("instructor", Role.INSTRUCTOR, False)
        ]
        assert users[0].password_hash.startswith("$argon2")
    me = client.get("/api/auth/me", headers=bearer("instructor", pw)).json()
    assert me["role"] == "instructor"


def test_bootstrap_skips_when_any_user_exists(db, make_user):
    make_user("only", Role.PLANNER)
    assert bootstrap_instructor(db) is None


def test_bootstrap_passwords_differ(tmp_path):
    a, b = Database(tmp_path / "a.sqlite3"), Database(tmp_path / "b.sqlite3")
    pa, pb = bootstrap_instructor(a), bootstrap_instructor(b)
    a.dispose()
    b.dispose()
    assert pa and pb and pa != pb


def test_uastb_users_honours_the_data_dir_environment(tmp_path, monkeypatch):
    import io

    from uastb.cli import main

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("UASTB_DATA_DIR", str(tmp_path / "site"))
    monkeypatch.setattr("sys.stdin", io.StringIO("bob-password-123\n"))
    assert main(["users", "add", "bob", "--role", "observer"]) == 0
    assert (tmp_path / "site").is_dir() and not (tmp_path / "data").exists()
    assert main(["users", "list"]) == 0  # finds bob's database through the environment
    # an explicit --data-dir wins over the environment: none there, said so (exit 2), none made
    assert main(["users", "--data-dir", str(tmp_path / "other"), "list"]) == 2
    assert not (tmp_path / "other" / "portal.sqlite3").exists()


def test_passwd_for_an_unknown_user_says_so_before_reading_a_password(tmp_path, capsys):
    assert _run(["add", "amy", "--role", "observer"], tmp_path, "amy-password-1\n")[0] == 0
    assert _run(["passwd", "ghost"], tmp_path, "")[0] == 1  # no password given: still named
    assert "no user 'ghost'" in capsys.readouterr().err

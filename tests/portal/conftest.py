"""Fixtures for the accounts layer: a tiny FastAPI app with install(), on a real SQLite file."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from uastb.portal import security
from uastb.portal.db import Database, User
from uastb.portal.deps import PortalSettings, install
from uastb.portal.roles import Role

PASSWORD = "correct-horse-battery"
FAST = {
    # cheap argon2id for tests (the default costs ~90 ms per hash)
    "argon2_time_cost": 1,
    "argon2_memory_kib": 1024,
    "argon2_parallelism": 1,
    # tiny, but measurable, throttle delays
    "throttle_base_delay_s": 0.05,
    "throttle_max_delay_s": 0.2,
}


@pytest.fixture
def settings(tmp_path) -> PortalSettings:
    return PortalSettings(data_dir=tmp_path, secret_key="test-secret-key-0123456789abcdef", **FAST)


@pytest.fixture
def db(settings) -> Iterator[Database]:
    database = Database(settings.db_path)
    yield database
    database.dispose()


@pytest.fixture
def app(settings, db) -> FastAPI:
    application = FastAPI()
    install(application, settings, db)
    return application


@pytest.fixture
def client(app) -> Iterator[TestClient]:
    with TestClient(app) as c:
        yield c


@pytest.fixture
def make_user(app, db) -> Callable[..., None]:
    """Insert an account directly (hashing with the app's fast hasher)."""

    def _make(
        name: str, role: Role | str, password: str = PASSWORD, disabled: bool = False
    ) -> None:
        pw_hash = security.hash_password(password, app.state.password_hasher)
        with db.session() as s:
            s.add(User(name=name, role=Role(role), password_hash=pw_hash, disabled=disabled))

    return _make


@pytest.fixture
def bearer(client) -> Callable[..., dict[str, str]]:
    """Log in through /api/auth/token and return the Authorization header."""

    def _bearer(name: str, password: str = PASSWORD) -> dict[str, str]:
        r = client.post("/api/auth/token", data={"username": name, "password": password})
        assert r.status_code == 200, r.text
        return {"Authorization": f"Bearer {r.json()['access_token']}"}

    return _bearer


@pytest.fixture
def instructor(make_user, bearer) -> dict[str, str]:
    """An instructor account 'ina' and its bearer header."""
    make_user("ina", Role.INSTRUCTOR)
    return bearer("ina")

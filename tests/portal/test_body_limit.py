"""Every request body is limited (1 MiB by default): over it, 413 naming the limit, before any
route parses it — declared or chunked — and the portal goes on serving."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from uastb.portal.app import create_app
from uastb.portal.bodylimit import MAX_BODY_BYTES
from uastb.portal.deps import PortalSettings


@pytest.fixture
def client(tmp_path: Path):
    settings = PortalSettings(data_dir=tmp_path, secret_key="k" * 32, max_body_bytes=10_000)
    with TestClient(create_app(settings)) as c:
        yield c


def _refused(r) -> None:
    assert r.status_code == 413, r.text
    detail = r.json()["detail"]
    assert detail["limit"] == "max_body_bytes" and detail["max"] == 10_000


def test_a_body_over_the_limit_is_refused_with_the_limit_named(client):
    big = '{"name": "x", "password": "' + "a" * 20_000 + '"}'
    _refused(
        client.post("/api/auth/login", content=big, headers={"content-type": "application/json"})
    )
    # chunked (no Content-Length): read up to the limit, then refused
    chunks = (b"x" * 4096 for _ in range(5))
    _refused(client.post("/api/auth/login", content=chunks))
    # under the limit the route answers as usual, and the portal is fine
    r = client.post("/api/auth/login", json={"name": "nobody", "password": "wrong-password"})
    assert r.status_code == 401
    assert client.get("/api/health").json()["ok"]


def test_the_default_limit_is_one_mebibyte():
    assert MAX_BODY_BYTES == 1 << 20
    assert PortalSettings(data_dir=Path("."), secret_key="k" * 32).max_body_bytes == 1 << 20

"""The HCI's pages: served to signed-in browsers; without a session a redirect to the login page
that comes back (the page itself would have fetched /api/auth/me, got 401 and gone there)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from uastb.portal.app import create_app
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.deps import PortalSettings
from uastb.portal.users_cli import bootstrap_instructor


@pytest.fixture
def client(tmp_path: Path):
    settings = PortalSettings(data_dir=tmp_path, secret_key="k" * 32)
    password = bootstrap_instructor(Database(tmp_path / DB_FILENAME))
    with TestClient(create_app(settings), follow_redirects=False) as c:
        c.password = password
        yield c


@pytest.mark.parametrize(
    ("path", "back"),
    [
        ("/lobby", "%2Flobby"),
        ("/hci/3?rate_hz=10", "%2Fhci%2F3%3Frate_hz%3D10"),
        ("/replay/2", "%2Freplay%2F2"),
        ("/instructor", "%2Finstructor"),
    ],
)
def test_pages_send_a_stranger_to_the_login_and_back(client, path, back):
    r = client.get(path)
    assert r.status_code == 303 and r.headers["location"] == f"/login?next={back}"
    assert client.get("/login").status_code == 200  # the login page itself is open
    client.cookies.set("uastb_session", "forged")
    assert client.get(path).status_code == 303
    client.cookies.clear()


def test_pages_are_served_after_login_and_not_after_logout(client):
    r = client.post("/api/auth/login", json={"name": "instructor", "password": client.password})
    assert r.status_code == 200, r.text
    for path in ("/lobby", "/hci/1", "/replay/1", "/instructor"):
        page = client.get(path)
        assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    client.post("/api/auth/logout")
    assert client.get("/lobby").status_code == 303


@pytest.mark.parametrize("path", ["/docs", "/redoc"])
def test_api_docs_work_with_no_internet(client, path):
    """/docs and /redoc load only the portal's own vendored assets (no CDN), and they are there."""
    page = client.get(path)
    assert page.status_code == 200
    urls = re.findall(r"""(?:src|href|url)\s*[=:(]\s*['"]([^'"]+)['"]""", page.text)
    assert urls and all(u.startswith("/") for u in urls), urls  # nothing off the portal
    for url in urls:
        if url.startswith("/static/"):
            assert client.get(url).status_code == 200, url
    assert client.get(client.app.openapi_url).json()["info"]["title"]

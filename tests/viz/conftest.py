"""Fixtures of the 3D-view tests: the real portal (create_app + install_view3d) on loopback."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest

from portal_server import RunningPortal, fast_settings, serving
from uastb.portal import security
from uastb.portal.app import create_app
from uastb.portal.db import DB_FILENAME, Database
from uastb.portal.users_cli import add_user, bootstrap_instructor
from uastb.portal.view3d_service import install_view3d

FAST_HASHER = security.make_hasher(1, 1024, 1)
USERS = {
    "obs": "observer",
    "obs2": "observer",
    "plan": "planner",
    "sop": "sensor_operator",
    "nobody": "observer",  # holds no seat
}
SECRET = "viz-tests-secret-key-0123456789"


@pytest.fixture(scope="package")
def portal(tmp_path_factory) -> Iterator[RunningPortal]:
    """The real portal with the 3D view installed and one running Kabul session, in which obs,
    obs2 and plan sit as observer/observer/planner and sop as sensor operator of UAV 2."""
    data = tmp_path_factory.mktemp("viz-portal")
    settings = fast_settings(data, SECRET)
    passwords = {"instructor": bootstrap_instructor(Database(data / DB_FILENAME), FAST_HASHER)}
    for name, role in USERS.items():
        add_user(data, name, role, f"pw-{name}-1234", FAST_HASHER)
        passwords[name] = f"pw-{name}-1234"
    app = create_app(settings)
    install_view3d(app, rate_hz=10.0)
    with serving(app, "viz-portal") as url, httpx.Client(base_url=url, timeout=10) as api:
        p = RunningPortal(url, passwords, api, app)
        inst = p.bearer("instructor")
        r = api.post("/api/sessions", headers=inst, json={"scenario": "kabul", "time_scale": 4})
        r.raise_for_status()
        p.session_id = sid = r.json()["id"]
        api.post(f"/api/sessions/{sid}/start", headers=inst).raise_for_status()
        for name, body in (
            ("obs", {"position": "observer"}),
            ("obs2", {"position": "observer"}),
            ("plan", {"position": "planner"}),
            ("sop", {"position": "sensor_operator", "uav_id": 2}),
        ):
            api.post(
                f"/api/sessions/{sid}/join", headers=p.bearer(name), json=body
            ).raise_for_status()
        try:
            yield p
        finally:
            api.post(f"/api/sessions/{sid}/stop", headers=inst)

"""GET /api/meta serves the server's own tables (roles, seats, event kinds, defaults), and the
browser keeps no copy of them (issue 15 item 6)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from uastb.domain.defaults import DEFAULT_ALT_M, LINK_LOST_S
from uastb.domain.seat import PER_UAV, SESSION_POSITIONS, Position, Seat
from uastb.portal.app import create_app
from uastb.portal.deps import PortalSettings
from uastb.portal.roles import PERMISSIONS, POSITION_ROLES, SCOPED_PERMS, Perm, Role
from uastb.record.events import HANDOFF_KINDS, SEAT_KINDS, EventKind

WEB_JS = Path(__file__).resolve().parents[2] / "web" / "js"


@pytest.fixture
def client(tmp_path: Path):
    """The whole portal (the router as create_app registers it), signed in as nobody."""
    settings = PortalSettings(data_dir=tmp_path, secret_key="k" * 32)
    with TestClient(create_app(settings), follow_redirects=False) as c:
        yield c


def test_meta_needs_no_sign_in_and_serves_the_role_table(client):
    r = client.get("/api/meta")
    assert r.status_code == 200
    m = r.json()
    assert m["roles"] == [r.value for r in Role]
    assert {Role(k): frozenset(map(Perm, v)) for k, v in m["permissions"].items()} == PERMISSIONS
    assert {
        Position(k): frozenset(map(Role, v)) for k, v in m["position_roles"].items()
    } == POSITION_ROLES
    assert m["positions"] == [p.value for p in Position]
    assert set(m["session_positions"]) == SESSION_POSITIONS
    assert set(m["per_uav"]) == PER_UAV
    assert set(m["scoped_permissions"]) == SCOPED_PERMS
    assert set(m["command_roles"]) == {Role.INSTRUCTOR, Role.MISSION_COMMANDER}


def test_meta_serves_defaults_seat_keys_and_event_kinds(client):
    m = client.get("/api/meta").json()
    assert m["default_alt_m"] == DEFAULT_ALT_M == 1000.0
    assert m["link_lost_s"] == LINK_LOST_S == 3.0
    fmt = m["seat_key"]
    uav_key = fmt["per_uav"].format(position="vehicle_operator", uav=3)
    user_key = fmt["per_user"].format(position="observer", user="alice")
    assert uav_key == Seat.for_uav(Position.VEHICLE_OPERATOR, 3).key
    assert user_key == Seat.for_user(Position.OBSERVER, "alice").key
    assert Seat.parse(uav_key) == Seat.for_uav(Position.VEHICLE_OPERATOR, 3)
    assert uav_key.split(fmt["separator"]) == ["vehicle_operator", "3"]
    ev = m["events"]
    assert ev["kinds"] == [k.value for k in EventKind]
    assert set(ev["seat"]) == SEAT_KINDS
    assert set(ev["handoff"]) == HANDOFF_KINDS


def test_web_js_holds_no_copy_of_the_role_table():
    """No role → permission literal, no hand-written list of permissions or seat event kinds:
    the pages read them from /api/meta (web/js/meta.js)."""
    perm = "|".join(p.value for p in Perm)
    role = "|".join(r.value for r in Role)
    role_to_list = re.compile(rf"\b({role})\s*:\s*\[")  # instructor: [ … ]
    quoted_perm = re.compile(rf"[\"']({perm})[\"']\s*,\s*[\"']({perm})[\"']")  # "a", "b" lists
    seat_kinds = re.compile(r"[\"']join[\"']\s*,\s*[\"']leave[\"']")
    link_lost = re.compile(r"link_age_s\s*>\s*\d")
    for path in sorted(WEB_JS.rglob("*.js")):
        text = path.read_text(encoding="utf-8")
        name = path.relative_to(WEB_JS)
        assert not role_to_list.search(text), f"{name} maps a role to a literal list"
        assert not quoted_perm.search(text), f"{name} lists permissions by hand"
        assert not seat_kinds.search(text), f"{name} lists seat event kinds by hand"
        assert not link_lost.search(text), f"{name} has its own link-lost threshold"
    roles_js = (WEB_JS / "roles.js").read_text(encoding="utf-8")
    assert "/api/meta" in roles_js or 'from "./meta.js"' in roles_js

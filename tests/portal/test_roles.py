"""The permission matrix follows seed §5, positions follow permissions, explain() reads well."""

from __future__ import annotations

import subprocess
import sys

import pytest

from uastb.portal.roles import (
    PERMISSIONS,
    POSITION_ROLES,
    Perm,
    Position,
    Role,
    can_take,
    explain,
    has_perm,
    position_perms,
    roles_with,
    scoped,
)

P = Perm


def test_instructor_and_mission_commander_hold_everything():
    assert PERMISSIONS[Role.INSTRUCTOR] == frozenset(Perm)
    assert PERMISSIONS[Role.MISSION_COMMANDER] == frozenset(Perm)


def test_vehicle_operator():
    assert PERMISSIONS[Role.VEHICLE_OPERATOR] == {
        P.VIEW_MAP,
        P.VIEW_SENSOR,
        P.STEER_VEHICLE,
        P.UPLOAD_ROUTES,
        P.REQUEST_HANDOFF,
        P.GRANT_HANDOFF,
        P.CHAT,
        P.CREATE_SESSION,
    }


def test_sensor_operator():
    assert PERMISSIONS[Role.SENSOR_OPERATOR] == {
        P.VIEW_MAP,
        P.VIEW_SENSOR,
        P.STEER_PAYLOAD,
        P.REQUEST_HANDOFF,
        P.GRANT_HANDOFF,
        P.CHAT,
        P.CREATE_SESSION,
    }


def test_observer_and_planner():
    assert PERMISSIONS[Role.OBSERVER] == {P.VIEW_MAP, P.VIEW_SENSOR, P.CHAT}
    assert PERMISSIONS[Role.PLANNER] == {P.VIEW_MAP, P.CHAT}


def test_operators_cannot_steer_each_others_controls():
    assert not has_perm(Role.VEHICLE_OPERATOR, P.STEER_PAYLOAD)
    assert not has_perm(Role.SENSOR_OPERATOR, P.STEER_VEHICLE)
    assert not has_perm(Role.SENSOR_OPERATOR, P.UPLOAD_ROUTES)
    for role in (Role.VEHICLE_OPERATOR, Role.SENSOR_OPERATOR, Role.OBSERVER, Role.PLANNER):
        for perm in (P.MANAGE_USERS, P.VIEW_TRUTH, P.INJECT_EVENTS, P.COMMAND_SWARM):
            assert not has_perm(role, perm), (role, perm)


def test_table_covers_exactly_the_roles():
    assert set(PERMISSIONS) == set(Role)
    assert all(isinstance(p, Perm) for perms in PERMISSIONS.values() for p in perms)
    assert all(isinstance(v, frozenset) for v in PERMISSIONS.values())


def test_everyone_chats_and_views_the_map():
    for role in Role:
        assert has_perm(role, P.CHAT) and has_perm(role, P.VIEW_MAP)


def test_has_perm_accepts_strings_and_rejects_unknowns():
    assert has_perm("vehicle_operator", "steer_vehicle")
    assert not has_perm("pilot", "steer_vehicle")
    assert not has_perm("observer", "fly_to_the_moon")


def test_positions():
    assert set(POSITION_ROLES) == set(Position)
    assert POSITION_ROLES[Position.VEHICLE_OPERATOR] == {
        Role.VEHICLE_OPERATOR,
        Role.INSTRUCTOR,
        Role.MISSION_COMMANDER,
    }
    assert POSITION_ROLES[Position.SENSOR_OPERATOR] == {
        Role.SENSOR_OPERATOR,
        Role.INSTRUCTOR,
        Role.MISSION_COMMANDER,
    }
    assert POSITION_ROLES[Position.OBSERVER] == frozenset(Role) - {Role.PLANNER}
    assert POSITION_ROLES[Position.PLANNER] == frozenset(Role)
    assert POSITION_ROLES[Position.INSTRUCTOR] == {Role.INSTRUCTOR}
    assert not can_take(Role.PLANNER, "observer")
    assert not can_take(Role.SENSOR_OPERATOR, Position.VEHICLE_OPERATOR)
    assert can_take("observer", "planner")
    assert not can_take("observer", "no_such_seat")


@pytest.mark.parametrize("position", list(Position))
def test_no_position_grants_more_than_the_role_holds(position):
    for role in POSITION_ROLES[position]:
        assert position_perms(position) <= PERMISSIONS[role], (role, position)
    for role in set(Role) - POSITION_ROLES[position]:
        assert not can_take(role, position)


def test_scoped_perms_are_the_per_uav_ones():
    assert {p for p in Perm if scoped(p)} == {P.STEER_VEHICLE, P.STEER_PAYLOAD}


def test_roles_with():
    assert roles_with(P.STEER_PAYLOAD) == [
        Role.INSTRUCTOR,
        Role.MISSION_COMMANDER,
        Role.SENSOR_OPERATOR,
    ]


def test_explain_denied():
    text = explain(Role.PLANNER, P.VIEW_SENSOR)
    assert text.startswith("role 'planner' lacks permission 'view_sensor'")
    assert "planners view the map only" in text
    assert "roles with 'view_sensor': instructor, mission_commander, vehicle_operator" in text
    assert "observer" in text


def test_explain_granted_and_unknown():
    assert explain("observer", "chat") == "role 'observer' has permission 'chat'"
    assert "unknown role 'pilot'" in explain("pilot", "chat")


def test_roles_module_is_pure():
    code = "import sys, uastb.portal.roles; sys.exit('fastapi' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0

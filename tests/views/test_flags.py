"""What a viewer may see (uastb.views.flags): from the role, narrowed by the seat it sits at."""

from __future__ import annotations

import pytest

from uastb.domain.seat import Position
from uastb.portal.roles import PERMISSIONS, Perm, Role
from uastb.views.flags import FULL, ViewFlags


@pytest.mark.parametrize("role", list(Role))
def test_without_a_seat_the_role_alone_decides(role):
    perms = PERMISSIONS[role]
    assert ViewFlags.of(role) == ViewFlags(
        Perm.VIEW_MAP in perms, Perm.VIEW_SENSOR in perms, Perm.VIEW_TRUTH in perms
    )


def test_command_roles_see_everything_at_any_seat():
    for role in (Role.INSTRUCTOR, Role.MISSION_COMMANDER):
        for seat in (None, Position.PLANNER, Position.OBSERVER):
            assert ViewFlags.of(role, seat) == FULL


def test_a_seat_narrows_what_a_trainee_sees():
    # a vehicle operator sitting as a planner sees the map only, like any planner
    assert ViewFlags.of(Role.VEHICLE_OPERATOR, Position.PLANNER) == ViewFlags(True, False, False)
    assert ViewFlags.of(Role.VEHICLE_OPERATOR, "vehicle_operator") == ViewFlags(True, True, False)
    assert ViewFlags.of(Role.OBSERVER, Position.OBSERVER) == ViewFlags(True, True, False)
    assert ViewFlags.of("planner", "planner") == ViewFlags(True, False, False)
    assert not any(
        ViewFlags.of(r, Position.OBSERVER).truth
        for r in Role
        if r not in (Role.INSTRUCTOR, Role.MISSION_COMMANDER)
    )

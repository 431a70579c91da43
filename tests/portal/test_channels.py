"""The channel table: a session's channels, and who may listen and talk, by role and seat."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uastb.portal import channels as chan
from uastb.portal.roles import Role

UAVS = [1, 2, 3]
POSITIONS = {
    "vehicle_operator:1": "vop1",
    "sensor_operator:1": "sop1",
    "vehicle_operator:2": "vop2",
    "observer:obs": "obs",
    "planner:plan": "plan",
    "vehicle_operator:3": "mc",  # a commander may sit in an operator's seat
}
ROLES = {
    "ina": Role.INSTRUCTOR,
    "mc": Role.MISSION_COMMANDER,
    "vop1": Role.VEHICLE_OPERATOR,
    "sop1": Role.SENSOR_OPERATOR,
    "vop2": Role.VEHICLE_OPERATOR,
    "obs": Role.OBSERVER,
    "plan": Role.PLANNER,
    "idle": Role.VEHICLE_OPERATOR,  # no seat: not in this session
}
T, L, N = chan.TALK, chan.LISTEN, chan.NONE

EXPECTED = {
    #         all operations instructors crew-1 crew-2 crew-3
    "ina": (T, T, T, T, T, T),
    "mc": (T, T, N, T, T, T),
    "vop1": (T, T, N, T, N, N),
    "sop1": (T, T, N, T, N, N),
    "vop2": (T, T, N, N, T, N),
    "obs": (T, L, N, N, N, N),
    "plan": (T, N, N, N, N, N),
    "idle": (N, N, N, N, N, N),
}


def test_a_session_has_the_fixed_channels_and_one_per_uav_crew():
    ids = [c.id for c in chan.channels([3, 1, 2])]
    assert ids == ["all", "operations", "instructors", "crew-1", "crew-2", "crew-3"]
    assert chan.find(UAVS, "crew-2").uav_id == 2
    with pytest.raises(KeyError):
        chan.find(UAVS, "crew-9")


@pytest.mark.parametrize("user", sorted(EXPECTED))
def test_rights_follow_role_and_seat(user):
    got = chan.table(UAVS, user, ROLES[user], POSITIONS)
    assert tuple(got.values()) == EXPECTED[user]


def test_members_of_a_crew_channel_are_its_crew_and_the_commanders():
    crew1 = chan.find(UAVS, "crew-1")
    assert set(chan.members(crew1, POSITIONS, ROLES)) == {"ina", "mc", "vop1", "sop1"}
    ops = chan.members(chan.find(UAVS, "operations"), POSITIONS, ROLES)
    assert ops["obs"] == L and ops["vop2"] == T and "plan" not in ops


def test_a_seat_change_moves_the_crew_channel():
    moved = {k: v for k, v in POSITIONS.items() if v != "vop2"} | {"vehicle_operator:3": "vop2"}
    got = chan.table(UAVS, "vop2", Role.VEHICLE_OPERATOR, moved)
    assert (got["crew-2"], got["crew-3"]) == (N, T)


def test_unknown_roles_and_roles_without_chat_get_nothing(monkeypatch):
    assert chan.table(UAVS, "x", "pilot", POSITIONS) == dict.fromkeys(got_ids(), N)
    monkeypatch.setattr(chan, "has_perm", lambda _r, _p: False)  # a role table without CHAT
    assert chan.rights(chan.find(UAVS, "all"), "ina", Role.INSTRUCTOR, POSITIONS) == N


def got_ids() -> list[str]:
    return [c.id for c in chan.channels(UAVS)]


seats = st.dictionaries(
    st.sampled_from(
        [f"{k}:{u}" for k in ("vehicle_operator", "sensor_operator") for u in UAVS]
        + ["observer:u0", "planner:u1"]
    ),
    st.sampled_from(["u0", "u1", "u2", "u3"]),
    max_size=6,
)


@settings(max_examples=200, deadline=None)
@given(seats, st.sampled_from(list(Role)), st.sampled_from(["u0", "u1", "u2", "u3"]))
def test_talk_implies_listen_and_crews_are_closed_to_other_operators(positions, role, user):
    table = chan.table(UAVS, user, role, positions)
    assert all(r.listen for r in table.values() if r.talk)
    held = {int(k.split(":")[1]) for k, v in positions.items() if v == user and "operator" in k}
    for uav in UAVS:
        crew = table[chan.crew_id(uav)]
        if role in chan.COMMAND_ROLES:
            assert crew == T
        else:
            assert crew == (T if uav in held else N)
    assert (table["instructors"] == T) == (role is Role.INSTRUCTOR)
    in_session = role in chan.COMMAND_ROLES or user in positions.values()
    assert (table["all"] == T) == in_session

"""Control authority: at most one controlling station per UAV station, LOI checks, override,
release, handoff, command gating, and two stations racing for the same UAV."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uastb.domain.loi import Loi
from uastb.domain.messages import (
    ModeCommand,
    PayloadCommand,
    SensorCommand,
    StateReport,
    SteeringCommand,
)
from uastb.sim.authority import (
    REQUIRED_LOI,
    VEHICLE_STATION,
    AuthorityError,
    AuthorityTable,
    StationMode,
)

GCS_A, GCS_B, INSTRUCTOR, VIEWER = 10, 11, 1, 50


def table() -> AuthorityTable:
    return AuthorityTable(
        vehicles={1: 1, 2: 1},
        authorised={GCS_A: 5, GCS_B: 4, INSTRUCTOR: 5, VIEWER: 2},
        override={INSTRUCTOR},
    )


def test_request_grant_then_second_station_denied():
    t = table()
    a = t.request(GCS_A, 1, VEHICLE_STATION, Loi.VEHICLE, StationMode.REQUEST)
    assert a.granted and a.loi_granted == Loi.VEHICLE and t.holder(1) == GCS_A
    b = t.request(GCS_B, 1, VEHICLE_STATION, Loi.VEHICLE, StationMode.REQUEST)
    assert not b.granted and "held by station 10" in b.reason and t.holder(1) == GCS_A


def test_racing_stations_one_grant_one_denial():
    t = table()
    results = [
        t.request(s, 2, VEHICLE_STATION, Loi.VEHICLE, StationMode.REQUEST) for s in (GCS_B, GCS_A)
    ]
    assert [r.granted for r in results] == [True, False]
    assert t.holder(2) == GCS_B


def test_not_authorised_loi_denied_and_monitoring_shared():
    t = table()
    assert not t.request(VIEWER, 1, VEHICLE_STATION, Loi.VEHICLE, StationMode.REQUEST).granted
    assert t.request(VIEWER, 1, VEHICLE_STATION, Loi.MONITOR, StationMode.REQUEST).granted
    assert t.request(GCS_B, 1, VEHICLE_STATION, Loi.MONITOR, StationMode.REQUEST).granted
    assert t.holder(1) is None  # monitoring holds nothing
    denied = t.request(GCS_B, 1, VEHICLE_STATION, Loi.LAUNCH_RECOVERY, StationMode.REQUEST)
    assert not denied.granted and "not authorised for LOI 5" in denied.reason


def test_override_only_by_privileged_station():
    t = table()
    t.request(GCS_A, 1, VEHICLE_STATION, Loi.VEHICLE, StationMode.REQUEST)
    refused = t.request(GCS_B, 1, VEHICLE_STATION, Loi.VEHICLE, StationMode.OVERRIDE)
    assert not refused.granted and "override not permitted" in refused.reason
    taken = t.request(INSTRUCTOR, 1, VEHICLE_STATION, Loi.VEHICLE, StationMode.OVERRIDE)
    assert taken.granted and taken.revoked == GCS_A and t.holder(1) == INSTRUCTOR
    assert not t.check_command(GCS_A, 1, SteeringCommand).granted


def test_release_and_handoff():
    t = table()
    t.request(GCS_A, 1, VEHICLE_STATION, Loi.VEHICLE, StationMode.REQUEST)
    assert not t.request(GCS_B, 1, VEHICLE_STATION, 0, StationMode.RELEASE).granted
    h = t.handoff(GCS_A, GCS_B, 1, VEHICLE_STATION)
    assert h.granted and h.revoked == GCS_A and t.holder(1) == GCS_B
    assert not t.handoff(GCS_A, GCS_B, 1, VEHICLE_STATION).granted  # A no longer holds it
    assert not t.handoff(GCS_B, VIEWER, 1, VEHICLE_STATION).granted  # viewer lacks LOI 4
    assert t.request(GCS_B, 1, VEHICLE_STATION, 0, StationMode.RELEASE).granted
    assert t.holder(1) is None


def test_vehicle_and_payload_are_held_separately():
    t = table()
    t.request(GCS_A, 1, VEHICLE_STATION, Loi.VEHICLE, StationMode.REQUEST)
    p = t.request(GCS_B, 1, 1, Loi.PAYLOAD, StationMode.REQUEST)
    assert p.granted and t.holder(1, 1) == GCS_B
    assert t.check_command(GCS_B, 1, PayloadCommand).granted  # payload steering
    assert not t.check_command(
        GCS_B, 1, SteeringCommand
    ).granted  # vehicle steering needs the vehicle
    assert t.check_command(GCS_A, 1, SteeringCommand).granted
    assert not t.check_command(GCS_A, 1, SensorCommand).granted
    assert sorted(t.held_by(GCS_B)) == [(1, 1)]


def test_command_without_loi_rejected_with_reason():
    d = table().check_command(GCS_A, 2, ModeCommand)
    assert not d.granted and "needs LOI 4" in d.reason and "held by nobody" in d.reason


def test_every_command_type_is_gated_and_other_messages_need_no_loi():
    t = table()
    for kind, (station, loi) in REQUIRED_LOI.items():
        d = t.check_command(GCS_A, 1, kind)
        assert not d.granted and d.station == station and f"needs LOI {int(loi)}" in d.reason
    assert t.check_command(GCS_A, 1, StateReport).granted  # not a command: no LOI needed


def test_unknown_station_raises():
    with pytest.raises(AuthorityError):
        table().request(GCS_A, 9, VEHICLE_STATION, Loi.VEHICLE, StationMode.REQUEST)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from([GCS_A, GCS_B, INSTRUCTOR, VIEWER]),
            st.sampled_from([1, 2]),
            st.sampled_from([0, 1]),
            st.sampled_from([2, 3, 4, 5]),
            st.sampled_from(list(StationMode)),
        ),
        max_size=40,
    )
)
def test_never_two_holders_and_holder_always_authorised(ops):
    t = table()
    for station_id, vid, station, loi, mode in ops:
        t.request(station_id, vid, station, loi, mode)
        for v in (1, 2):
            for s in (0, 1):
                h = t.holder(v, s)
                assert h is None or t.authorised_loi(h) >= (Loi.VEHICLE if s == 0 else Loi.PAYLOAD)
        holders = [k for k in t._held.values() if k.holder is not None]
        assert all(k.loi >= Loi.PAYLOAD for k in holders)

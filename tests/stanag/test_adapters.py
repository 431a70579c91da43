"""Domain messages ↔ STANAG datagrams: every mapping round-trips within the wire precision."""

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uastb.domain.messages import (
    ENV_ID,
    GCS_ID,
    FlightMode,
    FormationCommand,
    LoiterCommand,
    ObstacleTrack,
    ObstacleTracks,
    ReferenceBeacon,
    SearchCommand,
    StateReport,
    TargetDetection,
    TargetReport,
    TourComplete,
)
from uastb.geo import LocalFrame
from uastb.sim.authority import REQUIRED_LOI
from uastb.stanag import adapters
from uastb.stanag.adapters import DECODERS, ENCODERS, WireAdapter, entity_id, stanag_id
from uastb.stanag.codec import StanagDecodeError, registered_numbers
from uastb.stanag.fuzz import domain_messages
from uastb.stanag.tables import VEHICLE_OPERATING_STATES
from uastb.stanag.types import StanagDefinitionError
from uastb.stanag.wrapper import decode_datagram

ADAPTER = WireAdapter(LocalFrame(69.184143, 34.537651), {1: 1200.0})
POS_TOL_M = 0.02  # BAM32 latitude/longitude LSB ≈ 9 mm
xy = st.floats(-20_000, 20_000)
t = st.integers(0, 4_000_000).map(lambda k: k / 1000)


def _roundtrip(src, dst, msg):
    got = ADAPTER.decode(ADAPTER.encode(src, dst, msg))
    assert (got.source, got.destination) == (src, dst)
    assert type(got.message) is type(msg)
    return got.message


@settings(max_examples=150, deadline=None)
@given(
    t,
    xy,
    xy,
    st.floats(-math.pi, math.pi),
    st.floats(0, 60),
    st.floats(-0.5, 0.5),
    st.sampled_from(list(FlightMode)),
    st.integers(1, 200),
    st.floats(50, 6000),
    st.floats(-10, 10),
)
def test_state_report(ts, x, y, theta, v, w, mode, uid, alt, climb):
    rep = StateReport(uid, ts, x, y, theta, v, w, mode, alt_m=alt, climb_mps=climb)
    got = _roundtrip(uid, GCS_ID, rep)
    assert got.alt_m == pytest.approx(alt, abs=0.02) and got.climb_mps == pytest.approx(
        climb, abs=0.05
    )
    assert got.t_s == pytest.approx(ts, abs=1e-3)
    assert math.hypot(got.x_m - x, got.y_m - y) < POS_TOL_M
    assert abs(math.remainder(got.theta_rad - theta, 2 * math.pi)) < 1e-4
    assert got.speed_mps == pytest.approx(v, abs=0.05)
    assert got.turn_rate_rps == pytest.approx(w, abs=0.003)
    assert got.mode is mode and got.uav_id == uid


def test_obstacle_tracks_including_an_empty_set():
    tracks = (
        ObstacleTrack("O1", 3.0, 100.0, -50.0, 0.0, 0.0, 600.0, False),
        ObstacleTrack("uav4", 3.0, 5.0, 6.0, 21.5, -7.25, 1.5, True),
    )
    got = _roundtrip(ENV_ID, 2, ObstacleTracks(3.0, tracks))
    assert [(g.track_id, g.is_uav, g.radius_m) for g in got.tracks] == [
        ("O1", False, 600.0),
        ("uav4", True, 1.5),
    ]
    assert got.tracks[1].vx_mps == pytest.approx(21.5, abs=0.05)
    assert got.tracks[1].vy_mps == pytest.approx(-7.25, abs=0.05)
    assert _roundtrip(ENV_ID, 2, ObstacleTracks(4.0, ())).tracks == ()


def test_detection_report_and_small_messages():
    det = _roundtrip(ENV_ID, 3, TargetDetection(7.5, "T2", 2500.0, 3000.0))
    assert det.target_id == "T2" and abs(det.x_m - 2500.0) < POS_TOL_M
    rep = _roundtrip(3, GCS_ID, TargetReport(3, 7.5, "T2", 2500.0, 3000.0))
    assert rep.reporter_id == 3
    assert _roundtrip(GCS_ID, 5, TargetReport(3, 8.0, "T2", 1.0, 2.0)).reporter_id == 3
    assert _roundtrip(4, GCS_ID, TourComplete(4, 700.25)) == TourComplete(4, 700.25)
    assert _roundtrip(GCS_ID, 1, ReferenceBeacon(12.5)) == ReferenceBeacon(12.5)


def test_commands():
    wps = tuple((1000.0 * k, -500.0 * k) for k in range(17))
    got = _roundtrip(GCS_ID, 2, SearchCommand(0.0, wps, 150.0))
    assert len(got.waypoints_m) == 17 and got.accept_radius_m == pytest.approx(150.0)
    assert all(math.dist(a, b) < POS_TOL_M for a, b in zip(got.waypoints_m, wps, strict=True))
    loit = _roundtrip(GCS_ID, 2, LoiterCommand(10.0, (250.0, 300.0), 450.0, -1, "T1"))
    assert loit.direction == -1 and loit.radius_m == pytest.approx(450.0)
    cmd = FormationCommand(
        20.0,
        "A",
        ((0.0, 0.0), (3000.0, 500.0), (6000.0, 0.0)),
        True,
        2,
        4321.5,
        20.0,
        30.0,
        ((1, 346.4, 0.0), (2, 86.6, 150.0)),
    )
    f = _roundtrip(GCS_ID, 1, cmd)
    assert (f.route_id, f.closed, f.laps, f.t_start_s, f.slots) == ("A", True, 2, 20.0, cmd.slots)
    assert f.lead_in_m == pytest.approx(4321.5, abs=0.1)


def test_a_datagram_carries_several_standard_messages():
    data = ADAPTER.encode(GCS_ID, 2, SearchCommand(0.0, ((0.0, 0.0), (1.0, 1.0)), 150.0))
    assert [e.number for e in decode_datagram(data)] == [800, 50008, 802, 802]
    data = ADAPTER.encode(1, GCS_ID, StateReport(1, 0.0, 0, 0, 0, 30, 0, FlightMode.SEARCH))
    assert [e.number for e in decode_datagram(data)] == [4000, 3002]


def test_ids_and_bad_input():
    for e in (1, 6, 200, GCS_ID, ENV_ID):
        assert entity_id(stanag_id(e)) == e
    with pytest.raises(StanagDecodeError):
        entity_id(0x07000101)
    with pytest.raises(StanagDecodeError):
        ADAPTER.decode(b"\xff\xff\x00\x01garbage")
    truncated = ADAPTER.encode(GCS_ID, 2, SearchCommand(0.0, ((0.0, 0.0), (1.0, 1.0)), 150.0))
    with pytest.raises(StanagDecodeError):
        ADAPTER.decode(truncated[:-20])


@settings(max_examples=60, deadline=None)
@given(
    t,
    st.sampled_from(["eo", "ir"]),
    st.sampled_from(["white_hot", "black_hot"]),
    st.floats(-math.pi, math.pi),
    st.floats(-math.pi / 2, 0),
    st.floats(0.01, 1.5),
    st.one_of(st.none(), st.tuples(xy, xy)),
)
def test_payload_steering_sensor_selection_and_status(ts, sensor, polarity, az, el, fov, look):
    from uastb.domain.messages import PayloadCommand, PayloadStatus, SensorCommand

    sel = _roundtrip(GCS_ID, 1, SensorCommand(ts, sensor, polarity))  # #201
    assert (sel.sensor, sel.ir_polarity) == (sensor, polarity)
    assert sel.t_s == pytest.approx(ts, abs=1e-3)
    steer = _roundtrip(GCS_ID, 1, PayloadCommand(ts, az, el, fov, look))  # #200
    assert steer.azimuth_rad == pytest.approx(az, abs=1e-6)
    assert steer.hfov_rad == pytest.approx(fov, rel=1e-6)
    if look is None:
        assert steer.look_at_m is None
    else:
        assert math.dist(steer.look_at_m, look) < POS_TOL_M
    status = _roundtrip(1, GCS_ID, PayloadStatus(1, ts, az, el, fov, look, sensor, polarity))
    assert (status.sensor, status.ir_polarity) == (sensor, polarity)  # #302 image output state
    assert status.elevation_rad == pytest.approx(el, abs=1e-6)


@settings(max_examples=60, deadline=None)
@given(t, st.floats(0, 100), st.floats(0, 0.05))
def test_state_report_carries_energy_level_and_use(ts, level, rate):
    rep = StateReport(3, ts, 10.0, 20.0, 0.3, 30.0, 0.01, FlightMode.SEARCH, level, rate)
    got = _roundtrip(3, GCS_ID, rep)  # #3002 propulsion energy level / usage rate
    assert got.energy_pct == pytest.approx(level, abs=0.0016)
    assert got.energy_rate_pctps == pytest.approx(rate, abs=0.0002)


def test_encoders_and_decoders_are_symmetric_dispatch_tables():
    samples = domain_messages(random.Random(3))
    assert {type(m) for _, _, m in samples} == set(ENCODERS)  # every domain message encodes
    leading = {decode_datagram(ADAPTER.encode(*sample))[0].number for sample in samples}
    assert leading == set(DECODERS) <= set(registered_numbers())  # each decoder has its message
    with pytest.raises(StanagDefinitionError, match="mapped twice"):
        adapters._registry("leading message", [(42, None), (42, None)])


def test_command_types_carry_the_number_that_leads_their_datagram():
    for src, dst, msg in domain_messages(random.Random(4)):
        if type(msg) in REQUIRED_LOI:
            first = decode_datagram(ADAPTER.encode(src, dst, msg))[0]
            assert first.number == type(msg).MESSAGE_NUMBER, type(msg).__name__
    assert {k.MESSAGE_NUMBER for k in REQUIRED_LOI} <= set(DECODERS)


def test_energy_beyond_the_field_range_is_clamped_to_it():
    field = VEHICLE_OPERATING_STATES.by_name["current_propulsion_energy_usage_rate_pctps"]
    rep = StateReport(3, 1.0, 10.0, 20.0, 0.3, 30.0, 0.01, FlightMode.SEARCH, 180.0, 1e3)
    got = _roundtrip(3, GCS_ID, rep)
    assert got.energy_pct == pytest.approx(100.0, abs=0.0016)  # a full tank, not 104.856
    assert got.energy_rate_pctps == pytest.approx(field.value_max)
    low = _roundtrip(3, GCS_ID, StateReport(3, 1.0, 0, 0, 0, 0, 0, FlightMode.IDLE, -5.0, -1.0))
    assert (low.energy_pct, low.energy_rate_pctps) == (0.0, 0.0)


def test_a_lost_link_behaviour_code_nobody_defined_is_refused_clearly():
    from uastb.domain.messages import LostLinkCommand
    from uastb.stanag.wrapper import Envelope, encode_datagram

    for behaviour in ("continue", "loiter", "return"):
        back = _roundtrip(GCS_ID, 1, LostLinkCommand(12.0, behaviour, 15.0))
        assert (back.behaviour, back.timeout_s) == (behaviour, 15.0)
    ((number, values),) = ADAPTER._bodies(LostLinkCommand(12.0, "return", 15.0))
    forged = encode_datagram(
        [Envelope(stanag_id(GCS_ID), stanag_id(1), number, values | {"behaviour": 7})]
    )
    with pytest.raises(StanagDecodeError, match="behaviour code 7 is none of"):
        ADAPTER.decode(forged)

"""Route progress (uastb.views.progress) on closed-form routes."""

from __future__ import annotations

import math

import pytest

from uastb.views.progress import route_progress

L = [(0.0, 0.0), (1000.0, 0.0), (1000.0, 1000.0)]  # 2 km, a right angle


def test_halfway_along_the_first_leg():
    p = route_progress(L, (500.0, 20.0), 25.0)
    assert p.next_index == 1 and p.next_xy_m == (1000.0, 0.0)
    assert p.distance_m == pytest.approx((500**2 + 20**2) ** 0.5)
    assert p.eta_s == pytest.approx(p.distance_m / 25.0)
    assert p.fraction == pytest.approx(0.25) and p.remaining_m == pytest.approx(p.distance_m + 1000)


def test_on_the_second_leg_and_at_the_end():
    p = route_progress(L, (990.0, 600.0), 30.0)
    assert p.next_index == 2 and p.fraction == pytest.approx(0.8)
    end = route_progress(L, (1000.0, 1000.0), 0.0)
    assert end.fraction == pytest.approx(1.0) and end.eta_s is None and end.distance_m == 0.0


def test_one_waypoint_and_none():
    p = route_progress([(300.0, 400.0)], (0.0, 0.0), 50.0)
    assert p.next_index == 0 and p.distance_m == 500.0 and p.eta_s == 10.0
    assert route_progress([], (0.0, 0.0), 10.0) is None


def test_the_picture_carries_commanded_values_progress_and_wind():
    import dataclasses
    from pathlib import Path

    from uastb.domain.messages import FlightMode, SearchCommand, StateReport, SteeringCommand
    from uastb.geo import FastLocalMap
    from uastb.scenario.loader import load_scenario
    from uastb.views import picture
    from uastb.views.flags import FULL
    from uastb.views.snapshot import from_reports

    sc = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "crossing.xml")
    reports = {
        1: StateReport(1, 10.0, 500.0, 20.0, 0.0, 25.0, 0.05, FlightMode.SEARCH),
        2: StateReport(2, 10.0, 0.0, 0.0, 0.0, 30.0, 0.0, FlightMode.MANUAL),
    }
    commanded = {
        1: SearchCommand(0.0, tuple(L), 100.0),
        2: SteeringCommand(1.0, math.pi / 2, 28.0, 1200.0),  # θ = 90° (north)
    }
    snap = dataclasses.replace(
        from_reports(1, 10.0, reports, commanded=commanded), wind_mps=(5.0, 5.0)
    )
    pic = picture.build(snap, sc, FastLocalMap(sc.frame()), {}, FULL)
    u1, u2 = pic["uavs"]
    assert u1["progress"]["next_index"] == 1 and u1["progress"]["fraction"] == 0.25
    assert u1["progress"]["eta_s"] == pytest.approx(((500**2 + 20**2) ** 0.5) / 25.0, abs=0.1)
    assert u1["turn_rate_dps"] == pytest.approx(-2.86, abs=0.01)  # CCW: a left turn
    assert u2["commanded"] == {"heading_deg": 0.0, "speed_mps": 28.0, "altitude_m": 1200.0}
    assert pic["wind"] == {"speed_mps": pytest.approx(7.07, abs=0.01), "from_deg": 225.0}

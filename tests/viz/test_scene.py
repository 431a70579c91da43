"""Snapshot → 3D scene specs (uastb.views.scene): what each view shows, from the GCS picture."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from vizsnap import LoiterCommand, SearchCommand, look, snapshot

from uastb.scenario.loader import load_scenario
from uastb.views import camera
from uastb.views import scene as sc

REPO = Path(__file__).resolve().parents[2]
MAP = sc.ViewFlags(map=True, sensor=False, truth=False)
SENSOR = sc.ViewFlags(map=True, sensor=True, truth=False)
TRUTH = sc.ViewFlags(map=True, sensor=True, truth=True)


@pytest.fixture(scope="module")
def static() -> sc.StaticScene:
    return sc.static_scene(load_scenario(REPO / "scenarios" / "kabul.xml"))


def test_static_scene_of_kabul(static):
    assert np.allclose(static.area_m[0], static.area_m[-1])  # closed outline
    x0, x1, y0, y1 = static.bounds_m
    assert all(v % 1000.0 == 0 for v in static.bounds_m)
    assert x0 < static.area_m[:, 0].min() - 1999 and x1 > static.area_m[:, 0].max() + 1999
    n_lines = (x1 - x0) / 1000 + 1 + (y1 - y0) / 1000 + 1
    assert static.graticule.shape == (n_lines, 2, 3)
    assert static.alt_m == {i: 1000.0 for i in range(1, 7)}


def test_uavs_at_altitude_dead_reckoned_and_banked(static):
    snap = snapshot(n=3, report_age_s=1.0, turn_rate_rps=0.05)
    frame = sc.build_frame(snap, static, MAP)
    assert [u.uid for u in frame.uavs] == [1, 2, 3]
    rep = snap.reports[1]
    x, y, th = camera.dead_reckon(rep.x_m, rep.y_m, rep.theta_rad, 30.0, 0.05, 1.0)
    u = frame.uavs[0]
    np.testing.assert_allclose(u.position, (x, y, 1000.0))
    assert math.isclose(u.theta_rad, th)
    assert math.isclose(math.tan(u.bank_rad), 30.0 * 0.05 / camera.G0_MPS2)
    assert not u.stale
    frozen = sc.build_frame(snap, static, MAP, extrapolate=False).uavs[0]
    np.testing.assert_allclose(frozen.position, (rep.x_m, rep.y_m, 1000.0))


def test_a_lost_link_is_stale_and_not_extrapolated(static):
    snap = snapshot(n=2, report_age_s=sc.LINK_LOST_S + 1.0)
    u = sc.build_frame(snap, static, MAP).uavs[0]
    assert u.stale
    np.testing.assert_allclose(u.position[:2], (snap.reports[1].x_m, snap.reports[1].y_m))


def test_routes_and_loiter_circles_come_from_the_commanded_task(static):
    route = SearchCommand(1.0, ((0.0, 0.0), (1000.0, 0.0), (1000.0, 1000.0)), 100.0)
    loiter = LoiterCommand(1.0, (200.0, -300.0), 450.0, 1, "T1")
    snap = snapshot(n=3, commanded={1: route, 2: loiter})
    tasks = sc.build_frame(snap, static, MAP).tasks
    assert set(tasks) == {1, 2}
    np.testing.assert_allclose(tasks[1].points[:, :2], route.waypoints_m)
    assert np.all(tasks[1].points[:, 2] == 1000.0)
    d = np.hypot(tasks[2].points[:, 0] - 200.0, tasks[2].points[:, 1] + 300.0)
    np.testing.assert_allclose(d, 450.0)
    assert tasks[2].kind == "loiter" and tasks[1].source is route


def test_truth_and_sensor_data_only_for_views_that_may_see_them(static):
    pay = {1: look(1, 9.0, 0.0, -math.pi / 3, math.radians(30))}
    snap = snapshot(n=2, payload=pay, found={"T1": (510.0, 5.0, 8.0, 1)})
    plain = sc.build_frame(snap, static, MAP)
    assert [t.tid for t in plain.targets] == ["T1"]  # only what was reported to the GCS
    np.testing.assert_allclose(plain.targets[0].position[:2], (510.0, 5.0))
    assert plain.frustums == {} and plain.coverage_fraction is None
    sensor = sc.build_frame(snap, static, SENSOR)
    assert set(sensor.frustums) == {1} and sensor.frustums[1].shape == (8, 2, 3)
    truth = sc.build_frame(snap, static, TRUTH)
    assert [(t.tid, t.found) for t in truth.targets] == [("T1", True), ("T2", False)]
    np.testing.assert_allclose(truth.targets[0].position[:2], (500.0, 0.0))  # true position
    assert truth.coverage_fraction == 0.25
    assert plain.search_progress == 0.5 and plain.search_points.shape == (4, 3)
    np.testing.assert_allclose(plain.obstacles, [[1500, -800, 600], [-900, 1200, 400]])


def test_sensor_camera_sees_the_target_it_looks_at(static):
    snap0 = snapshot(n=1)
    rep = snap0.reports[1]
    tx, ty = -2500.0, 2500.0  # T2
    # point the gimbal at T2: bearing from the UAV, minus the nose bearing
    b = math.atan2(tx - rep.x_m, ty - rep.y_m)
    az = (b - (math.pi / 2 - rep.theta_rad) + math.pi) % (2 * math.pi) - math.pi
    el = -math.atan2(1000.0 - sc.TARGET_HEIGHT_M, math.hypot(tx - rep.x_m, ty - rep.y_m))
    snap = snapshot(n=1, payload={1: look(1, 10.0, az, el, math.radians(10), "ir")})
    spec = sc.sensor_spec(snap, static, 1, extrapolate=False)
    assert [t.tid for t in spec.in_view] == ["T2"]
    assert spec.sensor == "ir" and spec.reported
    assert sc.sensor_palette(spec.sensor, spec.polarity).name == "ir_white_hot"
    away = snapshot(n=1, payload={1: look(1, 10.0, az + math.pi, el, math.radians(10))})
    assert sc.sensor_spec(away, static, 1, extrapolate=False).in_view == ()
    # before any payload status: the agent's initial gimbal (straight down, 60°)
    first = sc.sensor_spec(snapshot(n=1), static, 1)
    assert not first.reported
    np.testing.assert_allclose(first.pose.forward, (0.0, 0.0, -1.0), atol=1e-12)
    assert sc.sensor_spec(snapshot(n=1), static, 7) is None  # no report of UAV 7


def test_trail_buffer_appends_new_reports_only_and_is_bounded(static):
    trails = sc.TrailBuffer(length=5)
    assert trails.update(snapshot(n=2, t_s=1.0, seq=1), static) == {1, 2}
    assert trails.update(snapshot(n=2, t_s=1.0, seq=2), static) == set()  # same reports
    for k in range(2, 10):
        trails.update(snapshot(n=2, t_s=float(k), seq=k + 1), static)
    seg = trails.segments(1)
    assert seg.shape == (4, 2, 3)  # 5 points → 4 segments
    np.testing.assert_allclose(seg[1:, 0], seg[:-1, 1])  # a connected polyline
    assert trails.segments(9).shape == (0, 2, 3)


def test_palettes_differ_between_eo_and_ir():
    eo, ir = sc.sensor_palette("eo", "white_hot"), sc.sensor_palette("ir", "white_hot")
    black = sc.sensor_palette("ir", "black_hot")
    assert sum(ir.ground) < sum(eo.ground) and ir.target == (255, 255, 255)
    assert black.target == (0, 0, 0)


def test_aircraft_mesh_is_span_wide():
    v, f = sc.aircraft_mesh(200.0)
    assert math.isclose(np.ptp(v[:, 1]), 200.0)
    assert f.max() < len(v) and f.shape[1] == 3

"""The batched 3D scene: the fleet arrays of a frame (uastb.views.scene) and what a feeding pass
sends per client (uastb.viz.server.ClientView, against a recording stand-in for viser)."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from vizsnap import look, snapshot

from uastb.scenario.loader import load_scenario
from uastb.views import camera
from uastb.views import scene as sc
from uastb.viz import server as vs

REPO = Path(__file__).resolve().parents[2]
MAP = sc.ViewFlags(map=True, sensor=False, truth=False)
SENSOR = sc.ViewFlags(map=True, sensor=True, truth=False)
PAL = sc.PALETTES["map"]


@pytest.fixture(scope="module")
def static() -> sc.StaticScene:
    return sc.static_scene(load_scenario(REPO / "scenarios" / "kabul.xml"))


# -- pure mapping ------------------------------------------------------------------------------
def test_fleet_rows_are_the_uavs_at_their_altitude(static):
    snap = snapshot(n=4, report_age_s=1.0, turn_rate_rps=0.03)
    frame = sc.build_frame(snap, static, MAP)
    fleet = frame.fleet
    assert fleet.ids == (1, 2, 3, 4)
    assert fleet.positions.dtype == np.float32 and fleet.positions.shape == (4, 3)
    for k, uid in enumerate(fleet.ids):
        rep = snap.reports[uid]
        x, y, _th = camera.dead_reckon(rep.x_m, rep.y_m, rep.theta_rad, 30.0, 0.03, 1.0)
        np.testing.assert_allclose(fleet.positions[k], (x, y, 1000.0), atol=1e-3)
        np.testing.assert_allclose(fleet.position_of(uid), (x, y, 1000.0), atol=1e-3)
    assert not fleet.stale.any()
    assert not fleet.positions.flags.writeable  # shared by every client: read-only
    assert fleet.position_of(9) is None


@settings(max_examples=60, deadline=None)
@given(
    theta=st.floats(-math.pi, math.pi),
    bank=st.floats(-1.2, 1.2),
)
def test_fleet_attitude_is_yaw_then_roll(theta, bank):
    (q,) = sc.fleet_wxyz(np.array([theta]), np.array([bank]))
    h, b = theta / 2, bank / 2
    closed = (
        math.cos(h) * math.cos(b),
        -math.cos(h) * math.sin(b),
        -math.sin(h) * math.sin(b),
        math.sin(h) * math.cos(b),
    )
    np.testing.assert_allclose(q, closed, atol=1e-12)
    np.testing.assert_allclose(q, camera.aircraft_wxyz(theta, bank), atol=1e-12)
    # the nose points along the heading; a positive bank puts the left wing down
    np.testing.assert_allclose(
        camera.rotate(q, (1, 0, 0)), (math.cos(theta), math.sin(theta), 0), atol=1e-12
    )
    wing = (-math.sin(theta) * math.cos(bank), math.cos(theta) * math.cos(bank), -math.sin(bank))
    np.testing.assert_allclose(camera.rotate(q, (0, 1, 0)), wing, atol=1e-12)


def test_fleet_attitude_comes_from_heading_and_reported_turn_rate(static):
    snap = snapshot(n=3, turn_rate_rps=0.1)
    fleet = sc.build_frame(snap, static, MAP, extrapolate=False).fleet
    bank = math.atan(30.0 * 0.1 / camera.G0_MPS2)
    for k, uid in enumerate(fleet.ids):
        th = snap.reports[uid].theta_rad
        expected = camera.aircraft_wxyz(th, bank)
        np.testing.assert_allclose(fleet.wxyzs[k], expected, atol=1e-6)
        assert fleet.wxyzs.dtype == np.float32


def test_link_lost_uavs_are_grey_even_when_selected(static):
    fresh = sc.build_frame(snapshot(n=3), static, MAP).fleet
    lost = sc.build_frame(snapshot(n=3, report_age_s=sc.LINK_LOST_S + 0.5), static, MAP).fleet
    colours = sc.fleet_colours(fresh, PAL, selected=2)
    assert colours.dtype == np.uint8
    assert [tuple(c) for c in colours] == [PAL.uav, PAL.uav_selected, PAL.uav]
    assert lost.stale.all()
    assert [tuple(c) for c in sc.fleet_colours(lost, PAL, selected=2)] == [PAL.uav_stale] * 3
    mixed = sc.Fleet(fresh.ids, fresh.positions, fresh.wxyzs, np.array([False, True, False]))
    got = [tuple(c) for c in sc.fleet_colours(mixed, PAL, selected=3)]
    assert got == [PAL.uav, PAL.uav_stale, PAL.uav_selected]
    assert sc.fleet_colours(sc.fleet_of(()), PAL).shape == (0, 3)


def test_instance_colours_go_to_viser_as_linear_light():
    got = sc.linear_rgb_u8(np.array([[0, 10, 128], [188, 255, 40]]))
    assert got.dtype == np.uint8
    # 10/255 is in the linear toe; 128 → ((128/255 + .055)/1.055)^2.4 = 0.2159; 188 → 0.5029
    assert got.tolist() == [[0, round(255 * 10 / 255 / 12.92), 55], [128, 255, 5]]


def test_a_fleet_without_the_camera_uav(static):
    fleet = sc.build_frame(snapshot(n=4), static, MAP).fleet
    rest = fleet.without(2)
    assert rest.ids == (1, 3, 4)
    np.testing.assert_array_equal(rest.positions, fleet.positions[[0, 2, 3]])
    np.testing.assert_array_equal(rest.wxyzs, fleet.wxyzs[[0, 2, 3]])
    assert fleet.without(None) is fleet and fleet.without(7) is fleet


def test_frustums_of_a_sensor_view_are_one_array(static):
    pay = {u: look(u, 9.0, 0.1 * u, -0.7, math.radians(40)) for u in (1, 3)}
    frame = sc.build_frame(snapshot(n=3, payload=pay), static, SENSOR)
    assert frame.frustum_segments.shape == (16, 2, 3)
    np.testing.assert_allclose(frame.frustum_segments[:8], frame.frustums[1], atol=1e-2)
    np.testing.assert_allclose(frame.frustum_segments[8:], frame.frustums[3], atol=1e-2)
    assert sc.build_frame(snapshot(n=3, payload=pay), static, MAP).frustum_segments.shape == (
        0,
        2,
        3,
    )


def test_all_trails_are_one_array(static):
    trails = sc.TrailBuffer(length=4)
    for k in range(6):
        trails.update(snapshot(n=3, t_s=float(k), seq=k + 1), static)
    seg = trails.all_segments()
    assert seg.dtype == np.float32 and seg.shape == (3 * 3, 2, 3)  # 4 points → 3 per UAV
    for k, uid in enumerate((1, 2, 3)):
        np.testing.assert_allclose(seg[3 * k : 3 * k + 3], trails.segments(uid), atol=1e-3)
    assert sc.TrailBuffer().all_segments().shape == (0, 2, 3)


def test_each_label_moves_once_in_every_turn():
    moved = np.array([0.0, 0.3, 2.0, 5.0, 2.0, 100.0, 2.0])
    every = 3
    counts = np.zeros(len(moved), int)
    for tick in range(every):
        counts += sc.labels_due(moved, tick, every, tol_m=0.5, jump_m=60.0)
    assert list(counts) == [0, 0, 1, 1, 1, 3, 1]  # still: never; a jump: at every pass
    due = sc.labels_due(moved, 0, every, 0.5, 60.0, urgent=np.array([0, 1, 0, 0, 1, 0, 0]))
    # in their turn (0: still, 3, 6), urgent and moved (4; 1 moved too little), a jump (5)
    assert list(np.flatnonzero(due)) == [3, 4, 5, 6]


# -- what a pass sends (a recording stand-in for viser's client scene) -------------------------
class Handle:
    def __init__(self, log: list, name: str, **props) -> None:
        object.__setattr__(self, "_log", log)
        object.__setattr__(self, "name", name)
        for k, v in props.items():
            object.__setattr__(self, k, v)

    def __setattr__(self, key, value) -> None:
        self._log.append(("set", self.name, key))
        object.__setattr__(self, key, value)

    def remove(self) -> None:
        self._log.append(("remove", self.name, None))


class Scene:
    def __init__(self) -> None:
        self.log: list = []

    def __getattr__(self, method):
        if not method.startswith(("add_", "set_")):
            raise AttributeError(method)

        def add(name=None, *args, **kw):
            self.log.append((method, name, None))
            return Handle(self.log, name, **kw)

        return add

    def reset(self) -> None:
        self.log.append(("reset", None, None))


class Client:
    def __init__(self) -> None:
        self.scene = Scene()
        self.camera = type("Cam", (), {"aspect": 4 / 3})()

    def atomic(self):
        return contextlib.nullcontext()


def feed_passes(static, n: int, passes: int, flags=SENSOR):
    """A ClientView fed ``passes`` snapshots of n UAVs that all moved, turned and steered their
    payload; the messages (node creations, property sets, removals) of each pass."""
    viz = vs.View3DServer(lambda sid: None)
    view = vs.ClientView(Client(), vs.Binding(1, "u", "map", "k", flags))
    feed = vs._SessionFeed(static, 120)
    per_pass = []
    for k in range(passes):
        t = 10.0 + 0.1 * k  # 10 Hz: each UAV moves 3 m a pass
        pay = {u: look(u, t, 0.1 * k, -0.8, 0.6) for u in range(1, n + 1)}
        snap = snapshot(n=n, t_s=t, seq=k + 1, payload=pay, turn_rate_rps=0.01 * (k % 3))
        feed.advance(snap)
        before = len(view.client.scene.log)
        view.updated.clear()  # the worst case: trails and frustums due at every pass
        viz._apply(view, feed, snap, vs.ViewState("u", 1, "map", uav=1))
        per_pass.append(view.client.scene.log[before:])
    seg = view.nodes["/trails"].points  # every trail, whole, in the one node
    assert seg.shape == (n * (passes - 1), 2, 3)
    np.testing.assert_array_equal(seg, feed.trail_segments())
    np.testing.assert_allclose(seg[passes - 2, 1, :2], (snap.reports[1].x_m, snap.reports[1].y_m))
    return view, per_pass


def test_a_pass_costs_a_few_messages_whatever_the_number_of_uavs(static):
    _small, small_log = feed_passes(static, 5, 12)
    big, big_log = feed_passes(static, 50, 12)
    assert big.drawn == tuple(range(1, 51)) and "/uavs" in big.nodes and "/trails" in big.nodes
    assert "/frustums" in big.nodes and len(big.nodes["/frustums"].points) == 50 * 8
    steady_small = [len(m) for m in small_log[2:]]
    steady_big = [len(m) for m in big_log[2:]]
    # glyphs (positions, attitudes) + progress label + search + ≤ n/LABEL_EVERY labels + slow layers
    assert max(steady_big) <= 2 + 2 + math.ceil(50 / vs.LABEL_EVERY) + 2
    assert np.mean(steady_big) - np.mean(steady_small) <= 50 / vs.LABEL_EVERY
    sets = [(name, key) for m in big_log[2:] for op, name, key in m if op == "set"]
    assert ("/uavs", "batched_positions") in sets and ("/uavs", "batched_wxyzs") in sets
    assert not [s for s in sets if s[0].startswith("/uav/") and s[1] != "position"]
    labels = [name for name, key in sets if name.startswith("/uav/")]
    assert len(labels) >= 50 * 10 // vs.LABEL_EVERY - 50  # every label moved in its turns
    assert not [m for m in big_log[2:] for op, _n, _k in m if op.startswith("add_")]


def test_the_batch_is_rebuilt_when_a_uav_is_lost(static):
    viz = vs.View3DServer(lambda sid: None)
    view = vs.ClientView(Client(), vs.Binding(1, "u", "map", "k", MAP))
    feed = vs._SessionFeed(static, 120)
    for k, n in enumerate((4, 4, 3, 3)):
        snap = snapshot(n=n, t_s=10.0 + k, seq=k + 1)
        feed.advance(snap)
        before = len(view.client.scene.log)
        viz._apply(view, feed, snap, None)
        log = view.client.scene.log[before:]
        if k == 2:  # UAV 4 lost: its label removed, the glyph batch built anew with 3
            assert ("remove", "/uav/4", None) in log and ("remove", "/uavs", None) in log
            assert ("add_batched_meshes_simple", "/uavs", None) in log
    assert view.drawn == (1, 2, 3) and "/uav/4" not in view.nodes
    assert view.nodes["/uavs"].batched_positions.shape == (3, 3)
    np.testing.assert_allclose(view.uav_position(2), feed.frame(snap, MAP, True).fleet.positions[1])


def test_the_sensor_camera_leaves_its_own_uav_out(static):
    viz = vs.View3DServer(lambda sid: None)
    view = vs.ClientView(Client(), vs.Binding(1, "u", "sensor", "k", SENSOR))
    feed = vs._SessionFeed(static, 120)
    snap = snapshot(n=4)
    feed.advance(snap)
    viz._apply(view, feed, snap, vs.ViewState("u", 1, "sensor", uav=3))
    assert view.drawn == (1, 2, 4) and view.uav_position(3) is None
    assert not [n for n in view.names() if n.startswith("/uav/")]
    colours = view.nodes["/uavs"].batched_colors
    eo = sc.PALETTES["eo"]
    assert [tuple(c) for c in colours] == [tuple(sc.linear_rgb_u8(eo.uav))] * 3

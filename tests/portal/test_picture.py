"""The live picture from simulation snapshots: snapshots never change after they are taken, the
picture is tailored by view (a planner gets no sensor data, only instructors get ground truth),
the cache never hands one view's picture to another, and the scene's static layers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from uastb.geo import FastLocalMap
from uastb.portal.roles import Role
from uastb.portal.sessions import SessionParams, TrainingSession
from uastb.scenario.loader import load_scenario
from uastb.sim.simulation import Simulation
from uastb.views import picture
from uastb.views.flags import ViewFlags
from uastb.views.snapshot import take

ROOT = Path(__file__).resolve().parents[2]
KABUL = load_scenario(ROOT / "scenarios" / "kabul.xml")


@pytest.fixture(scope="module")
def flown() -> Simulation:
    sim = Simulation(KABUL)
    for _ in range(int(300 / sim.dt)):  # 300 s: the search is planned, payloads report
        sim.step()
    return sim


def test_a_snapshot_does_not_change_when_the_world_moves_on():
    sim = Simulation(KABUL)
    for _ in range(40):
        sim.step()
    snap = take(sim, 1, {})
    before = (snap.t_s, dict(snap.reports), snap.truth_xy_m.copy(), snap.search_visited.copy())
    for _ in range(40):
        sim.step()
    assert sim.t_s > snap.t_s
    assert (snap.t_s, dict(snap.reports)) == before[:2]
    np.testing.assert_array_equal(snap.truth_xy_m, before[2])
    np.testing.assert_array_equal(snap.search_visited, before[3])
    with pytest.raises(ValueError):
        snap.truth_xy_m[0, 0] = 0.0  # read-only arrays
    with pytest.raises(TypeError):
        snap.reports[99] = None  # read-only mappings


def test_picture_is_tailored_by_view(flown):
    snap = take(flown, 7, {})
    frame = FastLocalMap(flown.frame)

    def pic(role: Role) -> dict:
        return picture.build(snap, KABUL, frame, {}, ViewFlags.of(role))

    observer, planner, instructor = pic(Role.OBSERVER), pic(Role.PLANNER), pic(Role.INSTRUCTOR)
    assert len(observer["uavs"]) == 6
    assert any("payload" in u for u in observer["uavs"])  # sensor data for observers …
    assert not any("payload" in u for u in planner["uavs"])  # … none for planners
    assert "truth" in instructor and "truth" not in observer and "truth" not in planner
    truth = instructor["truth"]
    assert {u["id"] for u in truth["uavs"]} == {1, 2, 3, 4, 5, 6}
    assert {t["id"] for t in truth["targets"]} == {t.id for t in KABUL.targets}
    # the GCS picture's position of UAV 1 is its last report: within one report of the truth
    rep, true = observer["uavs"][0], truth["uavs"][0]
    d = math.dist(
        frame.to_local(rep["lon_deg"], rep["lat_deg"]),
        frame.to_local(true["lon_deg"], true["lat_deg"]),
    )
    assert d < 40.0 / KABUL.sim.state_rate_hz + 1.0
    search = observer["search"]
    assert len(search["centres"]) == len(search["uav"]) == len(search["visited"]) > 50
    assert 0.0 < search["progress"] < 1.0  # 300 s into the search: some centres passed, not all
    assert set(search["uav"]) <= {1, 2, 3, 4, 5, 6}


def test_cache_keeps_views_apart(flown):
    sess = TrainingSession(1, "instructor", SessionParams(), KABUL)
    sess._map = FastLocalMap(flown.frame)
    sess.snapshot = take(flown, 3, {})
    observer = json.loads(sess.picture_json(ViewFlags.of(Role.OBSERVER)))
    # same instant, built after observer
    planner = json.loads(sess.picture_json(ViewFlags.of(Role.PLANNER)))
    assert any("payload" in u for u in observer["uavs"])
    assert not any("payload" in u for u in planner["uavs"])
    seen = ViewFlags.of(Role.OBSERVER)
    assert sess.picture_json(seen) is sess.picture_json(seen)  # shared


def test_scene_has_the_static_layers():
    s = picture.scene(KABUL)
    assert len(s["area"]) == len(KABUL.area.polygon) >= 4
    assert [o["radius_m"] for o in s["obstacles"]] == [600.0] * 4
    assert {r["id"] for r in s["routes"]} == {r.id for r in KABUL.routes}
    assert [u["id"] for u in s["uavs"]] == [1, 2, 3, 4, 5, 6]
    assert all(u["min_turn_radius_m"] > 0 for u in s["uavs"])
    json.dumps(s)  # serialisable as is


def test_picture_json_never_carries_nan_or_infinity():
    """Browsers refuse a whole picture with a NaN in it; a non-finite number goes out as null."""
    pic = {"uavs": [{"id": 1, "lon_deg": float("nan"), "route": [[1.0, float("inf")]]}]}
    text = picture.to_json(pic)
    assert json.loads(text) == {"uavs": [{"id": 1, "lon_deg": None, "route": [[1.0, None]]}]}
    assert "NaN" not in text and "Infinity" not in text
    plain = {"session": {"name": "NaN drill"}, "t_s": 1.5}  # only a string says NaN
    assert json.loads(picture.to_json(plain)) == plain


def test_every_flight_mode_has_an_operator_label(flown):
    from uastb.domain.messages import FlightMode

    assert set(picture.MODE_LABELS) == {m.value for m in FlightMode}
    pic = picture.build(
        take(flown, 3, {}), KABUL, FastLocalMap(flown.frame), {}, ViewFlags.of(Role.OBSERVER)
    )
    assert all(u["mode_label"] == picture.MODE_LABELS[u["mode"]] for u in pic["uavs"])


def test_a_uav_outside_the_area_is_warned_and_obstacles_say_whether_they_move(flown):
    import dataclasses
    import types

    snap = take(flown, 11, {})
    far = dataclasses.replace(snap.reports[1], x_m=snap.reports[1].x_m + 50_000.0)
    snap = dataclasses.replace(snap, reports=types.MappingProxyType({**snap.reports, 1: far}))
    pic = picture.build(snap, KABUL, FastLocalMap(flown.frame), {}, ViewFlags.of(Role.OBSERVER))
    warned = {u["id"] for u in pic["uavs"] if "outside the search area" in u["health"]["warnings"]}
    assert warned == {1}
    assert all(
        {"moving", "velocity_east_mps", "velocity_north_mps"} <= set(o) for o in pic["obstacles"]
    )
    assert [o["moving"] for o in pic["obstacles"]] == [bool(o[2] or o[3]) for o in snap.obstacles]

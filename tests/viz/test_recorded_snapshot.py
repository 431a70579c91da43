"""A recorded frame is the Snapshot's versioned JSON (uastb.views.snapshot): it round-trips
exactly, and the 3D scene and the GCS picture built from it equal the live ones for every view —
a replay is tailored exactly like live because it is built by the same code."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from uastb.geo import FastLocalMap
from uastb.portal.roles import Role
from uastb.scenario.loader import load_scenario
from uastb.sim.simulation import Simulation
from uastb.views import picture
from uastb.views import scene as sc
from uastb.views import snapshot as snapshots
from uastb.views.flags import FULL, ViewFlags
from uastb.views.snapshot import SnapshotFormatError, take

KABUL = Path(__file__).resolve().parents[2] / "scenarios" / "kabul.xml"


def _stored(snap) -> dict:
    """What a recording keeps and gives back: the JSON text of ``to_json``, parsed."""
    return json.loads(json.dumps(snapshots.to_json(snap), separators=(",", ":")))


@pytest.fixture(scope="module")
def flown():
    """Kabul flown to 80 s (search tours commanded, payloads reporting), its live snapshot."""
    scenario = load_scenario(KABUL)
    sim = Simulation(scenario)
    sim.run(until_s=80.0)
    return scenario, sim, take(sim, 7, {(1, 0): 0x10001, (2, 1): None})


def test_a_snapshot_round_trips_exactly(flown):
    _scenario, sim, live = flown
    back = snapshots.from_json(_stored(live))
    assert snapshots.to_json(back) == snapshots.to_json(live)
    assert back.seq == 7 and back.t_s == sim.t_s and back.uav_ids == live.uav_ids
    assert dict(back.reports) == dict(live.reports) and dict(back.payload) == dict(live.payload)
    assert dict(back.commanded) == dict(live.commanded) and back.controllers == live.controllers
    np.testing.assert_array_equal(
        back.truth_xy_m, np.column_stack((sim.world.uav.x_m, sim.world.uav.y_m))
    )
    np.testing.assert_array_equal(back.truth_energy_pct, sim.world.energy_pct)
    assert back.obstacle_ids == tuple(sim.world.obstacle_ids)  # all four are active at 80 s
    assert not back.truth_xy_m.flags.writeable  # read-only like a live snapshot's arrays


def test_the_replayed_picture_equals_the_live_one_for_every_role(flown):
    scenario, _sim, live = flown
    back = snapshots.from_json(_stored(live))
    local = FastLocalMap(scenario.frame())
    summary, names = {"id": 3, "state": "running"}, {0x10001: "alice"}
    for role in Role:
        view = ViewFlags.of(role)
        want = picture.to_json(picture.build(live, scenario, local, summary, view, names))
        got = picture.to_json(picture.build(back, scenario, local, summary, view, names))
        assert got == want, role
    planner = picture.build(back, scenario, local, summary, ViewFlags.of(Role.PLANNER), names)
    assert "truth" not in planner and not any("payload" in u for u in planner["uavs"])
    assert planner["uavs"][0]["vehicle_holder"] == "alice"


def test_the_replayed_3d_scene_equals_the_live_one(flown):
    scenario, sim, live = flown
    back = snapshots.from_json(_stored(live))
    static = sc.static_scene(scenario)
    for view in (FULL, ViewFlags(map=True, sensor=False, truth=False)):
        a, b = sc.build_frame(live, static, view), sc.build_frame(back, static, view)
        assert [(u.uid, tuple(u.position), u.theta_rad) for u in a.uavs] == [
            (u.uid, tuple(u.position), u.theta_rad) for u in b.uavs
        ]
        assert {t.tid for t in a.targets} == {t.tid for t in b.targets}
        assert set(a.frustums) == set(b.frustums) and set(a.tasks) == set(b.tasks)
    frame = sc.build_frame(back, static, FULL)
    for node in frame.uavs:  # the GCS's picture: within one report of the truth
        k = sim.uav_ids.index(node.uid)
        true = (sim.world.uav.x_m[k], sim.world.uav.y_m[k])
        assert math.dist(node.position[:2], true) < 60.0
        assert node.position[2] == static.alt_m[node.uid]


def test_equal_commands_are_one_object_and_a_lost_link_is_not_extrapolated(flown):
    _scenario, _sim, live = flown
    stored = _stored(live)
    memo: dict = {}
    a = snapshots.from_json(stored, memo)
    b = snapshots.from_json(_stored(live), memo)
    assert a.commanded and all(a.commanded[u] is b.commanded[u] for u in a.commanded)
    lost = _stored(live)
    lost["reports"][0]["t_s"] = live.t_s - 10.0  # the last report is 10 s old
    snap = snapshots.from_json(lost)
    uid = lost["reports"][0]["uav_id"]
    node = sc.uav_node(snap, uid, 1000.0)
    rep = snap.reports[uid]
    assert node.stale and (node.position[0], node.position[1]) == (rep.x_m, rep.y_m)


def test_another_version_or_a_broken_snapshot_is_refused_with_a_reason(flown):
    stored = _stored(flown[2])
    with pytest.raises(SnapshotFormatError, match="version 2; this version reads 1"):
        snapshots.from_json(stored | {"version": 2})
    broken = dict(stored)
    del broken["reports"]
    with pytest.raises(SnapshotFormatError, match="broken snapshot"):
        snapshots.from_json(broken)
    odd = _stored(flown[2])
    odd["commanded"][0][1]["type"] = "NoSuchCommand"
    with pytest.raises(SnapshotFormatError, match="unknown message type 'NoSuchCommand'"):
        snapshots.from_json(odd)

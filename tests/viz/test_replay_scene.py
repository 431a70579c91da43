"""A recorded frame as the 3D scene: UAV poses, tasks and truth tailoring (uastb.viz.replay)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from uastb.geo import FastLocalMap
from uastb.portal import picture
from uastb.record.frames import truth_frame
from uastb.scenario.loader import load_scenario
from uastb.sim.simulation import Simulation
from uastb.sim.snapshot import take
from uastb.viz import replay as rp
from uastb.viz import scene as sc

KABUL = Path(__file__).resolve().parents[2] / "scenarios" / "kabul.xml"
FULL = picture.View(map=True, sensor=True, truth=True)


@pytest.fixture(scope="module")
def recorded():
    """A frame as the recorder stores it (the instructors' picture as JSON, the truth) at 80 s."""
    scenario = load_scenario(KABUL)
    sim = Simulation(scenario)
    sim.run(until_s=80.0)
    snap = take(sim, 1, {})
    pic = picture.build(snap, scenario, FastLocalMap(scenario.frame()), {}, FULL)
    truth = json.loads(json.dumps(truth_frame(sim)))
    return scenario, sim.t_s, json.loads(json.dumps(pic)), truth


def test_recorded_uav_poses_equal_the_truth(recorded):
    scenario, t, pic, truth = recorded
    snap = rp.snapshot_of(t, pic, truth, scenario.frame())
    static = sc.static_scene(scenario)
    frame = sc.build_frame(snap, static, sc.ViewFlags(sensor=True, truth=True))
    assert snap.uav_ids == tuple(truth["ids"]) and len(frame.uavs) == len(truth["ids"])
    rows = dict(zip(truth["ids"], truth["uav"], strict=True))
    for node in frame.uavs:
        x, y, theta = rows[node.uid][:3]
        assert math.hypot(node.position[0] - x, node.position[1] - y) < 1.0
        assert abs(math.remainder(node.theta_rad - theta, 2 * math.pi)) < 0.01
        assert node.position[2] == static.alt_m[node.uid]
        assert not node.stale
    assert np.allclose(snap.truth_xy_m, np.array(truth["uav"])[:, :2])
    assert snap.seq == round(t * 1000) and snap.t_s == t


def test_a_replayed_frame_is_tailored_like_live(recorded):
    scenario, t, pic, truth = recorded
    snap = rp.snapshot_of(t, pic, truth, scenario.frame())
    static = sc.static_scene(scenario)
    full = sc.build_frame(snap, static, sc.ViewFlags(sensor=True, truth=True))
    plain = sc.build_frame(snap, static, sc.ViewFlags(sensor=False, truth=False))
    assert {tg.tid for tg in full.targets} == {tg[0] for tg in truth["targets"]}
    assert {tg.tid for tg in plain.targets} == set(truth["found"])
    assert plain.coverage_fraction is None and full.coverage_fraction == truth["coverage"]
    assert plain.frustums == {} and set(full.frustums) == set(snap.payload)
    assert len(full.obstacles) == len(truth["obstacles"])
    # the commanded search tours are drawn, at the UAV's height, from the recorded lon/lat
    assert full.tasks and all(task.kind in ("route", "loiter") for task in full.tasks.values())


def test_equal_commands_are_one_object_and_a_lost_link_is_not_extrapolated(recorded):
    scenario, t, pic, truth = recorded
    memo: dict = {}
    a = rp.snapshot_of(t, pic, truth, scenario.frame(), memo)
    b = rp.snapshot_of(t + 0.5, pic, truth, scenario.frame(), memo)
    assert a.commanded and all(a.commanded[u] is b.commanded[u] for u in a.commanded)
    lost = json.loads(json.dumps(pic))
    u0 = lost["uavs"][0]
    u0["link_age_s"] = 10.0
    snap = rp.snapshot_of(t, lost, truth, scenario.frame())
    node = sc.uav_node(snap, u0["id"], 1000.0)
    rep = snap.reports[u0["id"]]
    assert node.stale and (node.position[0], node.position[1]) == (rep.x_m, rep.y_m)
    assert rep.t_s == pytest.approx(pic["t_s"] - 10.0)

"""Instructor injects change the truth only, and the swarm reacts as in flight: a pop-up obstacle
in a UAV's path is sensed and avoided; a new target is found; a cut GCS link makes the UAV lost
to the GCS until it is restored; a lost UAV stops and the search completes without it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from simsteps import step_for
from uastb.scenario.loader import load_scenario
from uastb.sim import injects
from uastb.sim.gcs import LOST_AFTER_S
from uastb.sim.simulation import Simulation

XDIST_SPREAD = True  # independent whole-mission tests (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[2]
CROSSING = load_scenario(ROOT / "scenarios" / "crossing.xml")
KABUL = load_scenario(ROOT / "scenarios" / "kabul.xml")


KABUL = load_scenario(ROOT / "scenarios" / "kabul.xml")


def test_in_a_strong_wind_the_search_goes_on_inside_the_area():
    """15 m/s from 090° (half the cruise speed) from t = 100 s: a waypoint the wind blows the UAV
    past is aimed at again (the follower's "arrived, fly straight" used to end the search and
    send the UAVs out of the area at cruise speed)."""
    sim = Simulation(KABUL)
    step_for(sim, 100)
    before = [a.tour_progress[0] for a in sim.agents]
    injects.set_wind(sim, -15.0, 0.0)
    poly = KABUL.area.lonlat_array()
    x0, y0 = sim.frame.to_local(poly[:, 0].min(), poly[:, 1].min())
    x1, y1 = sim.frame.to_local(poly[:, 0].max(), poly[:, 1].max())
    worst = [0.0]

    def outside(s: Simulation) -> None:
        u = s.world.uav
        off = np.maximum.reduce([x0 - u.x_m, u.x_m - x1, y0 - u.y_m, u.y_m - y1, 0 * u.x_m])
        worst[0] = max(worst[0], float(off.max()))

    step_for(sim, 400, every=outside)
    after = [a.tour_progress[0] for a in sim.agents]
    assert all(b - a >= 3 for a, b in zip(before, after, strict=True)), (before, after)
    assert worst[0] < 1500.0, worst  # turns back over the edge, never flies away


def test_a_pop_up_obstacle_ahead_is_sensed_and_avoided():
    sim = Simulation(CROSSING)
    step_for(sim, 20)
    u = sim.world.uav
    ahead = 1800.0
    x = u.x_m[0] + ahead * math.cos(u.theta_rad[0])
    y = u.y_m[0] + ahead * math.sin(u.theta_rad[0])
    rec = injects.add_obstacle(sim, x, y, 300.0)
    assert rec.kind == "obstacle" and rec.id in sim.world.obstacle_ids
    closest = []
    step_for(
        sim,
        150,
        lambda s: closest.append(math.hypot(s.world.uav.x_m[0] - x, s.world.uav.y_m[0] - y)),
    )
    assert min(closest) > 300.0  # never inside it
    assert min(closest) < ahead  # it did fly past it (the obstacle was on its way)
    assert any("inject obstacle" in e for _, e in sim.events)


def test_an_injected_target_is_found_by_a_passing_uav():
    sim = Simulation(CROSSING)
    step_for(sim, 10)
    u = sim.world.uav
    x = u.x_m[1] + 600.0 * math.cos(u.theta_rad[1])
    y = u.y_m[1] + 600.0 * math.sin(u.theta_rad[1])
    rec = injects.add_target(sim, x, y)
    step_for(sim, 60)
    assert rec.id in sim.gcs.found  # detected, reported over the data link


def test_a_cut_gcs_link_loses_the_uav_to_the_gcs_until_restored():
    sim = Simulation(CROSSING)
    step_for(sim, 10)
    injects.set_link(sim, 0, 2, up=False)
    step_for(sim, LOST_AFTER_S + 2)
    assert 2 in sim.gcs.lost and 1 not in sim.gcs.lost
    assert sim.world.uav.alive.all()  # the UAV itself flies on
    injects.set_link(sim, 2, 0, up=True)
    step_for(sim, 3)
    assert 2 not in sim.gcs.lost


def test_a_lost_uav_stops_and_the_others_complete_its_search():
    sim = Simulation(KABUL)
    step_for(sim, 60)
    injects.lose_uav(sim, 3)
    k = sim.uav_ids.index(3)
    where = (sim.world.uav.x_m[k], sim.world.uav.y_m[k])
    with pytest.raises(injects.InjectError):
        injects.lose_uav(sim, 3)
    while sim.gcs.phase is not None and sim.gcs.phase.spec.kind == "search" and sim.t_s < 2500:
        sim.step()
    assert 3 in sim.gcs.lost
    assert sim.gcs.phase is None or sim.gcs.phase.spec.kind != "search"  # not stuck waiting on 3
    assert (sim.world.uav.x_m[k], sim.world.uav.y_m[k]) == where
    # the others took over the centres UAV 3 had not reached: the area is still covered
    # (0.859 when nobody did, on this seed)
    search = next(p for p in sim.gcs.phases if p.spec.kind == "search")
    assert search.detail["handed_over"] > 0
    assert sim.world.coverage.fraction >= 0.98


def test_bad_injects_are_refused_and_change_nothing():
    sim = Simulation(CROSSING)
    cut = set(sim.links.cut_links)
    for bad in (
        lambda: injects.set_link(sim, 1, 1, up=False),
        lambda: injects.set_link(sim, 1, 99, up=False),
        lambda: injects.lose_uav(sim, 99),
        lambda: injects.add_obstacle(sim, 0.0, 0.0, 0.0),
    ):
        with pytest.raises(injects.InjectError):
            bad()
    assert sim.links.cut_links == cut and sim.world.uav.alive.all()
    assert len(sim.world.obstacles) == len(CROSSING.obstacles)
    np.testing.assert_array_equal(sim.world.obstacle_appears_s.shape, (len(CROSSING.obstacles),))


def test_wind_drifts_a_uav_and_its_guidance_still_reaches_the_waypoints():
    sim = Simulation(CROSSING)
    still = Simulation(CROSSING)
    rec = injects.set_wind(sim, 8.0, 0.0)  # 8 m/s towards the east (from 270°)
    assert "from 270" in rec.detail
    sim.step()
    still.step()
    dx = sim.world.uav.x_m - still.world.uav.x_m
    np.testing.assert_allclose(dx, 8.0 * sim.dt, atol=1e-9)  # one step: exactly the drift
    step_for(sim, 400)
    assert sim.world.uav.alive.all()
    assert sim.metrics.min_clearance_m >= 0  # no incursion in the wind
    with pytest.raises(injects.InjectError):
        injects.set_wind(sim, 70.0, 0.0)
    assert injects.set_wind(sim, 0.0, 0.0).detail == "calm"


def test_a_formation_re_forms_without_a_lost_uav_that_relayed_the_reference():
    """Kabul's S(t) reaches UAV 4 only through UAV 2: with UAV 2 lost, the GCS gives UAV 4 the
    reference itself, and both formations converge without UAV 2 (they did not before)."""
    sim = Simulation(KABUL)
    step_for(sim, 60)
    injects.lose_uav(sim, 2)
    m = sim.run().metrics
    assert 2 in sim.gcs.lost
    assert m["formations_converged"] == "2/2", m["formations"]
    assert m["formation_rms_error_m"] < 25.0

"""Fuel/battery: a full tank lasts the endurance at cruise (closed form), flying off cruise
costs more (P/Pc = ½(v/vc)³ + ½(vc/v)), so does climbing ((L/D)·ḣ/vc), a dry tank loses the
UAV; the level and its use reach the GCS in the state reports (#3002) and the picture warns at
bingo."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from simsteps import step_for
from uastb.domain.messages import GCS_ID, SteeringCommand
from uastb.geo import FastLocalMap
from uastb.portal.roles import Role
from uastb.scenario.loader import load_scenario
from uastb.sim.simulation import Simulation
from uastb.sim.world import IDLE_POWER, LIFT_TO_DRAG, World
from uastb.views import picture
from uastb.views.flags import ViewFlags
from uastb.views.snapshot import take

ROOT = Path(__file__).resolve().parents[2]
CROSSING = load_scenario(ROOT / "scenarios" / "crossing.xml")


def _fly(world: World, seconds: float, speed: np.ndarray, dt: float = 0.5) -> None:
    for _ in range(round(seconds / dt)):
        world.advance(dt, speed, np.zeros_like(speed))


def test_burn_at_cruise_and_off_cruise_matches_the_power_curve():
    world = World(CROSSING)
    vc = world.cruise_mps.copy()
    speed = vc.copy()
    speed[1] = 1.2 * vc[1]  # one UAV flies 20 % fast
    _fly(world, 600.0, speed)
    used = 100.0 - world.energy_pct
    at_cruise = 100.0 * 600.0 / world.endurance_s[0]
    assert used[0] == pytest.approx(at_cruise, rel=1e-9)
    factor = 0.5 * 1.2**3 + 0.5 / 1.2
    assert used[1] == pytest.approx(100.0 * 600.0 / world.endurance_s[1] * factor, rel=1e-9)
    assert world.energy_rate_pctps[0] == pytest.approx(100.0 / world.endurance_s[0])


def test_climbing_costs_the_potential_energy_gained_and_descending_idles():
    """Level at cruise plus (L/D)·ḣ/vc while climbing: a climb of Δh costs, beyond the level
    flight, 100 %/endurance × (L/D)·Δh/vc — whatever the climb rate; a descent burns at the
    idle floor, not below."""
    world = World(CROSSING)
    vc = world.cruise_mps.copy()
    alt = world.alt_m.copy()
    rate = np.array([5.0, 2.5, 0.0, -5.0])  # m/s: climb fast, climb slow, level, descend
    dt = 0.5
    for _ in range(round(100.0 / dt)):
        alt = alt + rate * dt
        world.advance(dt, vc, np.zeros_like(vc), alt)
    used = 100.0 - world.energy_pct
    level = 100.0 * 100.0 / world.endurance_s
    assert used[2] == pytest.approx(level[2], rel=1e-9)
    for k, dh in ((0, 500.0), (1, 250.0)):
        extra = 100.0 / world.endurance_s[k] * LIFT_TO_DRAG * dh / vc[k]
        assert used[k] == pytest.approx(level[k] + extra, rel=1e-9)
    assert used[3] == pytest.approx(level[3] * IDLE_POWER, rel=1e-9)
    assert np.array_equal(world.alt_m, alt)


def test_a_steered_climb_in_the_mission_costs_energy():
    """The autopilot's climb (5 m/s to +600 m) reaches the world's energy account."""
    level, climbed = Simulation(CROSSING), Simulation(CROSSING)
    for sim in (level, climbed):  # the GCS holds control after the first seconds
        step_for(sim, 5.0)
    agent = climbed.agents[0]
    agent.receive(
        climbed.t_s, SteeringCommand(climbed.t_s, None, None, agent.alt_m + 600.0), GCS_ID
    )
    for sim in (level, climbed):
        step_for(sim, 150.0)
    assert agent.alt_m == pytest.approx(level.agents[0].alt_m + 600.0)
    extra = level.world.energy_pct[0] - climbed.world.energy_pct[0]
    vc = climbed.world.cruise_mps[0]
    expect = 100.0 / climbed.world.endurance_s[0] * LIFT_TO_DRAG * 600.0 / vc
    assert extra == pytest.approx(expect, rel=0.1)  # the flights differ a little besides


def test_a_dry_tank_loses_the_uav():
    scen = CROSSING.model_copy(
        update={"uavs": tuple(u.model_copy(update={"endurance_s": 60.0}) for u in CROSSING.uavs)}
    )
    world = World(scen)
    speed = world.cruise_mps.copy()
    _fly(world, 59.0, speed)
    assert world.uav.alive.all() and (world.energy_pct > 0).all()
    _fly(world, 2.0, speed)
    assert not world.uav.alive.any() and (world.energy_pct == 0).all()
    assert all(math.isclose(t, 60.0, abs_tol=0.5) for t in world.engine_out_s.values())


def test_energy_reaches_the_gcs_and_the_picture_warns_at_bingo():
    sim = Simulation(CROSSING)
    for _ in range(40):
        sim.step()
    sim.world.energy_pct[0] = 15.0  # below the 20 % bingo
    for _ in range(8):
        sim.step()
    uid = sim.uav_ids[0]
    rep = sim.gcs.states[uid]
    assert rep.energy_pct == pytest.approx(15.0, abs=0.05)  # the report carries the gauge
    assert rep.energy_rate_pctps > 0
    snap = take(sim, 1, {})
    pic = picture.build(snap, CROSSING, FastLocalMap(sim.frame), {}, ViewFlags.of(Role.PLANNER))
    health = next(u for u in pic["uavs"] if u["id"] == uid)["health"]
    assert health["engine"] == "running" and health["energy_pct"] == pytest.approx(15.0, abs=0.1)
    assert any("bingo" in w for w in health["warnings"])
    expected_min = health["energy_pct"] / health["energy_use_pct_per_min"]
    assert health["endurance_left_min"] == pytest.approx(expected_min, rel=0.01)
    other = next(u for u in pic["uavs"] if u["id"] == sim.uav_ids[1])["health"]
    assert not any("bingo" in w for w in other["warnings"])

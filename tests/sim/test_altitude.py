"""The autopilot's altitude hold: a steered altitude is reached at the climb rate and held, also
after manual steering ends; it is reported in #4000 and drives the payload's geometry."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from simsteps import step_for
from uastb.domain.messages import (
    FLIGHT_MODE_AUTOPILOT,
    GCS_ID,
    ModeCommand,
    PayloadCommand,
    SteeringCommand,
)
from uastb.scenario.loader import load_scenario
from uastb.sim.simulation import Simulation

ROOT = Path(__file__).resolve().parents[2]
CROSSING = load_scenario(ROOT / "scenarios" / "crossing.xml")


def test_a_steered_altitude_is_reached_at_the_climb_rate_and_held():
    sim = Simulation(CROSSING)
    step_for(sim, 5)
    agent = sim.agents[0]
    start = agent.alt_m
    rate = agent.cfg.climb_rate_mps
    agent.receive(sim.t_s, SteeringCommand(sim.t_s, None, None, start + 300.0), GCS_ID)
    step_for(sim, 20)
    assert agent.alt_m == pytest.approx(start + 20 * rate, abs=rate * sim.dt * 2)
    assert agent.climb_mps == pytest.approx(rate)
    step_for(sim, 60)
    assert agent.alt_m == pytest.approx(start + 300.0) and agent.climb_mps == 0.0
    assert sim.gcs.states[agent.uav_id].alt_m == pytest.approx(start + 300.0)  # what the GCS got
    # back to the autopilot: the altitude stays where the operator put it
    agent.receive(sim.t_s, ModeCommand(sim.t_s, FLIGHT_MODE_AUTOPILOT), GCS_ID)
    step_for(sim, 10)
    assert agent.alt_m == pytest.approx(start + 300.0)
    # below the floor: held at the minimum altitude
    agent.receive(sim.t_s, SteeringCommand(sim.t_s, None, None, 10.0), GCS_ID)
    step_for(sim, (start + 300.0) / rate + 30)
    assert agent.alt_m == pytest.approx(agent.cfg.min_altitude_m)


def test_the_payload_looks_down_more_steeply_from_higher_up():
    sim = Simulation(CROSSING)
    step_for(sim, 2)
    agent = sim.agents[0]
    x, y = float(sim.world.uav.x_m[0]), float(sim.world.uav.y_m[0])
    target = (x + 2000.0, y)
    agent.receive(sim.t_s, PayloadCommand(sim.t_s, None, None, None, target), GCS_ID)
    step_for(sim, 1)
    low = -agent.gimbal[1]
    agent.receive(sim.t_s, SteeringCommand(sim.t_s, None, None, agent.alt_m + 1000.0), GCS_ID)
    step_for(sim, 1000.0 / agent.cfg.climb_rate_mps + 5)
    high = -agent.gimbal[1]
    ground = math.dist(target, (float(sim.world.uav.x_m[0]), float(sim.world.uav.y_m[0])))
    assert high > low
    assert high == pytest.approx(math.atan2(agent.alt_m, ground), abs=0.02)

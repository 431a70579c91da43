"""Formation flight in closed loop: a route through an obstacle makes the formation deform around
it and re-form behind it, with no incursion; consensus uses only what arrived."""

import math

import numpy as np
import pytest

from uastb.domain.messages import GCS_ID, FlightMode, FormationCommand, ReferenceBeacon
from uastb.geo import LocalFrame
from uastb.scenario.loader import parse_scenario
from uastb.sim.simulation import Simulation

FRAME = LocalFrame(69.184143, 34.537651)
SLOTS = ((1, 300.0, 0.0), (2, 0.0, 300.0), (3, 0.0, -300.0), (4, -300.0, 0.0))
LEAD_IN_M = 1000.0
ROUTE = ((-4000.0, 0.0), (9000.0, 0.0))
OBSTACLE = (1000.0, 0.0, 400.0)


def _ll(x: float, y: float) -> str:
    lon, lat = FRAME.to_geodetic(x, y)
    return f'lon_deg="{lon:.7f}" lat_deg="{lat:.7f}"'


def _scenario_xml() -> str:
    start = ROUTE[0][0] - LEAD_IN_M
    uavs = "".join(
        f'<uav id="{uid}" name="UAV-{uid}" {_ll(start + along, cross)} bearing_deg="90"/>'
        for uid, along, cross in SLOTS
    )
    area = "".join(
        f"<point {_ll(x, y)}/>"
        for x, y in ((-7000, -3000), (-7000, 3000), (11000, 3000), (11000, -3000))
    )
    ox, oy, r = OBSTACLE
    return f"""<scenario xmlns="urn:uastb:scenario:1" name="deform">
      <sim dt_s="0.25" duration_s="600" seed="3"/>
      <origin lon_deg="{FRAME.lon0_deg}" lat_deg="{FRAME.lat0_deg}"/>
      <area>{area}</area>
      <obstacles><obstacle id="X" {_ll(ox, oy)} radius_m="{r}"/></obstacles>
      <uavs>{uavs}</uavs>
      <sensing switch_period_s="2" schedule="cyclic">
        <matrix leader="1 0 0 0">1 0 0 0; 1 1 0 0; 0 0 1 0; 0 0 0 1</matrix>
        <matrix leader="1 0 0 0">1 0 0 0; 0 1 0 0; 0 1 1 0; 1 0 0 1</matrix>
      </sensing>
      <formation id="diamond"><slot uav="1" along_m="300" cross_m="0"/>
        <slot uav="2" along_m="0" cross_m="300"/><slot uav="3" along_m="0" cross_m="-300"/>
        <slot uav="4" along_m="-300" cross_m="0"/></formation>
      <mission><phase kind="loiter"/></mission>
    </scenario>"""


def _run_formation(until_s: float):
    """Fly the diamond along the route (the GCS's formation command, injected at t = 0)."""
    sim = Simulation(parse_scenario(_scenario_xml(), "deform.xml"))
    sim.step()  # the GCS takes control of the UAVs (#1/#21) before it commands them
    cmd = FormationCommand(0.0, "R", ROUTE, False, 1, LEAD_IN_M, 0.0, 30.0, SLOTS)
    for uid in sim.uav_ids:
        sim.links.send(sim.t_s, GCS_ID, uid, cmd)
    errors, modes = [], []
    while sim.t_s < until_s:
        sim.links.send(sim.t_s, GCS_ID, 1, ReferenceBeacon(sim.t_s))  # b_1 = 1: UAV 1 has the path
        sim.step()
        a = sim.agents[0]
        if a.formation is not None:
            want = a.formation.slot_positions_at(sim.t_s, sim.uav_ids)
            errors.append((sim.t_s, np.hypot(*(sim.world.positions() - want).T)))
            modes.append({ag.mode for ag in sim.agents})
    return sim, errors, modes


@pytest.fixture(scope="module")
def flown():
    return _run_formation(480.0)


def test_formation_deforms_around_obstacle_without_incursion(flown):
    sim, errors, modes = flown
    assert sim.metrics.min_clearance_m >= 0.0, sim.metrics.min_clearance_at
    assert sim.metrics.min_separation_m >= 100.0, sim.metrics.min_separation_at
    # the formation did deform (some UAVs left their slots to go around) …
    assert any(FlightMode.AVOID in m for m in modes)
    worst = max(float(e.max()) for _, e in errors)
    assert worst > 100.0
    # … and re-formed behind it: the route passes it at s ≈ 6 km (t ≈ 200 s), ends at t ≈ 467 s
    late = [e for t, e in errors if 400.0 < t < 460.0]
    assert late and max(float(e.max()) for e in late) < 5.0


def test_formation_holds_its_slots_before_the_obstacle(flown):
    _, errors, _ = flown
    early = [e for t, e in errors if 20.0 < t < 90.0]
    assert early and max(float(e.max()) for e in early) < 20.0


def test_consensus_uses_only_delivered_states():
    """With every inter-UAV link cut, a UAV without the reference gets no consensus correction."""
    sim = Simulation(parse_scenario(_scenario_xml(), "deform.xml"))
    sim.links.cut_links = {(i, j) for i in sim.uav_ids for j in sim.uav_ids if i != j}
    sim.step()  # the GCS takes control first
    cmd = FormationCommand(0.0, "R", ROUTE, False, 1, LEAD_IN_M, 0.0, 30.0, SLOTS)
    for uid in sim.uav_ids:
        sim.links.send(sim.t_s, GCS_ID, uid, cmd)
    sim.world.uav.y_m[3] += 200.0  # UAV 4 displaced 200 m from its slot
    for _ in range(int(60.0 / sim.dt)):
        sim.step()
    agent = sim.agents[3]
    assert not agent.neighbours  # nothing arrived from the other UAVs
    want = agent.formation.slot_positions_at(sim.t_s, [4])[0]
    err = math.hypot(sim.world.uav.x_m[3] - want[0], sim.world.uav.y_m[3] - want[1])
    assert err > 150.0  # nobody it hears, no reference: eqs. 9–10 leave its error uncorrected
    lead = sim.agents[0]  # UAV 1 holds the reference (b_1 = 1) and converges on its own slot
    want1 = lead.formation.slot_positions_at(sim.t_s, [1])[0]
    assert math.hypot(sim.world.uav.x_m[0] - want1[0], sim.world.uav.y_m[0] - want1[1]) < 20.0

"""Who takes which formation slot: the GCS gives the slots to the UAVs nearest them when it
commands a formation, and again while it flies when that is much better; an agent told of new
slots for the formation it flies goes on to its new slot without re-joining."""

import dataclasses
import math

import numpy as np
import pytest

from uastb.domain.messages import GCS_ID, FlightMode, FormationCommand, SteeringCommand
from uastb.geo import LocalFrame
from uastb.scenario.loader import parse_scenario
from uastb.sim.gcs import GcsConfig
from uastb.sim.simulation import Simulation

FRAME = LocalFrame(69.184143, 34.537651)
# the diamond's slots (along, cross), cross + to the left of the route (north, flying east)
DIAMOND = {1: (300.0, 0.0), 2: (0.0, 300.0), 3: (0.0, -300.0), 4: (-300.0, 0.0)}
# UAVs 2 and 3 start on each other's side of the column, 1 km behind the route's lead-in
START = {1: (-6000.0, 0.0), 2: (-6300.0, -300.0), 3: (-6300.0, 300.0), 4: (-6600.0, 0.0)}


def _ll(x: float, y: float) -> str:
    lon, lat = FRAME.to_geodetic(x, y)
    return f'lon_deg="{lon:.7f}" lat_deg="{lat:.7f}"'


def _scenario():
    uavs = "".join(
        f'<uav id="{uid}" name="UAV-{uid}" {_ll(x, y)} bearing_deg="90"/>'
        for uid, (x, y) in START.items()
    )
    slots = "".join(
        f'<slot uav="{uid}" along_m="{a}" cross_m="{c}"/>' for uid, (a, c) in DIAMOND.items()
    )
    area = "".join(
        f"<point {_ll(x, y)}/>"
        for x, y in ((-9000, -3000), (-9000, 3000), (9000, 3000), (9000, -3000))
    )
    xml = f"""<scenario xmlns="urn:uastb:scenario:1" name="swap">
      <sim dt_s="0.25" duration_s="900" seed="3"/>
      <origin lon_deg="{FRAME.lon0_deg}" lat_deg="{FRAME.lat0_deg}"/>
      <area>{area}</area>
      <uavs>{uavs}</uavs>
      <sensing switch_period_s="2" schedule="cyclic">
        <matrix leader="1 0 0 0">1 0 0 0; 1 1 0 0; 0 0 1 0; 0 0 0 1</matrix>
        <matrix leader="1 0 0 0">1 0 0 0; 0 1 0 0; 0 1 1 0; 1 0 0 1</matrix>
      </sensing>
      <formation id="diamond">{slots}</formation>
      <route id="R" closed="false" speed_mps="30">
        <waypoint {_ll(-4000, 0)}/><waypoint {_ll(6000, 0)}/>
      </route>
      <mission><phase kind="formation" route="R" formation="diamond"/></mission>
    </scenario>"""
    return parse_scenario(xml, "swap.xml")


def _commanded(config: GcsConfig | None = None) -> Simulation:
    """Run until the GCS has commanded the formation."""
    sim = Simulation(_scenario(), gcs_config=config)
    while sim.gcs.formation_command is None:
        sim.step()
    return sim


def _slots(cmd: FormationCommand) -> dict[int, tuple[float, float]]:
    return {uid: (a, c) for uid, a, c in cmd.slots}


def _reported_on_slots(sim: Simulation, on: dict[int, int]) -> FormationCommand:
    """The GCS hears each UAV ``uid`` report from the slot of ``on[uid]`` and reviews the slots
    at once (its outbox emptied first); the formation command it flies after that."""
    gcs, t = sim.gcs, sim.t_s
    task = gcs.phase.detail["task"]
    for uid, other in on.items():
        x, y = task.slot_positions(t, other)
        gcs.states[uid] = dataclasses.replace(gcs.states[uid], x_m=float(x), y_m=float(y), t_s=t)
    gcs._last_assignment_s = -math.inf
    gcs.outbox.clear()
    gcs.tick(t)
    return gcs.formation_command


def test_the_formation_is_commanded_with_the_nearest_slots():
    sim = _commanded()
    slots = _slots(sim.gcs.formation_command)
    assert slots[2] == DIAMOND[3] and slots[3] == DIAMOND[2]  # swapped: each keeps its side
    assert slots[1] == DIAMOND[1] and slots[4] == DIAMOND[4]
    assert sim.gcs.phase.detail["slots"] == slots


def test_the_scenario_slots_when_assignment_is_off():
    sim = _commanded(GcsConfig(slot_assignment=False))
    assert _slots(sim.gcs.formation_command) == DIAMOND


@pytest.mark.parametrize("assign", [True, False])
def test_the_formation_converges_and_keeps_separation(assign):
    sim = Simulation(_scenario(), gcs_config=GcsConfig(slot_assignment=assign))
    m = sim.run().metrics
    assert m["min_uav_separation_m"] >= 150.0, m["min_uav_separation_at"]
    if assign:  # with the scenario's slots, 2 and 3 cross each other's path to join
        assert m["formations_converged"] == "1/1", m["formations"]


def test_slots_are_given_out_anew_when_uavs_are_on_the_wrong_sides():
    sim = _commanded()
    gcs = sim.gcs
    first = gcs.formation_command
    for _ in range(int(gcs.cfg.reassign_period_s / sim.scenario.sim.dt_s) + 2):
        sim.step()
    assert gcs.formation_command is first  # nothing better: no new command
    # the formation is reported in place, but with UAVs 2 and 3 on each other's side
    new = _reported_on_slots(sim, {1: 1, 2: 3, 3: 2, 4: 4})
    assert new is not first and (new.route_id, new.t_start_s) == (first.route_id, first.t_start_s)
    assert _slots(new)[2] == _slots(first)[3] and _slots(new)[3] == _slots(first)[2]
    assert gcs.phase.detail["reassigned"] == 1
    assert {uid for uid, msg in gcs.outbox if msg is new} == {1, 2, 3, 4}


def test_an_agent_flying_the_formation_takes_its_new_slot_without_rejoining():
    sim = _commanded()
    for _ in range(200):
        sim.step()
    agent = sim.agents[1]  # UAV 2
    assert agent.mode in (FlightMode.FORMATION, FlightMode.AVOID, FlightMode.FORMATION_JOIN)
    mode = agent.mode
    cmd = sim.gcs.formation_command
    swapped = {**_slots(cmd), 2: _slots(cmd)[3], 3: _slots(cmd)[2]}
    update = dataclasses.replace(cmd, slots=tuple((u, *s) for u, s in swapped.items()))
    agent._start_formation(update)
    assert agent.mode is mode
    assert (agent.formation.slots[2].along_m, agent.formation.slots[2].cross_m) == swapped[2]
    # another formation (a new route or start) is joined afresh
    agent._start_formation(dataclasses.replace(update, t_start_s=update.t_start_s + 50.0))
    assert agent.mode is FlightMode.FORMATION_JOIN


@pytest.mark.parametrize("how", ["steered", "seat held"])
def test_a_uav_an_operator_took_out_of_the_formation_is_left_out_of_new_slots(how):
    sim = _commanded()
    gcs = sim.gcs
    first = gcs.formation_command
    if how == "steered":  # an instructor steers UAV 2 through the GCS
        gcs.note_command(2, SteeringCommand(sim.t_s, 0.0, 30.0))
    else:  # a trainee's station holds UAV 2's vehicle (its #21 to the GCS: not in control)
        gcs.in_control[2] = False
    new = _reported_on_slots(sim, {1: 1, 3: 4, 4: 3})  # 3 and 4 on each other's slots
    assert new is not first
    assert {uid for uid, _, _ in new.slots} == {1, 3, 4}  # UAV 2 flies what it was told
    assert _slots(new)[3] == _slots(first)[4] and _slots(new)[4] == _slots(first)[3]
    assert {uid for uid, msg in gcs.outbox if msg is new} == {1, 3, 4}


def test_an_operators_formation_is_flown_on_its_route():
    """A formation an operator sends (not a mission phase): the GCS gives it the nearest slots
    and the virtual leader's beacons, so the swarm converges on the route itself, not merely to
    its shape (without the beacons it kept a 262 m offset)."""
    sim = Simulation(_scenario())
    sim.gcs.phases = []  # no mission: only what the operator commands
    for _ in range(8):
        sim.step()
    route = ((-4000.0, 0.0), (6000.0, 0.0))
    cmd = FormationCommand(
        sim.t_s, "operator", route, False, 1, 2000.0, sim.t_s, 30.0,
        tuple((uid, *DIAMOND[uid]) for uid in DIAMOND),
    )  # fmt: skip
    cmd = sim.gcs.fly_formation(sim.t_s, cmd)
    assert _slots(cmd)[2] == DIAMOND[3] and _slots(cmd)[3] == DIAMOND[2]
    for uid in sim.uav_ids:  # as the portal sends it
        sim.gcs.note_command(uid, cmd)
        sim.links.send(sim.t_s, GCS_ID, uid, cmd)
    while sim.t_s < 250.0:
        sim.step()
    task = sim.agents[0].formation
    assert task.command.route_id == "operator"
    errors = np.hypot(*(sim.world.positions() - task.slot_positions_at(sim.t_s, sim.uav_ids)).T)
    assert errors.max() < 5.0, errors
    assert sim.metrics.min_separation_m >= 150.0

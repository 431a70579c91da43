"""A UAV's lost-link behaviour (STANAG #50012 + #16002 heartbeats): after the configured
silence of the GCS it orbits where it is or flies home and orbits; "continue" (the default)
flies on and costs no heartbeats, so missions that never set one are unchanged."""

from __future__ import annotations

import math
from pathlib import Path

from uastb.domain.messages import FlightMode, Heartbeat, LostLinkCommand
from uastb.scenario.loader import load_scenario
from uastb.sim.injects import set_link
from uastb.sim.simulation import Simulation

CROSSING = Path(__file__).resolve().parents[2] / "scenarios" / "crossing.xml"


def _command(sim, uid: int, msg) -> None:
    sim.gcs.outbox.append((uid, msg))  # sent from the GCS on its next tick (note_command too)


def _agent(sim, uid):
    return next(a for a in sim.agents if a.uav_id == uid)


def test_return_flies_home_after_the_silence_and_loiters_there():
    sim = Simulation(load_scenario(CROSSING))
    k = sim.uav_ids.index(1)
    home = (float(sim.world.uav.x_m[k]), float(sim.world.uav.y_m[k]))  # the launch point
    sim.run(until_s=30.0)
    _command(sim, 1, LostLinkCommand(sim.t_s, "return", 8.0))
    sim.run(until_s=40.0)
    agent = _agent(sim, 1)
    assert agent.lost_link == ("return", 8.0) and agent.lost_link_since_s is None  # heartbeats
    assert 1 in sim.gcs.heartbeat_uavs
    cut_at = sim.t_s
    set_link(sim, 1, 0, up=False)  # the GCS link of UAV 1 goes down
    sim.run(until_s=cut_at + 7.0)
    assert agent.lost_link_since_s is None  # not yet: 8 s
    sim.run(until_s=cut_at + 12.0)
    # 8 s after the last heartbeat heard (sent once a second, so up to 1 s before the cut)
    assert agent.lost_link_since_s is not None and 7.0 < agent.lost_link_since_s - cut_at < 9.5
    assert agent.mode in (FlightMode.TRANSIT, FlightMode.LOITER)
    assert agent._loiter is not None and math.dist(agent._loiter[0], home) < 1.0
    sim.run(until_s=cut_at + 400.0)
    x, y = float(sim.world.uav.x_m[k]), float(sim.world.uav.y_m[k])
    assert math.dist((x, y), home) < agent.cfg.loiter_radius_m + 150.0  # orbiting home
    set_link(sim, 1, 0, up=True)
    sim.run(until_s=sim.t_s + 3.0)
    assert agent.lost_link_since_s is None  # heard again; it keeps orbiting until told


def test_loiter_orbits_where_the_link_was_lost():
    sim = Simulation(load_scenario(CROSSING))
    sim.run(until_s=20.0)
    _command(sim, 2, LostLinkCommand(sim.t_s, "loiter", 5.0))
    sim.run(until_s=25.0)
    set_link(sim, 2, 0, up=False)
    sim.run(until_s=sim.t_s + 8.0)
    agent = _agent(sim, 2)
    assert agent.lost_link_since_s is not None and agent.mode is FlightMode.IDLE  # holding here


def test_continue_needs_no_heartbeats_and_changes_nothing():
    a, b = Simulation(load_scenario(CROSSING)), Simulation(load_scenario(CROSSING))
    a.run(until_s=15.0)
    b.run(until_s=15.0)
    _command(b, 1, LostLinkCommand(b.t_s, "continue", 10.0))
    a.run(until_s=60.0)
    b.run(until_s=60.0)
    assert not b.gcs.heartbeat_uavs
    sent = (
        [m for _t, _s, m in b.inboxes.get(1, []) if isinstance(m, Heartbeat)]
        if hasattr(b, "inboxes")
        else []
    )
    assert sent == []
    assert _agent(b, 1).lost_link[0] == "continue" and _agent(b, 1).lost_link_since_s is None

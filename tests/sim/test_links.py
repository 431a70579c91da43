"""Link model: S(t) decides which UAV states arrive; latency, loss and cut links."""

import numpy as np

from uastb.domain.messages import GCS_ID, FlightMode, StateReport
from uastb.sim.links import LinkModel

S1 = np.array([[1, 0, 0], [1, 1, 0], [0, 0, 1]])  # 2 hears 1 only
S2 = np.array([[1, 0, 0], [0, 1, 0], [0, 1, 1]])  # 3 hears 2 only


def _report(uid: int, t: float) -> StateReport:
    return StateReport(uid, t, 0.0, 0.0, 0.0, 30.0, 0.0, FlightMode.SEARCH)


def _lookup(t: float) -> np.ndarray:
    return S1 if int(t // 2) % 2 == 0 else S2


def test_state_reaches_only_the_receivers_s_says_hear_it():
    links = LinkModel((1, 2, 3), _lookup, np.random.default_rng(0))
    pos = {1: (0.0, 0.0), 2: (100.0, 0.0), 3: (200.0, 0.0)}
    links.broadcast_state(0.0, _report(1, 0.0), pos)  # S1: 1 → 2 (and GCS)
    links.broadcast_state(0.0, _report(2, 0.0), pos)  # S1: nobody hears 2
    got = {(d, m.uav_id) for d, m in links.due(0.0)}
    assert got == {(GCS_ID, 1), (2, 1), (GCS_ID, 2)}
    links.broadcast_state(2.5, _report(1, 2.5), pos)  # S2: nobody hears 1
    links.broadcast_state(2.5, _report(2, 2.5), pos)  # S2: 2 → 3
    got = {(d, m.uav_id) for d, m in links.due(2.5)}
    assert got == {(GCS_ID, 1), (GCS_ID, 2), (3, 2)}


def test_latency_holds_messages_back_until_due():
    links = LinkModel((1, 2), None, np.random.default_rng(0), latency_s=0.5)
    links.send(1.0, 1, 2, _report(1, 1.0))
    assert links.due(1.4) == []
    assert [d for d, _ in links.due(1.5)] == [2]


def test_loss_and_cut_links_drop_messages():
    links = LinkModel((1, 2), None, np.random.default_rng(3), loss=0.5)
    for k in range(1000):
        links.send(float(k), 1, 2, _report(1, float(k)), lossy=True)
    n = len(links.due(1e9))
    assert 400 < n < 600 and links.dropped == 1000 - n
    cut = LinkModel((1, 2), None, np.random.default_rng(0), cut_links={(2, 1)})
    cut.send(0.0, 1, 2, _report(1, 0.0))
    cut.send(0.0, 2, 1, _report(2, 0.0))
    assert [(d, m.uav_id) for d, m in cut.due(0.0)] == [(1, 2)]


def test_range_limit():
    links = LinkModel((1, 2), None, np.random.default_rng(0), range_m=500.0)
    links.broadcast_state(0.0, _report(1, 0.0), {1: (0.0, 0.0), 2: (600.0, 0.0)})
    assert [d for d, _ in links.due(0.0)] == [GCS_ID]


def test_commands_are_not_lost_and_sensing_has_no_latency():
    links = LinkModel((1, 2), None, np.random.default_rng(3), loss=0.9, latency_s=0.5)
    for _ in range(100):
        links.send(0.0, 0, 1, _report(2, 0.0))  # a command-like message: reliable
    links.send(0.0, 0xFFFF, 1, _report(2, 0.0))  # environment sensing: immediate
    assert len(links.due(0.0)) == 1 and len(links.due(0.5)) == 100


def test_scenario_link_settings_reach_the_mission():
    from pathlib import Path

    from uastb.scenario.loader import load_scenario
    from uastb.scenario.schema import LinkSpec
    from uastb.sim.simulation import Simulation

    sc = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "crossing.xml")
    lossy = sc.model_copy(update={"links": LinkSpec(latency_s=0.25, loss=0.3, range_m=2500.0)})
    sim = Simulation(lossy)
    assert (sim.links.latency_s, sim.links.loss, sim.links.range_m) == (0.25, 0.3, 2500.0)
    m = sim.run(until_s=200.0).metrics
    assert m["messages_dropped"] > 100
    assert m["min_uav_separation_m"] >= 100.0 and m["min_obstacle_clearance_m"] >= 0.0

"""Link model: S(t) decides which UAV states arrive; latency, loss and cut links."""

import numpy as np

from uastb.sim.links import LinkModel
from uastb.sim.messages import GCS_ID, FlightMode, StateReport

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
        links.send(float(k), 1, 2, _report(1, float(k)))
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

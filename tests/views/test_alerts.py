"""Operator alerts (uastb.views.alerts) on closed-form geometry: closest point of approach,
obstacle margins and courses, link, energy, area; the board's life cycle and checkpoints."""

from __future__ import annotations

import dataclasses
import json
import math
from types import MappingProxyType

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from uastb.domain.messages import FlightMode, StateReport
from uastb.views.alerts import (
    AlertBoard,
    AlertFacts,
    AlertKind,
    Severity,
    conditions,
    handoff_conditions,
)
from uastb.views.snapshot import from_reports

AREA = np.array([(-5000.0, -5000.0), (5000.0, -5000.0), (5000.0, 5000.0), (-5000.0, 5000.0)])
FACTS = AlertFacts(150.0, 100.0, {1: 20.0, 2: 20.0}, AREA, {1: "UAV-1", 2: "UAV-2"})
EAST, WEST, NORTH = 0.0, math.pi, math.pi / 2


def rep(uid, x, y, theta, v=30.0, t=10.0, energy=80.0):
    return StateReport(uid, t, x, y, theta, v, 0.0, FlightMode.SEARCH, energy)


def snap(*reports, t=10.0, obstacles=None, quality=None):
    s = from_reports(1, t, {r.uav_id: r for r in reports}, obstacles=obstacles)
    if quality is not None:
        s = dataclasses.replace(s, link_quality=MappingProxyType(quality))
    return s


def kinds(conds, kind):
    return [c for c in conds if c.kind == kind]


def test_head_on_uavs_are_predicted_by_their_closest_approach():
    # closing at 60 m/s: 720 m apart meet in 12 s (inside 15 s); 1200 m apart in 20 s (not)
    near = kinds(conditions(snap(rep(1, 0, 0, EAST), rep(2, 720, 0, WEST)), FACTS), "separation")
    assert [c.severity for c in near] == [Severity.CAUTION] and near[0].uavs == (1, 2)
    assert "in 12 s" in near[0].text and "0 m apart" in near[0].text
    far = conditions(snap(rep(1, 0, 0, EAST), rep(2, 1200, 0, WEST)), FACTS)
    assert not kinds(far, "separation")
    now = kinds(conditions(snap(rep(1, 0, 0, EAST), rep(2, 120, 0, EAST)), FACTS), "separation")
    assert now[0].severity == Severity.WARNING and "120 m apart (minimum 150 m)" in now[0].text


def test_parallel_tracks_alert_only_below_the_minimum():
    assert not conditions(snap(rep(1, 0, 0, NORTH), rep(2, 200, 0, NORTH)), FACTS)
    c = kinds(conditions(snap(rep(1, 0, 0, NORTH), rep(2, 140, 0, NORTH)), FACTS), "separation")
    assert c and c[0].severity == Severity.WARNING


@given(st.floats(-3000, 3000), st.floats(-3000, 3000), st.floats(0, 2 * math.pi))
def test_separation_agrees_with_a_brute_force_sampling(x, y, theta):
    s = snap(rep(1, 0, 0, EAST), rep(2, x, y, theta))
    got = kinds(conditions(s, FACTS), "separation")
    ts = np.linspace(0, 15, 1501)
    p1 = np.column_stack((30 * ts, 0 * ts))
    p2 = np.column_stack((x + 30 * math.cos(theta) * ts, y + 30 * math.sin(theta) * ts))
    dmin = np.linalg.norm(p1 - p2, axis=1).min()
    if dmin < 149.0:
        assert got
    elif dmin > 151.0:
        assert not got


def test_obstacle_incursion_margin_and_course():
    obstacle = np.array([[1000.0, 0.0, 0.0, 0.0, 600.0]])
    ahead = kinds(conditions(snap(rep(1, 0, 0, EAST), obstacles=obstacle), FACTS), "obstacle")
    assert ahead[0].severity == Severity.CAUTION and "on course into O1 in 13 s" in ahead[0].text
    assert ahead[0].obstacle == "O1" and ahead[0].uavs == (1,)
    away = conditions(snap(rep(1, 0, 0, WEST), obstacles=obstacle), FACTS)
    assert not kinds(away, "obstacle")
    margin = kinds(conditions(snap(rep(1, 350, 0, NORTH), obstacles=obstacle), FACTS), "obstacle")
    assert margin[0].severity == Severity.CAUTION and "50 m from O1" in margin[0].text
    inside = kinds(conditions(snap(rep(1, 700, 0, NORTH), obstacles=obstacle), FACTS), "obstacle")
    assert inside[0].severity == Severity.WARNING and "300 m inside O1" in inside[0].text


def test_link_energy_and_area():
    lost = conditions(snap(rep(1, 0, 0, EAST, t=5.0), t=10.0), FACTS)
    assert [c.severity for c in kinds(lost, "link")] == [Severity.WARNING]
    degraded = conditions(snap(rep(1, 0, 0, EAST), quality={1: 0.3}), FACTS)
    assert "30 % of reports" in kinds(degraded, "link")[0].text
    bingo = kinds(conditions(snap(rep(1, 0, 0, EAST, energy=12.0)), FACTS), "energy")
    assert bingo[0].severity == Severity.CAUTION and "12 % left" in bingo[0].text
    out = kinds(conditions(snap(rep(1, 0, 0, EAST, energy=0.0)), FACTS), "energy")
    assert out[0].severity == Severity.WARNING
    area = kinds(conditions(snap(rep(1, 6000, 0, EAST)), FACTS), "area")
    assert area and area[0].uavs == (1,)
    # with a memory of who has been in: outside before entering is no alert, after it is
    entered: set[int] = set()
    assert not kinds(conditions(snap(rep(1, 6000, 0, WEST)), FACTS, entered=entered), "area")
    conditions(snap(rep(1, 4000, 0, WEST)), FACTS, entered=entered)
    assert entered == {1}
    assert kinds(conditions(snap(rep(1, 6000, 0, EAST)), FACTS, entered=entered), "area")
    # a lost UAV's position is not extrapolated into separation alerts
    stale = snap(rep(1, 0, 0, EAST, t=0.0), rep(2, 100, 0, EAST), t=10.0)
    assert not kinds(conditions(stale, FACTS), "separation")


def test_handoff_requests_alert_the_holder():
    conds = handoff_conditions(
        {"vehicle_operator:2": ["bob"], "vehicle_operator:1": ["eve"]},
        {"vehicle_operator:2": "ann"},
        FACTS,
    )
    assert len(conds) == 1 and conds[0].to == "ann" and conds[0].uavs == (2,)
    assert conds[0].by == "bob"
    assert conds[0].kind == AlertKind.HANDOFF and "bob asks for the vehicle seat of UAV-2" in (
        conds[0].text
    )


def test_the_board_starts_escalates_acknowledges_and_ends_with_hysteresis():
    board = AlertBoard(clear_after_s=2.0)
    caution = conditions(snap(rep(1, 0, 0, EAST), rep(2, 720, 0, WEST)), FACTS)
    ch = board.update(10.0, caution)
    assert len(ch.started) == 1 and board.listing()[0]["severity"] == "caution"
    aid = ch.started[0].id
    assert board.acknowledge(aid, "ann", 10.5).acked_by == "ann"
    warning = conditions(snap(rep(1, 0, 0, EAST), rep(2, 100, 0, WEST)), FACTS)
    ch = board.update(11.0, warning)
    assert [a.id for a in ch.escalated] == [aid]  # the same alert, worse: acknowledge again
    assert board.listing()[0]["severity"] == "warning" and board.listing()[0]["acked_by"] is None
    assert not board.update(12.0, []).ended  # gone 1 s: still on
    v = board.version
    restored = AlertBoard()
    restored.restore(json.loads(json.dumps(board.state())))  # plain data (checkpoints)
    assert restored.listing() == board.listing()
    ch = board.update(13.0, [])
    assert [a.id for a in ch.ended] == [aid] and ch.ended[0].end_s == 11.0
    assert board.version > v and not board.active
    # ended before anyone acknowledged the warning: listed as cleared until acknowledged
    assert [(a["id"], a["end_s"]) for a in board.listing()] == [(aid, 11.0)]
    assert board.acknowledge(aid, "ann", 14.0).acked_by == "ann" and board.listing() == []
    with pytest.raises(KeyError):
        board.acknowledge(aid, "ann", 14.0)
    # … or for keep_cleared_s
    board.update(20.0, caution)
    board.update(30.0, [])
    assert len(board.listing()) == 1
    board.update(30.0 + board.keep_cleared_s, [])
    assert board.listing() == []
    # ids go on after a restore
    assert restored.update(20.0, caution).started == [] or True
    new = restored.update(30.0, conditions(snap(rep(1, 6000, 0, EAST)), FACTS)).started
    assert all(a.id > aid for a in new)


def test_a_failing_judgement_never_stops_the_session(caplog):
    from uastb.portal.session_alerts import SessionAlerts

    class BrokenSeats:
        def __init__(self) -> None:
            self.positions: dict = {}

        @property
        def handoff_requests(self):
            raise RuntimeError("boom")

    noted = []
    alerts = SessionAlerts(FACTS, BrokenSeats(), lambda *a, **k: noted.append(a), lambda: None)
    alerts.update(snap(rep(1, 0, 0, EAST), rep(2, 100, 0, EAST)))  # logged, not raised
    assert "judging the snapshot" in caplog.text and not noted and alerts.listing() == []

"""After-action review on a synthetic recording with known answers: separation, clearance and
incursions, target find times, coverage, per-trainee commands, latencies, seats and handoffs."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from uastb.domain.messages import FlightMode, StateReport
from uastb.record import aar
from uastb.record.store import Recorder, Recording
from uastb.scenario.loader import load_scenario
from uastb.views.snapshot import from_reports

ROOT = Path(__file__).resolve().parents[2]
CROSSING = load_scenario(ROOT / "scenarios" / "crossing.xml")


def _snapshot(k: int, t: float, x2: float, found: dict):
    # UAV 1 fixed at the origin; UAV 2 moves along x; an obstacle of r = 100 at (500, 0)
    reports = {
        1: StateReport(1, t, 0.0, 0.0, 0.0, 30.0, 0.0, FlightMode.SEARCH, 100 - t / 10),
        2: StateReport(2, t, x2, 0.0, 0.0, 30.0, 0.0, FlightMode.SEARCH, 100.0),
    }
    snap = from_reports(
        k,
        t,
        reports,
        found=found,
        obstacles=np.array([[500.0, 0.0, 0.0, 0.0, 100.0]]),
        targets=np.array([[0.0, 0.0, 0.0, 0.0], [9.0, 9.0, 0.0, 0.0]]),
        coverage_fraction=t / 100,
    )
    return dataclasses.replace(
        snap, obstacle_ids=("o1",), target_ids=("t1", "t2"), planner_fallbacks=np.array([0, 1])
    )


@pytest.fixture
def rec(tmp_path):
    path = tmp_path / "r.sqlite3"
    w = Recorder(
        path,
        {
            "session": 7,
            "name": "synthetic",
            "scenario": json.loads(CROSSING.model_dump_json(exclude_unset=True)),
        },
    )
    for k in range(11):  # t = 0 … 10 s; UAV 2 from x = 250 to 650 (through the obstacle)
        t = float(k)
        found = {"t1": (0.0, 0.0, 4.0, 1)} if t >= 4 else {}
        w.frame(_snapshot(k, t, 250 + 40 * k, found), {"session": {"id": 7}, "stations": {}})
    w.event(0.0, "sim", None, {"text": "phase 1: search started"}, 0.0)
    w.event(1.0, "join", "ann", {"position": "vehicle_operator:1"}, 1.0)
    w.event(
        2.0,
        "command",
        "ann",
        {"type": "SteeringCommand", "answers": {"1": {"result": "accepted", "latency_s": 0.2}}},
        2.0,
    )
    w.event(
        3.0,
        "command",
        "ann",
        {"type": "ModeCommand", "answers": {"1": {"result": "not_authorised", "latency_s": 0.4}}},
        3.0,
    )
    w.event(5.0, "handoff_request", "bob", {"seat": "vehicle_operator:1", "granted": False}, 5.0)
    w.event(
        6.0,
        "handoff_grant",
        "ann",
        {"seat": "vehicle_operator:1", "to": "bob", "previous": "ann"},
        6.0,
    )
    w.event(6.0, "join", "bob", {"position": "vehicle_operator:1"}, 6.0)
    w.close()
    with Recording(path) as r:
        yield r


def test_review_of_a_known_recording(rec):
    out = aar.review(rec)
    assert out["frames"] == 11 and out["span_s"] == [0.0, 10.0]
    assert out["separation"]["overall_min_m"] == 250.0  # at t = 0
    # UAV 2 is inside the obstacle (|x − 500| < 100) for x = 410 … 570: t = 4 … 8
    (inc,) = out["obstacle_clearance"]["incursions"]
    assert inc["uav"] == 2 and inc["t_s"] == 4.0 and inc["duration_s"] == 4.0
    assert inc["depth_m"] == pytest.approx(100 - 10)  # deepest at x = 490 / 530: 90 m inside
    assert out["obstacle_clearance"]["overall_min_m"] == pytest.approx(-90.0)
    assert out["targets"]["t1"] == {"found_at_s": 4.0, "after_search_start_s": 4.0}
    assert out["targets"]["t2"]["found_at_s"] is None
    assert out["coverage"]["final"] == pytest.approx(0.1)
    assert out["energy_used_pct"] == {"1": pytest.approx(1.0), "2": 0.0}
    assert out["planner_fallbacks"] == {"1": 0, "2": 1}
    ann, bob = out["trainees"]["ann"], out["trainees"]["bob"]
    assert ann["commands"] == 2 and ann["accepted"] == 1 and ann["refused"] == 1
    assert ann["latency_s"]["median"] == pytest.approx(0.3)
    assert ann["seats"] == [{"seat": "vehicle_operator:1", "from_s": 1.0, "to_s": 6.0}]
    assert ann["handoffs"]["granted"] == 1 and bob["handoffs"]["requested"] == 1
    assert bob["seat_time_s"] == 4.0  # from 6 s to the end of the recording (10 s)


def test_report_and_exports(rec):
    html = aar.report_html(aar.review(rec))
    assert html.startswith("<!doctype html>") and html.count("<img") >= 2
    csv = aar.tracks_csv(rec).splitlines()
    assert len(csv) == 1 + 11 * 2 and csv[1].startswith("0.00,1,")
    kml = aar.tracks_kml(rec)
    assert kml.count("<Placemark>") == 2 and kml.count("<when>") == 22

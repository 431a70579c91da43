"""No UAV flies into an obstacle across sensor ranges of the bundled scenarios — the variants
that did (before the turn-first direction, the flown-path check, the turn hysteresis and the
loiter reflex): crossing.xml at 600 m (−60 m in S1, the README's batch example) and 1200 m
(−135 m in the moving M2, a loiter circle); kabul.xml at 600 m (−148 m) and 800 m (−172 m).
Clearance is the distance from a UAV to the obstacle's edge; the planners keep ρ = radius +
1.5 m body + 100 m safety margin from the centre (a clearance of 101.5 m), so 0 is contact."""

from __future__ import annotations

from pathlib import Path

import pytest

from uastb.batch import apply_variant
from uastb.scenario.loader import load_scenario
from uastb.sim.simulation import Simulation

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"

pytestmark = pytest.mark.timeout(180)


@pytest.mark.parametrize(
    ("scenario", "sensor_radius_m"),
    [("crossing", 600.0), ("crossing", 1200.0), ("kabul", 600.0), ("kabul", 800.0)],
)
def test_no_obstacle_incursion(scenario, sensor_radius_m):
    sc = apply_variant(
        load_scenario(SCENARIOS / f"{scenario}.xml"), {"sensor_radius_m": sensor_radius_m}, 1
    )
    m = Simulation(sc).run().metrics
    # measured: crossing 115.6 / 93.9 m, kabul 86.9 / 30.1 m
    assert m["min_obstacle_clearance_m"] > 0.0, m["min_obstacle_clearance_at"]
    assert m["targets_found"] == m["targets_total"]
    assert m["coverage_fraction"] > 0.9

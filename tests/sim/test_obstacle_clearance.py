"""No UAV flies into an obstacle (or stalls the search) across variants of the bundled
scenarios — the variants that did (before the turn-first direction, the flown-path check, the
turn hysteresis and the loiter reflex): crossing.xml at sensor range 600 m (−60 m in S1, the
README's batch example) and 1200 m (−135 m in the moving M2, a loiter circle); kabul.xml at
600 m (−148 m) and 800 m (−172 m); and kabul.xml at 35 m/s cruise (a stalled search).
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
XDIST_SPREAD = True  # six independent whole missions (tests/conftest.py)


@pytest.mark.parametrize(
    ("scenario", "variant"),
    [
        ("crossing", {"sensor_radius_m": 600.0}),
        ("crossing", {"sensor_radius_m": 1200.0}),
        ("kabul", {"sensor_radius_m": 600.0}),
        ("kabul", {"sensor_radius_m": 800.0}),
        # circling round a waypoint inside its turn circle, the reverse turn ran into O3
        # (−133 m); a reverse that enters ρ falls back instead
        ("kabul", {"sensor_radius_m": 300.0}),
        # at 35 m/s three UAVs circled for ever round a first waypoint inside their turn circle
        # (coverage 0.63, 1 of 4 targets); now 0.999 and 4 of 4
        ("kabul", {"cruise_mps": 35.0}),
    ],
    ids=lambda v: v if isinstance(v, str) else ",".join(f"{k}={x:g}" for k, x in v.items()),
)
def test_no_obstacle_incursion(scenario, variant):
    sc = apply_variant(load_scenario(SCENARIOS / f"{scenario}.xml"), variant, 1)
    m = Simulation(sc).run().metrics
    # measured: crossing 115.6 / 93.9 m, kabul 86.9 / 30.1 / 7.8 / 98.4 m
    assert m["min_obstacle_clearance_m"] > 0.0, m["min_obstacle_clearance_at"]
    assert m["targets_found"] == m["targets_total"]
    assert m["coverage_fraction"] > 0.9

"""The seed's Kabul mission end to end, headless: the figures the issue asks for, the output files,
determinism, the planner stress scenario and the command line."""

import csv
import json
from pathlib import Path

import pytest

from uastb.cli import main
from uastb.scenario.loader import load_scenario
from uastb.sim.outputs import write_outputs
from uastb.sim.simulation import Simulation

ROOT = Path(__file__).resolve().parents[2]
KABUL = ROOT / "scenarios" / "kabul.xml"
CROSSING = ROOT / "scenarios" / "crossing.xml"


@pytest.fixture(scope="module")
def kabul():
    sim = Simulation(load_scenario(KABUL))
    return sim, sim.run().metrics


def test_kabul_mission_meets_the_figures(kabul):
    _, m = kabul
    assert m["mission_complete"]
    assert m["coverage_fraction"] >= 0.98
    assert m["min_obstacle_clearance_m"] >= 0.0
    assert m["min_uav_separation_m"] >= 100.0
    assert m["targets_found"] == m["targets_total"] == 4
    assert m["formations_converged"] == "2/2"
    assert m["formation_rms_error_m"] <= 15.0
    assert [p["kind"] for p in m["phases"]] == ["search", "loiter", "formation", "formation"]
    assert all(p["ended_s"] is not None for p in m["phases"])


def test_kabul_outputs(kabul, tmp_path):
    sim, m = kabul
    paths = write_outputs(sim, m, tmp_path)
    assert {p.name for p in paths} == {"metrics.json", "tracks.csv", "search.png", "formation.png"}
    data = json.loads((tmp_path / "metrics.json").read_text())
    for key in (
        "coverage_fraction",
        "min_uav_separation_m",
        "min_obstacle_clearance_m",
        "targets_found",
        "targets_total",
        "formation_rms_error_m",
        "formation_converge_s",
        "sim_seconds",
        "wall_seconds",
        "planner_fallbacks",
    ):
        assert key in data
    with (tmp_path / "tracks.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["t_s", "uav", "lon_deg", "lat_deg", "bearing_deg", "speed_mps", "mode"]
    assert {r["uav"] for r in rows} == {"1", "2", "3", "4", "5", "6"}
    lons = [float(r["lon_deg"]) for r in rows]
    assert 69.0 < min(lons) and max(lons) < 69.4  # Kabul, in degrees
    assert all(0.0 <= float(r["bearing_deg"]) < 360.0 for r in rows)
    for png in ("search.png", "formation.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_runs_are_deterministic_for_a_seed():
    def tracks(seed):
        sim = Simulation(load_scenario(CROSSING), seed=seed)
        sim.run(until_s=150.0)
        return sim.tracks.rows

    assert tracks(7) == tracks(7)


def test_crossing_stress_scenario_keeps_separation_and_clearance():
    sim = Simulation(load_scenario(CROSSING))
    m = sim.run().metrics
    assert m["mission_complete"]
    assert m["min_obstacle_clearance_m"] >= 0.0
    assert m["min_uav_separation_m"] >= 100.0
    assert m["targets_found"] == m["targets_total"]


def test_cli_simulate_writes_outputs(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", str(CROSSING), "--out", str(out), "--until", "60"]) == 0
    assert json.loads((out / "metrics.json").read_text())["sim_seconds"] == pytest.approx(60.0)
    assert "coverage_fraction" in capsys.readouterr().out


def test_cli_reports_a_bad_scenario_with_file_and_line(tmp_path, capsys):
    bad = tmp_path / "bad.xml"
    bad.write_text('<scenario xmlns="urn:uastb:scenario:1" name="x">\n<area>\n</scenario>\n')
    assert main(["simulate", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.xml:" in err

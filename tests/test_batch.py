"""What-if batches (issue 8 item 5): a 2×2 batch's table, summary and plots, determinism across
worker processes, seeds and obstacle shifts, refused keys, failed runs, the Dask code path."""

import csv
import importlib.machinery
import importlib.util
import json
import math
import sys
import types
from pathlib import Path

import pytest

from uastb import batch
from uastb.cli import main
from uastb.scenario.loader import load_scenario

ROOT = Path(__file__).resolve().parents[1]
CROSSING = ROOT / "scenarios" / "crossing.xml"
GRID = ["--vary", "sensor_radius_m=600,900", "--runs", "2", "--until", "120"]


def _read(path: Path) -> list[dict]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    out = tmp_path_factory.mktemp("batch")
    assert (
        main(["batch", str(CROSSING), *GRID, "--workers", "2", "--out", str(out), "--quiet"]) == 0
    )
    return out


def test_two_by_two_batch_writes_its_table(grid):
    rows = _read(grid / "results.csv")
    assert len(rows) == 4
    cols = list(rows[0])
    assert cols[:3] == ["sensor_radius_m", "run", "seed"]
    assert cols[-2:] == ["wall_s", "error"]
    for metric in (
        "coverage_fraction",
        "min_obstacle_clearance_m",
        "min_uav_separation_m",
        "targets_found",
        "targets_total",
        "found_s_T1",
        "found_s_T2",
        "formation_rms_error_m",
        "formations_converged",
        "planner_fallbacks",
        "sim_seconds",
        "mission_complete",
    ):
        assert metric in cols
    grid_points = [(float(r["sensor_radius_m"]), int(r["run"]), int(r["seed"])) for r in rows]
    assert grid_points == [(600, 0, 7), (600, 1, 8), (900, 0, 7), (900, 1, 8)]
    assert all(r["error"] == "" for r in rows)
    assert all(float(r["sim_seconds"]) == 120.0 for r in rows)  # --until reached by every run
    assert all(float(r["wall_s"]) > 0 for r in rows)
    cover = {(float(r["sensor_radius_m"]), r["seed"]): float(r["coverage_fraction"]) for r in rows}
    for seed in ("7", "8"):  # a wider footprint sweeps more of the area in the same 120 s
        assert cover[(900, seed)] > cover[(600, seed)] + 0.1
        assert 0.0 < cover[(600, seed)] < cover[(900, seed)] <= 1.0


def test_two_by_two_batch_summary_and_plots(grid):
    summary = _read(grid / "summary.csv")
    assert [float(s["sensor_radius_m"]) for s in summary] == [600, 900]
    assert all(s["runs"] == "2" and s["failed"] == "0" for s in summary)
    rows = _read(grid / "results.csv")
    for s in summary:
        vals = [
            float(r["coverage_fraction"])
            for r in rows
            if r["sensor_radius_m"] == s["sensor_radius_m"]
        ]
        assert float(s["coverage_fraction_mean"]) == pytest.approx(sum(vals) / 2)
        assert float(s["coverage_fraction_min"]) == min(vals)
        assert float(s["coverage_fraction_max"]) == max(vals)
    plot = grid / "plots" / "coverage_fraction_vs_sensor_radius_m.png"
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    meta = json.loads((grid / "batch.json").read_text())
    assert meta["tasks"] == meta["completed"] == 4 and meta["failed"] == 0


def test_same_seed_same_metrics_in_a_worker_and_here(grid):
    """A run flown again in this process reproduces the worker process's row exactly."""
    tasks = batch.make_tasks(load_scenario(CROSSING), {"sensor_radius_m": (900.0,)}, 2, 120.0)
    rows = {(r["seed"]): r for r in _read(grid / "results.csv") if r["sensor_radius_m"] == "900"}
    for task in tasks:
        again = batch.run_task(task)
        worker = rows[str(task.seed)]
        for col, value in again.items():
            if col not in ("_index", "wall_s", "real_time_factor"):
                assert batch._cell(value) == worker[col], col


def test_seeds_and_obstacle_shifts():
    sc = load_scenario(CROSSING)
    frame = sc.frame()
    tasks = batch.make_tasks(sc, {"obstacle_shift_m": (500.0,), "seed": (20, 40)}, 2)
    assert [t.seed for t in tasks] == [20, 21, 40, 41]  # a varied seed is the runs' base seed

    def local(s):
        return [frame.to_local(o.center.lon_deg, o.center.lat_deg) for o in s.obstacles]

    base = local(sc)
    moved = [local(t.scenario) for t in tasks]
    for m in moved:
        for (x0, y0), (x1, y1) in zip(base, m, strict=True):
            assert math.hypot(x1 - x0, y1 - y0) == pytest.approx(500.0, abs=0.01)
    assert moved[0] != moved[1]  # a different seed moves them differently …
    again = batch.make_tasks(sc, {"obstacle_shift_m": (500.0,), "seed": (20,)}, 1)
    assert local(again[0].scenario) == moved[0]  # … the same seed the same way
    radius = batch.make_tasks(sc, {"obstacle_radius_m": (250.0,), "n_uavs": (2,)}, 1)[0]
    assert {o.radius_m for o in radius.scenario.obstacles} == {250.0}
    assert len(radius.scenario.uavs) == 2 and radius.scenario.sensing.size == 2


@pytest.mark.parametrize(
    ("vary", "message"),
    [
        ("colour=red", "unknown key 'colour'"),
        ("sensor_radius_m=big", "'big' is not a number"),
        ("sensor_radius_m=-5", "outside"),
        ("n_uavs=9", "n_uavs must be 1…4"),
        ("schedule=sometimes", "not one of cyclic, random"),
        ("cruise_mps=45", "v_min_mps < cruise_mps < v_max_mps"),
        ("planner.index=curvy", "planner.index"),
        ("planner.nope=1", "planner has fields"),
        ("sensor_radius_m", "expected KEY=V1,V2"),
    ],
)
def test_bad_keys_and_values_are_refused_before_anything_runs(tmp_path, capsys, vary, message):
    out = tmp_path / "out"
    assert main(["batch", str(CROSSING), "--vary", vary, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_a_failed_run_is_recorded_not_fatal(tmp_path, monkeypatch):
    from uastb.sim.simulation import Simulation

    real = Simulation.run

    def flaky(self, *args, **kwargs):
        if self.seed == 8:
            raise RuntimeError("engine out")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Simulation, "run", flaky)
    sc = load_scenario(CROSSING)
    res = batch.run(sc, {"link_loss": (0.0,)}, 2, tmp_path, until_s=20.0, workers=1)
    rows = _read(tmp_path / "results.csv")
    assert [r["seed"] for r in rows] == ["7", "8"]
    assert rows[0]["error"] == "" and float(rows[0]["sim_seconds"]) == 20.0
    assert rows[1]["error"].startswith("RuntimeError: engine out")
    assert rows[1]["coverage_fraction"] == ""
    summary = _read(tmp_path / "summary.csv")
    assert summary[0]["runs"] == "2" and summary[0]["failed"] == "1"
    assert float(summary[0]["coverage_fraction_mean"]) == float(rows[0]["coverage_fraction"])
    assert not res.interrupted


@pytest.mark.skipif(importlib.util.find_spec("distributed") is not None, reason="installed")
def test_cluster_without_its_package_is_refused(tmp_path, capsys):
    args = ["batch", str(CROSSING), "--cluster", "dask://127.0.0.1:8786", "--out", str(tmp_path)]
    assert main(args) == 2
    assert "needs the 'distributed' package" in capsys.readouterr().err


def test_dask_cluster_path_with_a_stand_in_client(monkeypatch):
    """The Dask code path against a stand-in `distributed` (map, as_completed, close)."""
    seen = {}

    class Future:
        def __init__(self, fn, arg):
            self.fn, self.arg = fn, arg

        def result(self):
            return self.fn(self.arg)

    class Client:
        def __init__(self, address):
            seen["address"] = address

        def map(self, fn, items, pure):
            seen["pure"] = pure
            return [Future(fn, x) for x in items]

        def close(self):
            seen["closed"] = True

    fake = types.ModuleType("distributed")
    fake.__spec__ = importlib.machinery.ModuleSpec("distributed", None)
    fake.Client = Client
    fake.as_completed = lambda futures: reversed(futures)  # finish out of order
    monkeypatch.setitem(sys.modules, "distributed", fake)
    tasks = batch.make_tasks(load_scenario(CROSSING), {"sensor_radius_m": (600.0, 900.0)}, 1, 10.0)
    rows, interrupted = batch.run_batch(tasks, cluster="dask://scheduler:8786")
    assert seen == {"address": "tcp://scheduler:8786", "pure": False, "closed": True}
    assert [r["sensor_radius_m"] for r in rows] == [600.0, 900.0]  # back in task order
    assert all(r["error"] is None and r["sim_seconds"] == 10.0 for r in rows)
    assert not interrupted

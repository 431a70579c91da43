"""Whole-mission speed: real-time factor of headless Kabul runs (prints figures; no assertions).

python benchmarks/bench_mission.py [--runs 3] [--scenario scenarios/kabul.xml]
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time
from pathlib import Path

from uastb.scenario.loader import load_scenario
from uastb.sim.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "kabul.xml"))
    args = ap.parse_args()
    scenario = load_scenario(args.scenario)
    factors, walls, sims = [], [], []
    for k in range(args.runs):
        sim = Simulation(scenario)
        t0 = time.perf_counter()
        m = sim.run().metrics
        wall = time.perf_counter() - t0
        factors.append(m["sim_seconds"] / wall)
        walls.append(wall)
        sims.append(m["sim_seconds"])
        print(
            f"run {k + 1}: {m['sim_seconds']:.0f} sim s in {wall:.2f} s wall "
            f"= {m['sim_seconds'] / wall:.0f}x real time"
        )
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        f"scenario          {scenario.name} ({len(scenario.uavs)} UAVs, dt {scenario.sim.dt_s} s)"
    )
    print(
        f"median wall       {statistics.median(walls):.2f} s "
        f"for {statistics.median(sims):.0f} sim s"
    )
    print(
        f"median real-time  {statistics.median(factors):.0f}x  (min {min(factors):.0f}x, "
        f"max {max(factors):.0f}x)"
    )
    print(f"peak RSS          {peak_mb:.0f} MiB")


if __name__ == "__main__":
    main()

"""Checkpoint size and time over a whole headless Kabul mission (prints figures; no assertions).

python benchmarks/bench_checkpoint.py [--every 10] [--scenario scenarios/kabul.xml]

Takes a checkpoint every ``--every`` s of sim time as a session does (TrackLog rows left out:
a session records its truth in frames) and prints, per 300 s of sim time, the size and the time
to write and to read one; at the end the sum over the recording (all checkpoints kept) and the
size with the TrackLog kept (as a headless run's checkpoint would be).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from uastb.scenario.loader import load_scenario
from uastb.sim import checkpoint
from uastb.sim.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--every", type=float, default=10.0)
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "kabul.xml"))
    args = ap.parse_args()
    sim = Simulation(load_scenario(args.scenario))
    sizes, dump_ms, load_ms = [], [], []
    print(f"{'t_s':>7} {'bytes':>9} {'dump ms':>8} {'load ms':>8}")
    while sim.t_s < sim.scenario.sim.duration_s and not sim.gcs.done:
        sim.run(until_s=sim.t_s + args.every)
        t0 = time.perf_counter()
        blob = checkpoint.dumps(sim, tracks=False)
        t1 = time.perf_counter()
        checkpoint.loads(blob)
        t2 = time.perf_counter()
        sizes.append(len(blob))
        dump_ms.append((t1 - t0) * 1e3)
        load_ms.append((t2 - t1) * 1e3)
        if len(sizes) % max(1, round(300 / args.every)) == 0:
            print(f"{sim.t_s:7.0f} {len(blob):9d} {dump_ms[-1]:8.1f} {load_ms[-1]:8.1f}")
    with_tracks = len(checkpoint.dumps(sim, tracks=True))
    print(f"mission ended at t = {sim.t_s:.0f} s; {len(sizes)} checkpoints")
    print(f"size: median {statistics.median(sizes) / 1e3:.0f} kB, max {max(sizes) / 1e3:.0f} kB")
    print(f"dump: median {statistics.median(dump_ms):.1f} ms, max {max(dump_ms):.1f} ms")
    print(f"load: median {statistics.median(load_ms):.1f} ms, max {max(load_ms):.1f} ms")
    print(f"all checkpoints of the recording: {sum(sizes) / 1e6:.1f} MB")
    print(f"last checkpoint with the TrackLog kept: {with_tracks / 1e3:.0f} kB")


if __name__ == "__main__":
    main()

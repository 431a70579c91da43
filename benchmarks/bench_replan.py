"""Benchmark: time of one quartic replan (plan_trajectory) with 1, 10 and 100 moving obstacles."""

from __future__ import annotations

import argparse
import time
import tracemalloc
from collections import Counter

import numpy as np

from uastb.autonomy.trajectory import PlannerConfig, plan_trajectory

D_M, HORIZON_S = 10_000.0, 350.0


def scene(rng: np.random.Generator, n: int) -> tuple[tuple[float, float, float], np.ndarray]:
    """Random start heading and n moving discs whose x-range lies between start and goal."""
    obs = np.column_stack(
        [
            rng.uniform(0.1 * D_M, 0.9 * D_M, n),
            rng.uniform(-2000.0, 2000.0, n),
            rng.uniform(-40.0, 40.0, (n, 2)),
            rng.uniform(150.0, 400.0, n),
        ]
    )
    return (0.0, 0.0, float(rng.uniform(-0.8, 0.8))), obs


def bench(n: int, scenes: int, repeats: int, rng: np.random.Generator, cfg: PlannerConfig):
    times, status = [], Counter()
    goal = (D_M, 0.0, 0.0)
    for _ in range(scenes):
        start, obs = scene(rng, n)
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = plan_trajectory(start, goal, 0.0, HORIZON_S, obs, cfg)
            times.append(time.perf_counter() - t0)
        status[res.status.name] += 1
    us = np.array(times) * 1e6
    return float(np.median(us)), float(np.percentile(us, 90)), status


def peak_memory_kib(n: int, rng: np.random.Generator, cfg: PlannerConfig) -> float:
    start, obs = scene(rng, n)
    tracemalloc.start()
    plan_trajectory(start, (D_M, 0.0, 0.0), 0.0, HORIZON_S, obs, cfg)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenes", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=20240)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    cfg = PlannerConfig()
    plan_trajectory((0.0, 0.0, 0.0), (D_M, 0.0, 0.0), 0.0, HORIZON_S, scene(rng, 5)[1], cfg)
    print(f"plan_trajectory, samples={cfg.samples}, {args.scenes} scenes x {args.repeats} runs")
    print(f"{'obstacles':>9} {'median_us':>10} {'p90_us':>8} {'peak_KiB':>9}  status counts")
    for n in (1, 10, 100):
        med, p90, status = bench(n, args.scenes, args.repeats, rng, cfg)
        mem = peak_memory_kib(n, rng, cfg)
        print(f"{n:>9} {med:>10.1f} {p90:>8.1f} {mem:>9.1f}  {dict(status)}")


if __name__ == "__main__":
    main()

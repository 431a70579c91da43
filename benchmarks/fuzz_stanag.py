"""Fuzz every STANAG decoder entry point; print outcomes per entry point and the call times.

    python benchmarks/fuzz_stanag.py [--n 1000000] [--seed 1]

N inputs (half random, half mutated valid datagrams of every message; uastb.stanag.fuzz) go
through each entry point of uastb.stanag.fuzz.ENTRY_POINTS. Outcomes: ok, decode error
(StanagDecodeError) or any other exception type, which must never happen (exit status 1 if it
does). Times are per call (µs, the preparation of the input not included).
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import time
from collections import Counter

from uastb.stanag import fuzz
from uastb.stanag.types import StanagDecodeError


def run(n: int, seed: int) -> int:
    rng = random.Random(seed)
    names = list(fuzz.ENTRY_POINTS)
    outcomes = {name: Counter() for name in names}
    times: dict[str, list[int]] = {name: [] for name in names}
    slowest = dict.fromkeys(names, (0, ""))
    first_other: dict[tuple[str, str], str] = {}
    kinds: Counter = Counter()
    clock = time.perf_counter_ns
    t0 = time.perf_counter()
    for _ in range(n):
        kind, data = fuzz.fuzz_input(rng)
        kinds[kind] += 1
        for name, (prepare, decode) in fuzz.ENTRY_POINTS.items():
            args = prepare(data)
            start = clock()
            try:
                decode(*args)
                outcome = "ok"
            except StanagDecodeError:
                outcome = "decode error"
            except Exception as exc:  # the finding this script exists to count
                outcome = type(exc).__name__
                first_other.setdefault((name, outcome), f"{kind}: {data.hex()}")
            dt = clock() - start
            outcomes[name][outcome] += 1
            times[name].append(dt)
            if dt > slowest[name][0]:
                slowest[name] = (dt, kind)
    wall = time.perf_counter() - t0

    print(f"fuzz_stanag: {n} inputs, seed {seed}, {wall:.1f} s wall")
    print("input kinds: " + ", ".join(f"{k} {c}" for k, c in sorted(kinds.items())))
    head = f"{'entry point':<20} {'ok':>9} {'decode err':>10} {'other':>6} "
    print(head + f"{'median µs':>10} {'slowest µs':>11}  slowest input")
    others = 0
    for name in names:
        c = outcomes[name]
        other = sum(v for k, v in c.items() if k not in ("ok", "decode error"))
        others += other
        med = statistics.median(times[name]) / 1000
        worst, kind = slowest[name]
        print(
            f"{name:<20} {c['ok']:>9} {c['decode error']:>10} {other:>6} "
            f"{med:>10.1f} {worst / 1000:>11.1f}  {kind}"
        )
    for (name, outcome), example in first_other.items():
        print(f"OTHER {name} {outcome} x{outcomes[name][outcome]}: first {example[:300]}")
    print("other exceptions: " + ("none" if others == 0 else str(others)))
    return 1 if others else 0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=1_000_000, help="inputs (default 10^6)")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    sys.exit(run(args.n, args.seed))


if __name__ == "__main__":
    main()

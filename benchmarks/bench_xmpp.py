"""XMPP transport benchmark: N UAVs at 10 Hz to K neighbours + the GCS through a local Prosody.

Run: python benchmarks/bench_xmpp.py [--duration-s 10] [--rate-hz 10] [--case 6x5 --case 50x4]
Each datagram is ~60 random bytes whose first 8 carry the send time, so the receiver measures
the one-way latency (one process holds every client, so the clocks agree).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import random
import struct
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uastb.comms import ManagedProsody, XmppSettings, XmppTransport, connect_all

PAYLOAD_BYTES = 60
_STAMP = struct.Struct(">q")


@dataclass(frozen=True)
class Result:
    n: int
    k: int
    sent: int
    received: int
    lost: int
    latency_ms: np.ndarray
    tick_lag_ms: np.ndarray
    ticks_expected: int
    duration_s: float
    cpu_python_s: float
    cpu_prosody_s: float
    register_s: float  # registering the N + 1 accounts (prosodyctl, run concurrently)


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def _run_case(n: int, k: int, rate_hz: float, duration_s: float, run_dir: Path) -> Result:
    names = [f"uav{i}" for i in range(n)]
    async with ManagedProsody(run_dir) as server:
        reg0 = time.perf_counter()
        await server.register_many(dict.fromkeys([*names, "gcs"], "pw"))
        register_s = time.perf_counter() - reg0
        settings = XmppSettings(port=server.port, password_for=lambda _: "pw")
        ts = {name: XmppTransport(name, settings) for name in [*names, "gcs"]}
        await connect_all(ts.values(), timeout_s=60)
        latencies: list[int] = []

        def on_datagram(_src: str, data: bytes) -> None:
            latencies.append(time.perf_counter_ns() - _STAMP.unpack_from(data)[0])

        for t in ts.values():
            t.set_receiver(on_datagram)
        lags: list[float] = []
        period = 1.0 / rate_hz
        ticks = round(duration_s * rate_hz)
        rng = random.Random(4586)
        t0 = time.perf_counter() + 0.2

        async def uav(i: int) -> None:
            me = ts[names[i]]
            dests = [names[(i + j) % n] for j in range(1, k + 1)] + ["gcs"]
            body = rng.randbytes(PAYLOAD_BYTES - _STAMP.size)
            for tick in range(ticks):
                due = t0 + (tick + i / n) * period
                await asyncio.sleep(max(0.0, due - time.perf_counter()))
                lags.append(time.perf_counter() - due)
                for dest in dests:
                    me.send(dest, _STAMP.pack(time.perf_counter_ns()) + body)

        cpu0, pcpu0 = time.process_time(), _cpu_s(server.pid)
        await asyncio.gather(*(uav(i) for i in range(n)))
        await asyncio.sleep(1.0)  # drain
        cpu1, pcpu1 = time.process_time(), _cpu_s(server.pid)
        sent = sum(t.stats.sent for t in ts.values())
        refused = sum(t.stats.lost + t.stats.undeliverable for t in ts.values())
        for t in ts.values():
            await t.stop()
    return Result(
        n=n,
        k=k,
        sent=sent,
        received=len(latencies),
        lost=sent - len(latencies) + refused,
        latency_ms=np.array(latencies, dtype=float) / 1e6,
        tick_lag_ms=np.array(lags) * 1e3,
        ticks_expected=n * ticks,
        duration_s=duration_s,
        cpu_python_s=cpu1 - cpu0,
        cpu_prosody_s=pcpu1 - pcpu0,
        register_s=register_s,
    )


async def _idle_loop_lag_ms(duration_s: float = 3.0, step_s: float = 0.005) -> np.ndarray:
    """Wake-up lag of an idle asyncio loop: the machine's own scheduling jitter (baseline)."""
    lags = []
    t0 = time.perf_counter()
    for i in range(round(duration_s / step_s)):
        due = t0 + i * step_s
        await asyncio.sleep(max(0.0, due - time.perf_counter()))
        lags.append(time.perf_counter() - due)
    return np.array(lags) * 1e3


def _report(r: Result, rate_hz: float) -> str:
    """Real time is kept when every tick ran, the median tick is on time (< 5 ms late) and 99 %
    of the ticks went out within their own period (the schedule is absolute, so a late tick
    does not delay the next ones; compare the max with the idle-loop baseline)."""
    lat = r.latency_ms
    p50, p99 = np.percentile(lat, [50, 99]) if lat.size else (np.nan, np.nan)
    lag_p50, lag_p99 = np.percentile(r.tick_lag_ms, [50, 99])
    real_time = r.tick_lag_ms.size == r.ticks_expected and lag_p50 < 5.0 and lag_p99 < 1e3 / rate_hz
    return (
        f"N={r.n:3d} K={r.k}  registered {r.n + 1} accounts in {r.register_s:.2f} s  "
        f"sent {r.sent}  received {r.received} "
        f"({r.received / r.duration_s:.0f} stanzas/s)  lost {r.lost}\n"
        f"    latency ms: p50 {p50:.2f}  p99 {p99:.2f}  max {lat.max():.2f}\n"
        f"    tick lag ms: p50 {lag_p50:.2f}  p99 {lag_p99:.2f}  max {r.tick_lag_ms.max():.2f}  "
        f"kept real time: {'yes' if real_time else 'NO'}\n"
        f"    CPU over the run: python {r.cpu_python_s:.2f} s, prosody {r.cpu_prosody_s:.2f} s "
        f"(for {r.duration_s:.0f} s of traffic)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=10.0)
    ap.add_argument("--rate-hz", type=float, default=10.0)
    ap.add_argument("--case", action="append", help="NxK, e.g. 50x4 (repeatable)")
    args = ap.parse_args()
    cases = [tuple(map(int, c.split("x"))) for c in (args.case or ["6x5", "50x4"])]
    idle = asyncio.run(_idle_loop_lag_ms())
    p99, worst = np.percentile(idle, 99), idle.max()
    print(
        f"baseline: idle asyncio loop wake-up lag p99 {p99:.2f} ms, max {worst:.2f} ms", flush=True
    )
    for n, k in cases:
        if not 1 <= k < n:
            raise SystemExit(f"need 1 <= K < N, got {n}x{k}")
        with tempfile.TemporaryDirectory(prefix="bench-xmpp-") as tmp:
            r = asyncio.run(_run_case(n, k, args.rate_hz, args.duration_s, Path(tmp)))
        print(_report(r, args.rate_hz), flush=True)


if __name__ == "__main__":
    main()

"""3D-view cost: 50 UAVs at 10 Hz into viser clients, and whether a simulation falls behind.

Run: python benchmarks/bench_viser.py [--uavs 50] [--rate 10] [--clients 1 5 10] [--seconds 5]

Setup. A View3DServer (uastb.viz.server) on a loopback port, fed by a synthetic source: a
snapshot of ``--uavs`` UAVs that is new at every feeding pass (every UAV moved and turned, every
payload steered, so every glyph in /uavs, every label, trail and frustum changes: the worst
case; the scene sends the batched /uavs, /trails, /frustums and the moved labels). Scripted
viser clients (a child process; each sends the camera message a browser sends, then drains what
it receives) connect with tickets, as the portal's proxy does. Measured (prints, no asserts):

* scene build: ``scene.build_frame`` of one snapshot (pure numpy/python), median;
* one feeding pass (``View3DServer.step``: build once, apply to every client, queue to viser)
  for each client count: median, p90, p95, per client, and the duty cycle at ``--rate`` (trails
  are redrawn every 0.5 s and frustums every 0.2 s per client, UAV poses at every pass, each
  label every 5th pass);
* a Kabul ``Simulation`` stepping flat out on its own thread, alone and then beside the feeder
  at ``--rate`` for each client count: steps per second and their ratio (the GIL share the 3D
  view takes from a world; the GIL switch interval is the portal's 1 ms, see
  portal.app.tune_interpreter). The scripted clients run in a child process on the same
  machine (2 cores here), so they take CPU a remote browser would not;
* peak memory (tracemalloc over one second of passes, run apart from the timing; ru_maxrss).
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import resource
import statistics
import sys
import threading
import time
import tracemalloc
from pathlib import Path

import numpy as np

from uastb.domain.messages import FlightMode, PayloadStatus, SearchCommand, StateReport
from uastb.scenario.loader import load_scenario
from uastb.views import scene as sc
from uastb.views.snapshot import Snapshot, from_reports
from uastb.viz.server import Binding, View3DServer

ROOT = Path(__file__).resolve().parents[1]
SID = 1


class Swarm:
    """A synthetic GCS picture of n UAVs circling the Kabul area (new at every call)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.seq = 0
        self.ids = tuple(range(1, n + 1))
        rng = np.random.default_rng(1)
        self.centre = rng.uniform(-6000, 6000, (n, 2))
        self.phase = rng.uniform(0, 2 * math.pi, n)
        self.routes = {
            u: SearchCommand(0.0, tuple(map(tuple, rng.uniform(-8000, 8000, (12, 2)))), 100.0)
            for u in self.ids
        }

    def __call__(self) -> Snapshot:
        self.seq += 1
        t = self.seq * 0.1
        reports, payload = {}, {}
        for k, uid in enumerate(self.ids):
            a = self.phase[k] + 0.05 * t
            x, y = self.centre[k] + 1500.0 * np.array((math.cos(a), math.sin(a)))
            reports[uid] = StateReport(
                uid, t, float(x), float(y), a + math.pi / 2, 30.0, 0.02, FlightMode.SEARCH
            )
            az = math.sin(0.3 * t + k)
            payload[uid] = PayloadStatus(uid, t, az, -0.8, 0.6, (float(x), float(y)))
        return from_reports(
            self.seq,
            t,
            reports,
            payload=payload,
            commanded=self.routes,
            search_centres=np.random.default_rng(2).uniform(-8000, 8000, (40, 2)),
            search_visited=np.arange(40) < (self.seq % 40),
            obstacles=np.array([[1500.0, -800.0, 0, 0, 600.0], [-900.0, 1200.0, 0, 0, 600.0]]),
            targets=np.array([[500.0, 0.0, 0, 0], [-2500.0, 2500.0, 0, 0]]),
            coverage_fraction=0.3,
        )


def _clients(urls: list[str], ready, stop, counts) -> None:
    import msgspec
    from websockets.sync.client import connect

    hello = msgspec.msgpack.encode(
        {
            "type": "ViewerCameraMessage",
            "wxyz": [1.0, 0.0, 0.0, 0.0],
            "position": [0.0, -10.0, 10.0],
            "fov": 1.0,
            "near": 1.0,
            "far": 1e5,
            "image_height": 480,
            "image_width": 640,
            "look_at": [0.0, 0.0, 0.0],
            "up_direction": [0.0, 0.0, 1.0],
        }
    )

    def run(k: int, url: str) -> None:
        with connect(url, subprotocols=["viser-v1.1.1"], max_size=None, open_timeout=10) as ws:
            ws.send(hello)
            n, t0 = 0, time.monotonic()
            while not stop.is_set():
                try:
                    n += len(ws.recv(timeout=0.2))
                except TimeoutError:
                    pass
            counts[k] = n / (time.monotonic() - t0)  # bytes per second

    threads = [threading.Thread(target=run, args=(k, u), daemon=True) for k, u in enumerate(urls)]
    for t in threads:
        t.start()
    ready.set()
    for t in threads:
        t.join(30)


def connect_clients(viz: View3DServer, n: int, flags: sc.ViewFlags):
    urls = []
    for k in range(n):
        ticket = viz.issue_ticket(Binding(SID, f"bench{k}", "map", f"bench-{n}-{k:04d}", flags))
        urls.append(f"ws://127.0.0.1:{viz.port}/t/{ticket}")
    ctx = mp.get_context("spawn")
    ready, stop = ctx.Event(), ctx.Event()
    counts = ctx.Array("d", n)
    proc = ctx.Process(target=_clients, args=(urls, ready, stop, counts), daemon=True)
    proc.start()
    ready.wait(30)
    deadline = time.monotonic() + 30
    while len(viz.clients()) < n and time.monotonic() < deadline:
        time.sleep(0.05)
    if len(viz.clients()) < n:
        raise RuntimeError(f"only {len(viz.clients())} of {n} clients connected")
    return proc, stop, counts


def feed_passes(viz: View3DServer, seconds: float, rate: float) -> list[float]:
    """Feeding passes paced at ``rate`` for ``seconds``; the wall time of each."""
    costs = []
    period = 1.0 / rate
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        t0 = time.perf_counter()
        viz.step()
        costs.append(time.perf_counter() - t0)
        time.sleep(max(0.0, period - costs[-1]))
    return costs


def sim_rate(seconds: float) -> float:
    """Steps per second of a Kabul Simulation stepping flat out on its own thread."""
    from uastb.sim.simulation import Simulation

    sim = Simulation(load_scenario(ROOT / "scenarios" / "kabul.xml"))
    out = {}

    def run() -> None:
        n, end = 0, time.monotonic() + seconds
        while time.monotonic() < end:
            sim.step()
            n += 1
        out["rate"] = n / seconds

    t = threading.Thread(target=run)
    t.start()
    t.join(seconds + 30)
    return out["rate"]


def ms(x: float) -> str:
    return f"{1e3 * x:.2f} ms"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--uavs", type=int, default=50)
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--clients", type=int, nargs="+", default=[1, 5, 10])
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    sys.setswitchinterval(0.001)  # as the portal runs (portal.app.tune_interpreter)
    swarm = Swarm(args.uavs)
    scenario = load_scenario(ROOT / "scenarios" / "kabul.xml")
    static = sc.static_scene(scenario)
    flags = sc.ViewFlags(map=True, sensor=True, truth=False)

    builds = []
    for _ in range(200):
        snap = swarm()
        t0 = time.perf_counter()
        sc.build_frame(snap, static, flags)
        builds.append(time.perf_counter() - t0)
    print(f"{args.uavs} UAVs, rate {args.rate:g} Hz, every UAV/trail/frustum changing each pass")
    print(f"scene build (build_frame, sensor view): median {ms(statistics.median(builds))}")

    viz = View3DServer(lambda sid: (swarm(), scenario), rate_hz=args.rate)
    viz.start(feed=False)
    try:
        alone = sim_rate(args.seconds)
        print(f"Kabul simulation alone: {alone:.0f} steps/s (dt 0.25 s: real time needs 4)")
        for n in args.clients:
            proc, stop, counts = connect_clients(viz, n, flags)
            feed_passes(viz, 1.0, args.rate)  # build the static layers, warm up
            costs = feed_passes(viz, args.seconds, args.rate)
            tracemalloc.start()  # (slows Python several-fold: a separate, short run)
            feed_passes(viz, 1.0, args.rate)
            _cur, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            feeder = threading.Thread(target=feed_passes, args=(viz, args.seconds + 1, args.rate))
            feeder.start()
            beside = sim_rate(args.seconds)
            feeder.join(args.seconds + 30)
            stop.set()
            proc.join(30)
            med = statistics.median(costs)
            p90, p95 = (float(np.percentile(costs, q)) for q in (90, 95))
            print(
                f"{n:3d} client(s): pass median {ms(med)}, p90 {ms(p90)}, p95 {ms(p95)}, "
                f"{ms(med / n)} per client; duty at {args.rate:g} Hz {100 * med * args.rate:.1f} %"
                f" of a core; received {sum(counts) / n / 1e3:.0f} kB/s per client;"
                f" traced peak {peak / 2**20:.1f} MiB; simulation beside it {beside:.0f} steps/s"
                f" = {beside / alone:.2f} of alone (real time ×{beside / 4:.0f})"
            )
            for v in viz.clients():
                viz.close_client(v, 1000, "bench done")
            deadline = time.monotonic() + 10
            while viz.clients() and time.monotonic() < deadline:
                time.sleep(0.05)
    finally:
        viz.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS of the benchmark process {rss:.0f} MiB")


if __name__ == "__main__":
    main()

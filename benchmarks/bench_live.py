"""Live-picture benchmark: N websocket clients on one running session of the real portal.

Run: python benchmarks/bench_live.py [--clients 100] [--rate 10] [--seconds 10]

Setup. The real app (create_app) is served in this process by uvicorn on a free loopback port,
from a temporary data dir holding an instructor and an observer account. The instructor creates
and starts a `crossing` session (inproc transport, time scale 10) over HTTP; the clients
(observers, one shared bearer token in `?token=`) run in a child process with its own event
loop, so the server process's CPU (resource.getrusage) is the server's alone.

Frame age (the latency figure). The picture carries `t_s` (sim time) but no wall stamp, and the
server code is not touched. So frame age = client receive time − wall time at which the session
reached that sim time. Both processes read CLOCK_MONOTONIC (time.monotonic is system-wide on
Linux), so the stamps compare directly. "Reached" is obtained two ways:

* exact: the benchmark wraps the session's `sim.act` (the synchronous step that advances sim
  time) on the in-process object and records, per sim time, the monotonic time it was reached;
* estimate: wall(T) = r0 + (T − T0) / time_scale, with (r0, T0) the receive time and sim time
  of the first frame any client received — i.e. pacing assumed perfect and the first frame
  assumed fresh. It needs no hook; it drifts if the session falls behind its time scale.

Frame age includes the picture's inherent staleness: the server sends the current picture on its
own schedule, and sim time moves in steps of dt (0.25 s sim = 25 ms wall at 10×), so a frame is
up to one step old when built, plus build/serialise/transport/parse time.

Also measured, per client, from receive times alone: inter-frame interval (jitter), and delay
behind the expected schedule (first in-window frame + k / rate). CPU of the server process is
taken over the measurement window, with a baseline second of the same session with no client
first (the marginal cost per frame subtracts it). Bounded: every wait has a timeout; the
session is stopped and the server shut down at the end.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import multiprocessing as mp
import resource
import socket
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

TIME_SCALE = 10.0
SCENARIO = "crossing"
PASSWORD = "bench-password-123456"
P99_TARGET_MS = 50.0


# -- clients (child process) ---------------------------------------------------------------------
async def _client(
    idx: int, url: str, out: list, closes: list, connected: asyncio.Queue, stop: asyncio.Event
) -> None:
    """One client: connect, then stamp and parse every frame until `stop`."""
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed

    try:
        ws = await connect(url, open_timeout=30, ping_interval=None, max_size=2**24)
    except Exception as exc:
        closes.append(f"connect failed: {type(exc).__name__}: {exc}")
        await connected.put(False)
        return
    await connected.put(True)
    try:
        while not stop.is_set():
            msg = await ws.recv()
            now = time.monotonic()
            out.append((idx, now, json.loads(msg).get("t_s", np.nan)))
    except ConnectionClosed as exc:
        if not stop.is_set():
            closes.append(f"closed: {exc}")
    finally:
        with contextlib.suppress(Exception):
            await asyncio.wait_for(ws.close(), 5)


async def _clients(url: str, n: int, seconds: float, conn) -> None:
    out: list[tuple[int, float, float]] = []
    closes: list[str] = []
    connected: asyncio.Queue = asyncio.Queue()
    stop = asyncio.Event()
    tasks = [asyncio.create_task(_client(i, url, out, closes, connected, stop)) for i in range(n)]
    ok = 0
    with contextlib.suppress(TimeoutError):
        async with asyncio.timeout(60):
            for _ in range(n):
                ok += await connected.get()
    t0 = time.monotonic()
    conn.send({"t0": t0, "connected": ok})
    await asyncio.sleep(seconds)
    t1 = time.monotonic()
    stop.set()
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    ru = resource.getrusage(resource.RUSAGE_SELF)
    conn.send(
        {
            "t1": t1,
            "frames": np.array(out, dtype=float).reshape(-1, 3),
            "closes": closes,
            "cpu_s": ru.ru_utime + ru.ru_stime,
            "rss_mib": _peak_rss_mib(),
        }
    )


def _peak_rss_mib() -> float:
    """This process's own peak RSS (VmHWM; ru_maxrss of a spawned child counts its parent's)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _client_main(url: str, n: int, seconds: float, conn) -> None:
    asyncio.run(_clients(url, n, seconds, conn))


# -- server (this process) -----------------------------------------------------------------------
def _cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


async def _recv(conn, timeout_s: float):
    """The next message on a multiprocessing connection, without blocking the event loop."""
    loop = asyncio.get_running_loop()
    ready = loop.create_future()
    loop.add_reader(conn.fileno(), lambda: ready.done() or ready.set_result(None))
    try:
        async with asyncio.timeout(timeout_s):
            await ready
    finally:
        loop.remove_reader(conn.fileno())
    return conn.recv()


def _hook_reached(sim) -> dict[float, float]:
    """Wrap sim.act on this instance: sim time (rounded like the picture) → monotonic time."""
    reached: dict[float, float] = {}
    act = sim.act

    def timed_act() -> None:
        act()
        reached[round(sim.t_s, 2)] = time.monotonic()

    sim.act = timed_act
    return reached


async def _token(http, name: str) -> str:
    r = await http.post("/api/auth/token", data={"username": name, "password": PASSWORD})
    r.raise_for_status()
    return r.json()["access_token"]


@dataclass(frozen=True)
class Run:
    """What one benchmark run collected."""

    clients: int
    connected: int
    rate_hz: float
    seconds: float
    frames: np.ndarray  # rows (client, receive monotonic s, t_s) inside the window
    first: tuple[float, float]  # (receive s, t_s) of the very first frame
    reached: dict[float, float]
    cpu_window_s: float
    cpu_baseline_per_s: float
    cpu_total_s: float
    rss_mib: float
    client_cpu_s: float
    client_rss_mib: float
    closes: list[str]


async def _serve_and_measure(args: argparse.Namespace, data_dir: Path) -> Run:
    import httpx
    import uvicorn

    from uastb.portal.app import create_app, tune_interpreter
    from uastb.portal.deps import PortalSettings
    from uastb.portal.users_cli import add_user

    add_user(data_dir, "ina", "instructor", PASSWORD)
    add_user(data_dir, "obs", "observer", PASSWORD)
    app = create_app(PortalSettings(data_dir=data_dir, secret_key="bench-" + "k" * 32))
    if not args.no_tuning:
        tune_interpreter()  # as `uastb serve` does
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on")
    )
    serving = asyncio.create_task(server.serve(sockets=[sock]))
    proc = None
    try:
        async with asyncio.timeout(20):
            while not server.started:
                await asyncio.sleep(0.02)
        base = f"http://127.0.0.1:{port}"
        async with httpx.AsyncClient(base_url=base, timeout=30) as http:
            h = {"Authorization": f"Bearer {await _token(http, 'ina')}"}
            obs = await _token(http, "obs")
            body = {"scenario": SCENARIO, "time_scale": TIME_SCALE, "transport": "inproc"}
            r = await http.post("/api/sessions", headers=h, json=body)
            r.raise_for_status()
            sid = r.json()["id"]
            (await http.post(f"/api/sessions/{sid}/start", headers=h)).raise_for_status()
            reached = _hook_reached(app.state.sessions.get(sid).mission.sim)
            c0 = _cpu_s()
            await asyncio.sleep(args.baseline)
            baseline = (_cpu_s() - c0) / args.baseline
            url = f"ws://127.0.0.1:{port}/api/sessions/{sid}/live?token={obs}&rate_hz={args.rate}"
            ctx = mp.get_context("spawn")
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_client_main, args=(url, args.clients, args.seconds, child))
            proc.start()
            start = await _recv(parent, 90)
            c1 = _cpu_s()
            done = await _recv(parent, args.seconds + 60)
            c2 = _cpu_s()
            state = (await http.post(f"/api/sessions/{sid}/stop", headers=h)).json()["state"]
            assert state == "stopped", state
    finally:
        if proc is not None:
            proc.join(10)
            if proc.is_alive():
                proc.terminate()
        server.should_exit = True
        with contextlib.suppress(Exception):
            await asyncio.wait_for(serving, 15)
        sock.close()
    frames = done["frames"]
    k = int(np.argmin(frames[:, 1])) if len(frames) else 0
    first = (frames[k, 1], frames[k, 2]) if len(frames) else (np.nan, np.nan)
    inside = frames[(frames[:, 1] >= start["t0"]) & (frames[:, 1] <= done["t1"])]
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return Run(
        clients=args.clients,
        connected=start["connected"],
        rate_hz=args.rate,
        seconds=done["t1"] - start["t0"],
        frames=inside,
        first=first,
        reached=reached,
        cpu_window_s=c2 - c1,
        cpu_baseline_per_s=baseline,
        cpu_total_s=ru.ru_utime + ru.ru_stime,
        rss_mib=ru.ru_maxrss / 1024,
        client_cpu_s=done["cpu_s"],
        client_rss_mib=done["rss_mib"],
        closes=done["closes"],
    )


# -- analysis ------------------------------------------------------------------------------------
def _pct(x: np.ndarray, qs=(50, 99)) -> list[float]:
    return [float(v) for v in np.percentile(x, qs)] if x.size else [np.nan] * len(qs)


def frame_ages_ms(run: Run) -> tuple[np.ndarray, np.ndarray]:
    """(exact, estimated) frame ages in ms; see the module docstring for both methods."""
    recv, t_s = run.frames[:, 1], run.frames[:, 2]
    at = np.array([run.reached.get(round(float(t), 2), np.nan) for t in t_s])
    exact = (recv - at)[np.isfinite(at)] * 1e3
    r0, t0 = run.first
    estimate = (recv - (r0 + (t_s - t0) / TIME_SCALE)) * 1e3
    return exact, estimate[np.isfinite(estimate)]


def _cat_ms(xs: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(xs) * 1e3 if xs else np.array([])


def per_client_ms(run: Run) -> tuple[np.ndarray, np.ndarray]:
    """(inter-frame intervals, delay behind the schedule first + k/rate) in ms, all clients."""
    gaps, lags = [], []
    for c in np.unique(run.frames[:, 0]):
        r = np.sort(run.frames[run.frames[:, 0] == c, 1])
        gaps.append(np.diff(r))
        lags.append(r - (r[0] + np.arange(r.size) / run.rate_hz))
    return _cat_ms(gaps), _cat_ms(lags)


def pacing(run: Run) -> float:
    """Achieved sim seconds per wall second over the window (the target is TIME_SCALE)."""
    t0, t1 = run.frames[:, 1].min(), run.frames[:, 1].max()
    pts = sorted((w, t) for t, w in run.reached.items() if t0 <= w <= t1)
    if len(pts) < 2:
        return float("nan")
    return (pts[-1][1] - pts[0][1]) / (pts[-1][0] - pts[0][0])


def report(run: Run) -> str:
    n = len(run.frames)
    exact, est = frame_ages_ms(run)
    gaps, lags = per_client_ms(run)
    e50, e99 = _pct(exact)
    s50, s99 = _pct(est)
    g50, g99 = _pct(gaps)
    l50, l99 = _pct(lags)
    marginal = run.cpu_window_s - run.cpu_baseline_per_s * run.seconds
    ok = e99 < P99_TARGET_MS
    lines = [
        f"clients               {run.connected}/{run.clients} connected",
        f"rate                  {run.rate_hz:g} Hz requested, window {run.seconds:.2f} s",
        f"frames received       {n}  ({n / run.seconds:.1f} frames/s total, "
        f"{n / run.seconds / max(run.connected, 1):.2f} per client; "
        f"expected {run.rate_hz * run.clients:.0f})",
        f"session pacing        {pacing(run):.2f} sim s per wall s (target {TIME_SCALE:g})",
        f"frame age, exact      p50 {e50:.1f}  p99 {e99:.1f}  max {exact.max():.1f} ms "
        f"({exact.size} frames matched a tick stamp)",
        f"frame age, estimate   p50 {s50:.1f}  p99 {s99:.1f}  max {est.max():.1f} ms "
        "(scale + first frame)",
        f"inter-frame interval  p50 {g50:.1f}  p99 {g99:.1f} ms (ideal {1e3 / run.rate_hz:.1f}); "
        f"std {gaps.std():.1f} ms",
        f"behind schedule       p50 {l50:.1f}  p99 {l99:.1f}  max {lags.max():.1f} ms",
        f"server CPU            {run.cpu_window_s:.2f} s in window "
        f"({run.cpu_window_s / run.seconds * 100:.0f}% of a core), "
        f"{run.cpu_window_s / max(n, 1) * 1e3:.3f} ms/frame; baseline (session, no client) "
        f"{run.cpu_baseline_per_s * 100:.0f}% → marginal {marginal / max(n, 1) * 1e3:.3f} ms/frame",
        f"server process        CPU {run.cpu_total_s:.2f} s total, peak RSS {run.rss_mib:.0f} MiB",
        f"client process        CPU {run.client_cpu_s:.2f} s, "
        f"peak RSS {run.client_rss_mib:.0f} MiB",
        f"p99 frame age < {P99_TARGET_MS:g} ms  {'YES' if ok else 'NO'}",
    ]
    if run.closes:
        lines.append(f"client errors         {len(run.closes)}: {run.closes[:3]}")
    return "\n".join(lines)


def machine_stalls_ms(seconds: float = 10.0, period_s: float = 0.01) -> np.ndarray:
    """How late an idle process wakes from a 10 ms sleep on this machine (scheduling stalls:
    the floor under any frame-age figure measured here)."""
    late = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        t = time.monotonic()
        time.sleep(period_s)
        late.append((time.monotonic() - t - period_s) * 1e3)
    return np.array(late)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--clients", type=int, default=100)
    ap.add_argument("--rate", type=float, default=10.0, help="rate_hz per client (0.2…20)")
    ap.add_argument("--seconds", type=float, default=10.0, help="measurement window")
    ap.add_argument("--baseline", type=float, default=1.0, help="seconds with no client first")
    ap.add_argument(
        "--no-tuning", action="store_true", help="without serve's interpreter tuning (GIL, gc)"
    )
    ap.add_argument(
        "--machine-probe", type=float, default=10.0, help="seconds of idle-stall probe first"
    )
    args = ap.parse_args()
    stalls = machine_stalls_ms(args.machine_probe) if args.machine_probe > 0 else None
    with tempfile.TemporaryDirectory(prefix="bench-live-") as tmp:
        run = asyncio.run(_serve_and_measure(args, Path(tmp)))
    print(report(run), flush=True)
    if stalls is not None and len(stalls):
        p50, p99 = _pct(stalls)
        print(
            f"machine, idle process 10 ms sleep: late p50 {p50:.1f}  p99 {p99:.1f}  "
            f"max {stalls.max():.1f} ms ({len(stalls)} wake-ups before the run)",
            flush=True,
        )


if __name__ == "__main__":
    main()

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

Where the time goes. The benchmark also stamps, in the server process, every websocket send
(it wraps starlette's WebSocket.send_text, as it wraps sim.act): server-side age = send call −
reached, so frame age − server-side age is transport plus the client's own delay. The client
process runs a 10 ms sleeper beside its clients (its loop lag), and a third, idle process runs
the same sleeper during the window (the machine's stalls while the run goes on; the probe of
`--machine-probe` seconds before the run is kept too).

Also measured, per client, from receive times alone: inter-frame interval (jitter), and delay
behind the expected schedule (first in-window frame + k / rate). CPU of the server process is
taken over the measurement window, with a baseline of the same session with no client first
(``--baseline`` s after a settling second; the marginal cost per frame subtracts it). Bounded:
every wait has a timeout; the session is stopped and the server shut down at the end.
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


async def _loop_lag(late: list, stop: asyncio.Event, period_s: float = 0.01) -> None:
    """How late this loop wakes from a ``period_s`` sleep (ms), until ``stop``."""
    while not stop.is_set():
        t = time.monotonic()
        await asyncio.sleep(period_s)
        late.append((time.monotonic() - t - period_s) * 1e3)


async def _clients(url: str, n: int, seconds: float, conn) -> None:
    out: list[tuple[int, float, float]] = []
    lag: list[float] = []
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
    lagging = asyncio.create_task(_loop_lag(lag, stop))
    await asyncio.sleep(seconds)
    t1 = time.monotonic()
    stop.set()
    await lagging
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
            "loop_lag_ms": np.array(lag),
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


def _probe_main(seconds: float, conn) -> None:
    """An idle process's wake-up stalls during the window (see machine_stalls_ms)."""
    conn.send(machine_stalls_ms(seconds))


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


def _profile_start(path: str | None):
    """cProfile of the portal's thread (this one) over the window, if asked for."""
    if not path:
        return None
    import cProfile

    prof = cProfile.Profile()
    prof.enable()
    return prof


def _profile_stop(prof, path: str | None) -> None:
    if prof is not None:
        prof.disable()
        prof.dump_stats(path)


def _hook_published(sess) -> dict[float, float]:
    """Wrap the session's _publish on this instance: sim time → monotonic time first published."""
    published: dict[float, float] = {}
    publish = sess._publish

    def timed_publish() -> None:
        publish()
        snap = sess.snapshot
        if snap is not None:
            published.setdefault(round(snap.t_s, 2), time.monotonic())

    sess._publish = timed_publish
    return published


def _hook_sends() -> list[tuple[float, str]]:
    """Wrap WebSocket.send_text (class-wide, this process): (monotonic at the call, text) per send.
    The text objects are the session's cached pictures, so keeping them costs no copy."""
    from starlette.websockets import WebSocket

    sends: list[tuple[float, str]] = []
    send_text = WebSocket.send_text

    async def timed_send_text(self, data: str) -> None:
        sends.append((time.monotonic(), data))
        await send_text(self, data)

    WebSocket.send_text = timed_send_text
    return sends


def _send_stamps(sends: list[tuple[float, str]], t0: float, t1: float) -> np.ndarray:
    """Rows (send monotonic s, t_s) of the sends inside [t0, t1]; each distinct text parsed once."""
    t_of: dict[int, float] = {}
    rows = []
    for when, text in sends:
        if t0 <= when <= t1:
            key = id(text)
            if key not in t_of:
                t_of[key] = json.loads(text).get("t_s", np.nan)
            rows.append((when, t_of[key]))
    return np.array(rows, dtype=float).reshape(-1, 2)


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
    published: dict[float, float]  # sim time → monotonic time its snapshot was published
    cpu_window_s: float
    cpu_baseline_per_s: float
    cpu_total_s: float
    rss_mib: float
    client_cpu_s: float
    client_rss_mib: float
    closes: list[str]
    sends: np.ndarray  # rows (server send-call monotonic s, t_s) inside the window
    client_lag_ms: np.ndarray  # the client process's loop lag (10 ms sleeper)
    portal_lag_ms: np.ndarray  # the portal's (uvicorn's) loop lag, same sleeper
    window_stalls_ms: np.ndarray  # an idle process's stalls during the window
    hub: str  # the live hubs' counters, if the portal has any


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
    sends = _hook_sends()
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(
        uvicorn.Config(
            app,
            host="127.0.0.1",
            port=port,
            log_level="warning",
            lifespan="on",
            ws=args.ws,
            ws_per_message_deflate=args.ws_deflate,  # as `uastb serve` (off) unless asked
        )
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
            seat = {"position": "observer"}  # trainees watch a session from a seat in it
            oh = {"Authorization": f"Bearer {obs}"}
            (await http.post(f"/api/sessions/{sid}/join", headers=oh, json=seat)).raise_for_status()
            reached = _hook_reached(app.state.sessions.get(sid).mission.sim)
            published = _hook_published(app.state.sessions.get(sid))
            await asyncio.sleep(1.0)  # let the start (planning, first replans) settle
            c0 = _cpu_s()
            await asyncio.sleep(args.baseline)
            baseline = (_cpu_s() - c0) / args.baseline
            url = f"ws://127.0.0.1:{port}/api/sessions/{sid}/live?token={obs}&rate_hz={args.rate}"
            ctx = mp.get_context("spawn")
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_client_main, args=(url, args.clients, args.seconds, child))
            proc.start()
            start = await _recv(parent, 90)
            profile = _profile_start(args.profile)
            c1 = _cpu_s()
            p_parent, p_child = ctx.Pipe()
            probe = ctx.Process(target=_probe_main, args=(args.seconds - 2.0, p_child))
            probe.start()  # starts ~1 s into the window (spawn), ends before it
            portal_lag: list[float] = []
            lag_stop = asyncio.Event()
            lagging = asyncio.create_task(_loop_lag(portal_lag, lag_stop))
            await asyncio.sleep(max(args.seconds - 0.5, 0.0))
            hub = _hub_counters(app)  # while the clients are still subscribed
            lag_stop.set()
            await lagging
            done = await _recv(parent, 60)
            c2 = _cpu_s()
            _profile_stop(profile, args.profile)
            window_stalls = await _recv(p_parent, 30)
            probe.join(10)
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
        published=published,
        cpu_window_s=c2 - c1,
        cpu_baseline_per_s=baseline,
        cpu_total_s=ru.ru_utime + ru.ru_stime,
        rss_mib=ru.ru_maxrss / 1024,
        client_cpu_s=done["cpu_s"],
        client_rss_mib=done["rss_mib"],
        closes=done["closes"],
        sends=_send_stamps(sends, start["t0"], done["t1"]),
        client_lag_ms=done["loop_lag_ms"],
        portal_lag_ms=np.array(portal_lag),
        window_stalls_ms=window_stalls,
        hub=hub,
    )


def _hub_counters(app) -> str:
    """Frames sent and dropped (slow clients) by the portal's live hubs, if it has them."""
    registry = getattr(app.state, "live_hubs", None)
    if registry is None:
        return ""
    subs = [s for h in registry.all_hubs() for s in h.subscribers]
    passes = sum(h.passes for h in registry.all_hubs())
    wakeups = sum(getattr(h, "wakeups", 0) for h in registry.all_hubs())
    return (
        f"{len(subs)} subscribers, {sum(s.sent for s in subs)} sent, "
        f"{sum(s.dropped for s in subs)} dropped (send pending), {passes} publisher passes "
        f"that sent, {wakeups} in all"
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


def server_ages_ms(run: Run) -> np.ndarray:
    """Server-side age of each send in ms: send call − wall time the session reached its t_s."""
    at = np.array([run.reached.get(round(float(t), 2), np.nan) for t in run.sends[:, 1]])
    age = (run.sends[:, 0] - at) * 1e3
    return age[np.isfinite(age)]


def publish_delays_ms(run: Run) -> np.ndarray:
    """Snapshot published − sim time reached (ms), over the window (the simulation's share)."""
    t0, t1 = run.frames[:, 1].min(), run.frames[:, 1].max()
    d = [
        (w - run.reached[t]) * 1e3
        for t, w in run.published.items()
        if t in run.reached and t0 <= w <= t1
    ]
    return np.array(d)


def _line(name: str, x: np.ndarray, note: str = "") -> str:
    if not x.size:
        return f"{name:<22}(none)"
    p50, p99 = _pct(x)
    return f"{name:<22}p50 {p50:.1f}  p99 {p99:.1f}  max {x.max():.1f} ms{note}"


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
        _line("published after", publish_delays_ms(run), " (snapshot publish − sim time reached)"),
        _line("age at server send", server_ages_ms(run), f" ({len(run.sends)} sends stamped)"),
        _line("portal loop lag", run.portal_lag_ms, " (10 ms sleeper on uvicorn's loop)"),
        _line("client loop lag", run.client_lag_ms, " (10 ms sleeper in the client process)"),
        _line("machine during run", run.window_stalls_ms, " (idle process, 10 ms sleep, late by)"),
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
    if run.hub:
        lines.append(f"live hub              {run.hub}")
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
    ap.add_argument("--baseline", type=float, default=5.0, help="seconds with no client first")
    ap.add_argument(
        "--no-tuning", action="store_true", help="without serve's interpreter tuning (GIL, gc)"
    )
    ap.add_argument(
        "--machine-probe", type=float, default=10.0, help="seconds of idle-stall probe first"
    )
    ap.add_argument(
        "--ws",
        default="auto",
        help="uvicorn websocket implementation (auto, websockets, websockets-sansio); "
        "serve uses auto",
    )
    ap.add_argument(
        "--ws-deflate",
        action="store_true",
        help="with per-message deflate (serve has it off: it doubled the CPU per frame)",
    )
    ap.add_argument(
        "--profile",
        metavar="FILE",
        help="cProfile the portal's thread over the window into FILE (slows it; for where, "
        "not how fast)",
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

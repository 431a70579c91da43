"""Recovery times of a running test bed when its parts are killed with SIGKILL.

Run: python benchmarks/bench_faults.py [--kills 5] [--kind session|chat|server|agent ...]

A real `uastb serve --transport xmpp` (the crossing scenario at 2x real time, chat server on) is
started in a scratch data dir; then, ``--kills`` times for each kind:
- session: kill -9 of the session's Prosody; time until the session's data link is up again
  (GET /api/sessions/1) and until a steer command is accepted by the UAV;
- chat: kill -9 of the chat Prosody; time until /api/comms/status says XMPP is available again
  and a message posted goes through it;
- server: kill -9 of `uastb serve` itself; time until a new one answers, and until the
  interrupted session, resumed through the API, runs again; the sim time lost (last sim time
  seen before the kill minus the sim time it resumed from) and the recording's last frame
  before the kill against the sim time at the kill.
- agent: (benchmarks/bench_faults_agents.py) the crossing mission flown by `uastb simulate
  --remote-agents 1,2`; agent 2 killed with SIGKILL, then restarted once the GCS has marked its
  UAV lost: time from the restart to the UAV flying in the mission again (wall and sim s).
While children die, a probe asks GET /api/health every 50 ms: its p50/p99/max and failures are
printed per kind (the portal must keep answering: p99 < 100 ms).
"""

from __future__ import annotations

import argparse
import os
import signal
import sqlite3
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import bench_faults_agents
from serve_process import HealthProbe, ServeProcess

ARGS = ["--scenario", "crossing", "--transport", "xmpp", "--time-scale", "2"]
ENV = {"UASTB_CHAT_XMPP": "1"}


def until(predicate, timeout_s: float, what: str, period_s: float = 0.02) -> float:
    t0 = time.monotonic()
    while not predicate():
        if time.monotonic() - t0 > timeout_s:
            raise TimeoutError(f"{what} not within {timeout_s} s")
        time.sleep(period_s)
    return time.monotonic() - t0


def session(api, sid: int = 1) -> dict:
    return api.get(f"/api/sessions/{sid}").json()


def steer_accepted(api, heading: float, sid: int = 1) -> bool:
    r = api.post(f"/api/sessions/{sid}/uavs/1/steer", json={"heading_deg": heading})
    return r.status_code == 200 and r.json()[0]["result"] == "accepted"


def chat_available(api) -> bool:
    return bool(api.get("/api/comms/status").json()["xmpp"]["available"])


def summarise(name: str, figures: dict[str, list[float]], probe: HealthProbe | None) -> None:
    print(f"\n{name}:")
    for label, xs in figures.items():
        if xs:
            print(f"  {label:<44} median {statistics.median(xs):7.2f}  max {max(xs):7.2f}")
    if probe is not None:
        print(
            f"  /api/health during the kills: {len(probe.latencies_s)} probes, p50 "
            f"{probe.percentile_ms(50):.1f} ms, p99 {probe.percentile_ms(99):.1f} ms, max "
            f"{probe.percentile_ms(100):.1f} ms, failures {len(probe.failures)}"
        )


def bench_session(serve: ServeProcess, api, kills: int) -> None:
    figures: dict[str, list[float]] = {"data link back after the kill (s)": [], "steer ok (s)": []}
    with HealthProbe(serve.url) as probe:
        for k in range(kills):
            until(lambda: session(api)["data_link"]["up"], 15, "data link up")
            time.sleep(3.0)  # well after the supervisor's STABLE_S: a new outage, not a loop
            pid = serve.pid_of("prosody-session-1-xmpp")
            t0 = time.monotonic()
            os.kill(pid, signal.SIGKILL)
            until(lambda: not session(api)["data_link"]["up"], 5, f"data link down (kill {k})")
            until(lambda: session(api)["data_link"]["up"], 15, "data link back")
            figures["data link back after the kill (s)"].append(time.monotonic() - t0)
            until(lambda k=k: steer_accepted(api, (90 * k) % 360), 15, "steer accepted", 0.1)
            figures["steer ok (s)"].append(time.monotonic() - t0)
    summarise("session Prosody killed", figures, probe)


def bench_chat(serve: ServeProcess, api, kills: int) -> None:
    figures: dict[str, list[float]] = {"chat back after the kill (s)": []}
    with HealthProbe(serve.url) as probe:
        for _ in range(kills):
            until(lambda: chat_available(api), 15, "chat up")
            time.sleep(3.0)
            pid = serve.pid_of("prosody-chat-xmpp")
            t0 = time.monotonic()
            os.kill(pid, signal.SIGKILL)
            until(lambda: not chat_available(api), 5, "chat down", 0.005)
            until(lambda: chat_available(api), 15, "chat back")
            figures["chat back after the kill (s)"].append(time.monotonic() - t0)
            r = api.post("/api/comms/1/channels/all/messages", json={"body": "radio check"})
            assert r.status_code == 201, r.text
    summarise("chat Prosody killed", figures, probe)


def last_frame_t(data_dir: Path, sid: int) -> float:
    with sqlite3.connect(data_dir / "recordings" / f"session-{sid}.sqlite3") as db:
        return float(db.execute("SELECT max(t_s) FROM frames").fetchone()[0] or 0.0)


def resumed_from(data_dir: Path, sid: int) -> float:
    """The sim time of the checkpoint the session's last resume went on from (its recording)."""
    with sqlite3.connect(data_dir / "recordings" / f"session-{sid}.sqlite3") as db:
        return float(db.execute("SELECT from_t_s FROM resumes ORDER BY seq DESC").fetchone()[0])


def bench_server(data_dir: Path, kills: int) -> None:
    figures: dict[str, list[float]] = {
        "restart + resume until running (s)": [],
        "sim time lost (s)": [],
        "recording: sim time at the kill - last frame (s)": [],
    }
    serve = ServeProcess(data_dir / "server", ARGS, env=ENV).start()
    password = serve.password
    api = serve.login()
    sid = 1
    try:
        for _ in range(kills):
            until(lambda a=api: session(a, sid)["sim_time_s"] > 20, 60, "sim time > 20 s")
            time.sleep(2.0)
            before = session(api, sid)["sim_time_s"]
            t0 = time.monotonic()
            serve.kill()
            gone_t = before + 2.0 * (time.monotonic() - t0)  # the clock ran on until the kill
            serve = ServeProcess(data_dir / "server", [], env=ENV).start()
            api = serve.login(password=password)
            r = api.post(f"/api/sessions/{sid}/resume")
            assert r.status_code == 200, r.text
            until(lambda a=api: session(a, sid)["state"] == "running", 30, "resumed")
            figures["restart + resume until running (s)"].append(time.monotonic() - t0)
            figures["sim time lost (s)"].append(
                max(0.0, gone_t - resumed_from(serve.data_dir, sid))
            )
            figures["recording: sim time at the kill - last frame (s)"].append(
                max(0.0, gone_t - last_frame_t(serve.data_dir, sid))
            )
    finally:
        serve.stop()
    summarise("uastb serve killed, restarted, session resumed", figures, None)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=5)
    ap.add_argument("--kind", action="append", choices=["session", "chat", "server", "agent"])
    args = ap.parse_args()
    kinds = args.kind or ["session", "chat", "server", "agent"]
    with tempfile.TemporaryDirectory(prefix="uastb-bench-faults-") as tmp:
        data = Path(tmp)
        if "session" in kinds or "chat" in kinds:
            with ServeProcess(data / "children", ARGS, env=ENV) as serve:
                api = serve.login()
                until(lambda: serve.pid_of("prosody-session-1-xmpp"), 15, "session Prosody")
                until(lambda: chat_available(api), 30, "chat XMPP")
                if "session" in kinds:
                    bench_session(serve, api, args.kills)
                if "chat" in kinds:
                    bench_chat(serve, api, args.kills)
        if "server" in kinds:
            bench_server(data, args.kills)
    if "agent" in kinds:
        r = bench_faults_agents.bench_agent_kills(args.kills)
        summarise(
            "uastb agent killed and restarted (simulate --remote-agents 1,2)",
            {
                "agent restart → flying in the mission (wall s)": r["wall_s"],
                "agent restart → flying in the mission (sim s)": r["sim_s"],
            },
            None,
        )


if __name__ == "__main__":
    main()

"""Agents may die: recovery of ``simulate --remote-agents`` when a ``uastb agent`` is killed.

Run: python benchmarks/bench_faults_agents.py [--kills 5] [--figure] [--scenario kabul]

- ``bench_agent_kills``: the crossing mission with agents 1 and 2 in their own processes on a
  real Prosody; ``--kills`` times, agent 2 is killed with SIGKILL, and once the GCS has marked
  UAV 2 lost a new ``uastb agent --uav 2`` is started. Printed: the time from that restart to
  UAV 2 flying in the mission again (its agent admitted, a mission mode reported, not lost to
  the GCS) — wall seconds and sim seconds, median and max.
- ``--figure``: the figure of issue 13 — a real ``uastb simulate SCENARIO --remote-agents 1,2``
  run to its end with agent 2 killed at t ≈ 60 s (sim time read from the growing capture); it
  prints whether it finished, its outputs, and the other UAVs' separation and clearance (from
  tracks.csv, 1 Hz), coverage and formations (metrics.json).
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import json
import math
import os
import secrets
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from uastb.comms.prosody import ManagedProsody
from uastb.comms.remote import agent_argv
from uastb.domain.messages import FlightMode
from uastb.runtime import ExternalXmpp, run_mission, write_accounts_file
from uastb.scenario.loader import load_scenario
from uastb.sim.gcs import static_obstacle_array
from uastb.stanag.adapters import stanag_id
from uastb.stanag.pcap import id_to_ip, read_pcap

ROOT = Path(__file__).resolve().parents[1]
MISSION_MODES = {
    FlightMode.SEARCH,
    FlightMode.TRANSIT,
    FlightMode.LOITER,
    FlightMode.FORMATION_JOIN,
    FlightMode.FORMATION,
    FlightMode.AVOID,
}


async def _agent(
    scenario_path: Path, port: int, uid: int, accounts: Path
) -> asyncio.subprocess.Process:
    """A ``uastb agent`` whose password comes from the ``accounts`` file (never its argv)."""
    return await asyncio.create_subprocess_exec(
        *agent_argv(str(scenario_path), uid, port, idle_timeout_s=60, accounts_file=str(accounts)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


async def _server(scenario, stack_dir: Path) -> tuple[ManagedProsody, dict[str, str], Path]:
    """A Prosody with an account per entity (random passwords), and the accounts file (0600)
    ``stack_dir/../accounts`` for the agent processes."""
    server = ManagedProsody(stack_dir)
    names = [f"uav{u.id}" for u in scenario.uavs] + ["gcs", "env"]
    passwords = {n: secrets.token_urlsafe(16) for n in names}
    await server.register_many(passwords)
    accounts = write_accounts_file(stack_dir.parent / "accounts", passwords)
    return server, passwords, accounts


def bench_agent_kills(kills: int = 5, scenario_name: str = "crossing") -> dict:
    """Kill agent 2 ``kills`` times; the restart → flying-again times (wall s, sim s)."""
    path = ROOT / "scenarios" / f"{scenario_name}.xml"
    scenario = load_scenario(path)
    wall: list[float] = []
    sim_s: list[float] = []
    procs: list[asyncio.subprocess.Process] = []
    state: dict = {"phase": "flying", "since_s": 0.0}

    async def hook(sim, _info) -> None:
        t, links, gcs = sim.t_s, sim.links, sim.gcs
        ph = state["phase"]
        if ph == "flying" and t - state["since_s"] >= 20.0 and len(wall) < kills:
            procs[-1].kill()
            state.update(phase="killed")
        elif ph == "killed" and 2 in gcs.lost:
            procs.append(await _agent(path, port, 2, accounts))
            state.update(phase="restarted", wall0=time.monotonic(), t0=t)
        elif ph == "restarted":
            back = 2 in links.agents and 2 not in gcs.lost
            if back and sim.remote[2].mode in MISSION_MODES:
                wall.append(time.monotonic() - state["wall0"])
                sim_s.append(t - state["t0"])
                state.update(phase="flying", since_s=t)

    async def run() -> dict:
        nonlocal port, accounts
        with tempfile.TemporaryDirectory(prefix="uastb-bench-agents-") as d:
            server, passwords, accounts = await _server(scenario, Path(d) / "xmpp")
            async with server:
                port = server.port
                procs.extend([await _agent(path, port, u, accounts) for u in (1, 2)])
                agent1 = procs[0]
                try:
                    _, summary, _ = await run_mission(
                        scenario,
                        transport="xmpp",
                        until_s=scenario.sim.duration_s,
                        remote_agents={1, 2},
                        external=ExternalXmpp("127.0.0.1", port, server.domain, passwords),
                        tick_hook=hook,
                    )
                finally:
                    for p in procs:
                        if p.returncode is None:  # told to stop: give it a moment to exit
                            try:
                                await asyncio.wait_for(p.wait(), 10)
                            except TimeoutError:
                                p.kill()
                        await p.wait()
                return {
                    "agent1_exit": agent1.returncode,
                    "sim_seconds": summary.metrics["sim_seconds"],
                }

    port = 0
    accounts = Path()  # (set by run: the accounts file of its Prosody)
    info = asyncio.run(run())
    return {"wall_s": wall, "sim_s": sim_s, **info}


def _sim_time_of_capture(path: Path) -> float:
    """Sim time of the last whole record of a pcap being written (0 before the first)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return 0.0
    end, at = 24, 24
    while at + 16 <= len(data):
        (n,) = struct.unpack_from(">I", data, at + 8)
        if at + 16 + n > len(data):
            break
        at += 16 + n
        end = at
    records = read_pcap(data[:end]) if end > 24 else []
    return records[-1].t_s if records else 0.0


def _other_uav_figures(scenario, tracks: Path, skip: int) -> dict:
    """Least separation and obstacle clearance among the UAVs but ``skip`` (tracks.csv, 1 Hz)."""
    frame = scenario.frame()
    obstacles = static_obstacle_array(scenario, frame)
    by_t: dict[str, list[tuple[int, float, float]]] = {}
    with tracks.open() as fh:
        for row in csv.DictReader(fh):
            uid = int(row["uav"])
            if uid != skip and row["mode"] != "lost":
                x, y = frame.to_local(float(row["lon_deg"]), float(row["lat_deg"]))
                by_t.setdefault(row["t_s"], []).append((uid, float(x), float(y)))
    sep, clear = math.inf, math.inf
    for rows in by_t.values():
        p = np.array([(x, y) for _, x, y in rows])
        d = np.hypot(*(p[:, None, :] - p[None, :, :]).transpose(2, 0, 1))
        d[np.diag_indices(len(p))] = np.inf
        sep = min(sep, float(d.min()))
        if len(obstacles):
            c = np.hypot(
                p[:, None, 0] - obstacles[None, :, 0], p[:, None, 1] - obstacles[None, :, 1]
            )
            clear = min(clear, float((c - obstacles[None, :, 2]).min()))
    return {"min_separation_m": round(sep, 1), "min_clearance_m": round(clear, 1)}


def simulate_with_agent_killed(scenario_name: str = "kabul", kill_at_s: float = 60.0) -> dict:
    """``uastb simulate SCENARIO --remote-agents 1,2`` to its end, agent 2 killed at ~kill_at_s."""
    path = ROOT / "scenarios" / f"{scenario_name}.xml"
    scenario = load_scenario(path)

    async def run(d: Path) -> dict:
        server, _, accounts = await _server(scenario, d / "xmpp")
        async with server:
            agents = {uid: await _agent(path, server.port, uid, accounts) for uid in (1, 2)}
            out, capture = d / "out", d / "run.pcap"
            env = {**os.environ, "UASTB_XMPP_ACCOUNTS": str(accounts)}  # (a path, no secret)
            cmd = [sys.executable, "-m", "uastb.cli", "simulate", str(path), "--out", str(out)]
            cmd += ["--transport", "xmpp", "--xmpp-host", "127.0.0.1"]
            cmd += ["--xmpp-port", str(server.port), "--remote-agents", "1,2"]
            cmd += ["--capture", str(capture)]
            wall0 = time.monotonic()
            err = (d / "simulate.err").open("wb")
            sim = await asyncio.create_subprocess_exec(
                *cmd, env=env, stdout=subprocess.DEVNULL, stderr=err
            )
            killed_at = None
            try:
                while sim.returncode is None:
                    if killed_at is None and _sim_time_of_capture(capture) >= kill_at_s:
                        agents[2].kill()
                        killed_at = _sim_time_of_capture(capture)
                    try:
                        await asyncio.wait_for(sim.wait(), 0.2)
                    except TimeoutError:
                        pass
            finally:
                err.close()
                for p in [sim, *agents.values()]:
                    if p.returncode is None:
                        p.kill()
                    await p.wait()
            result = {
                "exit": sim.returncode,
                "wall_s": round(time.monotonic() - wall0, 1),
                "killed_at_sim_s": killed_at,
                "agent1_exit": agents[1].returncode,
                "stderr_tail": (d / "simulate.err").read_text()[-600:],
                "outputs": sorted(p.name for p in out.iterdir()) if out.exists() else [],
            }
            if (out / "metrics.json").exists():
                m = json.loads((out / "metrics.json").read_text())
                keys = (
                    "coverage_fraction",
                    "min_uav_separation_m",
                    "min_uav_separation_at",
                    "min_obstacle_clearance_m",
                    "min_obstacle_clearance_at",
                    "targets_found",
                    "formations_converged",
                    "formations",
                    "coverage_fraction_mission",
                    "formation_rms_error_m",
                    "formation_converge_s",
                    "mission_complete",
                    "sim_seconds",
                    "datagrams_sent",
                )
                result["metrics"] = {k: m.get(k) for k in keys}
                result["others"] = _other_uav_figures(scenario, out / "tracks.csv", skip=2)
                pcap = read_pcap(capture.read_bytes())
                agent_ips = {id_to_ip(stanag_id(1)), id_to_ip(stanag_id(2))}
                result["captured_from_uav1_uav2"] = sum(r.src_ip in agent_ips for r in pcap)
                result["captured"] = len(pcap)
            return result

    with tempfile.TemporaryDirectory(prefix="uastb-bench-agents-") as d:
        return asyncio.run(run(Path(d)))


def _stat(xs: list[float]) -> str:
    if not xs:
        return "n/a"
    return f"median {statistics.median(xs):.2f}, max {max(xs):.2f} (n={len(xs)})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=5)
    ap.add_argument("--figure", action="store_true", help="the simulate run with agent 2 killed")
    ap.add_argument("--scenario", default="kabul", help="scenario of --figure")
    args = ap.parse_args()
    r = bench_agent_kills(args.kills)
    print(f"agent restart → UAV flying in the mission again, wall s: {_stat(r['wall_s'])}")
    print(f"agent restart → UAV flying in the mission again, sim s:  {_stat(r['sim_s'])}")
    print(f"(crossing run to {r['sim_seconds']} s; agent 1 exit {r['agent1_exit']})")
    if args.figure:
        print(json.dumps(simulate_with_agent_killed(args.scenario), indent=2))


if __name__ == "__main__":
    main()

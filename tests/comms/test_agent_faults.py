"""Agents may die: ``kill -9`` of a ``uastb agent`` process under a running mission, its restart,
and a second agent for a UAV that has one — real processes against a real Prosody."""

from __future__ import annotations

import asyncio
import json
import secrets
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from xmpp_support import require_prosody

from uastb.comms.prosody import ManagedProsody
from uastb.comms.remote import agent_argv
from uastb.domain.messages import FlightMode
from uastb.runtime import ExternalXmpp, run_mission, write_accounts_file
from uastb.scenario.loader import load_scenario
from uastb.sim.metrics import MetricsCollector
from uastb.stanag.adapters import stanag_id
from uastb.stanag.pcap import id_to_ip, read_pcap

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "crossing.xml"
MISSION_MODES = {FlightMode.SEARCH, FlightMode.TRANSIT, FlightMode.LOITER, FlightMode.AVOID}


async def _agent(port: int, uid: int, accounts: Path) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        *agent_argv(str(SCENARIO), uid, port, idle_timeout_s=30, accounts_file=str(accounts)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def test_a_killed_agent_is_a_lost_uav_and_its_restart_rejoins(tmp_path):
    """Agent 2 is killed (SIGKILL) at t = 20 s: the run flies on, the GCS marks UAV 2 lost; a
    restarted agent 2 rejoins from the simulator's state and flies its search again; a second
    agent 1 is refused with one line; the capture holds what the agent processes sent."""
    require_prosody()
    scenario = load_scenario(SCENARIO)
    capture = tmp_path / "run.pcap"
    accounts = tmp_path / "accounts"  # per-entity passwords for the agent processes, 0600
    seen: dict = {}
    procs: dict[str, asyncio.subprocess.Process] = {}

    async def hook(sim, _info) -> None:
        t, links, gcs, w = sim.t_s, sim.links, sim.gcs, sim.world
        others = seen.setdefault("others", MetricsCollector(sim.uav_ids))
        mask = w.active_obstacle_mask()
        ids = [i for i, on in zip(w.obstacle_ids, mask, strict=True) if on]
        others.observe(
            t, w.positions(), w.uav.alive & (np.array(sim.uav_ids) != 2), w.obstacles[mask], ids
        )
        if "killed_s" not in seen and t >= 20.0:
            procs["agent2"].kill()  # SIGKILL: no goodbye
            seen["killed_s"] = t
        elif "killed_s" in seen and 2 in gcs.lost and "restart_s" not in seen:
            seen["lost_s"] = t
            procs["agent2b"] = await _agent(port, 2, accounts)
            seen["restart_s"], seen["restart_wall"] = t, time.monotonic()
        elif "restart_s" in seen and "flying_s" not in seen:
            if 2 in links.agents and sim.remote[2].mode in MISSION_MODES and 2 not in gcs.lost:
                seen["flying_s"], seen["flying_wall"] = t, time.monotonic()
                procs["second1"] = await _agent(port, 1, accounts)  # UAV 1 has its agent
        if "killed_s" in seen and "restart_s" not in seen:
            seen.setdefault("modes", set()).add(sim.remote[2].mode)

    async def scenario_run():
        nonlocal port
        async with ManagedProsody(tmp_path / "xmpp") as server:
            port = server.port
            names = [f"uav{u.id}" for u in scenario.uavs] + ["gcs", "env"]
            passwords = {n: secrets.token_urlsafe(16) for n in names}  # one each
            await server.register_many(passwords)
            write_accounts_file(accounts, passwords)
            procs["agent1"] = await _agent(port, 1, accounts)
            procs["agent2"] = await _agent(port, 2, accounts)
            try:
                sim, summary, _ = await asyncio.wait_for(
                    run_mission(
                        scenario,
                        transport="xmpp",
                        until_s=240.0,
                        remote_agents={1, 2},
                        capture=capture,
                        external=ExternalXmpp("127.0.0.1", port, server.domain, passwords),
                        tick_hook=hook,
                    ),
                    240,
                )
                # an agent whose stop tick was lost stops after its 30 s idle timeout: wait
                # past that (a loaded CI machine lost it once, and 30 s raced the timeout)
                outs = {
                    name: await asyncio.wait_for(p.communicate(), 60) for name, p in procs.items()
                }
            finally:
                for p in procs.values():
                    if p.returncode is None:
                        p.kill()
                        await p.wait()
            return sim, summary.metrics, outs

    port = 0
    sim, m, outs = asyncio.run(scenario_run())
    codes = {name: p.returncode for name, p in procs.items()}
    assert m["sim_seconds"] == pytest.approx(240.0)  # the run went on to its end
    # the GCS marked UAV 2 lost ~ its lost-link time (10 s) after its last report
    assert 10.0 <= seen["lost_s"] - seen["killed_s"] <= 12.0
    assert seen["modes"] >= {FlightMode.LOST}
    events = [e for _, e in sim.events]
    assert "UAV 2: its agent process stopped answering" in events
    assert "UAV 2: a new agent process joined" in events
    # the restarted agent flies its search again (the GCS gave it the rest of its tour)
    assert "flying_s" in seen, seen
    assert seen["flying_wall"] - seen["restart_wall"] < 20.0
    assert codes["agent1"] == 0 and codes["agent2b"] == 0, codes
    assert codes["agent2"] == -9
    stats = json.loads(outs["agent2b"][0].decode().strip().splitlines()[-1])
    assert stats["joins"] == 1 and stats["ticks"] > 100
    # a second agent for UAV 1 is refused with one line and a non-zero status; agent 1 flew on
    assert codes["second1"] == 3
    err = outs["second1"][1].decode().strip().splitlines()
    assert err == ["uastb: UAV 1 already has an agent; this one is not needed"]
    first1 = json.loads(outs["agent1"][0].decode().strip().splitlines()[-1])
    assert first1["ticks"] >= 950 and first1["joins"] == 1  # every tick of 240 s at dt 0.25
    # the other UAVs kept their bounds (UAV 2 flew blind, its failsafe orbit, while it was down)
    others = seen["others"]
    assert others.min_clearance_m >= 0.0, (others.min_clearance_at, m["min_obstacle_clearance_at"])
    assert others.min_separation_m >= 100.0, others.min_separation_at
    # the capture holds datagrams the agent processes sent (acks, #21, target reports …)
    sources = {r.src_ip for r in read_pcap(capture.read_bytes())}
    assert {id_to_ip(stanag_id(1)), id_to_ip(stanag_id(2))} <= sources

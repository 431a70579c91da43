"""A mission with two UAV agents in their own processes (``uastb agent``) against the same
Prosody, while the environment, the GCS and the other agents run in the simulator."""

from __future__ import annotations

import asyncio
import json
import os
import secrets
import subprocess
from pathlib import Path

import pytest

from uastb.comms.prosody import ManagedProsody, prosody_available
from uastb.comms.remote import agent_argv
from uastb.runtime import ExternalXmpp, run_mission, write_accounts_file
from uastb.scenario.loader import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "crossing.xml"


def test_two_agents_in_separate_processes(tmp_path):
    if not prosody_available():
        if os.environ.get("CI"):
            pytest.fail("Prosody is not installed; CI must install it", pytrace=False)
        pytest.skip("Prosody is not installed")
    scenario = load_scenario(SCENARIO)

    async def scenario_run():
        async with ManagedProsody(tmp_path / "xmpp") as server:
            names = [f"uav{u.id}" for u in scenario.uavs] + ["gcs", "env"]
            passwords = {n: secrets.token_urlsafe(16) for n in names}  # one each
            await server.register_many(passwords)
            accounts = write_accounts_file(tmp_path / "accounts", passwords)
            procs = [
                await asyncio.create_subprocess_exec(
                    *agent_argv(
                        str(SCENARIO),
                        uid,
                        server.port,
                        idle_timeout_s=30,
                        accounts_file=str(accounts),
                    ),
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                )
                for uid in (1, 2)
            ]
            try:
                sim, summary, _ = await asyncio.wait_for(
                    run_mission(
                        scenario,
                        transport="xmpp",
                        until_s=150.0,
                        remote_agents={1, 2},
                        external=ExternalXmpp("127.0.0.1", server.port, server.domain, passwords),
                    ),
                    240,
                )
                # past the agents' 30 s idle timeout, in case a stop tick was lost
                outs = [await asyncio.wait_for(p.communicate(), 60) for p in procs]
            finally:
                for p in procs:
                    if p.returncode is None:
                        p.kill()
                        await p.wait()
            return sim, summary.metrics, outs, [p.returncode for p in procs]

    sim, m, outs, codes = asyncio.run(scenario_run())
    assert codes == [0, 0], [o[1].decode()[-500:] for o in outs]
    stats = [json.loads(o[0].decode().strip().splitlines()[-1]) for o in outs]
    assert all(s["ticks"] >= 590 and s["malformed"] == 0 for s in stats)  # 150 s at dt 0.25
    assert m["sim_seconds"] == pytest.approx(150.0)
    assert m["min_obstacle_clearance_m"] >= 0.0 and m["min_uav_separation_m"] >= 100.0
    # the remote UAVs really flew their search tours: they moved and reported their modes
    rows = [r for r in sim.tracks.rows if r[1] in (1, 2)]
    assert {r[6] for r in rows} >= {"search"}
    start = {r[1]: r[2:4] for r in rows if r[0] == rows[0][0]}
    end = {r[1]: r[2:4] for r in rows if r[0] == rows[-1][0]}
    assert all(abs(end[u][0] - start[u][0]) + abs(end[u][1] - start[u][1]) > 1000 for u in (1, 2))
    assert sim.gcs.in_control.get(1) and sim.gcs.in_control.get(2)  # #21 came from the processes

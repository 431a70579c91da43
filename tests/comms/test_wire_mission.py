"""Missions over the real data link: STANAG datagrams through the in-process bus and a real
Prosody, lockstep determinism across transports, pcap capture, and a server crash mid-run."""

from __future__ import annotations

import asyncio
import json
import os
from pathlib import Path

import pytest

from uastb.cli import main
from uastb.comms.prosody import prosody_available
from uastb.domain.messages import FlightMode, StateReport
from uastb.runtime import run_mission
from uastb.scenario.loader import load_scenario
from uastb.stanag.pcap import read_pcap
from uastb.stanag.wrapper import decode_datagram

XDIST_SPREAD = True  # independent whole-mission tests (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[2]
KABUL = load_scenario(ROOT / "scenarios" / "kabul.xml")
CROSSING = load_scenario(ROOT / "scenarios" / "crossing.xml")


def require_prosody() -> None:
    """Skip without Prosody, except under CI (env CI set), where CI must have installed it."""
    if prosody_available():
        return
    if os.environ.get("CI"):
        pytest.fail("Prosody is not installed; CI must install it", pytrace=False)
    pytest.skip("Prosody is not installed (apt-get install prosody)")


def _run(scenario, **kw):
    sim, summary, info = asyncio.run(asyncio.wait_for(run_mission(scenario, **kw), 600))
    return sim, summary.metrics, info


def test_same_tracks_over_xmpp_as_over_the_in_process_bus():
    require_prosody()
    sim_bus, m_bus, _ = _run(CROSSING, transport="inproc", until_s=150.0)
    sim_x, m_x, info = _run(CROSSING, transport="xmpp", until_s=150.0)
    assert info["managed"] and m_x["datagrams_lost"] == 0 and m_x["datagrams_malformed"] == 0
    assert m_x["datagrams_sent"] == m_bus["datagrams_sent"] > 1000
    assert sim_x.tracks.rows == sim_bus.tracks.rows  # lockstep: the transport changes nothing


def test_kabul_over_xmpp_meets_the_in_process_figures():
    """Tolerance: the same thresholds as the in-memory run (issue 2); the wire quantises
    positions to ~1 cm, speeds to 0.05 m/s and headings to 1e-4 rad, so values differ slightly."""
    require_prosody()
    _, m, _ = _run(KABUL, transport="xmpp")
    assert m["mission_complete"] and m["datagrams_lost"] == 0
    assert m["coverage_fraction"] >= 0.98
    assert m["min_obstacle_clearance_m"] >= 0.0
    assert m["min_uav_separation_m"] >= 100.0
    assert m["targets_found"] == m["targets_total"]
    assert m["formations_converged"] == "2/2"
    assert m["formation_rms_error_m"] <= 15.0


def test_capture_holds_every_datagram_and_decodes(tmp_path, capsys):
    pcap = tmp_path / "run.pcap"
    _, m, _ = _run(CROSSING, transport="inproc", until_s=40.0, capture=pcap)
    records = read_pcap(pcap.read_bytes())
    assert len(records) == m["datagrams_sent"]
    numbers = {env.number for r in records for env in decode_datagram(r.datagram)}
    assert {4000, 3002, 50009, 800, 802, 50008} <= numbers
    assert all(r.src_ip.startswith("1.0.") for r in records)
    assert main(["stanag", "decode", str(pcap)]) == 0
    lines = capsys.readouterr().out.splitlines()
    first = json.loads(lines[0])
    assert first["message"] in (4000, 3002) and "latitude_rad" in json.dumps(lines[:2])


def test_prosody_killed_and_restarted_mid_mission():
    require_prosody()
    state = {"killed": False, "restarted_at": None}

    async def fault(sim, info):
        server = info["prosody"]
        loop = asyncio.get_running_loop()
        if not state["killed"] and sim.t_s >= 40.0:
            state["killed"] = True
            await server.kill()
            await asyncio.sleep(0.3)  # the clients notice the dead server
        elif state["killed"] and state["restarted_at"] is None and sim.t_s >= 45.0:
            await server.start()  # 5 s of mission time flew without a server
            state["restarted_at"] = sim.t_s
            back = loop.time()
            transports = sim.links.transports.values()
            while not all(t.online for t in transports) and loop.time() - back < 5.0:
                await asyncio.sleep(0.02)
            state["reconnect_s"] = loop.time() - back

    sim, m, _ = _run(CROSSING, transport="xmpp", until_s=120.0, tick_hook=fault)
    assert state["killed"] and sim.t_s == pytest.approx(120.0)
    assert state["reconnect_s"] <= 2.0  # every entity back within 2 s of the server's return
    assert m["reconnects"] >= len(CROSSING.uavs) + 2  # every UAV, the GCS and the environment
    assert m["datagrams_lost"] > 0  # what was in flight during the outage counts as lost
    # after the restart the data link works again: fresh states keep arriving at the GCS
    last = max(s.t_s for s in sim.gcs.states.values())
    assert last > state["restarted_at"] + 60.0


def test_garbage_on_the_wire_is_dropped_counted_and_the_run_goes_on(caplog):
    sent = {"done": False}

    async def inject(sim, info):
        if not sent["done"] and sim.t_s >= 5.0:
            sent["done"] = True
            links = sim.links
            env = links.transports[0xFFFF]
            env.send("uav1", b"\xff\xff\x00\x05not a stanag message")
            env.send("uav1", b"\x00")
            links.in_flight += 2

    with caplog.at_level("WARNING"):
        sim, m, _ = _run(CROSSING, transport="inproc", until_s=20.0, tick_hook=inject)
    assert m["datagrams_malformed"] == 2 and sim.t_s == pytest.approx(20.0)
    assert sum("malformed" in r.message for r in caplog.records) == 1  # logged once per sender
    assert isinstance(sim.agents[0].neighbours.get(2, (0, None))[1], StateReport | None)
    assert sim.agents[0].mode is not FlightMode.LOST

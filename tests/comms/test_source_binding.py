"""Source binding: a datagram whose claimed STANAG source is not its sender's account is dropped,
counted per sender and logged once — a UAV's account writing the GCS's ID commands nothing."""

from __future__ import annotations

import asyncio
import logging
from pathlib import Path

import pytest
from xmpp_support import require_prosody

from uastb.comms.wire import entity_name, source_bound
from uastb.domain.messages import ENV_ID, GCS_ID, FlightMode, LoiterCommand, StateReport
from uastb.runtime import run_mission
from uastb.scenario.loader import load_scenario

CROSSING = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "crossing.xml")


def _report(uid: int) -> StateReport:
    return StateReport(uid, 1.0, 0.0, 0.0, 0.0, 30.0, 0.0, FlightMode.SEARCH)


def test_each_id_belongs_to_its_own_account_and_env_relays_only_vehicle_states():
    loiter = LoiterCommand(1.0, (0.0, 0.0), 500.0, 1, None)
    assert source_bound("gcs", GCS_ID, loiter, set())
    assert source_bound("uav2", 2, _report(2), set())
    assert source_bound("cucs3", 0x1000 + 3, loiter, set()) == (entity_name(0x1000 + 3) == "cucs3")
    assert not source_bound("uav2", GCS_ID, loiter, set())  # the reviewers' forgery
    assert not source_bound("uav2", 1, _report(1), set())  # another UAV's state
    assert not source_bound("cucs1", GCS_ID, loiter, set())
    assert not source_bound("gcs", ENV_ID, loiter, set())
    # the simulator's env relays the states of UAVs whose agents run elsewhere, nothing else
    assert source_bound("env", 2, _report(2), {2})
    assert not source_bound("env", 3, _report(3), {2})
    assert not source_bound("env", 2, loiter, {2})
    assert not source_bound("env", GCS_ID, loiter, {2})


@pytest.mark.parametrize("transport", ["inproc", "xmpp"])
def test_a_forged_gcs_command_from_a_uav_account_changes_nothing(transport, caplog):
    if transport == "xmpp":
        require_prosody()
    seen: dict = {}

    async def hook(sim, _info):
        links, t = sim.links, sim.t_s
        uav1 = sim.agents[sim.uav_ids.index(1)]
        if "forged" not in seen and t >= 10.0:
            seen["forged"] = uav1.mode
            centre = (float(sim.world.uav.x_m[0]), float(sim.world.uav.y_m[0]))
            for _ in range(3):  # written by uav2's own account, claiming the GCS's ID
                forged = links.adapter.encode(GCS_ID, 1, LoiterCommand(t, centre, 600.0, 1, None))
                links.transports[2].send("uav1", forged)
        if "forged" in seen and "after_forged" not in seen and t >= 15.0:
            seen["after_forged"] = uav1.mode
            centre = (float(sim.world.uav.x_m[0]), float(sim.world.uav.y_m[0]))
            links.send(t, GCS_ID, 1, LoiterCommand(t, centre, 600.0, 1, None))  # the real GCS
        if "after_forged" in seen and t >= 22.0:
            seen.setdefault("after_real", uav1.mode)

    with caplog.at_level(logging.WARNING, logger="uastb.comms.wire"):
        sim, summary, _ = asyncio.run(
            asyncio.wait_for(
                run_mission(CROSSING, transport=transport, until_s=25.0, tick_hook=hook), 300
            )
        )
    assert seen["forged"] is not FlightMode.LOITER
    assert seen["after_forged"] is not FlightMode.LOITER  # the forgery was not obeyed
    assert seen["after_real"] is FlightMode.LOITER  # the same command from the GCS is
    assert sim.links.forged == {"uav2": 3}
    assert summary.metrics["datagrams_forged"] == 3
    warnings = [r for r in caplog.records if "claiming to be gcs" in r.getMessage()]
    assert len(warnings) == 1 and "uav2" in warnings[0].getMessage()

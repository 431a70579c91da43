"""WireMission from a checkpoint: over the in-process bus the restored mission, rebound to new
transports, flies on exactly as the uninterrupted one."""

from pathlib import Path

import pytest

from bounded import bounded
from uastb.runtime import WireMission
from uastb.scenario.loader import load_scenario
from uastb.sim import checkpoint

ROOT = Path(__file__).resolve().parents[1]
KABUL = load_scenario(ROOT / "scenarios" / "kabul.xml")
STATIONS = {101: (4, False), 102: (4, False)}


async def _fly(mission: WireMission, until_s: float) -> None:
    while mission.sim.t_s < until_s - 1e-9:
        await mission.tick()


@bounded(60)
async def test_a_wire_mission_resumes_exactly_from_its_checkpoint():
    async with WireMission(KABUL, seed=3, stations=STATIONS) as whole:
        await _fly(whole, 60.0)
        blob = whole.checkpoint()
        await _fly(whole, 100.0)
        rows_a = list(whole.sim.tracks.rows)
        sent_a = whole.links.sent_datagrams
    async with WireMission(KABUL, checkpoint=checkpoint.loads(blob)) as resumed:
        assert resumed.sim.t_s == pytest.approx(60.0)
        assert sorted(resumed.transports) == sorted(whole.transports)
        await _fly(resumed, 100.0)
        assert resumed.sim.tracks.rows == rows_a
        assert resumed.links.sent_datagrams == sent_a
        assert resumed.sim.controllers == whole.sim.controllers

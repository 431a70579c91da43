"""Control handoff over the data link: STANAG #1/#21 authorisation, LOI-gated commands answered
by #17000, override, release/hand-over, and two stations racing for the same UAV — with the
GCS flying the mission meanwhile."""

from __future__ import annotations

import asyncio
import os
from pathlib import Path

import pytest

from uastb.comms.prosody import prosody_available
from uastb.domain.messages import (
    GCS_ID,
    STATION_BASE,
    AuthorisationRequest,
    AuthorisationResponse,
    CommandAck,
    LoiterCommand,
)
from uastb.runtime import run_mission
from uastb.scenario.loader import load_scenario

ROOT = Path(__file__).resolve().parents[2]
CROSSING = load_scenario(ROOT / "scenarios" / "crossing.xml")
OPERATOR, RIVAL, INSTRUCTOR = STATION_BASE + 1, STATION_BASE + 2, STATION_BASE + 3
STATIONS = {OPERATOR: (4, False), RIVAL: (4, False), INSTRUCTOR: (5, True)}
REQUEST, OVERRIDE, RELEASE = 1, 2, 0


def _script(steps):
    """A tick hook that sends each (time, station, dest, message) once its time has come."""
    pending = list(steps)

    async def hook(sim, _info):
        while pending and sim.t_s >= pending[0][0]:
            _, station, dest, msg = pending.pop(0)
            sim.links.send(sim.t_s, station, dest, msg)

    return hook


def _responses(sim, station, kind):
    return [m for _, _, m in sim.inboxes.get(station, []) if isinstance(m, kind)]


@pytest.mark.parametrize("transport", ["inproc", "xmpp"])
def test_handoff_sequence(transport):
    if transport == "xmpp" and not prosody_available():
        if os.environ.get("CI"):
            pytest.fail("Prosody is not installed; CI must install it", pytrace=False)
        pytest.skip("Prosody is not installed")
    loiter = LoiterCommand(0.0, (0.0, 0.0), 400.0, 1, None)
    steps = [
        (2.0, OPERATOR, 1, AuthorisationRequest(2.0, 1, 0, 4, REQUEST)),  # GCS holds UAV 1
        (3.0, OPERATOR, 1, loiter),  # no LOI: must be refused and change nothing
        (4.0, GCS_ID, 1, AuthorisationRequest(4.0, 1, 0, 0, RELEASE)),  # GCS lets go
        (5.0, OPERATOR, 1, AuthorisationRequest(5.0, 1, 0, 4, REQUEST)),  # now granted
        (6.0, RIVAL, 1, AuthorisationRequest(6.0, 1, 0, 4, OVERRIDE)),  # no override right
        (7.0, INSTRUCTOR, 1, AuthorisationRequest(7.0, 1, 0, 5, OVERRIDE)),  # takes it
        (8.0, OPERATOR, 1, loiter),  # lost control: refused again
        (9.0, OPERATOR, 2, AuthorisationRequest(9.0, 2, 0, 5, REQUEST)),  # LOI 5 not authorised
    ]
    sim, _, _ = asyncio.run(
        asyncio.wait_for(
            run_mission(
                CROSSING,
                transport=transport,
                until_s=12.0,
                tick_hook=_script(steps),
                stations=STATIONS,
            ),
            120,
        )
    )
    op = _responses(sim, OPERATOR, AuthorisationResponse)
    assert [(r.vehicle_id, r.in_control) for r in op] == [
        (1, False),
        (1, True),
        (1, False),
        (2, False),
    ]
    assert op[1].loi_granted == 4 and op[3].loi_authorised == 4
    acks = _responses(sim, OPERATOR, CommandAck)
    assert [(a.original_type, a.result) for a in acks] == [(800, 2), (800, 2)]  # not authorised
    rival = _responses(sim, RIVAL, AuthorisationResponse)
    assert [r.in_control for r in rival] == [False]
    inst = _responses(sim, INSTRUCTOR, AuthorisationResponse)
    assert [(r.in_control, r.loi_granted) for r in inst] == [(True, 5)]
    agent = sim.agents[0]
    assert agent.authority.holder(1) == INSTRUCTOR
    assert [r[1:3] for r in agent.rejected] == [(OPERATOR, 800), (OPERATOR, 800)]
    assert agent.mode.value == "search"  # the refused loiter commands changed nothing
    assert sim.gcs.in_control[1] is False and sim.gcs.in_control[2] is True


def test_two_stations_racing_for_the_same_uav():
    steps = [
        (2.0, GCS_ID, 3, AuthorisationRequest(2.0, 3, 0, 0, RELEASE)),
        (3.0, RIVAL, 3, AuthorisationRequest(3.0, 3, 0, 4, REQUEST)),  # same tick,
        (3.0, OPERATOR, 3, AuthorisationRequest(3.0, 3, 0, 4, REQUEST)),  # both ask
    ]
    sim, _, _ = asyncio.run(
        asyncio.wait_for(
            run_mission(
                CROSSING,
                transport="inproc",
                until_s=6.0,
                tick_hook=_script(steps),
                stations=STATIONS,
            ),
            60,
        )
    )
    rival = _responses(sim, RIVAL, AuthorisationResponse)
    op = _responses(sim, OPERATOR, AuthorisationResponse)
    assert [r.in_control for r in rival] == [True] and [r.in_control for r in op] == [False]
    assert sim.agents[2].authority.holder(3) == RIVAL


def test_gcs_commands_are_acknowledged():
    sim, _, _ = asyncio.run(
        asyncio.wait_for(run_mission(CROSSING, transport="inproc", until_s=3.0), 60)
    )
    assert all(sim.gcs.in_control.get(u.id) for u in CROSSING.uavs)
    assert {(a.original_type, a.result) for _, a in sim.gcs.acks} == {(800, 0)}

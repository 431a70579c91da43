"""Operators' control stations: who in a session's seats holds which UAV, in STANAG terms.

Each trainee who takes a vehicle- or sensor-operator seat gets a control station (CUCS) of their
own on the session's data link (``STATION_BASE + k``, authorised for LOI 4, no override). The
seat decides who *should* hold each (UAV, station) — the seat's operator, or the GCS when the
seat is empty — and ``reconcile`` moves control there over the data link: the present holder
sends a #1 RELEASE, the new one a #1 REQUEST, and the UAV's VSM answers each with a #21 (the
authority of uastb.sim.authority decides). So a handoff between operators is a STANAG handoff:
the previous holder's station is told it lost the UAV, commands from it are refused from then on.

The desk runs on the simulation loop; ``sim.controllers`` (filled from the #21 answers that
arrive) is what it reads back.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field

from uastb.domain.loi import Loi
from uastb.domain.messages import GCS_ID, STATION_BASE, AuthorisationRequest
from uastb.sim.authority import REQUIRED_LOI, VEHICLE_STATION, StationMode

VEHICLE_SEAT, SENSOR_SEAT = "vehicle_operator", "sensor_operator"
SEATS: dict[str, tuple[int, Loi]] = {
    VEHICLE_SEAT: (VEHICLE_STATION, Loi.VEHICLE),  # the air vehicle at LOI 4
    SENSOR_SEAT: (1, Loi.PAYLOAD),  # its payload station at LOI 3
}
GCS_NAME = "gcs"


class ControlError(RuntimeError):
    """Control could not be moved (no answer in time, a denial, no station left)."""


def slot_of(command: type) -> int:
    """The controlled station (0 vehicle, 1 payload) a command of this type acts on."""
    return REQUIRED_LOI.get(command, (VEHICLE_STATION, Loi.VEHICLE))[0]


@dataclass
class ControlDesk:
    """Stations of a session's operators and the moves of control between them."""

    uav_ids: tuple[int, ...]
    pool_size: int
    stations: dict[str, int] = field(default_factory=dict)  # user → own station id
    results: dict[tuple[int, int], str] = field(default_factory=dict)  # last move per slot
    _busy: set[tuple[int, int]] = field(default_factory=set)

    @classmethod
    def for_uavs(cls, uav_ids: tuple[int, ...]) -> ControlDesk:
        """Enough stations for every seat to change hands a few times (≤ 254 in all)."""
        return cls(tuple(uav_ids), min(254, 2 * len(uav_ids) + 6))

    def authorised(self) -> dict[int, tuple[int, bool]]:
        """The stations the UAVs' VSMs know: id → (highest LOI, may override)."""
        return {STATION_BASE + k: (int(Loi.VEHICLE), False) for k in range(1, self.pool_size + 1)}

    def station_of(self, user: str) -> int:
        """The user's own station (allocated on first use, kept for the session)."""
        sid = self.stations.get(user)
        if sid is None:
            if len(self.stations) >= self.pool_size:
                raise ControlError("no control station left in this session")
            sid = STATION_BASE + len(self.stations) + 1
            self.stations[user] = sid
        return sid

    def names(self) -> dict[int, str]:
        return {GCS_ID: GCS_NAME} | {sid: user for user, sid in self.stations.items()}

    def desired(self, positions: dict[str, str]) -> dict[tuple[int, int], int]:
        """(UAV, station) → the station that should hold it: the seat's operator, else the GCS."""
        want = {}
        for uid in self.uav_ids:
            for seat, (station, _loi) in SEATS.items():
                user = positions.get(f"{seat}:{uid}")
                want[(uid, station)] = self.station_of(user) if user else GCS_ID
        return want

    def pending(self, sim, positions: dict[str, str]) -> dict[tuple[int, int], int]:
        """Slots whose holder is not yet the desired one."""
        return {k: v for k, v in self.desired(positions).items() if sim.controllers.get(k) != v}

    async def reconcile(self, sim, positions: dict[str, str], timeout_s: float) -> dict:
        """Move every slot whose holder differs to its desired station; results per slot."""
        todo = {k: v for k, v in self.pending(sim, positions).items() if k not in self._busy}
        outcomes = await asyncio.gather(
            *(self._move(sim, key, want, timeout_s) for key, want in todo.items())
        )
        return dict(zip(todo, outcomes, strict=True))

    async def _move(self, sim, key: tuple[int, int], want: int, timeout_s: float) -> str:
        self._busy.add(key)
        result = "not tried"
        try:
            # a denial can come from a holder not known here yet (the GCS's first request, in
            # flight when a session starts): its grant arrives with the denial, so try again
            for _attempt in range(3):
                try:
                    result = await self._release_then_request(sim, key, want, timeout_s)
                    break
                except ControlError as exc:
                    result = str(exc)
                    await asyncio.sleep(0.05)
        finally:
            self._busy.discard(key)
        self.results[key] = result
        return result

    async def _release_then_request(self, sim, key, want: int, timeout_s: float) -> str:
        uid, station = key
        loi = int(Loi.VEHICLE if station == VEHICLE_STATION else Loi.PAYLOAD)
        have = sim.controllers.get(key)
        if have is not None and have != want:
            sent = sim.t_s
            sim.links.send(sent, have, uid, AuthorisationRequest(sent, uid, station, loi, 0))
            await _until(lambda: sim.controllers.get(key) != have, timeout_s, "release", uid)
        sent = sim.t_s
        req = AuthorisationRequest(sent, uid, station, loi, int(StationMode.REQUEST))
        sim.links.send(sent, want, uid, req)

        def answered() -> bool:
            if sim.controllers.get(key) == want:
                return True
            reply = sim.control_replies.get((want, uid, station))
            if reply is not None and reply[0] >= sent and not reply[1].in_control:
                raise ControlError(f"UAV {uid} denied station {want} control of station {station}")
            return False

        await _until(answered, timeout_s, "request", uid)
        return "granted"


async def _until(pred, timeout_s: float, what: str, uid: int) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise ControlError(f"UAV {uid} did not answer the {what} in {timeout_s:g} s")
        await asyncio.sleep(0.02)

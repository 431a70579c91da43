"""Control authority of a VSM: who holds which station of a UAV, at which level of interoperability.

STANAG 4586 authorisation semantics (reference §5; the #1 CUCS Authorisation Request / #21 VSM
Authorisation Response exchange), as an explicit state machine with no I/O:

- a UAV's stations are the air vehicle itself (station 0) and its payload stations (1, 2, …);
- LOI 2 is monitoring and may be granted to many stations; LOI 3 (payload control) and LOI 4/5
  (vehicle control) are exclusive: at most one control station holds a station at a time;
- a request (mode REQUEST) is granted only when the station is authorised for that LOI and nobody
  else holds the station; an OVERRIDE by a station with the override privilege takes the station
  from its holder, who is told it lost it; RELEASE frees the station (only its holder may);
  ``handoff`` moves it from the holder to another authorised station in one step;
- a command is accepted only from a station holding the LOI its type needs (``REQUIRED_LOI``,
  keyed by the domain command type); everything else is rejected with a reason (a #17000 "not
  authorised").

Requests are processed one at a time in arrival order, so two stations racing for the same UAV
get one grant and one denial.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from uastb.domain.loi import Loi
from uastb.domain.messages import (
    FormationCommand,
    LoiterCommand,
    LostLinkCommand,
    ModeCommand,
    PayloadCommand,
    SearchCommand,
    SensorCommand,
    SteeringCommand,
)

VEHICLE_STATION = 0
"""Controlled Station 0 is the air vehicle; payload stations are numbered from 1."""


class StationMode(enum.IntEnum):
    """#1 Controlled Station Mode (reference §4 #1 field 10)."""

    RELEASE = 0
    REQUEST = 1
    OVERRIDE = 2


REQUIRED_LOI: dict[type, tuple[int, Loi]] = {
    # command type → (station it acts on: 0 vehicle, 1 payload; the LOI it needs)
    SearchCommand: (VEHICLE_STATION, Loi.VEHICLE),  # a mission upload
    LoiterCommand: (VEHICLE_STATION, Loi.VEHICLE),  # a mission upload (loiter waypoint)
    LostLinkCommand: (VEHICLE_STATION, Loi.VEHICLE),  # its lost-link configuration
    FormationCommand: (VEHICLE_STATION, Loi.VEHICLE),  # route and slots
    SteeringCommand: (VEHICLE_STATION, Loi.VEHICLE),
    ModeCommand: (VEHICLE_STATION, Loi.VEHICLE),  # flight path control mode
    PayloadCommand: (1, Loi.PAYLOAD),  # payload steering
    SensorCommand: (1, Loi.PAYLOAD),  # EO/IR sensor selection
}
"""The commands a VSM gates; any other message needs no LOI."""


class AuthorityError(ValueError):
    """An impossible use of the authority table (unknown vehicle or station)."""


@dataclass(frozen=True)
class Decision:
    """Outcome of a request or a command check; ``revoked`` names a station that lost control."""

    granted: bool
    station_id: int
    vehicle_id: int
    station: int
    loi_granted: int
    loi_authorised: int
    reason: str = ""
    revoked: int | None = None


@dataclass
class _Holding:
    holder: int | None = None
    loi: int = 0
    monitors: set[int] = field(default_factory=set)


class AuthorityTable:
    """Who controls what, for a set of vehicles; pure and deterministic."""

    def __init__(
        self,
        vehicles: dict[int, int],
        authorised: dict[int, int],
        override: set[int] | frozenset[int] = frozenset(),
    ) -> None:
        """``vehicles``: vehicle id → number of payload stations; ``authorised``: control
        station id → the highest LOI it may hold; ``override``: stations that may override."""
        self._auth = dict(authorised)
        self._override = set(override)
        self._held: dict[tuple[int, int], _Holding] = {}
        for vid, payloads in vehicles.items():
            for st in range(payloads + 1):
                self._held[(vid, st)] = _Holding()

    # -- queries -------------------------------------------------------------------------------
    def holder(self, vehicle_id: int, station: int = VEHICLE_STATION) -> int | None:
        return self._slot(vehicle_id, station).holder

    def held_by(self, station_id: int) -> list[tuple[int, int]]:
        """(vehicle, station) pairs the control station holds."""
        return [k for k, h in self._held.items() if h.holder == station_id]

    def authorised_loi(self, station_id: int) -> int:
        return self._auth.get(station_id, 0)

    def _slot(self, vehicle_id: int, station: int) -> _Holding:
        try:
            return self._held[(vehicle_id, station)]
        except KeyError:
            raise AuthorityError(f"no station {station} on vehicle {vehicle_id}") from None

    # -- #1 requests ---------------------------------------------------------------------------
    def request(
        self, station_id: int, vehicle_id: int, station: int, loi: int, mode: StationMode
    ) -> Decision:
        """Process one #1 CUCS Authorisation Request; the result is the #21 to send back."""
        slot = self._slot(vehicle_id, station)
        auth = self.authorised_loi(station_id)

        def answer(granted: bool, reason: str = "", revoked: int | None = None) -> Decision:
            now = slot.loi if slot.holder == station_id else (Loi.MONITOR if granted else 0)
            return Decision(
                granted, station_id, vehicle_id, station, int(now), auth, reason, revoked
            )

        if mode is StationMode.RELEASE:
            slot.monitors.discard(station_id)
            if slot.holder != station_id:
                return answer(False, "not the holder")
            slot.holder, slot.loi = None, 0
            return Decision(True, station_id, vehicle_id, station, 0, auth, "released")
        if loi > auth:
            return answer(False, f"station {station_id} is not authorised for LOI {loi}")
        if loi <= Loi.MONITOR:
            slot.monitors.add(station_id)
            return answer(True, "monitoring")
        needed = Loi.PAYLOAD if station != VEHICLE_STATION else Loi.VEHICLE
        if loi < needed:
            return answer(False, f"station {station} needs LOI {int(needed)}")
        if slot.holder in (None, station_id):
            slot.holder, slot.loi = station_id, loi
            return answer(True)
        if mode is StationMode.OVERRIDE and station_id in self._override:
            previous = slot.holder
            slot.holder, slot.loi = station_id, loi
            return answer(True, f"override: taken from station {previous}", previous)
        why = "override not permitted" if mode is StationMode.OVERRIDE else "held"
        return answer(False, f"{why}: station {station} is held by station {slot.holder}")

    def handoff(self, from_id: int, to_id: int, vehicle_id: int, station: int) -> Decision:
        """The holder hands its station to another station (release + grant, atomically)."""
        slot = self._slot(vehicle_id, station)
        loi = slot.loi
        auth = self.authorised_loi(to_id)
        if slot.holder != from_id:
            return Decision(False, to_id, vehicle_id, station, 0, auth, "giver is not the holder")
        if loi > auth:
            return Decision(
                False, to_id, vehicle_id, station, 0, auth, f"receiver not authorised for {loi}"
            )
        slot.holder = to_id
        return Decision(True, to_id, vehicle_id, station, loi, auth, "handoff", from_id)

    # -- command gating ------------------------------------------------------------------------
    def check_command(self, station_id: int, vehicle_id: int, command: type) -> Decision:
        """May ``station_id`` send a command of this type to the vehicle? (reference §5.2 6)."""
        need = REQUIRED_LOI.get(command)
        auth = self.authorised_loi(station_id)
        if need is None:
            return Decision(True, station_id, vehicle_id, VEHICLE_STATION, 0, auth, "no LOI needed")
        station, loi = need
        slot = self._slot(vehicle_id, station)
        if slot.holder == station_id and slot.loi >= loi:
            return Decision(True, station_id, vehicle_id, station, slot.loi, auth)
        why = (
            f"{command.__name__} needs LOI {int(loi)} on station {station} of vehicle "
            f"{vehicle_id}; held by {slot.holder if slot.holder is not None else 'nobody'}"
        )
        return Decision(False, station_id, vehicle_id, station, 0, auth, why)

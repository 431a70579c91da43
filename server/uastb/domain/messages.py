"""Domain messages exchanged by the UAV agents, the GCS and the environment (wire-format free).

These are the test bed's *domain* types. The STANAG 4586 adapters map them to and from wire
messages; inside the simulation they travel through a link model that decides what arrives.
All positions are local ENU metres about the scenario origin, headings θ counter-clockwise from
east in radians, times in simulation seconds. The one wire fact kept here: each command type's
``MESSAGE_NUMBER``, the STANAG message that carries it, by which a ``CommandAck`` names the
command it answers (the VSM in sim/ acknowledges without a wire layer; stanag's tests check that
the adapters lead each command's datagram with it).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from uastb.domain.defaults import DEFAULT_ALT_M

GCS_ID = 0
"""Address of the ground control station (the UAVs are 1..N, as in the scenario)."""
ENV_ID = 0xFFFF
"""Address of the environment entity (truth-based sensing: obstacle tracks, detections)."""
STATION_BASE = 0x10000
"""Further control stations (CUCS) are STATION_BASE + k, k = 1…254 (the GCS is station 0)."""


def is_control_station(entity: int) -> bool:
    return entity == GCS_ID or STATION_BASE < entity < STATION_BASE + 255


class FlightMode(enum.Enum):
    """What a UAV agent is doing; transitions are driven by GCS commands and its own progress."""

    IDLE = "idle"
    SEARCH = "search"
    TRANSIT = "transit"
    LOITER = "loiter"
    FORMATION_JOIN = "formation_join"
    FORMATION = "formation"
    AVOID = "avoid"
    LOST = "lost"
    MANUAL = "manual"  # an operator steers heading and speed (#43)


@dataclass(frozen=True, slots=True)
class StateReport:
    """A UAV's own inertial state as it sends it (STANAG #4000 in wire form)."""

    uav_id: int
    t_s: float
    x_m: float
    y_m: float
    theta_rad: float
    speed_mps: float
    turn_rate_rps: float
    mode: FlightMode
    energy_pct: float = 100.0  # fuel or battery left (#3002 propulsion energy level)
    energy_rate_pctps: float = 0.0  # its use now (#3002 propulsion energy usage rate)
    alt_m: float = DEFAULT_ALT_M  # altitude above the frame's reference height (#4000 altitude)
    climb_mps: float = 0.0  # vertical speed, up positive (#4000 W speed, down positive)


@dataclass(frozen=True, slots=True)
class ObstacleTrack:
    """One tracked obstacle or other aircraft, as the environment's sensing reports it."""

    track_id: str
    t_s: float
    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float
    radius_m: float
    is_uav: bool


@dataclass(frozen=True, slots=True)
class ObstacleTracks:
    """Everything one UAV's obstacle sensing holds at one instant (environment → UAV)."""

    t_s: float
    tracks: tuple[ObstacleTrack, ...]


@dataclass(frozen=True, slots=True)
class TargetDetection:
    """The environment tells a UAV that a target lies inside its sensor footprint."""

    t_s: float
    target_id: str
    x_m: float
    y_m: float


@dataclass(frozen=True, slots=True)
class TargetReport:
    """A UAV (or the GCS relaying it) reports a found target."""

    reporter_id: int
    t_s: float
    target_id: str
    x_m: float
    y_m: float


@dataclass(frozen=True, slots=True)
class SearchCommand:
    """GCS → UAV: fly this ordered list of coverage waypoints (a mission upload)."""

    MESSAGE_NUMBER: ClassVar[int] = 800  # #800 Mission Upload Command leads it on the wire

    t_s: float
    waypoints_m: tuple[tuple[float, float], ...]
    accept_radius_m: float


@dataclass(frozen=True, slots=True)
class TourComplete:
    """UAV → GCS: every waypoint of the search tour has been visited."""

    uav_id: int
    t_s: float


@dataclass(frozen=True, slots=True)
class LoiterCommand:
    """GCS → UAV: go to and orbit a circle (a loiter waypoint)."""

    MESSAGE_NUMBER: ClassVar[int] = 800  # #800 Mission Upload Command leads it on the wire

    t_s: float
    centre_m: tuple[float, float]
    radius_m: float
    direction: int  # +1 counter-clockwise, −1 clockwise
    target_id: str | None


@dataclass(frozen=True, slots=True)
class FormationCommand:
    """GCS → all UAVs: fly a route in formation.

    The reference point moves along ``waypoints_m`` (with a straight lead-in of ``lead_in_m``
    before the first waypoint) at ``speed_mps``, starting at the lead-in's start at ``t_start_s``.
    ``slots`` maps UAV id → (along-track, cross-track) offsets in the path's Frenet frame.
    """

    MESSAGE_NUMBER: ClassVar[int] = 50001  # #50001 Formation Command leads it on the wire

    t_s: float
    route_id: str
    waypoints_m: tuple[tuple[float, float], ...]
    closed: bool
    laps: int
    lead_in_m: float
    t_start_s: float
    speed_mps: float
    slots: tuple[tuple[int, float, float], ...]

    def waypoint_array(self) -> np.ndarray:
        return np.asarray(self.waypoints_m, dtype=float)


@dataclass(frozen=True, slots=True)
class ReferenceBeacon:
    """GCS (the virtual leader, node 0) → UAV i while b_i(t) = 1: 'you hold the route reference'."""

    t_s: float


@dataclass(frozen=True, slots=True)
class SteeringCommand:
    """Operator → UAV via the GCS: fly this heading/speed (STANAG #43); None keeps the current."""

    MESSAGE_NUMBER: ClassVar[int] = 43  # #43 Vehicle Steering Command leads it on the wire

    t_s: float
    heading_rad: float | None  # θ, counter-clockwise from east
    speed_mps: float | None
    altitude_m: float | None = None


LOST_LINK_BEHAVIOURS = ("continue", "loiter", "return")
"""What a UAV does when it has heard no control station for a while (``LostLinkCommand``):
fly on with what it was doing, orbit where it is, or fly back to its launch point and orbit."""


@dataclass(frozen=True, slots=True)
class LostLinkCommand:
    """Operator → UAV: what to do after ``timeout_s`` without a heartbeat from the GCS (its
    lost-link configuration; "continue", the default, needs no heartbeats)."""

    MESSAGE_NUMBER: ClassVar[int] = 50012  # #50012 Lost Link Behaviour leads it on the wire

    t_s: float
    behaviour: str  # one of LOST_LINK_BEHAVIOURS
    timeout_s: float


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """GCS → UAV (STANAG #16002): the control station is there. Sent once a second to the
    UAVs whose lost-link behaviour needs it."""

    t_s: float


FLIGHT_MODE_WAYPOINT, FLIGHT_MODE_LOITER, FLIGHT_MODE_AUTOPILOT = 11, 12, 15
"""#42 Select Flight Path Control Mode values used: resume the route, loiter here, hold heading."""


@dataclass(frozen=True, slots=True)
class ModeCommand:
    """Operator → UAV through the GCS: change the flight path control mode (STANAG #42)."""

    MESSAGE_NUMBER: ClassVar[int] = 42  # #42 Vehicle Operating Mode Command leads it on the wire

    t_s: float
    mode: int


@dataclass(frozen=True, slots=True)
class PayloadCommand:
    """Sensor operator → UAV via the GCS: steer and zoom the EO/IR payload (STANAG #200).

    Azimuth is relative to the nose, clockwise positive; elevation below the horizon is negative
    (−π/2 = straight down); ``look_at_m`` points the boresight at a ground point instead.
    """

    MESSAGE_NUMBER: ClassVar[int] = 200  # #200 Payload Steering Command leads it on the wire

    t_s: float
    azimuth_rad: float | None = None
    elevation_rad: float | None = None
    hfov_rad: float | None = None
    look_at_m: tuple[float, float] | None = None


@dataclass(frozen=True, slots=True)
class SensorCommand:
    """Sensor operator → UAV: select the EO (day) or IR (thermal) sensor, IR polarity (#201)."""

    MESSAGE_NUMBER: ClassVar[int] = 201  # #201 EO/IR/Laser Payload Command leads it on the wire

    t_s: float
    sensor: str = "eo"  # "eo" or "ir"
    ir_polarity: str = "white_hot"  # or "black_hot"


@dataclass(frozen=True, slots=True)
class PayloadStatus:
    """UAV → GCS: where the payload looks (STANAG #302); ``centre_m`` is the boresight's ground
    point (None above the horizon)."""

    uav_id: int
    t_s: float
    azimuth_rad: float
    elevation_rad: float
    hfov_rad: float
    centre_m: tuple[float, float] | None
    sensor: str = "eo"  # the sensor producing the image: "eo" or "ir"
    ir_polarity: str = "white_hot"


@dataclass(frozen=True, slots=True)
class AuthorisationRequest:
    """Control station → UAV: request, release or override control (STANAG #1).

    ``station`` 0 is the air vehicle, 1… its payload stations; ``mode`` 0 release, 1 request,
    2 override; ``loi`` the level of interoperability asked for (2 monitor … 5).
    """

    t_s: float
    vehicle_id: int
    station: int
    loi: int
    mode: int


@dataclass(frozen=True, slots=True)
class AuthorisationResponse:
    """UAV → control station: what it may have and what it now holds (STANAG #21)."""

    t_s: float
    vehicle_id: int
    station: int
    loi_authorised: int
    loi_granted: int
    in_control: bool


class AckResult(enum.IntEnum):
    """What a UAV answers a command (#17000's acknowledgement type, a test-bed definition)."""

    ACCEPTED = 0
    REJECTED = 1
    NOT_AUTHORISED = 2  # the station lacks the level of interoperability the command needs
    MALFORMED = 3

    @property
    def label(self) -> str:
        """The name operators, the API and the recording use: "accepted", "not_authorised" …"""
        return self.name.lower()


ACK_LABELS: dict[int, str] = {r.value: r.label for r in AckResult}
"""Acknowledgement code → its label (the one table; stanag's field and the portal read it)."""


@dataclass(frozen=True, slots=True)
class CommandAck:
    """UAV → control station: a command accepted or rejected (STANAG #17000).

    ``result``: an ``AckResult`` value (0 accepted, 1 rejected, 2 not authorised, 3 malformed).
    """

    t_s: float
    original_type: int
    original_t_s: float
    result: int


@dataclass(frozen=True, slots=True)
class AgentTick:
    """Simulator → a UAV agent running in its own process: its vehicle's state; act now.

    ``expected`` is how many datagrams the simulator sent the agent since the previous tick, so
    the agent can wait for all of them before it acts (lockstep across processes). ``agent_key``
    names the agent process the simulator admitted for the UAV (the key it chose at start)."""

    t_s: float
    tick: int
    x_m: float
    y_m: float
    theta_rad: float
    speed_mps: float
    turn_rate_rps: float
    expected: int
    agent_key: int = 0


@dataclass(frozen=True, slots=True)
class AgentTickDone:
    """Agent → simulator: the speed and turn-rate command for the tick, its mode, what it sent."""

    t_s: float
    tick: int
    v1_mps: float
    v2_rps: float
    mode: FlightMode
    sent: int
    fallbacks: int
    alt_m: float = DEFAULT_ALT_M  # the agent's altitude hold, for the state reports made for it
    agent_key: int = 0  # the agent process's own key (tick 0: it asks to fly the UAV)


Message = (
    StateReport
    | ObstacleTracks
    | TargetDetection
    | TargetReport
    | SearchCommand
    | TourComplete
    | LoiterCommand
    | FormationCommand
    | ReferenceBeacon
    | AuthorisationRequest
    | AuthorisationResponse
    | CommandAck
    | AgentTick
    | AgentTickDone
    | SteeringCommand
    | ModeCommand
    | PayloadCommand
    | SensorCommand
    | PayloadStatus
    | LostLinkCommand
    | Heartbeat
)

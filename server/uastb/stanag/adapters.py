"""The one place where domain messages (uastb.domain.messages) become STANAG datagrams and back.

Each domain message travels as one datagram of one or more STANAG messages (Ed 3 §3.3.1.6):

=================  ==========================================================================
domain message     STANAG messages in the datagram
=================  ==========================================================================
StateReport        #4000 Inertial States + #3002 Vehicle Operating States (AV State 10+ = mode)
ObstacleTracks     #50009 Obstacle Track Set + one #50004 Obstacle Track per track
TargetDetection    #50003 Target Report sent by the environment (its source ID marks detection)
TargetReport       #50003 Target Report from a UAV or relayed by the GCS
SearchCommand      #800 Mission Upload (load) + #50008 Search Parameters + #802 per waypoint
LoiterCommand      #800 Mission Upload (load) + #802 (loiter centre) + #803 AV Loiter Waypoint
FormationCommand   #50001 Formation Command + #801 AV Route + #802 per waypoint + #50002 per slot
TourComplete       #50006 Tour Complete
ReferenceBeacon    #50007 Reference Beacon
AuthorisationReq.  #1 CUCS Authorisation Request (LOI as the bit map of levels 2…L)
AuthorisationResp. #21 VSM Authorisation Response
CommandAck         #17000 Message Acknowledgement
SteeringCommand    #43 Vehicle Steering Command (heading as bearing, speed, altitude)
ModeCommand        #42 Vehicle Operating Mode Command (flight path control mode)
PayloadCommand     #200 Payload Steering Command (station 1: azimuth, elevation, FOV, look-at)
SensorCommand      #201 EO/IR/Laser Payload Command (addressed sensor, image output, IR polarity)
PayloadStatus      #302 EO/IR/Laser Operating State (actual azimuth, elevation, FOV, ground point)
AgentTick          #4000 (the agent's own vehicle state) + #50010 Agent Tick
AgentTickDone      #43 Vehicle Steering Command (speed, turn rate) + #3002 (mode) + #50011
=================  ==========================================================================

``ENCODERS`` (domain type → encoder) and ``DECODERS`` (number of a datagram's first message →
decoder) are the two dispatch tables, both refusing a key given twice at import; message numbers
and enumeration codes come from the definitions in stanag/tables.py, clamps from field ranges.

Local ENU metres and θ (counter-clockwise from east) become WGS-84 latitude/longitude and
bearings here, through the scenario's LocalFrame and uastb.geo; simulation seconds become Ed 3
time stamps (seconds since 2000) offset by ``SIM_EPOCH_S2000``. Entity IDs: UAV k ↔ STANAG ID
1:0.0.k, the GCS ↔ 1:0.255.0, control station k ↔ 1:0.255.k, the environment ↔ 1:0.255.255.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from uastb.domain.defaults import DEFAULT_ALT_M
from uastb.domain.messages import (
    ENV_ID,
    GCS_ID,
    STATION_BASE,
    AgentTick,
    AgentTickDone,
    AuthorisationRequest,
    AuthorisationResponse,
    CommandAck,
    FlightMode,
    FormationCommand,
    Heartbeat,
    LoiterCommand,
    LostLinkCommand,
    Message,
    ModeCommand,
    ObstacleTrack,
    ObstacleTracks,
    PayloadCommand,
    PayloadStatus,
    ReferenceBeacon,
    SearchCommand,
    SensorCommand,
    StateReport,
    SteeringCommand,
    TargetDetection,
    TargetReport,
    TourComplete,
)
from uastb.geo import FastLocalMap, LocalFrame
from uastb.stanag.tables import (
    AGENT_TICK,
    AGENT_TICK_DONE,
    ALTITUDE_COMMAND_TYPE,
    ALTITUDE_TYPE,
    AV_LOITER_WAYPOINT,
    AV_POSITION_WAYPOINT,
    AV_ROUTE,
    CUCS_AUTHORISATION_REQUEST,
    EO_IR_LASER_OPERATING_STATE,
    EO_IR_LASER_PAYLOAD_COMMAND,
    FORMATION_COMMAND,
    FORMATION_SLOT,
    HEADING_COMMAND_TYPE,
    HEARTBEAT,
    IMAGE_OUTPUT,
    INERTIAL_STATES,
    IR_POLARITY,
    LOCATION_TYPE,
    LOITER_DIRECTION,
    LOITER_TYPE,
    LOST_LINK_BEHAVIOUR,
    MESSAGE_ACKNOWLEDGEMENT,
    MISSION_PLAN_MODE,
    MISSION_UPLOAD_COMMAND,
    OBSTACLE_TRACK,
    OBSTACLE_TRACK_SET,
    PAYLOAD_STEERING_COMMAND,
    REFERENCE_BEACON,
    ROUTE_TYPE,
    SEARCH_PARAMETERS,
    SPEED_TYPE,
    SYSTEM_OPERATING_MODE,
    TARGET_REPORT,
    TOUR_COMPLETE,
    VEHICLE_OPERATING_MODE_COMMAND,
    VEHICLE_OPERATING_STATES,
    VEHICLE_STEERING_COMMAND,
    VSM_AUTHORISATION_RESPONSE,
)
from uastb.stanag.types import Field, MessageDef, StanagDecodeError, StanagDefinitionError
from uastb.stanag.wrapper import Envelope, compose_id, decode_datagram, encode_datagram


def _code(values: Mapping[int, str], name: str) -> int:
    """The code of a named value in one of tables.py's enumerations."""
    (code,) = (k for k, v in values.items() if v == name)
    return code


SENSOR_CODES = {v: k for k, v in IMAGE_OUTPUT.items() if v in ("eo", "ir")}
"""#201 Addressed Sensor and Image Output, #302 states: eo 1, ir 2 (the same codes in both)."""
SENSOR_NAMES = {v: k for k, v in SENSOR_CODES.items()}
POLARITY_CODES = {v: k for k, v in IR_POLARITY.items()}
POLARITY_NAMES = {v: k for k, v in POLARITY_CODES.items()}
SIM_EPOCH_S2000 = 852_076_800.0
"""Simulation t = 0 is 2027-01-01T00:00:00Z on the wire (seconds since 2000-01-01)."""
OWNING_ID = 1
GCS_STANAG_ID = compose_id(OWNING_ID, 0x00FF00)
ENV_STANAG_ID = compose_id(OWNING_ID, 0x00FFFF)
AV_STATE_MODE_BASE = 10  # #3002 AV State 10–255 are VSM specific: 10 + index of the FlightMode
_MODES = tuple(FlightMode)
_LOAD_MISSION = _code(MISSION_PLAN_MODE, "load_mission")
_LOITER_CIRCULAR = _code(LOITER_TYPE, "circular")
_CLOCKWISE = _code(LOITER_DIRECTION, "clockwise")
_COUNTER_CLOCKWISE = _code(LOITER_DIRECTION, "counter_clockwise")
_WGS84 = _code(ALTITUDE_TYPE, "wgs84")
_ABSOLUTE = _code(LOCATION_TYPE, "absolute")
_FLIGHT_ROUTE = _code(ROUTE_TYPE, "flight")
_NO_HEADING = _code(HEADING_COMMAND_TYPE, "none")
_HEADING = _code(HEADING_COMMAND_TYPE, "heading")
_HEADING_RATE = _code(HEADING_COMMAND_TYPE, "heading_rate")
_NO_ALTITUDE = _code(ALTITUDE_COMMAND_TYPE, "none")
_ALTITUDE = _code(ALTITUDE_COMMAND_TYPE, "altitude")
_TRUE_AIRSPEED = _code(SPEED_TYPE, "tas")
_ACTIVE = _code(SYSTEM_OPERATING_MODE, "active")
_PAYLOAD_STATION = 0x01  # #200/#201/#302 Station Number bit map: payload station 1
_ENERGY_LEVEL = VEHICLE_OPERATING_STATES.by_name["current_propulsion_energy_level_pct"]
_ENERGY_RATE = VEHICLE_OPERATING_STATES.by_name["current_propulsion_energy_usage_rate_pctps"]
_FULL_PCT = 100.0


def _within(f: Field, value: float, most: float = math.inf) -> float:
    """``value`` clamped to what field ``f`` can carry (and to ``most``)."""
    return min(max(value, f.value_min), f.value_max, most)


def stanag_id(entity: int) -> int:
    """Domain entity id (UAV 1…N, GCS_ID, control stations, ENV_ID) → 32-bit STANAG ID."""
    if entity == GCS_ID:
        return GCS_STANAG_ID
    if entity == ENV_ID:
        return ENV_STANAG_ID
    if STATION_BASE < entity < STATION_BASE + 255:
        return GCS_STANAG_ID + (entity - STATION_BASE)
    return compose_id(OWNING_ID, entity)


def entity_id(stanag: int) -> int:
    """32-bit STANAG ID → domain entity id (inverse of ``stanag_id``)."""
    if stanag == GCS_STANAG_ID:
        return GCS_ID
    if stanag == ENV_STANAG_ID:
        return ENV_ID
    if GCS_STANAG_ID < stanag < ENV_STANAG_ID:
        return STATION_BASE + (stanag - GCS_STANAG_ID)
    if stanag >> 24 != OWNING_ID or not 0 < stanag & 0xFFFFFF < 0xFF00:
        raise StanagDecodeError(f"STANAG ID {stanag:#010x} names no entity of this test bed")
    return stanag & 0xFFFFFF


def loi_bits(level: int) -> int:
    """LOI level L → bit map of every level 2…L (0x01 = LOI 2 … 0x08 = LOI 5; tables.LOI_BITS)."""
    return sum(1 << (k - 2) for k in range(2, min(level, 5) + 1))


def loi_level(bits: int) -> int:
    """Highest LOI in a bit map (0 when none)."""
    return max((k for k in range(2, 6) if bits & (1 << (k - 2))), default=0)


def _station(bitmap: int) -> int:
    """#1/#21 Controlled Station bit map → station number (0 = the air vehicle)."""
    return 0 if bitmap == 0 else bitmap.bit_length()


_MALFORMED = (IndexError, ValueError, TypeError, ArithmeticError, StopIteration)


def _layout(envs: Sequence[Envelope], *runs: tuple[MessageDef, int]) -> None:
    """The datagram must be exactly these runs of (message, how many), in order."""
    _runs(envs, [(d.number, count) for d, count in runs])


def _alone(envs: Sequence[Envelope]) -> dict:
    """The values of the datagram's one message (for domain messages that travel alone)."""
    _runs(envs, [(envs[0].number, 1)])
    return envs[0].values


def _runs(envs: Sequence[Envelope], runs: Sequence[tuple[int, int]]) -> None:
    numbers = [e.number for e in envs]
    i = 0
    for number, count in runs:
        if not 0 <= count <= len(numbers) - i or numbers[i : i + count] != [number] * count:
            break
        i += count
    else:
        if i == len(numbers):
            return
    want = " + ".join(f"{c}×#{n}" for n, c in runs)
    got = " ".join(f"#{n}" for n in numbers[:8]) + (" …" if len(numbers) > 8 else "")
    raise StanagDecodeError(f"datagram carries {got} ({len(numbers)}), expected {want}")


def _numbered(items: Sequence[dict], key: str, what: str) -> None:
    """Waypoints / slots must be numbered 1…n in order (as ``encode`` numbers them)."""
    if [w[key] for w in items] != list(range(1, len(items) + 1)):
        raise StanagDecodeError(f"{what} not numbered 1…{len(items)} in order")


def _mode(av_state: int) -> FlightMode:
    """#3002 AV State 10 + k → the k-th FlightMode; any other value is refused."""
    k = av_state - AV_STATE_MODE_BASE
    if not 0 <= k < len(_MODES):
        raise StanagDecodeError(f"#3002 AV State {av_state} names no flight mode of the test bed")
    return _MODES[k]


@dataclass(frozen=True)
class Delivered:
    """A decoded datagram: who sent it, to whom, and the domain message it carried."""

    source: int
    destination: int
    message: Message


class WireAdapter:
    """Encodes and decodes domain messages for one scenario (its local frame and altitudes)."""

    def __init__(self, frame: LocalFrame, altitude_m: dict[int, float] | None = None) -> None:
        self.frame = frame
        self.map = FastLocalMap(frame, radius_m=100_000.0)
        self.altitude_m = altitude_m or {}

    # -- geometry -------------------------------------------------------------------------------
    def _latlon(self, x_m: float, y_m: float) -> dict[str, float]:
        lon, lat = self.map.to_geodetic(x_m, y_m)
        return {"latitude_rad": math.radians(lat), "longitude_rad": math.radians(lon)}

    def _xy(self, lat_rad: float, lon_rad: float) -> tuple[float, float]:
        if not -math.pi / 2 <= lat_rad <= math.pi / 2:
            raise StanagDecodeError(f"latitude {lat_rad!r} rad outside ±π/2")
        x, y = self.map.to_local(math.degrees(lon_rad), math.degrees(lat_rad))
        return float(x), float(y)

    @staticmethod
    def _ts(t_s: float) -> float:
        return SIM_EPOCH_S2000 + t_s

    @staticmethod
    def _t(ts: float) -> float:
        return round(ts - SIM_EPOCH_S2000, 3)

    # -- encode ---------------------------------------------------------------------------------
    def encode(self, source: int, destination: int, msg: Message) -> bytes:
        """One domain message → one STANAG datagram (2-byte checksums)."""
        src, dst = stanag_id(source), stanag_id(destination)
        bodies = self._bodies(msg)
        return encode_datagram([Envelope(src, dst, n, v) for n, v in bodies])

    def _bodies(self, msg: Message) -> list[tuple[int, dict]]:
        enc = ENCODERS.get(type(msg))
        if enc is None:
            raise TypeError(f"no STANAG mapping for {type(msg).__name__}")
        return enc(self, msg)

    def _enc_StateReport(self, m: StateReport) -> list[tuple[int, dict]]:
        ts = self._ts(m.t_s)
        inertial = {
            "time_stamp_s": ts,
            **self._latlon(m.x_m, m.y_m),
            "altitude_m": m.alt_m,
            "altitude_type": _WGS84,
            "u_speed_mps": m.speed_mps * math.sin(m.theta_rad),  # north
            "v_speed_mps": m.speed_mps * math.cos(m.theta_rad),  # east
            "w_speed_mps": -m.climb_mps,  # down positive
            "heading_rad": math.pi / 2 - m.theta_rad,  # bearing; BAM wraps it
            "turn_rate_radps": -m.turn_rate_rps,  # clockwise positive on the wire
        }
        operating = {
            "time_stamp_s": ts,
            "av_state": AV_STATE_MODE_BASE + _MODES.index(m.mode),
            _ENERGY_LEVEL.name: _within(_ENERGY_LEVEL, m.energy_pct, _FULL_PCT),
            _ENERGY_RATE.name: _within(_ENERGY_RATE, m.energy_rate_pctps),
        }
        return [(INERTIAL_STATES.number, inertial), (VEHICLE_OPERATING_STATES.number, operating)]

    def _enc_ObstacleTracks(self, m: ObstacleTracks) -> list[tuple[int, dict]]:
        ts = self._ts(m.t_s)
        out = [(OBSTACLE_TRACK_SET.number, {"time_stamp_s": ts, "track_count": len(m.tracks)})]
        for tr in m.tracks:
            out.append(
                (
                    OBSTACLE_TRACK.number,
                    {
                        "time_stamp_s": self._ts(tr.t_s),
                        "track_id": tr.track_id,
                        **self._latlon(tr.x_m, tr.y_m),
                        "velocity_north_mps": tr.vy_mps,
                        "velocity_east_mps": tr.vx_mps,
                        "radius_m": tr.radius_m,
                        "is_uav": int(tr.is_uav),
                    },
                )
            )
        return out

    def _target(self, reporter: int, t_s: float, target_id: str, x: float, y: float):
        return [
            (
                TARGET_REPORT.number,
                {
                    "time_stamp_s": self._ts(t_s),
                    "reporter_id": reporter,
                    "target_id": target_id,
                    **self._latlon(x, y),
                },
            )
        ]

    def _enc_TargetDetection(self, m: TargetDetection) -> list[tuple[int, dict]]:
        return self._target(ENV_STANAG_ID, m.t_s, m.target_id, m.x_m, m.y_m)

    def _enc_TargetReport(self, m: TargetReport) -> list[tuple[int, dict]]:
        return self._target(stanag_id(m.reporter_id), m.t_s, m.target_id, m.x_m, m.y_m)

    def _waypoint(self, ts: float, number: int, x: float, y: float, next_wp: int) -> dict:
        return {
            "time_stamp_s": ts,
            "waypoint_number": number,
            "waypoint_to_latitude_rad": self._latlon(x, y)["latitude_rad"],
            "waypoint_to_longitude_rad": self._latlon(x, y)["longitude_rad"],
            "location_type": _ABSOLUTE,
            "next_waypoint": next_wp,
        }

    def _enc_SearchCommand(self, m: SearchCommand) -> list[tuple[int, dict]]:
        ts = self._ts(m.t_s)
        n = len(m.waypoints_m)
        out = [
            (
                MISSION_UPLOAD_COMMAND.number,
                {"time_stamp_s": ts, "mission_plan_mode": _LOAD_MISSION, "waypoint_number": n},
            ),
            (
                SEARCH_PARAMETERS.number,
                {"time_stamp_s": ts, "accept_radius_m": m.accept_radius_m, "waypoint_count": n},
            ),
        ]
        for k, (x, y) in enumerate(m.waypoints_m, start=1):
            out.append(
                (AV_POSITION_WAYPOINT.number, self._waypoint(ts, k, x, y, k + 1 if k < n else 0))
            )
        return out

    def _enc_LoiterCommand(self, m: LoiterCommand) -> list[tuple[int, dict]]:
        ts = self._ts(m.t_s)
        direction = _COUNTER_CLOCKWISE if m.direction > 0 else _CLOCKWISE
        return [
            (
                MISSION_UPLOAD_COMMAND.number,
                {"time_stamp_s": ts, "mission_plan_mode": _LOAD_MISSION, "waypoint_number": 1},
            ),
            (AV_POSITION_WAYPOINT.number, self._waypoint(ts, 1, *m.centre_m, 0)),
            (
                AV_LOITER_WAYPOINT.number,
                {
                    "time_stamp_s": ts,
                    "waypoint_number": 1,
                    "waypoint_loiter_type": _LOITER_CIRCULAR,
                    "loiter_radius_m": m.radius_m,
                    "loiter_direction": direction,
                },
            ),
        ]

    def _enc_FormationCommand(self, m: FormationCommand) -> list[tuple[int, dict]]:
        ts = self._ts(m.t_s)
        n = len(m.waypoints_m)
        out = [
            (
                FORMATION_COMMAND.number,
                {
                    "time_stamp_s": ts,
                    "route_id": m.route_id,
                    "initial_waypoint_number": 1,
                    "closed": int(m.closed),
                    "laps": m.laps,
                    "lead_in_m": m.lead_in_m,
                    "reference_start_time_s": self._ts(m.t_start_s),
                    "speed_mps": m.speed_mps,
                    "slot_count": len(m.slots),
                },
            ),
            (
                AV_ROUTE.number,
                {
                    "time_stamp_s": ts,
                    "initial_waypoint_number": 1,
                    "route_id": m.route_id,
                    "route_type": _FLIGHT_ROUTE,
                },
            ),
        ]
        for k, (x, y) in enumerate(m.waypoints_m, start=1):
            nxt = k + 1 if k < n else (1 if m.closed else 0)
            out.append((AV_POSITION_WAYPOINT.number, self._waypoint(ts, k, x, y, nxt)))
        for k, (uid, along, cross) in enumerate(m.slots, start=1):
            out.append(
                (
                    FORMATION_SLOT.number,
                    {
                        "time_stamp_s": ts,
                        "uav_id": uid,
                        "slot_index": k,
                        "along_m": along,
                        "cross_m": cross,
                    },
                )
            )
        return out

    def _enc_TourComplete(self, m: TourComplete) -> list[tuple[int, dict]]:
        return [(TOUR_COMPLETE.number, {"time_stamp_s": self._ts(m.t_s), "uav_id": m.uav_id})]

    def _enc_ReferenceBeacon(self, m: ReferenceBeacon) -> list[tuple[int, dict]]:
        return [(REFERENCE_BEACON.number, {"time_stamp_s": self._ts(m.t_s)})]

    def _enc_Heartbeat(self, m: Heartbeat) -> list[tuple[int, dict]]:
        return [(HEARTBEAT.number, {"time_stamp_s": self._ts(m.t_s)})]

    def _enc_LostLinkCommand(self, m: LostLinkCommand) -> list[tuple[int, dict]]:
        return [
            (
                LOST_LINK_BEHAVIOUR.number,
                {
                    "time_stamp_s": self._ts(m.t_s),
                    "behaviour": _code(LOST_LINK_BEHAVIOUR.by_name["behaviour"].enum, m.behaviour),
                    "timeout_s": round(min(max(m.timeout_s, 0.0), 65535.0)),
                },
            )
        ]

    def _enc_AuthorisationRequest(self, m: AuthorisationRequest) -> list[tuple[int, dict]]:
        return [
            (
                CUCS_AUTHORISATION_REQUEST.number,
                {
                    "time_stamp_s": self._ts(m.t_s),
                    "vsm_id": stanag_id(m.vehicle_id),
                    "requested_handover_loi": loi_bits(m.loi),
                    "controlled_station": 0 if m.station == 0 else 1 << (m.station - 1),
                    "controlled_station_mode": m.mode,
                },
            )
        ]

    def _enc_AuthorisationResponse(self, m: AuthorisationResponse) -> list[tuple[int, dict]]:
        return [
            (
                VSM_AUTHORISATION_RESPONSE.number,
                {
                    "time_stamp_s": self._ts(m.t_s),
                    "vsm_id": stanag_id(m.vehicle_id),
                    "loi_authorized": loi_bits(m.loi_authorised),
                    "loi_granted": loi_bits(m.loi_granted),
                    "controlled_station": 0 if m.station == 0 else 1 << (m.station - 1),
                    "controlled_station_mode": int(m.in_control),
                },
            )
        ]

    def _enc_AgentTick(self, m: AgentTick) -> list[tuple[int, dict]]:
        own = StateReport(
            0, m.t_s, m.x_m, m.y_m, m.theta_rad, m.speed_mps, m.turn_rate_rps, FlightMode.IDLE
        )
        inertial = self._enc_StateReport(own)[0]
        tick = {
            "time_stamp_s": self._ts(m.t_s),
            "tick": m.tick,
            "expected_datagrams": m.expected,
            "agent_key": m.agent_key,
        }
        return [(AGENT_TICK.number, tick), inertial]

    def _enc_AgentTickDone(self, m: AgentTickDone) -> list[tuple[int, dict]]:
        ts = self._ts(m.t_s)
        return [
            (
                AGENT_TICK_DONE.number,
                {
                    "time_stamp_s": ts,
                    "tick": m.tick,
                    "datagrams_sent": m.sent,
                    "planner_fallbacks": m.fallbacks,
                    "agent_key": m.agent_key,
                },
            ),
            (
                VEHICLE_STEERING_COMMAND.number,
                {
                    "time_stamp_s": ts,
                    "heading_command_type": _HEADING_RATE,
                    "commanded_speed_mps": m.v1_mps,
                    "commanded_turn_rate_radps": -m.v2_rps,
                    "altitude_command_type": _ALTITUDE,
                    "commanded_altitude_m": m.alt_m,
                    "altitude_type": _WGS84,
                },
            ),
            (
                VEHICLE_OPERATING_STATES.number,
                {"time_stamp_s": ts, "av_state": AV_STATE_MODE_BASE + _MODES.index(m.mode)},
            ),
        ]

    def _enc_SteeringCommand(self, m: SteeringCommand) -> list[tuple[int, dict]]:
        v: dict = {
            "time_stamp_s": self._ts(m.t_s),
            "heading_command_type": _NO_HEADING,
            "altitude_command_type": _NO_ALTITUDE,
        }
        if m.heading_rad is not None:
            v.update(
                heading_command_type=_HEADING, commanded_heading_rad=math.pi / 2 - m.heading_rad
            )
        if m.speed_mps is not None:
            v.update(commanded_speed_mps=m.speed_mps, speed_type=_TRUE_AIRSPEED)
        if m.altitude_m is not None:
            v.update(
                altitude_command_type=_ALTITUDE,
                commanded_altitude_m=m.altitude_m,
                altitude_type=_WGS84,
            )
        return [(VEHICLE_STEERING_COMMAND.number, v)]

    def _enc_ModeCommand(self, m: ModeCommand) -> list[tuple[int, dict]]:
        v = {"time_stamp_s": self._ts(m.t_s), "select_flight_path_control_mode": m.mode}
        return [(VEHICLE_OPERATING_MODE_COMMAND.number, v)]

    def _enc_PayloadCommand(self, m: PayloadCommand) -> list[tuple[int, dict]]:
        v: dict = {"time_stamp_s": self._ts(m.t_s), "station_number": _PAYLOAD_STATION}
        if m.azimuth_rad is not None:
            v["set_centreline_azimuth_angle_rad"] = m.azimuth_rad
        if m.elevation_rad is not None:
            v["set_centreline_elevation_angle_rad"] = m.elevation_rad
        if m.hfov_rad is not None:
            v["set_horizontal_fov_rad"] = m.hfov_rad
        if m.look_at_m is not None:
            v.update(self._latlon(*m.look_at_m))
        return [(PAYLOAD_STEERING_COMMAND.number, v)]

    def _enc_SensorCommand(self, m: SensorCommand) -> list[tuple[int, dict]]:
        code = SENSOR_CODES[m.sensor]
        v = {
            "time_stamp_s": self._ts(m.t_s),
            "station_number": _PAYLOAD_STATION,
            "addressed_sensor": code,
            "system_operating_mode": _ACTIVE,
            "set_ir_polarity": POLARITY_CODES[m.ir_polarity],
            "image_output": code,
        }
        return [(EO_IR_LASER_PAYLOAD_COMMAND.number, v)]

    def _enc_PayloadStatus(self, m: PayloadStatus) -> list[tuple[int, dict]]:
        v: dict = {
            "time_stamp_s": self._ts(m.t_s),
            "station_number": _PAYLOAD_STATION,
            "addressed_sensor": SENSOR_CODES[m.sensor],
            "system_operating_mode_state": _ACTIVE,
            "ir_polarity_status": POLARITY_CODES[m.ir_polarity],
            "image_output_state": SENSOR_CODES[m.sensor],
            "actual_centreline_azimuth_angle_rad": m.azimuth_rad,
            "actual_centreline_elevation_angle_rad": m.elevation_rad,
            "actual_horizontal_fov_rad": m.hfov_rad,
        }
        if m.centre_m is not None:
            v.update(self._latlon(*m.centre_m))
        return [(EO_IR_LASER_OPERATING_STATE.number, v)]

    def _enc_CommandAck(self, m: CommandAck) -> list[tuple[int, dict]]:
        return [
            (
                MESSAGE_ACKNOWLEDGEMENT.number,
                {
                    "time_stamp_s": self._ts(m.t_s),
                    "original_message_time_stamp_s": self._ts(m.original_t_s),
                    "original_message_type": m.original_type,
                    "acknowledgement_type": m.result,
                },
            )
        ]

    # -- decode ---------------------------------------------------------------------------------
    def decode(self, datagram: bytes) -> Delivered:
        """One STANAG datagram → the domain message it carries; StanagDecodeError otherwise.

        Only StanagDecodeError leaves this method for any input: the datagram must have exactly
        the layout ``encode`` gives its domain message (every companion message present, no
        extra ones, waypoints and slots numbered 1…n in order), every field it reads present,
        enumerations in range and latitudes within ±π/2.
        """
        envs = decode_datagram(datagram)
        src, dst = envs[0].source_id, envs[0].destination_id
        if any(e.source_id != src or e.destination_id != dst for e in envs):
            raise StanagDecodeError("one datagram, one sender and one addressee expected")
        try:
            msg = self._message(envs)
        except StanagDecodeError:
            raise
        except KeyError as exc:
            raise StanagDecodeError(f"#{envs[0].number}: field {exc} missing") from None
        except _MALFORMED as exc:  # safety net: a gap in the checks still reads as malformed
            raise StanagDecodeError(f"datagram does not form a test-bed message: {exc!r}") from exc
        return Delivered(entity_id(src), entity_id(dst), msg)

    def _message(self, envs: Sequence[Envelope]) -> Message:
        dec = DECODERS.get(envs[0].number)
        if dec is None:
            raise StanagDecodeError(f"#{envs[0].number} does not start a test-bed message")
        return dec(self, envs)

    def _dec_inertial_states(self, envs: Sequence[Envelope]) -> StateReport:
        _layout(envs, (INERTIAL_STATES, 1), (VEHICLE_OPERATING_STATES, 1))
        v, op = envs[0].values, envs[1].values
        theta = math.remainder(math.pi / 2 - v["heading_rad"], 2 * math.pi)
        x, y = self._xy(v["latitude_rad"], v["longitude_rad"])
        mode = _mode(op["av_state"])
        speed = math.hypot(v["u_speed_mps"], v["v_speed_mps"])
        return StateReport(
            entity_id(envs[0].source_id),
            self._t(v["time_stamp_s"]),
            x,
            y,
            theta,
            speed,
            -v["turn_rate_radps"],
            mode,
            op.get(_ENERGY_LEVEL.name, _FULL_PCT),
            op.get(_ENERGY_RATE.name, 0.0),
            v["altitude_m"],
            -v["w_speed_mps"],
        )

    def _dec_obstacle_track_set(self, envs: Sequence[Envelope]) -> ObstacleTracks:
        v = envs[0].values
        _layout(envs, (OBSTACLE_TRACK_SET, 1), (OBSTACLE_TRACK, v["track_count"]))
        tracks = [self._track(e.values) for e in envs[1:]]
        return ObstacleTracks(self._t(v["time_stamp_s"]), tuple(tracks))

    def _dec_target_report(self, envs: Sequence[Envelope]) -> TargetDetection | TargetReport:
        v = _alone(envs)
        x, y = self._xy(v["latitude_rad"], v["longitude_rad"])
        t = self._t(v["time_stamp_s"])
        if v["reporter_id"] == ENV_STANAG_ID:
            return TargetDetection(t, v["target_id"], x, y)
        return TargetReport(entity_id(v["reporter_id"]), t, v["target_id"], x, y)

    def _dec_tour_complete(self, envs: Sequence[Envelope]) -> TourComplete:
        v = _alone(envs)
        return TourComplete(v["uav_id"], self._t(v["time_stamp_s"]))

    def _dec_reference_beacon(self, envs: Sequence[Envelope]) -> ReferenceBeacon:
        return ReferenceBeacon(self._t(_alone(envs)["time_stamp_s"]))

    def _dec_heartbeat(self, envs: Sequence[Envelope]) -> Heartbeat:
        return Heartbeat(self._t(_alone(envs)["time_stamp_s"]))

    def _dec_lost_link_behaviour(self, envs: Sequence[Envelope]) -> LostLinkCommand:
        v = _alone(envs)
        names = LOST_LINK_BEHAVIOUR.by_name["behaviour"].enum
        if v["behaviour"] not in names:  # a code no behaviour has: refused, not guessed
            raise StanagDecodeError(
                f"#50012: behaviour code {v['behaviour']} is none of {sorted(names)}"
            )
        return LostLinkCommand(
            self._t(v["time_stamp_s"]), names[v["behaviour"]], float(v["timeout_s"])
        )

    def _dec_agent_tick(self, envs: Sequence[Envelope]) -> AgentTick:
        _layout(envs, (AGENT_TICK, 1), (INERTIAL_STATES, 1))
        v, v4 = envs[0].values, envs[1].values
        x, y = self._xy(v4["latitude_rad"], v4["longitude_rad"])
        return AgentTick(
            self._t(v["time_stamp_s"]),
            v["tick"],
            x,
            y,
            math.remainder(math.pi / 2 - v4["heading_rad"], 2 * math.pi),
            math.hypot(v4["u_speed_mps"], v4["v_speed_mps"]),
            -v4["turn_rate_radps"],
            v["expected_datagrams"],
            v["agent_key"],
        )

    def _dec_agent_tick_done(self, envs: Sequence[Envelope]) -> AgentTickDone:
        _layout(
            envs, (AGENT_TICK_DONE, 1), (VEHICLE_STEERING_COMMAND, 1), (VEHICLE_OPERATING_STATES, 1)
        )
        v, steer, op = envs[0].values, envs[1].values, envs[2].values
        return AgentTickDone(
            self._t(v["time_stamp_s"]),
            v["tick"],
            steer["commanded_speed_mps"],
            -steer["commanded_turn_rate_radps"],
            _mode(op["av_state"]),
            v["datagrams_sent"],
            v["planner_fallbacks"],
            steer.get("commanded_altitude_m", DEFAULT_ALT_M),
            v["agent_key"],
        )

    def _dec_steering_command(self, envs: Sequence[Envelope]) -> SteeringCommand:
        v = _alone(envs)
        heading = None
        if v.get("heading_command_type") == _HEADING:
            heading = math.remainder(math.pi / 2 - v["commanded_heading_rad"], 2 * math.pi)
        alt = v.get("commanded_altitude_m") if v.get("altitude_command_type") == _ALTITUDE else None
        return SteeringCommand(
            self._t(v["time_stamp_s"]), heading, v.get("commanded_speed_mps"), alt
        )

    def _dec_payload_steering_command(self, envs: Sequence[Envelope]) -> PayloadCommand:
        v = _alone(envs)
        look = None
        if "latitude_rad" in v:
            look = self._xy(v["latitude_rad"], v["longitude_rad"])
        return PayloadCommand(
            self._t(v["time_stamp_s"]),
            v.get("set_centreline_azimuth_angle_rad"),
            v.get("set_centreline_elevation_angle_rad"),
            v.get("set_horizontal_fov_rad"),
            look,
        )

    def _dec_eo_ir_laser_operating_state(self, envs: Sequence[Envelope]) -> PayloadStatus:
        v = _alone(envs)
        centre = None
        if "latitude_rad" in v:
            centre = self._xy(v["latitude_rad"], v["longitude_rad"])
        return PayloadStatus(
            entity_id(envs[0].source_id),
            self._t(v["time_stamp_s"]),
            v["actual_centreline_azimuth_angle_rad"],
            v["actual_centreline_elevation_angle_rad"],
            v["actual_horizontal_fov_rad"],
            centre,
            SENSOR_NAMES.get(v.get("image_output_state"), "eo"),
            POLARITY_NAMES.get(v.get("ir_polarity_status"), "white_hot"),
        )

    def _dec_eo_ir_laser_payload_command(self, envs: Sequence[Envelope]) -> SensorCommand:
        v = _alone(envs)
        return SensorCommand(
            self._t(v["time_stamp_s"]),
            SENSOR_NAMES.get(v.get("image_output"), "eo"),
            POLARITY_NAMES.get(v.get("set_ir_polarity"), "white_hot"),
        )

    def _dec_vehicle_operating_mode_command(self, envs: Sequence[Envelope]) -> ModeCommand:
        v = _alone(envs)
        return ModeCommand(self._t(v["time_stamp_s"]), v["select_flight_path_control_mode"])

    def _dec_cucs_authorisation_request(self, envs: Sequence[Envelope]) -> AuthorisationRequest:
        v = _alone(envs)
        return AuthorisationRequest(
            self._t(v["time_stamp_s"]),
            entity_id(v["vsm_id"]),
            _station(v["controlled_station"]),
            loi_level(v["requested_handover_loi"]),
            v["controlled_station_mode"],
        )

    def _dec_vsm_authorisation_response(self, envs: Sequence[Envelope]) -> AuthorisationResponse:
        v = _alone(envs)
        return AuthorisationResponse(
            self._t(v["time_stamp_s"]),
            entity_id(v["vsm_id"]),
            _station(v["controlled_station"]),
            loi_level(v["loi_authorized"]),
            loi_level(v["loi_granted"]),
            bool(v["controlled_station_mode"]),
        )

    def _dec_message_acknowledgement(self, envs: Sequence[Envelope]) -> CommandAck:
        v = _alone(envs)
        return CommandAck(
            self._t(v["time_stamp_s"]),
            v["original_message_type"],
            self._t(v["original_message_time_stamp_s"]),
            v["acknowledgement_type"],
        )

    def _track(self, v: dict) -> ObstacleTrack:
        x, y = self._xy(v["latitude_rad"], v["longitude_rad"])
        return ObstacleTrack(
            v["track_id"],
            self._t(v["time_stamp_s"]),
            x,
            y,
            v["velocity_east_mps"],
            v["velocity_north_mps"],
            v["radius_m"],
            bool(v["is_uav"]),
        )

    def _points(self, envs: Sequence[Envelope]) -> tuple[tuple[float, float], ...]:
        wps = [e.values for e in envs if e.number == AV_POSITION_WAYPOINT.number]
        _numbered(wps, "waypoint_number", "#802 waypoints")
        return tuple(
            self._xy(w["waypoint_to_latitude_rad"], w["waypoint_to_longitude_rad"]) for w in wps
        )

    def _dec_mission_upload_command(self, envs: Sequence[Envelope]) -> Message:
        head = envs[0].values
        t = self._t(head["time_stamp_s"])
        if any(e.number == AV_LOITER_WAYPOINT.number for e in envs):
            _layout(
                envs,
                (MISSION_UPLOAD_COMMAND, 1),
                (AV_POSITION_WAYPOINT, 1),
                (AV_LOITER_WAYPOINT, 1),
            )
            lw = envs[2].values
            radius = lw["loiter_radius_m"]
            if head["waypoint_number"] != 1 or lw["waypoint_number"] != 1 or not radius > 0:
                raise StanagDecodeError("loiter upload needs waypoint 1 and a radius > 0")
            direction = 1 if lw.get("loiter_direction") == _COUNTER_CLOCKWISE else -1
            return LoiterCommand(t, self._points(envs)[0], radius, direction, None)
        params = envs[1].values if len(envs) > 1 else {}
        n = params.get("waypoint_count", -1)
        _layout(
            envs, (MISSION_UPLOAD_COMMAND, 1), (SEARCH_PARAMETERS, 1), (AV_POSITION_WAYPOINT, n)
        )
        if head["waypoint_number"] != n:
            raise StanagDecodeError("search tour upload: #800 and #50008 counts differ")
        return SearchCommand(t, self._points(envs), params["accept_radius_m"])

    def _dec_formation_command(self, envs: Sequence[Envelope]) -> FormationCommand:
        v = envs[0].values
        n_wp = sum(e.number == AV_POSITION_WAYPOINT.number for e in envs)
        _layout(
            envs,
            (FORMATION_COMMAND, 1),
            (AV_ROUTE, 1),
            (AV_POSITION_WAYPOINT, n_wp),
            (FORMATION_SLOT, v["slot_count"]),
        )
        slots = [e.values for e in envs if e.number == FORMATION_SLOT.number]
        _numbered(slots, "slot_index", "#50002 formation slots")
        return FormationCommand(
            t_s=self._t(v["time_stamp_s"]),
            route_id=v["route_id"],
            waypoints_m=self._points(envs),
            closed=bool(v["closed"]),
            laps=v["laps"],
            lead_in_m=v["lead_in_m"],
            t_start_s=self._t(v["reference_start_time_s"]),
            speed_mps=v["speed_mps"],
            slots=tuple((s["uav_id"], s["along_m"], s["cross_m"]) for s in slots),
        )


# -- the two registries: domain type → encoder, leading message number → decoder ----------------

_K = TypeVar("_K")
_V = TypeVar("_V")
Encoder = Callable[[WireAdapter, Any], list[tuple[int, dict]]]
Decoder = Callable[[WireAdapter, Sequence[Envelope]], Message]


def _registry(what: str, entries: Iterable[tuple[_K, _V]]) -> dict[_K, _V]:
    """A dispatch table that refuses a key given twice (at import, like the message registry)."""
    table: dict[_K, _V] = {}
    for key, value in entries:
        if key in table:
            raise StanagDefinitionError(f"{what} {key!r} mapped twice")
        table[key] = value
    return table


A = WireAdapter
ENCODERS: dict[type, Encoder] = _registry(
    "domain type",
    [
        (StateReport, A._enc_StateReport),
        (ObstacleTracks, A._enc_ObstacleTracks),
        (TargetDetection, A._enc_TargetDetection),
        (TargetReport, A._enc_TargetReport),
        (SearchCommand, A._enc_SearchCommand),
        (LoiterCommand, A._enc_LoiterCommand),
        (FormationCommand, A._enc_FormationCommand),
        (TourComplete, A._enc_TourComplete),
        (ReferenceBeacon, A._enc_ReferenceBeacon),
        (Heartbeat, A._enc_Heartbeat),
        (LostLinkCommand, A._enc_LostLinkCommand),
        (AuthorisationRequest, A._enc_AuthorisationRequest),
        (AuthorisationResponse, A._enc_AuthorisationResponse),
        (CommandAck, A._enc_CommandAck),
        (SteeringCommand, A._enc_SteeringCommand),
        (ModeCommand, A._enc_ModeCommand),
        (PayloadCommand, A._enc_PayloadCommand),
        (SensorCommand, A._enc_SensorCommand),
        (PayloadStatus, A._enc_PayloadStatus),
        (AgentTick, A._enc_AgentTick),
        (AgentTickDone, A._enc_AgentTickDone),
    ],
)
"""How each domain message becomes the bodies of its datagram (the module docstring's table)."""

DECODERS: dict[int, Decoder] = _registry(
    "leading message",
    [
        (INERTIAL_STATES.number, A._dec_inertial_states),  # StateReport
        (OBSTACLE_TRACK_SET.number, A._dec_obstacle_track_set),  # ObstacleTracks
        (TARGET_REPORT.number, A._dec_target_report),  # TargetDetection, TargetReport
        (MISSION_UPLOAD_COMMAND.number, A._dec_mission_upload_command),  # Search/LoiterCommand
        (FORMATION_COMMAND.number, A._dec_formation_command),  # FormationCommand
        (TOUR_COMPLETE.number, A._dec_tour_complete),
        (REFERENCE_BEACON.number, A._dec_reference_beacon),
        (HEARTBEAT.number, A._dec_heartbeat),  # Heartbeat
        (LOST_LINK_BEHAVIOUR.number, A._dec_lost_link_behaviour),  # LostLinkCommand
        (CUCS_AUTHORISATION_REQUEST.number, A._dec_cucs_authorisation_request),
        (VSM_AUTHORISATION_RESPONSE.number, A._dec_vsm_authorisation_response),
        (MESSAGE_ACKNOWLEDGEMENT.number, A._dec_message_acknowledgement),  # CommandAck
        (VEHICLE_STEERING_COMMAND.number, A._dec_steering_command),  # SteeringCommand
        (VEHICLE_OPERATING_MODE_COMMAND.number, A._dec_vehicle_operating_mode_command),
        (PAYLOAD_STEERING_COMMAND.number, A._dec_payload_steering_command),  # PayloadCommand
        (EO_IR_LASER_PAYLOAD_COMMAND.number, A._dec_eo_ir_laser_payload_command),  # SensorCommand
        (EO_IR_LASER_OPERATING_STATE.number, A._dec_eo_ir_laser_operating_state),  # PayloadStatus
        (AGENT_TICK.number, A._dec_agent_tick),
        (AGENT_TICK_DONE.number, A._dec_agent_tick_done),
    ],
)
"""Which decoder reads a datagram, by the number of its first message (decode's inverse)."""
del A

"""STANAG 4586 message definitions of the test bed, as data tables (no code paths per message).

Every message is encoded the Ed 3 way (presence vector first, field 1 = Time Stamp U5 ms since
2000, BAM angles, big-endian; reference/stanag4586.md §2.1). Sources, per `provenance`:

- ``Ed3-STD``: #4000 Inertial States (Table B1-74), #3002 Vehicle Operating States (Table
  B1-60), #3009 Air and Ground Relative States (Table B1-67), field lists and scales as quoted
  in reference §4. (The reference gives the Ed 3 tables for #3002/#3009, so those are used
  rather than the Ed 2 #104/#102 lists.)
- ``Ed2-fields-in-Ed3-encoding``: the Ed 3 number of these messages is not known, so they keep
  their **Ed 2 number**. Field list = Ed 2 fields 4… (reference §4); Ed 2 fields 1–3 (Time Stamp
  D, Vehicle ID, CUCS ID) become field 1 = Time Stamp U5, the IDs travel in the wrapper's
  Source/Destination ID. So Ed 3-encoded field k = Ed 2 field k + 2. Types: D latitude/longitude
  → BAM32 (I4), D times → U5 time, other D → F, F stays F, I4 IDs (VSM ID, Data Link ID) → U4.
  #802 supports Location Type 0 (absolute) only in practice: a relative X/Y in metres would be
  wrapped as an angle.
- ``Ed4-fields-in-Ed3-encoding``: #16002 Heartbeat, #17000 Message Acknowledgement (AEP-84,
  single source). #17000's Acknowledgement Type values are a **test-bed definition**
  (`ACK_TYPE`: 0 accepted, 1 rejected, 2 not authorised (LOI), 3 malformed).
- ``private`` (50000–65000, Table B1-33 range), the test bed's own:

  =====  ==================  ======================================================================
  #      purpose             fields (after time_stamp_s)
  =====  ==================  ======================================================================
  50001  Formation Command   route_id C33 and initial_waypoint_number U2 (the route, sent as #801 +
                             #802 waypoints), closed U1 flag, laps U2 (0 = unlimited), lead_in_m U3
                             ×0.1 m, reference_start_time_s U5, speed_mps U2 ×0.05 m/s, slot_count
                             U1, leader_id U4 (holder of the route reference, the "virtual UAV"),
                             consensus_gain_per_s U2 ×0.0001 s⁻¹
  50002  Formation Slot      uav_id U4, slot_index U1, along_m I3 ×0.02 m, cross_m I3 ×0.02 m
                             (Frenet offsets, cross positive to the left); one message per UAV
  50003  Target Report       reporter_id U4, target_id C16, latitude_rad/longitude_rad BAM32
  50004  Obstacle Track      track_id C16, latitude_rad/longitude_rad BAM32, velocity_north_mps /
                             velocity_east_mps I2 ×0.05 m/s, radius_m U3 ×0.02 m, is_uav U1 flag
  50005  Sensing Link State  receiver_id U4, sources_heard U4 bitmap (bit i−1 ↔ UAV i, ≤ 32 UAVs),
                             leader_access U1 flag (receiver holds the route reference)
  50006  Tour Complete       uav_id U4
  50007  Reference Beacon    (time stamp only)
  50008  Search Parameters   accept_radius_m U3×0.02, waypoint_count U2 (leads a search tour upload)
  50009  Obstacle Track Set  track_count U2 (leads a full set of 50004 tracks; 0 = none in range)
  50010  Agent Tick          tick U4, expected_datagrams U2, agent_key U4 (simulator → remote agent)
  50011  Agent Tick Done     tick U4, datagrams_sent U2, planner_fallbacks U4, agent_key U4 (agent →
                             simulator, with #43 commanded speed/turn rate and #3002 mode)
  50012  Lost Link Behav.   behaviour U1 (0 continue, 1 loiter, 2 return), timeout_s U2 (after
                             that long without a #16002 heartbeat from the GCS)
  =====  ==================  ======================================================================

Angles named ``heading``/``course``/``bearing`` are bearings (clockwise from true north) as on
the wire; conversion to the internal θ happens outside `stanag/` wire handling (uastb.geo).
U/V/W speeds are north/east/down. LOI bit map (UNCONFIRMED in the reference, majority of
implementations): `LOI_BITS`.
"""

from __future__ import annotations

import math

from uastb.domain.messages import ACK_LABELS
from uastb.stanag.types import (
    I1,
    I2,
    I3,
    I4,
    U1,
    U2,
    U3,
    U4,
    Field,
    MessageDef,
    Provenance,
    bam,
    bitmap,
    chars,
    enumerated,
    flt,
    integer,
    scaled,
    time_field,
)

# --- enumerations (reference §2.2, §4) ------------------------------------------------------

ALTITUDE_TYPE = {0: "pressure", 1: "baro", 2: "agl", 3: "wgs84"}
SPEED_TYPE = {0: "ias", 1: "tas", 2: "ground_speed"}
SPEED_TYPE_ED3 = {**SPEED_TYPE, 3: "thrust"}
WAYPOINT_SPEED_TYPE = {**SPEED_TYPE, 3: "arrival_time"}
ALTITUDE_COMMAND_TYPE = {0: "none", 1: "altitude", 2: "vertical_speed", 3: "rate_limited_altitude"}
HEADING_COMMAND_TYPE = {
    0: "none",
    1: "heading",
    2: "course",
    3: "heading_and_course",
    4: "roll",
    5: "heading_rate",
}
LOITER_TYPE = {1: "circular", 2: "racetrack", 3: "figure_8", 4: "hover"}
LOITER_DIRECTION = {0: "vehicle_dependent", 1: "clockwise", 2: "counter_clockwise", 3: "into_wind"}
LOCATION_TYPE = {0: "absolute", 1: "relative"}
TURN_TYPE = {0: "short_turn", 1: "flyover"}
ROUTE_TYPE = {0: "launch", 1: "approach", 2: "flight", 3: "contingency_a", 4: "contingency_b"}
MISSION_PLAN_MODE = {
    1: "clear_mission",
    2: "load_mission",
    3: "download_mission",
    4: "download_single_waypoint",
    5: "cancel_upload_download",
}
TRANSFER_STATUS = {0: "in_progress", 1: "complete", 2: "aborted_rejected"}
FLIGHT_PATH_CONTROL_MODE = {
    0: "no_mode",
    2: "flight_director",
    11: "waypoint",
    12: "loiter",
    15: "autopilot",
    16: "terrain_avoidance",
    17: "navaid_slaved",
    19: "autoland_engage",
    20: "autoland_wave_off",
    21: "launch",
    22: "slave_to_sensor",
}
AV_STATE = {0: "unknown", 1: "power_up", 2: "pre_start", 3: "pre_launch", 4: "launch_abort"}
CONTROLLED_STATION_MODE_REQUEST = {0: "relinquish_handoff", 1: "request_control", 2: "override"}
CONTROLLED_STATION_MODE_RESPONSE = {0: "not_in_control", 1: "in_control"}
WAIT_FOR_TRANSITION = {0: "dont_wait", 1: "wait"}
LOI_BITS = {0x01: "loi2", 0x02: "loi3", 0x04: "loi4", 0x08: "loi5"}  # test-bed choice (§4 #1)
SET_ZOOM = {0: "use_fov", 1: "stop_zoom", 2: "zoom_in", 3: "zoom_out"}
SET_FOCUS = {0: "no_change", 1: "closer", 2: "farther"}
FOCUS_TYPE = {0: "auto", 1: "manual"}
ADDRESSED_SENSOR = {0x01: "eo", 0x02: "ir", 0x04: "payload_specific"}
SYSTEM_OPERATING_MODE = {
    0: "stow",
    1: "off",
    2: "cage",
    3: "initialise",
    4: "standby",
    5: "active",
    6: "calibrate",
}
EO_SENSOR_MODE = {0: "black_white", 1: "colour"}
IR_POLARITY = {0: "black_hot", 1: "white_hot"}
IMAGE_OUTPUT = {0: "none", 1: "eo", 2: "ir", 3: "both"}
POINTING_MODE = {
    0: "no_value",
    1: "angle_relative_av",
    2: "slew_rate_relative_av",
    3: "slew_rate_relative_inertial",
    4: "lat_long_slaved",
    5: "target_slaved",
}
FIRST_LAST_PULSE = {1: "first", 2: "last"}
PREPLAN_MODE = {0: "operate_in_preplan", 1: "manual"}
ACK_TYPE = ACK_LABELS  # a test-bed definition (domain.messages.AckResult)
FLAG = {0: "false", 1: "true"}


def _msg(number: int, name: str, prov: Provenance, *fields: Field, doc: str = "") -> MessageDef:
    """Message with field 1 = Time Stamp and the smallest presence vector that fits."""
    all_fields = (time_field(), *fields)
    return MessageDef(number, name, all_fields, math.ceil(len(all_fields) / 8), prov, doc)


ED3, ED2, ED4, PRIV = (
    Provenance.ED3_STD,
    Provenance.ED2_IN_ED3,
    Provenance.ED4_IN_ED3,
    Provenance.PRIVATE,
)
M_02 = (I3, 0.02, "m")  # Ed 3 altitude encoding
MPS_005 = (I2, 0.05, "m/s")  # Ed 3 speed encoding


def _m02(name: str) -> Field:
    return scaled(name, *M_02)


def _mps005(name: str) -> Field:
    return scaled(name, *MPS_005)


def _latlon(prefix: str = "") -> tuple[Field, Field]:
    return bam(f"{prefix}latitude_rad", I4), bam(f"{prefix}longitude_rad", I4)


# --- Ed 3 tables from the standard --------------------------------------------------------------

INERTIAL_STATES = MessageDef(
    4000,
    "Inertial States",
    (
        time_field(),
        *_latlon(),
        _m02("altitude_m"),
        enumerated("altitude_type", U1, ALTITUDE_TYPE),
        _mps005("u_speed_mps"),
        _mps005("v_speed_mps"),
        _mps005("w_speed_mps"),
        scaled("u_accel_mps2", I2, 0.005, "m/s²"),
        scaled("v_accel_mps2", I2, 0.005, "m/s²"),
        scaled("w_accel_mps2", I2, 0.005, "m/s²"),
        bam("roll_rad"),
        bam("pitch_rad"),
        bam("heading_rad"),
        scaled("roll_rate_radps", I2, 0.005, "rad/s"),
        scaled("pitch_rate_radps", I2, 0.005, "rad/s"),
        scaled("turn_rate_radps", I2, 0.005, "rad/s"),
        bam("magnetic_variation_rad"),
    ),
    3,
    ED3,
    "Ed 3 Table B1-74 (= Ed 2 #101). U/V/W = north/east/down.",
)

VEHICLE_OPERATING_STATES = MessageDef(
    3002,
    "Vehicle Operating States",
    (
        time_field(),
        _m02("commanded_altitude_m"),
        enumerated("altitude_type", U1, ALTITUDE_TYPE),
        bam("commanded_heading_rad"),
        bam("commanded_course_rad"),
        scaled("commanded_turn_rate_radps", I2, 0.0001, "rad/s"),
        scaled("commanded_roll_rate_radps", I2, 0.005, "rad/s"),
        scaled("commanded_speed_mps", U2, 0.5, "m/s"),
        enumerated("speed_type", U1, SPEED_TYPE_ED3),
        integer("power_level_pct", I1, "%"),
        scaled("bingo_energy_pct", U2, 0.0016, "%"),
        scaled("current_propulsion_energy_level_pct", U2, 0.0016, "%"),
        scaled("current_propulsion_energy_usage_rate_pctps", U2, 0.0002, "%/s"),
        bam("commanded_roll_rad"),
        enumerated("altitude_command_type", U1, ALTITUDE_COMMAND_TYPE),
        enumerated("heading_command_type", U1, HEADING_COMMAND_TYPE),
        enumerated("av_state", U1, AV_STATE),
        bam("thrust_direction_rad"),
        integer("thrust_pct", U1, "%"),
    ),
    3,
    ED3,
    "Ed 3 Table B1-60 (Ed 2 #104). Turn-rate LSB 0.0001 rad/s per the STD quote.",
)

AIR_AND_GROUND_RELATIVE_STATES = MessageDef(
    3009,
    "Air and Ground Relative States",
    (
        time_field(),
        bam("angle_of_attack_rad"),
        bam("angle_of_sideslip_rad"),
        scaled("true_airspeed_mps", U2, 0.05, "m/s"),
        scaled("indicated_airspeed_mps", U2, 0.05, "m/s"),
        scaled("outside_air_temp_k", U2, 0.5, "K"),
        _mps005("u_wind_mps"),
        _mps005("v_wind_mps"),
        scaled("altimeter_setting_pa", U2, 10.0, "Pa"),
        _m02("barometric_altitude_m"),
        _mps005("barometric_altitude_rate_mps"),
        _m02("pressure_altitude_m"),
        _m02("agl_altitude_m"),
        _m02("wgs84_altitude_m"),
        _mps005("u_ground_mps"),
        _mps005("v_ground_mps"),
    ),
    2,
    ED3,
    "Ed 3 Table B1-67 (Ed 2 #102).",
)

# --- Ed 2 field lists, Ed 3 encoding (Ed 2 numbers) -------------------------------------------

CUCS_AUTHORISATION_REQUEST = _msg(
    1,
    "CUCS Authorisation Request",
    ED2,
    integer("vsm_id", U4),
    integer("data_link_id", U4),
    integer("vehicle_type", U2),
    integer("vehicle_subtype", U2),
    bitmap("requested_handover_loi", U1, LOI_BITS),
    bitmap("controlled_station", U4),
    enumerated("controlled_station_mode", U1, CONTROLLED_STATION_MODE_REQUEST),
    enumerated("wait_for_vehicle_data_link_transition", U1, WAIT_FOR_TRANSITION),
    doc="Ed 2 #1. Destination 0xFFFFFFFF + vsm_id 0xFFFFFFFF = discovery (reference §5.2).",
)

VEHICLE_ID = _msg(
    20,
    "Vehicle ID",
    ED2,
    integer("vsm_id", U4),
    integer("vehicle_id_update", U4),
    integer("vehicle_type", U2),
    integer("vehicle_subtype", U2),
    integer("owning_id", U1),
    chars("tail_number", 16),
    chars("mission_id", 20),
    chars("atc_call_sign", 32),
    integer("configuration_checksum", U2),
    doc="Ed 2 #20.",
)

VSM_AUTHORISATION_RESPONSE = _msg(
    21,
    "VSM Authorisation Response",
    ED2,
    integer("vsm_id", U4),
    integer("data_link_id", U4),
    bitmap("loi_authorized", U1, LOI_BITS),
    bitmap("loi_granted", U1, LOI_BITS),
    bitmap("controlled_station", U4),
    enumerated("controlled_station_mode", U1, CONTROLLED_STATION_MODE_RESPONSE),
    integer("vehicle_type", U2),
    integer("vehicle_subtype", U2),
    doc="Ed 2 #21.",
)

LOITER_CONFIGURATION = _msg(
    41,
    "Loiter Configuration",
    ED2,
    enumerated("loiter_type", U1, LOITER_TYPE),
    flt("loiter_radius_m", "m"),
    flt("loiter_length_m", "m"),
    flt("loiter_bearing_rad", "rad"),
    enumerated("loiter_direction", U1, LOITER_DIRECTION),
    flt("loiter_altitude_m", "m"),
    enumerated("altitude_type", U1, ALTITUDE_TYPE),
    flt("loiter_speed_mps", "m/s"),
    enumerated("speed_type", U1, SPEED_TYPE),
    doc="Ed 2 #41 (single source).",
)

VEHICLE_OPERATING_MODE_COMMAND = _msg(
    42,
    "Vehicle Operating Mode Command",
    ED2,
    enumerated("select_flight_path_control_mode", U1, FLIGHT_PATH_CONTROL_MODE),
    doc="Ed 2 #42.",
)

VEHICLE_STEERING_COMMAND = _msg(
    43,
    "Vehicle Steering Command",
    ED2,
    enumerated("altitude_command_type", U1, ALTITUDE_COMMAND_TYPE),
    flt("commanded_altitude_m", "m"),
    flt("commanded_vertical_speed_mps", "m/s"),
    enumerated("heading_command_type", U1, HEADING_COMMAND_TYPE),
    flt("commanded_heading_rad", "rad"),
    flt("commanded_course_rad", "rad"),
    flt("commanded_turn_rate_radps", "rad/s"),
    flt("commanded_roll_rate_radps", "rad/s"),
    flt("commanded_roll_rad", "rad"),
    flt("commanded_speed_mps", "m/s"),
    enumerated("speed_type", U1, SPEED_TYPE),
    integer("commanded_waypoint_number", U2),
    flt("altimeter_setting_pa", "Pa"),
    enumerated("altitude_type", U1, ALTITUDE_TYPE),
    *_latlon("loiter_position_"),
    doc="Ed 2 #43.",
)

FROM_TO_NEXT_WAYPOINT_STATES = _msg(
    110,
    "From-To-Next Waypoint States",
    ED2,
    enumerated("altitude_type", U1, ALTITUDE_TYPE),
    enumerated("speed_type", U1, SPEED_TYPE),
    *_latlon("from_waypoint_"),
    flt("from_waypoint_altitude_m", "m"),
    time_field("from_waypoint_time_s"),
    integer("from_waypoint_number", U2),
    *_latlon("to_waypoint_"),
    flt("to_waypoint_altitude_m", "m"),
    flt("to_waypoint_speed_mps", "m/s"),
    time_field("to_waypoint_time_s"),
    integer("to_waypoint_number", U2),
    *_latlon("next_waypoint_"),
    flt("next_waypoint_altitude_m", "m"),
    flt("next_waypoint_speed_mps", "m/s"),
    time_field("next_waypoint_time_s"),
    integer("next_waypoint_number", U2),
    doc="Ed 2 #110.",
)

PAYLOAD_STEERING_COMMAND = _msg(
    200,
    "Payload Steering Command",
    ED2,
    bitmap("station_number", U4),
    flt("set_centreline_azimuth_angle_rad", "rad"),
    flt("set_centreline_elevation_angle_rad", "rad"),
    enumerated("set_zoom", U1, SET_ZOOM),
    flt("set_horizontal_fov_rad", "rad"),
    flt("set_vertical_fov_rad", "rad"),
    flt("horizontal_slew_rate_radps", "rad/s"),
    flt("vertical_slew_rate_radps", "rad/s"),
    *_latlon(),
    flt("altitude_m", "m"),
    enumerated("altitude_type", U1, ALTITUDE_TYPE),
    enumerated("set_focus", U1, SET_FOCUS),
    enumerated("focus_type", U1, FOCUS_TYPE),
    doc="Ed 2 #200.",
)

EO_IR_LASER_PAYLOAD_COMMAND = _msg(
    201,
    "EO/IR/Laser Payload Command",
    ED2,
    bitmap("station_number", U4),
    bitmap("addressed_sensor", U1, ADDRESSED_SENSOR),
    enumerated("system_operating_mode", U1, SYSTEM_OPERATING_MODE),
    enumerated("set_eo_sensor_mode", U1, EO_SENSOR_MODE),
    enumerated("set_ir_polarity", U1, IR_POLARITY),
    enumerated("image_output", U1, IMAGE_OUTPUT),
    enumerated("set_eo_ir_pointing_mode", U1, POINTING_MODE),
    enumerated("fire_laser_pointer", U1),
    enumerated("select_laser_rangefinder_first_last_pulse", U1, FIRST_LAST_PULSE),
    integer("set_laser_designator_code", U2),
    enumerated("initiate_laser_designator", U1),
    enumerated("preplan_mode", U1, PREPLAN_MODE),
    doc="Ed 2 #201 (Skylight variant, without the later Fire Laser Rangefinder field).",
)

EO_IR_LASER_OPERATING_STATE = _msg(
    302,
    "EO/IR/Laser Operating State",
    ED2,
    bitmap("station_number", U4),
    bitmap("addressed_sensor", U1, ADDRESSED_SENSOR),
    enumerated("system_operating_mode_state", U1, SYSTEM_OPERATING_MODE),
    enumerated("eo_camera_status", U1, EO_SENSOR_MODE),
    enumerated("ir_polarity_status", U1, IR_POLARITY),
    enumerated("image_output_state", U1, IMAGE_OUTPUT),
    flt("actual_centreline_elevation_angle_rad", "rad"),
    flt("actual_vertical_fov_rad", "rad"),
    flt("actual_centreline_azimuth_angle_rad", "rad"),
    flt("actual_horizontal_fov_rad", "rad"),
    flt("actual_sensor_rotation_angle_rad", "rad"),
    enumerated("image_position", U1),
    *_latlon(),
    flt("altitude_m", "m"),
    enumerated("pointing_mode_state", U1, POINTING_MODE),
    enumerated("preplan_mode", U1, PREPLAN_MODE),
    flt("reported_range_m", "m"),
    enumerated("fire_laser_pointer_rangefinder_status", U1),
    enumerated("selected_laser_rangefinder_first_last_pulse", U1, FIRST_LAST_PULSE),
    integer("laser_designator_code", U2),
    enumerated("laser_designator_status", U1),
    doc="Ed 2 #302 (Skylight + ATAK order). Latitude/longitude = image centre.",
)

MISSION_UPLOAD_COMMAND = _msg(
    800,
    "Mission Upload Command",
    ED2,
    chars("mission_id", 20),
    enumerated("mission_plan_mode", U1, MISSION_PLAN_MODE),
    integer("waypoint_number", U2),
    doc="Ed 2 #800.",
)

AV_ROUTE = _msg(
    801,
    "AV Route",
    ED2,
    integer("initial_waypoint_number", U2),
    chars("route_id", 33),
    enumerated("route_type", U1, ROUTE_TYPE),
    doc="Ed 2 #801.",
)

AV_POSITION_WAYPOINT = _msg(
    802,
    "AV Position Waypoint",
    ED2,
    integer("waypoint_number", U2),
    *_latlon("waypoint_to_"),
    enumerated("location_type", U1, LOCATION_TYPE),
    flt("waypoint_to_altitude_m", "m"),
    enumerated("waypoint_altitude_type", U1, ALTITUDE_TYPE),
    flt("waypoint_to_speed_mps", "m/s"),
    enumerated("waypoint_speed_type", U1, WAYPOINT_SPEED_TYPE),
    integer("next_waypoint", U2),
    integer("contingency_waypoint_a", U2),
    integer("contingency_waypoint_b", U2),
    time_field("arrival_time_s"),
    enumerated("turn_type", U1, TURN_TYPE),
    doc="Ed 2 #802 (Skylight variant); absolute positions only (location_type 0).",
)

AV_LOITER_WAYPOINT = _msg(
    803,
    "AV Loiter Waypoint",
    ED2,
    integer("waypoint_number", U2),
    integer("waypoint_loiter_time_s", U2, "s"),
    enumerated("waypoint_loiter_type", U1, LOITER_TYPE),
    flt("loiter_radius_m", "m"),
    flt("loiter_length_m", "m"),
    flt("loiter_bearing_rad", "rad"),
    enumerated("loiter_direction", U1, LOITER_DIRECTION),
    doc="Ed 2 #803 (single source).",
)

MISSION_UPLOAD_DOWNLOAD_STATUS = _msg(
    900,
    "Mission Upload/Download Status",
    ED2,
    enumerated("status", U1, TRANSFER_STATUS),
    integer("percent_complete", U1, "%"),
    doc="Ed 2 #900.",
)

# --- Ed 4 field lists ---------------------------------------------------------------------------

HEARTBEAT = _msg(16002, "Heartbeat", ED4, doc="AEP-84 #16002: time stamp only.")

MESSAGE_ACKNOWLEDGEMENT = _msg(
    17000,
    "Message Acknowledgement",
    ED4,
    time_field("original_message_time_stamp_s"),
    integer("original_message_type", U2),
    enumerated("acknowledgement_type", U1, ACK_TYPE),
    doc="AEP-84 #17000; acknowledgement_type values are a test-bed definition (ACK_TYPE).",
)

# --- private messages (50000–65000) -------------------------------------------------------------

FORMATION_COMMAND = _msg(
    50001,
    "Formation Command",
    PRIV,
    chars("route_id", 33),
    integer("initial_waypoint_number", U2),
    enumerated("closed", U1, FLAG),
    integer("laps", U2),
    scaled("lead_in_m", U3, 0.1, "m"),
    time_field("reference_start_time_s"),
    scaled("speed_mps", U2, 0.05, "m/s"),
    integer("slot_count", U1),
    integer("leader_id", U4),
    scaled("consensus_gain_per_s", U2, 0.0001, "1/s"),
    doc="Fly the formation along the route (sent as #801/#802); laps 0 = unlimited.",
)

FORMATION_SLOT = _msg(
    50002,
    "Formation Slot",
    PRIV,
    integer("uav_id", U4),
    integer("slot_index", U1),
    _m02("along_m"),
    _m02("cross_m"),
    doc="One per UAV: Frenet-frame slot offsets, cross-track positive to the left.",
)

TARGET_REPORT = _msg(
    50003,
    "Target Report",
    PRIV,
    integer("reporter_id", U4),
    chars("target_id", 16),
    *_latlon(),
    doc="A UAV's detection of a target at the time stamp.",
)

OBSTACLE_TRACK = _msg(
    50004,
    "Obstacle Track",
    PRIV,
    chars("track_id", 16),
    *_latlon(),
    _mps005("velocity_north_mps"),
    _mps005("velocity_east_mps"),
    scaled("radius_m", U3, 0.02, "m"),
    enumerated("is_uav", U1, FLAG),
    doc="Sensed circular obstacle (or another UAV) with its velocity.",
)

SENSING_LINK_STATE = _msg(
    50005,
    "Sensing Link State",
    PRIV,
    integer("receiver_id", U4),
    bitmap("sources_heard", U4),
    enumerated("leader_access", U1, FLAG),
    doc="Row i of the sensing matrix S(t): bit j−1 set ⇔ receiver hears UAV j.",
)

TOUR_COMPLETE = _msg(50006, "Tour Complete", PRIV, integer("uav_id", U4), doc="Search tour done.")

REFERENCE_BEACON = _msg(50007, "Reference Beacon", PRIV, doc="Route-reference holder's tick.")

SEARCH_PARAMETERS = _msg(
    50008,
    "Search Parameters",
    PRIV,
    scaled("accept_radius_m", U3, 0.02, "m"),
    integer("waypoint_count", U2),
    doc="Leads a coverage tour upload (#800 + #802 …): the waypoint acceptance radius.",
)

OBSTACLE_TRACK_SET = _msg(
    50009,
    "Obstacle Track Set",
    PRIV,
    integer("track_count", U2),
    doc="Leads a complete set of #50004 tracks for one UAV; 0 = nothing within sensing range.",
)

AGENT_TICK = _msg(
    50010,
    "Agent Tick",
    PRIV,
    integer("tick", U4),
    integer("expected_datagrams", U2),
    integer("agent_key", U4),
    doc="Simulator → an agent in its own process: act now (its own state came in the #4000).",
)

AGENT_TICK_DONE = _msg(
    50011,
    "Agent Tick Done",
    PRIV,
    integer("tick", U4),
    integer("datagrams_sent", U2),
    integer("planner_fallbacks", U4),
    integer("agent_key", U4),
    doc="Agent → simulator: its command (#43) for the tick and how many datagrams it sent.",
)

LOST_LINK_BEHAVIOUR = _msg(
    50012,
    "Lost Link Behaviour",
    PRIV,
    enumerated("behaviour", U1, {0: "continue", 1: "loiter", 2: "return"}),
    integer("timeout_s", U2, "s"),
    doc="What the UAV does after timeout_s without a #16002 heartbeat from the GCS.",
)

ALL_MESSAGES: tuple[MessageDef, ...] = (
    CUCS_AUTHORISATION_REQUEST,
    VEHICLE_ID,
    VSM_AUTHORISATION_RESPONSE,
    LOITER_CONFIGURATION,
    VEHICLE_OPERATING_MODE_COMMAND,
    VEHICLE_STEERING_COMMAND,
    FROM_TO_NEXT_WAYPOINT_STATES,
    PAYLOAD_STEERING_COMMAND,
    EO_IR_LASER_PAYLOAD_COMMAND,
    EO_IR_LASER_OPERATING_STATE,
    MISSION_UPLOAD_COMMAND,
    AV_ROUTE,
    AV_POSITION_WAYPOINT,
    AV_LOITER_WAYPOINT,
    MISSION_UPLOAD_DOWNLOAD_STATUS,
    VEHICLE_OPERATING_STATES,
    AIR_AND_GROUND_RELATIVE_STATES,
    INERTIAL_STATES,
    HEARTBEAT,
    MESSAGE_ACKNOWLEDGEMENT,
    FORMATION_COMMAND,
    FORMATION_SLOT,
    TARGET_REPORT,
    OBSTACLE_TRACK,
    SENSING_LINK_STATE,
    TOUR_COMPLETE,
    REFERENCE_BEACON,
    SEARCH_PARAMETERS,
    OBSTACLE_TRACK_SET,
    AGENT_TICK,
    AGENT_TICK_DONE,
    LOST_LINK_BEHAVIOUR,
)

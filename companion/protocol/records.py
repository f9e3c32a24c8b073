"""Typed records for the MAVLink messages the daemon and sim_bridge use.

Theory of operation
-------------------
One small frozen dataclass per MAVLink message, registered under the
message's name with :func:`message`. Field names carry their units
(``lat_deg``, ``alt_m``, ``velocity_north_m_s``); how each maps onto the
scaled MAVLink integer lives in :data:`companion.protocol.fields.FIELD_TABLE`,
not here. Fields that are the same on both sides (ids, enums, flags) keep
MAVLink's names. Defaults are what an autopilot sends when it has nothing
better, so a record can be built from the few fields that matter.

Frames: ``velocity_*_m_s`` in GLOBAL_POSITION_INT and position targets are in
north-east-down; ADSB ``vertical_velocity_m_s`` is positive *up* (as MAVLink
defines it); headings are degrees clockwise from north at the MAVLink edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

NAN = math.nan

#: message name -> record class, and record class -> message name.
RECORD_TYPES: dict[str, type] = {}


def message(name: str):
    """Register a record class as the typed form of MAVLink message ``name``."""

    def register(cls):
        cls.MESSAGE = name
        RECORD_TYPES[name] = cls
        return cls

    return register


def record_fields(cls) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls))


# --- status and telemetry -------------------------------------------------------------

@message("HEARTBEAT")
@dataclass(frozen=True, slots=True, kw_only=True)
class Heartbeat:
    type: int = 0  # MAV_TYPE
    autopilot: int = 0  # MAV_AUTOPILOT
    base_mode: int = 0  # MAV_MODE_FLAG bits
    custom_mode: int = 0
    system_status: int = 0  # MAV_STATE
    mavlink_version: int = 3


@message("SYS_STATUS")
@dataclass(frozen=True, slots=True, kw_only=True)
class SysStatus:
    onboard_control_sensors_present: int = 0
    onboard_control_sensors_enabled: int = 0
    onboard_control_sensors_health: int = 0
    load: int = 0  # per mille
    voltage_battery_v: float | None = None
    current_battery_a: float | None = None
    battery_remaining_pct: float | None = None
    drop_rate_comm: int = 0
    errors_comm: int = 0


@message("SYSTEM_TIME")
@dataclass(frozen=True, slots=True, kw_only=True)
class SystemTime:
    time_unix_usec: int = 0
    time_boot_ms: int = 0


@message("GPS_RAW_INT")
@dataclass(frozen=True, slots=True, kw_only=True)
class GpsRawInt:
    time_usec: int = 0
    fix_type: int = 0  # GPS_FIX_TYPE
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0  # AMSL
    hdop: float | None = None
    vdop: float | None = None
    ground_speed_m_s: float | None = None
    course_deg: float | None = None
    satellites_visible: int | None = None


@message("GLOBAL_POSITION_INT")
@dataclass(frozen=True, slots=True, kw_only=True)
class GlobalPositionInt:
    time_boot_ms: int = 0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0  # AMSL
    relative_alt_m: float = 0.0  # above home
    velocity_north_m_s: float = 0.0
    velocity_east_m_s: float = 0.0
    velocity_down_m_s: float = 0.0
    heading_deg: float | None = None


@message("LOCAL_POSITION_NED")
@dataclass(frozen=True, slots=True, kw_only=True)
class LocalPositionNed:
    time_boot_ms: int = 0
    north_m: float = 0.0
    east_m: float = 0.0
    down_m: float = 0.0
    velocity_north_m_s: float = 0.0
    velocity_east_m_s: float = 0.0
    velocity_down_m_s: float = 0.0


@message("ATTITUDE")
@dataclass(frozen=True, slots=True, kw_only=True)
class Attitude:
    time_boot_ms: int = 0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    roll_rate_rad_s: float = 0.0
    pitch_rate_rad_s: float = 0.0
    yaw_rate_rad_s: float = 0.0


@message("VFR_HUD")
@dataclass(frozen=True, slots=True, kw_only=True)
class VfrHud:
    airspeed_m_s: float = 0.0
    groundspeed_m_s: float = 0.0
    heading_deg: float = 0.0
    throttle_pct: float = 0.0
    alt_m: float = 0.0  # AMSL
    climb_m_s: float = 0.0


@message("HOME_POSITION")
@dataclass(frozen=True, slots=True, kw_only=True)
class HomePosition:
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0  # AMSL
    north_m: float = 0.0
    east_m: float = 0.0
    down_m: float = 0.0
    q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    time_usec: int = 0


@message("NAV_CONTROLLER_OUTPUT")
@dataclass(frozen=True, slots=True, kw_only=True)
class NavControllerOutput:
    nav_roll_deg: float = 0.0
    nav_pitch_deg: float = 0.0
    nav_bearing_deg: float = 0.0
    target_bearing_deg: float = 0.0  # to the current target point
    wp_distance_m: float = 0.0
    alt_error_m: float = 0.0
    airspeed_error_m_s: float = 0.0
    crosstrack_error_m: float = 0.0


@message("EXTENDED_SYS_STATE")
@dataclass(frozen=True, slots=True, kw_only=True)
class ExtendedSysState:
    vtol_state: int = 0  # MAV_VTOL_STATE
    landed_state: int = 0  # MAV_LANDED_STATE


@message("STATUSTEXT")
@dataclass(frozen=True, slots=True, kw_only=True)
class StatusText:
    severity: int = 6  # MAV_SEVERITY_INFO
    text: str = ""


@message("AUTOPILOT_VERSION")
@dataclass(frozen=True, slots=True, kw_only=True)
class AutopilotVersion:
    capabilities: int = 0
    flight_sw_version: int = 0
    middleware_sw_version: int = 0
    os_sw_version: int = 0
    board_version: int = 0
    flight_custom_version: tuple[int, ...] = (0,) * 8
    middleware_custom_version: tuple[int, ...] = (0,) * 8
    os_custom_version: tuple[int, ...] = (0,) * 8
    vendor_id: int = 0
    product_id: int = 0
    uid: int = 0
    uid2: tuple[int, ...] = (0,) * 18


@message("TIMESYNC")
@dataclass(frozen=True, slots=True, kw_only=True)
class Timesync:
    tc1: int = 0  # ns
    ts1: int = 0  # ns


@message("MESSAGE_INTERVAL")
@dataclass(frozen=True, slots=True, kw_only=True)
class MessageInterval:
    message_id: int = 0
    interval_us: int = 0  # -1: disabled, 0: not available


# --- traffic ---------------------------------------------------------------------------

@message("ADSB_VEHICLE")
@dataclass(frozen=True, slots=True, kw_only=True)
class AdsbVehicle:
    icao_address: int = 0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    altitude_type: int = 0  # ADSB_ALTITUDE_TYPE: 0 pressure (QNH), 1 geometric
    altitude_m: float = 0.0
    heading_deg: float | None = None  # course over ground
    horizontal_velocity_m_s: float | None = None
    vertical_velocity_m_s: float = 0.0  # positive up
    callsign: str = ""
    emitter_type: int = 0  # ADSB_EMITTER_TYPE
    tslc_s: float = 0.0
    flags: int = 0  # ADSB_FLAGS
    squawk: int = 0


@message("COLLISION")
@dataclass(frozen=True, slots=True, kw_only=True)
class Collision:
    """A threat a collision-avoidance component is acting on (threat level NONE: no longer)."""

    src: int = 0  # MAV_COLLISION_SRC: 0 ADS-B, 1 MAVLink GPS_GLOBAL_INT
    id: int = 0  # ICAO address or MAVLink system id
    action: int = 0  # MAV_COLLISION_ACTION
    threat_level: int = 0  # MAV_COLLISION_THREAT_LEVEL
    time_to_minimum_delta_s: float = 0.0
    altitude_minimum_delta_m: float = 0.0
    horizontal_minimum_delta_m: float = 0.0


# --- commands --------------------------------------------------------------------------

@message("COMMAND_LONG")
@dataclass(frozen=True, slots=True, kw_only=True)
class CommandLong:
    target_system: int = 0
    target_component: int = 0
    command: int = 0  # MAV_CMD
    confirmation: int = 0
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    param5: float = 0.0
    param6: float = 0.0
    param7: float = 0.0


@message("COMMAND_INT")
@dataclass(frozen=True, slots=True, kw_only=True)
class CommandInt:
    """``x``/``y``: latitude/longitude in degrees in global frames, metres in local frames."""

    target_system: int = 0
    target_component: int = 0
    frame: int = 0  # MAV_FRAME
    command: int = 0
    current: int = 0
    autocontinue: int = 0
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


@message("COMMAND_ACK")
@dataclass(frozen=True, slots=True, kw_only=True)
class CommandAck:
    command: int = 0
    result: int = 0  # MAV_RESULT
    progress: int = 0
    result_param2: int = 0
    target_system: int = 0
    target_component: int = 0


@message("SET_MODE")
@dataclass(frozen=True, slots=True, kw_only=True)
class SetMode:
    target_system: int = 0
    base_mode: int = 0
    custom_mode: int = 0


@message("REQUEST_DATA_STREAM")
@dataclass(frozen=True, slots=True, kw_only=True)
class RequestDataStream:
    target_system: int = 0
    target_component: int = 0
    req_stream_id: int = 0
    req_message_rate: int = 0  # Hz
    start_stop: int = 0


# --- guided targets --------------------------------------------------------------------

@message("SET_POSITION_TARGET_GLOBAL_INT")
@dataclass(frozen=True, slots=True, kw_only=True)
class SetPositionTargetGlobalInt:
    """NED velocities/accelerations; ``type_mask`` bits set mean "ignore this field"."""

    time_boot_ms: int = 0
    target_system: int = 0
    target_component: int = 0
    coordinate_frame: int = 6  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    type_mask: int = 0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0  # meaning depends on coordinate_frame
    velocity_north_m_s: float = 0.0
    velocity_east_m_s: float = 0.0
    velocity_down_m_s: float = 0.0
    accel_north_m_s2: float = 0.0
    accel_east_m_s2: float = 0.0
    accel_down_m_s2: float = 0.0
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0


@message("POSITION_TARGET_GLOBAL_INT")
@dataclass(frozen=True, slots=True, kw_only=True)
class PositionTargetGlobalInt:
    time_boot_ms: int = 0
    coordinate_frame: int = 6
    type_mask: int = 0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    velocity_north_m_s: float = 0.0
    velocity_east_m_s: float = 0.0
    velocity_down_m_s: float = 0.0
    accel_north_m_s2: float = 0.0
    accel_east_m_s2: float = 0.0
    accel_down_m_s2: float = 0.0
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0


@message("SET_POSITION_TARGET_LOCAL_NED")
@dataclass(frozen=True, slots=True, kw_only=True)
class SetPositionTargetLocalNed:
    time_boot_ms: int = 0
    target_system: int = 0
    target_component: int = 0
    coordinate_frame: int = 1  # MAV_FRAME_LOCAL_NED
    type_mask: int = 0
    north_m: float = 0.0
    east_m: float = 0.0
    down_m: float = 0.0
    velocity_north_m_s: float = 0.0
    velocity_east_m_s: float = 0.0
    velocity_down_m_s: float = 0.0
    accel_north_m_s2: float = 0.0
    accel_east_m_s2: float = 0.0
    accel_down_m_s2: float = 0.0
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0


# --- mission protocol ------------------------------------------------------------------

@message("MISSION_COUNT")
@dataclass(frozen=True, slots=True, kw_only=True)
class MissionCount:
    target_system: int = 0
    target_component: int = 0
    count: int = 0
    mission_type: int = 0  # MAV_MISSION_TYPE


@message("MISSION_REQUEST_INT")
@dataclass(frozen=True, slots=True, kw_only=True)
class MissionRequestInt:
    target_system: int = 0
    target_component: int = 0
    seq: int = 0
    mission_type: int = 0


@message("MISSION_REQUEST")
@dataclass(frozen=True, slots=True, kw_only=True)
class MissionRequest:
    """Deprecated float form of MISSION_REQUEST_INT; still sent by old clients."""

    target_system: int = 0
    target_component: int = 0
    seq: int = 0
    mission_type: int = 0


@message("MISSION_ITEM_INT")
@dataclass(frozen=True, slots=True, kw_only=True)
class MissionItemInt:
    """``x``/``y``: latitude/longitude in degrees in global frames, metres in local frames."""

    target_system: int = 0
    target_component: int = 0
    seq: int = 0
    frame: int = 6  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    command: int = 16  # MAV_CMD_NAV_WAYPOINT
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    mission_type: int = 0


@message("MISSION_ITEM")
@dataclass(frozen=True, slots=True, kw_only=True)
class MissionItem:
    """Deprecated float form of MISSION_ITEM_INT (x/y are plain floats)."""

    target_system: int = 0
    target_component: int = 0
    seq: int = 0
    frame: int = 3
    command: int = 16
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    mission_type: int = 0


@message("MISSION_ACK")
@dataclass(frozen=True, slots=True, kw_only=True)
class MissionAck:
    target_system: int = 0
    target_component: int = 0
    type: int = 0  # MAV_MISSION_RESULT
    mission_type: int = 0


@message("MISSION_REQUEST_LIST")
@dataclass(frozen=True, slots=True, kw_only=True)
class MissionRequestList:
    target_system: int = 0
    target_component: int = 0
    mission_type: int = 0


@message("MISSION_CLEAR_ALL")
@dataclass(frozen=True, slots=True, kw_only=True)
class MissionClearAll:
    target_system: int = 0
    target_component: int = 0
    mission_type: int = 0


@message("MISSION_SET_CURRENT")
@dataclass(frozen=True, slots=True, kw_only=True)
class MissionSetCurrent:
    target_system: int = 0
    target_component: int = 0
    seq: int = 0


@message("MISSION_CURRENT")
@dataclass(frozen=True, slots=True, kw_only=True)
class MissionCurrent:
    seq: int = 0
    total: int = 0
    mission_state: int = 0  # MISSION_STATE
    mission_mode: int = 0


@message("MISSION_ITEM_REACHED")
@dataclass(frozen=True, slots=True, kw_only=True)
class MissionItemReached:
    seq: int = 0


# --- parameters ------------------------------------------------------------------------

@message("PARAM_REQUEST_LIST")
@dataclass(frozen=True, slots=True, kw_only=True)
class ParamRequestList:
    target_system: int = 0
    target_component: int = 0


@message("PARAM_REQUEST_READ")
@dataclass(frozen=True, slots=True, kw_only=True)
class ParamRequestRead:
    target_system: int = 0
    target_component: int = 0
    param_id: str = ""
    param_index: int = -1


@message("PARAM_SET")
@dataclass(frozen=True, slots=True, kw_only=True)
class ParamSet:
    target_system: int = 0
    target_component: int = 0
    param_id: str = ""
    param_value: float = 0.0
    param_type: int = 9  # MAV_PARAM_TYPE_REAL32


@message("PARAM_VALUE")
@dataclass(frozen=True, slots=True, kw_only=True)
class ParamValue:
    param_id: str = ""
    param_value: float = 0.0
    param_type: int = 9
    param_count: int = 0
    param_index: int = 0


__all__ = ["RECORD_TYPES", "message", "record_fields"] + [cls.__name__ for cls in RECORD_TYPES.values()]

"""Builders for the commands and targets a companion sends an ArduPilot vehicle.

Theory of operation
-------------------
Small functions that return records (never bytes), with units in the
argument names and degrees only where MAVLink wants them. The type masks say
"use only these fields", so a caller cannot forget an ignore bit. Used by the
daemon to steer the vehicle and by the tests to drive sim_bridge.
"""

from __future__ import annotations

import math

from companion.protocol import constants as C
from companion.protocol.records import CommandInt, CommandLong, SetPositionTargetGlobalInt, SetPositionTargetLocalNed

_ALL_IGNORED = 0b110111111111  # x y z vx vy vz ax ay az yaw yaw_rate (bit 9 force: off)
POSITION_ONLY = _ALL_IGNORED & ~0b111
VELOCITY_ONLY = _ALL_IGNORED & ~0b111000
ALTITUDE_ONLY = _ALL_IGNORED & ~C.POSITION_TARGET_TYPEMASK_Z_IGNORE


def command_long(command: int, *params: float, target_system: int = 1, target_component: int = 1) -> CommandLong:
    if len(params) > 7:
        raise ValueError(f"COMMAND_LONG {command}: {len(params)} params, at most 7")
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    return CommandLong(target_system=target_system, target_component=target_component, command=command,
                       param1=p[0], param2=p[1], param3=p[2], param4=p[3], param5=p[4], param6=p[5], param7=p[6])


def reposition(lat_deg: float, lon_deg: float, alt_m: float, frame: int = C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
               speed_m_s: float = -1.0, change_mode: bool = True, target_system: int = 1) -> CommandInt:
    """MAV_CMD_DO_REPOSITION as COMMAND_INT (``alt_m`` in ``frame``; relative to home by default)."""
    flags = C.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE if change_mode else 0
    return CommandInt(target_system=target_system, target_component=1, frame=frame, command=C.MAV_CMD_DO_REPOSITION, current=0, autocontinue=0, param1=speed_m_s, param2=flags, param3=0.0, param4=math.nan,
                      x=lat_deg, y=lon_deg, z=alt_m)


def change_heading(course_deg: float, target_system: int = 1) -> CommandLong:
    """MAV_CMD_GUIDED_CHANGE_HEADING (plane, GUIDED): fly this course over ground, degrees from north."""
    return command_long(C.MAV_CMD_GUIDED_CHANGE_HEADING, 0, course_deg % 360.0, target_system=target_system)


def altitude_target(alt_m: float, frame: int = C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, target_system: int = 1,
                    time_boot_ms: int = 0) -> SetPositionTargetGlobalInt:
    """SET_POSITION_TARGET_GLOBAL_INT carrying only an altitude: what ArduPlane takes in GUIDED."""
    return SetPositionTargetGlobalInt(time_boot_ms=time_boot_ms, target_system=target_system, target_component=1, coordinate_frame=frame, type_mask=ALTITUDE_ONLY, lat_deg=0.0, lon_deg=0.0, alt_m=alt_m)


def position_target(lat_deg: float, lon_deg: float, alt_m: float, frame: int = C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    target_system: int = 1, time_boot_ms: int = 0) -> SetPositionTargetGlobalInt:
    """SET_POSITION_TARGET_GLOBAL_INT with a position only (copter GUIDED)."""
    return SetPositionTargetGlobalInt(time_boot_ms=time_boot_ms, target_system=target_system, target_component=1, coordinate_frame=frame, type_mask=POSITION_ONLY, lat_deg=lat_deg, lon_deg=lon_deg, alt_m=alt_m)


def velocity_target(velocity_north_m_s: float, velocity_east_m_s: float, velocity_down_m_s: float = 0.0,
                    target_system: int = 1, time_boot_ms: int = 0) -> SetPositionTargetLocalNed:
    """SET_POSITION_TARGET_LOCAL_NED with a NED velocity only (copter GUIDED; repeat within 3 s)."""
    return SetPositionTargetLocalNed(time_boot_ms=time_boot_ms, target_system=target_system, target_component=1, coordinate_frame=C.MAV_FRAME_LOCAL_NED, type_mask=VELOCITY_ONLY, north_m=0.0, east_m=0.0,
                                     down_m=0.0, velocity_north_m_s=velocity_north_m_s, velocity_east_m_s=velocity_east_m_s, velocity_down_m_s=velocity_down_m_s)

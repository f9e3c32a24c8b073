"""The records guidance sends to steer and to report: built here from plain numbers. Pure.

* :func:`velocity_target`: SET_POSITION_TARGET_GLOBAL_INT with a NED velocity along the heading and the yaw
  (a copter; every PX4 vehicle), with a climb towards the leg's altitude (:func:`climb_rate`).
* :func:`change_heading`: MAV_CMD_GUIDED_CHANGE_HEADING (43002) as COMMAND_INT, course over ground, with the
  centripetal acceleration the turn-rate limit allows (ArduPlane), and :func:`altitude_target`, the
  SET_POSITION_TARGET_GLOBAL_INT whose altitude is what ArduPlane takes from it.
* :func:`reposition`: MAV_CMD_DO_REPOSITION to a point (ArduPlane without GUIDED_CHANGE_HEADING).
* :func:`collision`: COLLISION (247) about a track, with its closest approach on straight lines.

When each is sent is :class:`~companion.daemon.guidance.Guidance`'s to decide.
"""

from __future__ import annotations

import math

import numpy as np

from companion.core.geometry import wrap_angle
from companion.daemon.traffic import TrafficSnapshot
from companion.protocol import Collision, CommandInt, SetPositionTargetGlobalInt
from companion.protocol import constants as C
from companion.protocol.commands import ALTITUDE_ONLY

#: Copter: use vx vy vz and yaw; ignore position, acceleration and yaw rate.
VELOCITY_YAW_MASK = (C.POSITION_TARGET_TYPEMASK_X_IGNORE | C.POSITION_TARGET_TYPEMASK_Y_IGNORE
                     | C.POSITION_TARGET_TYPEMASK_Z_IGNORE | C.POSITION_TARGET_TYPEMASK_AX_IGNORE
                     | C.POSITION_TARGET_TYPEMASK_AY_IGNORE | C.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                     | C.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
HEADING_TYPE_COURSE_OVER_GROUND = 0
#: The climb rate commanded per metre below the leg's altitude (1/s), up to the vehicle's limit.
ALTITUDE_GAIN_1_S = 0.5


def _time_boot_ms(now_s: float) -> int:
    return int(now_s * 1000) & 0xFFFFFFFF


def climb_rate(target_alt_m: float, alt_m: float, max_climb_rate_m_s: float) -> float:
    """Towards ``target_alt_m`` at :data:`ALTITUDE_GAIN_1_S`, within +-``max_climb_rate_m_s``."""
    return max(-max_climb_rate_m_s, min(max_climb_rate_m_s, ALTITUDE_GAIN_1_S * (target_alt_m - alt_m)))


def velocity_target(now_s: float, heading_rad: float, speed_m_s: float, climb_m_s: float, target_system: int,
                    target_component: int) -> SetPositionTargetGlobalInt:
    """Fly ``heading_rad`` (clockwise from north) at ``speed_m_s``, climbing at ``climb_m_s``, yaw along it."""
    return SetPositionTargetGlobalInt(
        time_boot_ms=_time_boot_ms(now_s), target_system=target_system, target_component=target_component,
        coordinate_frame=C.MAV_FRAME_GLOBAL_INT, type_mask=VELOCITY_YAW_MASK,
        velocity_north_m_s=speed_m_s * math.cos(heading_rad), velocity_east_m_s=speed_m_s * math.sin(heading_rad),
        velocity_down_m_s=-climb_m_s, yaw_rad=float(wrap_angle(heading_rad)))


def reposition(lat_deg: float, lon_deg: float, alt_m: float, target_system: int, target_component: int) -> CommandInt:
    """DO_REPOSITION to a point (AMSL altitude), changing to GUIDED if need be, at the default speed."""
    return CommandInt(target_system=target_system, target_component=target_component, frame=C.MAV_FRAME_GLOBAL_INT,
                      command=C.MAV_CMD_DO_REPOSITION, param1=-1.0, param2=C.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE,
                      param4=math.nan, x=lat_deg, y=lon_deg, z=alt_m)


def change_heading(heading_rad: float, accel_m_s2: float, target_system: int, target_component: int) -> CommandInt:
    """GUIDED_CHANGE_HEADING to the course ``heading_rad``, turning with at most ``accel_m_s2``."""
    course_deg = math.degrees(heading_rad) % 360.0
    if course_deg >= 360.0:
        course_deg = 0.0
    return CommandInt(target_system=target_system, target_component=target_component, frame=C.MAV_FRAME_GLOBAL_INT,
                      command=C.MAV_CMD_GUIDED_CHANGE_HEADING, param1=HEADING_TYPE_COURSE_OVER_GROUND,
                      param2=course_deg, param3=accel_m_s2)


def altitude_target(now_s: float, alt_m: float, target_system: int,
                    target_component: int) -> SetPositionTargetGlobalInt:
    """The altitude (AMSL) alone, as ArduPlane takes it in GUIDED."""
    return SetPositionTargetGlobalInt(time_boot_ms=_time_boot_ms(now_s), target_system=target_system,
                                      target_component=target_component, coordinate_frame=C.MAV_FRAME_GLOBAL_INT,
                                      type_mask=ALTITUDE_ONLY, alt_m=alt_m)


def collision(key: tuple, snapshot: TrafficSnapshot, fix, over: bool = False) -> Collision:
    """COLLISION about the track ``key`` (``("adsb", icao)`` or another kind with a MAVLink system id): the
    time to its closest approach and the misses there, from ``fix`` (an OwnshipFix, or None) and the
    snapshot's straight-line tracks (zeros when either is missing). ``over``: threat level NONE, no action."""
    kind, ident = key
    src = C.MAV_COLLISION_SRC_ADSB if kind == "adsb" else C.MAV_COLLISION_SRC_MAVLINK_GPS_GLOBAL_INT
    tcpa = dz = dh = 0.0
    if key in snapshot.keys and fix is not None:
        j = snapshot.keys.index(key)
        tr = snapshot.traffic
        p = tr.position_ne_m[j] - fix.position_ne_m
        v = tr.velocity_ne_m_s[j] - np.array([fix.velocity_north_m_s, fix.velocity_east_m_s])
        vv = float(v @ v)
        tcpa = max(0.0, -float(p @ v) / vv) if vv > 1e-9 else 0.0
        dh = float(np.hypot(*(p + v * tcpa)))
        dz = float(tr.alt_m[j] - fix.alt_m + (tr.climb_m_s[j] - fix.climb_m_s) * tcpa)
    action, level = ((C.MAV_COLLISION_ACTION_NONE, C.MAV_COLLISION_THREAT_LEVEL_NONE) if over else
                     (C.MAV_COLLISION_ACTION_MOVE_HORIZONTALLY, C.MAV_COLLISION_THREAT_LEVEL_HIGH))
    return Collision(src=src, id=ident, action=action, threat_level=level, time_to_minimum_delta_s=tcpa,
                     altitude_minimum_delta_m=dz, horizontal_minimum_delta_m=dh)

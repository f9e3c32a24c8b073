"""MAVSDK's plugin objects -> the protocol records the daemon works with. Pure, no mavsdk import.

Theory of operation
-------------------
The PX4 backend (:mod:`companion.daemon.mavsdk_link`) reads the vehicle through MAVSDK's
telemetry, transponder and mission_raw plugins, which hand out decoded objects (degrees,
metres, m/s; ``mission_raw`` items keep MAVLink's degE7 integers). These functions turn them
into the same records a MAVLink link decodes (:class:`Heartbeat`, :class:`GlobalPositionInt`,
:class:`AdsbVehicle`, :class:`MissionItemInt`, ...), so that the session, the traffic table
and guidance cannot tell the two backends apart. The objects are read by attribute name only
(duck typing), so this module and its tests need no MAVSDK.

What MAVSDK drops, and how it is filled in:

* HEARTBEAT: MAVSDK gives the flight mode by name (``FlightMode``) and the armed state; the
  record carries PX4's custom mode for that name, MAV_AUTOPILOT_PX4 and the configured
  vehicle's MAV_TYPE.
* GLOBAL_POSITION_INT: position, velocity and heading come as three streams without a
  timestamp; the record takes the autopilot's clock from the latest ATTITUDE (``EulerAngle.
  timestamp_us`` is its ``time_boot_ms``).
* ADSB_VEHICLE: MAVSDK passes no validity flags. A value is taken as valid when it is finite;
  the traffic table then applies its usual range checks.
* MISSION_CURRENT: from ``MissionProgress`` (current, total) and the flight mode: COMPLETE when
  current reaches total, ACTIVE while in MISSION, PAUSED otherwise.
"""

from __future__ import annotations

import math

from companion.protocol import constants as C
from companion.protocol import px4
from companion.protocol.records import (
    AdsbVehicle,
    Attitude,
    GlobalPositionInt,
    Heartbeat,
    HomePosition,
    MissionCurrent,
    MissionItemInt,
)

#: MAVSDK ``FlightMode`` names that differ from PX4's own (see px4.MODES).
_FLIGHT_MODE_ALIASES = {"RETURN_TO_LAUNCH": "RTL"}
_GLOBAL_INT_FRAMES = frozenset({C.MAV_FRAME_GLOBAL_INT, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})


def flight_mode_custom_mode(name: str) -> int:
    """PX4's HEARTBEAT custom_mode for a MAVSDK ``FlightMode`` name; 0 for UNKNOWN or one PX4 lacks."""
    pair = px4.MODES.get(_FLIGHT_MODE_ALIASES.get(name, name))
    return px4.custom_mode(*pair) if pair else 0


def heartbeat(flight_mode_name: str, armed: bool, vehicle: str) -> Heartbeat:
    base = C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (C.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return Heartbeat(type=C.MAV_TYPES[vehicle], autopilot=px4.MAV_AUTOPILOT_PX4, base_mode=base, custom_mode=flight_mode_custom_mode(flight_mode_name),
                     system_status=C.MAV_STATE_ACTIVE)


def attitude(euler) -> Attitude:
    """telemetry.EulerAngle (degrees; ``timestamp_us`` is ATTITUDE's time_boot_ms) as ATTITUDE."""
    return Attitude(time_boot_ms=(int(euler.timestamp_us) // 1000) & 0xFFFFFFFF, roll_rad=math.radians(euler.roll_deg),
                    pitch_rad=math.radians(euler.pitch_deg), yaw_rad=math.radians(euler.yaw_deg))


def global_position(time_boot_ms: int, position, velocity_ned, heading_deg: float | None) -> GlobalPositionInt:
    """``position``: telemetry.Position; ``velocity_ned``: telemetry.VelocityNed (or None: still)."""
    vn = ve = vd = 0.0
    if velocity_ned is not None:
        vn, ve, vd = velocity_ned.north_m_s, velocity_ned.east_m_s, velocity_ned.down_m_s
    heading = heading_deg if heading_deg is not None and math.isfinite(heading_deg) else None
    return GlobalPositionInt(time_boot_ms=int(time_boot_ms) & 0xFFFFFFFF, lat_deg=position.latitude_deg, lon_deg=position.longitude_deg,
                             alt_m=position.absolute_altitude_m, relative_alt_m=position.relative_altitude_m, velocity_north_m_s=vn, velocity_east_m_s=ve, velocity_down_m_s=vd, heading_deg=heading)


def home_position(home) -> HomePosition:
    return HomePosition(lat_deg=home.latitude_deg, lon_deg=home.longitude_deg, alt_m=home.absolute_altitude_m)


def adsb_vehicle(vehicle) -> AdsbVehicle:
    """transponder.AdsbVehicle as the ADSB_VEHICLE record, flags rebuilt from finiteness."""
    def finite(x) -> bool:
        return x is not None and math.isfinite(x)

    lat, lon, alt = vehicle.latitude_deg, vehicle.longitude_deg, vehicle.absolute_altitude_m
    heading, speed, climb = vehicle.heading_deg, vehicle.horizontal_velocity_m_s, vehicle.vertical_velocity_m_s
    flags = ((C.ADSB_FLAGS_VALID_COORDS if finite(lat) and finite(lon) else 0)
             | (C.ADSB_FLAGS_VALID_ALTITUDE if finite(alt) else 0)
             | (C.ADSB_FLAGS_VALID_HEADING if finite(heading) else 0)
             | (C.ADSB_FLAGS_VALID_VELOCITY if finite(speed) else 0)
             | (C.ADSB_FLAGS_VERTICAL_VELOCITY_VALID if finite(climb) else 0)
             | (C.ADSB_FLAGS_VALID_CALLSIGN if vehicle.callsign else 0))
    return AdsbVehicle(icao_address=int(vehicle.icao_address), lat_deg=lat, lon_deg=lon, altitude_type=int(vehicle.altitude_type), altitude_m=alt, heading_deg=heading, horizontal_velocity_m_s=speed,
                       vertical_velocity_m_s=climb if finite(climb) else 0.0, callsign=str(vehicle.callsign or "").strip(),
                       emitter_type=int(vehicle.emitter_type), tslc_s=float(vehicle.tslc_s), flags=flags, squawk=int(vehicle.squawk))


def mission_item(item) -> MissionItemInt:
    """A mission_raw.MissionItem (x/y in degE7 in the *_INT frames) as the MISSION_ITEM_INT record."""
    frame = int(item.frame)
    scale = 1e-7 if frame in _GLOBAL_INT_FRAMES else 1.0
    return MissionItemInt(target_system=0, target_component=0, seq=int(item.seq), frame=frame, command=int(item.command), current=int(item.current), autocontinue=int(item.autocontinue),
                          param1=item.param1, param2=item.param2, param3=item.param3, param4=item.param4, x=item.x * scale, y=item.y * scale, z=item.z,
                          mission_type=int(item.mission_type))


def mission_current(current: int, total: int, in_mission: bool) -> MissionCurrent:
    if total and current >= total:
        state = C.MISSION_STATE_COMPLETE
    elif total == 0:
        state = C.MISSION_STATE_NO_MISSION
    else:
        state = C.MISSION_STATE_ACTIVE if in_mission else C.MISSION_STATE_PAUSED
    return MissionCurrent(seq=min(max(current, 0), 0xFFFF), total=total, mission_state=state)

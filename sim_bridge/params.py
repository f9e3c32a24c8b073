"""The simulator's small parameter set (ArduPilot names and units). No I/O.

Theory of operation
-------------------
A :class:`ParamTable` is an ordered list of :class:`Param` (name, value,
MAVLink type, range, read-only flag). PARAM_SET of a value outside the range
or of a read-only parameter leaves it unchanged; the PARAM_VALUE reply then
carries the old value, which is how ArduPilot tells a client "no". Values are
floats as MAVLink carries them (``MAV_PARAM_TYPE`` says how a client shows
them); units are ArduPilot's, stated per parameter below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.protocol import constants as C


@dataclass
class Param:
    name: str
    value: float
    type: int = C.MAV_PARAM_TYPE_REAL32
    minimum: float = -math.inf
    maximum: float = math.inf
    read_only: bool = False
    doc: str = ""


class ParamTable:
    """Ordered parameters; :meth:`set` returns whether the value was taken."""

    def __init__(self, params: list[Param]):
        self._params = list(params)
        self._by_name = {p.name: p for p in self._params}

    def __len__(self) -> int:
        return len(self._params)

    def __iter__(self):
        return iter(self._params)

    def index(self, name: str) -> int:
        return self._params.index(self._by_name[name])

    def get(self, name: str) -> Param | None:
        return self._by_name.get(name)

    def at(self, index: int) -> Param | None:
        return self._params[index] if 0 <= index < len(self._params) else None

    def value(self, name: str) -> float:
        return self._by_name[name].value

    def set(self, name: str, value: float) -> bool:
        param = self._by_name.get(name)
        if param is None or param.read_only or not math.isfinite(value):
            return False
        if not param.minimum <= value <= param.maximum:
            return False
        if param.type != C.MAV_PARAM_TYPE_REAL32:
            value = float(round(value))
        param.value = float(value)
        return True


def default_params(vehicle: str, speed_m_s: float, max_accel_m_s2: float, adsb_rate_hz: float,
                   own_icao: int = 0) -> ParamTable:
    """The parameters a scenario's vehicle starts with."""
    i8, i32 = C.MAV_PARAM_TYPE_INT8, C.MAV_PARAM_TYPE_INT32
    common = [
        Param("SYSID_THISMAV", 1, i32, 1, 255, read_only=True, doc="this vehicle's MAVLink system id"),
        Param("ADSB_ICAO_ID", own_icao, i32, read_only=True, doc="the ownship's ICAO address (0: none)"),
        Param("SIM_START", 0, i8, 0, 1, doc="0 while held at t = 0; set 1 to start the scenario clock"),
        Param("SIM_ADSB_RATE", adsb_rate_hz, minimum=0.1, maximum=50.0, doc="ADSB_VEHICLE rate per intruder (Hz)"),
        Param("SIM_ADSB_STREAM", 1, i8, 0, 1, doc="1: ADSB_VEHICLE to every client; 0: only to one that asks "
              "(SET_MESSAGE_INTERVAL), as ArduCopter master's MAVn_ADSB = 0 on a telemetry port"),
        Param("ADSB_TYPE", 1, i8, 0, 13, doc="ADS-B receiver: 1 MAVLink (the simulated traffic); 0 disabled, "
              "no ADSB_VEHICLE relayed"),
    ]
    if vehicle == "copter":
        return ParamTable(common + [
            Param("WPNAV_SPEED", round(speed_m_s * 100), minimum=10, maximum=speed_m_s * 100,
                  doc="AUTO/GUIDED horizontal speed (cm/s), at most the scenario's speed"),
            Param("WPNAV_RADIUS", 200, minimum=5, maximum=1000, doc="waypoint radius (cm)"),
            Param("WPNAV_ACCEL", round(max_accel_m_s2 * 100), read_only=True, doc="horizontal acceleration (cm/s/s)"),
            Param("RTL_ALT", 1500, minimum=200, maximum=300000, doc="RTL altitude above home (cm)"),
            Param("WP_YAW_BEHAVIOR", 1, i8, 0, 3, doc="yaw follows the course (the model's behaviour)"),
        ])
    return ParamTable(common + [
        Param("AIRSPEED_CRUISE", speed_m_s, minimum=0.7 * speed_m_s, maximum=speed_m_s,
              doc="cruise airspeed (m/s), at most the scenario's speed"),
        Param("AIRSPEED_MIN", 0.7 * speed_m_s, read_only=True, doc="minimum airspeed (m/s)"),
        Param("AIRSPEED_MAX", speed_m_s, read_only=True, doc="maximum airspeed (m/s): the scenario's speed"),
        Param("WP_RADIUS", 90, minimum=1, maximum=1000, doc="waypoint radius (m)"),
        Param("WP_LOITER_RAD", 80, minimum=-1000, maximum=1000, doc="loiter radius (m)"),
        Param("RTL_ALTITUDE", 100, minimum=0, maximum=5000, doc="RTL altitude above home (m)"),
        Param("TKOFF_ALT", 50, minimum=1, maximum=5000, doc="takeoff altitude (m)"),
    ])

"""The one table of MAVLink's scaled integers, used for decoding and encoding alike.

Theory of operation
-------------------
MAVLink carries most quantities as scaled integers (degE7, mm, cm/s, cdeg) and
marks "unknown" with sentinel values (``UINT16_MAX`` for a heading, ``-1`` for
a battery). Our records carry SI/degree floats with the unit in the name and
``None`` for unknown. :data:`FIELD_TABLE` says, per message, which record field
comes from which MAVLink field and through which :class:`Scale`. A record
field not named in the table has the MAVLink field's name and no scaling.
Because decoding and encoding (:meth:`Scale.decode` and :meth:`Scale.encode`, through
:func:`field_map`) read the same entry, the two directions cannot disagree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Scale:
    """``raw = round(value * factor)``; ``unknown_raw`` <-> ``None``.

    ``limits`` clamp the raw integer on encoding so that an out-of-range value
    can never make the packing fail (e.g. a 400 m/s speed in a uint16 cm/s).
    """

    name: str
    factor: float = 1.0
    integer: bool = True
    unknown_raw: int | None = None
    limits: tuple[int, int] | None = None

    def decode(self, raw: Any, context: Any = None) -> Any:
        if self.unknown_raw is not None and raw == self.unknown_raw:
            return None
        if self.factor == 1.0:
            return raw if self.integer else float(raw)
        return raw / self.factor

    def encode(self, value: Any, context: Any = None) -> Any:
        if value is None or (isinstance(value, float) and math.isnan(value) and self.integer):
            if self.unknown_raw is None:
                return 0
            return self.unknown_raw
        scaled = float(value) * self.factor
        if not self.integer:
            return scaled
        raw = int(round(scaled))
        if self.limits is not None:
            raw = max(self.limits[0], min(self.limits[1], raw))
        return raw


@dataclass(frozen=True)
class Text(Scale):
    """A ``char[]`` field: ``str`` in records, NUL-padded bytes on the wire."""

    def decode(self, raw: Any, context: Any = None) -> str:
        if isinstance(raw, (bytes, bytearray)):
            raw = raw.split(b"\x00", 1)[0].decode("ascii", errors="replace")
        return str(raw).split("\x00", 1)[0]

    def encode(self, value: Any, context: Any = None) -> bytes:
        return (value or "").encode("ascii", errors="replace")


@dataclass(frozen=True)
class Array(Scale):
    """A numeric array field: a tuple in records."""

    def decode(self, raw: Any, context: Any = None) -> tuple:
        return tuple(raw)

    def encode(self, value: Any, context: Any = None) -> list:
        return list(value)


#: MAV_FRAME values whose x/y are latitude/longitude.
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
#: MAV_FRAME values whose x/y are local positions in metres.
LOCAL_FRAMES = frozenset({1, 7, 8, 9, 20, 21, 22, 23, 24})


@dataclass(frozen=True)
class FrameXY(Scale):
    """``x``/``y`` of COMMAND_INT and MISSION_ITEM_INT: their scale depends on ``frame``.

    Global frames: degrees * 1e7. Local frames: metres * 1e4. Otherwise the raw
    integer (a plain parameter).
    """

    frame_field: str = "frame"

    def _factor(self, context: Any) -> float:
        frame = getattr(context, self.frame_field, None)
        if frame in GLOBAL_FRAMES:
            return 1e7
        if frame in LOCAL_FRAMES:
            return 1e4
        return 1.0

    def decode(self, raw: Any, context: Any = None) -> float:
        return raw / self._factor(context)

    def encode(self, value: Any, context: Any = None) -> int:
        if value is None or math.isnan(value):
            return 0
        return max(-2**31, min(2**31 - 1, int(round(float(value) * self._factor(context)))))


NONE = Scale("none", integer=False)
INT = Scale("int")
DEG_E7 = Scale("degE7", 1e7, limits=(-2**31, 2**31 - 1))
MM = Scale("mm", 1e3, limits=(-2**31, 2**31 - 1))
MM_U16 = Scale("mm_u16", 1e3, limits=(0, 65535))
MV_U16 = Scale("mV", 1e3, unknown_raw=65535, limits=(0, 65534))  # volts <-> mV
CA_I16 = Scale("cA", 1e2, unknown_raw=-1, limits=(0, 32767))  # amperes <-> cA
PCT_I8 = Scale("pct_i8", 1.0, unknown_raw=-1, limits=(0, 100))
CM_S_I16 = Scale("cm/s i16", 1e2, limits=(-32768, 32767))
CM_S_U16 = Scale("cm/s u16", 1e2, unknown_raw=65535, limits=(0, 65534))
CDEG_U16 = Scale("cdeg u16", 1e2, unknown_raw=65535, limits=(0, 35999))
DOP_U16 = Scale("dop*100", 1e2, unknown_raw=65535, limits=(0, 65534))
SATS_U8 = Scale("sats", 1.0, unknown_raw=255, limits=(0, 254))
DEG_I16 = Scale("deg i16", 1.0, limits=(-32768, 32767))
THROTTLE_U16 = Scale("pct u16", 1.0, limits=(0, 100))
TEXT = Text("text", integer=False)
ARRAY = Array("array", integer=False)
FRAME_XY = FrameXY("frame_xy", integer=False)

# The velocity, acceleration and yaw part every position-target message shares.
_NED_TARGET = {
    "velocity_north_m_s": ("vx", NONE), "velocity_east_m_s": ("vy", NONE), "velocity_down_m_s": ("vz", NONE),
    "accel_north_m_s2": ("afx", NONE), "accel_east_m_s2": ("afy", NONE), "accel_down_m_s2": ("afz", NONE),
    "yaw_rad": ("yaw", NONE), "yaw_rate_rad_s": ("yaw_rate", NONE),
}
_GLOBAL_TARGET = {"lat_deg": ("lat_int", DEG_E7), "lon_deg": ("lon_int", DEG_E7), "alt_m": ("alt", NONE), **_NED_TARGET}

# message name -> {record field: (MAVLink field, scale)}; unlisted fields are same-name, unscaled.
FIELD_TABLE: dict[str, dict[str, tuple[str, Scale]]] = {
    "SYS_STATUS": {
        "voltage_battery_v": ("voltage_battery", MV_U16),
        "current_battery_a": ("current_battery", CA_I16),
        "battery_remaining_pct": ("battery_remaining", PCT_I8),
    },
    "GPS_RAW_INT": {
        "lat_deg": ("lat", DEG_E7),
        "lon_deg": ("lon", DEG_E7),
        "alt_m": ("alt", MM),
        "hdop": ("eph", DOP_U16),
        "vdop": ("epv", DOP_U16),
        "ground_speed_m_s": ("vel", CM_S_U16),
        "course_deg": ("cog", CDEG_U16),
        "satellites_visible": ("satellites_visible", SATS_U8),
    },
    "GLOBAL_POSITION_INT": {
        "lat_deg": ("lat", DEG_E7),
        "lon_deg": ("lon", DEG_E7),
        "alt_m": ("alt", MM),
        "relative_alt_m": ("relative_alt", MM),
        "velocity_north_m_s": ("vx", CM_S_I16),
        "velocity_east_m_s": ("vy", CM_S_I16),
        "velocity_down_m_s": ("vz", CM_S_I16),
        "heading_deg": ("hdg", CDEG_U16),
    },
    "LOCAL_POSITION_NED": {
        "north_m": ("x", NONE), "east_m": ("y", NONE), "down_m": ("z", NONE),
        "velocity_north_m_s": ("vx", NONE), "velocity_east_m_s": ("vy", NONE),
        "velocity_down_m_s": ("vz", NONE),
    },
    "ATTITUDE": {
        "roll_rad": ("roll", NONE), "pitch_rad": ("pitch", NONE), "yaw_rad": ("yaw", NONE),
        "roll_rate_rad_s": ("rollspeed", NONE), "pitch_rate_rad_s": ("pitchspeed", NONE),
        "yaw_rate_rad_s": ("yawspeed", NONE),
    },
    "VFR_HUD": {
        "airspeed_m_s": ("airspeed", NONE), "groundspeed_m_s": ("groundspeed", NONE),
        "heading_deg": ("heading", DEG_I16), "throttle_pct": ("throttle", THROTTLE_U16),
        "alt_m": ("alt", NONE), "climb_m_s": ("climb", NONE),
    },
    "NAV_CONTROLLER_OUTPUT": {
        "nav_roll_deg": ("nav_roll", NONE), "nav_pitch_deg": ("nav_pitch", NONE),
        "nav_bearing_deg": ("nav_bearing", DEG_I16), "target_bearing_deg": ("target_bearing", DEG_I16),
        "wp_distance_m": ("wp_dist", Scale("m u16", limits=(0, 65535))), "alt_error_m": ("alt_error", NONE),
        "airspeed_error_m_s": ("aspd_error", NONE), "crosstrack_error_m": ("xtrack_error", NONE),
    },
    "HOME_POSITION": {
        "lat_deg": ("latitude", DEG_E7), "lon_deg": ("longitude", DEG_E7), "alt_m": ("altitude", MM),
        "north_m": ("x", NONE), "east_m": ("y", NONE), "down_m": ("z", NONE), "q": ("q", ARRAY),
    },
    "ADSB_VEHICLE": {
        "icao_address": ("ICAO_address", INT),
        "lat_deg": ("lat", DEG_E7),
        "lon_deg": ("lon", DEG_E7),
        "altitude_m": ("altitude", MM),
        "heading_deg": ("heading", CDEG_U16),
        "horizontal_velocity_m_s": ("hor_velocity", CM_S_U16),
        "vertical_velocity_m_s": ("ver_velocity", CM_S_I16),  # positive up
        "callsign": ("callsign", TEXT),
        "tslc_s": ("tslc", Scale("s u8", limits=(0, 255))),
    },
    "COLLISION": {
        "time_to_minimum_delta_s": ("time_to_minimum_delta", NONE),
        "altitude_minimum_delta_m": ("altitude_minimum_delta", NONE),
        "horizontal_minimum_delta_m": ("horizontal_minimum_delta", NONE),
    },
    "COMMAND_INT": {"x": ("x", FRAME_XY), "y": ("y", FRAME_XY)},
    "MISSION_ITEM_INT": {"x": ("x", FRAME_XY), "y": ("y", FRAME_XY)},
    "SET_POSITION_TARGET_GLOBAL_INT": _GLOBAL_TARGET,
    "POSITION_TARGET_GLOBAL_INT": _GLOBAL_TARGET,
    "SET_POSITION_TARGET_LOCAL_NED": {"north_m": ("x", NONE), "east_m": ("y", NONE), "down_m": ("z", NONE),
                                      **_NED_TARGET},
    "PARAM_VALUE": {"param_id": ("param_id", TEXT)},
    "PARAM_SET": {"param_id": ("param_id", TEXT)},
    "PARAM_REQUEST_READ": {"param_id": ("param_id", TEXT)},
    "STATUSTEXT": {"text": ("text", TEXT)},
    "AUTOPILOT_VERSION": {
        "flight_custom_version": ("flight_custom_version", ARRAY),
        "middleware_custom_version": ("middleware_custom_version", ARRAY),
        "os_custom_version": ("os_custom_version", ARRAY),
        "uid2": ("uid2", ARRAY),
    },
}


def field_map(message_name: str, record_fields) -> list[tuple[str, str, Scale | None]]:
    """``(record field, MAVLink field, scale)`` for every field of a record (scale None: as it is)."""
    table = FIELD_TABLE.get(message_name, {})
    out: list[tuple[str, str, Scale | None]] = []
    for name in record_fields:
        mav_name, scale = table.get(name, (name, None))
        out.append((name, mav_name, scale))
    return out

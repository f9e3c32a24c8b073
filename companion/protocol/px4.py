"""PX4's MAVLink numbers: the autopilot id, the custom-mode encoding, bytewise parameters.

PX4 packs its flight mode into HEARTBEAT / SET_MODE ``custom_mode`` as
``main_mode << 16 | sub_mode << 24`` (``px4_custom_mode.h``: a union of
``uint16 reserved; uint8 main_mode; uint8 sub_mode``); MAV_CMD_DO_SET_MODE
carries them as param2 (main) and param3 (sub). Sub modes exist only for
AUTO. PX4 sends and takes integer parameters *bytewise* (the int32's bits in
the float field, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), not cast to
float as ArduPilot does.
"""

from __future__ import annotations

import math
import struct

from pymavlink.dialects.v20 import ardupilotmega as _m

MAV_AUTOPILOT_PX4 = _m.MAV_AUTOPILOT_PX4  # 12
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE = _m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
#: SYS_STATUS sensor bit PX4 sets in ``health`` (only) when the vehicle could arm in its mode.
MAV_SYS_STATUS_PREARM_CHECK = _m.MAV_SYS_STATUS_PREARM_CHECK

# PX4_CUSTOM_MAIN_MODE
MAIN_MODE_MANUAL = 1
MAIN_MODE_ALTCTL = 2
MAIN_MODE_POSCTL = 3
MAIN_MODE_AUTO = 4
MAIN_MODE_ACRO = 5
MAIN_MODE_OFFBOARD = 6
MAIN_MODE_STABILIZED = 7
# PX4_CUSTOM_SUB_MODE_AUTO
SUB_MODE_AUTO_READY = 1
SUB_MODE_AUTO_TAKEOFF = 2
SUB_MODE_AUTO_LOITER = 3
SUB_MODE_AUTO_MISSION = 4
SUB_MODE_AUTO_RTL = 5
SUB_MODE_AUTO_LAND = 6

#: PX4 flight modes by the names MAVSDK's FlightMode uses (HOLD is AUTO.LOITER), as (main, sub).
MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (MAIN_MODE_MANUAL, 0),
    "ALTCTL": (MAIN_MODE_ALTCTL, 0),
    "POSCTL": (MAIN_MODE_POSCTL, 0),
    "READY": (MAIN_MODE_AUTO, SUB_MODE_AUTO_READY),
    "TAKEOFF": (MAIN_MODE_AUTO, SUB_MODE_AUTO_TAKEOFF),
    "HOLD": (MAIN_MODE_AUTO, SUB_MODE_AUTO_LOITER),
    "MISSION": (MAIN_MODE_AUTO, SUB_MODE_AUTO_MISSION),
    "RTL": (MAIN_MODE_AUTO, SUB_MODE_AUTO_RTL),
    "LAND": (MAIN_MODE_AUTO, SUB_MODE_AUTO_LAND),
    "ACRO": (MAIN_MODE_ACRO, 0),
    "OFFBOARD": (MAIN_MODE_OFFBOARD, 0),
    "STABILIZED": (MAIN_MODE_STABILIZED, 0),
}


def custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """HEARTBEAT.custom_mode of a PX4 main/sub mode."""
    return (int(main_mode) & 0xFF) << 16 | (int(sub_mode) & 0xFF) << 24


def split_custom_mode(value: int) -> tuple[int, int]:
    """(main_mode, sub_mode) of a PX4 custom_mode."""
    return (int(value) >> 16) & 0xFF, (int(value) >> 24) & 0xFF


def mode_name(main_mode: int, sub_mode: int = 0) -> str | None:
    """The PX4 mode name of (main, sub); sub is ignored outside AUTO."""
    if main_mode != MAIN_MODE_AUTO:
        sub_mode = 0
    for name, pair in MODES.items():
        if pair == (main_mode, sub_mode):
            return name
    return None


#: PX4's own traffic avoidance (0 off, 1 warn, 2 Return, 3 Land, 4 Hold): from 2 on it takes the vehicle.
AVOIDANCE_PARAMS = ("NAV_TRAFF_AVOID",)

#: The daemon's modes on a PX4 (companion.protocol.autopilots): GUIDED is OFFBOARD, AUTO is MISSION, HOLD is Hold.
DAA_MODES = {"GUIDED": custom_mode(MAIN_MODE_OFFBOARD), "AUTO": custom_mode(MAIN_MODE_AUTO, SUB_MODE_AUTO_MISSION),
             "HOLD": custom_mode(MAIN_MODE_AUTO, SUB_MODE_AUTO_LOITER)}


def custom_mode_name(value: int) -> str | None:
    """The PX4 mode name of a HEARTBEAT custom_mode."""
    return mode_name(*split_custom_mode(value))


def int_to_bytewise(value: int) -> float:
    """An int32 parameter as PX4 puts it in PARAM_VALUE.param_value (its bits, read as a float)."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def bytewise_to_int(value: float) -> int | None:
    """The int32 a bytewise-encoded float carries; None if it cannot be one (e.g. NaN lost its bits)."""
    try:
        return struct.unpack("<i", struct.pack("<f", value))[0]
    except (OverflowError, struct.error):
        return None


def looks_cast(value: float) -> bool:
    """True if a float is more plausibly an integer cast to float (1.0, 250.0) than an int32's bits.

    The bits of every int32 in 1 .. 2**23 read as a float are a denormal (below 1.2e-38), and 0 is 0.0
    either way, so a normal, integral float is a cast value (a pymavlink script) and not bytewise.
    """
    return math.isfinite(value) and value == int(value) and abs(value) >= 1.17549435e-38


__all__ = [n for n in dir() if n.isupper() or n in ("custom_mode", "split_custom_mode", "mode_name", "int_to_bytewise",
                                                    "bytewise_to_int", "looks_cast", "custom_mode_name")]

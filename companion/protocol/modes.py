"""Flight modes by autopilot family: which custom mode is "GUIDED" and "AUTO", names, DO_SET_MODE.

The daemon speaks of three modes: GUIDED (it steers), AUTO (the mission flies) and HOLD (where it
leaves a vehicle at exit). On ArduPilot they are the vehicle's GUIDED, AUTO and LOITER custom modes;
on PX4 they are OFFBOARD, MISSION (AUTO.MISSION) and Hold (AUTO.LOITER), and MAV_CMD_DO_SET_MODE carries PX4's main mode in param2
and its sub mode in param3 where ArduPilot takes the whole custom mode in param2.
"""

from __future__ import annotations

from companion.protocol import constants as C
from companion.protocol import px4

AUTOPILOTS = ("ardupilot", "px4")


def daa_modes(autopilot: str, vehicle: str) -> dict[str, int]:
    """{"GUIDED", "AUTO", "HOLD": custom mode} for ``autopilot`` ("ardupilot"/"px4"); HOLD (ArduPilot's
    LOITER, PX4's Hold) is where the daemon leaves a vehicle it holds when it stops."""
    if autopilot == "px4":
        return px4.DAA_MODES
    table = C.mode_table(vehicle)
    return {"GUIDED": table["GUIDED"], "AUTO": table["AUTO"], "HOLD": table["LOITER"]}


def mode_name(autopilot: str, vehicle: str, custom_mode: int) -> str | None:
    if autopilot == "px4":
        return px4.custom_mode_name(custom_mode)
    return C.mode_name(vehicle, custom_mode)


def set_mode_params(autopilot: str, custom_mode: int) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE's param1..param3 for a custom mode."""
    rest = px4.split_custom_mode(custom_mode) if autopilot == "px4" else (custom_mode, 0)
    return (float(C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), *map(float, rest))

"""Flight modes by autopilot family: which custom mode is "GUIDED" and "AUTO", names, DO_SET_MODE.

The daemon speaks of these modes: GUIDED (it steers), AUTO (the mission flies), HOLD (where it leaves a
vehicle it stops steering: a mode that keeps position and altitude with no pilot input), LOITER (what
``on_exit = "loiter"`` asks for) and AVOID (the autopilot's own ADS-B avoidance, if it has a mode for it).

========  ===================  ==================  ==================
name      ArduCopter           ArduPlane           PX4
========  ===================  ==================  ==================
GUIDED    GUIDED               GUIDED              OFFBOARD
AUTO      AUTO                 AUTO                MISSION (AUTO.MISSION)
HOLD      BRAKE                LOITER              Hold (AUTO.LOITER)
LOITER    LOITER               LOITER              Hold (AUTO.LOITER)
AVOID     AVOID_ADSB           AVOID_ADSB          (none)
========  ===================  ==================  ==================

ArduCopter's LOITER follows the throttle stick: without RC input (a companion-only or a SITL set-up)
it descends, so it is not HOLD; BRAKE holds where the vehicle stops until the mode is changed.
MAV_CMD_DO_SET_MODE carries PX4's main mode in param2 and its sub mode in param3 where ArduPilot takes
the whole custom mode in param2.
"""

from __future__ import annotations

from companion.protocol import constants as C
from companion.protocol import px4

AUTOPILOTS = ("ardupilot", "px4")


def daa_modes(autopilot: str, vehicle: str) -> dict[str, int | None]:
    """{"GUIDED", "AUTO", "HOLD", "LOITER", "AVOID": custom mode} for ``autopilot`` ("ardupilot"/"px4") and
    ``vehicle`` (see the module docstring); AVOID is None where the autopilot has no such mode."""
    if autopilot == "px4":
        return {**px4.DAA_MODES, "LOITER": px4.DAA_MODES["HOLD"], "AVOID": None}
    table = C.mode_table(vehicle)
    hold = table["BRAKE"] if vehicle == "copter" else table["LOITER"]
    return {"GUIDED": table["GUIDED"], "AUTO": table["AUTO"], "HOLD": hold, "LOITER": table["LOITER"],
            "AVOID": table["AVOID_ADSB"]}


def mode_name(autopilot: str, vehicle: str, custom_mode: int) -> str | None:
    if autopilot == "px4":
        return px4.custom_mode_name(custom_mode)
    return C.mode_name(vehicle, custom_mode)


def set_mode_params(autopilot: str, custom_mode: int) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE's param1..param3 for a custom mode."""
    rest = px4.split_custom_mode(custom_mode) if autopilot == "px4" else (custom_mode, 0)
    return (float(C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), *map(float, rest))

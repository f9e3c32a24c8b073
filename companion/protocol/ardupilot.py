"""ArduPilot's own MAVLink numbers: the custom flight modes of ArduCopter and ArduPlane, the parameters
of its ADS-B receiver and of its own avoidance (AP_Avoidance).

ArduPilot carries the whole custom mode in HEARTBEAT / SET_MODE ``custom_mode`` and in
MAV_CMD_DO_SET_MODE's param2. Its mission has home as item 0 (rewritten when it arms); the items a
client uploads to be flown start at 1. Integer parameters travel cast to float.
"""

from __future__ import annotations

#: ArduCopter custom modes (Copter::Mode::Number).
COPTER_MODES = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "CIRCLE": 7,
    "LAND": 9, "DRIFT": 11, "SPORT": 13, "FLIP": 14, "AUTOTUNE": 15, "POSHOLD": 16, "BRAKE": 17,
    "THROW": 18, "AVOID_ADSB": 19, "GUIDED_NOGPS": 20, "SMART_RTL": 21, "FLOWHOLD": 22, "FOLLOW": 23,
    "ZIGZAG": 24, "SYSTEMID": 25, "AUTOROTATE": 26, "AUTO_RTL": 27,
}
#: ArduPlane custom modes (Mode::Number).
PLANE_MODES = {
    "MANUAL": 0, "CIRCLE": 1, "STABILIZE": 2, "TRAINING": 3, "ACRO": 4, "FLY_BY_WIRE_A": 5,
    "FLY_BY_WIRE_B": 6, "CRUISE": 7, "AUTOTUNE": 8, "AUTO": 10, "RTL": 11, "LOITER": 12, "TAKEOFF": 13,
    "AVOID_ADSB": 14, "GUIDED": 15, "QSTABILIZE": 17, "QHOVER": 18, "QLOITER": 19, "QLAND": 20,
    "QRTL": 21, "QAUTOTUNE": 22, "QACRO": 23, "THERMAL": 24,
}


#: AP_Avoidance: on, what it does on a threat (>= 2 takes the vehicle: AVOID_ADSB), what it does afterwards.
AVOIDANCE_PARAMS = ("AVD_ENABLE", "AVD_F_ACTION", "AVD_F_RCVRY")
#: The ADS-B receiver (ADSB_TYPE 0: disabled, so the autopilot relays no ADSB_VEHICLE; named ADSB_ENABLE
#: before 4.1), and the radius it forwards traffic within (2000 m on a copter by default).
ADSB_PARAMS = ("ADSB_TYPE", "ADSB_LIST_RADIUS")
#: The ICAO address the vehicle's ADS-B out transmits (1..0xFFFFFF; 0: generated at random, -1: the
#: transponder's own; ADSB_EMIT_TYPE beside it defaults to 14, UAV).
ADDRESS_PARAM = "ADSB_ICAO_ID"
#: Where a ground station sets the ADSB_VEHICLE stream of a port (n = SERIALn + 1 on master).
ADSB_STREAM_PARAM = "MAVn_ADSB (n = SERIALn + 1; SRn_ADSB on 4.x stable)"


def mode_table(vehicle: str) -> dict[str, int]:
    """ArduPilot's custom mode numbers for ``"copter"`` or ``"plane"``."""
    return COPTER_MODES if vehicle == "copter" else PLANE_MODES


def mode_name(vehicle: str, custom_mode: int) -> str | None:
    for name, number in mode_table(vehicle).items():
        if number == custom_mode:
            return name
    return None

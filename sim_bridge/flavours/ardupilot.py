"""The ArduPilot flavour: ArduCopter's and ArduPlane's modes, parameters and rules. No I/O.

Modes. ArduPilot carries its whole custom mode in HEARTBEAT, SET_MODE and
DO_SET_MODE's param2 (numbers in :mod:`companion.protocol.ardupilot`, through
the family model :class:`companion.protocol.autopilots.ArduPilot`). Each one
flies as one of the autopilot's neutral modes (:data:`COPTER_MODES`,
:data:`PLANE_MODES`; every other ArduPilot mode is COAST: its own logic is not
simulated). Several custom modes fly alike (LOITER, CIRCLE, BRAKE, POSHOLD), so
the flavour tags the mode it enters with the custom mode asked for when that
is not the neutral mode's own (:data:`COPTER_SHOWN`, :data:`PLANE_SHOWN`), and
shows that tag for as long as the autopilot keeps the mode.

Mission: item 0 is home (``first_item_seq`` 1), so a client's numbers are the
autopilot's. Parameters: ArduPilot names and units, integers cast to float.
"""

from __future__ import annotations

import math

from companion.protocol import autopilots
from companion.protocol import constants as C
from sim_bridge.autopilot import Limits, Mode
from sim_bridge.flavours.base import Flavour, Setup, Target
from sim_bridge.params import Param, ParamTable

#: ArduPilot 4.5.0 official, as AUTOPILOT_VERSION.flight_sw_version.
ARDUPILOT_SW_VERSION = (4 << 24) | (5 << 16) | (0 << 8) | 255
#: Modes in which ArduPilot sets MAV_MODE_FLAG_GUIDED_ENABLED.
GUIDED_FLAG_MODES = ("AUTO", "RTL", "LOITER", "GUIDED", "CIRCLE", "POSHOLD", "BRAKE", "SMART_RTL", "TAKEOFF", "QRTL")

#: How each ArduCopter mode flies (the others: COAST).
COPTER_MODES = {
    "AUTO": Mode.MISSION, "GUIDED": Mode.GUIDED, "LOITER": Mode.LOITER, "CIRCLE": Mode.LOITER, "BRAKE": Mode.LOITER,
    "POSHOLD": Mode.LOITER, "STABILIZE": Mode.LEVEL, "ALT_HOLD": Mode.LEVEL, "RTL": Mode.RTL, "SMART_RTL": Mode.RTL,
    "LAND": Mode.LAND,
}
#: How each ArduPlane mode flies (the others: COAST).
PLANE_MODES = {
    "AUTO": Mode.MISSION, "GUIDED": Mode.GUIDED, "LOITER": Mode.LOITER, "CIRCLE": Mode.LOITER,
    "STABILIZE": Mode.LEVEL, "QLOITER": Mode.ORBIT, "QHOVER": Mode.ORBIT, "RTL": Mode.RTL, "QRTL": Mode.RTL,
    "QLAND": Mode.LAND, "TAKEOFF": Mode.TAKEOFF,
}
#: The ArduCopter mode shown for a neutral mode the autopilot entered by itself (or untagged).
COPTER_SHOWN = {
    Mode.MISSION: "AUTO", Mode.GUIDED: "GUIDED", Mode.LOITER: "LOITER", Mode.BRAKE: "BRAKE", Mode.LEVEL: "STABILIZE",
    Mode.COAST: "DRIFT", Mode.ORBIT: "LOITER", Mode.RTL: "RTL", Mode.LAND: "LAND", Mode.TAKEOFF: "GUIDED",
}
#: The ArduPlane mode shown for a neutral mode the autopilot entered by itself (or untagged).
PLANE_SHOWN = {
    Mode.MISSION: "AUTO", Mode.GUIDED: "GUIDED", Mode.LOITER: "LOITER", Mode.BRAKE: "LOITER", Mode.LEVEL: "STABILIZE",
    Mode.COAST: "MANUAL", Mode.ORBIT: "QLOITER", Mode.RTL: "RTL", Mode.LAND: "QLAND", Mode.TAKEOFF: "TAKEOFF",
}


def ardupilot_params(vehicle: str, speed_m_s: float, max_accel_m_s2: float, adsb_rate_hz: float,
                     own_icao: int = 0) -> ParamTable:
    """The ArduPilot parameters a scenario's vehicle starts with (ArduPilot names and units)."""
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


class ArduPilotFlavour(Flavour):
    """ArduCopter / ArduPlane."""

    family_type = autopilots.ArduPilot
    flight_sw_version = ARDUPILOT_SW_VERSION

    def __init__(self, setup: Setup):
        super().__init__(setup)
        copter = setup.vehicle == "copter"
        self._flies_as = COPTER_MODES if copter else PLANE_MODES
        self._shown = {mode: self.family.mode_number(name)
                       for mode, name in (COPTER_SHOWN if copter else PLANE_SHOWN).items()}

    # --- set-up -------------------------------------------------------------------------

    def _params(self, setup: Setup) -> ParamTable:
        return ardupilot_params(setup.vehicle, setup.speed_m_s, setup.max_accel_m_s2, setup.adsb_rate_hz,
                                setup.own_icao)

    def limits(self) -> Limits:
        p = self.params
        if self.vehicle == "copter":
            return Limits(cruise_speed_m_s=p.value("WPNAV_SPEED") / 100.0, wp_radius_m=p.value("WPNAV_RADIUS") / 100.0,
                          loiter_radius_m=0.0, rtl_alt_m=p.value("RTL_ALT") / 100.0, takeoff_alt_m=10.0,
                          min_speed_m_s=0.1, max_speed_m_s=self.setup.speed_m_s)
        return Limits(cruise_speed_m_s=p.value("AIRSPEED_CRUISE"), wp_radius_m=p.value("WP_RADIUS"),
                      loiter_radius_m=abs(p.value("WP_LOITER_RAD")), rtl_alt_m=p.value("RTL_ALTITUDE"),
                      takeoff_alt_m=p.value("TKOFF_ALT"), min_speed_m_s=p.value("AIRSPEED_MIN"),
                      max_speed_m_s=p.value("AIRSPEED_MAX"))

    @property
    def initial_mode(self) -> Mode:
        # grounded: STABILIZE (copter) or MANUAL (plane), which the table shows for LEVEL and COAST
        if self.setup.start_grounded:
            return Mode.LEVEL if self.vehicle == "copter" else Mode.COAST
        return Mode.MISSION

    # --- modes --------------------------------------------------------------------------

    def custom_mode(self) -> int:
        ap = self.autopilot
        return ap.mode_variant if isinstance(ap.mode_variant, int) else self._shown[ap.mode]

    def enter(self, custom_mode: int) -> bool:
        """Switch to one of ArduPilot's custom modes; False if it is none or cannot be entered now."""
        name = self.family.mode_name(custom_mode)
        if name is None:
            return False
        mode = self._flies_as.get(name, Mode.COAST)
        variant = None if custom_mode == self._shown[mode] else custom_mode
        return self.autopilot.request_mode(mode, variant)

    def heartbeat_modes(self) -> tuple[int, int]:
        custom = self.custom_mode()
        base = C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | C.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.family.mode_name(custom) in GUIDED_FLAG_MODES:
            base |= C.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.autopilot.armed:
            base |= C.MAV_MODE_FLAG_SAFETY_ARMED
        return base, custom

    def do_set_mode(self, p) -> int:
        if not int(p[0]) & C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return C.MAV_RESULT_DENIED
        return C.MAV_RESULT_ACCEPTED if self.enter(int(p[1])) else C.MAV_RESULT_DENIED

    def set_mode_message(self, base_mode, custom_mode) -> bool:
        return self.enter(custom_mode)

    # --- commands -----------------------------------------------------------------------

    def takeoff(self, p) -> int:
        ap = self.autopilot
        alt = p[6]
        if not math.isfinite(alt) or not 0.0 < alt <= 10_000.0:
            return C.MAV_RESULT_DENIED
        if not ap.armed or not ap.landed:
            return C.MAV_RESULT_FAILED
        return C.MAV_RESULT_ACCEPTED if ap.takeoff(alt) else C.MAV_RESULT_FAILED

    def reposition_refusal(self, flags: int) -> int | None:
        if self.autopilot.mode is not Mode.GUIDED and not flags & C.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            # ArduCopter says DENIED, ArduPlane FAILED
            return C.MAV_RESULT_DENIED if self.vehicle == "copter" else C.MAV_RESULT_FAILED
        return None

    def setpoint(self, target: Target) -> bool:
        """ArduPilot: used in GUIDED only (copter: all of it; plane: the altitude)."""
        return self.fly_guided_target(target)


__all__ = ["ArduPilotFlavour", "ardupilot_params", "ARDUPILOT_SW_VERSION"]

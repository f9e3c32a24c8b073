"""The PX4 flavour: PX4's modes, parameters, mission numbering and offboard rules. No I/O.

Theory of operation
-------------------
The autopilot underneath is the same (:mod:`sim_bridge.autopilot`, with its
own neutral modes); this module shows it the way PX4 does.

Modes. PX4's HEARTBEAT ``custom_mode`` is ``main << 16 | sub << 24``
(:mod:`companion.protocol.px4`, through the family model
:class:`companion.protocol.autopilots.Px4`). The PX4 modes are flown by the
autopilot's modes (:class:`sim_bridge.autopilot.Mode`):

=========  ===============================================================
MISSION    MISSION
HOLD       BRAKE (copter brakes and hovers, plane circles); LOITER while
           held or grounded; also GUIDED when it was entered by
           DO_REPOSITION or a takeoff, which PX4 flies in Hold
OFFBOARD   GUIDED, fed by the setpoint stream
RTL, LAND  RTL, LAND (LAND: copter only)
TAKEOFF    a copter climbing in GUIDED, a plane in TAKEOFF; Hold after it
=========  ===============================================================

The manual modes (MANUAL, STABILIZED, ACRO, ALTCTL, POSCTL) need an RC
link, which the simulator does not have, so switching to them is
TEMPORARILY_REJECTED, as PX4 does without manual control.

Offboard. Every SET_POSITION_TARGET_* is kept with its arrival time (boot
clock, i.e. simulated time), whatever the mode. DO_SET_MODE OFFBOARD is
accepted only if the last one is younger than COM_OF_LOSS_T; the vehicle then
flies it and every later one. When none has come for longer than
COM_OF_LOSS_T the failsafe takes it out of offboard: COM_OBL_RC_ACT 3 ->
Return, 4 -> Land (copter), anything else -> Hold (0 "Position mode", PX4's
default, falls back to Hold without RC). The failsafe ends when setpoints come
again: PX4 then returns to the mode the user asked for, OFFBOARD, by itself
(as real PX4 does), unless a mode has been asked for since. A copter keeps its last velocity
setpoint until then (no 3 s stop as in ArduCopter's GUIDED). A plane flies a
position setpoint by circling it (NAV_LOITER_RAD) and a velocity setpoint as
a course (atan2(vy, vx)) and climb rate, as PX4's fixed-wing offboard does.

Mission. PX4 has no home item: the client's item 0 is the first one flown
(``first_item_seq`` 0). The autopilot keeps home as its own item 0, so client seq k is internal k + 1
(``seq_offset = 1``) in MISSION_CURRENT, MISSION_ITEM_REACHED,
MISSION_SET_CURRENT, MISSION_START and DO_JUMP targets. Leaving MISSION keeps
the current item; entering MISSION again resumes there (the vehicle flies
from where it is to the current item), as PX4 does; a finished mission starts
again from item 0. At the end of a mission PX4 stays in MISSION and loiters
at the last waypoint (a plane does not RTL as ArduPlane does).

Start. A held scenario shows HOLD; releasing it (MISSION_START, SIM_START = 1,
or DO_SET_MODE MISSION, which is how MAVSDK's ``start_mission`` starts a PX4
mission) switches to MISSION. ``--start-grounded`` starts disarmed in HOLD.

Parameters are PX4's names and units; integers go bytewise (the int32's bits
in the float), as PX4 sends them and MAVSDK expects from a PX4.
"""

from __future__ import annotations

import math

from companion.protocol import autopilots
from companion.protocol import constants as C
from companion.protocol import px4 as P
from sim_bridge.autopilot import FlightRules, Limits, Mode
from sim_bridge.flavours.base import Flavour, Setup, Target
from sim_bridge.params import Param, ParamTable

#: PX4 v1.15.0 release, as AUTOPILOT_VERSION.flight_sw_version.
PX4_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255
#: COM_OBL_RC_ACT values (PX4 commander/failsafe): what an offboard loss switches to.
OBL_ACT_RETURN, OBL_ACT_LAND = 3, 4
#: Manual modes: they need an RC link, which the simulator does not have.
MANUAL_MODES = ("MANUAL", "ALTCTL", "POSCTL", "ACRO", "STABILIZED")
#: The PX4 modes a DO_SET_MODE switches to by entering one of the autopilot's modes.
FLOWN_AS = {"MISSION": Mode.MISSION, "HOLD": Mode.BRAKE, "RTL": Mode.RTL, "LAND": Mode.LAND}
#: The autopilot's modes PX4's Hold is flown in: BRAKE when asked for in the air, LOITER when held or grounded.
HOLDS = (Mode.BRAKE, Mode.LOITER)
#: The PX4 mode each of the autopilot's modes shows (GUIDED: OFFBOARD, TAKEOFF or HOLD; see Px4Flavour.mode_name).
SHOWN_AS = {Mode.MISSION: "MISSION", Mode.RTL: "RTL", Mode.LAND: "LAND", Mode.TAKEOFF: "TAKEOFF"}
#: A made-up but non-zero sensor device id: MAVSDK's health checks read CAL_*0_ID != 0 as "calibrated".
SIM_DEVICE_ID = 0x4A0A09


def px4_params(vehicle: str, speed_m_s: float, max_accel_m_s2: float, adsb_rate_hz: float,
               own_icao: int = 0) -> ParamTable:
    """The PX4 parameters a scenario's vehicle starts with (PX4 names, units and defaults)."""
    i32 = C.MAV_PARAM_TYPE_INT32
    common = [
        Param("MAV_SYS_ID", 1, i32, 1, 255, read_only=True, doc="this vehicle's MAVLink system id"),
        Param("ADSB_ICAO_ID", own_icao, i32, read_only=True, doc="the ownship's ICAO address (0: none)"),
        Param("SIM_START", 0, i32, 0, 1, doc="0 while held at t = 0; set 1 to start the scenario clock"),
        Param("SIM_ADSB_RATE", adsb_rate_hz, minimum=0.1, maximum=50.0, doc="ADSB_VEHICLE rate per intruder (Hz)"),
        Param("SYS_HITL", 0, i32, read_only=True, doc="0: not hardware-in-the-loop"),
        Param("CAL_ACC0_ID", SIM_DEVICE_ID, i32, read_only=True, doc="accelerometer device id (calibrated)"),
        Param("CAL_GYRO0_ID", SIM_DEVICE_ID, i32, read_only=True, doc="gyro device id (calibrated)"),
        Param("CAL_MAG0_ID", SIM_DEVICE_ID, i32, read_only=True, doc="magnetometer device id (calibrated)"),
        Param("COM_OF_LOSS_T", 1.0, minimum=0.0, maximum=60.0, doc="offboard setpoint loss timeout (s)"),
        Param("COM_OBL_RC_ACT", 0, i32, 0, 7, doc="offboard loss action: 3 Return, 4 Land, others Hold"),
        Param("MIS_TAKEOFF_ALT", 2.5 if vehicle == "copter" else 50.0, minimum=0.0, maximum=10_000.0,
              doc="takeoff altitude above home (m)"),
        Param("RTL_RETURN_ALT", 60.0, minimum=0.0, maximum=10_000.0, doc="RTL altitude above home (m)"),
        Param("NAV_ACC_RAD", 10.0, minimum=0.05, maximum=200.0, doc="waypoint acceptance radius (m)"),
        Param("NAV_TRAFF_AVOID", 1, i32, 0, 4, doc="PX4's own traffic avoidance: 0 off, 1 warn only (PX4's default); "
                                                   "not simulated beyond its value"),
    ]
    if vehicle == "copter":
        return ParamTable(common + [
            Param("MPC_XY_CRUISE", speed_m_s, minimum=0.1, maximum=speed_m_s,
                  doc="mission/hold horizontal speed (m/s), at most the scenario's speed"),
            Param("MPC_XY_VEL_MAX", speed_m_s, read_only=True, doc="maximum horizontal speed (m/s)"),
            Param("MPC_ACC_HOR", max_accel_m_s2, read_only=True, doc="horizontal acceleration (m/s/s)"),
        ])
    return ParamTable(common + [
        Param("FW_AIRSPD_TRIM", speed_m_s, minimum=0.7 * speed_m_s, maximum=speed_m_s,
              doc="cruise airspeed (m/s), at most the scenario's speed"),
        Param("FW_AIRSPD_MIN", 0.7 * speed_m_s, read_only=True, doc="minimum airspeed (m/s)"),
        Param("FW_AIRSPD_MAX", speed_m_s, read_only=True, doc="maximum airspeed (m/s): the scenario's speed"),
        Param("NAV_LOITER_RAD", 80.0, minimum=25.0, maximum=1000.0, doc="loiter radius (m)"),
    ])


class Px4Flavour(Flavour):
    family_type = autopilots.Px4
    flight_sw_version = PX4_SW_VERSION
    #: MAV_SYS_STATUS_PREARM_CHECK: PX4 sets it in the health field (only) when it could arm; MAVSDK's
    #: ``health.is_armable`` reads it.
    sys_status_extra_health = P.MAV_SYS_STATUS_PREARM_CHECK

    def __init__(self, setup: Setup):
        super().__init__(setup)
        self.offboard = False  # in OFFBOARD (the autopilot flies it in GUIDED)
        self.setpoint_boot_s: float | None = None  # when the last setpoint arrived (boot clock)
        self.last_target: Target | None = None
        self._held_in_hold = setup.held  # showing HOLD only because the scenario is held
        self._offboard_failsafe: tuple[Mode, ...] | None = None  # what the offboard-loss failsafe switched to

    # --- set-up -------------------------------------------------------------------------

    def _params(self, setup: Setup) -> ParamTable:
        return px4_params(setup.vehicle, setup.speed_m_s, setup.max_accel_m_s2, setup.adsb_rate_hz, setup.own_icao)

    def limits(self) -> Limits:
        p = self.params
        common = dict(wp_radius_m=p.value("NAV_ACC_RAD"), rtl_alt_m=p.value("RTL_RETURN_ALT"),
                      takeoff_alt_m=p.value("MIS_TAKEOFF_ALT"))
        if self.vehicle == "copter":
            return Limits(cruise_speed_m_s=p.value("MPC_XY_CRUISE"), loiter_radius_m=0.0, min_speed_m_s=0.1,
                          max_speed_m_s=self.setup.speed_m_s, **common)
        return Limits(cruise_speed_m_s=p.value("FW_AIRSPD_TRIM"), loiter_radius_m=p.value("NAV_LOITER_RAD"),
                      min_speed_m_s=p.value("FW_AIRSPD_MIN"), max_speed_m_s=p.value("FW_AIRSPD_MAX"), **common)

    @property
    def initial_mode(self) -> Mode:
        return Mode.LOITER if self.setup.start_grounded or self.setup.held else Mode.MISSION

    @property
    def rules(self) -> FlightRules:
        # offboard: the failsafe ends a stale stream, not a 3 s stop; PX4: "Mission finished, loitering"
        return FlightRules(guided_velocity_timeout_s=math.inf, plane_rtl_at_mission_end=False)

    # --- identity -----------------------------------------------------------------------

    def mode_name(self) -> str:
        """The present mode's PX4 name."""
        ap = self.autopilot
        if ap.mode is Mode.GUIDED:
            if self.offboard:
                return "OFFBOARD"
            return "TAKEOFF" if ap.taking_off_to_m is not None else "HOLD"
        return SHOWN_AS.get(ap.mode, "HOLD")  # LOITER, BRAKE, and any other hold-like mode: HOLD

    def mode_label(self) -> str:
        return self.mode_name()

    def custom_mode(self) -> int:
        return self.family.mode_number(self.mode_name())

    def heartbeat_modes(self) -> tuple[int, int]:
        base = C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | C.MAV_MODE_FLAG_STABILIZE_ENABLED \
            | C.MAV_MODE_FLAG_GUIDED_ENABLED | C.MAV_MODE_FLAG_AUTO_ENABLED
        if self.autopilot.armed:
            base |= C.MAV_MODE_FLAG_SAFETY_ARMED
        return base, self.custom_mode()

    # --- modes --------------------------------------------------------------------------

    def do_set_mode(self, p) -> int:
        """As PX4's commander decodes it: param1 base mode, param2 main mode, param3 sub mode."""
        if not all(math.isfinite(v) for v in p[:3]):
            return C.MAV_RESULT_DENIED
        return self._set_mode(int(p[0]) & 0xFF, int(p[1]) & 0xFF, int(p[2]) & 0xFF)

    def set_mode_message(self, base_mode, custom_mode) -> bool:
        main, sub = P.split_custom_mode(custom_mode)  # PX4 turns SET_MODE into DO_SET_MODE
        return self._set_mode(base_mode, main, sub) == C.MAV_RESULT_ACCEPTED

    def _set_mode(self, base_mode: int, main: int, sub: int) -> int:
        """PX4 (Commander::handle_command, DO_SET_MODE): AUTO without a sub mode is MISSION; an unknown AUTO
        sub mode is rejected; an unknown main mode changes nothing and is acked ACCEPTED; without
        CUSTOM_MODE_ENABLED the base mode's AUTO flag means MISSION and MANUAL_INPUT a manual mode."""
        if base_mode & C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            if main == P.MAIN_MODE_AUTO and sub == 0:
                sub = P.SUB_MODE_AUTO_MISSION
            name = self.family.mode_name(P.custom_mode(main, sub))
            if name is None:
                known_main = any(m == main for m, _ in P.MODES.values())
                return C.MAV_RESULT_TEMPORARILY_REJECTED if known_main else C.MAV_RESULT_ACCEPTED
        elif base_mode & C.MAV_MODE_FLAG_AUTO_ENABLED:
            name = "MISSION"
        elif base_mode & C.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
            name = "MANUAL"
        else:
            return C.MAV_RESULT_ACCEPTED
        return self.switch(name)

    def switch(self, name: str) -> int:
        """Switch to the PX4 mode ``name``; MAV_RESULT as PX4's commander answers DO_SET_MODE."""
        ap = self.autopilot
        self._offboard_failsafe = None  # a mode asked for: the user's intention is no longer OFFBOARD
        rejected = C.MAV_RESULT_TEMPORARILY_REJECTED
        if name in MANUAL_MODES or name == "READY":
            return rejected  # no manual control (no RC) in the simulator
        if name == self.mode_name():
            return C.MAV_RESULT_ACCEPTED
        if name == "OFFBOARD":
            if not self.offboard_signal():
                return rejected
            if not ap.set_mode(Mode.GUIDED):
                return rejected
            self.offboard = True
            if self.last_target is not None:
                self._fly(self.last_target)
            return C.MAV_RESULT_ACCEPTED
        if name == "TAKEOFF":
            return self._takeoff(math.nan)
        mode = FLOWN_AS[name]
        if mode is Mode.LAND and not ap.is_copter:
            return rejected  # no landing approach simulated for a plane
        if not ap.request_mode(mode):  # HOLD is BRAKE: a copter holds where braking ends, not where Hold was entered
            return rejected  # MISSION without a mission
        self.offboard = False
        self._held_in_hold = False
        if name == "MISSION":
            self.host.start()  # MAVSDK's start_mission against PX4 is this mode switch
        return C.MAV_RESULT_ACCEPTED

    def reposition_refusal(self, flags: int) -> int | None:
        """PX4 flies DO_REPOSITION in Hold and needs the CHANGE_MODE flag (and no other) for it."""
        if flags != C.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            return C.MAV_RESULT_UNSUPPORTED
        return None

    def on_reposition(self) -> None:
        self.offboard = False  # DO_REPOSITION flies in Hold; MISSION_START in Mission
        self._held_in_hold = False

    def takeoff(self, p) -> int:
        return self._takeoff(p[6])

    def _takeoff(self, alt: float) -> int:
        """NAV_TAKEOFF (param7 NaN: MIS_TAKEOFF_ALT) from the ground in any mode: TAKEOFF, then HOLD."""
        ap = self.autopilot
        if math.isnan(alt):
            alt = self.params.value("MIS_TAKEOFF_ALT")
        if not math.isfinite(alt) or not 0.0 < alt <= 10_000.0:
            return C.MAV_RESULT_DENIED
        if not ap.armed or not ap.landed:
            return C.MAV_RESULT_TEMPORARILY_REJECTED
        self.offboard = False
        if ap.is_copter:
            ap.set_mode(Mode.GUIDED)
        return C.MAV_RESULT_ACCEPTED if ap.takeoff(alt) else C.MAV_RESULT_FAILED

    # --- offboard -----------------------------------------------------------------------

    def offboard_signal(self) -> bool:
        """A setpoint came within COM_OF_LOSS_T (simulated time)."""
        return self.setpoint_boot_s is not None and self.host.boot_s - self.setpoint_boot_s <= self.params.value(
            "COM_OF_LOSS_T")

    def setpoint(self, target: Target) -> bool:
        self.setpoint_boot_s = self.host.boot_s
        self.last_target = target
        ap = self.autopilot
        if self._offboard_failsafe is not None and ap.mode in self._offboard_failsafe and ap.flying:
            self._offboard_failsafe = None  # the signal is back: PX4 returns to the intended mode
            ap.set_mode(Mode.GUIDED)
            self.offboard = True
            ap.events.append(("text", "Offboard signal regained, back to OFFBOARD"))
        if self.offboard and ap.mode is Mode.GUIDED:
            self._fly(target)
        return True  # kept for a later switch to offboard, as PX4 does

    def _fly(self, target: Target) -> None:
        ap = self.autopilot
        if ap.is_copter:
            self.fly_guided_target(target)
            return
        if not ap.flying:
            return
        s = ap.state
        if target.north_m is not None and target.east_m is not None:  # circle the point
            ap.reposition(target.north_m, target.east_m, s.alt_m if target.alt_m is None else target.alt_m)
        elif target.velocity is not None and math.hypot(*target.velocity[:2]) > 0.1:
            ap.change_heading(math.atan2(target.velocity[1], target.velocity[0]))
            climb = target.velocity[2]
            ap.guided.alt_m = target.alt_m if target.alt_m is not None else s.alt_m + climb * 2.0
        elif target.alt_m is not None:
            ap.set_guided_position(None, None, target.alt_m, None, None, None)

    def step(self) -> None:
        ap = self.autopilot
        if self.offboard and ap.mode is not Mode.GUIDED:
            self.offboard = False  # the autopilot left it (e.g. landed and disarmed)
        if self.offboard and not self.offboard_signal():
            self.offboard = False
            action = int(self.params.value("COM_OBL_RC_ACT"))
            if action == OBL_ACT_RETURN:
                target, label = Mode.RTL, "Return"
            elif action == OBL_ACT_LAND and ap.is_copter:
                target, label = Mode.LAND, "Land"
            else:
                target, label = Mode.BRAKE, "Hold"
            ap.set_mode(target)
            self._offboard_failsafe = HOLDS if target is Mode.BRAKE else (target,)
            ap.events.append(("warning", f"Failsafe activated: no offboard signal, {label}"))

    # --- start --------------------------------------------------------------------------

    def on_start(self) -> None:
        ap = self.autopilot
        if self._held_in_hold and ap.mode in HOLDS and ap.has_mission:
            ap.request_mode(Mode.MISSION)
        self._held_in_hold = False

__all__ = ["Px4Flavour", "px4_params", "PX4_SW_VERSION"]

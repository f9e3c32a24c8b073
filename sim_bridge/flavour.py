"""Autopilot flavours: what differs between ArduPilot and PX4 at the MAVLink edge. No I/O.

Theory of operation
-------------------
:class:`sim_bridge.autopilot.Autopilot` flies the vehicle with one set of
internal modes (ArduPilot's mode numbers: AUTO, GUIDED, LOITER, RTL, LAND,
TAKEOFF ...) and one mission list whose item 0 is home. A :class:`Flavour`
maps that onto what one autopilot family shows a client:

* identity: MAV_AUTOPILOT, HEARTBEAT base/custom mode, AUTOPILOT_VERSION;
* mode changes: DO_SET_MODE / SET_MODE decoding and what a mode needs first;
* the parameter set (names, units, defaults) and how values are encoded;
* mission numbering: ``seq_offset`` is added to a client's item number to get
  the internal one (0 for ArduPilot, whose item 0 is home; 1 for PX4, which
  has no home item);
* guided/offboard semantics: what a SET_POSITION_TARGET_* does, and what
  happens per step (PX4's offboard-loss failsafe);
* the start: how a held scenario shows, and what releasing it does.

:class:`ArduPilotFlavour` is the simulator's original behaviour;
:class:`sim_bridge.px4.Px4Flavour` is PX4's. ``make_flavour(name)`` picks one.
The flavour calls back into :class:`sim_bridge.vehicle.SimVehicle` (``sim``)
for anything that needs the vehicle's frames or state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from companion.protocol import constants as C
from sim_bridge.autopilot import Limits
from sim_bridge.params import ParamTable, default_params

if TYPE_CHECKING:  # pragma: no cover
    from sim_bridge.vehicle import SimVehicle

#: ArduPilot 4.5.0 official, as AUTOPILOT_VERSION.flight_sw_version.
ARDUPILOT_SW_VERSION = (4 << 24) | (5 << 16) | (0 << 8) | 255
BASE_CAPABILITIES = (C.MAV_PROTOCOL_CAPABILITY_MISSION_INT | C.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                     | C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                     | C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED | C.MAV_PROTOCOL_CAPABILITY_MAVLINK2)


@dataclass(frozen=True)
class Target:
    """A validated SET_POSITION_TARGET_*, in the local frame; ``None`` fields are not commanded."""

    north_m: float | None
    east_m: float | None
    alt_m: float | None
    velocity: tuple[float, float, float] | None  # north, east, up
    yaw_rad: float | None
    yaw_rate_rad_s: float | None

    @property
    def empty(self) -> bool:
        return self.north_m is None and self.east_m is None and self.alt_m is None and self.velocity is None


class Flavour:
    """The ArduPilot-independent defaults; subclasses fill in an autopilot family."""

    name = "?"
    mav_autopilot = C.MAV_AUTOPILOT_INVALID
    #: Added to a client's mission item number to get the autopilot's (whose item 0 is always home).
    seq_offset = 0
    capabilities = BASE_CAPABILITIES
    flight_sw_version = 0
    #: Bits added to SYS_STATUS.onboard_control_sensors_health only.
    sys_status_extra_health = 0

    # --- set-up -------------------------------------------------------------------------

    def params(self, vehicle: str, speed_m_s: float, max_accel_m_s2: float, adsb_rate_hz: float,
               own_icao: int) -> ParamTable:
        raise NotImplementedError

    def limits(self, sim: "SimVehicle") -> Limits:
        raise NotImplementedError

    def configure(self, sim: "SimVehicle") -> None:
        """Set the autopilot's flavour-dependent knobs and its initial mode."""

    # --- identity -----------------------------------------------------------------------

    def heartbeat_modes(self, sim: "SimVehicle") -> tuple[int, int]:
        """(base_mode, custom_mode) for HEARTBEAT."""
        raise NotImplementedError

    def mode_label(self, sim: "SimVehicle") -> str:
        """The present mode's name as this autopilot calls it."""
        raise NotImplementedError

    # --- parameters ---------------------------------------------------------------------

    def encode_param(self, value: float, param_type: int) -> float:
        return value

    def decode_param(self, value: float, param_type: int) -> float | None:
        return value

    # --- commands -----------------------------------------------------------------------

    def do_set_mode(self, sim: "SimVehicle", params) -> int:
        """MAV_CMD_DO_SET_MODE -> MAV_RESULT."""
        raise NotImplementedError

    def set_mode_message(self, sim: "SimVehicle", base_mode: int, custom_mode: int) -> bool:
        raise NotImplementedError

    def takeoff(self, sim: "SimVehicle", params) -> int:
        raise NotImplementedError

    def reposition_refusal(self, sim: "SimVehicle", flags: int) -> int | None:
        """The MAV_RESULT refusing a DO_REPOSITION with these flags now, or None to fly it."""
        return None

    def on_reposition(self, sim: "SimVehicle") -> None:
        """A DO_REPOSITION (or guided MISSION_ITEM) is about to be flown."""

    # --- guided / offboard --------------------------------------------------------------

    def setpoint(self, sim: "SimVehicle", target: Target) -> bool:
        """A SET_POSITION_TARGET_*; False if it was ignored."""
        raise NotImplementedError

    def step(self, sim: "SimVehicle") -> None:
        """Once per physics step (also while the scenario is held)."""

    # --- start --------------------------------------------------------------------------

    def on_start(self, sim: "SimVehicle") -> None:
        """The held scenario has just been released."""


class ArduPilotFlavour(Flavour):
    """ArduCopter / ArduPlane: the internal modes are ArduPilot's own, so the mapping is the identity."""

    name = "ardupilot"
    mav_autopilot = C.MAV_AUTOPILOT_ARDUPILOTMEGA
    seq_offset = 0
    capabilities = BASE_CAPABILITIES | C.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    flight_sw_version = ARDUPILOT_SW_VERSION
    #: Modes in which ArduPilot sets MAV_MODE_FLAG_GUIDED_ENABLED.
    GUIDED_FLAG_MODES = ("AUTO", "RTL", "LOITER", "GUIDED", "CIRCLE", "POSHOLD", "BRAKE", "SMART_RTL", "TAKEOFF",
                         "QRTL")

    def params(self, vehicle, speed_m_s, max_accel_m_s2, adsb_rate_hz, own_icao) -> ParamTable:
        return default_params(vehicle, speed_m_s, max_accel_m_s2, adsb_rate_hz, own_icao)

    def limits(self, sim) -> Limits:
        own, p = sim.scenario.ownship, sim.params
        if sim.vehicle == "copter":
            return Limits(cruise_speed_m_s=p.value("WPNAV_SPEED") / 100.0, wp_radius_m=p.value("WPNAV_RADIUS") / 100.0,
                          loiter_radius_m=0.0, rtl_alt_m=p.value("RTL_ALT") / 100.0, takeoff_alt_m=10.0,
                          min_speed_m_s=0.1, max_speed_m_s=own.speed_m_s)
        return Limits(cruise_speed_m_s=p.value("AIRSPEED_CRUISE"), wp_radius_m=p.value("WP_RADIUS"),
                      loiter_radius_m=abs(p.value("WP_LOITER_RAD")), rtl_alt_m=p.value("RTL_ALTITUDE"),
                      takeoff_alt_m=p.value("TKOFF_ALT"), min_speed_m_s=p.value("AIRSPEED_MIN"),
                      max_speed_m_s=p.value("AIRSPEED_MAX"))

    def configure(self, sim) -> None:
        ap = sim.autopilot
        if sim.options.start_grounded:
            ap.mode = ap.modes["STABILIZE" if sim.vehicle == "copter" else "MANUAL"]

    def heartbeat_modes(self, sim) -> tuple[int, int]:
        ap = sim.autopilot
        base = C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | C.MAV_MODE_FLAG_STABILIZE_ENABLED
        if any(ap.mode_is(m) for m in self.GUIDED_FLAG_MODES):
            base |= C.MAV_MODE_FLAG_GUIDED_ENABLED
        if ap.armed:
            base |= C.MAV_MODE_FLAG_SAFETY_ARMED
        return base, ap.mode

    def mode_label(self, sim) -> str:
        return C.mode_name(sim.vehicle, sim.autopilot.mode) or str(sim.autopilot.mode)

    def do_set_mode(self, sim, p) -> int:
        if not int(p[0]) & C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return C.MAV_RESULT_DENIED
        return C.MAV_RESULT_ACCEPTED if sim.set_internal_mode(int(p[1])) else C.MAV_RESULT_DENIED

    def set_mode_message(self, sim, base_mode, custom_mode) -> bool:
        return sim.set_internal_mode(custom_mode)

    def takeoff(self, sim, p) -> int:
        ap = sim.autopilot
        alt = p[6]
        if not math.isfinite(alt) or not 0.0 < alt <= 10_000.0:
            return C.MAV_RESULT_DENIED
        if not ap.armed or not ap.landed:
            return C.MAV_RESULT_FAILED
        return C.MAV_RESULT_ACCEPTED if ap.takeoff(alt) else C.MAV_RESULT_FAILED

    def reposition_refusal(self, sim, flags: int) -> int | None:
        if not sim.autopilot.mode_is("GUIDED") and not flags & C.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            # ArduCopter says DENIED, ArduPlane FAILED
            return C.MAV_RESULT_DENIED if sim.vehicle == "copter" else C.MAV_RESULT_FAILED
        return None

    def setpoint(self, sim, target: Target) -> bool:
        """ArduPilot: used in GUIDED only (copter: all of it; plane: the altitude)."""
        return sim.fly_guided_target(target)


def make_flavour(name: str) -> Flavour:
    if name == "ardupilot":
        return ArduPilotFlavour()
    if name == "px4":
        from sim_bridge.px4 import Px4Flavour
        return Px4Flavour()
    raise ValueError(f"unknown autopilot {name!r}")


__all__ = ["Flavour", "ArduPilotFlavour", "Target", "make_flavour"]

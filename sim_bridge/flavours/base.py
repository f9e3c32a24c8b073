"""What every flavour shares, and the narrow interface a flavour has to its host. No I/O.

Theory of operation
-------------------
:class:`sim_bridge.autopilot.Autopilot` flies the vehicle in its own neutral
modes (:class:`~sim_bridge.autopilot.Mode`) with one mission list whose item 0
is home. A :class:`Flavour` shows that the way one autopilot family does, with
the family's facts from :mod:`companion.protocol.autopilots` (custom mode
numbers, mission numbering, parameter encoding, MAV_AUTOPILOT):

* identity: HEARTBEAT base/custom mode, AUTOPILOT_VERSION, SYS_STATUS extras;
* mode changes: DO_SET_MODE / SET_MODE decoding into a neutral mode, and what a
  mode needs first;
* the parameter set (names, units, defaults), the limits the autopilot takes
  from it, and how values are encoded;
* mission numbering: :attr:`Flavour.seq_offset` is added to a client's item
  number to get the autopilot's (``1 - first_item_seq``: 0 on ArduPilot, whose
  item 0 is home; 1 on PX4, which has no home item);
* guided/offboard semantics: what a SET_POSITION_TARGET_* does, and what
  happens per step (PX4's offboard-loss failsafe);
* the start: how a held scenario shows, and what releasing it does.

Construction has two steps. ``Flavour(setup)`` takes plain inputs only
(:class:`Setup`: vehicle type, scenario speed, start options) and gives what
the host needs to build the vehicle: :attr:`Flavour.params`,
:meth:`Flavour.limits`, :attr:`Flavour.initial_mode`, :attr:`Flavour.rules`.
Once the host is complete it calls :meth:`Flavour.attach`; from then on the
flavour asks the host for no more than :class:`FlavourHost` says.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

from companion.protocol import autopilots
from companion.protocol import constants as C
from companion.protocol import px4 as P
from sim_bridge.autopilot import Autopilot, FlightRules, Limits, Mode
from sim_bridge.params import ParamTable

BASE_CAPABILITIES = (C.MAV_PROTOCOL_CAPABILITY_MISSION_INT | C.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                     | C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                     | C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED | C.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
#: The autopilot's own number of the first mission item it flies (its item 0 is home).
AUTOPILOT_FIRST_ITEM_SEQ = 1


@dataclass(frozen=True)
class Setup:
    """The plain inputs a flavour is configured from, before any vehicle exists."""

    vehicle: str  # "copter" or "plane"
    speed_m_s: float  # the scenario's speed
    max_accel_m_s2: float
    adsb_rate_hz: float
    own_icao: int = 0  # the ownship's ICAO address (0: none)
    start_grounded: bool = False
    held: bool = True  # the scenario waits at t = 0 for a start


class FlavourHost(Protocol):
    """What a flavour may ask of the vehicle it is attached to."""

    @property
    def autopilot(self) -> Autopilot: ...

    @property
    def boot_s(self) -> float:
        """The simulated boot clock (s)."""
        ...

    def start(self) -> None:
        """Release the held scenario (nothing if it runs)."""
        ...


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
    """One autopilot family's face on the simulated autopilot; subclasses fill in a family."""

    #: The family model of companion.protocol.autopilots this flavour shows.
    family_type: ClassVar[type[autopilots.Autopilot]]
    flight_sw_version: ClassVar[int] = 0
    #: Bits added to SYS_STATUS.onboard_control_sensors_health only.
    sys_status_extra_health: ClassVar[int] = 0

    def __init__(self, setup: Setup):
        self.setup = setup
        self.vehicle = setup.vehicle
        self.family = self.family_type(setup.vehicle)
        self.params: ParamTable = self._params(setup)
        self._host: FlavourHost | None = None

    # --- set-up -------------------------------------------------------------------------

    @property
    def name(self) -> str:
        return self.family.name

    def _params(self, setup: Setup) -> ParamTable:
        raise NotImplementedError

    def limits(self) -> Limits:
        """The autopilot's numbers, from the present parameters."""
        raise NotImplementedError

    @property
    def initial_mode(self) -> Mode:
        return Mode.MISSION

    @property
    def rules(self) -> FlightRules:
        return FlightRules()

    def attach(self, host: FlavourHost) -> None:
        """The vehicle is complete: from now on the flavour acts on it."""
        self._host = host

    @property
    def host(self) -> FlavourHost:
        if self._host is None:
            raise RuntimeError("flavour not attached to a vehicle yet")
        return self._host

    @property
    def autopilot(self) -> Autopilot:
        return self.host.autopilot

    # --- identity -----------------------------------------------------------------------

    @property
    def mav_autopilot(self) -> int:
        return self.family.mav_autopilot

    @property
    def capabilities(self) -> int:
        encoding = (P.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE if self.family.int_params_bytewise
                    else C.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
        return BASE_CAPABILITIES | encoding

    @property
    def seq_offset(self) -> int:
        """Added to a client's mission item number to get the autopilot's (whose item 0 is always home)."""
        return AUTOPILOT_FIRST_ITEM_SEQ - self.family.first_item_seq

    @property
    def home_is_item_0(self) -> bool:
        """A client's mission has home as item 0 (else the autopilot's home item is hidden from it)."""
        return self.family.home_is_item_0

    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode of the present mode."""
        raise NotImplementedError

    def heartbeat_modes(self) -> tuple[int, int]:
        """(base_mode, custom_mode) for HEARTBEAT."""
        raise NotImplementedError

    def mode_label(self) -> str:
        """The present mode's name as this autopilot calls it."""
        return self.family.mode_label(self.custom_mode())

    # --- parameters ---------------------------------------------------------------------

    def encode_param(self, value: float, param_type: int) -> float:
        """PARAM_VALUE.param_value of a parameter."""
        return self.family.encode_param(value, param_type != C.MAV_PARAM_TYPE_REAL32)[0]

    def decode_param(self, value: float, param_type: int) -> float | None:
        """The value a PARAM_SET carries for a parameter of ``param_type``; None if it carries none."""
        if param_type == C.MAV_PARAM_TYPE_REAL32:
            return value
        if self.family.int_params_bytewise and P.looks_cast(value):
            return float(value)  # a client that casts (a pymavlink script) to a bytewise autopilot: be lenient
        number = self.family.decode_param(value, param_type)
        return None if number is None else float(number)

    # --- commands -----------------------------------------------------------------------

    def do_set_mode(self, params) -> int:
        """MAV_CMD_DO_SET_MODE -> MAV_RESULT."""
        raise NotImplementedError

    def set_mode_message(self, base_mode: int, custom_mode: int) -> bool:
        raise NotImplementedError

    def takeoff(self, params) -> int:
        raise NotImplementedError

    def reposition_refusal(self, flags: int) -> int | None:
        """The MAV_RESULT refusing a DO_REPOSITION with these flags now, or None to fly it."""
        return None

    def on_reposition(self) -> None:
        """A DO_REPOSITION (or guided MISSION_ITEM, or MISSION_START) is about to be flown."""

    # --- guided / offboard --------------------------------------------------------------

    def setpoint(self, target: Target) -> bool:
        """A SET_POSITION_TARGET_*; False if it was ignored."""
        raise NotImplementedError

    def fly_guided_target(self, target: Target) -> bool:
        """Hand a target to the autopilot's GUIDED mode; False if it cannot take it now."""
        ap = self.autopilot
        if target.empty:
            # Nothing to fly to (e.g. acceleration only): a yaw, if any, and keep the present target.
            if target.yaw_rad is not None and ap.is_copter and ap.mode is Mode.GUIDED and ap.flying:
                ap.condition_yaw(target.yaw_rad, None)
                return True
            return False
        return ap.set_guided_position(target.north_m, target.east_m, target.alt_m, target.velocity, target.yaw_rad,
                                      target.yaw_rate_rad_s)

    def step(self) -> None:
        """Once per physics step (also while the scenario is held)."""

    # --- start --------------------------------------------------------------------------

    def on_start(self) -> None:
        """The held scenario has just been released."""


__all__ = ["Flavour", "FlavourHost", "Setup", "Target", "BASE_CAPABILITIES", "AUTOPILOT_FIRST_ITEM_SEQ"]

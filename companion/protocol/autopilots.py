"""One model of the autopilot families: everything the daemon, the SITL harness and the simulator
need to know about how ArduPilot and PX4 differ. Nothing outside this module tests which one it is.

The daemon speaks of five modes by their role: GUIDED (it steers), AUTO (the mission flies), HOLD
(where it leaves a vehicle it stops steering: a mode that keeps position and altitude with no pilot
input), LOITER (what ``on_exit = "loiter"`` asks for) and AVOID (the autopilot's own ADS-B
avoidance, if it has a mode for it).

=================  ===================  ==================  ==========================
                   ArduCopter           ArduPlane           PX4 (any vehicle)
=================  ===================  ==================  ==========================
GUIDED             GUIDED               GUIDED              OFFBOARD
AUTO               AUTO                 AUTO                MISSION (AUTO.MISSION)
HOLD               BRAKE                LOITER              Hold (AUTO.LOITER)
LOITER             LOITER               LOITER              Hold (AUTO.LOITER)
AVOID              AVOID_ADSB           AVOID_ADSB          (none)
steered by         velocity target      GUIDED_CHANGE_      velocity setpoint
                                        HEADING
first mission      1 (item 0 is home)   1 (item 0 is home)  0
item flown
DO_SET_MODE        param2 = custom      param2 = custom     param2 = main, param3 = sub
integer params     cast to float        cast to float       bytewise (the int32's bits)
own avoidance      AVD_ENABLE,          AVD_ENABLE,         NAV_TRAFF_AVOID
                   AVD_F_ACTION (>= 2)  AVD_F_ACTION (>= 2) (>= 2: Return/Land/Hold)
setpoints lapse    GUIDED holds the     GUIDED holds the    failsafe to Hold after
                   last target          last target         COM_OF_LOSS_T
=================  ===================  ==================  ==========================

ArduCopter's LOITER follows the throttle stick: without RC input (a companion-only or a SITL set-up)
it descends, so it is not HOLD; BRAKE holds where the vehicle stops until the mode is changed. The
numbers themselves are in :mod:`companion.protocol.ardupilot` and :mod:`companion.protocol.px4`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from companion.protocol import ardupilot, px4
from companion.protocol import constants as C
from companion.protocol.records import CommandLong

AUTOPILOTS = ("ardupilot", "px4")
VEHICLES = ("copter", "plane")
ROLES = ("GUIDED", "AUTO", "HOLD", "LOITER", "AVOID")


@dataclass(frozen=True, kw_only=True)
class OnboardAvoidance:
    """The autopilot's own ADS-B avoidance would take the vehicle from the daemon: what to tell whom."""

    text: str  # the whole story, for the log and stdout
    fix: str  # the parameter change that stops it
    short: str  # a STATUSTEXT (<= 50 characters)
    fields: dict = field(default_factory=dict)  # the parameter values, for the decision log


class Autopilot:
    """One autopilot family flying one vehicle type ("copter" or "plane")."""

    name: ClassVar[str]  # as configs spell it
    label: ClassVar[str]  # as people write it
    mav_autopilot: ClassVar[int]  # HEARTBEAT.autopilot
    #: The sequence number, as a client sees it, of the first mission item flown.
    first_item_seq: ClassVar[int]
    #: Integer parameters carry the int32's bits in PARAM_VALUE's float (else: cast to float).
    int_params_bytewise: ClassVar[bool]
    #: The parameters of the autopilot's own traffic avoidance, and of its ADS-B receiver, that the daemon reads.
    avoidance_params: ClassVar[tuple[str, ...]]
    adsb_params: ClassVar[tuple[str, ...]]
    #: The parameter holding the ICAO address our ADS-B out transmits; None: not read.
    address_param: ClassVar[str | None]
    #: Where the user turns on the ADSB_VEHICLE stream of the daemon's port.
    adsb_stream_setting: ClassVar[str]
    #: GUIDED fails safe to HOLD by itself when the daemon's setpoints stop (PX4's offboard loss).
    setpoint_loss_failsafe: ClassVar[bool]
    #: The daemon talks to it through MAVSDK (companion.daemon.mavsdk_link): no MAVLink signing, no raw tlog.
    through_mavsdk: ClassVar[bool]

    def __init__(self, vehicle: str):
        if vehicle not in VEHICLES:
            raise ValueError(f"vehicle: {vehicle!r}: expected one of {', '.join(VEHICLES)}")
        self.vehicle = vehicle
        #: {role: custom mode} for the roles in :data:`ROLES`; AVOID is None where there is no such mode.
        self.modes: dict[str, int | None] = self._role_modes()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.vehicle!r})"

    @property
    def checked_params(self) -> tuple[str, ...]:
        return self.avoidance_params + self.adsb_params + ((self.address_param,) if self.address_param else ())

    @property
    def home_is_item_0(self) -> bool:
        """The mission's item 0 is home, not flown, and rewritten by the autopilot when it arms."""
        return self.first_item_seq == 1

    @property
    def velocity_steers(self) -> bool:
        """A velocity target steers this vehicle (else a heading command does, as on ArduPlane)."""
        return True

    def _role_modes(self) -> dict[str, int | None]:
        raise NotImplementedError

    def mode_number(self, name: str) -> int:
        """The custom mode of one of this autopilot's own mode names (KeyError if it has none)."""
        raise NotImplementedError

    def mode_name(self, custom_mode: int) -> str | None:
        """This autopilot's own name of a custom mode, None if it is not one of its modes."""
        raise NotImplementedError

    def mode_label(self, custom_mode: int | None) -> str:
        """A custom mode as people read it: its name, or the number when it has none."""
        if custom_mode is None:
            return "None"
        return self.mode_name(custom_mode) or str(custom_mode)

    def role_label(self, role: str) -> str:
        """What a role (GUIDED, AUTO, ...) is called on this autopilot: OFFBOARD, MISSION, BRAKE..."""
        number = self.modes[role]
        return self.mode_label(number) if number is not None else role

    def set_mode_params(self, custom_mode: int) -> tuple[float, float, float]:
        """MAV_CMD_DO_SET_MODE's param1..param3 for a custom mode."""
        raise NotImplementedError

    def set_mode_command(self, custom_mode: int, target_system: int, target_component: int) -> CommandLong:
        param1, param2, param3 = self.set_mode_params(custom_mode)
        return CommandLong(target_system=target_system, target_component=target_component,
                           command=C.MAV_CMD_DO_SET_MODE, param1=param1, param2=param2, param3=param3)

    def encode_param(self, value: float, integer: bool) -> tuple[float, int]:
        """PARAM_SET's (param_value, param_type) of a value."""
        if integer and self.int_params_bytewise:
            return px4.int_to_bytewise(int(value)), C.MAV_PARAM_TYPE_INT32
        return float(value), C.MAV_PARAM_TYPE_REAL32

    def decode_param(self, value: float, param_type: int) -> float | None:
        """The value a PARAM_VALUE carries; None if a bytewise integer lost its bits."""
        if self.int_params_bytewise and param_type != C.MAV_PARAM_TYPE_REAL32:
            return px4.bytewise_to_int(value)
        return value

    def onboard_avoidance(self, params: dict[str, float], unanswered: set[str]) -> OnboardAvoidance | None:
        """Whether the autopilot's own avoidance, as ``params`` set it, takes the vehicle from the daemon.

        None: it does not, or it cannot be told yet (a parameter it depends on is in ``unanswered``).
        """
        raise NotImplementedError


class ArduPilot(Autopilot):
    name = "ardupilot"
    label = "ArduPilot"
    mav_autopilot = C.MAV_AUTOPILOT_ARDUPILOTMEGA
    first_item_seq = 1
    int_params_bytewise = False
    avoidance_params = ardupilot.AVOIDANCE_PARAMS
    adsb_params = ardupilot.ADSB_PARAMS
    address_param = ardupilot.ADDRESS_PARAM
    adsb_stream_setting = ardupilot.ADSB_STREAM_PARAM
    setpoint_loss_failsafe = False
    through_mavsdk = False

    @property
    def velocity_steers(self) -> bool:
        return self.vehicle == "copter"  # ArduPlane's GUIDED takes a heading (GUIDED_CHANGE_HEADING)

    def _role_modes(self) -> dict[str, int | None]:
        table = ardupilot.mode_table(self.vehicle)
        hold = table["BRAKE"] if self.vehicle == "copter" else table["LOITER"]
        return {"GUIDED": table["GUIDED"], "AUTO": table["AUTO"], "HOLD": hold, "LOITER": table["LOITER"],
                "AVOID": table["AVOID_ADSB"]}

    def mode_number(self, name: str) -> int:
        return ardupilot.mode_table(self.vehicle)[name]

    def mode_name(self, custom_mode: int) -> str | None:
        return ardupilot.mode_name(self.vehicle, custom_mode)

    def set_mode_params(self, custom_mode: int) -> tuple[float, float, float]:
        return float(C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(custom_mode), 0.0

    def onboard_avoidance(self, params: dict[str, float], unanswered: set[str]) -> OnboardAvoidance | None:
        enable, action = params.get("AVD_ENABLE"), params.get("AVD_F_ACTION")
        if enable is None or action is None or not (enable >= 1 and action >= 2):
            return None
        if "AVD_F_RCVRY" not in params and "AVD_F_RCVRY" in unanswered:
            return None  # said once, with what it does afterwards
        recovery = params.get("AVD_F_RCVRY")
        text = (f"ArduPilot's own avoidance is on (AVD_ENABLE={enable:g}, AVD_F_ACTION={action:g}): its "
                f"AVOID_ADSB mode overrides GUIDED")
        if recovery == 1:
            text += ("; AVD_F_RCVRY=1 then gives GUIDED back, and the daemon hands the vehicle back to AUTO "
                     "at the leg's item")
        return OnboardAvoidance(text=text, fix="set AVD_F_ACTION <= 1",
                                short="DAA: AVD_F_ACTION>=2 overrides GUIDED" + (", RCVRY=1" if recovery == 1 else ""),
                                fields={"enable": enable, "action": action, "recovery": recovery})


class Px4(Autopilot):
    name = "px4"
    label = "PX4"
    mav_autopilot = px4.MAV_AUTOPILOT_PX4
    first_item_seq = 0
    int_params_bytewise = True
    avoidance_params = px4.AVOIDANCE_PARAMS
    adsb_params = ()
    address_param = None
    adsb_stream_setting = "its ADSB_VEHICLE stream"
    setpoint_loss_failsafe = True
    through_mavsdk = True

    def _role_modes(self) -> dict[str, int | None]:
        return {**px4.DAA_MODES, "LOITER": px4.DAA_MODES["HOLD"], "AVOID": None}

    def mode_number(self, name: str) -> int:
        return px4.custom_mode(*px4.MODES[name])

    def mode_name(self, custom_mode: int) -> str | None:
        return px4.custom_mode_name(custom_mode)

    def set_mode_params(self, custom_mode: int) -> tuple[float, float, float]:
        main, sub = px4.split_custom_mode(custom_mode)
        return float(C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)

    def onboard_avoidance(self, params: dict[str, float], unanswered: set[str]) -> OnboardAvoidance | None:
        action = params.get("NAV_TRAFF_AVOID")
        if action is None or action < 2:
            return None
        return OnboardAvoidance(
            text=f"PX4's own traffic avoidance is on (NAV_TRAFF_AVOID={action:g}): its Return/Land/Hold overrides "
                 f"OFFBOARD",
            fix="set NAV_TRAFF_AVOID <= 1", short="DAA: NAV_TRAFF_AVOID>=2 overrides us", fields={"action": action})


_FAMILIES: dict[str, type[Autopilot]] = {family.name: family for family in (ArduPilot, Px4)}


def family(name: str) -> type[Autopilot]:
    """The autopilot family ``name`` ("ardupilot", "px4"); what it is for every vehicle is on the class."""
    try:
        return _FAMILIES[name]
    except KeyError:
        raise ValueError(f"autopilot: {name!r}: expected one of {', '.join(AUTOPILOTS)}") from None


def autopilot(name: str, vehicle: str) -> Autopilot:
    """The model of autopilot family ``name`` ("ardupilot", "px4") flying ``vehicle`` ("copter", "plane")."""
    return family(name)(vehicle)

"""The simulated autopilot: flight modes, mission, guided targets. No I/O, no MAVLink bytes.

Theory of operation
-------------------
:class:`Autopilot` owns the ownship's :class:`VehicleState` and steps it with
the core's vehicle model (:class:`PlaneModel` or :class:`CopterModel`), so the
ground truth can never exceed the scenario's limits. Each step it turns the
current flight mode into a :class:`Setpoint` (course, speed, altitude).

Its modes are its own: a :class:`Mode` says what the simulated vehicle does,
not what any autopilot calls it. Each flavour (:mod:`sim_bridge.flavours`)
maps its autopilot family's custom modes onto them and back; several custom
modes may fly as one :class:`Mode` (ArduCopter's LOITER, CIRCLE, BRAKE and
POSHOLD all hold where they were entered), and the flavour may tag the mode it
asked for with an opaque ``variant`` (its own custom mode), which the autopilot
keeps until the mode changes and drops when it changes mode by itself.

* MISSION flies the mission (:class:`NavItem` list; item 0 is home, always),
  reporting each reached item in :attr:`Autopilot.events`.
* GUIDED: a copter flies to a position target, or at a velocity target (which
  times out after :attr:`FlightRules.guided_velocity_timeout_s`), with an
  optional yaw target; a plane loiters about its guided point, or holds a
  commanded course, and takes only the altitude from position targets.
* LOITER holds (copter) or circles (plane) where it was entered; BRAKE is
  LOITER about where a copter braking now comes to rest; RTL returns to home
  (copter lands and disarms, plane circles home at RTL altitude); LAND
  descends (a copter disarms on the ground); TAKEOFF (plane) climbs out on its
  heading.
* LEVEL, COAST and ORBIT are the modes whose own logic is not simulated (no
  RC, no attitude control): a copter holds, a plane flies wings level (LEVEL,
  COAST) or circles (ORBIT); LEVEL takes the point where it was entered, COAST
  and ORBIT keep the last one.

Everything is in the scenario's local level frame: ``north_m``, ``east_m`` and
``alt_m`` above the origin; angles in radians. The MAVLink side
(:mod:`sim_bridge.vehicle`) converts lat/lon and degrees before calling in.

This file is over 400 lines because it is one state machine over one
:class:`VehicleState`: every mode reads and writes the same fields
(``loiter_center``, ``guided``, ``current_seq``, the yaw targets), and the
mission (AUTO) logic steers with the same helpers as the other modes; split,
each part would take the whole state anyway.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

from companion.core.vehicle import ALTITUDE_GAIN_1_S, CopterModel, PlaneModel, Setpoint, VehicleState
from companion.protocol import constants as C

#: ArduCopter stops after this long without a new velocity target (s).
GUIDED_VELOCITY_TIMEOUT_S = 3.0
#: Copter yaw rate when turning to a CONDITION_YAW / guided yaw target (rad/s).
DEFAULT_YAW_RATE_RAD_S = math.radians(90.0)
#: Below this altitude a descending copter is on the ground (m).
LANDED_ALT_M = 0.2
LAND_SPEED_M_S = 1.0

NAV_COMMANDS = {C.MAV_CMD_NAV_WAYPOINT, C.MAV_CMD_NAV_SPLINE_WAYPOINT, C.MAV_CMD_NAV_TAKEOFF, C.MAV_CMD_NAV_LAND,
                C.MAV_CMD_NAV_RETURN_TO_LAUNCH, C.MAV_CMD_NAV_LOITER_UNLIM, C.MAV_CMD_NAV_LOITER_TIME,
                C.MAV_CMD_NAV_LOITER_TURNS, C.MAV_CMD_NAV_LOITER_TO_ALT}


class Mode(StrEnum):
    """What the simulated vehicle does: the autopilot's own modes, no autopilot family's numbers."""

    MISSION = "MISSION"  # fly the mission
    GUIDED = "GUIDED"  # fly the guided target (position, velocity, course, yaw)
    LOITER = "LOITER"  # copter: hold where entered; plane: circle there
    BRAKE = "BRAKE"  # copter: brake, then hold where it comes to rest; plane: as LOITER
    LEVEL = "LEVEL"  # not simulated: copter holds where entered, plane flies wings level at that altitude
    COAST = "COAST"  # not simulated: copter holds the last hold point, plane flies wings level at its altitude
    ORBIT = "ORBIT"  # not simulated: copter holds the last hold point, plane circles it
    RTL = "RTL"  # return home (copter: land there and disarm; plane: circle it at RTL altitude)
    LAND = "LAND"  # descend where it is (copter: disarm on the ground)
    TAKEOFF = "TAKEOFF"  # plane: climb out on its heading to the takeoff altitude


#: Modes that hold (copter) or circle (plane) a point.
_HOLDING = (Mode.LOITER, Mode.BRAKE, Mode.ORBIT)


@dataclass(frozen=True)
class FlightRules:
    """How an autopilot family flies where the families differ (the flavour gives them)."""

    #: A copter's GUIDED velocity target stops after this long without a new one (s).
    guided_velocity_timeout_s: float = GUIDED_VELOCITY_TIMEOUT_S
    #: A plane switches to RTL at the end of its mission (ArduPlane) instead of loitering there (PX4).
    plane_rtl_at_mission_end: bool = True


def wrap_pi(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class NavItem:
    """A mission item in the local frame; ``has_position`` False means "here"."""

    seq: int
    command: int
    north_m: float = 0.0
    east_m: float = 0.0
    alt_m: float = 0.0
    has_position: bool = True
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0


@dataclass
class GuidedTarget:
    """What GUIDED was last told. ``None`` fields are not commanded."""

    position: tuple[float, float, float] | None = None  # north, east, alt
    velocity: tuple[float, float, float] | None = None  # north, east, up
    velocity_time_s: float = 0.0
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None
    course_rad: float | None = None  # plane: GUIDED_CHANGE_HEADING
    alt_m: float | None = None  # plane: altitude from position targets
    loiter_radius_m: float | None = None  # plane: DO_REPOSITION's radius (None: WP_LOITER_RAD)
    clockwise: bool = True  # plane: DO_REPOSITION's loiter direction


@dataclass
class Limits:
    """Per-vehicle numbers the modes use (the parameter set writes these)."""

    cruise_speed_m_s: float
    wp_radius_m: float
    loiter_radius_m: float
    rtl_alt_m: float
    takeoff_alt_m: float
    min_speed_m_s: float
    max_speed_m_s: float


class Autopilot:
    """One ownship flown in :class:`Mode` s, within the vehicle model's limits."""

    def __init__(self, vehicle: str, model: PlaneModel | CopterModel, state: VehicleState,
                 home: tuple[float, float, float], limits: Limits, max_accel_m_s2: float,
                 armed: bool = True, landed: bool = False, mode: Mode = Mode.MISSION,
                 rules: FlightRules = FlightRules()):
        self.vehicle = vehicle
        self.model = model
        self.state = state
        self.home = home
        self.limits = limits
        self.max_accel_m_s2 = max_accel_m_s2
        self.armed = armed
        self.landed = landed
        self.taking_off_to_m: float | None = None
        self.mode = Mode.MISSION
        #: The flavour's tag of the mode it asked for (opaque here); None once the autopilot changes mode itself.
        self.mode_variant: object = None
        self.mission: list[NavItem] = []
        self.current_seq = 0
        self.mission_complete = False
        self.mission_started = False
        self.loiter_center: tuple[float, float, float] | None = None
        self.guided = GuidedTarget()
        self.yaw_target_rad: float | None = None
        self.yaw_rate_rad_s = DEFAULT_YAW_RATE_RAD_S
        self.yaw_spin_rad_s: float | None = None  # guided yaw-rate target (copter)
        self.speed_override_m_s: float | None = None
        self.time_s = 0.0
        self._item_started_s = 0.0
        self._arrived_s: float | None = None
        self._jumps_done: dict[int, int] = {}  # DO_JUMP item seq -> jumps made
        self.nav_target: tuple[float, float, float] | None = None  # the point steered for in the last step
        self.events: list[tuple[str, object]] = []  # ("reached", seq), ("text", message), ("warning", message)
        self.rules = rules
        self.set_mode(mode)

    # --- queries ---------------------------------------------------------------------

    @property
    def is_copter(self) -> bool:
        return self.vehicle == "copter"

    def mode_is(self, mode: Mode | str) -> bool:
        """In ``mode`` (a :class:`Mode` or its name; ValueError for anything else)."""
        return self.mode is Mode(mode)

    @property
    def has_mission(self) -> bool:
        """A mission with at least one item besides home."""
        return len(self.mission) > 1

    @property
    def flying(self) -> bool:
        return self.armed and not self.landed

    def target_speed_m_s(self) -> float:
        if self.speed_override_m_s is not None:
            return self.speed_override_m_s
        return self.limits.cruise_speed_m_s

    def brake_point(self) -> tuple[float, float, float]:
        """Where a copter braking now (at 0.8 x its acceleration) comes to rest, at its altitude."""
        s = self.state
        v = s.ground_speed_m_s
        reach = v * v / (2.0 * 0.8 * self.max_accel_m_s2) / v if v > 1e-6 else 0.0
        return (s.north_m + s.velocity_north_m_s * reach, s.east_m + s.velocity_east_m_s * reach, s.alt_m)

    # --- commands (return True if accepted) -------------------------------------------

    def set_mode(self, mode: Mode, variant: object = None) -> bool:
        """Enter ``mode`` (tagged with the flavour's ``variant``); False if this vehicle cannot fly it."""
        if not isinstance(mode, Mode) or mode is Mode.TAKEOFF and self.is_copter:
            return False  # a copter takes off in GUIDED (takeoff())
        previous = self.mode
        self.mode, self.mode_variant = mode, variant
        if previous is not mode:
            self.yaw_target_rad = self.yaw_spin_rad_s = None  # yaw targets last until the mode changes
        here = (self.state.north_m, self.state.east_m, self.state.alt_m)
        if mode is Mode.GUIDED and previous is not mode:
            self.guided = GuidedTarget()
            self.loiter_center = here
        elif mode is Mode.LOITER or mode is Mode.LEVEL:
            self.loiter_center = here
        elif mode is Mode.BRAKE:
            self.loiter_center = self.brake_point() if self.is_copter and self.flying else here
        elif mode is Mode.MISSION and previous is not mode:
            self._item_started_s = self.time_s
            if (self.current_seq == 0 or self.mission_complete) and len(self.mission) > 1:
                self.current_seq, self.mission_complete = 1, False  # a finished mission starts again
                self._jumps_done = {}
        if self.landed and mode is not Mode.MISSION:
            self.taking_off_to_m = None
        return True

    def request_mode(self, mode: Mode, variant: object = None) -> bool:
        """A mode asked for from outside: MISSION needs a mission, and entering it starts the mission."""
        if mode is Mode.MISSION and not self.has_mission:
            return False
        was_mission = self.mode is Mode.MISSION
        if not self.set_mode(mode, variant):
            return False
        if mode is Mode.MISSION and not was_mission:
            self.mission_started = True
        return True

    def _switch(self, mode: Mode) -> None:
        """The autopilot changes mode by itself (end of a takeoff, of a mission): no entry, no variant."""
        self.mode, self.mode_variant = mode, None

    def arm(self) -> None:
        self.armed = True

    def disarm(self) -> None:
        self.armed = False
        self.taking_off_to_m = None

    def takeoff(self, alt_m: float) -> bool:
        """Climb to ``alt_m`` above home: copter in GUIDED, plane via its TAKEOFF mode."""
        if not self.armed or not self.landed:
            return False
        if self.is_copter:
            if self.mode is not Mode.GUIDED:
                return False
            self.loiter_center = (self.state.north_m, self.state.east_m, self.home[2] + alt_m)
            self.guided = GuidedTarget(position=self.loiter_center)
        else:
            self._switch(Mode.TAKEOFF)
        self.taking_off_to_m = self.home[2] + alt_m
        self.landed = False
        return True

    def set_mission(self, items: list[NavItem]) -> None:
        self.mission = list(items)
        self._jumps_done = {}
        self.current_seq = 1 if len(self.mission) > 1 else 0
        self.mission_complete = False
        self._item_started_s = self.time_s

    def set_current(self, seq: int) -> bool:
        if not 0 <= seq < max(1, len(self.mission)):
            return False
        self.current_seq = max(1, seq) if len(self.mission) > 1 else seq
        self.mission_complete = False
        self._item_started_s = self.time_s
        return True

    def start_mission(self) -> bool:
        if len(self.mission) <= 1:
            return False
        if self.mode is not Mode.MISSION:
            self.set_mode(Mode.MISSION)
        if self.mission_complete:
            self.current_seq, self.mission_complete = 1, False
        self.mission_started = True
        if self.landed and self.armed:
            self._maybe_auto_takeoff()
        return True

    def reposition(self, north_m: float, east_m: float, alt_m: float, loiter_radius_m: float | None = None,
                   clockwise: bool = True) -> None:
        """Fly to (copter) / loiter about (plane; radius and direction optional) a point, in GUIDED."""
        if self.mode is not Mode.GUIDED:
            self.set_mode(Mode.GUIDED)
        if self.is_copter:
            self.guided = GuidedTarget(position=(north_m, east_m, alt_m))
        else:
            self.guided = GuidedTarget(alt_m=alt_m, loiter_radius_m=loiter_radius_m, clockwise=clockwise)
            self.loiter_center = (north_m, east_m, alt_m)

    def set_guided_position(self, north_m: float | None, east_m: float | None, alt_m: float | None,
                            velocity: tuple[float, float, float] | None, yaw_rad: float | None,
                            yaw_rate_rad_s: float | None) -> bool:
        """A SET_POSITION_TARGET_*: copter uses all of it, plane only the altitude."""
        if self.mode is not Mode.GUIDED or not self.flying:
            return False
        if not self.is_copter:
            if alt_m is not None:
                self.guided.alt_m = alt_m
                if self.loiter_center is not None and self.guided.course_rad is None:
                    self.loiter_center = (*self.loiter_center[:2], alt_m)
            return True
        target = GuidedTarget(velocity=velocity, velocity_time_s=self.time_s, yaw_rad=yaw_rad,
                              yaw_rate_rad_s=yaw_rate_rad_s)
        s = self.state
        if north_m is not None and east_m is not None:
            target.position = (north_m, east_m, s.alt_m if alt_m is None else alt_m)
        elif alt_m is not None:  # an altitude alone, or with a velocity: hold/fly at that altitude
            target.alt_m = alt_m
            if velocity is None:
                target.position = (s.north_m, s.east_m, alt_m)
        self.guided = target
        self.yaw_target_rad = yaw_rad
        self.yaw_spin_rad_s = yaw_rate_rad_s if yaw_rad is None else None
        if yaw_rad is not None:
            self.yaw_rate_rad_s = DEFAULT_YAW_RATE_RAD_S
        return True

    def change_heading(self, course_rad: float) -> bool:
        """MAV_CMD_GUIDED_CHANGE_HEADING (plane, GUIDED)."""
        if self.is_copter or self.mode is not Mode.GUIDED:
            return False
        self.guided.course_rad = course_rad
        if self.guided.alt_m is None:
            self.guided.alt_m = self.state.alt_m if self.loiter_center is None else self.loiter_center[2]
        return True

    def condition_yaw(self, yaw_rad: float, rate_rad_s: float | None) -> None:
        self.yaw_target_rad, self.yaw_spin_rad_s = wrap_pi(yaw_rad), None
        self.yaw_rate_rad_s = rate_rad_s if rate_rad_s and rate_rad_s > 0 else DEFAULT_YAW_RATE_RAD_S

    def change_speed(self, speed_m_s: float | None) -> None:
        """``None`` restores the default cruise speed."""
        self.speed_override_m_s = speed_m_s

    # --- stepping --------------------------------------------------------------------

    def step(self, dt_s: float) -> None:
        """Advance the ownship by ``dt_s`` seconds of scenario time."""
        self.time_s += dt_s
        self._ramp_plane_speed(dt_s)
        if not self.armed or (self.landed and self.taking_off_to_m is None):
            self.state = replace(self.state, velocity_north_m_s=0.0, velocity_east_m_s=0.0, velocity_up_m_s=0.0)
            if self.armed and self.mode is Mode.MISSION and self.mission_started:
                self._maybe_auto_takeoff()
            return
        setpoint = self._setpoint()
        new = self.model.step(self.state, setpoint, dt_s)
        if self.is_copter:
            new = self._yaw(new, dt_s)
        if self.taking_off_to_m is not None and new.alt_m >= self.taking_off_to_m - 0.5:
            self.taking_off_to_m = None
            if not self.is_copter and self.mode is Mode.TAKEOFF:
                self._switch(Mode.LOITER)
                self.loiter_center = (new.north_m, new.east_m, new.alt_m)
        if self._descending_to_ground() and new.alt_m <= self.home[2] + LANDED_ALT_M:
            new = replace(new, alt_m=self.home[2], velocity_north_m_s=0.0, velocity_east_m_s=0.0,
                          velocity_up_m_s=0.0)
            self.landed = True
            self.armed = False
            if self.mode is Mode.MISSION:
                self._reached(self.current_seq)
                self.mission_complete = True
        self.state = new

    def _ramp_plane_speed(self, dt_s: float) -> None:
        if self.is_copter:
            return
        want = self.target_speed_m_s()
        have = self.model.speed_m_s
        if abs(want - have) > 1e-9:
            dv = max(-self.max_accel_m_s2 * dt_s, min(self.max_accel_m_s2 * dt_s, want - have))
            self.model = replace(self.model, speed_m_s=have + dv)

    def _yaw(self, new: VehicleState, dt_s: float) -> VehicleState:
        """Copter: yaw follows a commanded yaw (or yaw rate) target instead of the course."""
        if self.yaw_spin_rad_s is not None and self.mode is Mode.GUIDED:
            rate = max(-DEFAULT_YAW_RATE_RAD_S, min(DEFAULT_YAW_RATE_RAD_S, self.yaw_spin_rad_s))
            return replace(new, heading_rad=wrap_pi(self.state.heading_rad + rate * dt_s))
        if self.yaw_target_rad is None:
            return new
        error = wrap_pi(self.yaw_target_rad - self.state.heading_rad)
        turn = max(-self.yaw_rate_rad_s * dt_s, min(self.yaw_rate_rad_s * dt_s, error))
        return replace(new, heading_rad=wrap_pi(self.state.heading_rad + turn))

    def _descending_to_ground(self) -> bool:
        if not self.is_copter:
            return False
        if self.mode is Mode.LAND:
            return True
        if self.mode is Mode.RTL:
            return math.hypot(self.state.north_m - self.home[0], self.state.east_m - self.home[1]) < self.limits.wp_radius_m
        if self.mode is Mode.MISSION and self.mission and self.current_seq < len(self.mission):
            item = self.mission[self.current_seq]
            if item.command == C.MAV_CMD_NAV_LAND:
                return self._horizontal_distance(self._item_point(item)) < self.limits.wp_radius_m
        return False

    def _maybe_auto_takeoff(self) -> None:
        if 0 < self.current_seq < len(self.mission) and self.mission[self.current_seq].command == C.MAV_CMD_NAV_TAKEOFF:
            self.taking_off_to_m = self.mission[self.current_seq].alt_m
            self.landed = False

    # --- setpoints per mode ----------------------------------------------------------

    def _setpoint(self) -> Setpoint:
        s = self.state
        self.nav_target = None  # set by _fly_to / _circle when the mode steers for a point
        if self.taking_off_to_m is not None:
            if self.is_copter:
                return Setpoint(s.heading_rad, 0.0, self.taking_off_to_m + 0.5)
            return Setpoint(s.heading_rad, self.model.speed_m_s, self.taking_off_to_m + 0.5)
        mode = self.mode
        if mode is Mode.MISSION:
            return self._auto()
        if mode is Mode.GUIDED:
            return self._guided_setpoint()
        if mode is Mode.RTL:
            return self._rtl()
        if mode is Mode.LAND:
            return Setpoint(s.heading_rad, 0.0, self.home[2] - 1.0)
        if mode is Mode.TAKEOFF:
            return Setpoint(s.heading_rad, self.model.speed_m_s, self.home[2] + self.limits.takeoff_alt_m)
        if self.is_copter or mode in _HOLDING:
            center = self.loiter_center or (s.north_m, s.east_m, s.alt_m)
            return self._hold(center)
        # A plane in LEVEL or COAST: wings level on the present course and altitude.
        if self.loiter_center is None:
            self.loiter_center = (s.north_m, s.east_m, s.alt_m)
        return Setpoint(s.heading_rad, self.model.speed_m_s, self.loiter_center[2])

    def _horizontal_distance(self, point: tuple[float, float, float]) -> float:
        return math.hypot(point[0] - self.state.north_m, point[1] - self.state.east_m)

    def _bearing_to(self, point) -> float:
        return math.atan2(point[1] - self.state.east_m, point[0] - self.state.north_m)

    def _fly_to(self, point: tuple[float, float, float], stop: bool) -> Setpoint:
        """Straight at ``point``; a copter told to ``stop`` brakes so it arrives at rest."""
        self.nav_target = point
        d = self._horizontal_distance(point)
        course = self._bearing_to(point) if d > 1e-3 else self.state.course_rad
        if not self.is_copter:
            return Setpoint(course, self.model.speed_m_s, point[2])
        speed = min(self.target_speed_m_s(), self.model.speed_m_s)
        if stop:
            speed = min(speed, math.sqrt(2.0 * 0.8 * self.max_accel_m_s2 * d), 1.0 * d)
        return Setpoint(course, speed, point[2])

    def _hold(self, center: tuple[float, float, float]) -> Setpoint:
        if self.is_copter:
            return self._fly_to(center, stop=True)
        return self._circle(center, self.limits.loiter_radius_m)

    def min_turn_radius_m(self) -> float:
        rate = self.model.turn_rate_limit_rad_s()
        return self.model.speed_m_s / rate if rate > 0 else 0.0

    def _circle(self, center: tuple[float, float, float], radius_m: float, clockwise: bool = True) -> Setpoint:
        """Plane loiter: a vector field whose limit cycle is the circle."""
        self.nav_target = center
        radius = max(radius_m, 1.3 * self.min_turn_radius_m())
        dn, de = self.state.north_m - center[0], self.state.east_m - center[1]
        d = math.hypot(dn, de)
        if d < 1e-3:
            return Setpoint(self.state.heading_rad, self.model.speed_m_s, center[2])
        outward = math.atan2(de, dn)
        sign = 1.0 if clockwise else -1.0
        course = outward + sign * (math.pi / 2 + math.atan(2.0 * (d - radius) / radius))
        return Setpoint(wrap_pi(course), self.model.speed_m_s, center[2])

    def _guided_setpoint(self) -> Setpoint:
        s, g = self.state, self.guided
        if not self.is_copter:
            alt = g.alt_m if g.alt_m is not None else (self.loiter_center[2] if self.loiter_center else s.alt_m)
            if g.course_rad is not None:
                return Setpoint(g.course_rad, self.model.speed_m_s, alt)
            center = self.loiter_center or (s.north_m, s.east_m, s.alt_m)
            return self._circle((center[0], center[1], alt), g.loiter_radius_m or self.limits.loiter_radius_m,
                                g.clockwise)
        if g.velocity is not None:
            if self.time_s - g.velocity_time_s > self.rules.guided_velocity_timeout_s:
                # ArduCopter brakes to a stop: hold the point where braking ends.
                self.guided = GuidedTarget(position=self.brake_point())
                return self._fly_to(self.guided.position, stop=True)
            vn, ve, vu = g.velocity
            if g.position is not None:  # position with velocity feed-forward: go for the position
                return self._fly_to(g.position, stop=True)
            speed = math.hypot(vn, ve)
            course = math.atan2(ve, vn) if speed > 1e-6 else s.course_rad
            if g.alt_m is not None:
                alt = g.alt_m
            else:
                alt = s.alt_m + vu / ALTITUDE_GAIN_1_S
            return Setpoint(course, speed, alt)
        if g.position is not None:
            return self._fly_to(g.position, stop=True)
        center = self.loiter_center or (s.north_m, s.east_m, s.alt_m)
        return self._fly_to(center, stop=True)

    def _rtl(self) -> Setpoint:
        s = self.state
        alt = max(s.alt_m, self.home[2] + self.limits.rtl_alt_m) if self.is_copter else self.home[2] + self.limits.rtl_alt_m
        if self.is_copter:
            if self._horizontal_distance(self.home) < self.limits.wp_radius_m:
                return Setpoint(s.heading_rad, 0.0, self.home[2] - 1.0)
            if s.alt_m < alt - 1.0 and self._horizontal_distance(self.home) > 2 * self.limits.wp_radius_m:
                return Setpoint(s.course_rad, 0.0, alt)  # climb first
            return self._fly_to((self.home[0], self.home[1], alt), stop=True)
        return self._circle((self.home[0], self.home[1], alt), self.limits.loiter_radius_m)

    # --- AUTO ------------------------------------------------------------------------

    def _item_point(self, item: NavItem) -> tuple[float, float, float]:
        if item.has_position:
            return (item.north_m, item.east_m, item.alt_m)
        return (self.state.north_m, self.state.east_m, item.alt_m if item.alt_m else self.state.alt_m)

    def _reached(self, seq: int) -> None:
        self.events.append(("reached", seq))

    def _advance(self, from_current: bool = False) -> None:
        """Go to the next nav item, doing the DO items (and jumps) on the way.

        ``from_current``: the current item is itself a DO item to run, not a nav item just reached.
        """
        nxt = self.current_seq
        if not from_current:
            self._reached(self.current_seq)
            nxt += 1
        self.yaw_target_rad = None
        for _ in range(4 * len(self.mission) + 4):  # bounded: a jump loop without nav items ends
            if nxt >= len(self.mission) or self.mission[nxt].command in NAV_COMMANDS:
                break
            item = self.mission[nxt]
            if item.command == C.MAV_CMD_DO_JUMP and self._jump(item):
                nxt = int(item.param1)
                continue
            self._do_command(item)
            self._reached(nxt)
            nxt += 1
        else:
            nxt = len(self.mission)  # only DO items in a loop: the mission is over
        if nxt >= len(self.mission):
            self.mission_complete = True
            last = self.mission[self.current_seq] if self.current_seq < len(self.mission) else None
            self.loiter_center = self._item_point(last) if last else (self.state.north_m, self.state.east_m,
                                                                      self.state.alt_m)
            if not self.is_copter and self.mode is Mode.MISSION and self.rules.plane_rtl_at_mission_end:
                # ArduPlane goes home at the end of a mission
                self._switch(Mode.RTL)
                self.events.append(("text", "Mission complete, changing mode to RTL"))
        else:
            self.current_seq = nxt
        self._item_started_s = self.time_s
        self._arrived_s = None

    def _jump(self, item: NavItem) -> bool:
        """DO_JUMP to item param1, param2 times (-1: for ever); True if it jumps now."""
        target, repeat = item.param1, item.param2
        if not (math.isfinite(target) and 1 <= target < len(self.mission)) or not math.isfinite(repeat):
            return False
        done = self._jumps_done.get(item.seq, 0)
        if repeat >= 0 and done >= repeat:
            return False
        self._jumps_done[item.seq] = done + 1
        return True

    def _do_command(self, item: NavItem) -> None:
        if item.command == C.MAV_CMD_DO_CHANGE_SPEED and item.param2 > 0:
            self.change_speed(min(max(item.param2, self.limits.min_speed_m_s), self.limits.max_speed_m_s))

    def _auto(self) -> Setpoint:
        s = self.state
        if len(self.mission) <= 1 or self.mission_complete:
            center = self.loiter_center or (s.north_m, s.east_m, s.alt_m)
            self.loiter_center = center
            return self._hold(center)
        if self.current_seq == 0:
            self.current_seq = 1
        item = self.mission[self.current_seq]
        if item.command not in NAV_COMMANDS:
            self._advance(from_current=True)
            return self._auto()
        point = self._item_point(item)
        if item.command == C.MAV_CMD_NAV_TAKEOFF:
            if s.alt_m >= item.alt_m - 1.0:
                self._advance()
                return self._auto()
            return Setpoint(s.heading_rad, 0.0 if self.is_copter else self.model.speed_m_s, item.alt_m + 0.5)
        if item.command == C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._rtl()
        if item.command == C.MAV_CMD_NAV_LAND:
            if self.is_copter and self._horizontal_distance(point) < self.limits.wp_radius_m:
                return Setpoint(s.heading_rad, 0.0, self.home[2] - 1.0)
            return self._fly_to((point[0], point[1], max(point[2], s.alt_m)), stop=True)
        if item.command in (C.MAV_CMD_NAV_LOITER_UNLIM, C.MAV_CMD_NAV_LOITER_TIME, C.MAV_CMD_NAV_LOITER_TURNS,
                            C.MAV_CMD_NAV_LOITER_TO_ALT):
            return self._auto_loiter(item, point)
        # NAV_WAYPOINT
        last_nav = not any(i.command in NAV_COMMANDS for i in self.mission[self.current_seq + 1:])
        d = self._horizontal_distance(point)
        radius = self.limits.wp_radius_m if self.is_copter else max(self.limits.wp_radius_m, self.min_turn_radius_m())
        reached = d < radius
        if not reached and not self.is_copter:
            reached = self._passed(point)
        hold_s = item.param1 if self.is_copter and math.isfinite(item.param1) else 0.0
        if reached and hold_s > 0:  # copter: hold time at the waypoint (param1)
            if self._arrived_s is None:
                self._arrived_s = self.time_s
            if self.time_s - self._arrived_s < hold_s:
                return self._fly_to(point, stop=True)
        if reached:
            self._advance()
            return self._auto()
        return self._fly_to(point, stop=self.is_copter and (last_nav or hold_s > 0))

    def _passed(self, point) -> bool:
        """Plane: beyond the waypoint along the leg from the previous one (ArduPlane's "passed point")."""
        prev = None
        for i in range(self.current_seq - 1, 0, -1):
            if self.mission[i].command in NAV_COMMANDS and self.mission[i].has_position:
                prev = self._item_point(self.mission[i])
                break
        if prev is None:
            return False
        ln, le = point[0] - prev[0], point[1] - prev[1]
        length = math.hypot(ln, le)
        if length < 1e-3:
            return True
        along = ((self.state.north_m - prev[0]) * ln + (self.state.east_m - prev[1]) * le) / length
        return along >= length

    def _auto_loiter(self, item: NavItem, point) -> Setpoint:
        elapsed = self.time_s - self._item_started_s
        if item.command == C.MAV_CMD_NAV_LOITER_TIME and elapsed >= item.param1 > 0:
            self._advance()
            return self._auto()
        if item.command == C.MAV_CMD_NAV_LOITER_TURNS and item.param1 > 0:
            radius = max(abs(item.param3) or self.limits.loiter_radius_m, 1.0)
            per_turn = 2 * math.pi * radius / max(self.model.speed_m_s, 0.1)
            if elapsed >= item.param1 * per_turn:
                self._advance()
                return self._auto()
        if item.command == C.MAV_CMD_NAV_LOITER_TO_ALT and abs(self.state.alt_m - point[2]) < 1.0:
            self._advance()
            return self._auto()
        if self.is_copter:
            return self._fly_to(point, stop=True)
        radius = abs(item.param3) if item.param3 else self.limits.loiter_radius_m
        return self._circle(point, radius, clockwise=item.param3 >= 0)


__all__ = ["Autopilot", "Mode", "FlightRules", "NavItem", "GuidedTarget", "Limits"]

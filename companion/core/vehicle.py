"""Point-mass vehicle models: what the ownship can actually fly.

Theory of operation
-------------------
A model takes the state, a :class:`Setpoint` (course, speed, altitude) and a
time step, and returns the next state within the vehicle's limits. ``plane``
flies at constant airspeed and turns at a bounded rate along exact circular
arcs; ``copter`` accelerates its horizontal velocity towards the commanded one
with bounded acceleration and speed. Both climb towards the commanded altitude
at a bounded rate. No wind, no clocks, no I/O.

The arithmetic lives once, in :func:`step_arrays`, written in numpy so that it
steps one vehicle (floats) or a batch of them (arrays, planes and copters
mixed) alike: the fast-time evaluator steps hundreds of encounters in lockstep,
sim_bridge steps one vehicle through :meth:`PlaneModel.step` /
:meth:`CopterModel.step`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from companion.core.geometry import wrap_angle

#: Commanded climb rate per metre of altitude error: a first-order altitude hold.
ALTITUDE_GAIN_1_S = 0.5


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Ownship state in the local frame; altitude is up, above the origin.

    Fields are floats for one vehicle, or arrays of shape (E,) for a batch."""

    north_m: float | np.ndarray
    east_m: float | np.ndarray
    alt_m: float | np.ndarray
    velocity_north_m_s: float | np.ndarray
    velocity_east_m_s: float | np.ndarray
    velocity_up_m_s: float | np.ndarray
    heading_rad: float | np.ndarray  # plane: course; copter: the course it flies (yaw follows it)

    @property
    def ground_speed_m_s(self):
        return np.hypot(self.velocity_north_m_s, self.velocity_east_m_s)

    @property
    def course_rad(self):
        """The direction of motion; the heading when (nearly) still."""
        course = np.where(self.ground_speed_m_s > 1e-6, np.arctan2(self.velocity_east_m_s, self.velocity_north_m_s),
                          self.heading_rad)
        return float(course) if course.ndim == 0 else course


@dataclass(frozen=True, slots=True)
class Setpoint:
    """What guidance asks for: a course to fly, a speed and an altitude (floats, or (E,) arrays for a batch)."""

    course_rad: float | np.ndarray
    speed_m_s: float | np.ndarray
    alt_m: float | np.ndarray


@dataclass(frozen=True)
class VehicleLimits:
    """The limits of one vehicle (floats) or a batch (arrays of shape (E,))."""

    is_copter: bool | np.ndarray
    speed_m_s: float | np.ndarray
    max_turn_rate_rad_s: float | np.ndarray  # planes; copters too where finite (a course-rate cap)
    max_accel_m_s2: float | np.ndarray  # copters
    max_climb_rate_m_s: float | np.ndarray

    def turn_rate_limit_rad_s(self) -> np.ndarray:
        """rad/s: the turn-rate limit at full speed, per vehicle."""
        # At full speed a copter turns as fast as its lateral acceleration allows, and no faster
        # than its course-rate cap where it has one.
        copter = np.minimum(self.max_accel_m_s2 / self.speed_m_s, self.max_turn_rate_rad_s)
        return np.where(self.is_copter, copter, self.max_turn_rate_rad_s)

    @classmethod
    def stack(cls, limits: list[VehicleLimits]) -> VehicleLimits:
        return cls(*(np.array([getattr(v, f) for v in limits]) for f in
                     ("is_copter", "speed_m_s", "max_turn_rate_rad_s", "max_accel_m_s2", "max_climb_rate_m_s")))


def level_flight_state(north_m, east_m, alt_m, heading_rad, speed_m_s) -> VehicleState:
    """Flying level at ``speed_m_s`` on ``heading_rad``: how every scenario starts."""
    return VehicleState(north_m, east_m, alt_m, speed_m_s * np.cos(heading_rad),
                        speed_m_s * np.sin(heading_rad), 0.0 * np.asarray(speed_m_s), heading_rad)


def step_arrays(state: VehicleState, setpoint: Setpoint, limits: VehicleLimits, dt_s: float) -> VehicleState:
    """One step of every vehicle; planes and copters picked by ``limits.is_copter``."""
    climb = np.clip(ALTITUDE_GAIN_1_S * (setpoint.alt_m - state.alt_m), -limits.max_climb_rate_m_s,
                    limits.max_climb_rate_m_s)
    c = limits.is_copter
    # Each model's arithmetic only for the vehicles that fly it.
    if not np.any(c):
        dn, de, vn, ve, heading = _plane_step(state, setpoint, limits, dt_s)
    elif np.all(c):
        dn, de, vn, ve, heading = _copter_step(state, setpoint, limits, dt_s)
    else:
        dn, de, vn, ve, heading = (np.empty(np.shape(c)) for _ in range(5))
        for model_step, rows in ((_plane_step, np.flatnonzero(~c)), (_copter_step, np.flatnonzero(c))):
            moved = model_step(take_rows(state, rows), take_rows(setpoint, rows), take_rows(limits, rows), dt_s)
            for whole, part in zip((dn, de, vn, ve, heading), moved):
                whole[rows] = part
    return VehicleState(state.north_m + dn, state.east_m + de, state.alt_m + climb * dt_s, vn, ve, climb, heading)


def take_rows(batch, rows: np.ndarray):
    """A batch dataclass (:class:`VehicleState`, :class:`Setpoint`, :class:`VehicleLimits`) of ``rows`` only
    (a field shared by every row kept as it is)."""
    return type(batch)(*(v[rows] if np.ndim(v) else v for v in (getattr(batch, f.name) for f in fields(batch))))


def _plane_step(state: VehicleState, setpoint: Setpoint, limits: VehicleLimits, dt_s: float):
    """A plane's move north and east, its new velocity (north, east) and heading: a bounded turn along
    an exact arc at constant speed."""
    turn = wrap_angle(setpoint.course_rad - state.heading_rad)
    max_turn = limits.max_turn_rate_rad_s * dt_s
    turn = np.clip(turn, -max_turn, max_turn)
    h0 = state.heading_rad
    h1 = h0 + turn
    v = limits.speed_m_s
    turning = np.abs(turn) > 1e-9
    radius = v * dt_s / np.where(turning, turn, 1.0)
    dn = np.where(turning, radius * (np.sin(h1) - np.sin(h0)), v * dt_s * np.cos(h0))
    de = np.where(turning, radius * (np.cos(h0) - np.cos(h1)), v * dt_s * np.sin(h0))
    h1 = wrap_angle(h1)
    return dn, de, v * np.cos(h1), v * np.sin(h1), h1


def _copter_step(state: VehicleState, setpoint: Setpoint, limits: VehicleLimits, dt_s: float):
    """A copter's move north and east, its new velocity (north, east) and heading: velocity towards the
    command, bounded acceleration and speed."""
    speed = np.clip(setpoint.speed_m_s, 0.0, limits.speed_m_s)
    dvn = speed * np.cos(setpoint.course_rad) - state.velocity_north_m_s
    dve = speed * np.sin(setpoint.course_rad) - state.velocity_east_m_s
    dv = np.hypot(dvn, dve)
    max_dv = limits.max_accel_m_s2 * dt_s
    over = dv > max_dv
    scale = np.where(over, max_dv / np.where(over, dv, 1.0), 1.0)
    vn = state.velocity_north_m_s + dvn * scale
    ve = state.velocity_east_m_s + dve * scale
    # A course-rate cap (where finite) holds while moving; a copter nearly at rest turns freely.
    course_before = np.arctan2(state.velocity_east_m_s, state.velocity_north_m_s)
    swing = wrap_angle(np.arctan2(ve, vn) - course_before)
    max_swing = np.minimum(limits.max_turn_rate_rad_s * dt_s, np.pi)
    capped = (np.abs(swing) > max_swing) & (np.hypot(state.velocity_north_m_s, state.velocity_east_m_s) > 1.0)
    capped_course = course_before + np.clip(swing, -max_swing, max_swing)
    new_speed = np.hypot(vn, ve)
    vn = np.where(capped, new_speed * np.cos(capped_course), vn)
    ve = np.where(capped, new_speed * np.sin(capped_course), ve)
    dn = 0.5 * (state.velocity_north_m_s + vn) * dt_s  # trapezoidal: exact for constant acceleration
    de = 0.5 * (state.velocity_east_m_s + ve) * dt_s
    heading = np.where(np.hypot(vn, ve) > 1e-6, np.arctan2(ve, vn), state.heading_rad)
    return dn, de, vn, ve, heading


def _as_float_state(state: VehicleState) -> VehicleState:
    return VehicleState(*(float(getattr(state, f)) for f in VehicleState.__slots__))


@dataclass(frozen=True)
class PlaneModel:
    """Constant airspeed, turn rate limited, climb rate limited."""

    speed_m_s: float
    max_turn_rate_rad_s: float
    max_climb_rate_m_s: float = 5.0

    def limits(self) -> VehicleLimits:
        return VehicleLimits(False, self.speed_m_s, self.max_turn_rate_rad_s, 0.0, self.max_climb_rate_m_s)

    def turn_rate_limit_rad_s(self) -> float:
        return self.max_turn_rate_rad_s

    def step(self, state: VehicleState, setpoint: Setpoint, dt_s: float) -> VehicleState:
        return _as_float_state(step_arrays(state, setpoint, self.limits(), dt_s))


@dataclass(frozen=True)
class CopterModel:
    """Horizontal velocity follows the command with bounded acceleration and speed."""

    speed_m_s: float
    max_accel_m_s2: float = 3.0
    max_climb_rate_m_s: float = 3.0
    max_turn_rate_rad_s: float = float("inf")  # a course-rate cap while moving; none by default

    def limits(self) -> VehicleLimits:
        return VehicleLimits(True, self.speed_m_s, self.max_turn_rate_rad_s, self.max_accel_m_s2,
                             self.max_climb_rate_m_s)

    def turn_rate_limit_rad_s(self) -> float:
        return float(self.limits().turn_rate_limit_rad_s())

    def step(self, state: VehicleState, setpoint: Setpoint, dt_s: float) -> VehicleState:
        return _as_float_state(step_arrays(state, setpoint, self.limits(), dt_s))


VehicleModel = PlaneModel | CopterModel

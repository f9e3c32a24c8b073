"""Point-mass vehicle models: what the ownship can actually fly.

Theory of operation
-------------------
A model takes the state, a :class:`Setpoint` (course, speed, altitude) and a
time step, and returns the next state within the vehicle's limits. ``plane``
flies at constant airspeed and turns at a bounded rate along exact circular
arcs; ``copter`` accelerates its horizontal velocity towards the commanded one
with bounded acceleration and speed. Both climb towards the commanded altitude
at a bounded rate. No wind, no clocks, no I/O: the fast-time evaluator and
sim_bridge both step these models.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

#: Altitude error (m) per m/s of commanded climb: a first-order altitude hold.
ALTITUDE_GAIN_1_S = 0.5


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Ownship state in the local frame; altitude is up, above the origin."""

    north_m: float
    east_m: float
    alt_m: float
    velocity_north_m_s: float
    velocity_east_m_s: float
    velocity_up_m_s: float
    heading_rad: float  # plane: course; copter: yaw (it flies its velocity, yaw follows)

    @property
    def ground_speed_m_s(self) -> float:
        return math.hypot(self.velocity_north_m_s, self.velocity_east_m_s)

    @property
    def course_rad(self) -> float:
        if self.ground_speed_m_s < 1e-6:
            return self.heading_rad
        return math.atan2(self.velocity_east_m_s, self.velocity_north_m_s)


@dataclass(frozen=True, slots=True)
class Setpoint:
    """What guidance asks for: a course to fly, a speed and an altitude."""

    course_rad: float
    speed_m_s: float
    alt_m: float


def level_flight_state(north_m: float, east_m: float, alt_m: float, heading_rad: float,
                       speed_m_s: float) -> VehicleState:
    """Flying level at ``speed_m_s`` on ``heading_rad``: how every scenario starts."""
    return VehicleState(north_m, east_m, alt_m, speed_m_s * math.cos(heading_rad),
                        speed_m_s * math.sin(heading_rad), 0.0, heading_rad)


def _wrap(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def _climb_rate(state: VehicleState, target_alt_m: float, max_climb_m_s: float) -> float:
    wanted = ALTITUDE_GAIN_1_S * (target_alt_m - state.alt_m)
    return max(-max_climb_m_s, min(max_climb_m_s, wanted))


@dataclass(frozen=True)
class PlaneModel:
    """Constant airspeed, turn rate limited, climb rate limited."""

    speed_m_s: float
    max_turn_rate_rad_s: float
    max_climb_rate_m_s: float = 5.0

    def turn_rate_limit_rad_s(self) -> float:
        return self.max_turn_rate_rad_s

    def step(self, state: VehicleState, setpoint: Setpoint, dt_s: float) -> VehicleState:
        turn = _wrap(setpoint.course_rad - state.heading_rad)
        max_turn = self.max_turn_rate_rad_s * dt_s
        turn = max(-max_turn, min(max_turn, turn))
        h0, h1 = state.heading_rad, state.heading_rad + turn
        v = self.speed_m_s
        if abs(turn) > 1e-9:
            radius = v * dt_s / turn  # signed: exact arc of constant turn rate
            dn = radius * (math.sin(h1) - math.sin(h0))
            de = radius * (math.cos(h0) - math.cos(h1))
        else:
            dn, de = v * dt_s * math.cos(h0), v * dt_s * math.sin(h0)
        climb = _climb_rate(state, setpoint.alt_m, self.max_climb_rate_m_s)
        h1 = _wrap(h1)
        return VehicleState(
            state.north_m + dn, state.east_m + de, state.alt_m + climb * dt_s,
            v * math.cos(h1), v * math.sin(h1), climb, h1,
        )


@dataclass(frozen=True)
class CopterModel:
    """Horizontal velocity follows the command with bounded acceleration and speed."""

    speed_m_s: float
    max_accel_m_s2: float = 3.0
    max_climb_rate_m_s: float = 3.0

    def turn_rate_limit_rad_s(self) -> float:
        # At full speed a copter turns as fast as its lateral acceleration allows.
        return self.max_accel_m_s2 / self.speed_m_s

    def step(self, state: VehicleState, setpoint: Setpoint, dt_s: float) -> VehicleState:
        speed = max(0.0, min(self.speed_m_s, setpoint.speed_m_s))
        want_n = speed * math.cos(setpoint.course_rad)
        want_e = speed * math.sin(setpoint.course_rad)
        dvn, dve = want_n - state.velocity_north_m_s, want_e - state.velocity_east_m_s
        dv = math.hypot(dvn, dve)
        max_dv = self.max_accel_m_s2 * dt_s
        if dv > max_dv:
            dvn, dve = dvn * max_dv / dv, dve * max_dv / dv
        vn, ve = state.velocity_north_m_s + dvn, state.velocity_east_m_s + dve
        climb = _climb_rate(state, setpoint.alt_m, self.max_climb_rate_m_s)
        # Trapezoidal position update: exact for constant acceleration.
        new = replace(
            state,
            north_m=state.north_m + 0.5 * (state.velocity_north_m_s + vn) * dt_s,
            east_m=state.east_m + 0.5 * (state.velocity_east_m_s + ve) * dt_s,
            alt_m=state.alt_m + climb * dt_s,
            velocity_north_m_s=vn, velocity_east_m_s=ve, velocity_up_m_s=climb,
        )
        return replace(new, heading_rad=new.course_rad)


VehicleModel = PlaneModel | CopterModel

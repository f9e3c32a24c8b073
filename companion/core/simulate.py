"""Fast-time closed loop: a scenario flown by a vehicle model under a resolver.

Theory of operation
-------------------
Time starts at 0 with the ownship at its start position, level at cruise
speed, headed for its first waypoint; intruders fly their constant velocity.
Each step the route follower gives the route's heading, the resolver turns it
into a decision from the traffic at that instant, and the vehicle model flies
the setpoint for one step. The loop stops when the ownship is within
``REACHED_M`` of the final waypoint or at the time limit. Deterministic: no
clocks, no randomness, no I/O. The trace it returns is what the metrics and
the plots read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core.resolvers import OwnshipKinematics, ResolverParams, RouteTarget, Traffic, make_resolver
from companion.core.route import RouteFollower
from companion.core.vehicle import Setpoint, level_flight_state

REACHED_M = 30.0


@dataclass(frozen=True)
class Trace:
    """One run, a row per time step from t = 0."""

    t_s: np.ndarray  # (T,)
    own_nea_m: np.ndarray  # (T, 3) north, east, altitude
    own_heading_rad: np.ndarray  # (T,)
    intruder_nea_m: np.ndarray  # (T, N, 3)
    avoiding: np.ndarray  # (T,) bool: the decision taken at that row departs from the route
    aim_ne_m: np.ndarray  # (T, 2) contact point aimed at, NaN when none
    reached: bool
    dt_s: float


def resolver_params(scenario) -> ResolverParams:
    z, r = scenario.zone, scenario.resolver
    return ResolverParams(z.r1_m, z.r2_m, z.margin_m, r.detection_range_m, r.lookahead_s,
                          r.vertical_separation_m, r.unsafe_check)


def simulate(scenario, resolver_name: str | None = None) -> Trace:
    """Fly ``scenario`` (a :class:`companion.scenario.Scenario`) with the named resolver."""
    name = resolver_name or scenario.resolver.mode
    resolver = make_resolver(name, resolver_params(scenario))
    own_spec = scenario.ownship
    model = own_spec.model()
    dt = scenario.simulation.dt_s
    steps = int(math.ceil(scenario.time_limit_s() / dt)) + 1

    waypoints = tuple((w.north_m, w.east_m) for w in own_spec.waypoints)
    route = RouteFollower((own_spec.north_m, own_spec.east_m), waypoints,
                          mode="direct" if name == "paper" else "leg")
    speed = own_spec.speed_m_s
    turn_rate = model.turn_rate_limit_rad_s()
    turn_radius = speed / turn_rate
    final = own_spec.waypoints[-1]

    intruders = scenario.intruders
    n = len(intruders)
    p0 = np.array([[i.north_m, i.east_m, i.alt_m] for i in intruders], dtype=float).reshape(n, 3)
    v = np.array([[i.velocity_north_m_s, i.velocity_east_m_s, i.velocity_up_m_s] for i in intruders],
                 dtype=float).reshape(n, 3)
    t_all = np.arange(steps) * dt
    intr_all = p0[None, :, :] + t_all[:, None, None] * v[None, :, :]
    vel_ne, climb = v[:, :2].copy(), v[:, 2].copy()

    first = own_spec.waypoints[0]
    state = level_flight_state(own_spec.north_m, own_spec.east_m, own_spec.alt_m,
                               math.atan2(first.east_m - own_spec.east_m, first.north_m - own_spec.north_m), speed)
    resolver_state = resolver.initial_state()
    own = np.empty((steps, 3))
    heading = np.empty(steps)
    avoiding = np.zeros(steps, dtype=bool)
    aim = np.full((steps, 2), np.nan)
    index = 0
    reached = False
    last = 0
    for k in range(steps):
        own[k] = (state.north_m, state.east_m, state.alt_m)
        heading[k] = state.heading_rad
        last = k
        if math.dist((state.north_m, state.east_m, state.alt_m), (final.north_m, final.east_m, final.alt_m)) <= REACHED_M:
            reached = True
            break
        if k == steps - 1:
            break
        index = route.advance(state.north_m, state.east_m, index)
        wp = own_spec.waypoints[index]
        desired = route.heading(state.north_m, state.east_m, state.heading_rad, index, turn_radius)
        kin = OwnshipKinematics(
            np.array([state.north_m, state.east_m]), state.alt_m,
            np.array([state.velocity_north_m_s, state.velocity_east_m_s]), state.velocity_up_m_s,
            state.heading_rad, speed, turn_rate)
        traffic = Traffic(intr_all[k, :, :2], intr_all[k, :, 2], vel_ne, climb)
        decision, resolver_state = resolver.decide(kin, traffic, RouteTarget(desired, np.array([wp.north_m, wp.east_m])),
                                                   resolver_state)
        avoiding[k] = decision.avoiding
        if decision.aim_ne_m is not None:
            aim[k] = decision.aim_ne_m
        state = model.step(state, Setpoint(decision.heading_rad, speed, wp.alt_m), dt)
    rows = last + 1
    return Trace(t_all[:rows], own[:rows], heading[:rows], intr_all[:rows], avoiding[:rows], aim[:rows],
                 reached, dt)

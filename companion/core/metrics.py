"""Encounter outcomes computed from a trace alone (positions over time).

Definitions (issue 2):
* separation: horizontal distance to intruders within ``CO_ALTITUDE_M`` vertically;
* LoS: the ownship inside an intruder's r1/r2 ellipse (margin excluded) while
  within ``CO_ALTITUDE_M`` vertically;
* NMAC: closer than ``NMAC_HORIZONTAL_M`` horizontally and ``NMAC_VERTICAL_M`` vertically;
* extra path: (path flown + what is left to the final waypoint) / route length - 1;
* heading reversals: how often the turn direction changes between turns of
  more than ``TURN_DEADBAND_RAD_S`` (a weave left-right-left counts 2);
* altitude deviation: the largest height above or below the route (its altitude at the route point
  nearest horizontally, interpolated along its leg) over the flight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core.geometry import wrap_angle
from companion.core.tracks import pad_tracks, track_states

CO_ALTITUDE_M = 100.0
NMAC_HORIZONTAL_M = 15.0
NMAC_VERTICAL_M = 10.0
TURN_DEADBAND_RAD_S = math.radians(1.0)


@dataclass(frozen=True)
class Outcome:
    id: str
    category: str
    resolver: str
    min_separation_m: float | None  # None: never co-altitude with any intruder
    los: bool
    nmac: bool
    reached: bool
    extra_path: float
    avoidance_s: float
    heading_reversals: int
    duration_s: float
    alt_deviation_m: float = 0.0


def heading_reversals(heading_rad: np.ndarray, dt_s: float) -> int:
    rate = wrap_angle(np.diff(heading_rad)) / dt_s
    signs = np.sign(rate[np.abs(rate) > TURN_DEADBAND_RAD_S])
    return int(np.count_nonzero(signs[1:] != signs[:-1]))


def alt_deviation_m(scenario, own_nea_m: np.ndarray) -> float:
    """The largest |altitude - the route's altitude| (m) of the ownship positions ``own_nea_m`` (T, 3)."""
    o = scenario.ownship
    route = np.array([(o.north_m, o.east_m, o.alt_m)] + [(w.north_m, w.east_m, w.alt_m) for w in o.waypoints])
    start, leg = route[:-1], np.diff(route, axis=0)  # (L, 3)
    length_sq = np.maximum(np.einsum("lk,lk->l", leg[:, :2], leg[:, :2]), 1e-9)
    rel = own_nea_m[:, None, :2] - start[None, :, :2]  # (T, L, 2)
    f = np.clip(np.einsum("tlk,lk->tl", rel, leg[:, :2]) / length_sq, 0.0, 1.0)
    nearest = start[None, :, :2] + f[..., None] * leg[None, :, :2]
    d = np.hypot(*(own_nea_m[:, None, :2] - nearest).transpose(2, 0, 1))  # (T, L)
    k = np.argmin(d, axis=1)
    t = np.arange(len(own_nea_m))
    route_alt = start[k, 2] + f[t, k] * leg[k, 2]
    return float(np.abs(own_nea_m[:, 2] - route_alt).max()) if len(own_nea_m) else 0.0


def inside_protected_zone(offset_ne_m, course_rad, r1_m: float, r2_m: float) -> np.ndarray:
    """Whether points ``offset_ne_m`` (..., 2) from intruders on ``course_rad`` (...) lie inside their r1/r2
    ellipse, the margin left out: the horizontal half of a loss of separation."""
    offset = np.asarray(offset_ne_m, dtype=float)
    cos, sin = np.cos(course_rad), np.sin(course_rad)
    along = offset[..., 0] * cos + offset[..., 1] * sin
    across = -offset[..., 0] * sin + offset[..., 1] * cos
    return (along / r1_m) ** 2 + (across / r2_m) ** 2 <= 1.0


def intruder_states(scenario, t_s) -> tuple[np.ndarray, np.ndarray]:
    """The true positions and velocities ``(T, N, 3)`` (north, east, up) of ``scenario``'s intruders at
    times ``t_s`` (T,), as fast time flies them when not equipped: along their tracks, or straight on."""
    t = np.asarray(t_s, dtype=float)
    p0 = np.array([[i.north_m, i.east_m, i.alt_m] for i in scenario.intruders], dtype=float).reshape(-1, 3)
    v = np.array([[i.velocity_north_m_s, i.velocity_east_m_s, i.velocity_up_m_s] for i in scenario.intruders],
                 dtype=float).reshape(-1, 3)
    position = p0[None] + v[None] * t[:, None, None]
    velocity = np.broadcast_to(v, position.shape)
    rows = [i.track_rows() for i in scenario.intruders]
    if any(r is not None for r in rows):
        times, points, tracked = pad_tracks(rows)
        along, along_velocity = track_states(times, points, t)
        position = np.where(tracked[None, :, None], along, position)
        velocity = np.where(tracked[None, :, None], along_velocity, velocity)
    return position, velocity


def outcome(scenario, trace, resolver: str) -> Outcome:
    own = trace.own_nea_m
    intr = trace.intruder_nea_m
    min_sep = None
    los = nmac = False
    if intr.shape[1]:
        d_ne = own[:, None, :2] - intr[:, :, :2]  # (T, N, 2) ownship relative to intruder
        horizontal = np.hypot(d_ne[..., 0], d_ne[..., 1])
        vertical = np.abs(own[:, None, 2] - intr[:, :, 2])
        co_alt = vertical < CO_ALTITUDE_M
        if co_alt.any():
            min_sep = float(horizontal[co_alt].min())
        v = intruder_states(scenario, trace.t_s)[1][..., :2]  # a tracked intruder's zone turns with its segment
        equipped = np.array([getattr(i, "equipped", False) for i in scenario.intruders])
        if equipped.any() and len(trace.t_s) > 1:  # an equipped intruder manoeuvres: its zone follows its course
            flown = np.gradient(intr[:, :, :2], trace.t_s, axis=0)  # (T, N, 2), from its true positions
            v = np.where(equipped[None, :, None], flown, np.broadcast_to(v, flown.shape))
        course = np.arctan2(v[..., 1], v[..., 0])  # a stationary intruder's zone lies north-south
        inside = inside_protected_zone(d_ne, course, scenario.zone.r1_m, scenario.zone.r2_m)
        los = bool((inside & co_alt).any())
        nmac = bool(((horizontal < NMAC_HORIZONTAL_M) & (vertical < NMAC_VERTICAL_M)).any())
    steps = np.diff(own[:, :2], axis=0)
    flown = float(np.hypot(steps[:, 0], steps[:, 1]).sum())
    final = scenario.ownship.waypoints[-1]
    remaining = math.hypot(final.north_m - own[-1, 0], final.east_m - own[-1, 1])
    route = scenario.route_length_m()
    extra = (flown + remaining) / route - 1.0 if route > 0 else 0.0
    return Outcome(
        id=scenario.id, category=scenario.category, resolver=resolver, min_separation_m=min_sep,
        los=los, nmac=nmac, reached=trace.reached, extra_path=extra,
        avoidance_s=float(trace.avoiding.sum() * trace.dt_s),
        heading_reversals=heading_reversals(trace.own_heading_rad, trace.dt_s),
        duration_s=float(trace.t_s[-1]), alt_deviation_m=alt_deviation_m(scenario, own),
    )

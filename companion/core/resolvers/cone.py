"""``cone``: the default resolver, built on the paper's ellipse zones.

Theory of operation
-------------------
The paper steers at a contact point of the zone where the intruder *is*. We
instead ask, for a fan of candidate headings around the route's heading, when
the ownship would enter each zone *as it moves*: in the intruder's frame the
ownship moves at ``v_own(psi) - v_int``, and in the zone frame (the ellipse
mapped to the unit disc) entry is a ray-circle intersection. A ray hits the
zone exactly when its direction lies inside the true tangent cone of the
zone, so this is the paper's blocked-cone idea made exact and moving.

* A heading is *blocked* when it enters any zone within ``lookahead_s``.
  The turn to reach it is priced in: the ownship is taken to hold its current
  velocity for half the time the turn takes (the chord of a rate-limited turn).
* MONITOR: the route heading is free -> fly the route.
* AVOID: the route heading is blocked -> fly the free heading closest to it on
  one side. The side is chosen once per conflict (the smaller deviation, right
  on a tie, as the rules of the air) and kept; it flips only when that side
  has no free heading within ``progress_limit_deg`` of the route's (no
  headway: escorting a parallel intruder, or boxed in). The last avoidance heading is kept while it is
  free unless a heading ``settle_deg`` closer to the route's has come free:
  the command moves in a few steps instead of dithering along the cone edge. While avoiding, the zones are inflated by
  ``exit_inflation``, so the conflict ends only with some room to spare:
  no chatter between AVOID and MONITOR.
* When nothing is free (already boxed in), fly the heading that puts the
  first entry furthest off.
* Leaving AVOID hands back to the route follower, which rejoins the leg.

All intruders are handled at once (an ``(N, H)`` array of entry times, min over
N). A cheap prefilter drops intruders that cannot reach the ownship within
the lookahead, which keeps a decision among 1000 far intruders fast.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core.geometry import ellipse_zones, ray_entry_time, vertical_threat, wrap_angle
from companion.core.resolvers.base import Decision, OwnshipKinematics, ResolverParams, RouteTarget, Traffic


@dataclass(frozen=True)
class ConeState:
    avoiding: bool = False
    side: int = 0  # +1: passing with the deviation clockwise of the route heading, -1 anticlockwise
    side_flips: int = 0
    heading_rad: float = math.nan  # the heading commanded last while avoiding


class ConeResolver:
    name = "cone"

    def __init__(self, params: ResolverParams | None = None, heading_step_deg: float = 3.0,
                 exit_inflation: float = 0.15, turn_weight: float = 0.1, settle_deg: float = 5.0,
                 progress_limit_deg: float = 90.0):
        self.params = params or ResolverParams()
        step = math.radians(heading_step_deg)
        count = int(round(math.pi / step))
        # Offsets from the route heading, clockwise positive; 0 and 180 deg are included.
        self._offsets = np.arange(-count + 1, count + 1) * (math.pi / count)
        self._side_of = np.sign(self._offsets) * (np.abs(self._offsets) < math.pi - 1e-9)
        self._route_index = count - 1
        self._exit_inflation = exit_inflation
        self._turn_weight = turn_weight
        self._settle_rad = math.radians(settle_deg)
        self._progress_limit_rad = math.radians(progress_limit_deg)

    def initial_state(self) -> ConeState:
        return ConeState()

    def threats(self, own: OwnshipKinematics, traffic: Traffic) -> np.ndarray:
        """Indices of intruders that could enter a zone around us within the lookahead."""
        p = self.params
        rel = traffic.position_ne_m - own.position_ne_m
        dist2 = (rel * rel).sum(-1)
        int_speed = np.hypot(traffic.velocity_ne_m_s[:, 0], traffic.velocity_ne_m_s[:, 1])
        reach = np.minimum((own.speed_m_s + int_speed) * p.lookahead_s + p.r1_m + p.margin_m, p.detection_range_m)
        near = dist2 <= reach * reach
        vertical = vertical_threat(own.alt_m, traffic.alt_m, p.vertical_separation_m, own.climb_m_s,
                                   traffic.climb_m_s, p.lookahead_s)
        return np.flatnonzero(near & vertical)

    def entry_times(self, own: OwnshipKinematics, traffic: Traffic, headings_rad: np.ndarray,
                    inflation: float = 1.0) -> np.ndarray:
        """(N, H) seconds until the ownship flying each heading enters each zone."""
        p = self.params
        zones = ellipse_zones(traffic.position_ne_m, traffic.velocity_ne_m_s, p.r1_m, p.r2_m, p.margin_m)
        if inflation != 1.0:
            zones = zones.scaled(inflation)
        half_turn_s = np.abs(wrap_angle(headings_rad - own.heading_rad)) / (2.0 * own.turn_rate_rad_s)
        own_rel = own.position_ne_m - traffic.position_ne_m  # (N, 2)
        drift = own.velocity_ne_m_s - traffic.velocity_ne_m_s  # (N, 2) before the turn
        start = own_rel[:, None, :] + drift[:, None, :] * half_turn_s[None, :, None]
        v_own = own.speed_m_s * np.stack([np.cos(headings_rad), np.sin(headings_rad)], axis=-1)
        rel_velocity = v_own[None, :, :] - traffic.velocity_ne_m_s[:, None, :]
        return ray_entry_time(zones, start, rel_velocity) + half_turn_s[None, :]

    def decide(self, own: OwnshipKinematics, traffic: Traffic, route: RouteTarget, state: ConeState):
        route_heading = route.desired_heading_rad
        index = self.threats(own, traffic) if len(traffic) else ()
        if len(index) == 0:
            return Decision(route_heading, False), ConeState()
        near = traffic.subset(index)
        # The fan around the route's heading, and last cycle's command as one more candidate.
        previous = state.heading_rad if state.avoiding else route_heading
        headings = np.append(route_heading + self._offsets, previous)
        offsets = wrap_angle(headings - route_heading)
        side_of = np.append(self._side_of, np.sign(offsets[-1]))
        inflation = 1.0 + self._exit_inflation if state.avoiding else 1.0
        entry = self.entry_times(own, near, headings, inflation)
        first_entry = entry.min(axis=0)
        free = first_entry >= self.params.lookahead_s
        route_k = self._route_index
        if free[route_k]:
            return Decision(route_heading, False), ConeState()

        threat = int(index[int(np.argmin(entry[:, route_k]))])
        side, flips = state.side, state.side_flips
        allowed = free & ((side == 0) | (side_of == side) | (side_of == 0))
        if not (allowed & (np.abs(offsets) <= self._progress_limit_rad)).any():
            # This side makes no headway (escorting a parallel intruder, or boxed in): look at both.
            allowed = free
        if allowed.any():
            turn = np.abs(wrap_angle(headings - own.heading_rad))
            # Smaller deviation first, then less turning; right of the route on a tie.
            cost = np.abs(offsets) + self._turn_weight * turn - 1e-6 * (side_of > 0)
            cost = np.where(allowed, cost, np.inf)
            k = int(np.argmin(cost))
            if allowed[-1] and cost[-1] - cost[k] < self._settle_rad:
                k = len(headings) - 1
        else:
            k = int(np.argmax(first_entry))
        if side_of[k] and side_of[k] != side:
            flips += side != 0
            side = int(side_of[k])
        side = side or 1
        heading = float(wrap_angle(headings[k]))
        return Decision(heading, True, threat), ConeState(True, side, flips, heading)

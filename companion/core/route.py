"""Route following: the heading that flies the mission, as an autopilot's navigator would.

Theory of operation
-------------------
The route is the start point followed by the waypoints. ``leg`` mode steers at a
point ``lookahead_m`` ahead along the current leg (the projection of the
ownship on the leg, moved forward), so after a deviation the vehicle rejoins
the leg rather than cutting across. ``direct`` mode steers straight at the
waypoint, as the paper's ``psi_wp``. A waypoint is passed when the ownship is
within the acceptance radius or beyond the end of its leg.

A turn-rate-limited vehicle cannot reach a point inside its turning circle by
turning towards it: it would orbit. When the target lies inside the circle on
the side the vehicle would turn, it holds its heading until the point is
reachable, then turns (a loop-back, as an autopilot does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class RouteFollower:
    start_ne_m: tuple[float, float]
    waypoints_ne_m: tuple[tuple[float, float], ...]
    mode: str = "leg"  # "leg" or "direct"
    lookahead_m: float = 400.0
    acceptance_m: float = 30.0

    def leg_start(self, index: int) -> tuple[float, float]:
        return self.start_ne_m if index == 0 else self.waypoints_ne_m[index - 1]

    def advance(self, north_m: float, east_m: float, index: int) -> int:
        """The index of the waypoint to fly to, after passing any reached ones."""
        last = len(self.waypoints_ne_m) - 1
        while index < last:
            (sn, se), (wn, we) = self.leg_start(index), self.waypoints_ne_m[index]
            leg_n, leg_e = wn - sn, we - se
            leg_len = math.hypot(leg_n, leg_e)
            beyond = leg_len > 0 and ((north_m - wn) * leg_n + (east_m - we) * leg_e) > 0
            if math.hypot(north_m - wn, east_m - we) <= self.acceptance_m or beyond:
                index += 1
            else:
                break
        return index

    def target_point(self, north_m: float, east_m: float, index: int) -> tuple[float, float]:
        wn, we = self.waypoints_ne_m[index]
        if self.mode == "direct":
            return wn, we
        sn, se = self.leg_start(index)
        leg_n, leg_e = wn - sn, we - se
        leg_len = math.hypot(leg_n, leg_e)
        if leg_len < 1e-9:
            return wn, we
        un, ue = leg_n / leg_len, leg_e / leg_len
        along = (north_m - sn) * un + (east_m - se) * ue
        ahead = along + self.lookahead_m
        if ahead >= leg_len:
            return wn, we
        return sn + un * ahead, se + ue * ahead

    def heading(self, north_m: float, east_m: float, heading_rad: float, index: int,
                turn_radius_m: float) -> float:
        """The heading to fly now towards ``waypoints[index]``."""
        tn, te = self.target_point(north_m, east_m, index)
        dn, de = tn - north_m, te - east_m
        desired = math.atan2(de, dn)
        turn = (desired - heading_rad + math.pi) % (2.0 * math.pi) - math.pi
        if abs(turn) > 1e-3 and math.hypot(dn, de) < 2.0 * turn_radius_m:
            side = 1.0 if turn > 0 else -1.0  # +1: clockwise (right) turn
            cn = north_m - side * turn_radius_m * math.sin(heading_rad)
            ce = east_m + side * turn_radius_m * math.cos(heading_rad)
            if math.hypot(tn - cn, te - ce) < turn_radius_m:
                return heading_rad
        return desired

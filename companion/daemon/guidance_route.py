"""The route guidance judges: the mission's items, the ownship fix, the leg being flown. Pure.

The route heading comes from :class:`companion.core.route.Routes` on the leg the autopilot flies
(:func:`build_leg`): from the previous mission item with a position (item 0 is home) to the current
one, then the rest of the mission, which at a DO_JUMP goes on where it jumps (once round a loop,
:func:`ahead`). After a return to AUTO, and after a jump back to an earlier item, the leg starts where
the vehicle is, since that is where the navigator starts it. At every decision, in every phase, the
leg index is advanced by ``Routes.advance`` once the vehicle is past the leg's waypoint (or within its
acceptance radius, :func:`route_target`), and at once on MISSION_ITEM_REACHED: MISSION_CURRENT comes at
1 Hz, and a decision on the leg just passed would steer back towards its waypoint (a copter's first
command pointed 180 deg off the route beside a real ArduCopter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion.core.resolvers import RouteTarget
from companion.core.route import Routes
from companion.protocol import constants as C

#: Mission commands with a position that the navigator flies to.
NAV_WITH_POSITION = frozenset({C.MAV_CMD_NAV_WAYPOINT, C.MAV_CMD_NAV_SPLINE_WAYPOINT, C.MAV_CMD_NAV_LOITER_UNLIM,
                               C.MAV_CMD_NAV_LOITER_TURNS, C.MAV_CMD_NAV_LOITER_TIME, C.MAV_CMD_NAV_LOITER_TO_ALT,
                               C.MAV_CMD_NAV_LAND})


@dataclass(frozen=True, kw_only=True)
class RouteItem:
    """A mission item with a position, in the local frame (altitude above the origin)."""

    seq: int
    north_m: float
    east_m: float
    alt_m: float


@dataclass(frozen=True, kw_only=True)
class OwnshipFix:
    """The ownship from GLOBAL_POSITION_INT, local frame; ``course_rad`` clockwise from north."""

    t_s: float
    north_m: float
    east_m: float
    alt_m: float
    velocity_north_m_s: float
    velocity_east_m_s: float
    climb_m_s: float
    heading_rad: float

    @property
    def position_ne_m(self) -> np.ndarray:
        return np.array([self.north_m, self.east_m])

    @property
    def ground_speed_m_s(self) -> float:
        return math.hypot(self.velocity_north_m_s, self.velocity_east_m_s)

    @property
    def course_rad(self) -> float:
        if self.ground_speed_m_s > 1.0:
            return math.atan2(self.velocity_east_m_s, self.velocity_north_m_s)
        return self.heading_rad


@dataclass(kw_only=True)
class Leg:
    """The part of the mission being flown, as the core's route follower sees it."""

    routes: Routes
    seqs: list[int]
    alts_m: list[float]
    index: np.ndarray = field(default_factory=lambda: np.zeros(1, int))

    @property
    def seq(self) -> int:
        return self.seqs[int(self.index[0])]


def ahead(mission: list[RouteItem], jumps: dict[int, int], seq: int, first_item_seq: int) -> list[RouteItem]:
    """The items with positions from ``seq`` on, in the order they are flown: at the first DO_JUMP after
    ``seq`` the route goes where it jumps (once round a loop: enough to look ahead)."""
    on = [i for i in mission if i.seq >= max(seq, first_item_seq)]
    jump = min((j for j in jumps if j > seq), default=None)
    if jump is None:
        return on
    target = jumps[jump]
    then = [i for i in mission if (target <= i.seq < jump if target < jump else i.seq >= target)]
    return [i for i in on if i.seq < jump] + then


def build_leg(mission: list[RouteItem], jumps: dict[int, int], seq: int, fix: OwnshipFix, *, first_item_seq: int,
              from_vehicle: bool, route_mode: str, lookahead_m: float) -> Leg | None:
    """The leg to item ``seq`` and the rest of the route: from the item before it, or from the vehicle
    (``from_vehicle``, or no item before). None: nothing left to fly."""
    items = ahead(mission, jumps, seq, first_item_seq)
    if not items:
        return None
    before = [i for i in mission if i.seq < items[0].seq]
    if from_vehicle or not before:
        start = (fix.north_m, fix.east_m)
    else:
        start = (before[-1].north_m, before[-1].east_m)
    routes = Routes.from_lists([start], [[(i.north_m, i.east_m) for i in items]], mode=route_mode,
                               lookahead_m=lookahead_m)
    return Leg(routes=routes, seqs=[i.seq for i in items], alts_m=[i.alt_m for i in items])


def route_target(leg: Leg, fix: OwnshipFix, turn_radius_m: float, on_route: bool) -> RouteTarget:
    """What the resolver judges at ``fix``; first moves ``leg`` on past a waypoint reached. ``on_route``:
    the vehicle flies the leg (MONITOR); else the heading judged is the one AUTO will fly once resumed."""
    pos = fix.position_ne_m[None, :]
    radius = np.array([turn_radius_m])
    routes = leg.routes
    # past the leg's waypoint (MISSION_CURRENT may be a second late): the next leg, never back to it
    leg.index = routes.advance(pos, leg.index, radius)
    index = leg.index
    if not on_route:
        # Off the route: the leg being flown still says which item is next (a waypoint passed
        # while avoiding is not flown back to), but the heading to judge is the one AUTO will fly
        # once resumed, from here straight to that item. Judging the old leg instead would call a
        # heading "clear" that AUTO then does not fly, and the conflict would come back.
        i = int(leg.index[0])
        routes = Routes.from_lists([fix.position_ne_m], [routes.waypoints_ne_m[0, i:int(routes.count[0])]],
                                   mode=routes.mode, lookahead_m=routes.lookahead_m)
        index = np.zeros(1, int)
    desired = routes.heading(pos, np.array([fix.course_rad]), index, radius)
    wp = routes.waypoints_ne_m[0, int(index[0])]
    return RouteTarget(float(desired[0]), wp.copy(), float(routes.next_heading(index)[0]))

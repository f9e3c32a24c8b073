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
  The turn to reach it is part of the path: a rate-limited arc, flown as a few
  chords, then the straight line.
* MONITOR: the route is free -> fly it. The route is its heading up to the
  next waypoint, then the next leg; it is checked first and alone, so
  monitoring costs one heading (two near a waypoint), not the fan.
* AVOID: the route heading is blocked -> fly the free heading closest to it on
  one side. The side is chosen once per conflict (the smaller deviation, right
  on a tie, as the rules of the air; right also when it costs at most ``right_bias_deg``
  more and the first blocking intruder is on the left: two aircraft running this resolver
  in a crossing would otherwise both pass behind each other, mirrored) and kept; both sides are looked at again
  only when the kept side has no free heading within ``progress_limit_deg`` of
  the route's (no headway: escorting a parallel intruder, or boxed in). The
  last avoidance heading is kept while it is free unless one ``settle_deg``
  closer to the route's has come free: the command moves in a few steps
  instead of dithering along the cone edge.
* While avoiding, the zones are inflated by ``exit_inflation``, and the conflict
  ends only when the route is free of them and the ownship outside all of
  them: room to spare, no chatter between AVOID and MONITOR. Nor does it end while
  an intruder of it (not circling) still closes on the ownship with its closest
  approach within the look-ahead and within ``hold_miss`` times r1 + margin: a
  last turn or change of speed of the intruder would otherwise find the ownship
  on its way back to the route's heading and altitude.
* The fan is searched within +-45 deg first; the whole fan only for rows whose
  kept side has nothing free there (the answer cannot lie further out).
* When nothing is free (boxed in), fly the heading whose first entry is latest; from inside a zone
  (where every heading enters at once), the way out of it (:meth:`ConeResolver._escape`).
* Leaving AVOID hands back to the route follower, which rejoins the leg.
* An intruder whose track turns at ``orbit_min_turn_deg_s`` or more on a circle of at most
  ``orbit_max_radius_m`` (a thermalling glider, an orbiting helicopter) gets a second zone: that
  circle widened by the zone's semi-major axis, held still. Its turn rate is the tracker's
  (``Traffic.turn_rate_rad_s``); without one the intruder is taken as straight.
* The zones are 3D (:func:`detection.intruder_zones`): an intruder climbing or descending through
  our level blocks a heading only while the heading's path is within the zones' height of it.
* A conflict seen late (its route enters the blocking zone within ``vertical_within_s``) also
  gets a vertical resolution: away from that intruder, within the floor and ceiling, kept for the
  conflict, the heading still chosen as if at the route's altitude. Level with another UAV, the
  sense is the one agreed by address (``Traffic.vertical_sense``), so two of us part vertically.

All intruders are handled at once: an ``(E, N, H)`` array of entry times,
min over N. Which intruders take part (a cheap prefilter drops those that cannot
reach a zone around the ownship within the lookahead, which keeps 1000 far
intruders fast) and when each path enters each zone is detection
(:mod:`companion.core.detection`); this module only chooses the heading.

Units: SI (metres, seconds), headings in radians clockwise from north.

Over 400 lines because the heading fan, the orbit and turn predictions and the vertical resolution
share one decision's threats, zones and state; each is a method of its own.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from companion.core import detection
from companion.core.geometry import EllipseZones, bearing, perpendicular, wrap_angle
from companion.core.resolvers.base import (
    Batch,
    BatchResolver,
    Decisions,
    OwnshipKinematics,
    ResolverParams,
    RouteTarget,
    Traffic,
)

#: One fan: (offsets from the route heading in radians, clockwise positive; the side of each,
#: +1 / -1 / 0 for the route heading and its reverse; the column of the route heading itself).
Fan = tuple[np.ndarray, np.ndarray, int]


@dataclass(frozen=True)
class ConeState(Batch):
    avoiding: np.ndarray  # (E,) bool
    side: np.ndarray  # (E,) +1: deviating clockwise of the route heading, -1 anticlockwise, 0 none yet
    heading_rad: np.ndarray  # (E,) the heading commanded last while avoiding
    alt_m: np.ndarray  # (E,) the altitude of this conflict's vertical resolution, NaN: none

    @classmethod
    def initial(cls, e: int) -> ConeState:
        return cls(np.zeros(e, bool), np.zeros(e, int), np.full(e, np.nan), np.full(e, np.nan))


#: An intruder within this of the route's altitude is level with it: a vertical resolution may go either way.
LEVEL_M = 5.0
#: Another UAV climbing or descending at least this fast the way our vertical resolution goes is following
#: us: the one of the two going against the agreed sense reverses (:meth:`ConeResolver._vertical_resolution`).
REVERSAL_CLIMB_M_S = 1.5


def _next_heading(route: RouteTarget, rows: np.ndarray) -> np.ndarray:
    if route.next_heading_rad is None:
        return np.full(len(rows), np.nan)
    return route.next_heading_rad[rows]


class ConeResolver(BatchResolver):
    """The heading fan and its choice; threats and entry times come from :mod:`companion.core.detection`.

    The keyword arguments are the design constants measured in docs/resolver.md (degrees
    where named so, fractions otherwise); the defaults are the measured choices.
    """

    name = "cone"
    state_type = ConeState

    def __init__(self, params: ResolverParams | None = None, heading_step_deg: float = 5.0,
                 exit_inflation: float = 0.05, choice_inflation: float | None = None, turn_weight: float = 0.1,
                 settle_deg: float = 10.0, progress_limit_deg: float = 90.0, arc_pieces: int = 4,
                 growth_of_speed: float = 0.05, orbit_min_turn_deg_s: float = 4.0, orbit_max_radius_m: float = 250.0,
                 turn_min_deg_s: float = 0.0, turn_horizon_s: float = 30.0, turn_max_deg: float = 90.0,
                 turn_pieces: int = 4, vertical: bool = True, vertical_buffer_m: float = 20.0,
                 vertical_within_s: float = 20.0, hold_miss: float = 3.0, right_bias_deg: float = 10.0):
        super().__init__(params)
        self.options = {"heading_step_deg": heading_step_deg, "exit_inflation": exit_inflation,
                        "choice_inflation": choice_inflation, "turn_weight": turn_weight, "settle_deg": settle_deg,
                        "progress_limit_deg": progress_limit_deg, "arc_pieces": arc_pieces,
                        "growth_of_speed": growth_of_speed, "orbit_min_turn_deg_s": orbit_min_turn_deg_s,
                        "orbit_max_radius_m": orbit_max_radius_m, "turn_min_deg_s": turn_min_deg_s,
                        "turn_horizon_s": turn_horizon_s, "turn_max_deg": turn_max_deg, "turn_pieces": turn_pieces,
                        "vertical": vertical, "vertical_buffer_m": vertical_buffer_m,
                        "vertical_within_s": vertical_within_s, "hold_miss": hold_miss,
                        "right_bias_deg": right_bias_deg}
        count = round(180.0 / heading_step_deg)
        # Offsets from the route heading, clockwise positive; 0 and 180 deg are included.
        offsets = np.arange(-count + 1, count + 1) * (math.pi / count)
        side_of = np.sign(offsets) * (np.abs(offsets) < math.pi - 1e-9)
        near = np.abs(offsets) <= math.radians(45.0) + 1e-9
        self._whole: Fan = (offsets, side_of, count - 1)
        self._inner: Fan = (offsets[near], side_of[near], int(np.flatnonzero(offsets[near] == 0.0)[0]))
        # Where the inner fan's headings (its grid, then the previous command) lie in the whole fan's,
        # and the whole fan's others: a row searched in both computes each heading once.
        self._inner_in_whole = np.append(np.flatnonzero(near), len(offsets))
        self._outside_inner = np.flatnonzero(~near)
        self._exit_inflation = exit_inflation
        self._arc_pieces = arc_pieces
        self._choice_inflation = exit_inflation if choice_inflation is None else choice_inflation
        self._turn_weight = turn_weight
        self._settle_rad = math.radians(settle_deg)
        self._progress_limit_rad = math.radians(progress_limit_deg)
        # Zones grow with prediction time by this fraction of their intruder's speed (m/s per m/s): what
        # a turn or a speed change can take an intruder from its straight line, to first order.
        self.growth_of_speed = growth_of_speed
        # An intruder turning at least this fast, on a circle no larger than this, may be flying that
        # circle (a thermalling glider, an orbiting aircraft): the circle widened by the zone is kept
        # clear as well as its zone along its course (docs/resolver.md; 0 turns it off).
        self._orbit_min_turn_rad_s = math.radians(orbit_min_turn_deg_s)
        self._orbit_max_radius_m = orbit_max_radius_m
        # An intruder turning at least this fast (and not orbiting) is also predicted along its turn: up to
        # turn_horizon_s ahead or turn_max_deg of turn, as turn_pieces chords, then straight on (0: off).
        self._turn_min_rad_s = math.radians(turn_min_deg_s)
        self._turn_horizon_s = turn_horizon_s
        self._turn_max_rad = math.radians(turn_max_deg)
        self._turn_pieces = int(turn_pieces)
        # Beside the heading, a conflict may take the ownship away vertically from the intruder that
        # blocks its route, to vertical_separation_m + vertical_buffer_m from it within the floor and
        # ceiling (docs/resolver.md). The heading is chosen as if at the route's altitude.
        self._vertical = vertical
        self._vertical_buffer_m = vertical_buffer_m
        self._vertical_within_s = vertical_within_s
        # A conflict does not end while an intruder of it (not circling) still closes on the ownship with
        # its closest approach (both straight on, as now) within the look-ahead and within hold_miss times
        # r1 + margin: an intruder's last turn or change of speed would otherwise find the ownship on
        # its way back to the route's heading and altitude (docs/resolver.md; 0: off).
        self._hold_miss = hold_miss
        # A conflict whose first blocking intruder is on the left of the route (we would stand on) turns
        # right when that costs at most right_bias_deg more than the left: two aircraft running this
        # resolver would otherwise each pass behind the other, mirrored, and meet (docs/resolver.md; 0: off).
        self._right_bias_rad = math.radians(right_bias_deg)

    def threats(self, own: OwnshipKinematics, traffic: Traffic) -> np.ndarray:
        """(E, N): the intruders this resolver weighs (:func:`detection.threats`, with the zones
        inflated as far as avoidance ever inflates them, and the circles of those that orbit)."""
        orbit = self._orbits(traffic)
        return self._threats(own, traffic, orbit, self._turns(traffic, orbit))

    def _threats(self, own: OwnshipKinematics, traffic: Traffic, orbit, turns,
                 level_alt_m: np.ndarray | None = None) -> np.ndarray:
        max_inflation = 1.0 + max(self._exit_inflation, self._choice_inflation, 0.0)
        extra = None
        if self.growth_of_speed:
            speed = np.hypot(traffic.velocity_ne_m_s[..., 0], traffic.velocity_ne_m_s[..., 1])
            extra = self.growth_of_speed * speed * self.params.column("lookahead_s")
        threat = detection.threats(own, traffic, self.params, max_inflation, extra, level_alt_m)
        if orbit is not None:  # or the circle's: its centre, still, reached within its radius more
            orbiting, centre, radius = orbit
            circling = dataclasses.replace(traffic, position_ne_m=centre, velocity_ne_m_s=np.zeros_like(centre))
            threat |= orbiting & detection.threats(own, circling, self.params, max_inflation, radius, level_alt_m)
        if turns is not None:  # or one of the pieces of its turn, each taken as its whole line
            turning, pieces = turns
            for centre, velocity, _ in pieces:
                along = dataclasses.replace(traffic, position_ne_m=centre, velocity_ne_m_s=velocity)
                threat |= turning & detection.threats(own, along, self.params, max_inflation, None, level_alt_m)
        return threat

    def _turns(self, traffic: Traffic, orbit):
        """The predicted turns of the intruders that turn (and do not orbit): which (E, N), and the pieces
        of their paths, each (centre at t = 0 of its line (E, N, 2), velocity (E, N, 2), window (E, N, 2));
        None: none turn."""
        if not self._turn_min_rad_s or traffic.turn_rate_rad_s is None:
            return None
        rate = traffic.turn_rate_rad_s
        vel = traffic.velocity_ne_m_s
        speed = np.hypot(vel[..., 0], vel[..., 1])
        turning = (np.abs(rate) >= self._turn_min_rad_s) & (speed > 1.0)
        if orbit is not None:
            turning &= ~orbit[0]
        if not turning.any():
            return None
        rate = np.where(turning, rate, 1.0)
        horizon = np.minimum(self._turn_horizon_s, self._turn_max_rad / np.abs(rate))
        course = np.arctan2(vel[..., 1], vel[..., 0])
        radius = (speed / rate)[..., None]
        pieces = []
        tau = [horizon * (j / self._turn_pieces) for j in range(self._turn_pieces + 1)]

        def at(t):  # where the turn has taken the intruder t seconds ahead, and its course then
            c = course + rate * t
            arc = np.stack([np.sin(c) - np.sin(course), np.cos(course) - np.cos(c)], axis=-1)
            return traffic.position_ne_m + radius * arc, c

        start = traffic.position_ne_m
        for t0, t1 in zip(tau[:-1], tau[1:]):
            end, heading = at(t1)
            velocity = (end - start) / (t1 - t0)[..., None]
            pieces.append((start - velocity * t0[..., None], velocity, np.stack([t0, t1], axis=-1)))
            start = end
        # Then straight on along the course the turn ended on.
        velocity = speed[..., None] * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
        pieces.append((start - velocity * tau[-1][..., None], velocity, np.stack([tau[-1], np.full_like(horizon, np.inf)], axis=-1)))
        return turning, pieces

    def _orbits(self, traffic: Traffic):
        """(E, N) which intruders fly a circle, its centre (E, N, 2) and radius (E, N); None: none do."""
        if not self._orbit_min_turn_rad_s or traffic.turn_rate_rad_s is None:
            return None
        rate = traffic.turn_rate_rad_s
        speed = np.hypot(traffic.velocity_ne_m_s[..., 0], traffic.velocity_ne_m_s[..., 1])
        radius = speed / np.maximum(np.abs(rate), 1e-9)
        orbiting = (np.abs(rate) >= self._orbit_min_turn_rad_s) & (radius <= self._orbit_max_radius_m) & (speed > 1.0)
        if not orbiting.any():
            return None
        # The centre lies to the right of the course for a clockwise turn, to the left otherwise.
        right = perpendicular(traffic.velocity_ne_m_s / np.maximum(speed, 1e-9)[..., None])
        centre = traffic.position_ne_m + (np.sign(rate) * radius)[..., None] * right
        return orbiting, centre, radius

    def decide_batch(self, own: OwnshipKinematics, traffic: Traffic, route: RouteTarget, state: ConeState):
        out = Decisions.follow_route(route)
        new_state = ConeState.initial(len(out.avoiding))
        orbit = self._orbits(traffic)
        turns = self._turns(traffic, orbit)
        # With vertical resolutions, those met at the route's altitude (flown back to) are threats too.
        route_alt = own.route_alt_m if self._vertical else None
        threat = self._threats(own, traffic, orbit, turns, route_alt)
        rows = np.flatnonzero(threat.any(axis=1))
        if rows.size == 0:
            return out, new_state
        # Only the intruder slots that threaten some row take part.
        threat_rows = threat[rows]
        cols = np.flatnonzero(threat_rows.any(axis=0))
        traffic_r, old = traffic.take(rows).columns(cols), state.take(rows)
        # The zones are met at the route's altitude, level, when vertical resolutions may leave it (the
        # heading is chosen for the altitude flown back to); otherwise where the ownship is, climbing as it does.
        own_r = own.take(rows)
        if route_alt is not None:
            own_r = dataclasses.replace(own_r, alt_m=route_alt[rows], climb_m_s=np.zeros(len(rows)))
        threat_r = threat_rows[:, cols]
        params_r = self.params.take(rows)
        zones = detection.intruder_zones(traffic_r, params_r)
        if self.growth_of_speed:
            zones = zones.growing(self.growth_of_speed * zones.speed_m_s / zones.semi_major_m)
        along_cols, along_threat = cols, threat_r
        # A circling intruder's closest approach on straight lines means nothing: it does not hold a resolution.
        straight = threat_r if orbit is None else threat_r & ~orbit[0][rows][:, cols]
        holding = old.avoiding & self._closing(own_r, traffic_r, straight, params_r)
        if orbit is not None:
            # Both predictions: the zone along its course, and, for an intruder flying a circle, the
            # circle widened by the zone (a column more per intruder, held still).
            orbiting, centre, radius = (a[rows][:, cols] for a in orbit)
            size = radius + zones.semi_major_m
            circles = EllipseZones(centre, zones.axis_along_ne, size, size, np.zeros_like(centre), np.zeros_like(size),
                                   vertical=zones.vertical)
            zones = zones.beside(circles)
            threat_r = np.concatenate([threat_r, threat_r & orbiting], axis=1)
            cols = np.concatenate([cols, cols])
        if turns is not None:
            # And, for an intruder that turns, its zone along each piece of its turn while it flies it.
            turning = turns[0][rows][:, along_cols]
            for centre, velocity, window in turns[1]:
                piece = dataclasses.replace(traffic_r, position_ne_m=centre[rows][:, along_cols],
                                            velocity_ne_m_s=velocity[rows][:, along_cols])
                piece_zones = dataclasses.replace(detection.intruder_zones(piece, params_r),
                                                  window_s=window[rows][:, along_cols])
                zones = zones.beside(piece_zones)
                threat_r = np.concatenate([threat_r, along_threat & turning], axis=1)
                cols = np.concatenate([cols, along_cols])
        pieces = self._arc_pieces
        route_heading = route.desired_heading_rad[rows]

        route_r = RouteTarget(route_heading, route.waypoint_ne_m[rows], _next_heading(route, rows))
        # Rows already avoiding see inflated zones: their conflict ends only with room to spare.
        inflation = np.where(old.avoiding, 1.0 + self._exit_inflation, 1.0)

        # MONITOR: is the route free? One heading per row (two near a waypoint). Rows already
        # avoiding skip this: the fan below holds their route heading.
        fan = np.array(old.avoiding)
        left_of_route = np.zeros(len(rows), bool)
        if not fan.all():
            m = np.flatnonzero(~fan)
            own_m, zones_m = own_r.take(m), zones.take(m)  # rows not avoiding: zones not inflated
            params_m = params_r.take(m)
            first = detection.route_entry_times(own_m, zones_m, route_r.take(m), params_m.lookahead_s, pieces,
                                                mask=threat_r[m])  # non-threats: inf
            inside = detection.inside(own_m, zones_m)
            fan[m] = ((first < params_m.column("lookahead_s")) | (inside & threat_r[m])).any(axis=1)
            if not fan.any():
                return out, new_state
            # A conflict starting with its first blocker on the left of the route: a right turn is
            # preferred by up to right_bias_deg (two of us would otherwise mirror each other).
            blocker = cols[np.argmin(first, axis=1)]
            rel = traffic.position_ne_m[rows[m], blocker] - own_m.position_ne_m
            left_of_route[m] = wrap_angle(bearing(rel) - route_heading[m]) < 0.0
        f = np.flatnonzero(fan)
        rows, own_f, threat_f, old, holding = rows[f], own_r.take(f), threat_r[f], old.take(f), holding[f]
        left_of_route = left_of_route[f]
        route_f, inflation, zones, params_f = route_r.take(f), inflation[f], zones.take(f), params_r.take(f)
        route_heading = route_f.desired_heading_rad

        # AVOID: the fan around the route heading, plus last cycle's command; the inner fan
        # (+-45 deg) first, the whole one only for rows whose answer is not in it.
        previous = np.where(old.avoiding, old.heading_rad, route_heading)
        choice = zones.scaled(np.where(old.avoiding, 1.0 + self._choice_inflation, 1.0)[:, None])
        inner = self._choose(self._inner, own_f, choice, threat_f, route_heading, previous, old, params_f,
                             left_of_route)
        heading, chosen_side, found, inner_entry, boxed = inner
        if not found.all():
            o = np.flatnonzero(~found)
            whole = self._choose(self._whole, own_f.take(o), choice.take(o), threat_f[o], route_heading[o],
                                 previous[o], old.take(o), params_f.take(o), left_of_route[o], inner_entry[o])
            heading[o], chosen_side[o], boxed[o] = whole[0], whole[1], whole[4]
        exit_zones = zones.scaled(inflation[:, None])
        # The route column of the fan was tested against the choice zones: reusable only when those
        # are the exit zones.
        reuse = inner_entry[..., self._inner[2]] if self._choice_inflation == self._exit_inflation else None
        first_route = detection.route_entry_times(own_f, exit_zones, route_f, params_f.lookahead_s, pieces, reuse,
                                                  threat_f)  # non-threats: inf
        # The conflict is over when the route is free and the ownship outside every zone.
        inside = detection.inside(own_f, exit_zones) & threat_f
        still = ((first_route < params_f.column("lookahead_s")) | inside).any(axis=1) | holding

        changed = (chosen_side != 0) & (chosen_side != old.side)
        new_side = np.where(changed, chosen_side, old.side)
        new_side = np.where(new_side == 0, 1, new_side)
        heading = np.where(still, heading, route_heading)
        blocking = np.where(still, cols[np.argmin(first_route, axis=1)], -1)
        alt = np.full(len(rows), np.nan)
        if route_alt is not None:
            alt = self._vertical_resolution(own_f, traffic, rows, blocking, first_route.min(axis=1), old, params_f,
                                            boxed, own.alt_m[rows])
            alt = np.where(still, alt, np.nan)
        out = out.put(rows, Decisions(heading, still, blocking, np.full((len(rows), 2), np.nan), alt))
        return out, new_state.put(rows, ConeState(still, np.where(still, new_side, 0),
                                                  np.where(still, heading, np.nan), alt))

    def _closing(self, own: OwnshipKinematics, traffic: Traffic, threat: np.ndarray, params: ResolverParams) -> np.ndarray:
        """(E,) rows with a ``threat`` still closing on them, its closest approach (both flying straight on as
        now) within the look-ahead and within ``hold_miss`` times r1 + margin."""
        if not self._hold_miss:
            return np.zeros(len(threat), bool)
        rel = traffic.position_ne_m - own.position_ne_m[:, None]
        vel = traffic.velocity_ne_m_s - own.velocity_ne_m_s[:, None]
        closing = -(rel * vel).sum(axis=-1)  # > 0: converging
        t_cpa = closing / np.maximum((vel * vel).sum(axis=-1), 1e-9)
        miss = rel + vel * t_cpa[..., None]
        near = np.hypot(miss[..., 0], miss[..., 1]) < self._hold_miss * (params.column("r1_m") + params.column("margin_m"))
        return ((closing > 0.0) & (t_cpa < params.column("lookahead_s")) & near & threat).any(axis=1)

    def _vertical_resolution(self, own: OwnshipKinematics, traffic: Traffic, rows: np.ndarray, blocking: np.ndarray,
                             entry_s: np.ndarray, old: ConeState, params: ResolverParams,
                             boxed: np.ndarray, alt_now_m: np.ndarray) -> np.ndarray:
        """(F,) the altitude to fly at for each conflict, NaN: the route's.

        Kept for the conflict once chosen (no flip-flop); chosen when the route would enter the blocking
        intruder's zone within ``vertical_within_s`` as the conflict starts, or later in it once no heading
        is free (``boxed``, (F,)): away from the blocking
        intruder (its altitude when the route would enter its zone, its climb held; never through it
        unless level with it, within ``LEVEL_M``), to ``vertical_separation_m + vertical_buffer_m`` from
        it within the floor and ceiling, the side that separates more (the smaller change on a tie), or,
        level with an intruder whose ``Traffic.vertical_sense`` is agreed, that sense;
        none when that separates no more than the route's altitude does."""
        assert own.route_alt_m is not None
        route_alt = own.route_alt_m
        slot = np.maximum(blocking, 0)
        t = np.where(np.isfinite(entry_s), np.maximum(entry_s, 0.0), 0.0)
        intruder_alt = traffic.alt_m[rows, slot] + traffic.climb_m_s[rows, slot] * t
        wanted = params.vertical_separation_m + self._vertical_buffer_m
        floor = np.minimum(params.min_alt_m, route_alt)  # a route below the floor is not climbed from
        ceiling = np.maximum(params.max_alt_m, route_alt)
        up = np.clip(intruder_alt + wanted, floor, ceiling)
        down = np.clip(intruder_alt - wanted, floor, ceiling)
        # Never through its altitude (unless level with it): away from an intruder above or below.
        side = route_alt - intruder_alt
        reach_up, reach_down = np.minimum(up - intruder_alt, wanted), np.minimum(intruder_alt - down, wanted)
        gain_up = np.where(side >= -LEVEL_M, reach_up, -np.inf)
        gain_down = np.where(side <= LEVEL_M, reach_down, -np.inf)
        pick_up = (gain_up > gain_down) | ((gain_up == gain_down) & (np.abs(up - route_alt) <= np.abs(down - route_alt)))
        if traffic.vertical_sense is not None:
            # Level with another UAV: the sense agreed with it, even where the floor or ceiling leaves that
            # sense nothing (then none: the other takes the opposite one; both taking the same, as they
            # would level under a common ceiling, keeps them level).
            sense = traffic.vertical_sense[rows, slot]
            agreed = (np.abs(side) <= LEVEL_M) & (sense != 0)
            pick_up = np.where(agreed, sense > 0, pick_up)
        target = np.where(pick_up, up, down)
        better = np.where(pick_up, gain_up, gain_down) > np.abs(side) + 1.0
        urgent = (entry_s < self._vertical_within_s) & (~old.avoiding | boxed)
        new = np.where(better & urgent & (blocking >= 0), target, np.nan)
        kept = old.avoiding & ~np.isnan(old.alt_m)
        alt = np.where(kept, old.alt_m, new)
        if traffic.vertical_sense is None:
            return alt
        # Another UAV seen going our way, beside us or ahead of us in that sense (the two read "level"
        # differently through report noise, or one was not level when it chose): the one of the two going
        # against the agreed sense turns to it, once, or, where the floor or ceiling leaves that sense
        # nothing, holds the route's altitude (a target there, kept: no second reversal). The other keeps
        # going; so they part. One that climbs behind us (back to its route's altitude) is not followed.
        going = np.sign(np.where(kept, old.alt_m, route_alt) - route_alt)
        ahead = (traffic.alt_m[rows, slot] - alt_now_m) * going > -self._vertical_buffer_m
        follows = (kept & (blocking >= 0) & (sense != 0) & (going == -sense) & ahead
                   & (traffic.climb_m_s[rows, slot] * going > REVERSAL_CLIMB_M_S))
        agreed_alt, agreed_gain = np.where(sense > 0, up, down), np.where(sense > 0, reach_up, reach_down)
        return np.where(follows, np.where(agreed_gain > np.abs(side) + 1.0, agreed_alt, route_alt), alt)

    def _choose(self, fan: Fan, own: OwnshipKinematics, zones: EllipseZones, threat: np.ndarray,
                route_heading: np.ndarray, previous: np.ndarray, old: ConeState, params: ResolverParams,
                left_of_route: np.ndarray, inner_entry: np.ndarray | None = None):
        """The heading to fly from one fan of offsets, per row, with ``zones`` already inflated.

        Returns the heading, its side, whether the kept side had a free heading in this fan
        (when it did, a wider fan cannot do better: cost grows with the offset faster than the
        turn term can shrink), and the (F, N, H) entry times of its headings (the grid's, then
        the previous command's), and whether no heading was allowed (boxed in). ``inner_entry``: those
        of the inner fan for these rows, when this is the whole fan (which holds its headings): only the
        others are computed. ``left_of_route``: (F,) a conflict starting now (no side kept yet) whose first
        blocking intruder is on the left of the route.
        """
        offsets_grid, side_grid, _ = fan
        headings = np.concatenate([route_heading[:, None] + offsets_grid, previous[:, None]], axis=1)
        offsets = wrap_angle(headings - route_heading[:, None])
        side_of = np.concatenate([np.broadcast_to(side_grid, (len(headings), len(offsets_grid))),
                                  np.sign(offsets[:, -1:])], axis=1)
        if inner_entry is None:
            entry = detection.entry_times(own, zones, headings, self._arc_pieces, threat)  # non-threats: inf
        else:
            entry = np.empty(threat.shape + headings.shape[1:])
            entry[..., self._inner_in_whole] = inner_entry
            outside = self._outside_inner
            entry[..., outside] = detection.entry_times(own, zones, headings[:, outside], self._arc_pieces, threat)
        first_entry = entry.min(axis=1)  # (F, H)
        free = first_entry >= params.column("lookahead_s")
        side = old.side[:, None]
        allowed = free & ((side == 0) | (side_of == side) | (side_of == 0))
        headway = (allowed & (np.abs(offsets) <= self._progress_limit_rad)).any(axis=1)
        found = allowed[:, :-1].any(axis=1)  # on the grid: the previous command may lie outside it
        allowed = np.where(headway[:, None], allowed, free)
        turn = np.abs(wrap_angle(headings - own.heading_rad[:, None]))
        # Smaller deviation first, then less turning; right of the route on a tie, and by up to
        # right_bias_deg for a conflict starting with its blocker on the left (only those rows have it set).
        right_bonus = 1e-6 + self._right_bias_rad * left_of_route[:, None]
        cost = np.where(allowed, np.abs(offsets) + self._turn_weight * turn - right_bonus * (side_of > 0), np.inf)
        r = np.arange(len(headings))
        k = np.argmin(cost, axis=1)
        # Settling: keep last cycle's command unless a heading settle_deg cheaper has come free.
        keep_previous = allowed[:, -1] & (cost[:, -1] < cost[r, k] + self._settle_rad)
        k = np.where(keep_previous, headings.shape[1] - 1, k)
        # Boxed in: the heading whose first entry is latest; from inside a zone, the way out of it.
        boxed = ~allowed.any(axis=1)
        if boxed.any():
            b = np.flatnonzero(boxed)
            k[b] = self._escape(own.take(b), zones.take(b), threat[b], headings[b], entry[b], first_entry[b],
                                params.take(b))
        return wrap_angle(headings[r, k]), side_of[r, k].astype(int), found, entry, boxed

    @staticmethod
    def _escape(own: OwnshipKinematics, zones: EllipseZones, threat: np.ndarray, headings: np.ndarray,
                entry: np.ndarray, first_entry: np.ndarray, params: ResolverParams) -> np.ndarray:
        """(B,) the column of ``headings`` (B, H) to fly for rows with no heading free: the one whose first
        entry (``first_entry``, (B, H): the minimum over ``entry``, (B, N, H)) is latest. Inside a zone (report noise, or its inflation, puts the ownship
        there) every heading enters at once, so that says nothing, and the first column was taken: a
        half turn. There, among the headings that take the ownship out of every zone it is inside (its
        velocity on the heading, relative to each zone, away from the zone's centre in the zone's frame),
        the one whose first entry into the others is latest (up to the look-ahead), then the one leaving
        fastest (breaking that tie by the cheapest heading instead was measured worse: docs/resolver.md);
        none taking it out of all: the one going out fastest from the worst of them."""
        k = np.argmax(first_entry, axis=1)
        inside = detection.inside(own, zones) & threat  # (B, N)
        rows = np.flatnonzero(inside.any(axis=1))
        if rows.size == 0:
            return k
        own, zones, inside, params = own.take(rows), zones.take(rows), inside[rows], params.take(rows)
        speed = own.speed_m_s[:, None, None]
        v_north = speed * np.cos(headings[rows])[:, None, :] - zones.velocity_ne_m_s[..., 0:1]  # (R, N, H)
        v_east = speed * np.sin(headings[rows])[:, None, :] - zones.velocity_ne_m_s[..., 1:2]
        inv_a, inv_b = zones.inverse_semi_axes(2)
        along, across = zones.axis_components(own.position_ne_m[:, None, :] - zones.center_ne_m)
        vu, vw = zones.project(v_north, v_east)
        outward = (along * inv_a * inv_a)[..., None] * vu + (across * inv_b * inv_b)[..., None] * vw
        worst = np.where(inside[..., None], outward, np.inf).min(axis=1)  # (R, H): > 0 leaves them all
        others = np.where(inside[..., None], np.inf, entry[rows]).min(axis=1)
        score = np.where(worst > 0.0, np.minimum(others, params.column("lookahead_s")), -np.inf)
        best = score.max(axis=1, keepdims=True)
        leaving = np.isfinite(best[:, 0])
        fastest = np.argmax(np.where(score >= best, worst, -np.inf), axis=1)
        k[rows] = np.where(leaving, fastest, np.argmax(worst, axis=1))
        return k

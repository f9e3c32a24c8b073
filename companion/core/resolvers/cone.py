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
  on a tie, as the rules of the air) and kept; both sides are looked at again
  only when the kept side has no free heading within ``progress_limit_deg`` of
  the route's (no headway: escorting a parallel intruder, or boxed in). The
  last avoidance heading is kept while it is free unless one ``settle_deg``
  closer to the route's has come free: the command moves in a few steps
  instead of dithering along the cone edge.
* While avoiding, the zones are inflated by ``exit_inflation``, and the conflict
  ends only when the route is free of them and the ownship outside all of
  them: room to spare, no chatter between AVOID and MONITOR.
* The fan is searched within +-45 deg first; the whole fan only for rows whose
  kept side has nothing free there (the answer cannot lie further out).
* When nothing is free (boxed in), fly the heading whose first entry is latest.
* Leaving AVOID hands back to the route follower, which rejoins the leg.

All intruders are handled at once: an ``(E, N, H)`` array of entry times,
min over N. A cheap prefilter drops intruders that cannot reach a zone around
the ownship within the lookahead, which keeps 1000 far intruders fast.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core.geometry import closest_reachable_m, unit_disc_entry_time, vertical_threat, wrap_angle
from companion.core.resolvers.base import Batch, BatchResolver, Decisions, OwnshipKinematics, RouteTarget, Traffic


@dataclass(frozen=True)
class ConeState(Batch):
    avoiding: np.ndarray  # (E,) bool
    side: np.ndarray  # (E,) +1: deviating clockwise of the route heading, -1 anticlockwise, 0 none yet
    heading_rad: np.ndarray  # (E,) the heading commanded last while avoiding

    @classmethod
    def initial(cls, e: int) -> "ConeState":
        return cls(np.zeros(e, bool), np.zeros(e, int), np.full(e, np.nan))


def _next_heading(route: RouteTarget, rows: np.ndarray) -> np.ndarray:
    if route.next_heading_rad is None:
        return np.full(len(rows), np.nan)
    return route.next_heading_rad[rows]


def _rows_of(arrays: tuple, rows: np.ndarray) -> tuple:
    """``rows`` of each array; the arrays themselves when that is all of them."""
    if len(rows) == len(arrays[0]):
        return arrays
    return tuple(a[rows] for a in arrays)


class ConeResolver(BatchResolver):
    name = "cone"
    state_type = ConeState

    def __init__(self, params=None, heading_step_deg: float = 5.0, exit_inflation: float = 0.05,
                 choice_inflation: float | None = None, turn_weight: float = 0.1, settle_deg: float = 5.0,
                 progress_limit_deg: float = 90.0, arc_pieces: int = 4):
        super().__init__(params)
        count = int(round(180.0 / heading_step_deg))
        # Offsets from the route heading, clockwise positive; 0 and 180 deg are included.
        offsets = np.arange(-count + 1, count + 1) * (math.pi / count)
        side_of = np.sign(offsets) * (np.abs(offsets) < math.pi - 1e-9)
        near = np.abs(offsets) <= math.radians(45.0) + 1e-9
        # (offsets, their sides, the column of the route heading itself) of both fans.
        self._whole = (offsets, side_of, count - 1)
        self._inner = (offsets[near], side_of[near], int(np.flatnonzero(offsets[near] == 0.0)[0]))
        self._exit_inflation = exit_inflation
        self._arc_pieces = arc_pieces
        self._choice_inflation = exit_inflation if choice_inflation is None else choice_inflation
        self._turn_weight = turn_weight
        self._settle_rad = math.radians(settle_deg)
        self._progress_limit_rad = math.radians(progress_limit_deg)

    def threats(self, own: OwnshipKinematics, traffic: Traffic) -> np.ndarray:
        """(E, N): intruders seen that the ownship could bring inside a zone within the lookahead.

        Wherever it flew at its speed (turns ignored, so this is a superset), could it come within
        the zone's largest semi-axis, inflated as far as avoidance ever inflates it?
        """
        p = self.params
        rel = traffic.position_ne_m - own.position_ne_m[:, None, :]
        seen = np.einsum("enk,enk->en", rel, rel) <= p.detection_range_m ** 2
        reach = (p.r1_m + p.margin_m) * (1.0 + max(self._exit_inflation, self._choice_inflation, 0.0))
        near = closest_reachable_m(rel, traffic.velocity_ne_m_s, own.speed_m_s[:, None], p.lookahead_s) <= reach
        vertical = vertical_threat(own.alt_m[:, None], traffic.alt_m, p.vertical_separation_m,
                                   own.climb_m_s[:, None], traffic.climb_m_s, p.lookahead_s)
        return seen & near & vertical & traffic.valid

    @staticmethod
    def zone_axes(traffic: Traffic) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(E, N, 1) unit course components ``ux``, ``uy`` and (E, N) speeds of the intruders."""
        vel = traffic.velocity_ne_m_s
        speed = np.hypot(vel[..., 0], vel[..., 1])
        moving = speed > 1e-9
        safe = np.where(moving, speed, 1.0)
        ux = np.where(moving, vel[..., 0] / safe, 1.0)[..., None]  # a stationary intruder's zone lies north-south
        uy = np.where(moving, vel[..., 1] / safe, 0.0)[..., None]
        return ux, uy, speed

    def entry_times(self, own: OwnshipKinematics, traffic: Traffic, headings_rad: np.ndarray,
                    inflation, axes=None) -> np.ndarray:
        """(E, N, H) seconds until each ownship flying each heading (E, H) enters each zone.

        The path to a heading is the rate-limited turn, an arc of radius v / omega, then the
        straight line. The arc is flown as ``arc_pieces`` chords (each with the same ends and
        time as its piece of arc), so a path is ``arc_pieces + 1`` rays, each a ray-disc test
        in zone-frame components (:func:`geometry.ray_entry_time` is the plain form). The
        intruder's velocity lies along its zone's major axis, which saves half the products.
        This is the hot path: arrays are (E, N, segments, H).
        """
        p = self.params
        ux, uy, speed_i = axes if axes is not None else self.zone_axes(traffic)
        ux, uy = ux[..., None], uy[..., None]  # (E, N, 1, 1)
        inflation = np.asarray(inflation, dtype=float).reshape(-1, 1, 1, 1)
        inv_a = 1.0 / ((p.r1_m + p.margin_m) * inflation)
        inv_b = 1.0 / ((p.r2_m + p.margin_m) * inflation)
        pieces = self._arc_pieces
        speed = own.speed_m_s[:, None, None]
        piece = wrap_angle(headings_rad - own.heading_rad[:, None])[:, None, :] / pieces  # (E, 1, H) signed
        piece_s = np.abs(piece) / own.turn_rate_rad_s[:, None, None]
        half = 0.5 * np.abs(piece)
        chord_speed = speed * np.where(half > 1e-6, np.sin(half) / np.where(half > 1e-6, half, 1.0), 1.0)
        chord = own.heading_rad[:, None, None] + (np.arange(pieces)[None, :, None] + 0.5) * piece  # (E, P, H)
        vn = np.concatenate([chord_speed * np.cos(chord), speed * np.cos(headings_rad)[:, None, :]], axis=1)
        ve = np.concatenate([chord_speed * np.sin(chord), speed * np.sin(headings_rad)[:, None, :]], axis=1)
        vn, ve = vn[:, None], ve[:, None]  # (E, 1, S, H)
        piece_s = piece_s[:, None]  # (E, 1, 1, H)
        steps = np.arange(pieces + 1)[None, None, :, None] * piece_s  # segment start times (E, 1, S, H)
        # Where the ownship is at the start of each segment, from where it is now.
        own_n = np.concatenate([np.zeros_like(vn[:, :, :1]), np.cumsum(vn[:, :, :-1], axis=2)], axis=2) * piece_s
        own_e = np.concatenate([np.zeros_like(ve[:, :, :1]), np.cumsum(ve[:, :, :-1], axis=2)], axis=2) * piece_s
        # In each zone's frame (u along the intruder's course, w across): the intruder moves along u only.
        rel = own.position_ne_m[:, None, :] - traffic.position_ne_m  # ownship seen from each intruder
        rel_u = (rel[..., 0] * ux[..., 0, 0] + rel[..., 1] * uy[..., 0, 0])[..., None, None]
        rel_w = (rel[..., 1] * ux[..., 0, 0] - rel[..., 0] * uy[..., 0, 0])[..., None, None]
        speed_i = speed_i[..., None, None]
        pu = (rel_u + own_n * ux + own_e * uy - speed_i * steps) * inv_a
        pw = (rel_w + own_e * ux - own_n * uy) * inv_b
        vu = (vn * ux + ve * uy - speed_i) * inv_a
        vw = (ve * ux - vn * uy) * inv_b
        entry = unit_disc_entry_time(pu, pw, vu, vw)
        last = np.arange(pieces + 1)[None, None, :, None] == pieces  # the straight line runs on
        within = last | (entry < piece_s)
        return np.where(within, steps + entry, np.inf).min(axis=2)

    def zone_depth(self, own: OwnshipKinematics, traffic: Traffic, inflation, axes) -> np.ndarray:
        """(E, N) ``(x-c)^T M (x-c)`` of the ownship in each (inflated) zone: <= 1 is inside."""
        p = self.params
        ux, uy, _ = axes
        inflation = np.asarray(inflation, dtype=float).reshape(-1, 1)
        rel = own.position_ne_m[:, None, :] - traffic.position_ne_m
        along = (rel[..., 0] * ux[..., 0] + rel[..., 1] * uy[..., 0]) / ((p.r1_m + p.margin_m) * inflation)
        across = (rel[..., 1] * ux[..., 0] - rel[..., 0] * uy[..., 0]) / ((p.r2_m + p.margin_m) * inflation)
        return along * along + across * across

    def decide_batch(self, own: OwnshipKinematics, traffic: Traffic, route: RouteTarget, state: ConeState):
        out = Decisions.follow_route(route)
        new_state = ConeState.initial(len(out.avoiding))
        threat = self.threats(own, traffic)
        rows = np.flatnonzero(threat.any(axis=1))
        if rows.size == 0:
            return out, new_state
        # Only the intruder slots that threaten some row take part.
        threat_rows = threat[rows]
        cols = np.flatnonzero(threat_rows.any(axis=0))
        own_r, traffic_r, old = own.take(rows), traffic.take(rows).columns(cols), state.take(rows)
        threat_r = threat_rows[:, cols]
        axes = self.zone_axes(traffic_r)
        lookahead = self.params.lookahead_s
        route_heading = route.desired_heading_rad[rows]

        route_r = RouteTarget(route_heading, route.waypoint_ne_m[rows], _next_heading(route, rows))
        # Rows already avoiding see inflated zones: their conflict ends only with room to spare.
        inflation = np.where(old.avoiding, 1.0 + self._exit_inflation, 1.0)

        # MONITOR: is the route free? One heading per row (two near a waypoint). Rows already
        # avoiding skip this: the fan below holds their route heading.
        fan = np.array(old.avoiding)
        if not fan.all():
            m = np.flatnonzero(~fan)
            own_m, traffic_m, axes_m = own_r.take(m), traffic_r.take(m), _rows_of(axes, m)
            first = self.route_entry_times(own_m, traffic_m, route_r.take(m), inflation[m], axes_m)
            inside = self.zone_depth(own_m, traffic_m, 1.0, axes_m) <= 1.0
            fan[m] = ((np.where(threat_r[m], first, np.inf) < lookahead) | (inside & threat_r[m])).any(axis=1)
            if not fan.any():
                return out, new_state
        f = np.flatnonzero(fan)
        rows, own_f, traffic_f, threat_f, old = rows[f], own_r.take(f), traffic_r.take(f), threat_r[f], old.take(f)
        route_f, inflation, axes = route_r.take(f), inflation[f], _rows_of(axes, f)
        route_heading = route_f.desired_heading_rad

        # AVOID: the fan around the route heading, plus last cycle's command; the inner fan
        # (+-45 deg) first, the whole one only for rows whose answer is not in it.
        previous = np.where(old.avoiding, old.heading_rad, route_heading)
        choice = np.where(old.avoiding, 1.0 + self._choice_inflation, 1.0)
        inner = self._choose(self._inner, own_f, traffic_f, threat_f, route_heading, previous, old, choice, axes)
        heading, chosen_side, found, straight = inner
        if not found.all():
            o = np.flatnonzero(~found)
            whole = self._choose(self._whole, own_f.take(o), traffic_f.take(o), threat_f[o], route_heading[o],
                                 previous[o], old.take(o), choice[o], _rows_of(axes, o))
            heading[o], chosen_side[o] = whole[0], whole[1]
        if self._choice_inflation != self._exit_inflation:
            straight = None
        first_route = self.route_entry_times(own_f, traffic_f, route_f, inflation, axes, straight)
        first_route = np.where(threat_f, first_route, np.inf)
        # The conflict is over when the route is free and the ownship outside every zone.
        inside = (self.zone_depth(own_f, traffic_f, inflation, axes) <= 1.0) & threat_f
        still = ((first_route < lookahead) | inside).any(axis=1)

        changed = (chosen_side != 0) & (chosen_side != old.side)
        new_side = np.where(changed, chosen_side, old.side)
        new_side = np.where(new_side == 0, 1, new_side)
        heading = np.where(still, heading, route_heading)
        blocking = np.where(still, cols[np.argmin(first_route, axis=1)], -1)
        out = out.put(rows, Decisions(heading, still, blocking, np.full((len(rows), 2), np.nan)))
        return out, new_state.put(rows, ConeState(still, np.where(still, new_side, 0),
                                                  np.where(still, heading, np.nan)))

    def _choose(self, fan, own, traffic, threat, route_heading, previous, old, choice, axes):
        """The heading to fly from one fan of offsets, per row.

        Returns the heading, its side, whether the kept side had a free heading in this fan
        (when it did, a wider fan cannot do better: cost grows with the offset faster than the
        turn term can shrink), and the entry times along the route heading itself.
        """
        offsets_grid, side_grid, route_k = fan
        headings = np.concatenate([route_heading[:, None] + offsets_grid, previous[:, None]], axis=1)
        offsets = wrap_angle(headings - route_heading[:, None])
        side_of = np.concatenate([np.broadcast_to(side_grid, (len(headings), len(offsets_grid))),
                                  np.sign(offsets[:, -1:])], axis=1)
        entry = np.where(threat[..., None], self.entry_times(own, traffic, headings, choice, axes), np.inf)
        first_entry = entry.min(axis=1)  # (F, H)
        free = first_entry >= self.params.lookahead_s
        side = old.side[:, None]
        allowed = free & ((side == 0) | (side_of == side) | (side_of == 0))
        headway = (allowed & (np.abs(offsets) <= self._progress_limit_rad)).any(axis=1)
        found = allowed[:, :-1].any(axis=1)  # on the grid: the previous command may lie outside it
        allowed = np.where(headway[:, None], allowed, free)
        turn = np.abs(wrap_angle(headings - own.heading_rad[:, None]))
        # Smaller deviation first, then less turning; right of the route on a tie.
        cost = np.where(allowed, np.abs(offsets) + self._turn_weight * turn - 1e-6 * (side_of > 0), np.inf)
        r = np.arange(len(headings))
        k = np.argmin(cost, axis=1)
        keep_previous = allowed[:, -1] & (cost[:, -1] < cost[r, k] + self._settle_rad)
        k = np.where(keep_previous, headings.shape[1] - 1, k)
        k = np.where(allowed.any(axis=1), k, np.argmax(first_entry, axis=1))
        return wrap_angle(headings[r, k]), side_of[r, k].astype(int), found, entry[:, :, route_k]

    def route_entry_times(self, own: OwnshipKinematics, traffic: Traffic, route: RouteTarget,
                          inflation: np.ndarray, axes, straight: np.ndarray | None = None) -> np.ndarray:
        """(E, N) first zone entry flying the route: its heading up to the waypoint, then the next leg.

        Without a next leg, or beyond the lookahead, this is the straight line along the route
        heading. The turn at the waypoint is taken as instant: the zones' margin covers the
        corner that the turn cuts. ``straight`` is the entry along the route heading when the
        caller has it already.
        """
        if straight is None:
            straight = self.entry_times(own, traffic, route.desired_heading_rad[:, None], inflation, axes)[..., 0]
        to_waypoint = route.waypoint_ne_m - own.position_ne_m
        t_turn = np.hypot(to_waypoint[:, 0], to_waypoint[:, 1]) / own.speed_m_s
        turning = np.isfinite(route.next_heading_rad) & (t_turn < self.params.lookahead_s)
        t_turn = np.where(turning, t_turn, np.inf)
        first = np.where(straight < t_turn[:, None], straight, np.inf)
        if turning.any():
            t = np.flatnonzero(turning)
            dt = t_turn[t]
            heading = route.next_heading_rad[t]
            at_turn = OwnshipKinematics(
                route.waypoint_ne_m[t], own.alt_m[t] + own.climb_m_s[t] * dt,
                own.speed_m_s[t, None] * np.stack([np.cos(heading), np.sin(heading)], axis=-1), own.climb_m_s[t],
                heading, own.speed_m_s[t], own.turn_rate_rad_s[t])
            later = traffic.take(t)
            later = Traffic(later.position_ne_m + later.velocity_ne_m_s * dt[:, None, None],
                            later.alt_m + later.climb_m_s * dt[:, None], later.velocity_ne_m_s, later.climb_m_s,
                            later.valid)
            next_leg = self.entry_times(at_turn, later, heading[:, None], inflation[t], _rows_of(axes, t))[..., 0]
            first[t] = np.minimum(first[t], next_leg + dt[:, None])
        return first

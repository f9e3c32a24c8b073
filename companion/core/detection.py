"""Detection: which intruders are threats, and when a candidate path would enter their zones.

Theory of operation
-------------------
This is the half of conflict resolution that looks at traffic; choosing what to
fly is the resolvers' half (:mod:`companion.core.resolvers`). All of it is
vectorised over E ownships (encounters flown in lockstep) and N intruder slots:
traffic arrays are ``(E, N, ...)``, candidate headings ``(E, H)``.

* *Seen*: within ``detection_range_m`` horizontally (:func:`in_detection_range` adds
  the current vertical gate, which is what the paper uses).
* *Threat* (:func:`threats`): seen, not vertically clear over the lookahead (a
  climbing intruder that will cross our level counts), and close enough that the
  ownship, flying anywhere at its speed, could come inside its zone within the
  lookahead (:func:`geometry.closest_reachable_m`). Turns are ignored, so this is a
  superset of the intruders that can block a heading; it keeps 1000 far intruders cheap.
* *Entry times* (:func:`entry_times`): for each candidate heading, the path is the
  rate-limited turn towards it, an arc of radius ``v / omega`` flown as
  ``arc_pieces`` chords (each with the same ends and duration as its piece of arc),
  then the straight line. Each segment is a ray in the intruder's moving frame, the
  ownship moving at ``v_own - v_int``; :func:`geometry.ray_entry_time` solves it in
  the zone frame. The first entry over the segments is the path's entry time.
* *Route entry* (:func:`route_entry_times`): the route's heading up to the next
  waypoint, then the next leg, with the turn at the waypoint taken as instant.

Units: SI throughout (metres, seconds, m/s), angles in radians clockwise from north.
Pure numpy: no I/O, no clocks, deterministic.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from companion.core.geometry import (
    EllipseZones,
    closest_reachable_m,
    ellipse_zones,
    ray_entry_time,
    ray_inside_interval,
    unit_vector,
    vertical_threat,
    wrap_angle,
    zone_distance_sq,
)

if TYPE_CHECKING:  # at run time only duck-typed: the resolvers package imports this module
    from companion.core.resolvers.base import OwnshipKinematics, ResolverParams, RouteTarget, Traffic


def in_range(own: OwnshipKinematics, traffic: Traffic, params: ResolverParams) -> np.ndarray:
    """(E, N) bool: intruders within ``detection_range_m`` horizontally."""
    rel = traffic.position_ne_m - own.position_ne_m[:, None, :]
    return np.einsum("enk,enk->en", rel, rel) <= params.column("detection_range_m")**2


def in_detection_range(own: OwnshipKinematics, traffic: Traffic, params: ResolverParams) -> np.ndarray:
    """(E, N) bool: intruders the sensors see and that are not vertically clear right now."""
    vertical = np.abs(traffic.alt_m - own.alt_m[:, None]) <= params.column("vertical_separation_m")
    return in_range(own, traffic, params) & vertical & traffic.valid


def threats(own: OwnshipKinematics, traffic: Traffic, params: ResolverParams, max_inflation: float = 1.0,
            extra_reach_m: np.ndarray | None = None) -> np.ndarray:
    """(E, N) bool: intruders seen that the ownship could bring inside a zone within the lookahead.

    Wherever it flew at its speed (turns ignored, so this is a superset), could it come within
    the zone's largest semi-axis times ``max_inflation``, the most a caller ever inflates the zones,
    plus ``extra_reach_m`` (E, N) where its zones are larger than that?
    """
    rel = traffic.position_ne_m - own.position_ne_m[:, None, :]
    reach = (params.column("r1_m") + params.column("margin_m")) * max_inflation
    lookahead = params.column("lookahead_s")
    if extra_reach_m is not None:
        reach = reach + extra_reach_m * max_inflation
    near = closest_reachable_m(rel, traffic.velocity_ne_m_s, own.speed_m_s[:, None], lookahead) <= reach
    vertical = vertical_threat(own.alt_m[:, None], traffic.alt_m, params.column("vertical_separation_m"),
                               own.climb_m_s[:, None], traffic.climb_m_s, lookahead)
    return in_range(own, traffic, params) & near & vertical & traffic.valid


def intruder_zones(traffic: Traffic, params: ResolverParams) -> EllipseZones:
    """The (E, N) zones of the traffic (semi-axes ``r1 + margin``, ``r2 + margin``), not inflated."""
    return ellipse_zones(traffic.position_ne_m, traffic.velocity_ne_m_s, params.column("r1_m"), params.column("r2_m"),
                         params.column("margin_m"))


def inside(own: OwnshipKinematics, zones: EllipseZones) -> np.ndarray:
    """(E, N) bool: the ownship is inside (or on) each zone (of those that exist now)."""
    inside = zone_distance_sq(zones, own.position_ne_m[:, None, :]) <= 1.0
    return inside if zones.window_s is None else inside & (zones.window_s[..., 0] <= 0.0)


def entry_times(own: OwnshipKinematics, zones: EllipseZones, headings_rad: np.ndarray, arc_pieces: int) -> np.ndarray:
    """(E, N, H) seconds until each ownship, turning onto each heading of ``headings_rad`` (E, H), enters
    each zone of ``zones`` (E, N); ``inf`` for never.

    The path is ``arc_pieces`` chords of the rate-limited turn, then the straight line: ``S =
    arc_pieces + 1`` segments, each a ray from where the ownship is at the segment's start. This
    is the hot path (arrays are (E, N, S, H)), so the segment starts are built in axis components
    by linearity (ownship now + its offset along the path - the zone's motion, which lies along
    the major axis) instead of as stacked vectors.
    """
    pieces = arc_pieces
    speed = own.speed_m_s[:, None, None]
    piece = wrap_angle(headings_rad - own.heading_rad[:, None])[:, None, :] / pieces  # (E, 1, H) signed
    piece_s = np.abs(piece) / own.turn_rate_rad_s[:, None, None]  # duration of one piece of arc
    half = 0.5 * np.abs(piece)
    # A chord is shorter than its arc by sin(x)/x; flown in the arc's time, it is flown slower.
    chord_speed = speed * np.where(half > 1e-6, np.sin(half) / np.where(half > 1e-6, half, 1.0), 1.0)
    chord = own.heading_rad[:, None, None] + (np.arange(pieces)[None, :, None] + 0.5) * piece  # (E, P, H)
    # Velocity along each segment, north and east apart (contiguous arrays: see EllipseZones.project).
    vn = np.concatenate([chord_speed * np.cos(chord), speed * np.cos(headings_rad)[:, None, :]], axis=1)  # (E, S, H)
    ve = np.concatenate([chord_speed * np.sin(chord), speed * np.sin(headings_rad)[:, None, :]], axis=1)
    vn, ve = vn[:, None], ve[:, None]  # (E, 1, S, H): broadcast over intruders
    piece_s = piece_s[:, None]  # (E, 1, 1, H)
    steps = np.arange(pieces + 1)[None, None, :, None] * piece_s  # segment start times (E, 1, S, H)
    # Where the ownship is at the start of each segment, from where it is now.
    own_n = np.concatenate([np.zeros_like(vn[:, :, :1]), np.cumsum(vn[:, :, :-1], axis=2)], axis=2) * piece_s
    own_e = np.concatenate([np.zeros_like(ve[:, :, :1]), np.cumsum(ve[:, :, :-1], axis=2)], axis=2) * piece_s
    rel_u, rel_w = zones.axis_components(own.position_ne_m[:, None, :] - zones.center_ne_m)  # (E, N)
    off_u, off_w = zones.project(own_n, own_e)  # (E, N, S, H)
    vel_u, vel_w = zones.project(vn, ve)
    zone_speed = zones.speed_m_s[..., None, None]
    # In place: these arrays are ours, and fewer (E, N, S, H) temporaries keep the hot path in cache.
    off_u += rel_u[..., None, None]
    off_u -= zone_speed * steps
    off_w += rel_w[..., None, None]
    vel_u -= zone_speed
    entry = ray_entry_time(zones, (off_u, off_w), (vel_u, vel_w), steps)
    last = np.arange(pieces + 1)[None, None, :, None] == pieces  # the straight line runs on
    within = last | (entry < piece_s)  # a chord only counts for its own duration
    entry = np.where(within, steps + entry, np.inf)
    windowed = zones.windowed()
    if windowed is not None and windowed.any():
        # A zone that exists only for a while: the first moment inside it within both its window
        # and the segment's (being inside when it appears counts: it is ahead, not being left).
        t_in, t_out = ray_inside_interval(zones, (off_u, off_w), (vel_u, vel_w))
        window = zones.windows()[..., None, None, :]
        lo = np.maximum(steps, window[..., 0])
        hi = np.minimum(np.where(last, np.inf, steps + piece_s), window[..., 1])
        first = np.maximum(steps + t_in, lo)
        in_window = np.where(first <= np.minimum(steps + t_out, hi), first, np.inf)
        entry = np.where(windowed[..., None, None], in_window, entry)
    return entry.min(axis=2)


def route_entry_times(own: OwnshipKinematics, zones: EllipseZones, route: RouteTarget, lookahead_s,
                      arc_pieces: int, straight: np.ndarray | None = None) -> np.ndarray:
    """(E, N) seconds to the first zone entry flying the route: its heading up to the waypoint, then the
    next leg (``inf`` for never).

    Without a next leg, or with the waypoint beyond ``lookahead_s``, this is the path along the route
    heading. The turn at the waypoint is taken as instant: the zones' margin covers the corner that
    the turn cuts. ``straight`` is the (E, N) entry along the route heading when the caller has it.
    ``lookahead_s``: one value, or one per row (E,).
    """
    if straight is None:
        straight = entry_times(own, zones, route.desired_heading_rad[:, None], arc_pieces)[..., 0]
    to_waypoint = route.waypoint_ne_m - own.position_ne_m
    t_turn = np.hypot(to_waypoint[:, 0], to_waypoint[:, 1]) / own.speed_m_s
    next_heading = route.next_heading_rad if route.next_heading_rad is not None else np.full(len(t_turn), np.nan)
    turning = np.isfinite(next_heading) & (t_turn < lookahead_s)
    t_turn = np.where(turning, t_turn, np.inf)
    first = np.where(straight < t_turn[:, None], straight, np.inf)
    if turning.any():
        t = np.flatnonzero(turning)
        dt = t_turn[t]
        heading = next_heading[t]
        # The ownship at the waypoint, on the next leg's course; the zones moved on with their intruders.
        own_t = own.take(t)
        at_turn = replace(own_t, position_ne_m=route.waypoint_ne_m[t], alt_m=own_t.alt_m + own_t.climb_m_s * dt,
                          velocity_ne_m_s=own_t.speed_m_s[:, None] * unit_vector(heading), heading_rad=heading)
        next_leg = entry_times(at_turn, zones.take(t).moved(dt), heading[:, None], arc_pieces)[..., 0]
        first[t] = np.minimum(first[t], next_leg + dt[:, None])
    return first

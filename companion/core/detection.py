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
* *In 3D*: the zones of :func:`intruder_zones` reach :func:`half_height_m` above and below their
  intruder (an ellipsoid with ``r3_m``, else the ellipse's cylinder) and climb with it; the ownship
  holds its climb. Being within that height is a time window per zone, the same for every heading,
  so a climbing intruder blocks a path only while the path is level with it.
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
            extra_reach_m: np.ndarray | None = None, level_alt_m: np.ndarray | None = None) -> np.ndarray:
    """(E, N) bool: intruders seen that the ownship could bring inside a zone within the lookahead.

    Wherever it flew at its speed (turns ignored, so this is a superset), could it come within
    the zone's largest semi-axis times ``max_inflation``, the most a caller ever inflates the zones,
    plus ``extra_reach_m`` (E, N) where its zones are larger than that? ``level_alt_m`` (E,): an
    altitude the ownship will fly back to, level (the route's, left by a vertical resolution); an
    intruder within the vertical gate of it counts as well as one within that of the ownship.
    """
    rel = traffic.position_ne_m - own.position_ne_m[:, None, :]
    reach = (params.column("r1_m") + params.column("margin_m")) * max_inflation
    lookahead = params.column("lookahead_s")
    if extra_reach_m is not None:
        reach = reach + extra_reach_m * max_inflation
    near = closest_reachable_m(rel, traffic.velocity_ne_m_s, own.speed_m_s[:, None], lookahead) <= reach
    # The zones' vertical extent: the ellipsoid's, cut at the vertical separation and its margin.
    separation = np.minimum(params.column("r3_m"), half_height_m(params)) * max_inflation
    vertical = vertical_threat(own.alt_m[:, None], traffic.alt_m, separation, own.climb_m_s[:, None],
                               traffic.climb_m_s, lookahead)
    if level_alt_m is not None:
        vertical |= vertical_threat(level_alt_m[:, None], traffic.alt_m, separation, 0.0, traffic.climb_m_s, lookahead)
    return in_range(own, traffic, params) & near & vertical & traffic.valid


def intruder_zones(traffic: Traffic, params: ResolverParams) -> EllipseZones:
    """The (E, N) zones of the traffic, not inflated: ellipsoids of semi-axes ``r1 + margin``, ``r2 + margin``
    and ``r3`` about each intruder, climbing with it, cut at :func:`half_height_m` above and below."""
    zones = ellipse_zones(traffic.position_ne_m, traffic.velocity_ne_m_s, params.column("r1_m"),
                          params.column("r2_m"), params.column("margin_m"))
    return zones.with_vertical(traffic.alt_m, traffic.climb_m_s, params.column("r3_m"), half_height_m(params))


def half_height_m(params: ResolverParams):
    """How far the zones reach above and below their intruders: ``vertical_separation_m`` and the margin
    (the margin is a clearance the resolver aims for vertically as well as horizontally)."""
    return params.column("vertical_separation_m") + params.column("margin_m")


def inside(own: OwnshipKinematics, zones: EllipseZones) -> np.ndarray:
    """(E, N) bool: the ownship is inside (or on) each zone (of those that exist now)."""
    inside = zone_distance_sq(zones, own.position_ne_m[:, None, :], own.alt_m[:, None]) <= 1.0  # slab included
    return inside if zones.window_s is None else inside & (zones.window_s[..., 0] <= 0.0)


def entry_times(own: OwnshipKinematics, zones: EllipseZones, headings_rad: np.ndarray, arc_pieces: int,
                mask: np.ndarray | None = None) -> np.ndarray:
    """(E, N, H) seconds until each ownship, turning onto each heading of ``headings_rad`` (E, H), enters
    each zone of ``zones`` (E, N); ``inf`` for never.

    The path is ``arc_pieces`` chords of the rate-limited turn, then the straight line: ``S =
    arc_pieces + 1`` segments, each a ray from where the ownship is at the segment's start.
    ``mask`` (E, N) bool: only those zones are looked at, the others are ``inf`` (the resolver
    asks for its threats, a fraction of the slots). Each element is computed alike either way.
    """
    path = _own_path(own, headings_rad, arc_pieces)
    if mask is None or mask.all():
        return _zone_entry(zones, own, path)
    # Only the masked (row, slot) pairs, as one flat batch of zones (Z = (pairs,)).
    e, n = np.nonzero(mask)
    entry = np.full(mask.shape + headings_rad.shape[-1:], np.inf)
    entry[e, n] = _zone_entry(zones.at((e, n)), own, path, e)
    return entry


def _own_path(own: OwnshipKinematics, headings_rad: np.ndarray, pieces: int) -> tuple[np.ndarray, ...]:
    """The ownship's side of :func:`entry_times`, per row and heading: for each segment its north and east
    velocity, its start time, and the ownship's north and east offset from now then, (E, S, H); and one piece's
    duration (E, 1, H)."""
    shape = (len(headings_rad), pieces + 1, headings_rad.shape[1])
    speed = own.speed_m_s[:, None, None]
    piece = wrap_angle(headings_rad - own.heading_rad[:, None])[:, None, :] / pieces  # (E, 1, H) signed
    turn = np.abs(piece)
    piece_s = turn / own.turn_rate_rad_s[:, None, None]  # duration of one piece of arc
    half = 0.5 * turn
    # A chord is shorter than its arc by sin(x)/x; flown in the arc's time, it is flown slower.
    curved = half > 1e-6
    chord_speed = speed * np.where(curved, np.sin(half) / np.where(curved, half, 1.0), 1.0)
    chord = own.heading_rad[:, None, None] + (np.arange(pieces)[None, :, None] + 0.5) * piece  # (E, P, H)
    # Velocity along each segment, north and east apart (contiguous arrays: see EllipseZones.project),
    # written in place rather than concatenated.
    vn, ve, own_n, own_e = (np.empty(shape) for _ in range(4))
    for velocity, component in ((vn, np.cos), (ve, np.sin)):
        chords = velocity[:, :-1]
        component(chord, out=chords)
        chords *= chord_speed
        np.multiply(speed, component(headings_rad)[:, None, :], out=velocity[:, -1:])
    steps = np.arange(pieces + 1)[None, :, None] * piece_s  # segment start times
    # Where the ownship is at the start of each segment, from where it is now: the running sum of the
    # segments before it (as np.cumsum adds, which is slow along a middle axis), times their duration.
    for offset, velocity in ((own_n, vn), (own_e, ve)):
        offset[:, 0] = 0.0
        offset[:, 1] = velocity[:, 0]
        for k in range(2, pieces + 1):
            np.add(offset[:, k - 1], velocity[:, k - 1], out=offset[:, k])
        offset *= piece_s
    return vn, ve, steps, own_n, own_e, piece_s


def _zone_entry(zones: EllipseZones, own: OwnshipKinematics, path: tuple[np.ndarray, ...],
                rows: np.ndarray | None = None) -> np.ndarray:
    """The zones' side of :func:`entry_times`: the first entry over the segments into each zone, Z + (H,).

    The ownship ``own`` and ``path`` (:func:`_own_path`) are per row; ``rows`` is each zone's row,
    Z = (pairs,); None: Z = (E, N), the zones of every row. Vertically the ownship holds its climb
    (the turns are horizontal).

    This is the hot path (arrays Z + (S, H)), so the segment starts are built in axis components
    by linearity (ownship now + its offset along the path - the zone's motion, which lies along
    the major axis) instead of as stacked vectors.
    """
    def of_zones(a):  # a row's array for each of its zones, gathered where used: fewer live temporaries
        return a[:, None] if rows is None else a[rows]

    vn, ve, steps, own_n, own_e, piece_s = path
    pieces = vn.shape[-2] - 1
    rel_u, rel_w = zones.axis_components(of_zones(own.position_ne_m) - zones.center_ne_m)  # Z
    off_u, off_w = zones.project(of_zones(own_n), of_zones(own_e))  # Z + (S, H)
    vel_u, vel_w = zones.project(of_zones(vn), of_zones(ve))
    steps, piece_s = of_zones(steps), of_zones(piece_s)
    zone_speed = zones.speed_m_s[..., None, None]
    # In place: these arrays are ours, and fewer Z + (S, H) temporaries keep the hot path in cache.
    off_u += rel_u[..., None, None]
    off_u -= zone_speed * steps
    off_w += rel_w[..., None, None]
    vel_u -= zone_speed
    now_z = zones.vertical_components(of_zones(own.alt_m), of_zones(own.climb_m_s))
    vertical = None
    if now_z is not None and zones.ellipsoidal:  # the height above each zone's centre at each segment's start
        rel_z, climb_z = now_z[0][..., None, None], now_z[1][..., None, None]
        vertical = (rel_z + climb_z * steps, climb_z)
    last = np.arange(pieces + 1)[:, None] == pieces  # (S, 1): the straight line runs on
    ends = np.where(last, np.inf, steps + piece_s)
    # When each zone exists: its window (a piece of a turn), within which the ownship is inside its
    # slab (the vertical separation above and below a climbing or descending intruder).
    windows = zones.windows_at(now_z)
    if windows is None:
        return _plain_entry(zones, (off_u, off_w), (vel_u, vel_w), vertical, steps, piece_s, last).min(axis=-2)
    # A zone that never exists is never entered; one that exists for a while takes the windowed rule.
    never = windows[..., 0] > windows[..., 1]
    windowed = ~never & ((windows[..., 0] > 0.0) | (windows[..., 1] < np.inf))
    if windowed.any():
        # Every zone by the windowed rule (for one that always exists it is the plain rule): one pass.
        return _windowed_entry(zones, (off_u, off_w), (vel_u, vel_w), vertical, windows, steps, ends).min(axis=-2)
    entry = _plain_entry(zones, (off_u, off_w), (vel_u, vel_w), vertical, steps, piece_s, last)
    entry[never] = np.inf
    return entry.min(axis=-2)


def _plain_entry(zones: EllipseZones, start_uw_m, velocity_uw_m_s, vertical_m, steps: np.ndarray,
                 piece_s: np.ndarray, last: np.ndarray) -> np.ndarray:
    """Entry times (Z + (S, H)) into zones that always exist, along each segment from ``steps``: a chord
    (of duration ``piece_s``) only for its own duration, the ``last`` segment for ever."""
    entry = ray_entry_time(zones, start_uw_m, velocity_uw_m_s, steps, vertical_m)
    within = last | (entry < piece_s)
    entry += steps
    np.copyto(entry, np.inf, where=~within)
    return entry


def _windowed_entry(zones: EllipseZones, start_uw_m, velocity_uw_m_s, vertical_m, windows: np.ndarray,
                    steps: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Entry times (Z + (S, H)) into zones that exist only within ``windows`` (Z + (2,), seconds from now),
    along segments from ``steps`` to ``ends``: the first moment inside a zone within both. Being inside
    when the zone appears counts (it is ahead of us); being inside and moving out when it already
    exists does not (the escape is not blocked, as in :func:`ray_entry_time`)."""
    t_in, t_out = ray_inside_interval(zones, start_uw_m, velocity_uw_m_s, vertical_m, steps)
    window = windows[..., None, None, :]
    lo = np.maximum(steps, window[..., 0])
    hi = np.minimum(ends, window[..., 1])
    first = np.maximum(steps + t_in, lo)
    with np.errstate(invalid="ignore"):  # inf - inf where never inside: not leaving
        leaving = (t_in <= 0.0) & (t_in + t_out <= 0.0) & (window[..., 0] <= steps)
    return np.where((first <= np.minimum(steps + t_out, hi)) & ~leaving, first, np.inf)


def route_entry_times(own: OwnshipKinematics, zones: EllipseZones, route: RouteTarget, lookahead_s,
                      arc_pieces: int, straight: np.ndarray | None = None, mask: np.ndarray | None = None) -> np.ndarray:
    """(E, N) seconds to the first zone entry flying the route: its heading up to the waypoint, then the
    next leg, or, where the waypoint is the route's last, held there (``inf`` for never).

    With the waypoint beyond ``lookahead_s``, this is the path along the route heading. The turn at the
    waypoint is taken as instant: the zones' margin covers the corner that the turn cuts. After the last
    waypoint the route says nothing of where the ownship goes: it is taken to stay there (a copter
    holds, a plane loiters about it), not to fly on along the leg, which would meet traffic the route
    never does. ``straight`` is the (E, N) entry along the route heading when the caller has it.
    ``lookahead_s``: one value, or one per row (E,). ``mask``: as for :func:`entry_times` (``straight``
    is then ``inf`` outside it too).
    """
    if straight is None:
        straight = entry_times(own, zones, route.desired_heading_rad[:, None], arc_pieces, mask)[..., 0]
    to_waypoint = route.waypoint_ne_m - own.position_ne_m
    t_turn = np.hypot(to_waypoint[:, 0], to_waypoint[:, 1]) / own.speed_m_s
    next_heading = route.next_heading_rad if route.next_heading_rad is not None else np.full(len(t_turn), np.nan)
    ends = t_turn < lookahead_s
    t_turn = np.where(ends, t_turn, np.inf)
    first = np.where(straight < t_turn[:, None], straight, np.inf)
    if ends.any():
        t = np.flatnonzero(ends)
        dt = t_turn[t]
        last = ~np.isfinite(next_heading[t])
        own_t = own.take(t)
        heading = np.where(last, own_t.heading_rad, next_heading[t])
        # The ownship at the waypoint, on the next leg's course (or still, level, at the last); the zones
        # moved on with their intruders.
        speed = np.where(last, 0.0, own_t.speed_m_s)
        at_turn = replace(own_t, position_ne_m=route.waypoint_ne_m[t], alt_m=own_t.alt_m + own_t.climb_m_s * dt,
                          velocity_ne_m_s=speed[:, None] * unit_vector(heading), heading_rad=heading,
                          speed_m_s=speed, climb_m_s=np.where(last, 0.0, own_t.climb_m_s))
        next_leg = entry_times(at_turn, zones.take(t).moved(dt), heading[:, None], arc_pieces,
                               None if mask is None else mask[t])[..., 0]
        first[t] = np.minimum(first[t], next_leg + dt[:, None])
    return first

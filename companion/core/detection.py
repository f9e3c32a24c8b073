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
  lookahead (:func:`kernels.closest_reachable`). Turns are ignored, so this is a
  superset of the intruders that can block a heading; it keeps 1000 far intruders cheap.
* *Entry times* (:func:`entry_times`): for each candidate heading, the path is the
  rate-limited turn towards it, an arc of radius ``v / omega`` flown as
  ``arc_pieces`` chords (each with the same ends and duration as its piece of arc),
  then the straight line. Each segment is a ray in the intruder's moving frame, the
  ownship moving at ``v_own - v_int``, solved in the zone frame (:mod:`companion.core.kernels`, one
  compiled loop over zones, headings and segments). The first entry over the segments is the path's
  entry time.
* *In 3D*: the zones of :func:`intruder_zones` reach :func:`half_height_m` above and below their
  intruder (an ellipsoid with ``r3_m``, else the ellipse's cylinder) and climb with it; the ownship
  holds its climb. Being within that height is a time window per zone, the same for every heading,
  so a climbing intruder blocks a path only while the path is level with it.
* *Route entry* (:func:`route_entry_times`): the route's heading up to the next
  waypoint, then the next leg, with the turn at the waypoint taken as instant.

Units: SI throughout (metres, seconds, m/s), angles in radians clockwise from north.
numpy, and the compiled loops of :mod:`companion.core.kernels`: no I/O, no clocks, deterministic.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from companion.core import compiled
from companion.core.geometry import (
    EllipseZones,
    ellipse_zones,
    unit_vector,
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


def _floats(*values) -> list[np.ndarray]:
    """``values`` as float arrays (no copy when they are): the compiled loops take float64 only."""
    return [np.asarray(v, dtype=float) for v in values]


def threats(own: OwnshipKinematics, traffic: Traffic, params: ResolverParams, max_inflation: float = 1.0,
            extra_reach_m: np.ndarray | None = None, level_alt_m: np.ndarray | None = None) -> np.ndarray:
    """(E, N) bool: intruders seen that the ownship could bring inside a zone within the lookahead.

    Wherever it flew at its speed (turns ignored, so this is a superset), could it come within
    the zone's largest semi-axis times ``max_inflation``, the most a caller ever inflates the zones,
    plus ``extra_reach_m`` (E, N) where its zones are larger than that? ``level_alt_m`` (E,): an
    altitude the ownship will fly back to, level (the route's, left by a vertical resolution); an
    intruder within the vertical gate of it counts as well as one within that of the ownship.
    """
    rows = len(own.alt_m)

    def per_row(value):  # a setting as one value per row (np.full for a shared one: cheaper than broadcast_to)
        value = np.asarray(value, dtype=float)
        return np.full(rows, value) if value.ndim == 0 else value.reshape(rows)
    settings = [per_row(getattr(params, name)) for name in ("r1_m", "margin_m", "lookahead_s", "detection_range_m",
                                                             "r3_m")]
    level, extra = level_alt_m is not None, extra_reach_m is not None
    # (what is passed in place of what is not given is never read)
    extra_m = np.broadcast_to(np.asarray(extra_reach_m if extra else traffic.alt_m, dtype=float), traffic.alt_m.shape)
    return compiled().threat_mask(
        *_floats(own.position_ne_m, own.alt_m, own.climb_m_s, own.speed_m_s, level_alt_m if level else own.alt_m),
        level, *_floats(traffic.position_ne_m, traffic.velocity_ne_m_s, traffic.alt_m, traffic.climb_m_s),
        np.asarray(traffic.valid, dtype=bool), *settings, per_row(half_height_m(params)), float(max_inflation),
        extra_m, extra)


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
    shape = zones.semi_major_m.shape
    if mask is None:
        mask = np.ones(shape, bool)
    e, n = np.nonzero(mask)
    entry = np.full(mask.shape + headings_rad.shape[-1:], np.inf)
    entry[e, n] = _zone_entry(zones, own, path, e, n)
    return entry


def _own_path(own: OwnshipKinematics, headings_rad: np.ndarray, pieces: int) -> tuple[np.ndarray, ...]:
    """The ownship's side of :func:`entry_times`, per row and heading (:func:`kernels.candidate_paths`): for each
    segment its north and east velocity, its start time, and the ownship's north and east offset from now
    then, (E, S, H); and one piece's duration (E, H)."""
    return compiled().candidate_paths(*_floats(headings_rad, own.heading_rad, own.speed_m_s, own.turn_rate_rad_s),
                                   pieces)


def _zone_entry(zones: EllipseZones, own: OwnshipKinematics, path: tuple[np.ndarray, ...], rows: np.ndarray,
                slots: np.ndarray) -> np.ndarray:
    """The zones' side of :func:`entry_times`: the first entry over the segments into the (E, N) zones at
    (``rows``, ``slots``), (pairs, H) (:func:`kernels.entry_times_of_zones`, which says when a zone exists:
    within its window, while the ownship is within its slab).

    The ownship ``own`` and ``path`` (:func:`_own_path`) are per row. Vertically the ownship holds its
    climb (the turns are horizontal).
    """
    shape = zones.semi_major_m.shape
    vertical = zones.vertical
    none = np.zeros((1,) * len(shape))  # in place of what the zones do not have (never read)

    def full(values):  # a zone value, broadcast to (E, N) without a copy
        values = np.asarray(values, dtype=float)
        return values if values.shape == shape else np.broadcast_to(values, shape)
    growth, window = zones.growth_per_s, zones.window_s
    alt, climb, semi, half = (none,) * 4 if vertical is None else (full(v) for v in vertical)
    return compiled().entry_times_of_zones(
        rows, slots, *_floats(own.position_ne_m, own.alt_m, own.climb_m_s, zones.center_ne_m, zones.axis_along_ne),
        full(zones.semi_major_m), full(zones.semi_minor_m), full(zones.speed_m_s),
        none if growth is None else full(growth), growth is not None,
        none[..., None] if window is None else np.asarray(window, dtype=float), window is not None,
        alt, climb, semi, half, vertical is not None, *path)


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

"""The compiled loops of detection: reachability, candidate paths and the ray-zone arithmetic.

Theory of operation
-------------------
In a zone's frame (its ellipse mapped to the unit disc, or its ellipsoid to the unit sphere) a
point ``p + v t`` is inside while ``|p + v t|^2 <= 1``: a quadratic ``a t^2 + 2 half_b t + c``
(:func:`quadratic`). A zone growing by ``g`` per second from ``start_s`` is the disc of radius
``s0 + g t``, ``s0 = 1 + g start_s``: still a quadratic. Two questions are asked of it:
:func:`entry_time` (the first time in, 0 when already in and not leaving, ``inf`` for never) and
:func:`inside_interval` (from when to when the point is in). A threat is an intruder the ownship
could reach (:func:`closest_reachable`) while level with it (:func:`vertically_close`).

The scalar functions are the one implementation of each formula. The loops run them over what the
resolver asks about: :func:`threat_mask` over (ownship, intruder) pairs, :func:`candidate_paths`
over (ownship, heading), :func:`entry_times_of_zones` over (zone, heading, path segment) in one
pass (numpy spent most of its time there on temporaries of that size). ``geometry`` runs the scalar
functions elementwise over arrays for its public functions (``ray_entry_time`` and the others).

Why compiled code, and why Numba: a decision at N = 1000 was dominated by numpy's (zones, segments,
headings) temporaries, and evaluation by numpy's per-call cost on small arrays; loops over scalars
avoid both. Numba is well kept, installs from PyPI as wheels (x86_64 and aarch64 Linux: a Raspberry
Pi 4/5 on a 64-bit OS, a Jetson), needs no compiler on the target, and keeps the code in Python. The
loops are compiled when this module is first imported (eagerly, for explicit signatures, so never in
flight) and cached on disk (next to this file, else in ``NUMBA_CACHE_DIR``), so later imports only load
them. Arithmetic is IEEE as written (no fast-math): the results are those of the numpy expressions
they replaced, bit for bit.

Units: metres, seconds, m/s, radians. Pure: no I/O (but Numba's cache), no clocks.
"""

from __future__ import annotations

import math
from typing import Literal

import numba
import numpy as np
from numba import types

_scalar = numba.njit(cache=True, error_model="numpy", inline="always")


def _array(dtype, ndim: int, layout: Literal["C", "A"] = "A"):
    """An argument type: read-only (so views, broadcast ones included, pass without a copy)."""
    return types.Array(dtype, ndim, layout, readonly=True)


F1, F2, F3 = (_array(types.float64, n) for n in (1, 2, 3))
I1, B2 = _array(types.int64, 1), _array(types.boolean, 2)
#: What the loops return: new arrays.
OUT_F1, OUT_F2, OUT_F3 = types.float64[::1], types.float64[:, ::1], types.float64[:, :, ::1]
OUT_B1, OUT_B2 = types.boolean[::1], types.boolean[:, ::1]


def _loop(signature):
    """A loop over arrays, compiled now for one signature (never later, in flight)."""
    return numba.njit(signature, cache=True, error_model="numpy", nogil=True)


#: Below this ``a`` (zone-frame speed squared, 1/s^2) a point is taken as still relative to the zone.
STILL = 1e-18
TWO_PI = 2.0 * math.pi


@_scalar
def closest_reachable(rel_n_m, rel_e_m, vel_n_m_s, vel_e_m_s, own_speed_m_s, horizon_s):
    """How close (m) an ownship flying anywhere at ``own_speed_m_s`` can come within ``horizon_s`` to an
    intruder at ``rel`` from it moving at ``vel``: ``min over t in [0, T] of |r0 + v t| - w t``.

    The function of t is convex (a norm minus a line): its minimum is at the stationary point clamped
    to the interval, ``(B + C t)^2 = w^2 |r0 + v t|^2`` with ``B = r0.v``, ``C = |v|^2``."""
    a = rel_n_m * rel_n_m + rel_e_m * rel_e_m
    b = rel_n_m * vel_n_m_s + rel_e_m * vel_e_m_s
    c = vel_n_m_s * vel_n_m_s + vel_e_m_s * vel_e_m_s
    w = own_speed_m_s
    spread = c - w * w
    if spread > 0.0:  # otherwise the distance can shrink at least as fast as it grows: t = T
        u = w * math.sqrt(max(a * c - b * b, 0.0) / spread)
        t = (u - b) / (c if c > 0.0 else 1.0)
    else:
        t = horizon_s
    t = min(max(t, 0.0), horizon_s)
    return math.sqrt(max(a + 2.0 * b * t + c * t * t, 0.0)) - w * t


@_scalar
def vertically_close(own_alt_m, intruder_alt_m, separation_m, own_climb_m_s, intruder_climb_m_s, horizon_s):
    """Whether an intruder comes within ``separation_m`` vertically in [0, horizon_s] (linear in time: the
    closest is an end point, or zero where the sign changes)."""
    dz = intruder_alt_m - own_alt_m
    dz_end = dz + (intruder_climb_m_s - own_climb_m_s) * horizon_s
    closest = 0.0 if dz * dz_end <= 0.0 else min(abs(dz), abs(dz_end))
    return closest <= separation_m


@_scalar
def slab_interval(height_m, rate_m_s, half_height_m):
    """``(t_in, t_out)``: when a height ``height_m`` changing at ``rate_m_s`` lies within ``half_height_m``
    of zero (``-inf``/``inf`` for always; ``(inf, -inf)`` for never)."""
    if rate_m_s != 0.0:
        t_low = (-half_height_m - height_m) / rate_m_s
        t_high = (half_height_m - height_m) / rate_m_s
        return min(t_low, t_high), max(t_low, t_high)
    if abs(height_m) <= half_height_m:
        return -math.inf, math.inf
    return math.inf, -math.inf


@_scalar
def quadratic(start_u_m, start_w_m, vel_u_m_s, vel_w_m_s, inv_a, inv_b, height_m, climb_m_s, inv_c, growth_per_s,
              start_s, grows):
    """``(a, half_b, c)`` of ``|p + v t|^2 - (s0 + g t)^2``: the point at ``start`` (along, across the zone's
    axes, and ``height_m`` above its centre) moving at ``vel`` relative to the zone of inverse semi-axes
    ``inv_a``, ``inv_b``, ``inv_c`` (0: no vertical term), growing by ``growth_per_s`` from ``start_s`` when
    ``grows`` (without growth ``s0 = 1``, ``g = 0``)."""
    pu, pw = start_u_m * inv_a, start_w_m * inv_b
    vu, vw = vel_u_m_s * inv_a, vel_w_m_s * inv_b
    half_b = pu * vu + pw * vw
    a = vu * vu + vw * vw
    c = pu * pu + pw * pw - 1.0
    if inv_c != 0.0:
        pz, vz = height_m * inv_c, climb_m_s * inv_c
        half_b += pz * vz
        a += vz * vz
        c += pz * pz
    if grows:
        s0 = 1.0 + growth_per_s * start_s
        a -= growth_per_s * growth_per_s
        half_b -= s0 * growth_per_s
        c += 1.0
        c -= s0 * s0
    return a, half_b, c


@_scalar
def entry_time(a, half_b, c, grows):
    """Seconds until the point of :func:`quadratic` enters the zone: 0 if inside and not leaving (a point
    inside and moving outward is escaping: ``inf``), ``inf`` for never. A zone that grows faster than the
    point moves relative to it (``a < 0``) reaches it whatever its heading."""
    disc = half_b * half_b - a * c
    approaching = half_b < 0.0
    if c > 0.0:
        reaches = (approaching and a > 0.0) or (grows and a < 0.0)
        if disc > 0.0 and reaches:
            return (-half_b - math.sqrt(disc)) / a
        if grows and a == 0.0 and approaching:  # a zone growing as fast as the point recedes: linear
            return -c / (2.0 * half_b)
        return math.inf
    if c <= 0.0 and approaching:
        return 0.0
    return math.inf


@_scalar
def inside_interval(a, half_b, c, grows):
    """``(t_in, t_out)``: when the point of :func:`quadratic` is inside (``t_in`` negative when it starts
    inside); ``(inf, -inf)`` for never. A zone outgrowing the point keeps it: ``t_out = inf``."""
    disc = half_b * half_b - a * c
    moving = a > STILL
    if grows and c > 0.0:
        if a < -STILL:  # outgrowing it: a c < 0, two real roots, one positive
            return (-half_b - math.sqrt(disc)) / a, math.inf
        if not moving and half_b < 0.0:
            return -c / (2.0 * half_b), math.inf
    if moving and disc >= 0.0:
        root = math.sqrt(disc)
        return (-half_b - root) / a, (-half_b + root) / a
    if not moving and c <= 0.0:
        return -math.inf, math.inf
    return math.inf, -math.inf


# Elementwise, over equal-length flat arrays (geometry's public functions broadcast their arguments).

@_loop(OUT_F1(F1, F1, F1, F1, F1, F1))
def closest_reachable_of_elements(rel_n_m, rel_e_m, vel_n_m_s, vel_e_m_s, own_speed_m_s, horizon_s):
    out = np.empty(rel_n_m.shape[0])
    for i in range(out.shape[0]):
        out[i] = closest_reachable(rel_n_m[i], rel_e_m[i], vel_n_m_s[i], vel_e_m_s[i], own_speed_m_s[i], horizon_s[i])
    return out


@_loop(OUT_B1(F1, F1, F1, F1, F1, F1))
def vertically_close_of_elements(own_alt_m, intruder_alt_m, separation_m, own_climb_m_s, intruder_climb_m_s,
                                 horizon_s):
    out = np.empty(own_alt_m.shape[0], np.bool_)
    for i in range(out.shape[0]):
        out[i] = vertically_close(own_alt_m[i], intruder_alt_m[i], separation_m[i], own_climb_m_s[i],
                                  intruder_climb_m_s[i], horizon_s[i])
    return out


@_loop(OUT_F1(F1, F1, F1, F1, F1, F1, F1, F1, F1, F1, F1, types.boolean))
def entry_time_of_elements(start_u_m, start_w_m, vel_u_m_s, vel_w_m_s, inv_a, inv_b, height_m, climb_m_s, inv_c,
                           growth_per_s, start_s, grows):
    out = np.empty(start_u_m.shape[0])
    for i in range(out.shape[0]):
        a, half_b, c = quadratic(start_u_m[i], start_w_m[i], vel_u_m_s[i], vel_w_m_s[i], inv_a[i], inv_b[i],
                                 height_m[i], climb_m_s[i], inv_c[i], growth_per_s[i], start_s[i], grows)
        out[i] = entry_time(a, half_b, c, grows)
    return out


@_loop(OUT_F2(F1, F1, F1, F1, F1, F1, F1, F1, F1, F1, F1, types.boolean))
def inside_interval_of_elements(start_u_m, start_w_m, vel_u_m_s, vel_w_m_s, inv_a, inv_b, height_m, climb_m_s, inv_c,
                                growth_per_s, start_s, grows):
    out = np.empty((start_u_m.shape[0], 2))
    for i in range(out.shape[0]):
        a, half_b, c = quadratic(start_u_m[i], start_w_m[i], vel_u_m_s[i], vel_w_m_s[i], inv_a[i], inv_b[i],
                                 height_m[i], climb_m_s[i], inv_c[i], growth_per_s[i], start_s[i], grows)
        out[i, 0], out[i, 1] = inside_interval(a, half_b, c, grows)
    return out


# What the resolver asks about, in one pass each.

@_loop(OUT_B2(F2, F1, F1, F1, F1, types.boolean, F3, F3, F2, F2, B2, F1, F1, F1, F1, F1, F1,
                                     types.float64, F2, types.boolean))
def threat_mask(own_ne_m, own_alt_m, own_climb_m_s, own_speed_m_s, level_alt_m, has_level, intruder_ne_m,
                intruder_vel_ne_m_s, intruder_alt_m, intruder_climb_m_s, valid, r1_m, margin_m, lookahead_s,
                detection_range_m, r3_m, half_height_m, max_inflation, extra_reach_m, has_extra):
    """(E, N): the intruders seen (within ``detection_range_m``, valid) that the ownship, flying anywhere at
    its speed, could bring within the zone's reach (``(r1 + margin) * max_inflation``, plus ``extra_reach_m``
    times it) within the look-ahead, while within ``min(r3, half_height) * max_inflation`` of them vertically
    (or of ``level_alt_m``, held level, where ``has_level``). Settings are per row (E,)."""
    rows, slots = intruder_alt_m.shape
    out = np.empty((rows, slots), np.bool_)
    for r in range(rows):
        base_reach = (r1_m[r] + margin_m[r]) * max_inflation
        horizon = lookahead_s[r]
        separation = min(r3_m[r], half_height_m[r]) * max_inflation
        for n in range(slots):
            rel_n, rel_e = intruder_ne_m[r, n, 0] - own_ne_m[r, 0], intruder_ne_m[r, n, 1] - own_ne_m[r, 1]
            seen = valid[r, n] and rel_n * rel_n + rel_e * rel_e <= detection_range_m[r] ** 2
            reach = base_reach + extra_reach_m[r, n] * max_inflation if has_extra else base_reach
            near = closest_reachable(rel_n, rel_e, intruder_vel_ne_m_s[r, n, 0], intruder_vel_ne_m_s[r, n, 1],
                                     own_speed_m_s[r], horizon) <= reach
            vertical = vertically_close(own_alt_m[r], intruder_alt_m[r, n], separation, own_climb_m_s[r],
                                        intruder_climb_m_s[r, n], horizon)
            if has_level and not vertical:
                vertical = vertically_close(level_alt_m[r], intruder_alt_m[r, n], separation, 0.0,
                                            intruder_climb_m_s[r, n], horizon)
            out[r, n] = seen and near and vertical
    return out


@_loop(types.Tuple((OUT_F3,) * 5 + (OUT_F2,))(
    F2, F1, F1, F1, types.int64))
def candidate_paths(headings_rad, own_heading_rad, speed_m_s, turn_rate_rad_s, pieces):
    """Each row's paths onto each of its H candidate headings (rows, H): the rate-limited turn from
    ``own_heading_rad`` as ``pieces`` chords (each with its arc's ends and duration, so flown slower by
    sin(x)/x), then the straight line at ``speed_m_s``.

    Returns, (rows, S = pieces + 1, H) each, every segment's north and east velocity, start time and
    the ownship's north and east offset from now at that start; and one piece's duration (rows, H)."""
    rows, headings = headings_rad.shape
    shape = (rows, pieces + 1, headings)
    vel_n, vel_e, start_s = np.empty(shape), np.empty(shape), np.empty(shape)
    off_n, off_e, piece_s = np.empty(shape), np.empty(shape), np.empty((rows, headings))
    for r in range(rows):
        speed, heading = speed_m_s[r], own_heading_rad[r]
        for h in range(headings):
            # The signed turn of one piece, the wrapped offset (as geometry.wrap_angle) over the pieces.
            piece = ((headings_rad[r, h] - heading + math.pi) % TWO_PI - math.pi) / pieces
            turn = abs(piece)
            duration = turn / turn_rate_rad_s[r]
            half = 0.5 * turn
            chord_speed = speed * (math.sin(half) / half if half > 1e-6 else 1.0)
            piece_s[r, h] = duration
            north = east = 0.0
            for k in range(pieces + 1):
                start_s[r, k, h] = k * duration
                off_n[r, k, h], off_e[r, k, h] = north * duration, east * duration
                if k < pieces:
                    chord = heading + (k + 0.5) * piece
                    vn, ve = math.cos(chord) * chord_speed, math.sin(chord) * chord_speed
                else:
                    vn, ve = speed * math.cos(headings_rad[r, h]), speed * math.sin(headings_rad[r, h])
                vel_n[r, k, h], vel_e[r, k, h] = vn, ve
                north += vn
                east += ve
    return vel_n, vel_e, start_s, off_n, off_e, piece_s


@_loop(OUT_F2(
    I1, I1, F2, F1, F1, F3, F3, F2, F2, F2, F2, types.boolean, F3, types.boolean, F2, F2, F2, F2,
    types.boolean, F3, F3, F3, F3, F3, F2))
def entry_times_of_zones(row, slot, own_ne_m, own_alt_m, own_climb_m_s, center_ne_m, axis_ne, semi_major_m,
                         semi_minor_m, speed_m_s, growth_per_s, grows, window_s, has_window, zone_alt_m,
                         zone_climb_m_s, semi_vertical_m, half_height_m, vertical, vel_n_m_s, vel_e_m_s, start_s,
                         off_n_m, off_e_m, piece_s):
    """(pairs, H): for each zone ``(row[i], slot[i])`` of the (E, N) zones, the first time its row's ownship,
    flying each of its H candidate paths (:func:`candidate_paths`), enters it; ``inf`` for never.

    A row's ownship is at ``own_ne_m``, ``own_alt_m``, climbing at ``own_climb_m_s``. A zone is its centre,
    unit major axis (along which it moves at ``speed_m_s``), semi-axes, growth (where ``grows``), the time
    it exists (``window_s``, where ``has_window``) and, where ``vertical``, its centre's altitude and climb,
    vertical semi-axis (``inf``: a cylinder) and the slab it is cut to (``half_height_m`` about its centre).

    A zone exists within its window and while the ownship, holding its climb, is within its slab. When
    some zone exists only for a while, every zone takes the windowed rule (the first moment inside it
    while it exists; being inside and leaving one that exists is escaping); otherwise the plain one
    (:func:`entry_time`), and a zone that never exists is never entered.
    """
    pairs, segments, headings = row.shape[0], vel_n_m_s.shape[1], vel_n_m_s.shape[2]
    # When each zone exists, and whether any exists only for a while.
    existence = np.empty((pairs, 2))
    windowed = False
    for i in range(pairs):
        r, n = row[i], slot[i]
        opens, closes = (window_s[r, n, 0], window_s[r, n, 1]) if has_window else (0.0, math.inf)
        if vertical:
            t_in, t_out = slab_interval(own_alt_m[r] - zone_alt_m[r, n], own_climb_m_s[r] - zone_climb_m_s[r, n],
                                        half_height_m[r, n])
            opens, closes = max(opens, t_in), min(closes, t_out)
        existence[i, 0], existence[i, 1] = opens, closes
        windowed |= opens <= closes and (opens > 0.0 or closes < math.inf)
    out = np.empty((pairs, headings))
    for i in range(pairs):
        r, n = row[i], slot[i]
        opens, closes = existence[i, 0], existence[i, 1]
        if not windowed and opens > closes:
            out[i, :] = math.inf
            continue
        ux, uy, speed = axis_ne[r, n, 0], axis_ne[r, n, 1], speed_m_s[r, n]
        inv_a, inv_b = 1.0 / semi_major_m[r, n], 1.0 / semi_minor_m[r, n]
        growth = growth_per_s[r, n] if grows else 0.0
        inv_c, height, climb = 0.0, 0.0, 0.0
        if vertical:
            inv_c = 1.0 / semi_vertical_m[r, n]
            height, climb = own_alt_m[r] - zone_alt_m[r, n], own_climb_m_s[r] - zone_climb_m_s[r, n]
        dn, de = own_ne_m[r, 0] - center_ne_m[r, n, 0], own_ne_m[r, 1] - center_ne_m[r, n, 1]
        rel_u, rel_w = dn * ux + de * uy, de * ux - dn * uy
        for h in range(headings):
            piece = piece_s[r, h]
            first = math.inf
            for s in range(segments):
                t0 = start_s[r, s, h]
                north, east = off_n_m[r, s, h], off_e_m[r, s, h]
                vn, ve = vel_n_m_s[r, s, h], vel_e_m_s[r, s, h]
                a, half_b, c = quadratic(north * ux + east * uy + rel_u - speed * t0, east * ux - north * uy + rel_w,
                                         vn * ux + ve * uy - speed, ve * ux - vn * uy, inv_a, inv_b,
                                         height + climb * t0, climb, inv_c, growth, t0, grows)
                last = s == segments - 1
                if windowed:
                    t_in, t_out = inside_interval(a, half_b, c, grows)
                    if t_in <= 0.0 and t_in + t_out <= 0.0 and opens <= t0:  # inside, leaving, it exists
                        continue
                    end = math.inf if last else t0 + piece
                    t = max(t0 + t_in, max(t0, opens))
                    if t <= min(t0 + t_out, min(end, closes)) and t < first:
                        first = t
                else:
                    t = entry_time(a, half_b, c, grows)
                    if (last or t < piece) and t + t0 < first:
                        first = t + t0
            out[i, h] = first
    return out

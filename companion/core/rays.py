"""The ray-zone arithmetic, compiled: one point moving in a straight line against one zone.

Theory of operation
-------------------
In a zone's frame (its ellipse mapped to the unit disc, or its ellipsoid to the unit sphere) a
point ``p + v t`` is inside while ``|p + v t|^2 <= 1``: a quadratic ``a t^2 + 2 half_b t + c``
(:func:`quadratic`). A zone growing by ``g`` per second from ``start_s`` is the disc of radius
``s0 + g t``, ``s0 = 1 + g start_s``: still a quadratic. Two questions are asked of it:

* :func:`entry_time`: the first time in, 0 when already in and not leaving, ``inf`` for never;
* :func:`inside_interval`: from when to when the point is in.

These scalar functions are the one implementation. :func:`entry_times_of_zones` runs them over every
(zone, candidate heading, path segment) of the resolver's heading fan in one compiled loop (the hot
path: numpy spent most of its time there on temporaries of that size); ``geometry.ray_entry_time``
and ``geometry.ray_inside_interval`` run them elementwise over arrays.

Why compiled code, and why Numba: a decision at N = 1 was dominated by numpy's per-call cost and
one at N = 1000 by its (zones, segments, headings) temporaries; a loop over scalars avoids both. Numba
is well kept, installs from PyPI as wheels (x86_64 and aarch64 Linux: a Raspberry Pi 4/5 on a 64-bit
OS, a Jetson), needs no compiler on the target, and keeps the code in Python. The functions are
compiled when this module is first imported (eagerly, with explicit signatures, so never in flight)
and cached on disk, so later imports only load them. Arithmetic is IEEE as written (no fast-math):
the results are those of the numpy expressions they replaced, bit for bit.

Units: metres, seconds, m/s. Pure: no I/O, no clocks.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_scalar = numba.njit(cache=True, error_model="numpy", inline="always")


def _loop(signature: str):
    """A loop over arrays, compiled now for ``signature`` (never later, in flight)."""
    return numba.njit(signature, cache=True, error_model="numpy", nogil=True)

#: Below this ``a`` (zone-frame speed squared, 1/s^2) a point is taken as still relative to the zone.
STILL = 1e-18
TWO_PI = 2.0 * math.pi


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


@_loop("float64[::1](float64[::1], float64[::1], float64[::1], float64[::1], float64[::1], float64[::1], "
       "float64[::1], float64[::1], float64[::1], float64[::1], float64[::1], boolean)")
def entry_time_of_elements(start_u_m, start_w_m, vel_u_m_s, vel_w_m_s, inv_a, inv_b, height_m, climb_m_s, inv_c,
                           growth_per_s, start_s, grows):
    """:func:`entry_time` of each element of equal-length flat arrays."""
    out = np.empty(start_u_m.shape[0])
    for i in range(out.shape[0]):
        a, half_b, c = quadratic(start_u_m[i], start_w_m[i], vel_u_m_s[i], vel_w_m_s[i], inv_a[i], inv_b[i],
                                 height_m[i], climb_m_s[i], inv_c[i], growth_per_s[i], start_s[i], grows)
        out[i] = entry_time(a, half_b, c, grows)
    return out


@_loop("float64[:, ::1](float64[::1], float64[::1], float64[::1], float64[::1], float64[::1], float64[::1], "
       "float64[::1], float64[::1], float64[::1], float64[::1], float64[::1], boolean)")
def inside_interval_of_elements(start_u_m, start_w_m, vel_u_m_s, vel_w_m_s, inv_a, inv_b, height_m, climb_m_s, inv_c,
                                growth_per_s, start_s, grows):
    """:func:`inside_interval` of each element of equal-length flat arrays, ``(elements, 2)``."""
    out = np.empty((start_u_m.shape[0], 2))
    for i in range(out.shape[0]):
        a, half_b, c = quadratic(start_u_m[i], start_w_m[i], vel_u_m_s[i], vel_w_m_s[i], inv_a[i], inv_b[i],
                                 height_m[i], climb_m_s[i], inv_c[i], growth_per_s[i], start_s[i], grows)
        out[i, 0], out[i, 1] = inside_interval(a, half_b, c, grows)
    return out


@_loop("Tuple((float64[:, :, ::1], float64[:, :, ::1], float64[:, :, ::1], float64[:, :, ::1], float64[:, :, ::1], "
       "float64[:, ::1]))(float64[:, ::1], float64[::1], float64[::1], float64[::1], int64)")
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


#: How :func:`entry_times_of_zones` treats the zones' time windows: every zone always exists; zones
#: whose window is empty are never entered, the others always exist; every zone exists only within
#: its window (the first moment inside a zone within it counts).
ALWAYS, SOME_NEVER, WINDOWED = 0, 1, 2


@_loop("float64[:, ::1](int64[::1], int64[::1], float64[:, ::1], float64[::1], float64[::1], float64[:, ::1], "
       "float64[:, ::1], float64[::1], float64[::1], float64[::1], float64[::1], boolean, float64[::1], "
       "float64[::1], float64[::1], float64[:, ::1], int64, float64[:, :, ::1], float64[:, :, ::1], "
       "float64[:, :, ::1], float64[:, :, ::1], float64[:, :, ::1], float64[:, ::1])")
def entry_times_of_zones(zone, row, own_ne_m, own_alt_m, own_climb_m_s, center_ne_m, axis_ne, inv_a, inv_b,
                         speed_m_s, growth_per_s, grows, zone_alt_m, zone_climb_m_s, inv_c, window_s, windows,
                         vel_n_m_s, vel_e_m_s, start_s, off_n_m, off_e_m, piece_s):
    """(pairs, H): for each pair (``zone[i]``, ``row[i]``), the first time the row's ownship, flying each of
    its H candidate paths, enters the zone; ``inf`` for never.

    A row's ownship is at ``own_ne_m``, ``own_alt_m``, climbing at ``own_climb_m_s`` (rows,). Its paths are
    S segments each (rows, S, H): velocity ``vel_n_m_s``, ``vel_e_m_s``, start time ``start_s`` and
    offset from now at that start ``off_n_m``, ``off_e_m``; every segment but the last lasts ``piece_s``
    (rows, H), the last runs on. A zone (flat, zones,) is its centre, unit major axis (along which it
    moves at ``speed_m_s``), inverse semi-axes, growth, centre altitude and climb (``inv_c`` 0: a
    cylinder), and its ``window_s`` (zones, 2), treated as ``windows`` says (:data:`ALWAYS` ...).
    """
    pairs, segments, headings = zone.shape[0], vel_n_m_s.shape[1], vel_n_m_s.shape[2]
    out = np.empty((pairs, headings))
    for i in range(pairs):
        z, r = zone[i], row[i]
        ux, uy, speed = axis_ne[z, 0], axis_ne[z, 1], speed_m_s[z]
        dn, de = own_ne_m[r, 0] - center_ne_m[z, 0], own_ne_m[r, 1] - center_ne_m[z, 1]
        rel_u, rel_w = dn * ux + de * uy, de * ux - dn * uy
        height, climb = own_alt_m[r] - zone_alt_m[z], own_climb_m_s[r] - zone_climb_m_s[z]
        opens, closes = window_s[z, 0], window_s[z, 1]
        if windows == SOME_NEVER and opens > closes:
            out[i, :] = math.inf
            continue
        for h in range(headings):
            piece = piece_s[r, h]
            first = math.inf
            for s in range(segments):
                t0 = start_s[r, s, h]
                n, e = off_n_m[r, s, h], off_e_m[r, s, h]
                vn, ve = vel_n_m_s[r, s, h], vel_e_m_s[r, s, h]
                a, half_b, c = quadratic(n * ux + e * uy + rel_u - speed * t0, e * ux - n * uy + rel_w,
                                         vn * ux + ve * uy - speed, ve * ux - vn * uy, inv_a[z], inv_b[z],
                                         height + climb * t0, climb, inv_c[z], growth_per_s[z], t0, grows)
                last = s == segments - 1
                if windows == WINDOWED:
                    t_in, t_out = inside_interval(a, half_b, c, grows)
                    # Within the segment and the window; inside and leaving a zone that exists: escaping.
                    if t_in <= 0.0 and t_in + t_out <= 0.0 and opens <= t0:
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

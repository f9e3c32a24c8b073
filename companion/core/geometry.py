"""Ellipse zones, contact points and blocked cones: the pure geometry of the resolvers.

Theory of operation
-------------------
Everything lives in the horizontal plane of a local north-east-down frame. A
horizontal vector is an array ``[..., 2]`` of ``(north, east)``; a bearing or
heading is in radians, clockwise from north, so ``bearing = atan2(east, north)``.

Each intruder carries an ellipse zone (paper eqs. 1-3) centred on it, with
semi-axis ``a = r1 + margin`` along its velocity and ``b = r2 + margin`` across
it. Rather than build ``M = V diag(1/a^2, 1/b^2) V^T`` we keep the unit axes
``u`` (along) and ``w`` (across): the *zone frame* maps a vector ``x`` to
``((x.u)/a, (x.w)/b)``, in which the zone is the unit disc. Contact points,
tangents and ray entry times are then circle formulas mapped back.

All functions are vectorised over intruders: zone arrays have shape ``(N, ...)``
and there is no Python loop over intruders.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_angle(angle_rad):
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(angle_rad) + np.pi) % TWO_PI - np.pi


def bearing(vector_ne):
    """Bearing of ``(north, east)`` vectors, clockwise from north, in radians."""
    v = np.asarray(vector_ne, dtype=float)
    return np.arctan2(v[..., 1], v[..., 0])


def unit_vector(heading_rad):
    """``(north, east)`` unit vectors for headings clockwise from north."""
    h = np.asarray(heading_rad, dtype=float)
    return np.stack([np.cos(h), np.sin(h)], axis=-1)


@dataclass(frozen=True)
class EllipseZones:
    """The restricted zones of N intruders (paper sec. 2.1), all arrays over intruders.

    ``axis_along_ne`` is the unit vector of the intruder's course (the major axis);
    the minor axis is it rotated +90 deg (clockwise seen from above, north to east).
    """

    center_ne_m: np.ndarray  # (N, 2)
    axis_along_ne: np.ndarray  # (N, 2), unit
    semi_major_m: np.ndarray  # (N,)  a = r1 + margin
    semi_minor_m: np.ndarray  # (N,)  b = r2 + margin

    @property
    def axis_across_ne(self) -> np.ndarray:
        u = self.axis_along_ne
        return np.stack([-u[..., 1], u[..., 0]], axis=-1)

    def __len__(self) -> int:
        return self.center_ne_m.shape[0]

    def scaled(self, factor: float) -> "EllipseZones":
        """The same zones with both semi-axes multiplied by ``factor``."""
        return EllipseZones(
            self.center_ne_m, self.axis_along_ne, self.semi_major_m * factor, self.semi_minor_m * factor
        )

    def shape_matrix(self) -> np.ndarray:
        """``M`` of paper eq. 1 in centred form, ``(N, 2, 2)``: x in zone iff (x-c)^T M (x-c) <= 1."""
        u, w = self.axis_along_ne, self.axis_across_ne
        a2 = self.semi_major_m[:, None, None] ** 2
        b2 = self.semi_minor_m[:, None, None] ** 2
        return u[:, :, None] * u[:, None, :] / a2 + w[:, :, None] * w[:, None, :] / b2

    def to_zone_frame(self, vector_ne: np.ndarray) -> np.ndarray:
        """Map vectors ``(N, ..., 2)`` (or broadcastable) into each zone's unit-disc frame."""
        extra = vector_ne.ndim - 2  # number of axes between the intruder axis and the last
        shape = (len(self),) + (1,) * max(extra, 0) + (2,)
        u = self.axis_along_ne.reshape(shape)
        w = self.axis_across_ne.reshape(shape)
        a = self.semi_major_m.reshape(shape[:-1])
        b = self.semi_minor_m.reshape(shape[:-1])
        return np.stack([(vector_ne * u).sum(-1) / a, (vector_ne * w).sum(-1) / b], axis=-1)

    def from_zone_frame(self, vector_zf: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_zone_frame` for ``(N, 2)`` vectors."""
        return (
            vector_zf[..., 0:1] * self.semi_major_m[:, None] * self.axis_along_ne
            + vector_zf[..., 1:2] * self.semi_minor_m[:, None] * self.axis_across_ne
        )


def ellipse_zones(position_ne_m, velocity_ne_m_s, r1_m, r2_m, margin_m) -> EllipseZones:
    """Zones of intruders at ``position_ne_m`` (N, 2) flying ``velocity_ne_m_s`` (N, 2).

    A stationary intruder has no course; its zone is laid north-south.
    """
    pos = np.atleast_2d(np.asarray(position_ne_m, dtype=float))
    vel = np.atleast_2d(np.asarray(velocity_ne_m_s, dtype=float))
    speed = np.hypot(vel[:, 0], vel[:, 1])
    moving = speed > 1e-9
    along = np.where(moving[:, None], vel / np.where(moving, speed, 1.0)[:, None], np.array([1.0, 0.0]))
    n = pos.shape[0]
    a = np.broadcast_to(np.asarray(r1_m, dtype=float) + margin_m, (n,)).astype(float)
    b = np.broadcast_to(np.asarray(r2_m, dtype=float) + margin_m, (n,)).astype(float)
    return EllipseZones(pos, along, a, b)


def zone_distance_sq(zones: EllipseZones, point_ne_m) -> np.ndarray:
    """``(x-c)^T M (x-c)`` for a point (2,) or one point per zone (N, 2): <= 1 means inside."""
    rel = np.asarray(point_ne_m, dtype=float) - zones.center_ne_m
    zf = zones.to_zone_frame(rel)
    return (zf**2).sum(-1)


def contact_points(zones: EllipseZones, normal_ne) -> tuple[np.ndarray, np.ndarray]:
    """The two points where lines of normal ``g`` touch each zone (paper eqs. 4-5).

    Returns ``(x_min, x_max)``, each (N, 2): ``x_min = argmin_{x in E} g.x =
    c - M^-1 g / sqrt(g^T M^-1 g)`` and ``x_max`` its mirror through the centre.
    ``normal_ne`` is (2,) or (N, 2) and need not be normalised.
    """
    g = np.broadcast_to(np.asarray(normal_ne, dtype=float), zones.center_ne_m.shape)
    u, w = zones.axis_along_ne, zones.axis_across_ne
    a2, b2 = zones.semi_major_m**2, zones.semi_minor_m**2
    gu = (g * u).sum(-1)
    gw = (g * w).sum(-1)
    m_inv_g = (a2 * gu)[:, None] * u + (b2 * gw)[:, None] * w
    scale = np.sqrt(a2 * gu**2 + b2 * gw**2)[:, None]
    offset = m_inv_g / scale
    return zones.center_ne_m - offset, zones.center_ne_m + offset


@dataclass(frozen=True)
class BlockedCone:
    """Headings from the ownship whose straight line meets a zone, per intruder.

    The cone runs clockwise from ``left_rad`` to ``left_rad + width_rad``. An
    ownship inside a zone is blocked in every direction: ``width_rad = 2 pi``.
    """

    left_rad: np.ndarray  # (N,)
    width_rad: np.ndarray  # (N,)

    def contains(self, heading_rad) -> np.ndarray:
        """Whether each heading (N,) or (N, H) lies in its intruder's cone."""
        h = np.asarray(heading_rad, dtype=float)
        shape = (-1,) + (1,) * (h.ndim - 1) if h.ndim else (-1,)
        offset = (h - self.left_rad.reshape(shape)) % TWO_PI
        return offset <= self.width_rad.reshape(shape)


def blocked_cone(zones: EllipseZones, own_ne_m) -> BlockedCone:
    """The true tangent cone of each zone as seen from the ownship at ``own_ne_m``.

    In the zone frame the zone is the unit disc and the ownship a point P at
    distance d; the tangent points are ``(P +- sqrt(d^2-1) P_perp) / d^2``
    (they satisfy T.P = 1 and |T| = 1). Mapped back, their bearings bound the cone.
    """
    rel_zf = zones.to_zone_frame(zones.center_ne_m - np.asarray(own_ne_m, dtype=float))  # centre seen from own
    d2 = (rel_zf**2).sum(-1)
    inside = d2 <= 1.0
    # P is the ownship seen from the centre.
    p = -rel_zf
    p_perp = np.stack([-p[:, 1], p[:, 0]], axis=-1)
    root = np.sqrt(np.maximum(d2 - 1.0, 0.0))[:, None]
    d2s = np.where(inside, 1.0, d2)[:, None]
    tangent_a = zones.center_ne_m + zones.from_zone_frame((p + root * p_perp) / d2s)
    tangent_b = zones.center_ne_m + zones.from_zone_frame((p - root * p_perp) / d2s)
    own = np.asarray(own_ne_m, dtype=float)
    bearing_a = bearing(tangent_a - own)
    bearing_b = bearing(tangent_b - own)
    bearing_c = bearing(zones.center_ne_m - own)
    # The left edge is the one counter-clockwise of the centre bearing.
    a_is_left = wrap_angle(bearing_a - bearing_c) < 0
    left = np.where(a_is_left, bearing_a, bearing_b)
    right = np.where(a_is_left, bearing_b, bearing_a)
    width = (right - left) % TWO_PI
    return BlockedCone(np.where(inside, 0.0, left), np.where(inside, TWO_PI, width))


def ray_entry_time(zones: EllipseZones, start_ne_m: np.ndarray, velocity_ne_m_s: np.ndarray) -> np.ndarray:
    """When a point starting at ``start`` and moving at ``velocity`` enters each zone.

    ``start_ne_m`` and ``velocity_ne_m_s`` are relative to the zone frame's origin
    *offset by the zone centre*: pass the ownship position minus the intruder position
    and the ownship velocity minus the intruder velocity, shaped (N, ..., 2). Returns
    (N, ...) seconds: 0 if already inside and not leaving, ``inf`` if never entered.
    An ownship inside a zone and moving outward counts as leaving (``inf``), so an
    escape heading is never blocked by the zone it is escaping.
    """
    p = zones.to_zone_frame(start_ne_m)
    v = zones.to_zone_frame(velocity_ne_m_s)
    return unit_disc_entry_time(p[..., 0], p[..., 1], v[..., 0], v[..., 1])


def unit_disc_entry_time(pu, pw, vu, vw) -> np.ndarray:
    """:func:`ray_entry_time` on zone-frame components: start ``(pu, pw)``, velocity ``(vu, vw)``."""
    a = vu * vu + vw * vw
    half_b = pu * vu + pw * vw
    c = pu * pu + pw * pw - 1.0
    disc = half_b * half_b - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t_in = (-half_b - np.sqrt(np.maximum(disc, 0.0))) / a
    approaching = half_b < 0
    outside_hit = (c > 0) & (disc > 0) & approaching & (a > 0)
    inside_staying = (c <= 0) & approaching
    return np.where(outside_hit, t_in, np.where(inside_staying, 0.0, np.inf))


def closest_reachable_m(relative_ne_m, intruder_velocity_ne_m_s, own_speed_m_s, horizon_s) -> np.ndarray:
    """How close an ownship flying anywhere at ``own_speed_m_s`` can come to each intruder within
    ``horizon_s``: ``min over t in [0, T] of |r0 + v t| - w t`` (negative: it can reach it).

    ``relative_ne_m`` is the intruder seen from the ownship, (..., 2). The function of t is convex
    (a norm minus a line), so its minimum on the interval is at the stationary point clamped to
    it: ``(B + C t)^2 = w^2 |r0 + v t|^2`` with ``B = r0.v``, ``C = |v|^2``.
    """
    r = np.asarray(relative_ne_m, dtype=float)
    v = np.asarray(intruder_velocity_ne_m_s, dtype=float)
    w = np.asarray(own_speed_m_s, dtype=float)
    a = (r * r).sum(-1)
    b = (r * v).sum(-1)
    c = (v * v).sum(-1)
    spread = c - w * w
    faster = spread > 0  # otherwise the distance can shrink at least as fast as it grows: t = T
    u = w * np.sqrt(np.maximum(a * c - b * b, 0.0) / np.where(faster, spread, 1.0))
    t = np.where(faster, (u - b) / np.where(c > 0, c, 1.0), horizon_s)
    t = np.clip(t, 0.0, horizon_s)
    return np.sqrt(np.maximum(a + 2.0 * b * t + c * t * t, 0.0)) - w * t


def vertical_threat(own_alt_m, intruder_alt_m, vertical_separation_m, own_climb_m_s=0.0,
                    intruder_climb_m_s=0.0, horizon_s=0.0) -> np.ndarray:
    """Whether intruders come within ``vertical_separation_m`` vertically in [0, horizon_s].

    With ``horizon_s = 0`` this is the plain gate on the current altitude difference.
    """
    dz = np.asarray(intruder_alt_m, dtype=float) - own_alt_m
    if horizon_s == 0.0:
        return np.abs(dz) <= vertical_separation_m
    dz_end = dz + (np.asarray(intruder_climb_m_s, dtype=float) - own_climb_m_s) * horizon_s
    # Linear in time: the closest approach is an end point, or zero if the sign changes.
    closest = np.where(dz * dz_end <= 0.0, 0.0, np.minimum(np.abs(dz), np.abs(dz_end)))
    return closest <= vertical_separation_m

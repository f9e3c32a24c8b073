"""Ellipse zones, contact points, tangent cones and zone entry times: the one geometry of the resolvers.

Theory of operation
-------------------
Everything lives in the horizontal plane of a local north-east-down frame. A
horizontal vector is an array ``[..., 2]`` of ``(north, east)`` in metres (or
m/s); a bearing or heading is in radians, clockwise from north, so
``bearing = atan2(east, north)``.

Each intruder carries an ellipse zone (paper eqs. 1-3) centred on it and moving
with it, with semi-axis ``a = r1 + margin`` along its velocity and
``b = r2 + margin`` across it. Rather than build ``M = V diag(1/a^2, 1/b^2) V^T``
we keep the unit axes ``u`` (along) and ``w`` (across, ``u`` turned +90 deg):
a vector's *axis components* are ``(x.u, x.w)`` in metres, and the *zone frame*
scales them to ``((x.u)/a, (x.w)/b)``, in which the zone is the unit disc.
Contact points, tangents and entry times are then circle formulas mapped back.

Zones come in any batch shape ``Z``: ``(N,)`` intruders for one ownship, or
``(E, N)`` for E encounters flown in lockstep. Vectors given to a zone method
have shape ``Z + extra + (2,)`` (the zone's arrays are broadcast over the extra
axes: candidate paths, segments), and there is no Python loop over intruders.
Pure numpy (the ray arithmetic itself is :mod:`companion.core.kernels`, compiled): no I/O, no clocks,
deterministic. Over 400 lines because the zones carry every variant the resolver flies (growing, for a
while, in 3D) and each method keeps them together.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from companion.core import compiled

TWO_PI = 2.0 * np.pi


def wrap_angle(angle_rad):
    """Wrap angles (radians) to [-pi, pi)."""
    return (np.asarray(angle_rad) + np.pi) % TWO_PI - np.pi


def bearing(vector_ne) -> np.ndarray:
    """Bearing of ``(north, east)`` vectors, clockwise from north, in radians."""
    v = np.asarray(vector_ne, dtype=float)
    return np.arctan2(v[..., 1], v[..., 0])


def unit_vector(heading_rad) -> np.ndarray:
    """``(north, east)`` unit vectors for headings (radians clockwise from north), shape ``heading + (2,)``."""
    h = np.asarray(heading_rad, dtype=float)
    return np.stack([np.cos(h), np.sin(h)], axis=-1)


def perpendicular(vector_ne) -> np.ndarray:
    """``(north, east)`` vectors turned +90 deg (clockwise seen from above: north becomes east)."""
    v = np.asarray(vector_ne, dtype=float)
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


@dataclass(frozen=True)
class EllipseZones:
    """The restricted zones of intruders (paper sec. 2.1), arrays over a batch shape ``Z``.

    ``axis_along_ne`` is the unit vector of the intruder's course (the major axis);
    the minor axis is it turned +90 deg. The zone moves with its intruder at
    ``velocity_ne_m_s``, which lies along the major axis (:func:`ellipse_zones`).
    """

    center_ne_m: np.ndarray  # Z + (2,), metres
    axis_along_ne: np.ndarray  # Z + (2,), unit
    semi_major_m: np.ndarray  # Z, a = r1 + margin
    semi_minor_m: np.ndarray  # Z, b = r2 + margin
    velocity_ne_m_s: np.ndarray  # Z + (2,), the intruder's
    speed_m_s: np.ndarray  # Z, |velocity|: the zone's speed along its major axis (none across it)
    #: Z (1/s): the zone grows with prediction time, both semi-axes times ``1 + growth * t`` (the
    #: prediction's uncertainty); None: it keeps its size.
    growth_per_s: np.ndarray | None = None
    #: Z + (2,) seconds ahead of now: the zone exists only from ``[..., 0]`` to ``[..., 1]`` (one piece
    #: of a turning intruder's predicted path; its centre is where that piece's line is at t = 0).
    #: None: every zone exists at all times.
    window_s: np.ndarray | None = None
    #: Z: the zones' vertical extent, ``(alt_m, climb_m_s, semi_vertical_m, half_height_m)`` (metres, m/s,
    #: metres, metres): the ellipsoid of semi-axes (a, b, c = semi_vertical_m) about the intruder's
    #: altitude (the paper's 3D future work), cut to the slab within ``half_height_m`` of it (the
    #: vertical separation); ``alt_m`` is the centre's altitude at t = 0 of its line, as ``center_ne_m``
    #: is. None: the ellipse alone, unbounded vertically (the paper's 2D zone).
    vertical: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def axis_across_ne(self) -> np.ndarray:
        return perpendicular(self.axis_along_ne)

    def __len__(self) -> int:
        return len(self.semi_major_m)

    def scaled(self, factor) -> EllipseZones:
        """The same zones with every semi-axis multiplied by ``factor`` (a float or an array broadcast to Z)."""
        vertical = self.vertical
        if vertical is not None:
            vertical = (vertical[0], vertical[1], vertical[2] * factor, vertical[3] * factor)
        return replace(self, semi_major_m=self.semi_major_m * factor, semi_minor_m=self.semi_minor_m * factor,
                       vertical=vertical)

    def _indexed(self, index) -> EllipseZones:
        """Every array of the zones indexed by ``index`` over the leading axes of Z (written out: this is
        on the resolver's hot path)."""
        vertical = self.vertical
        if vertical is not None:
            vertical = (vertical[0][index], vertical[1][index], vertical[2][index], vertical[3][index])
        return EllipseZones(self.center_ne_m[index], self.axis_along_ne[index], self.semi_major_m[index],
                            self.semi_minor_m[index], self.velocity_ne_m_s[index], self.speed_m_s[index],
                            None if self.growth_per_s is None else self.growth_per_s[index],
                            None if self.window_s is None else self.window_s[index], vertical)

    def take(self, rows: np.ndarray) -> EllipseZones:
        """The zones of ``rows`` (a sorted index array over the first axis); itself when that is every row."""
        if len(rows) == len(self) and rows[-1] == len(rows) - 1:
            return self
        return self._indexed(rows)

    def beside(self, other: EllipseZones) -> EllipseZones:
        """These zones and ``other``'s side by side along the second axis (more zones per row)."""
        def both(a, b):
            return np.concatenate([a, b], axis=1)
        growth = None
        if self.growth_per_s is not None or other.growth_per_s is not None:
            growth = both(*(np.zeros(z.semi_major_m.shape) if z.growth_per_s is None else z.growth_per_s
                            for z in (self, other)))
        window = None
        if self.window_s is not None or other.window_s is not None:
            window = both(*(z.windows() for z in (self, other)))
        if (self.vertical is None) != (other.vertical is None):
            raise ValueError("zones with a vertical extent and zones without cannot lie side by side")
        vertical = None
        if self.vertical is not None and other.vertical is not None:
            vertical = tuple(both(mine, theirs) for mine, theirs in zip(self.vertical, other.vertical))
        return EllipseZones(both(self.center_ne_m, other.center_ne_m), both(self.axis_along_ne, other.axis_along_ne),
                            both(self.semi_major_m, other.semi_major_m), both(self.semi_minor_m, other.semi_minor_m),
                            both(self.velocity_ne_m_s, other.velocity_ne_m_s), both(self.speed_m_s, other.speed_m_s),
                            growth, window, vertical)

    def windows(self) -> np.ndarray:
        """Z + (2,): when each zone exists (``window_s``; ``(0, inf)`` where it always does)."""
        if self.window_s is not None:
            return self.window_s
        return np.broadcast_to(np.array([0.0, np.inf]), self.semi_major_m.shape + (2,))

    def growing(self, growth_per_s) -> EllipseZones:
        """The same zones growing by ``growth_per_s`` (1/s, broadcast to Z) of their size per second ahead."""
        g = np.broadcast_to(np.asarray(growth_per_s, dtype=float), self.semi_major_m.shape)
        return replace(self, growth_per_s=g)

    def moved(self, dt_s) -> EllipseZones:
        """The zones ``dt_s`` seconds later (a float, or one per row of the first axis), moved with their intruders."""
        dt = np.asarray(dt_s, dtype=float).reshape((-1,) + (1,) * self.semi_major_m.ndim) if np.ndim(dt_s) else dt_s
        dt_z = dt[..., 0] if np.ndim(dt) else dt  # broadcast to Z
        moved = replace(self, center_ne_m=self.center_ne_m + self.velocity_ne_m_s * dt,
                        window_s=None if self.window_s is None else self.window_s - dt)
        if self.vertical is not None:
            alt, climb, semi, half_height = self.vertical
            moved = replace(moved, vertical=(alt + climb * dt_z, climb, semi, half_height))
        if self.growth_per_s is None:
            return moved
        # Grown by then, and growing on at the same metres per second.
        scale = 1.0 + self.growth_per_s * dt_z
        return replace(moved.scaled(scale), growth_per_s=self.growth_per_s / scale)

    def with_vertical(self, alt_m, climb_m_s, semi_vertical_m, half_height_m) -> EllipseZones:
        """These zones in 3D (:attr:`vertical`): centred at ``alt_m`` climbing at ``climb_m_s``, vertical
        semi-axis ``semi_vertical_m``, cut at ``half_height_m`` above and below (each broadcast to Z)."""
        shape = self.semi_major_m.shape

        def fit(value):  # np.full for a scalar setting: cheaper than broadcast_to on the hot path
            value = np.asarray(value, dtype=float)
            if value.shape == shape:
                return value
            return np.full(shape, value) if value.ndim == 0 else np.broadcast_to(value, shape)
        return replace(self, vertical=(fit(alt_m), fit(climb_m_s), fit(semi_vertical_m), fit(half_height_m)))

    def shape_matrix(self) -> np.ndarray:
        """``M`` of paper eq. 1 in centred form, Z + (2, 2): x in zone iff (x-c)^T M (x-c) <= 1."""
        u, w = self.axis_along_ne, self.axis_across_ne
        a2 = self.semi_major_m[..., None, None] ** 2
        b2 = self.semi_minor_m[..., None, None] ** 2
        return u[..., :, None] * u[..., None, :] / a2 + w[..., :, None] * w[..., None, :] / b2

    def _fit(self, values: np.ndarray, ndim: int) -> np.ndarray:
        """A zone array of shape Z given trailing singleton axes to broadcast against ``ndim``-axis arrays."""
        extra = ndim - values.ndim
        return values.reshape(values.shape + (1,) * extra) if extra > 0 else values

    def axis_components(self, vector_ne) -> tuple[np.ndarray, np.ndarray]:
        """``(x.u, x.w)`` of vectors ``Z + extra + (2,)``, unscaled (metres or m/s), each ``Z + extra``."""
        v = np.asarray(vector_ne, dtype=float)
        return self.project(v[..., 0], v[..., 1])

    def project(self, north, east) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`axis_components` of vectors given as their north and east components, ``Z + extra`` each.

        The resolver's hot path keeps the components apart: arithmetic on contiguous arrays is
        faster than on the strided halves of stacked vectors."""
        ux = self._fit(self.axis_along_ne[..., 0], np.ndim(north))
        uy = self._fit(self.axis_along_ne[..., 1], np.ndim(north))
        along = north * ux
        term = east * uy
        along += term
        across = east * ux
        np.multiply(north, uy, out=term)
        across -= term
        return along, across

    def inverse_semi_axes(self, ndim: int) -> tuple[np.ndarray, np.ndarray]:
        """``1/a`` and ``1/b`` (1/metres), shaped to broadcast against ``ndim``-axis arrays of axis components.

        The zone frame multiplies by these rather than dividing by ``a`` and ``b``: one division
        per zone instead of one per element of the resolver's (E, N, segments, headings) arrays."""
        return self._fit(1.0 / self.semi_major_m, ndim), self._fit(1.0 / self.semi_minor_m, ndim)

    def to_zone_frame(self, vector_ne) -> np.ndarray:
        """Vectors ``Z + extra + (2,)`` in each zone's unit-disc frame: ``((x.u)/a, (x.w)/b)``."""
        along, across = self.axis_components(vector_ne)
        inv_a, inv_b = self.inverse_semi_axes(along.ndim)
        return np.stack([along * inv_a, across * inv_b], axis=-1)

    def from_zone_frame(self, vector_zf: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_zone_frame` for ``Z + (2,)`` vectors."""
        return (
            vector_zf[..., 0:1] * self.semi_major_m[..., None] * self.axis_along_ne
            + vector_zf[..., 1:2] * self.semi_minor_m[..., None] * self.axis_across_ne
        )


def ellipse_zones(position_ne_m, velocity_ne_m_s, r1_m, r2_m, margin_m) -> EllipseZones:
    """Zones of intruders at ``position_ne_m`` (Z + (2,), metres) flying ``velocity_ne_m_s`` (m/s).

    ``r1_m``, ``r2_m`` and ``margin_m`` are floats or arrays broadcast to Z. A single
    intruder (2,) becomes Z = (1,). A stationary intruder has no course; its zone is laid
    north-south.
    """
    pos = np.asarray(position_ne_m, dtype=float)
    vel = np.asarray(velocity_ne_m_s, dtype=float)
    if pos.ndim == 1:
        pos, vel = pos[None], np.atleast_2d(vel)
    speed = np.hypot(vel[..., 0], vel[..., 1])
    moving = speed > 1e-9
    along = np.where(moving[..., None], vel / np.where(moving, speed, 1.0)[..., None], np.array([1.0, 0.0]))
    shape = pos.shape[:-1]
    a, b = (np.asarray(r, dtype=float) + margin_m for r in (r1_m, r2_m))
    # np.full for the common scalar settings: broadcast_to costs more than the rest of the function.
    a = np.full(shape, a) if a.ndim == 0 else np.broadcast_to(a, shape)
    b = np.full(shape, b) if b.ndim == 0 else np.broadcast_to(b, shape)
    return EllipseZones(pos, along, a, b, vel, speed)


def zone_distance_sq(zones: EllipseZones, point_ne_m, point_alt_m=None) -> np.ndarray:
    """``(x-c)^T M (x-c)`` (dimensionless) for points broadcast to Z + (2,): <= 1 means inside. For
    ellipsoids (:attr:`EllipseZones.vertical`), ``point_alt_m`` (broadcast to Z) adds the vertical term;
    None: the horizontal ellipse alone."""
    along, across = zones.axis_components(np.asarray(point_ne_m, dtype=float) - zones.center_ne_m)
    inv_a, inv_b = zones.inverse_semi_axes(along.ndim)
    pu, pw = along * inv_a, across * inv_b  # the zone frame
    distance = pu * pu + pw * pw
    if zones.vertical is not None and point_alt_m is not None:
        alt, _, semi, half_height = zones.vertical
        height = point_alt_m - alt
        distance = np.where(np.abs(height) <= half_height, distance + (height / semi) ** 2, np.inf)
    return distance


def contact_points(zones: EllipseZones, normal_ne) -> tuple[np.ndarray, np.ndarray]:
    """The two points where lines of normal ``g`` touch each zone (paper eqs. 4-5).

    Returns ``(x_min, x_max)``, each Z + (2,) metres: ``x_min = argmin_{x in E} g.x =
    c - M^-1 g / sqrt(g^T M^-1 g)`` and ``x_max`` its mirror through the centre.
    ``normal_ne`` is (2,) or Z + (2,) and need not be normalised. ``M^-1 g`` is
    ``a^2 (g.u) u + b^2 (g.w) w``: no matrix inverse.
    """
    g = np.broadcast_to(np.asarray(normal_ne, dtype=float), zones.center_ne_m.shape)
    u, w = zones.axis_along_ne, zones.axis_across_ne
    a2, b2 = zones.semi_major_m**2, zones.semi_minor_m**2
    gu = (g * u).sum(-1)
    gw = (g * w).sum(-1)
    m_inv_g = (a2 * gu)[..., None] * u + (b2 * gw)[..., None] * w
    scale = np.sqrt(a2 * gu**2 + b2 * gw**2)[..., None]
    offset = m_inv_g / scale
    return zones.center_ne_m - offset, zones.center_ne_m + offset


@dataclass(frozen=True)
class BlockedCone:
    """Headings from the ownship whose straight line meets a zone held still, per intruder.

    The cone runs clockwise from ``left_rad`` to ``left_rad + width_rad`` (radians). An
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
    """The true tangent cone of each of N zones as seen from the ownship at ``own_ne_m`` (2,).

    In the zone frame the zone is the unit disc and the ownship a point P at
    distance d; the tangent points are ``(P +- sqrt(d^2-1) P_perp) / d^2``
    (they satisfy T.P = 1 and |T| = 1). Mapped back, their bearings bound the cone.
    This is what :func:`ray_entry_time` decides exactly for a zone at rest: a ray hits
    the zone iff its direction lies in the cone (property-tested).
    """
    own = np.asarray(own_ne_m, dtype=float)
    rel_zf = zones.to_zone_frame(zones.center_ne_m - own)  # centre seen from own
    d2 = (rel_zf**2).sum(-1)
    inside = d2 <= 1.0
    p = -rel_zf  # the ownship seen from the centre
    p_perp = perpendicular(p)
    root = np.sqrt(np.maximum(d2 - 1.0, 0.0))[..., None]
    d2s = np.where(inside, 1.0, d2)[..., None]
    tangent_a = zones.center_ne_m + zones.from_zone_frame((p + root * p_perp) / d2s)
    tangent_b = zones.center_ne_m + zones.from_zone_frame((p - root * p_perp) / d2s)
    bearing_a = bearing(tangent_a - own)
    bearing_b = bearing(tangent_b - own)
    bearing_c = bearing(zones.center_ne_m - own)
    # The left edge is the one counter-clockwise of the centre bearing.
    a_is_left = wrap_angle(bearing_a - bearing_c) < 0
    left = np.where(a_is_left, bearing_a, bearing_b)
    right = np.where(a_is_left, bearing_b, bearing_a)
    width = (right - left) % TWO_PI
    return BlockedCone(np.where(inside, 0.0, left), np.where(inside, TWO_PI, width))


def _ray_elements(zones: EllipseZones, start_uw_m, velocity_uw_m_s, start_s, vertical_m):
    """The arguments of the compiled elementwise ray loops (:mod:`companion.core.kernels`): every per-element
    value broadcast to one shape and laid flat, that shape, and whether the zones grow."""
    start_u, start_w = start_uw_m
    vel_u, vel_w = velocity_uw_m_s
    ndim = max(np.ndim(start_u), np.ndim(vel_u))
    inv_a, inv_b = zones.inverse_semi_axes(ndim)
    height, climb, inv_c = 0.0, 0.0, np.zeros(())  # no vertical term (1/c = 0)
    if vertical_m is not None and zones.vertical is not None:
        height, climb = vertical_m
        inv_c = zones._fit(1.0 / zones.vertical[2], ndim)
    growth = 0.0 if zones.growth_per_s is None else zones._fit(zones.growth_per_s, ndim)
    flat, shape = _elements(start_u, start_w, vel_u, vel_w, inv_a, inv_b, height, climb, inv_c, growth, start_s)
    return flat, shape, zones.growth_per_s is not None


def ray_entry_time(zones: EllipseZones, start_uw_m, velocity_uw_m_s, start_s=0.0, vertical_m=None) -> np.ndarray:
    """Seconds until a point moving at constant velocity relative to each zone enters it.

    ``start_uw_m`` is the point relative to the zone centre and ``velocity_uw_m_s`` its
    velocity relative to the zone (ownship minus intruder), both given as
    ``(along, across)`` axis components (:meth:`EllipseZones.axis_components`, metres and
    m/s), arrays of shape ``Z + extra``. In the zone frame entry is the smaller root of
    ``|p + v t|^2 = 1`` (:func:`kernels.entry_time`, which the resolver's compiled loop runs too).

    Returns ``Z + extra`` seconds: 0 if already inside and not leaving, ``inf`` if never
    entered. A point inside a zone and moving outward counts as leaving (``inf``), so an
    escape heading is never blocked by the zone it is escaping.

    A growing zone (``growth_per_s`` g) is the disc of radius ``s0 + g t`` in the zone frame, ``s0 =
    1 + g start_s`` at the ray's start (``start_s``: when the ray starts, ahead of now, broadcast
    to ``Z + extra``): still a quadratic, ``|p + v t|^2 = (s0 + g t)^2``; when the zone grows
    faster than the point moves relative to it, it catches the point whatever its heading.

    For ellipsoids, ``vertical_m`` is the point's ``(height above the centre, vertical velocity
    relative to it)`` (metres, m/s, broadcast to ``Z + extra``); the ray is then 3D and the zone
    the unit sphere. Without it a 3D zone is taken at the point's level, as an ellipse.
    """
    values, shape, grows = _ray_elements(zones, start_uw_m, velocity_uw_m_s, start_s, vertical_m)
    return compiled().entry_time_of_elements(*values, grows).reshape(shape)


def ray_inside_interval(zones: EllipseZones, start_uw_m, velocity_uw_m_s, vertical_m=None,
                        start_s=0.0) -> tuple[np.ndarray, np.ndarray]:
    """``(t_in, t_out)``: from when to when (seconds from the ray's start, ``t_in`` negative when it
    starts inside) a point moving as in :func:`ray_entry_time` (``vertical_m`` and, for growing zones,
    ``start_s`` as there) is inside each zone; ``(inf, -inf)`` when never. For zones that exist only for
    a while (:attr:`EllipseZones.window_s`, a slab): the caller intersects this with their window.

    A zone growing faster than the point moves relative to it keeps the point once it has it: ``t_out``
    is then ``inf``."""
    values, shape, grows = _ray_elements(zones, start_uw_m, velocity_uw_m_s, start_s, vertical_m)
    interval = compiled().inside_interval_of_elements(*values, grows)
    return interval[:, 0].reshape(shape), interval[:, 1].reshape(shape)


def _elements(*values) -> tuple[list[np.ndarray], tuple[int, ...]]:
    """``values`` broadcast to one shape and laid flat (the compiled elementwise loops' arguments), and that shape."""
    arrays = [np.asarray(v, dtype=float) for v in values]
    shape = np.broadcast_shapes(*(a.shape for a in arrays))
    return [np.broadcast_to(a, shape).reshape(-1) for a in arrays], shape


def closest_reachable_m(relative_ne_m, intruder_velocity_ne_m_s, own_speed_m_s, horizon_s) -> np.ndarray:
    """How close (metres) an ownship flying anywhere at ``own_speed_m_s`` can come to each intruder
    within ``horizon_s`` seconds: ``min over t in [0, T] of |r0 + v t| - w t`` (negative: it can reach it;
    :func:`kernels.closest_reachable`). ``relative_ne_m`` is the intruder seen from the ownship, (..., 2)."""
    r = np.asarray(relative_ne_m, dtype=float)
    v = np.asarray(intruder_velocity_ne_m_s, dtype=float)
    flat, shape = _elements(r[..., 0], r[..., 1], v[..., 0], v[..., 1], own_speed_m_s, horizon_s)
    return compiled().closest_reachable_of_elements(*flat).reshape(shape)


def vertical_threat(own_alt_m, intruder_alt_m, vertical_separation_m, own_climb_m_s=0.0,
                    intruder_climb_m_s=0.0, horizon_s=0.0) -> np.ndarray:
    """Whether intruders come within ``vertical_separation_m`` vertically in [0, horizon_s] seconds
    (:func:`kernels.vertically_close`). Altitudes in metres, climb rates in m/s; every argument broadcasts.
    With ``horizon_s = 0`` this is the plain gate on the current altitude difference."""
    flat, shape = _elements(own_alt_m, intruder_alt_m, vertical_separation_m, own_climb_m_s, intruder_climb_m_s,
                            horizon_s)
    return compiled().vertically_close_of_elements(*flat).reshape(shape)

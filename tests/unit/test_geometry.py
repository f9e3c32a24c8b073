"""The ellipse-zone geometry: contact points, tangent cones, entry times, gating.

These test :mod:`companion.core.geometry`, the one implementation the resolvers use
(``cone`` through :mod:`companion.core.detection`, ``paper`` directly)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.core.geometry import (
    bearing,
    blocked_cone,
    closest_reachable_m,
    contact_points,
    ellipse_zones,
    ray_entry_time,
    unit_vector,
    vertical_threat,
    wrap_angle,
    zone_distance_sq,
)

coord = st.floats(-5000, 5000)
speed = st.floats(0.5, 60)
angle = st.floats(-math.pi, math.pi)
r1 = st.floats(20, 500)
ratio = st.floats(0.1, 1.0)
margin = st.floats(0, 50)


def entry(zones, start_ne_m, velocity_ne_m_s):
    """:func:`ray_entry_time` of NE vectors (relative start and velocity, shaped (N, ..., 2))."""
    return ray_entry_time(zones, zones.axis_components(start_ne_m), zones.axis_components(velocity_ne_m_s))


def boundary_points(zones, count=3600):
    """Points on each zone boundary, (N, count, 2)."""
    theta = np.linspace(-math.pi, math.pi, count, endpoint=False)
    u, w = zones.axis_along_ne, zones.axis_across_ne
    a, b = zones.semi_major_m[:, None, None], zones.semi_minor_m[:, None, None]
    return (zones.center_ne_m[:, None, :] + a * np.cos(theta)[None, :, None] * u[:, None, :]
            + b * np.sin(theta)[None, :, None] * w[:, None, :])


@st.composite
def zones_and_normal(draw, n=3):
    pos = np.array([[draw(coord), draw(coord)] for _ in range(n)])
    vel = np.array(draw(st.lists(st.tuples(angle, speed), min_size=n, max_size=n)))
    vel = np.stack([vel[:, 1] * np.cos(vel[:, 0]), vel[:, 1] * np.sin(vel[:, 0])], axis=-1)
    a = draw(r1)
    zones = ellipse_zones(pos, vel, a, a * draw(ratio), draw(margin))
    g = unit_vector(draw(angle)) * draw(st.floats(0.1, 10))
    return zones, g


@settings(max_examples=200, deadline=None)
@given(zones_and_normal())
def test_contact_points_lie_on_the_boundary(zn):
    zones, g = zn
    x_min, x_max = contact_points(zones, g)
    np.testing.assert_allclose(zone_distance_sq(zones, x_min), 1.0, rtol=1e-9)
    np.testing.assert_allclose(zone_distance_sq(zones, x_max), 1.0, rtol=1e-9)


@settings(max_examples=200, deadline=None)
@given(zones_and_normal())
def test_contact_point_minimises_g_dot_x_over_the_zone(zn):
    zones, g = zn
    x_min, x_max = contact_points(zones, g)
    samples = boundary_points(zones) @ g  # (N, count)
    scale = np.abs(g).max() * (zones.semi_major_m + np.abs(zones.center_ne_m).max())
    assert np.all(x_min @ g <= samples.min(axis=1) + 1e-9 * scale)
    assert np.all(x_max @ g >= samples.max(axis=1) - 1e-9 * scale)
    # The sampled minimum comes within the sampling error of the closed form.
    np.testing.assert_allclose(samples.min(axis=1), x_min @ g, atol=1e-4 * scale.max())


def test_contact_points_of_an_axis_aligned_ellipse():
    # Intruder flying east: major axis east-west (a = 140), minor north-south (b = 80).
    zones = ellipse_zones([[100.0, 50.0]], [[0.0, 10.0]], 120.0, 60.0, 20.0)
    x_min, x_max = contact_points(zones, [1.0, 0.0])  # g = north
    np.testing.assert_allclose(x_min, [[20.0, 50.0]])
    np.testing.assert_allclose(x_max, [[180.0, 50.0]])
    x_min, x_max = contact_points(zones, [0.0, 1.0])  # g = east
    np.testing.assert_allclose(x_min, [[100.0, -90.0]])


def test_shape_matrix_matches_the_zone_frame():
    zones = ellipse_zones([[0.0, 0.0], [10.0, -5.0]], [[3.0, 4.0], [-1.0, 0.0]], 100.0, 40.0, 10.0)
    x = np.array([[30.0, -20.0], [50.0, 60.0]])
    rel = x - zones.center_ne_m
    quad = np.einsum("ni,nij,nj->n", rel, zones.shape_matrix(), rel)
    np.testing.assert_allclose(quad, zone_distance_sq(zones, x))


@settings(max_examples=100, deadline=None)
@given(zones_and_normal(n=1), coord, coord)
def test_blocked_cone_edges_are_tangent(zn, own_n, own_e):
    zones, _ = zn
    own = np.array([own_n, own_e])
    if zone_distance_sq(zones, own)[0] <= 1.05:
        return  # inside or on the zone: blocked all round
    cone = blocked_cone(zones, own)
    left, width = cone.left_rad[0], cone.width_rad[0]
    assert 0 < width < math.pi
    for edge in (left, left + width):
        direction = unit_vector(edge)
        # Along the tangent line, the closest point of the ray to the zone touches it.
        t = np.linspace(0, 20000, 200001)
        along = zone_distance_sq(zones.scaled(1.0), own + t[:, None] * direction).min()
        assert along == pytest.approx(1.0, abs=2e-3)
    still = np.zeros((1, 1, 2))
    inside_dirs = unit_vector(np.array([left + 0.02 * width, left + 0.5 * width, left + 0.98 * width]))
    outside_dirs = unit_vector(np.array([left - 0.02, left + width + 0.02]))
    hit = entry(zones, (own - zones.center_ne_m)[:, None, :] + still, inside_dirs[None] * 10.0)
    miss = entry(zones, (own - zones.center_ne_m)[:, None, :] + still, outside_dirs[None] * 10.0)
    assert np.isfinite(hit).all() and np.isinf(miss).all()
    assert cone.contains(np.array([left + 0.5 * width]))[0]


def test_blocked_cone_inside_a_zone_blocks_everything():
    zones = ellipse_zones([[0.0, 0.0]], [[10.0, 0.0]], 120.0, 60.0, 20.0)
    cone = blocked_cone(zones, [10.0, 5.0])
    assert cone.width_rad[0] == pytest.approx(2 * math.pi)
    assert cone.contains(np.array([1.0]))[0]


def test_ray_entry_time_head_on():
    zones = ellipse_zones([[0.0, 0.0]], [[-10.0, 0.0]], 120.0, 60.0, 20.0)  # a = 140 along north
    # Ownship 1140 m south of the centre closing at 20 + 10 m/s: enters after 1000 / 30 s.
    t = entry(zones, np.array([[[-1140.0, 0.0]]]), np.array([[[30.0, 0.0]]]))
    assert t[0, 0] == pytest.approx(1000.0 / 30.0)
    # Moving away: never; inside moving outward: not blocked; inside moving in: now.
    assert np.isinf(entry(zones, np.array([[[-1140.0, 0.0]]]), np.array([[[-30.0, 0.0]]])))[0, 0]
    assert np.isinf(entry(zones, np.array([[[-10.0, 0.0]]]), np.array([[[-5.0, 0.0]]])))[0, 0]
    assert entry(zones, np.array([[[-10.0, 0.0]]]), np.array([[[5.0, 0.0]]]))[0, 0] == 0.0


@settings(max_examples=200, deadline=None)
@given(zones_and_normal(n=2), coord, coord, angle, speed, st.floats(0, 200))
def test_ray_entry_time_is_the_first_time_inside(zn, own_n, own_e, course, v, t_probe):
    # Against the definition: the zone-distance of the moving point first reaches 1 at the entry time.
    zones, _ = zn
    start = np.array([own_n, own_e]) - zones.center_ne_m  # (N, 2)
    velocity = np.broadcast_to(unit_vector(course) * v, start.shape)
    t = entry(zones, start, velocity)
    if zone_distance_sq(zones, zones.center_ne_m + start).min() <= 1.0:
        return  # starting inside: covered by the head-on case
    for i in range(len(zones)):
        one = ellipse_zones(zones.center_ne_m[i], zones.velocity_ne_m_s[i], zones.semi_major_m[i],
                            zones.semi_minor_m[i], 0.0)
        path = lambda time: zone_distance_sq(one, zones.center_ne_m[i] + start[i] + velocity[i] * time)[0]  # noqa: E731
        if np.isfinite(t[i]):
            assert path(t[i]) == pytest.approx(1.0, rel=1e-6)
            assert path(t[i] * (1 - 1e-6)) > 1.0 - 1e-9
        else:
            assert path(t_probe) > 1.0 - 1e-9


@settings(max_examples=200, deadline=None)
@given(zones_and_normal(n=2), coord, coord, angle, speed, st.floats(0.0, 0.05), st.floats(0.0, 30.0))
def test_a_growing_zone_is_entered_when_the_grown_zone_first_holds_the_point(zn, own_n, own_e, course, v, g, t0):
    """Growth g (1/s): the zone at time t is the zone scaled by 1 + g t; a ray that starts t0 ahead of now
    enters it at the first t with zone distance (1 + g (t0 + t))^2, never later than the zone at rest."""
    zones, _ = zn
    start = np.array([own_n, own_e]) - zones.center_ne_m
    velocity = np.broadcast_to(unit_vector(course) * v, start.shape)
    growing = zones.growing(g)
    s0 = 1.0 + g * t0
    if (zone_distance_sq(zones, zones.center_ne_m + start) <= s0 * s0).any():
        return  # starting inside: the head-on cases
    t = ray_entry_time(growing, growing.axis_components(start), growing.axis_components(velocity), t0)
    t_rest = entry(zones, start, velocity)
    for i in range(len(zones)):
        def excess(time):
            d = zone_distance_sq(zones.take(np.array([i])), zones.center_ne_m[i] + start[i] + velocity[i] * time)[0]
            return d - (s0 + g * time) ** 2
        if np.isfinite(t[i]):
            assert abs(excess(t[i])) <= 1e-6 * (s0 + g * t[i]) ** 2
            assert excess(t[i] * (1 - 1e-6)) > -1e-9
        assert t[i] <= t_rest[i] * (1 + 1e-9)  # growth never delays an entry


def test_a_zone_growing_faster_than_the_point_recedes_catches_it():
    zones = ellipse_zones([[0.0, 0.0]], [[0.0, 0.0]], 100.0, 100.0, 0.0).growing(0.1)  # +10 m/s on 100 m
    start, away = np.array([[500.0, 0.0]]), np.array([[5.0, 0.0]])  # 5 m/s away, the edge comes at 10 m/s
    t = ray_entry_time(zones, zones.axis_components(start), zones.axis_components(away))
    assert t[0] == pytest.approx(80.0)  # 100 (1 + 0.1 t) = 500 + 5 t
    moved = zones.moved(10.0)  # ten seconds on: twice the size, growing on at the same 10 m/s
    assert moved.semi_major_m[0] == pytest.approx(200.0) and moved.growth_per_s[0] * 200.0 == pytest.approx(10.0)


def test_zones_over_a_batch_of_encounters_equal_zones_of_each():
    # (E, N) zones behave as E sets of (N,) zones: the resolver flies encounters in lockstep.
    rng = np.random.default_rng(11)
    pos, vel = rng.uniform(-1000, 1000, (3, 4, 2)), rng.uniform(-20, 20, (3, 4, 2))
    vel[1, 2] = 0.0  # a stationary one
    batch = ellipse_zones(pos, vel, 120.0, 60.0, 20.0).scaled(np.array([[1.0], [1.05], [2.0]]))
    point = rng.uniform(-1000, 1000, (3, 1, 2))
    start, velocity = rng.uniform(-500, 500, (3, 4, 5, 2)), rng.uniform(-30, 30, (3, 4, 5, 2))
    t_batch = entry(batch, start, velocity)
    for e, factor in enumerate((1.0, 1.05, 2.0)):
        row = ellipse_zones(pos[e], vel[e], 120.0, 60.0, 20.0).scaled(factor)
        np.testing.assert_array_equal(zone_distance_sq(batch, point)[e], zone_distance_sq(row, point[e]))
        np.testing.assert_array_equal(t_batch[e], entry(row, start[e], velocity[e]))
        np.testing.assert_array_equal(contact_points(batch, [1.0, 2.0])[0][e], contact_points(row, [1.0, 2.0])[0])
        np.testing.assert_allclose(batch.shape_matrix()[e], row.shape_matrix())
    moved = batch.moved(np.array([0.0, 1.0, 10.0]))
    np.testing.assert_allclose(moved.center_ne_m[2], pos[2] + 10.0 * vel[2])
    np.testing.assert_array_equal(batch.take(np.array([1])).center_ne_m, pos[1:2])


@pytest.mark.parametrize("own_alt, intr_alt, own_climb, intr_climb, horizon, expected", [
    (100, 150, 0, 0, 0, True),
    (100, 201, 0, 0, 0, False),
    (100, -1, 0, 0, 0, False),
    (100, 300, 0, -5, 60, True),   # descends through our level within the horizon
    (100, 300, 0, 5, 60, False),   # climbs away
    (100, 250, 2, 0, 60, True),    # we climb towards it
])
def test_vertical_threat(own_alt, intr_alt, own_climb, intr_climb, horizon, expected):
    assert bool(vertical_threat(own_alt, intr_alt, 100.0, own_climb, intr_climb, horizon)) is expected


@given(angle)
def test_wrap_angle_range_and_bearing(a):
    w = wrap_angle(a + 6 * math.pi)
    assert -math.pi <= w < math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert bearing(unit_vector(a)) == pytest.approx(wrap_angle(a), abs=1e-9) or abs(abs(a) - math.pi) < 1e-9


def test_stationary_intruder_zone_lies_north_south():
    zones = ellipse_zones([[0.0, 0.0]], [[0.0, 0.0]], 120.0, 60.0, 0.0)
    np.testing.assert_allclose(zones.axis_along_ne, [[1.0, 0.0]])


@settings(max_examples=300, deadline=None)
@given(coord, coord, st.floats(-60, 60), st.floats(-60, 60), st.floats(0.5, 40), st.floats(1, 200))
def test_closest_reachable_is_the_minimum_over_the_horizon(rn, re, vn, ve, w, horizon):
    got = closest_reachable_m(np.array([rn, re]), np.array([vn, ve]), w, horizon)
    t = np.linspace(0, horizon, 20001)
    sampled = np.hypot(rn + vn * t, re + ve * t) - w * t
    assert got <= sampled.min() + 1e-6
    # Between samples the function moves at most |v| + w per second: that bounds the sampling error.
    step = t[1] - t[0]
    assert got >= sampled.min() - (math.hypot(vn, ve) + w) * step - 1e-6

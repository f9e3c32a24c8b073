"""Detection (:mod:`companion.core.detection`): threats and zone entry times along turning paths.

The entry times are checked against their definition by flying the same path (the turn as
chords, then the straight line) in small time steps beside the moving zone; the threat filter
against the entry times it is meant to bound.
"""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.core import detection
from companion.core.geometry import ellipse_zones, ray_entry_time, unit_vector, wrap_angle, zone_distance_sq
from companion.core.resolvers import OwnshipKinematics, ResolverParams, RouteTarget, Traffic

PARAMS = ResolverParams()
PIECES = 4


def own_batch(north, east, heading, speed, turn_deg):
    return OwnshipKinematics(np.array([[north, east]]), np.array([100.0]),
                             speed * unit_vector(np.array([heading])), np.zeros(1), np.array([heading]),
                             np.array([speed]), np.array([math.radians(turn_deg)]))


def traffic_batch(intruders):
    a = np.asarray(intruders, dtype=float).reshape(1, -1, 4)
    n = a.shape[1]
    return Traffic(a[..., :2], np.full((1, n), 100.0), a[..., 2:], np.zeros((1, n)), np.ones((1, n), bool))


def flown(own, heading, times):
    """Where the ownship is at ``times`` (T,) on the modelled path: PIECES chords of the turn, then straight."""
    h0, v, rate = own.heading_rad[0], own.speed_m_s[0], own.turn_rate_rad_s[0]
    piece = float(wrap_angle(heading - h0)) / PIECES
    piece_s = abs(piece) / rate
    half = abs(piece) / 2
    chord_v = v * (math.sin(half) / half if half > 1e-6 else 1.0)
    p = np.broadcast_to(own.position_ne_m[0], (len(times), 2)).copy()
    for k in range(PIECES):
        dt = np.clip(times - k * piece_s, 0.0, piece_s)
        p += chord_v * dt[:, None] * unit_vector(h0 + (k + 0.5) * piece)
    return p + v * np.maximum(times - PIECES * piece_s, 0.0)[:, None] * unit_vector(heading)


vel = st.floats(-25, 25)


@settings(max_examples=150, deadline=None)
@given(st.floats(0, 60), st.floats(-250, 250), st.floats(-250, 250), vel, vel, st.floats(-math.pi, math.pi),
       st.floats(-3.0, 3.0), st.floats(8, 25), st.floats(3, 25), st.sampled_from([1.0, 1.05]))
def test_entry_time_is_the_first_time_the_flown_path_is_inside(t_cpa, miss_n, miss_e, vn, ve, h0, turn, speed, rate,
                                                              inflation):
    # The intruder would pass within (miss_n, miss_e) of the ownship flying straight on at t_cpa:
    # most of the turns below enter its zone, some graze it, some miss.
    own = own_batch(0.0, 0.0, h0, speed, rate)
    n, e = speed * t_cpa * unit_vector(h0) + np.array([miss_n, miss_e]) - np.array([vn, ve]) * t_cpa
    zones = detection.intruder_zones(traffic_batch([(n, e, vn, ve)]), PARAMS).scaled(inflation)
    if detection.inside(own, zones)[0, 0]:
        return  # starting inside: "leaving" is not blocked, a different rule (test_geometry)
    heading = h0 + turn
    t_entry = detection.entry_times(own, zones, np.array([[heading]]), PIECES)[0, 0, 0]
    # In the intruder's frame: the zone held where it starts, the path less the intruder's motion.
    zone = ellipse_zones(np.array([n, e]), np.array([vn, ve]), PARAMS.r1_m * inflation, PARAMS.r2_m * inflation,
                         PARAMS.margin_m * inflation)

    def depth(times):
        return zone_distance_sq(zone, flown(own, heading, times) - np.array([vn, ve]) * times[:, None])

    times = np.linspace(0.0, 300.0, 30001)
    before = times < t_entry  # all of them when it never enters
    assert (depth(times[before]) > 1.0 - 1e-6).all()
    if np.isfinite(t_entry):
        assert depth(np.array([t_entry]))[0] == pytest.approx(1.0, abs=1e-6)


@settings(max_examples=200, deadline=None)
@given(st.floats(0, 60), st.floats(-200, 200), st.floats(-200, 200), vel, vel, st.floats(-math.pi, math.pi),
       st.floats(-3.0, 3.0), st.floats(-300, 300), st.floats(-10, 10), st.floats(-5, 5), st.floats(60, 400),
       st.sampled_from([1.0, 1.05]), st.sampled_from([0.0, 0.01, 0.05]))
def test_entry_into_the_3d_zone_is_the_first_time_inside_the_ellipsoid_and_its_slab(
        t_cpa, miss_n, miss_e, vn, ve, h0, turn, height_m, intruder_climb, own_climb, r3_m, inflation, growth):
    # The zone of an intruder height_m below (or above), climbing at intruder_climb, the ownship climbing
    # at own_climb: the ellipsoid of semi-axes (r1 + margin, r2 + margin, r3) cut at 100 m + margin above
    # and below, both moving with the intruder; the ellipsoid (not the slab) growing by ``growth`` of its
    # size a second.
    params = dataclasses.replace(PARAMS, r3_m=r3_m)
    own = dataclasses.replace(own_batch(0.0, 0.0, h0, 20.0, 6.0), climb_m_s=np.array([own_climb]))
    n, e = 20.0 * t_cpa * unit_vector(h0) + np.array([miss_n, miss_e]) - np.array([vn, ve]) * t_cpa
    traffic = dataclasses.replace(traffic_batch([(n, e, vn, ve)]), alt_m=np.array([[100.0 + height_m]]),
                                  climb_m_s=np.array([[intruder_climb]]))
    zones = detection.intruder_zones(traffic, params).scaled(inflation)
    if growth:
        zones = zones.growing(growth)
    heading = h0 + turn
    t_entry = detection.entry_times(own, zones, np.array([[heading]]), PIECES)[0, 0, 0]
    zone = ellipse_zones(np.array([n, e]), np.array([vn, ve]), PARAMS.r1_m * inflation, PARAMS.r2_m * inflation,
                         PARAMS.margin_m * inflation)
    times = np.linspace(0.0, 300.0, 30001)
    height = (own_climb - intruder_climb) * times - height_m  # the ownship above the intruder
    horizontal = zone_distance_sq(zone, flown(own, heading, times) - np.array([vn, ve]) * times[:, None])
    depth = (horizontal + (height / (r3_m * inflation)) ** 2) / (1.0 + growth * times) ** 2
    in_slab = np.abs(height) <= (PARAMS.vertical_separation_m + PARAMS.margin_m) * inflation
    inside = (depth <= 1.0) & in_slab
    if abs(depth[0] - 1.0) > 1e-9:  # exactly on the boundary either answer is right
        assert detection.inside(own, zones)[0, 0] == inside[0]
    if inside[0] or not depth[0] > 1.0 + 1e-9:
        return  # starting inside: "leaving" is not blocked, a different rule
    if t_entry < times[-1]:
        assert not inside[times < t_entry - 0.02].any()
        near = np.abs(times - t_entry) <= 0.02
        # there, or grazing it (touching the boundary between two samples)
        assert inside[near].any() or (depth[near].min() <= 1.0 + 1e-3 and in_slab[near].any())
    else:  # never inside, or only after the time sampled (a graze shorter than the sampling aside)
        assert inside.sum() <= 2


@settings(max_examples=150, deadline=None)
@given(st.floats(0, 60), st.floats(-250, 250), st.floats(-250, 250), vel, vel, st.floats(-math.pi, math.pi),
       st.floats(-3.0, 3.0), st.floats(3, 25), st.floats(0, 50), st.floats(1, 60) | st.just(math.inf))
def test_a_zone_that_exists_for_a_while_is_entered_when_the_path_is_first_inside_it_then(
        t_cpa, miss_n, miss_e, vn, ve, h0, turn, rate, opens_s, lasts_s):
    # One piece of a turning intruder's predicted path: its zone exists from opens_s for lasts_s;
    # being inside it when it appears counts as entering it then.
    if opens_s == 0.0 and math.isinf(lasts_s):
        return  # a zone that always exists: the ordinary rules (a path leaving it is not blocked)
    own = own_batch(0.0, 0.0, h0, 20.0, rate)
    n, e = 20.0 * t_cpa * unit_vector(h0) + np.array([miss_n, miss_e]) - np.array([vn, ve]) * t_cpa
    zones = detection.intruder_zones(traffic_batch([(n, e, vn, ve)]), PARAMS)
    window = np.array([[[opens_s, opens_s + lasts_s]]])
    zones = dataclasses.replace(zones, window_s=window)
    heading = h0 + turn
    t_entry = detection.entry_times(own, zones, np.array([[heading]]), PIECES)[0, 0, 0]
    zone = ellipse_zones(np.array([n, e]), np.array([vn, ve]), PARAMS.r1_m, PARAMS.r2_m, PARAMS.margin_m)
    times = np.linspace(0.0, 300.0, 30001)
    depth = zone_distance_sq(zone, flown(own, heading, times) - np.array([vn, ve]) * times[:, None])
    exists = (times >= opens_s) & (times <= opens_s + lasts_s)
    inside = (depth <= 1.0) & exists
    if inside[0]:  # inside a zone that exists now: the ordinary rules (a path leaving it is not blocked)
        pass
    elif np.isfinite(t_entry):
        assert not inside[times < t_entry - 0.02].any()
        # At the entry time itself: on or inside the boundary, and the zone there (the samples near it
        # may all miss a graze, or a path that is inside only as the zone appears).
        at = np.array([t_entry])
        assert zone_distance_sq(zone, flown(own, heading, at) - np.array([vn, ve]) * at[:, None])[0] <= 1.0 + 1e-6
        assert opens_s - 1e-9 <= t_entry <= opens_s + lasts_s + 1e-9
    else:  # never inside while it exists (a graze shorter than the sampling aside)
        assert not inside[1:-1].any() or inside.sum() <= 2
    assert detection.inside(own, zones)[0, 0] == (opens_s == 0.0 and zone_distance_sq(zone, own.position_ne_m)[0] <= 1.0)


def test_straight_ahead_is_the_plain_relative_ray():
    rng = np.random.default_rng(4)
    own = own_batch(10.0, -20.0, 0.7, 18.0, 12.0)
    intruders = [(*rng.uniform(-1500, 1500, 2), *rng.uniform(-25, 25, 2)) for _ in range(20)]
    tr = traffic_batch(intruders)
    zones = detection.intruder_zones(tr, PARAMS)
    got = detection.entry_times(own, zones, own.heading_rad[:, None], PIECES)[..., 0]
    start = own.position_ne_m[:, None, :] - tr.position_ne_m
    velocity = own.velocity_ne_m_s[:, None, :] - tr.velocity_ne_m_s
    want = ray_entry_time(zones, zones.axis_components(start), zones.axis_components(velocity))
    assert np.isfinite(want).sum() >= 2  # some of them are in the way
    np.testing.assert_allclose(got, want, rtol=1e-9)


def random_batch(rng, e: int, n: int, spread_m: float, valid: np.ndarray):
    """E random ownships near the origin and N random intruders each within ``spread_m``, and the headings."""
    heading = rng.uniform(-math.pi, math.pi, e)
    speed = rng.uniform(8, 25, e)
    own = OwnshipKinematics(rng.uniform(-200, 200, (e, 2)), rng.uniform(60, 150, e),
                            speed[:, None] * unit_vector(heading), np.zeros(e), heading, speed,
                            np.radians(rng.uniform(3, 25, e)))
    tr = Traffic(rng.uniform(-spread_m, spread_m, (e, n, 2)), rng.uniform(60, 150, (e, n)),
                 rng.uniform(-30, 30, (e, n, 2)), np.zeros((e, n)), valid)
    return own, tr, heading


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_threats_include_every_intruder_that_blocks_some_heading(seed):
    rng = np.random.default_rng(seed)
    own, tr, heading = random_batch(rng, 8, 12, 4000.0, rng.random((8, 12)) < 0.9)
    inflation = 1.05
    threat = detection.threats(own, tr, PARAMS, inflation)
    headings = heading[:, None] + np.radians(np.arange(-180, 180, 5))[None]
    entry = detection.entry_times(own, detection.intruder_zones(tr, PARAMS).scaled(inflation), headings, PIECES)
    blocks = (entry < PARAMS.lookahead_s).any(axis=2)
    seen = detection.in_detection_range(own, tr, PARAMS)
    assert not (blocks & seen & ~threat).any()


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["plain", "growing", "windowed"]))
def test_masked_entry_times_are_the_unmasked_ones_bit_for_bit(seed, kind):
    # The resolver asks only for its threats: the same numbers, inf elsewhere.
    rng = np.random.default_rng(seed)
    e, n = 6, 9
    own, tr, heading = random_batch(rng, e, n, 1500.0, np.ones((e, n), bool))
    zones = detection.intruder_zones(tr, PARAMS)
    if kind == "growing":
        zones = zones.growing(rng.uniform(0.0, 0.05, (e, n)))
    elif kind == "windowed":
        opens = rng.choice([0.0, 5.0, 20.0], (e, n))
        zones = dataclasses.replace(zones, window_s=np.stack([opens, opens + rng.choice([10.0, np.inf], (e, n))], -1))
    mask = rng.random((e, n)) < 0.4
    headings = heading[:, None] + np.radians(np.arange(-180, 180, 5))[None]
    want = np.where(mask[..., None], detection.entry_times(own, zones, headings, PIECES), np.inf)
    np.testing.assert_array_equal(detection.entry_times(own, zones, headings, PIECES, mask), want)
    route = RouteTarget(heading, own.position_ne_m + 800.0 * unit_vector(heading), heading + 1.0)
    want = np.where(mask, detection.route_entry_times(own, zones, route, 90.0, PIECES), np.inf)
    np.testing.assert_array_equal(detection.route_entry_times(own, zones, route, 90.0, PIECES, mask=mask), want)


def test_route_entry_looks_past_the_waypoint():
    # An intruder sitting on the next leg (east of the waypoint), nowhere near the first one (north).
    own = own_batch(0.0, 0.0, 0.0, 20.0, 15.0)
    zones = detection.intruder_zones(traffic_batch([(1000.0, 700.0, 0.0, 0.0)]), PARAMS)
    straight = detection.entry_times(own, zones, own.heading_rad[:, None], PIECES)[..., 0]
    assert np.isinf(straight).all()
    last_leg = RouteTarget(np.zeros(1), np.array([[1000.0, 0.0]]), np.full(1, np.nan))
    np.testing.assert_array_equal(detection.route_entry_times(own, zones, last_leg, 90.0, PIECES), straight)
    # Beyond the lookahead the waypoint is not reached: the leg's heading, whether it is the last or not.
    np.testing.assert_array_equal(detection.route_entry_times(own, zones, last_leg, 45.0, PIECES), straight)
    dogleg = RouteTarget(np.zeros(1), np.array([[1000.0, 0.0]]), np.full(1, math.pi / 2))
    t = detection.route_entry_times(own, zones, dogleg, 90.0, PIECES)[0, 0]
    # 50 s to the waypoint, then (700 - 80) m at 20 m/s: a stationary zone lies north-south, so
    # eastwards it reaches r2 + margin = 80 m from its centre.
    assert t == pytest.approx(50.0 + 620.0 / 20.0)
    # Beyond the lookahead the turn is not looked at.
    assert np.isinf(detection.route_entry_times(own, zones, dogleg, 45.0, PIECES)).all()


def test_route_entry_ends_at_the_last_waypoint_and_holds_there():
    # The route ends 1000 m north (50 s). An intruder crossing the leg's line 600 m beyond the waypoint
    # (at 80 s, when flying on would meet it) is nothing to the route; one crossing the waypoint itself
    # at 70 s, after the ownship has arrived and holds there, is.
    own = own_batch(0.0, 0.0, 0.0, 20.0, 15.0)
    last_leg = RouteTarget(np.zeros(1), np.array([[1000.0, 0.0]]), np.full(1, np.nan))
    beyond = detection.intruder_zones(traffic_batch([(1600.0, -1600.0, 0.0, 20.0)]), PARAMS)
    assert np.isfinite(detection.entry_times(own, beyond, own.heading_rad[:, None], PIECES)).all()
    assert np.isinf(detection.route_entry_times(own, beyond, last_leg, 90.0, PIECES)).all()
    at_waypoint = detection.intruder_zones(traffic_batch([(1000.0, -1400.0, 0.0, 20.0)]), PARAMS)
    t = detection.route_entry_times(own, at_waypoint, last_leg, 90.0, PIECES)[0, 0]
    # Its zone, moving east along its major axis (r1 + margin = 140 m), reaches the waypoint 140 m early.
    assert t == pytest.approx((1400.0 - 140.0) / 20.0)


def test_vertical_and_range_gates():
    own = own_batch(0.0, 0.0, 0.0, 20.0, 15.0)
    tr = Traffic(np.array([[[1500.0, 0.0], [2500.0, 0.0], [1500.0, 0.0]]]), np.array([[100.0, 100.0, 300.0]]),
                 np.array([[[-20.0, 0.0], [-20.0, 0.0], [-20.0, 0.0]]]), np.array([[0.0, 0.0, -5.0]]),
                 np.ones((1, 3), bool))
    # Beyond the detection range: not seen. 200 m above but descending through our level: a threat,
    # though not in the paper's gate on the current altitude.
    np.testing.assert_array_equal(detection.threats(own, tr, PARAMS), [[True, False, True]])
    np.testing.assert_array_equal(detection.in_detection_range(own, tr, PARAMS), [[True, False, False]])

"""Geodetic <-> local frames: round trips, known distances, vectorisation."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.core import frames
from companion.core.frames import Origin

DELFT = Origin.from_degrees(52.0705, 4.3007, 10.0)


def test_origin_maps_to_zero():
    np.testing.assert_allclose(frames.geodetic_to_ned(DELFT.lat_rad, DELFT.lon_rad, DELFT.alt_m, DELFT),
                               [0.0, 0.0, 0.0], atol=1e-6)
    lat, lon, alt = frames.local_to_geodetic(0.0, 0.0, 0.0, DELFT)
    assert (float(lat), float(lon), float(alt)) == pytest.approx((DELFT.lat_rad, DELFT.lon_rad, DELFT.alt_m), abs=1e-9)


def test_ecef_known_point():
    # On the equator at the prime meridian the ECEF x is the semi-major axis.
    np.testing.assert_allclose(frames.geodetic_to_ecef(0.0, 0.0, 0.0), [frames.WGS84_A_M, 0.0, 0.0], atol=1e-6)
    # At the pole z is the semi-minor axis.
    np.testing.assert_allclose(frames.geodetic_to_ecef(math.pi / 2, 0.0, 0.0), [0.0, 0.0, frames.WGS84_B_M], atol=1e-6)


def test_small_offsets_match_the_radii_of_curvature():
    lat = DELFT.lat_rad
    s = math.sin(lat)
    meridian_m = frames.WGS84_A_M * (1 - frames.WGS84_E2) / (1 - frames.WGS84_E2 * s * s) ** 1.5
    normal_m = frames.WGS84_A_M / math.sqrt(1 - frames.WGS84_E2 * s * s)
    d = 1e-5  # rad, ~64 m
    north = frames.geodetic_to_ned(lat + d, DELFT.lon_rad, DELFT.alt_m, DELFT)[0]
    east = frames.geodetic_to_ned(lat, DELFT.lon_rad + d, DELFT.alt_m, DELFT)[1]
    assert north == pytest.approx((meridian_m + DELFT.alt_m) * d, rel=1e-4)
    assert east == pytest.approx((normal_m + DELFT.alt_m) * math.cos(lat) * d, rel=1e-4)


def test_tangent_plane_drops_below_a_constant_altitude():
    # 10 km east at the origin's altitude: the ground curves away below the plane (~7.8 m).
    lat, lon, alt = frames.local_to_geodetic(0.0, 10_000.0, 0.0, DELFT)
    ned = frames.geodetic_to_ned(lat, lon, alt, DELFT)
    assert float(alt) == pytest.approx(DELFT.alt_m, abs=1e-4)
    assert 7.0 < ned[2] < 8.5


@settings(max_examples=200, deadline=None)
@given(st.floats(-20_000, 20_000), st.floats(-20_000, 20_000), st.floats(-500, 5_000),
       st.floats(-80, 80), st.floats(-179, 179))
def test_local_round_trip(north, east, alt, lat0, lon0):
    origin = Origin.from_degrees(lat0, lon0, 30.0)
    lat, lon, a = frames.local_to_geodetic(north, east, alt, origin)
    back = frames.geodetic_to_local(lat, lon, a, origin)
    np.testing.assert_allclose(back, [north, east, alt], atol=1e-3)
    assert float(a) == pytest.approx(origin.alt_m + alt, abs=1e-3)


@settings(max_examples=100, deadline=None)
@given(st.floats(-50_000, 50_000), st.floats(-50_000, 50_000), st.floats(-5_000, 5_000))
def test_ned_round_trip(n, e, d):
    lat, lon, alt = frames.ned_to_geodetic([n, e, d], DELFT)
    np.testing.assert_allclose(frames.geodetic_to_ned(lat, lon, alt, DELFT), [n, e, d], atol=1e-3)


def test_vectorised_shapes_agree_with_scalars():
    north = np.array([[0.0, 100.0, -250.0], [3000.0, 1.0, 2.0]])
    east = np.array([50.0, -20.0, 700.0])
    lat, lon, alt = frames.local_to_geodetic(north, east, 120.0, DELFT)
    assert lat.shape == lon.shape == alt.shape == (2, 3)
    local = frames.geodetic_to_local(lat, lon, alt, DELFT)
    assert local.shape == (2, 3, 3)
    for i in range(2):
        for j in range(3):
            one = frames.geodetic_to_local(lat[i, j], lon[i, j], alt[i, j], DELFT)
            np.testing.assert_allclose(local[i, j], one, atol=1e-9)
    np.testing.assert_allclose(local[..., 1], np.broadcast_to(east, (2, 3)), atol=1e-3)

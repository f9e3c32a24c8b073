"""Geodetic (WGS-84) <-> local frames about an origin: pure numpy, vectorised.

Theory of operation
-------------------
Positions on the Earth are geodetic ``(lat_rad, lon_rad, alt_m)`` with the
altitude above the WGS-84 ellipsoid (we treat MAVLink's AMSL altitude as that
height; the geoid offset is the same for every point near the origin and
cancels). Two local frames are offered, both about an :class:`Origin`:

* **NED** (:func:`geodetic_to_ned`, :func:`ned_to_geodetic`): the exact local
  tangent plane. A point goes to Earth-centred Earth-fixed (ECEF) coordinates
  and is rotated into north-east-down axes at the origin. "Down" is along the
  origin's normal, so a point at constant altitude 10 km away is ~8 m *below*
  the plane.
* **Local level** (:func:`geodetic_to_local`, :func:`local_to_geodetic`):
  ``(north_m, east_m, alt_m)`` with north/east from the same tangent plane and
  ``alt_m`` the altitude above the origin's altitude. This is the frame of the
  scenarios, the vehicle models and the traces: altitude is what an altimeter
  reads, not a distance along the origin's normal. The inverse solves for the
  point on the plane's normal line whose altitude is the requested one.

Angles are radians; every function takes scalars or arrays (broadcast) and
returns arrays of the broadcast shape. No I/O, no MAVLink, no degrees.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

#: WGS-84 semi-major axis (m) and flattening.
WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared
_EP2 = WGS84_E2 / (1.0 - WGS84_E2)  # second eccentricity squared


@dataclass(frozen=True)
class Origin:
    """The origin of a local frame: geodetic latitude/longitude (rad) and altitude (m)."""

    lat_rad: float
    lon_rad: float
    alt_m: float = 0.0

    @classmethod
    def from_degrees(cls, lat_deg: float, lon_deg: float, alt_m: float = 0.0) -> Origin:
        """The config/MAVLink edge: an origin given in degrees."""
        return cls(float(np.radians(lat_deg)), float(np.radians(lon_deg)), float(alt_m))

    def ecef_m(self) -> np.ndarray:
        return self._ecef_m

    def rotation(self) -> np.ndarray:
        """The 3x3 matrix whose rows are the north, east and down unit vectors in ECEF."""
        return self._rotation

    # Every conversion needs both; the origin is frozen, so each is computed once (read-only arrays).
    @cached_property
    def _ecef_m(self) -> np.ndarray:
        return _read_only(geodetic_to_ecef(self.lat_rad, self.lon_rad, self.alt_m))

    @cached_property
    def _rotation(self) -> np.ndarray:
        sl, cl = np.sin(self.lat_rad), np.cos(self.lat_rad)
        so, co = np.sin(self.lon_rad), np.cos(self.lon_rad)
        return _read_only(np.array([
            [-sl * co, -sl * so, cl],
            [-so, co, 0.0],
            [-cl * co, -cl * so, -sl],
        ]))


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def geodetic_to_ecef(lat_rad, lon_rad, alt_m) -> np.ndarray:
    """ECEF coordinates ``[..., 3]`` (m) of geodetic points."""
    lat, lon, alt = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (lat_rad, lon_rad, alt_m)))
    sl = np.sin(lat)
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sl * sl)  # prime vertical radius
    x = (n + alt) * np.cos(lat) * np.cos(lon)
    y = (n + alt) * np.cos(lat) * np.sin(lon)
    z = (n * (1.0 - WGS84_E2) + alt) * sl
    return np.stack([x, y, z], axis=-1)


def ecef_to_geodetic(ecef_m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geodetic ``(lat_rad, lon_rad, alt_m)`` of ECEF points ``[..., 3]``.

    Bowring's parametric latitude followed by two Newton-like refinements:
    sub-millimetre everywhere outside the Earth's centre.
    """
    p3 = np.asarray(ecef_m, dtype=float)
    x, y, z = p3[..., 0], p3[..., 1], p3[..., 2]
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    beta = np.arctan2(z * WGS84_A_M, p * WGS84_B_M)
    for _ in range(3):
        lat = np.arctan2(z + _EP2 * WGS84_B_M * np.sin(beta) ** 3, p - WGS84_E2 * WGS84_A_M * np.cos(beta) ** 3)
        beta = np.arctan2((1.0 - WGS84_F) * np.sin(lat), np.cos(lat))
    sl, cl = np.sin(lat), np.cos(lat)
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sl * sl)
    # Height along the normal, well-conditioned at all latitudes.
    alt = p * cl + z * sl - WGS84_A_M * WGS84_A_M / n
    return lat, lon, alt


def geodetic_to_ned(lat_rad, lon_rad, alt_m, origin: Origin) -> np.ndarray:
    """Tangent-plane north-east-down coordinates ``[..., 3]`` (m) about ``origin``."""
    d = geodetic_to_ecef(lat_rad, lon_rad, alt_m) - origin.ecef_m()
    return d @ origin.rotation().T


def ned_to_geodetic(ned_m, origin: Origin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geodetic ``(lat_rad, lon_rad, alt_m)`` of tangent-plane NED points ``[..., 3]``."""
    ecef = np.asarray(ned_m, dtype=float) @ origin.rotation() + origin.ecef_m()
    return ecef_to_geodetic(ecef)


def geodetic_to_local(lat_rad, lon_rad, alt_m, origin: Origin) -> np.ndarray:
    """Local level ``[..., 3]`` = ``(north_m, east_m, alt_m above the origin)``."""
    ned = geodetic_to_ned(lat_rad, lon_rad, alt_m, origin)
    up = np.asarray(alt_m, dtype=float) - origin.alt_m
    return np.stack(np.broadcast_arrays(ned[..., 0], ned[..., 1], up), axis=-1)


def local_to_geodetic(north_m, east_m, alt_m, origin: Origin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`geodetic_to_local`: the point above ``(north, east)`` at that altitude.

    The point lies on the line through the tangent-plane point ``(north, east)``
    along the origin's down axis; its down coordinate is found by fixed-point
    iteration on the altitude (the map is nearly the identity, three steps
    reach sub-millimetre within hundreds of kilometres).
    """
    n, e, a = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (north_m, east_m, alt_m)))
    target = origin.alt_m + a
    # Curvature drop of the plane below the sphere as first guess.
    down = -a + (n * n + e * e) / (2.0 * WGS84_A_M)
    for _ in range(4):
        _lat, _lon, alt = ned_to_geodetic(np.stack([n, e, down], axis=-1), origin)
        down = down + (alt - target)
    return ned_to_geodetic(np.stack([n, e, down], axis=-1), origin)

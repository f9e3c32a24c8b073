"""The traffic table: ADS-B and cooperative MAVLink traffic in, projected tracks out. Pure.

Theory of operation
-------------------
Each track is keyed by where it came from: ``("adsb", icao)`` for an ADSB_VEHICLE
report, ``("mavlink", system_id)`` for GLOBAL_POSITION_INT from another MAVLink system
(cooperative traffic). :meth:`TrafficTable.ingest_adsb` keeps a report only when its
flags say the position (VALID_COORDS) and altitude (VALID_ALTITUDE) are valid, its
values are finite and in range, it is not our own ICAO address, its age (``tslc``) is
neither negative nor beyond ``stale_s``, and it does not jump from its track; every
dropped report is counted under exactly one reason in :attr:`TrafficTable.dropped`
(``accepted + sum(dropped.values())`` is the number of reports given).

Jumps. A report whose position is farther from its track's last one than
:data:`MAX_SPEED_M_S` allows in the time between them (plus :data:`JUMP_SLACK_M` of
position noise) is dropped as ``jump``: one garbled or spoofed report must not move a
threat kilometres away. It is kept aside, though: when :data:`JUMP_CONFIRM_REPORTS`
reports in a row agree with each other (each within reach of the one before) the track
is taken to have really moved (or its old position to have been the wrong one) and
starts again at the new position (counted in :attr:`TrafficTable.relocated`); and a
track whose last observation is older than ``stale_s`` is not compared at all. So a
real track is never frozen for longer than one report or ``stale_s``.

Time. The caller passes ``now_s`` (any monotonic clock, seconds). A report's
observation time is ``now_s - tslc_s`` (ADS-B "time since last communication"), so a
report that was already 2 s old when it arrived ages from 2 s. A track whose
observation is older than ``stale_s`` (default 5 s) is expired. :meth:`snapshot`
projects every live track along its velocity to the decision time and returns the
core's :class:`~companion.core.resolvers.Traffic` arrays, in the local frame about
``origin`` (north/east metres, altitude above the origin's altitude).

Velocity. Horizontal velocity comes from heading + horizontal speed when the report
has VALID_HEADING and VALID_VELOCITY; with only VALID_VELOCITY (a speed without a
direction) the direction is taken from the last two positions of the track, when they
are far enough apart in time, else the track is taken as still. Vertical velocity is
used only with VERTICAL_VELOCITY_VALID (ADS-B positive up). Successive reports' velocities are
smoothed (an exponential average, :data:`VELOCITY_SMOOTHING`); positions are taken as reported.

Size. At most ``max_tracks`` tracks are kept; when a new one would exceed that, the
farthest from the ownship (the new one included) is dropped (an old track: counted in
:attr:`TrafficTable.evicted`; the new one: ``table_full``). Ingest does dictionary
work only; the geodetic -> local conversion is done once per snapshot for all tracks
(vectorised), which is what lets the table take tens of thousands of reports a second.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from companion.core import frames
from companion.core.resolvers import Traffic
from companion.protocol import AdsbVehicle, GlobalPositionInt
from companion.protocol import constants as C

DEFAULT_STALE_S = 5.0
DEFAULT_MAX_TRACKS = 100
#: Reports faster than this are not believed (m/s); ADS-B encodes up to ~600 m/s anyway.
MAX_SPEED_M_S = 600.0
#: Altitudes outside this band (m, AMSL) are not believed.
ALT_RANGE_M = (-500.0, 20_000.0)
#: Two positions this far apart in time give a velocity when the report has no heading.
MIN_DIFF_DT_S = 0.3
#: Each report moves the track's velocity this fraction of the way to the reported one (an exponential
#: average: at 2 Hz a time constant of about 1 s, velocity noise divided by ~2), when the previous
#: report is at most VELOCITY_SMOOTHING_GAP_S old; after a longer gap the report is taken as it is.
VELOCITY_SMOOTHING = 0.4
VELOCITY_SMOOTHING_GAP_S = 3.0
#: Position noise allowed on top of MAX_SPEED_M_S between two reports (m): ADS-B positions are good to ~100 m
#: at NACp 7, and a report's time (tslc) to a second.
JUMP_SLACK_M = 250.0
#: Consecutive reports that must agree with each other before a track that jumped is believed to be there.
JUMP_CONFIRM_REPORTS = 2
_M_PER_DEG = 111_320.0


def track_label(key: tuple) -> str:
    """A track's name in reports: its ICAO address in hex, or ``sys<N>`` for a MAVLink system."""
    kind, ident = key
    return f"{ident:06X}" if kind == "adsb" else f"sys{ident}"


@dataclass(slots=True, kw_only=True)
class Track:
    """One intruder's latest report (degrees/AMSL as received) and what is derived from it."""

    key: tuple
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    velocity_north_m_s: float
    velocity_east_m_s: float
    climb_m_s: float
    observed_s: float  # when the position was true
    callsign: str = ""
    reports: int = 1
    velocity_known: bool = True  # False: no direction yet (taken as still)
    jumped: tuple | None = None  # (lat_deg, lon_deg, alt_m, observed_s, reports) of reports that jumped away

    @property
    def label(self) -> str:
        return track_label(self.key)


@dataclass(frozen=True, kw_only=True)
class TrafficSnapshot:
    """Live tracks projected to ``t_s``: the core's arrays plus who each slot is."""

    t_s: float
    traffic: Traffic
    keys: tuple
    labels: tuple[str, ...]
    age_s: np.ndarray  # (N,) age of each track's observation at t_s


class TrafficTable:
    """Tracks by source; see the module docstring.

    Parameters
    ----------
    origin:
        The local frame's origin (:class:`companion.core.frames.Origin`).
    own_icao:
        Our own ICAO address (reports of it are our own transponder, dropped).
    ignore_systems:
        MAVLink system ids whose GLOBAL_POSITION_INT is not traffic (our autopilot).
    """

    def __init__(self, origin: frames.Origin, own_icao: int | None = None, stale_s: float = DEFAULT_STALE_S,
                 max_tracks: int = DEFAULT_MAX_TRACKS, ignore_systems: frozenset[int] | set[int] = frozenset(),
                 cooperative: bool = True):
        if stale_s <= 0 or max_tracks < 1:
            raise ValueError("stale_s must be > 0 and max_tracks >= 1")
        self.origin = origin
        self.own_icao = own_icao
        self.stale_s = stale_s
        self.max_tracks = max_tracks
        self.ignore_systems = set(ignore_systems)
        self.cooperative = cooperative
        self.tracks: dict[tuple, Track] = {}
        self.accepted = 0
        self.dropped: Counter = Counter()
        self.expired = 0
        self.evicted = 0  # tracks dropped for a nearer new one (the report itself was accepted)
        self.relocated = 0  # tracks started again where consistent reports said they had jumped to
        self._own_lat_deg: float | None = None
        self._own_lon_deg: float | None = None
        self._cos_lat = math.cos(origin.lat_rad)
        self._farthest: Track | None = None
        self._farthest_d2 = 0.0
        self._last_expiry_s = -math.inf

    # --- input -------------------------------------------------------------------------

    def set_ownship(self, lat_deg: float, lon_deg: float) -> None:
        """Where we are, for "farthest first" when the table is full."""
        self._own_lat_deg, self._own_lon_deg = lat_deg, lon_deg
        self._cos_lat = math.cos(math.radians(lat_deg))
        self._farthest = None

    def ingest_adsb(self, rec: AdsbVehicle, now_s: float) -> bool:
        """Take one ADSB_VEHICLE report; False (and a counted reason) when it is dropped."""
        flags = rec.flags
        if not _finite(rec.lat_deg, rec.lon_deg, rec.altitude_m, rec.heading_deg, rec.horizontal_velocity_m_s,
                       rec.vertical_velocity_m_s, rec.tslc_s):
            return self._drop("not_finite")
        if not flags & C.ADSB_FLAGS_VALID_COORDS:
            return self._drop("no_valid_coords")
        if not flags & C.ADSB_FLAGS_VALID_ALTITUDE:
            return self._drop("no_valid_altitude")
        if rec.icao_address == 0:
            return self._drop("icao_zero")
        if self.own_icao is not None and rec.icao_address == self.own_icao:
            return self._drop("own_icao")
        lat, lon, alt = rec.lat_deg, rec.lon_deg, rec.altitude_m
        if lat == 0.0 and lon == 0.0:  # what a transponder without a fix sends
            return self._drop("no_position")
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return self._drop("bad_position")
        if not ALT_RANGE_M[0] <= alt <= ALT_RANGE_M[1]:
            return self._drop("bad_altitude")
        tslc = rec.tslc_s if rec.tslc_s is not None else 0.0
        if tslc < 0:
            return self._drop("future")
        if tslc > self.stale_s:
            return self._drop("stale")
        observed = now_s - tslc
        key = ("adsb", rec.icao_address)
        old = self.tracks.get(key)
        vn = ve = 0.0
        known = False
        speed = rec.horizontal_velocity_m_s
        if flags & C.ADSB_FLAGS_VALID_VELOCITY and speed is not None:
            if not 0.0 <= speed <= MAX_SPEED_M_S:
                return self._drop("bad_velocity")
            heading = rec.heading_deg
            if flags & C.ADSB_FLAGS_VALID_HEADING and heading is not None:
                if not 0.0 <= heading <= 360.0:
                    return self._drop("bad_heading")
                h = math.radians(heading)
                vn, ve = speed * math.cos(h), speed * math.sin(h)
                known = True
            elif old is not None and observed - old.observed_s >= MIN_DIFF_DT_S:
                dn = (lat - old.lat_deg) * _M_PER_DEG
                de = (lon - old.lon_deg) * _M_PER_DEG * self._cos_lat
                d = math.hypot(dn, de)
                if d > 1e-6:
                    vn, ve = speed * dn / d, speed * de / d
                    known = True
        climb = 0.0
        if flags & C.ADSB_FLAGS_VERTICAL_VELOCITY_VALID:
            climb = rec.vertical_velocity_m_s
            if not abs(climb) <= MAX_SPEED_M_S:
                return self._drop("bad_velocity")
        return self._store(key, old, lat, lon, alt, vn, ve, climb, observed, now_s, rec.callsign, known)

    def ingest_position(self, system_id: int, rec: GlobalPositionInt, now_s: float) -> bool:
        """GLOBAL_POSITION_INT from another MAVLink system: cooperative traffic."""
        if not self.cooperative or system_id in self.ignore_systems:
            return False
        lat, lon, alt = rec.lat_deg, rec.lon_deg, rec.alt_m
        if not _finite(lat, lon, alt, rec.velocity_north_m_s, rec.velocity_east_m_s, rec.velocity_down_m_s):
            return self._drop("not_finite")
        if lat == 0.0 and lon == 0.0:
            return self._drop("no_position")
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return self._drop("bad_position")
        if not ALT_RANGE_M[0] <= alt <= ALT_RANGE_M[1]:
            return self._drop("bad_altitude")
        vn, ve, vd = rec.velocity_north_m_s, rec.velocity_east_m_s, rec.velocity_down_m_s
        if not (abs(vn) <= MAX_SPEED_M_S and abs(ve) <= MAX_SPEED_M_S and abs(vd) <= MAX_SPEED_M_S):
            return self._drop("bad_velocity")
        key = ("mavlink", system_id)
        return self._store(key, self.tracks.get(key), lat, lon, alt, vn, ve, -vd, now_s, now_s, "")

    def _drop(self, reason: str) -> bool:
        self.dropped[reason] += 1
        return False

    def _store(self, key, old, lat, lon, alt, vn, ve, climb, observed, now_s, callsign, known=True) -> bool:
        if old is not None:
            if observed < old.observed_s:
                return self._drop("out_of_order")
            relocated = False
            if observed - old.observed_s <= self.stale_s and self._too_far(old.lat_deg, old.lon_deg, old.alt_amsl_m,
                                                                          old.observed_s, lat, lon, alt, observed):
                j = old.jumped
                agreed = 1 if j is None or self._too_far(*j[:4], lat, lon, alt, observed) else j[4] + 1
                if agreed < JUMP_CONFIRM_REPORTS:
                    old.jumped = (lat, lon, alt, observed, agreed)
                    return self._drop("jump")
                relocated = True
                self.relocated += 1
            old.jumped = None
            if known and old.velocity_known and not relocated and \
                    observed - old.observed_s <= VELOCITY_SMOOTHING_GAP_S:
                # A report's velocity is noisy (a few degrees of course make tens of metres a
                # minute ahead): smooth it over the last reports; the position is taken as reported.
                a = VELOCITY_SMOOTHING
                vn = old.velocity_north_m_s + a * (vn - old.velocity_north_m_s)
                ve = old.velocity_east_m_s + a * (ve - old.velocity_east_m_s)
                climb = old.climb_m_s + a * (climb - old.climb_m_s)
            old.lat_deg, old.lon_deg, old.alt_amsl_m = lat, lon, alt
            old.velocity_north_m_s, old.velocity_east_m_s, old.climb_m_s = vn, ve, climb
            old.observed_s = observed
            old.reports += 1
            old.velocity_known = known
            if old is self._farthest:
                self._farthest = None
            if callsign:
                old.callsign = callsign
            self.accepted += 1
            return True
        track = Track(key=key, lat_deg=lat, lon_deg=lon, alt_amsl_m=alt, velocity_north_m_s=vn, velocity_east_m_s=ve, climb_m_s=climb, observed_s=observed, callsign=callsign, reports=1, velocity_known=known)
        if len(self.tracks) >= self.max_tracks and now_s - self._last_expiry_s > 0.5:
            self._last_expiry_s = now_s
            self.expire(now_s)
        if len(self.tracks) >= self.max_tracks:
            # The farthest track is cached until the table or the ownship changes, so that a flood of
            # new far-away intruders costs O(1) each.
            farthest = self._farthest
            if farthest is None or farthest.key not in self.tracks:
                farthest = self._farthest = max(self.tracks.values(), key=self._distance2)
                self._farthest_d2 = self._distance2(farthest)
            if self._distance2(track) >= self._farthest_d2:
                return self._drop("table_full")
            del self.tracks[farthest.key]
            self._farthest = None
            self.evicted += 1
        self.tracks[key] = track
        self.accepted += 1
        return True

    def _too_far(self, lat0, lon0, alt0, t0, lat, lon, alt, t) -> bool:
        """Whether (lat, lon, alt) at t is beyond reach of (lat0, lon0, alt0) at t0 at MAX_SPEED_M_S."""
        dn = (lat - lat0) * _M_PER_DEG
        de = ((lon - lon0 + 180.0) % 360.0 - 180.0) * _M_PER_DEG * self._cos_lat  # across the antimeridian too
        reach = MAX_SPEED_M_S * abs(t - t0) + JUMP_SLACK_M  # abs: a kept-aside jump may be the newer one
        return dn * dn + de * de + (alt - alt0) ** 2 > reach * reach

    def _distance2(self, track: Track) -> float:
        if self._own_lat_deg is None:
            return 0.0
        dn = track.lat_deg - self._own_lat_deg
        de = (track.lon_deg - self._own_lon_deg) * self._cos_lat
        return dn * dn + de * de

    # --- output ------------------------------------------------------------------------

    def expire(self, now_s: float) -> int:
        """Forget tracks whose observation is older than ``stale_s``; how many went."""
        limit = now_s - self.stale_s
        gone = [k for k, t in self.tracks.items() if t.observed_s < limit]
        for k in gone:
            del self.tracks[k]
        if gone:
            self._farthest = None
        self.expired += len(gone)
        return len(gone)

    def clear(self) -> None:
        self.tracks.clear()

    def __len__(self) -> int:
        return len(self.tracks)

    def snapshot(self, t_s: float) -> TrafficSnapshot:
        """Every live track projected to ``t_s`` (after expiring the stale ones)."""
        self.expire(t_s)
        tracks = list(self.tracks.values())
        n = len(tracks)
        if n == 0:
            empty = Traffic(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(0))
            return TrafficSnapshot(t_s=t_s, traffic=empty, keys=(), labels=(), age_s=np.zeros(0))
        raw = np.array([(t.lat_deg, t.lon_deg, t.alt_amsl_m, t.velocity_north_m_s, t.velocity_east_m_s,
                         t.climb_m_s, t.observed_s) for t in tracks])
        local = frames.geodetic_to_local(np.radians(raw[:, 0]), np.radians(raw[:, 1]), raw[:, 2], self.origin)
        age = t_s - raw[:, 6]
        vel = raw[:, 3:5]
        position = local[:, :2] + vel * age[:, None]
        alt = local[:, 2] + raw[:, 5] * age
        traffic = Traffic(position, alt, vel.copy(), raw[:, 5].copy())
        return TrafficSnapshot(t_s=t_s, traffic=traffic, keys=tuple(t.key for t in tracks), labels=tuple(t.label for t in tracks), age_s=age)

    def counters(self) -> dict:
        return {"tracks": len(self.tracks), "accepted": self.accepted, "expired": self.expired,
                "evicted": self.evicted, "relocated": self.relocated, "dropped": dict(self.dropped)}


def _finite(*values) -> bool:
    """No NaN or infinity among ``values`` (``None``, "not known", is fine)."""
    return all(v is None or math.isfinite(v) for v in values)


def within_reach(snapshot: TrafficSnapshot, own_ne_m: np.ndarray, own_alt_m: float, speed_m_s: float,
                 params, max_tracks: int | None = None) -> TrafficSnapshot:
    """The tracks the resolver can be affected by, in the same order: within detection range and the
    vertical band (as :func:`companion.core.detection.in_detection_range`), and able to come
    within ``r1_m + margin_m`` of anywhere the ownship can be within ``lookahead_s`` (its speed times
    the look-ahead, whatever its heading). A track outside all of that cannot shape a decision;
    leaving it out keeps the resolver's cost independent of far-away traffic. With ``max_tracks``,
    only that many of the nearest are kept (the resolver's cost grows with the tracks it weighs)."""
    tr = snapshot.traffic
    if len(snapshot.keys) == 0:
        return snapshot
    rel = tr.position_ne_m - own_ne_m[None, :]
    d2 = np.einsum("nk,nk->n", rel, rel)
    keep = (d2 <= params.detection_range_m ** 2) & (np.abs(tr.alt_m - own_alt_m) <= params.vertical_separation_m)
    v = tr.velocity_ne_m_s
    vv = np.einsum("nk,nk->n", v, v)
    t = np.clip(-np.einsum("nk,nk->n", rel, v) / np.where(vv > 1e-9, vv, 1.0), 0.0, params.lookahead_s)
    closest = np.hypot(*(rel + v * t[:, None]).T)
    keep &= closest <= speed_m_s * params.lookahead_s + params.r1_m + params.margin_m
    idx = np.flatnonzero(keep)
    if max_tracks is not None and len(idx) > max_tracks:
        idx = np.sort(idx[np.argsort(d2[idx], kind="stable")[:max_tracks]])
    if len(idx) == len(snapshot.keys):
        return snapshot

    sub = Traffic(tr.position_ne_m[idx], tr.alt_m[idx], tr.velocity_ne_m_s[idx], tr.climb_m_s[idx])
    return TrafficSnapshot(t_s=snapshot.t_s, traffic=sub, keys=tuple(snapshot.keys[i] for i in idx),
                           labels=tuple(snapshot.labels[i] for i in idx), age_s=snapshot.age_s[idx])

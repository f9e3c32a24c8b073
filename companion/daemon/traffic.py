"""The traffic table: ADS-B and cooperative MAVLink traffic in, projected tracks out. Pure.

Theory of operation
-------------------
Each track is keyed by where it came from: ``("adsb", icao)`` for an ADSB_VEHICLE
report, ``("mavlink", system_id)`` for GLOBAL_POSITION_INT from another MAVLink system
(cooperative traffic). :meth:`TrafficTable.ingest_adsb` takes a report in only when its
flags say the position (VALID_COORDS) and altitude (VALID_ALTITUDE) are valid, its
values are finite and in range, it is not our own ICAO address and its age (``tslc``) is
neither negative nor beyond ``stale_s``. Every dropped report is counted under exactly one
reason in :attr:`TrafficTable.dropped` (``accepted + sum(dropped.values())`` is the number of
reports given, once the table has been read).

The tracking itself (order, jumps, velocity smoothing, expiry, dead reckoning) is the
batch-native :class:`companion.core.tracking.TrackBank` that the fast-time evaluator flies
too, so what the evaluator predicts is what the daemon does: here it is a batch of one
row with ``max_tracks`` slots, and this table says which aircraft holds which slot. Reports
taken in wait in a queue and are applied to the bank in one vectorised call (a slot's
successive reports in successive rounds) when the table is read (:meth:`snapshot`,
:meth:`counters`, :attr:`dropped`, ...): ingest does dictionary work only, which is what lets
the table take tens of thousands of reports a second. So a report that jumps from its track
(``jump``) or comes out of order (``out_of_order``) is counted when the table is next read,
not when it is ingested.

Time. The caller passes ``now_s`` (any monotonic clock, seconds). A report's
observation time is ``now_s - tslc_s`` (ADS-B "time since last communication"), so a
report that was already 2 s old when it arrived ages from 2 s. A track whose
observation is older than ``stale_s`` (default 5 s) is expired. :meth:`snapshot`
projects every live track along its velocity to the decision time and returns the
core's :class:`~companion.core.resolvers.Traffic` arrays, in the local frame about
``origin`` (north/east metres, altitude above the origin's altitude).

Who. A track of another UAV (ADSB_VEHICLE's emitter type UAV) with an ICAO address, seen by a table
that knows ours (``own_icao``), carries the vertical sense agreed with it
(:func:`~companion.core.resolvers.agreed_vertical_senses`: the lower address descends), so that two
aircraft running this daemon, level with each other, part vertically.

Velocity. Horizontal velocity comes from heading + horizontal speed when the report
has VALID_HEADING and VALID_VELOCITY; with only VALID_VELOCITY (a speed without a
direction) the bank takes the direction from the track's last position. Vertical
velocity is used only with VERTICAL_VELOCITY_VALID (ADS-B positive up). ADSB_VEHICLE
carries no NACp or NACv: the daemon's tracks have them as not known (-1).

Size. At most ``max_tracks`` tracks are kept; when a new one would exceed that, the
farthest from the ownship (the new one included) is dropped (an old track: counted in
:attr:`TrafficTable.evicted`; the new one: ``table_full``). The geodetic -> local
conversion is done once per flush for all queued reports (vectorised).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import KeysView
from dataclasses import dataclass

import numpy as np

from companion.core import frames, tracking
from companion.core.detection import half_height_m
from companion.core.geometry import vertical_threat
from companion.core.resolvers import Traffic, agreed_vertical_senses
from companion.protocol import AdsbVehicle, GlobalPositionInt
from companion.protocol import constants as C

DEFAULT_STALE_S = tracking.DEFAULT_STALE_S
DEFAULT_MAX_TRACKS = 100
#: Altitudes outside this band (m, AMSL) are not believed.
ALT_RANGE_M = (-500.0, 20_000.0)
#: Queued reports beyond this are applied at once, so that a table nobody reads stays small.
MAX_QUEUED = 4096
_M_PER_DEG = 111_320.0
#: A track turning at least this fast is kept by :func:`within_reach` whatever its straight line.
TURNING_RAD_S = math.radians(1.0)
#: :func:`within_reach`'s vertical band over the zones' vertical extent: room for the most a resolver
#: inflates its zones (the cone: 5 %).
ZONE_INFLATION_SLACK = 1.25


def track_label(key: tuple) -> str:
    """A track's name in reports: its ICAO address in hex, or ``sys<N>`` for a MAVLink system."""
    kind, ident = key
    return f"{ident:06X}" if kind == "adsb" else f"sys{ident}"


@dataclass(frozen=True, kw_only=True)
class TrafficSnapshot:
    """Live tracks projected to ``t_s``: the core's arrays plus who each slot is."""

    t_s: float
    traffic: Traffic
    keys: tuple
    labels: tuple[str, ...]
    age_s: np.ndarray  # (N,) age of each track's observation at t_s


@dataclass(frozen=True, slots=True)
class _Queued:
    slot: int
    generation: int  # the slot's owner when queued: a report of an evicted track is not applied
    new: bool  # the first report of a new track in this slot
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    velocity: tuple[float, float, float]  # (north, east, up); SPEED_ONLY: (speed, 0, up)
    kind: int
    observed_s: float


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
        self.bank = tracking.TrackBank(1, max_tracks, stale_s)
        self._slot_of: dict[tuple, int] = {}
        self._key_of: list[tuple | None] = [None] * max_tracks
        self._callsign = [""] * max_tracks
        self._uav = [False] * max_tracks  # its ADS-B emitter type says UAV: one that may run this resolver too
        self._free = list(range(max_tracks - 1, -1, -1))  # pop() gives the lowest free slot
        self._generation = [0] * max_tracks
        self._lat_deg = [0.0] * max_tracks  # each slot's last report, for "farthest first"
        self._lon_deg = [0.0] * max_tracks
        self._queue: list[_Queued] = []
        self._accepted = 0
        self._dropped: Counter = Counter()
        self._relocated = 0
        self.expired = 0
        self.evicted = 0  # tracks dropped for a nearer new one (the report itself was accepted)
        self._own_lat_deg: float | None = None
        self._own_lon_deg: float | None = None
        self._cos_lat = math.cos(origin.lat_rad)
        self._farthest: int | None = None
        self._farthest_d2 = 0.0
        self._last_expiry_s = -math.inf

    # --- input -------------------------------------------------------------------------

    def set_ownship(self, lat_deg: float, lon_deg: float) -> None:
        """Where we are, for "farthest first" when the table is full."""
        self._own_lat_deg, self._own_lon_deg = lat_deg, lon_deg
        self._cos_lat = math.cos(math.radians(lat_deg))
        self._farthest = None

    def ingest_adsb(self, rec: AdsbVehicle, now_s: float) -> bool:
        """Take one ADSB_VEHICLE report in; False (and a counted reason) when it is dropped."""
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
        vn = ve = 0.0
        kind = tracking.STILL
        speed = rec.horizontal_velocity_m_s
        if flags & C.ADSB_FLAGS_VALID_VELOCITY and speed is not None:
            if not 0.0 <= speed <= tracking.MAX_SPEED_M_S:
                return self._drop("bad_velocity")
            heading = rec.heading_deg
            if flags & C.ADSB_FLAGS_VALID_HEADING and heading is not None:
                if not 0.0 <= heading <= 360.0:
                    return self._drop("bad_heading")
                h = math.radians(heading)
                vn, ve, kind = speed * math.cos(h), speed * math.sin(h), tracking.VELOCITY
            else:
                vn, kind = speed, tracking.SPEED_ONLY
        climb = 0.0
        if flags & C.ADSB_FLAGS_VERTICAL_VELOCITY_VALID:
            climb = rec.vertical_velocity_m_s
            if not abs(climb) <= tracking.MAX_SPEED_M_S:
                return self._drop("bad_velocity")
        return self._queue_report(("adsb", rec.icao_address), lat, lon, alt, (vn, ve, climb), kind, now_s - tslc,
                                  now_s, rec.callsign, rec.emitter_type == C.ADSB_EMITTER_TYPE_UAV)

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
        limit = tracking.MAX_SPEED_M_S
        if not (abs(vn) <= limit and abs(ve) <= limit and abs(vd) <= limit):
            return self._drop("bad_velocity")
        return self._queue_report(("mavlink", system_id), lat, lon, alt, (vn, ve, -vd), tracking.VELOCITY, now_s,
                                  now_s, "")

    def _drop(self, reason: str) -> bool:
        self._dropped[reason] += 1
        return False

    def _queue_report(self, key, lat, lon, alt, velocity, kind, observed, now_s, callsign, uav=False) -> bool:
        slot = self._slot_of.get(key)
        new = slot is None
        if slot is None:
            slot = self._new_slot(key, lat, lon, now_s)
            if slot is None:
                return self._drop("table_full")
        elif slot == self._farthest:
            self._farthest = None
        self._lat_deg[slot], self._lon_deg[slot] = lat, lon
        if callsign:
            self._callsign[slot] = callsign
        self._uav[slot] = uav
        self._queue.append(_Queued(slot, self._generation[slot], new, lat, lon, alt, velocity, kind, observed))
        if len(self._queue) >= MAX_QUEUED:
            self._flush()
        return True

    def _new_slot(self, key, lat, lon, now_s) -> int | None:
        """A slot for a new aircraft: a free one, or the farthest track's if it is nearer; None: no room."""
        if not self._free and now_s - self._last_expiry_s > 0.5:
            self._last_expiry_s = now_s
            self.expire(now_s)
        if not self._free:
            # The farthest track is cached until the table or the ownship changes, so that a flood of
            # new far-away intruders costs O(1) each.
            if self._farthest is None:
                self._farthest = max(range(self.max_tracks), key=self._slot_distance2)
                self._farthest_d2 = self._slot_distance2(self._farthest)
            if self._distance2(lat, lon) >= self._farthest_d2:
                return None
            victim = self._farthest
            self._farthest = None
            self._release(victim)
            self.evicted += 1
        slot = self._free.pop()
        self._slot_of[key] = slot
        self._key_of[slot] = key
        self._callsign[slot] = ""
        self._uav[slot] = False
        return slot

    def _release(self, slot: int) -> None:
        key = self._key_of[slot]
        if key is not None:
            del self._slot_of[key]
        self._key_of[slot] = None
        self._generation[slot] += 1
        self._free.append(slot)

    def _slot_distance2(self, slot: int) -> float:
        return self._distance2(self._lat_deg[slot], self._lon_deg[slot])

    def _distance2(self, lat_deg: float, lon_deg: float) -> float:
        if self._own_lat_deg is None or self._own_lon_deg is None:
            return 0.0
        dn = lat_deg - self._own_lat_deg
        de = (lon_deg - self._own_lon_deg) * self._cos_lat
        return dn * dn + de * de

    def _flush(self) -> None:
        """Apply the queued reports to the bank: a slot's successive reports in successive rounds."""
        queue, self._queue = self._queue, []
        current = [q for q in queue if q.generation == self._generation[q.slot]]
        self._accepted += len(queue) - len(current)  # taken in, then their track was evicted
        if not current:
            return
        raw = np.array([(q.lat_deg, q.lon_deg, q.alt_amsl_m, *q.velocity, q.observed_s) for q in current])
        local = frames.geodetic_to_local(np.radians(raw[:, 0]), np.radians(raw[:, 1]), raw[:, 2], self.origin)
        slots = np.array([q.slot for q in current], np.intp)
        kinds = np.array([q.kind for q in current])
        new = np.array([q.new for q in current])
        rounds = np.zeros(len(current), int)
        seen: Counter = Counter()
        for i, q in enumerate(current):
            rounds[i] = seen[q.slot]
            seen[q.slot] += 1
        for r in range(int(rounds.max()) + 1):
            m = np.flatnonzero(rounds == r)
            outcome = self.bank.update(np.zeros(len(m), np.intp), slots[m], local[m], raw[m, 3:6], kinds[m],
                                       raw[m, 6], new[m])
            counts = np.bincount(outcome, minlength=4)
            self._accepted += int(counts[tracking.ACCEPTED] + counts[tracking.RELOCATED])
            self._relocated += int(counts[tracking.RELOCATED])
            for code, reason in ((tracking.OUT_OF_ORDER, "out_of_order"), (tracking.JUMP, "jump")):
                if counts[code]:
                    self._dropped[reason] += int(counts[code])

    # --- output ------------------------------------------------------------------------

    @property
    def accepted(self) -> int:
        self._flush()
        return self._accepted

    @property
    def dropped(self) -> Counter:
        self._flush()
        return self._dropped

    @property
    def relocated(self) -> int:
        """Tracks started again where consistent reports said they had jumped to."""
        self._flush()
        return self._relocated

    @property
    def tracks(self) -> KeysView:
        """The keys of the tracks held."""
        self._flush()
        return self._slot_of.keys()

    def expire(self, now_s: float) -> int:
        """Forget tracks whose observation is older than ``stale_s``; how many went."""
        self._flush()
        _, slots = self.bank.expire(now_s)
        for slot in slots:
            self._release(int(slot))
        if len(slots):
            self._farthest = None
        self.expired += len(slots)
        return len(slots)

    def clear(self) -> None:
        self._flush()
        for slot in list(self._slot_of.values()):
            self.bank.forget(0, slot)
            self._release(slot)
        self._farthest = None

    def __len__(self) -> int:
        self._flush()
        return len(self._slot_of)

    def snapshot(self, t_s: float) -> TrafficSnapshot:
        """Every live track projected to ``t_s`` (after expiring the stale ones), in slot order."""
        self.expire(t_s)
        slots = np.flatnonzero(self.bank.live[0])
        position, velocity, age, _ = self.bank.project(t_s, np.array([0]))
        position, velocity, age = position[0, slots], velocity[0, slots], age[0, slots]
        keys = tuple(self._key_of[s] for s in slots)
        addresses = [ident if kind == "adsb" else -1 for kind, ident in keys]  # a MAVLink system's is not known
        senses = agreed_vertical_senses(self.own_icao, np.array(addresses, np.int64),
                                        np.array([self._uav[s] for s in slots], bool))
        traffic = Traffic(position[:, :2], position[:, 2], velocity[:, :2], velocity[:, 2],
                          turn_rate_rad_s=self.bank.turn_rate_rad_s[0, slots],
                          vertical_sense=senses if senses.any() else None)
        return TrafficSnapshot(t_s=t_s, traffic=traffic, keys=keys, labels=tuple(track_label(k) for k in keys),
                               age_s=age)

    def counters(self) -> dict:
        self._flush()
        return {"tracks": len(self._slot_of), "accepted": self._accepted, "expired": self.expired,
                "evicted": self.evicted, "relocated": self._relocated, "dropped": dict(self._dropped)}


def _finite(*values) -> bool:
    """No NaN or infinity among ``values`` (``None``, "not known", is fine)."""
    return all(v is None or math.isfinite(v) for v in values)


def within_reach(snapshot: TrafficSnapshot, own_ne_m: np.ndarray, own_alt_m: float, speed_m_s: float,
                 params, max_tracks: int | None = None, route_alt_m: float | None = None,
                 own_climb_m_s: float = 0.0, growth_of_speed: float = 0.0) -> TrafficSnapshot:
    """The tracks the resolver can be affected by, in the same order: within detection range; coming
    within the vertical band (:func:`companion.core.detection.half_height_m`, which bounds the zones
    vertically, with room for their inflation) of the ownship (climbing at ``own_climb_m_s``) or of the
    route's altitude ``route_alt_m`` (which a vertical resolution leaves and comes back to) within
    ``lookahead_s``, each holding its climb; and able to come within ``r1_m + margin_m`` of anywhere
    the ownship can be within ``lookahead_s`` (its speed times the look-ahead, whatever its heading)
    along its straight line (plus what its zone grows by over the look-ahead: ``growth_of_speed`` times
    its speed, :attr:`BatchResolver.growth_of_speed`), or turning (a resolver may weigh the circle it
    flies). A track outside
    all of that cannot shape a decision; leaving it out keeps the resolver's cost independent of
    far-away traffic. With ``max_tracks``, only that many of the nearest are kept (the resolver's cost
    grows with the tracks it weighs)."""
    tr = snapshot.traffic
    if len(snapshot.keys) == 0:
        return snapshot
    rel = tr.position_ne_m - own_ne_m[None, :]
    d2 = np.einsum("nk,nk->n", rel, rel)
    gate_m = half_height_m(params) * ZONE_INFLATION_SLACK
    band = vertical_threat(own_alt_m, tr.alt_m, gate_m, own_climb_m_s, tr.climb_m_s, params.lookahead_s)
    if route_alt_m is not None:
        band |= vertical_threat(route_alt_m, tr.alt_m, gate_m, 0.0, tr.climb_m_s, params.lookahead_s)
    keep = (d2 <= params.detection_range_m ** 2) & band
    v = tr.velocity_ne_m_s
    vv = np.einsum("nk,nk->n", v, v)
    t = np.clip(-np.einsum("nk,nk->n", rel, v) / np.where(vv > 1e-9, vv, 1.0), 0.0, params.lookahead_s)
    closest = np.hypot(*(rel + v * t[:, None]).T)
    grown_m = growth_of_speed * np.sqrt(vv) * params.lookahead_s * ZONE_INFLATION_SLACK
    near = closest <= speed_m_s * params.lookahead_s + params.r1_m + params.margin_m + grown_m
    if tr.turn_rate_rad_s is not None:  # a turning track's straight line says little of where it can be
        near |= np.abs(tr.turn_rate_rad_s) >= TURNING_RAD_S
    keep &= near
    idx = np.flatnonzero(keep)
    if max_tracks is not None and len(idx) > max_tracks:
        idx = np.sort(idx[np.argsort(d2[idx], kind="stable")[:max_tracks]])
    if len(idx) == len(snapshot.keys):
        return snapshot

    sub = Traffic(tr.position_ne_m[idx], tr.alt_m[idx], tr.velocity_ne_m_s[idx], tr.climb_m_s[idx],
                  turn_rate_rad_s=None if tr.turn_rate_rad_s is None else tr.turn_rate_rad_s[idx],
                  vertical_sense=None if tr.vertical_sense is None else tr.vertical_sense[idx])
    return TrafficSnapshot(t_s=snapshot.t_s, traffic=sub, keys=tuple(snapshot.keys[i] for i in idx),
                           labels=tuple(snapshot.labels[i] for i in idx), age_s=snapshot.age_s[idx])

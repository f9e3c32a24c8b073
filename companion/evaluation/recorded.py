"""Encounter sets from recorded ADS-B: tlogs and OpenSky-style state vectors.

Theory of operation
-------------------
Three readers turn recordings into :class:`Report` rows (time, ICAO address,
latitude, longitude, altitude):

* a **tlog** as the daemon writes it (each record an 8-byte big-endian
  microsecond timestamp, then one MAVLink frame), decoded with the project's
  :class:`~companion.protocol.MavlinkCodec`; ADSB_VEHICLE reports are kept, timed
  at the log's stamp minus the report's ``tslc``;
* **OpenSky-style CSV**: a header naming at least ``time``, ``icao24``, ``lat``,
  ``lon`` and one of ``baroaltitude``, ``geoaltitude``, ``altitude`` (the first
  present is used), optionally ``velocity``, ``heading``, ``vertrate`` (checked,
  not used: the track is the positions) and ``lastposupdate`` (OpenSky history:
  when the position is from, used as its time); units s (or an ISO 8601 time),
  deg, m, m/s;
* **OpenSky-style JSON** (``.json``, or ``.json.gz`` compressed): a list of such objects, a list of
  the ``traffic`` library's flight rows (its sample flights: ``timestamp`` ms, ``icao24``,
  ``latitude``, ``longitude``, ``altitude`` in feet), an OpenSky REST response
  ``{"time": ..., "states": [[icao24, callsign, origin_country, time_position,
  last_contact, longitude, latitude, baro_altitude, on_ground, velocity,
  true_track, vertical_rate, sensors, geo_altitude, ...], ...]}`` (indices 0-13
  are the same in every version of the API; later ones are not read), or a list
  of such responses (a poller's output).

A report without a position (no latitude, longitude or altitude; an
ADSB_VEHICLE without its VALID_COORDS/VALID_ALTITUDE flags) is skipped and
counted; anything else that cannot be read is a
:class:`~companion.config.schema.ConfigError` naming the file, the line or row and
the field.

:func:`windows` sorts each aircraft's reports by time, drops duplicates (the same
time, or the previous report's position sent again), splits
them where the sampling gap exceeds ``max_gap_s`` and cuts each run into windows
of ``window_s``, each a local track: times from 0, positions in metres
(north, east, altitude) about its first point (:mod:`companion.core.frames`).

:func:`place` puts a window against a random drone route, the one
:func:`companion.evaluation.encounters.random_route` draws for ``generate``. It
draws a scenario time of closest approach ``t_c`` (as ``generate`` does) and a
recorded time ``tau_c >= t_c`` in the window; a horizontal miss 0..2 r1 on a
random bearing and a vertical miss of 0..100 m above or below; a random
rotation. The track is rotated about its point at ``tau_c`` and moved so that
point lies at that miss from the ownship's nominal position at ``t_c``; it is
shifted in time by ``tau_c - t_c`` and cut at scenario time 0 (a point
interpolated there). Altitudes keep their profile relative to ``tau_c``, scaled
down only as far as needed for the whole track to fit the drone band
:data:`BAND_M` with a vertical miss of at most 100 m (a profile whose range
exceeds the band; one that climbs far above or below the point of closest
approach); the vertical miss is drawn among those (0..100 m above or below)
that keep the track in the band. The intruder is written with the
recorded points as its ``track`` (straight lines between them), so its turns
and climbs are the recording's. Everything comes from one seeded ``numpy``
generator.
"""

from __future__ import annotations

import csv
import gzip
import json
import math
import struct
from collections import defaultdict
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from companion.config.schema import ConfigError
from companion.core import frames
from companion.evaluation.encounters import ZONE, random_route

#: The altitude band (m above the scenario origin) a placed intruder's track is kept in.
BAND_M = (15.0, 300.0)
MAX_VERTICAL_MISS_M = 100.0
#: ADSB_FLAGS: the report's coordinates / altitude are valid.
ADSB_VALID_COORDS, ADSB_VALID_ALTITUDE = 0x01, 0x02
#: Reports of one aircraft closer in time than this, or repeating the previous one's position (a stale
#: position sent again), are duplicates (the first is kept).
DUPLICATE_S = 0.01
ALTITUDE_COLUMNS = ("baroaltitude", "geoaltitude", "altitude")
OPTIONAL_COLUMNS = ("velocity", "heading", "vertrate")
#: The `traffic` library keeps aviation units: altitude in feet.
FOOT_M = 0.3048


@dataclass(frozen=True)
class Report:
    """One position of one aircraft: Unix time (s), ICAO address (upper-case hex), WGS-84 degrees, m."""

    t_s: float
    icao: str
    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass
class Recording:
    """What the readers made of their input."""

    reports: list[Report] = field(default_factory=list)
    skipped: int = 0  # reports without a position


@dataclass(frozen=True)
class Window:
    """A stretch of one aircraft's flight: ``rows`` is ``[n, 4]`` of (t_s from 0, north_m, east_m, alt_m)
    about the aircraft's position at the window's start (``start_t_s``, Unix time)."""

    icao: str
    index: int
    start_t_s: float
    rows: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.rows[-1, 0])


# --- readers -----------------------------------------------------------------------------

def read_recording(path: str | Path) -> Recording:
    """Read one recording, by its suffix: ``.tlog`` (MAVLink), ``.csv`` or ``.json``."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".tlog", ".bin", ".mavlink"):
        return read_tlog(path)
    if suffix == ".csv":
        return read_state_vectors_csv(path)
    if suffix == ".json" or path.suffixes[-2:] == [".json", ".gz"]:
        return read_state_vectors_json(path)
    raise ConfigError(str(path), "<file>", "unknown kind of recording: expected .tlog, .csv, .json or .json.gz")


def _open(path: Path, mode: str = "r"):
    try:
        return path.open(mode) if "b" in mode else path.open(mode, newline="", encoding="utf-8")
    except OSError as exc:
        raise ConfigError(str(path), "<file>", exc.strerror or str(exc)) from None


def _frame_length(data: bytes, i: int) -> int | None:
    """The length of the MAVLink frame starting at ``data[i]`` (None: not a frame start)."""
    if data[i] == 0xFD and i + 3 <= len(data):
        return data[i + 1] + 12 + (13 if data[i + 2] & 1 else 0)
    if data[i] == 0xFE and i + 2 <= len(data):
        return data[i + 1] + 8
    return None


def read_tlog(path: str | Path) -> Recording:
    """The ADSB_VEHICLE reports of a tlog (other messages are passed over)."""
    from companion.protocol import AdsbVehicle, MavlinkCodec

    path = Path(path)
    with _open(path, "rb") as f:
        data = f.read()
    out, i, number, codec = Recording(), 0, 0, MavlinkCodec()
    while i < len(data):
        number += 1
        if i + 9 > len(data):
            raise ConfigError(str(path), f"record {number} (byte {i})", "truncated: a timestamp without a frame")
        (stamp_us,) = struct.unpack_from(">Q", data, i)
        length = _frame_length(data, i + 8)
        if length is None:
            raise ConfigError(str(path), f"record {number} (byte {i})",
                              f"no MAVLink frame after the timestamp (byte 0x{data[i + 8]:02X})")
        frame = data[i + 8:i + 8 + length]
        if len(frame) < length:
            raise ConfigError(str(path), f"record {number} (byte {i})", "truncated frame at the end of the file")
        i += 8 + length
        for item in codec.feed(frame, datagram=True):  # one frame a call: nothing carried over
            r = item.record
            if not isinstance(r, AdsbVehicle):
                continue
            if (r.flags & (ADSB_VALID_COORDS | ADSB_VALID_ALTITUDE)) != (ADSB_VALID_COORDS | ADSB_VALID_ALTITUDE):
                out.skipped += 1
                continue
            out.reports.append(Report(stamp_us / 1e6 - r.tslc_s, f"{r.icao_address:06X}", r.lat_deg, r.lon_deg,
                                      r.altitude_m))
    return out


def _number(value, source: str, where: str, name: str, lo: float | None = None, hi: float | None = None):
    """A number field (None or '' -> None); anything else is a ConfigError naming the field."""
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    if isinstance(value, bool):
        raise ConfigError(source, f"{where}: {name}", f"must be a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ConfigError(source, f"{where}: {name}", f"must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ConfigError(source, f"{where}: {name}", f"must be finite, got {value!r}")
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        raise ConfigError(source, f"{where}: {name}", f"must be in [{lo:g}, {hi:g}], got {value!r}")
    return x


def _time(value, source: str, where: str, name: str = "time"):
    """Unix seconds, or an ISO 8601 time (UTC unless it says otherwise)."""
    if isinstance(value, str) and value.strip():
        try:
            return _number(value, source, where, name)
        except ConfigError:
            pass
        try:
            t = datetime.fromisoformat(value.strip().replace("Z", "+00:00"))
        except ValueError:
            raise ConfigError(source, f"{where}: {name}",
                              f"must be Unix seconds or an ISO 8601 time, got {value!r}") from None
        return (t if t.tzinfo else t.replace(tzinfo=timezone.utc)).timestamp()
    return _number(value, source, where, name)


def _icao(value, source: str, where: str, name: str = "icao24") -> str:
    text = str(value).strip() if value is not None else ""
    try:
        address = int(text, 16)
    except ValueError:
        address = -1
    if not text or len(text) > 6 or address < 0:
        raise ConfigError(source, f"{where}: {name}", f"must be an ICAO address of 1-6 hex digits, got {value!r}")
    return f"{address:06X}"


def _row(raw: dict, source: str, where: str, altitude_key: str, out: Recording) -> None:
    """One state vector (a dict of OpenSky names) into ``out``."""
    icao = _icao(raw.get("icao24"), source, where)
    t = _time(raw.get("time"), source, where)
    if raw.get("lastposupdate") not in (None, ""):  # OpenSky history: when the position itself is from
        t = _time(raw["lastposupdate"], source, where, "lastposupdate")
    lat = _number(raw.get("lat"), source, where, "lat", -90.0, 90.0)
    lon = _number(raw.get("lon"), source, where, "lon", -180.0, 180.0)
    alt = _number(raw.get(altitude_key), source, where, altitude_key)
    for name in OPTIONAL_COLUMNS:
        _number(raw.get(name), source, where, name)
    if t is None:
        raise ConfigError(source, f"{where}: time", "missing")
    if lat is None or lon is None or alt is None:
        out.skipped += 1
        return
    out.reports.append(Report(t, icao, lat, lon, alt))


def read_state_vectors_csv(path: str | Path) -> Recording:
    """OpenSky-style state vectors in CSV (the header names the columns, any order, case-insensitive)."""
    path, out = Path(path), Recording()
    with _open(path) as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            raise ConfigError(str(path), "line 1", "empty file: expected a header")
        names = [h.strip().lower() for h in header]
        for required in ("time", "icao24", "lat", "lon"):
            if required not in names:
                raise ConfigError(str(path), "line 1", f"the header has no {required!r} column")
        altitude_key = next((a for a in ALTITUDE_COLUMNS if a in names), None)
        if altitude_key is None:
            raise ConfigError(str(path), "line 1", f"the header has none of the columns {', '.join(ALTITUDE_COLUMNS)}")
        for values in reader:
            where = f"line {reader.line_num}"
            if not any(v.strip() for v in values):
                continue
            if len(values) != len(names):
                raise ConfigError(str(path), where, f"{len(values)} fields, the header has {len(names)}")
            _row(dict(zip(names, values)), str(path), where, altitude_key, out)
    return out


#: OpenSky REST state-vector indices (the same in every version of the API).
REST_INDEX = {"icao24": 0, "time_position": 3, "last_contact": 4, "lon": 5, "lat": 6, "baro_altitude": 7,
              "velocity": 9, "true_track": 10, "vertical_rate": 11, "geo_altitude": 13}


def _rest_states(doc: dict, source: str, where: str, out: Recording) -> None:
    states = doc.get("states")
    if states is None:
        return
    if not isinstance(states, list):
        raise ConfigError(source, f"{where}.states", f"must be a list of state vectors, got {type(states).__name__}")
    for k, sv in enumerate(states):
        here = f"{where}.states[{k}]"
        if not isinstance(sv, list) or len(sv) < 14:
            raise ConfigError(source, here, "must be a state vector array of at least 14 fields (icao24 ... geo_altitude)")
        baro = sv[REST_INDEX["baro_altitude"]]
        t = sv[REST_INDEX["time_position"]]
        if t is None:  # no position in the last 15 s: fall back on the response's time
            t = doc.get("time")
        row = {"icao24": sv[0], "time": t, "lat": sv[REST_INDEX["lat"]], "lon": sv[REST_INDEX["lon"]],
               "altitude": baro if baro is not None else sv[REST_INDEX["geo_altitude"]],
               "velocity": sv[REST_INDEX["velocity"]], "heading": sv[REST_INDEX["true_track"]],
               "vertrate": sv[REST_INDEX["vertical_rate"]]}
        if row["lat"] is None or row["lon"] is None or row["altitude"] is None:
            out.skipped += 1
            continue
        _row(row, source, here, "altitude", out)


def _traffic_sample_row(keys: dict, source: str, where: str) -> dict:
    """A row of the ``traffic`` library's flights (its samples, ``Flight.data.to_json(orient="records")``):
    ``timestamp`` in ms, ``latitude``/``longitude``, ``altitude`` in feet, as an OpenSky-style row in SI."""
    stamp = _number(keys.get("timestamp"), source, where, "timestamp")
    alt_ft = _number(keys.get("altitude"), source, where, "altitude")
    return {"time": None if stamp is None else stamp / 1000.0, "icao24": keys.get("icao24"),
            "lat": keys.get("latitude"), "lon": keys.get("longitude"),
            "altitude": None if alt_ft is None else alt_ft * FOOT_M}


def read_state_vectors_json(path: str | Path) -> Recording:
    """OpenSky-style state vectors in JSON: a list of row objects, a REST response, or a list of responses."""
    path, out = Path(path), Recording()
    if path.suffix.lower() == ".gz":
        try:
            with gzip.open(path, "rt", encoding="utf-8") as g:
                text = g.read()
        except (OSError, EOFError) as exc:
            raise ConfigError(str(path), "<file>", f"not a readable gzip file: {exc}") from None
    else:
        with _open(path) as f:
            text = f.read()
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(str(path), f"line {exc.lineno}", f"not JSON: {exc.msg}") from None
    if isinstance(doc, dict):
        doc = [doc]
    if not isinstance(doc, list):
        raise ConfigError(str(path), "<json>", "must be a list of state vectors or an OpenSky {time, states} object")
    for k, item in enumerate(doc):
        where = f"[{k}]"
        if not isinstance(item, dict):
            raise ConfigError(str(path), where, f"must be an object, got {type(item).__name__}")
        if "states" in item:
            _rest_states(item, str(path), where, out)
            continue
        keys = {str(key).lower(): v for key, v in item.items()}
        if "timestamp" in keys and "latitude" in keys:
            keys = _traffic_sample_row(keys, str(path), where)
        for required in ("time", "icao24", "lat", "lon"):
            if required not in keys:
                raise ConfigError(str(path), f"{where}: {required}", "missing")
        altitude_key = next((a for a in ALTITUDE_COLUMNS if keys.get(a) is not None),
                            next((a for a in ALTITUDE_COLUMNS if a in keys), None))
        if altitude_key is None:
            raise ConfigError(str(path), f"{where}: altitude", f"missing: give one of {', '.join(ALTITUDE_COLUMNS)}")
        _row(keys, str(path), where, altitude_key, out)
    return out


# --- windows -----------------------------------------------------------------------------

def windows(reports: list[Report], window_s: float, max_gap_s: float, min_s: float | None = None) -> list[Window]:
    """Each aircraft's reports cut into windows of at most ``window_s`` with no sampling gap over
    ``max_gap_s``; windows shorter than ``min_s`` (default ``window_s / 2``) or of fewer than 3
    points are dropped. Ordered by aircraft, then time."""
    min_s = window_s / 2 if min_s is None else min_s
    by_icao: dict[str, list[Report]] = defaultdict(list)
    for r in reports:
        by_icao[r.icao].append(r)
    out: list[Window] = []
    for icao in sorted(by_icao):
        ordered = sorted(by_icao[icao], key=lambda r: r.t_s)
        kept = [ordered[0]]
        for r in ordered[1:]:
            last = kept[-1]
            if r.t_s - last.t_s >= DUPLICATE_S and (r.lat_deg, r.lon_deg, r.alt_m) != (last.lat_deg, last.lon_deg,
                                                                                       last.alt_m):
                kept.append(r)
        runs, run = [], [kept[0]]
        for r in kept[1:]:
            if r.t_s - run[-1].t_s > max_gap_s:
                runs.append(run)
                run = []
            run.append(r)
        runs.append(run)
        index = 0
        for run in runs:
            start = 0
            while start < len(run):
                end = start
                while end + 1 < len(run) and run[end + 1].t_s - run[start].t_s <= window_s:
                    end += 1
                piece = run[start:end + 1]
                start = end + 1
                if len(piece) < 3 or piece[-1].t_s - piece[0].t_s < min_s:
                    continue
                out.append(_local_window(icao, index, piece))
                index += 1
    return out


def _local_window(icao: str, index: int, piece: list[Report]) -> Window:
    first = piece[0]
    origin = frames.Origin.from_degrees(first.lat_deg, first.lon_deg, first.alt_m)
    lat = np.radians([r.lat_deg for r in piece])
    lon = np.radians([r.lon_deg for r in piece])
    local = frames.geodetic_to_local(lat, lon, np.array([r.alt_m for r in piece]), origin)
    # Times on a millisecond grid, so that shifts and rounding keep them strictly increasing.
    t = np.round(np.array([r.t_s - first.t_s for r in piece]) * 1000.0) / 1000.0
    return Window(icao, index, first.t_s, np.column_stack([t, local]))


# --- placement ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Placement:
    """How a window was placed: scenario time of closest approach, recorded time put there, the
    horizontal miss (m) and its bearing from the ownship (rad), the vertical miss (m, + above), the
    rotation (rad) and the altitude scale."""

    t_c_s: float
    tau_c_s: float
    miss_m: float
    bearing_rad: float
    vertical_miss_m: float
    rotation_rad: float
    altitude_scale: float


def _at(rows: np.ndarray, t: float) -> np.ndarray:
    """(north, east, alt) of a track at its time ``t`` (inside it), straight between points."""
    return np.array([np.interp(t, rows[:, 0], rows[:, k]) for k in (1, 2, 3)])


def _vertical(rng, own_alt: float, down: float, up: float) -> tuple[float, float]:
    """The vertical miss and the climb profile's scale for a profile reaching ``down <= 0 <= up``
    about the closest approach: the largest scale (at most 1) with which a miss of 0..100 m above or
    below keeps the whole track in the band, and a miss drawn among those that do."""
    band_lo, band_hi = BAND_M
    bounds = [1.0]
    if up - down > 0:
        bounds.append((band_hi - band_lo) / (up - down))
    if down < 0:
        bounds.append((MAX_VERTICAL_MISS_M + own_alt - band_lo) / -down)
    if up > 0:
        bounds.append((MAX_VERTICAL_MISS_M + band_hi - own_alt) / up)
    scale = max(0.0, min(bounds))
    lo = max(band_lo - own_alt - scale * down, -MAX_VERTICAL_MISS_M)
    hi = min(band_hi - own_alt - scale * up, MAX_VERTICAL_MISS_M)
    miss = float(rng.uniform(lo, max(lo, hi)))
    return min(max(miss, -MAX_VERTICAL_MISS_M), MAX_VERTICAL_MISS_M), scale


def place(window: Window, rng: np.random.Generator, encounter_id: str) -> tuple[dict, Placement]:
    """One encounter (a schema dict) with ``window`` as its intruder, against a random route."""
    own, at, route_s = random_route(rng)
    rows = window.rows
    span = window.duration_s
    t_c = float(rng.uniform(40.0, max(40.0, min(100.0, 0.8 * route_s))))
    t_c = round(min(t_c, span), 3)  # on the window's millisecond grid, like tau_c: the shift keeps its times distinct
    tau_c = float(np.round(rng.uniform(t_c, span) * 1000.0) / 1000.0) if span > t_c else span
    miss = float(rng.uniform(0.0, 2.0 * ZONE["r1_m"]))
    bearing = float(rng.uniform(-math.pi, math.pi))
    rotation = float(rng.uniform(-math.pi, math.pi))

    centre = _at(rows, tau_c)
    rel = rows[:, 1:3] - centre[:2]
    c, s = math.cos(rotation), math.sin(rotation)
    rotated = rel @ np.array([[c, s], [-s, c]])  # rotate each (north, east) by +rotation
    where, _ = at(t_c)
    target = np.asarray(where, dtype=float) + miss * np.array([math.cos(bearing), math.sin(bearing)])
    horizontal = rotated + target

    climb = rows[:, 3] - centre[2]
    vertical, scale = _vertical(rng, own["alt_m"], float(climb.min()), float(climb.max()))
    climb = climb * scale
    alt = own["alt_m"] + vertical + climb

    placed = np.column_stack([rows[:, 0] - (tau_c - t_c), horizontal, alt])
    # Cut at scenario time 0: a point interpolated there, then the recorded points after it.
    later = placed[placed[:, 0] > 1e-6]
    start = _at(placed, 0.0) if placed[0, 0] < 0 else placed[0, 1:]
    track_rows = np.vstack([np.concatenate([[0.0], start]), later])
    track = [{"t_s": round(float(t), 3), "north_m": round(float(n), 2), "east_m": round(float(e), 2),
              "alt_m": round(float(h), 2)} for t, n, e, h in track_rows]
    encounter = {"id": encounter_id, "ownship": own, "intruders": [{"icao": window.icao, "track": track}],
                 "zone": dict(ZONE)}
    return encounter, Placement(t_c, tau_c, miss, bearing, vertical, rotation, scale)


def from_recordings(paths, seed: int, window_s: float = 240.0, max_gap_s: float = 10.0,
                    per_window: int = 1) -> tuple[list[dict], dict]:
    """Encounters from recordings: every window placed ``per_window`` times; ids
    ``recorded-<ICAO>-<window>`` (``-<j>`` appended when ``per_window > 1``). Also a summary
    (reports read, skipped without position, aircraft, windows)."""
    reports, skipped = [], 0
    for path in paths:
        recording = read_recording(path)
        reports += recording.reports
        skipped += recording.skipped
    cut = windows(reports, window_s, max_gap_s)
    rng = np.random.default_rng(seed)
    out = []
    for w in cut:
        for j in range(per_window):
            suffix = f"-{j}" if per_window > 1 else ""
            out.append(place(w, rng, f"recorded-{w.icao}-{w.index}{suffix}")[0])
    summary = {"reports": len(reports), "skipped": skipped, "aircraft": len({r.icao for r in reports}),
               "windows": len(cut), "encounters": len(out)}
    return out, summary

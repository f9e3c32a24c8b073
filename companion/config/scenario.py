"""Scenarios and encounter sets: TOML/JSON Lines in, validated typed records out.

Theory of operation
-------------------
A scenario is one ownship with its route, the intruders (each on a constant
velocity from its t = 0 position, or along a ``track`` of timed points: straight
between them, on at the last segment's velocity after the last), the zone and
resolver settings, and optionally the ADS-B receiver (``[sensor]``,
:class:`~companion.core.sensing.SensorParams`; without it the resolver sees the truth). The same schema is read from a TOML
file (one scenario) and from a JSON Lines file (one scenario object per line
plus an ``"id"``). Each section is checked against a field table: unknown keys,
missing keys, wrong types and impossible values raise
:class:`~companion.config.schema.ConfigError`, whose message is one line naming the
file, the key, the value and the reason (the field tables' machinery is in
:mod:`companion.config.schema`). Defaults are written once: the zone's and the
resolver's are the core's :class:`~companion.core.resolvers.base.ResolverParams`.
Units are in the key names; degrees appear here only because configs use them,
and are turned into radians by the consumers that need them.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterator

from companion.config.schema import (
    ConfigError,
    Field,
    icao_address,
    latitude,
    longitude,
    non_negative,
    one_of,
    positive,
    rate_hz,
    read_section,
    read_text,
    read_toml,
    time_step,
)
from companion.core import frames, tracks
from companion.core.resolvers import RESOLVERS
from companion.core.resolvers.base import ResolverParams
from companion.core.sensing import PRESETS, SensorParams
from companion.core.vehicle import CopterModel, PlaneModel, VehicleModel

RESOLVER_MODES = tuple(RESOLVERS)
DEFAULT_RESOLVER = "cone"
VEHICLES = ("plane", "copter")


@dataclass(frozen=True, kw_only=True)
class OriginDeg:
    """A scenario's or a config's origin as written, in degrees (the core's :class:`frames.Origin` is in radians)."""

    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL

    def to_radians(self) -> frames.Origin:
        return frames.Origin.from_degrees(self.lat_deg, self.lon_deg, self.alt_m)


#: The example origin of the schema; encounter sets may leave the origin out.
DEFAULT_ORIGIN = OriginDeg(lat_deg=52.0705, lon_deg=4.3007, alt_m=0.0)


@dataclass(frozen=True, kw_only=True)
class Waypoint:
    north_m: float
    east_m: float
    alt_m: float


@dataclass(frozen=True, kw_only=True)
class Ownship:
    vehicle: str
    north_m: float
    east_m: float
    alt_m: float
    speed_m_s: float
    max_turn_rate_deg_s: float
    max_accel_m_s2: float
    max_climb_rate_m_s: float
    waypoints: tuple[Waypoint, ...]
    icao: str | None = None

    def model(self) -> VehicleModel:
        return vehicle_model(self.vehicle, self.speed_m_s, self.max_turn_rate_deg_s, self.max_accel_m_s2,
                             self.max_climb_rate_m_s)

    def evaluation_model(self) -> VehicleModel:
        """The model the fast-time evaluation flies: a copter also keeps to
        ``max_turn_rate_deg_s`` while it moves, so every trace honours every limit its
        scenario names (turn rate included), whoever checks it."""
        if self.vehicle == "copter":
            return CopterModel(self.speed_m_s, self.max_accel_m_s2, self.max_climb_rate_m_s,
                               math.radians(self.max_turn_rate_deg_s))
        return self.model()


def vehicle_model(vehicle: str, speed_m_s: float, max_turn_rate_deg_s: float, max_accel_m_s2: float,
                  max_climb_rate_m_s: float) -> VehicleModel:
    """The vehicle model of a scenario's or a vehicle config's ownship; a copter's, like an autopilot's,
    has no course-rate cap."""
    if vehicle == "copter":
        return CopterModel(speed_m_s, max_accel_m_s2, max_climb_rate_m_s)
    return PlaneModel(speed_m_s, math.radians(max_turn_rate_deg_s), max_climb_rate_m_s)


@dataclass(frozen=True, kw_only=True)
class TrackPoint:
    """One point of an intruder's track: where it is at scenario time ``t_s``."""

    t_s: float
    north_m: float
    east_m: float
    alt_m: float


@dataclass(frozen=True, kw_only=True)
class Intruder:
    """An intruder on a constant velocity from ``(north_m, east_m, alt_m)`` at t = 0, or, with a
    ``track``, along it (:mod:`companion.core.tracks`). With a track, the position and velocity
    fields hold the track's start and first segment's velocity, whatever is passed for them."""

    icao: str
    north_m: float = 0.0
    east_m: float = 0.0
    alt_m: float = 0.0
    velocity_north_m_s: float = 0.0
    velocity_east_m_s: float = 0.0
    velocity_up_m_s: float = 0.0
    callsign: str | None = None
    track: tuple[TrackPoint, ...] | None = None
    #: Equipped: in the fast-time loop it runs the scenario's resolver too (against the ownship and
    #: the other intruders), flying its own vehicle model along its initial velocity. Constant
    #: velocity only (no ``track``). The vehicle keys: None takes the ownship's.
    equipped: bool = False
    vehicle: str | None = None
    max_turn_rate_deg_s: float | None = None
    max_accel_m_s2: float | None = None

    def __post_init__(self):
        if self.equipped and self.track is not None:
            raise ValueError(f"intruder {self.icao}: equipped: an equipped intruder flies a constant velocity, "
                             "not a track")
        if self.equipped and math.hypot(self.velocity_north_m_s, self.velocity_east_m_s) <= 0.0:
            raise ValueError(f"intruder {self.icao}: equipped: an equipped intruder needs a horizontal velocity")
        if self.track is None:
            return
        object.__setattr__(self, "track", tuple(self.track))
        problem = tracks.track_problem([p.t_s for p in self.track])
        if problem is not None:
            index, reason = problem
            raise ValueError(f"intruder {self.icao}: track{'' if index is None else f'[{index}].t_s'}: {reason}")
        (n, e, a), (vn, ve, vu) = self.state_at(0.0)
        for name, value in (("north_m", n), ("east_m", e), ("alt_m", a), ("velocity_north_m_s", vn),
                            ("velocity_east_m_s", ve), ("velocity_up_m_s", vu)):
            object.__setattr__(self, name, value)

    def track_rows(self) -> list[tuple[float, float, float, float]] | None:
        """The track as ``(t_s, north_m, east_m, alt_m)`` rows (None: constant velocity)."""
        if self.track is None:
            return None
        return [(p.t_s, p.north_m, p.east_m, p.alt_m) for p in self.track]

    def state_at(self, t_s: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Position (north, east, alt) and velocity (north, east, up) at scenario time ``t_s``."""
        if self.track is None:
            return self.position_at(t_s), (self.velocity_north_m_s, self.velocity_east_m_s, self.velocity_up_m_s)
        times, points, _ = tracks.pad_tracks([self.track_rows()])
        position, velocity = tracks.track_state(times[0], points[0], t_s)
        pn, pe, pa = (float(x) for x in position)
        vn, ve, vu = (float(x) for x in velocity)
        return (pn, pe, pa), (vn, ve, vu)

    def position_at(self, t_s: float) -> tuple[float, float, float]:
        if self.track is not None:
            return self.state_at(t_s)[0]
        return (self.north_m + self.velocity_north_m_s * t_s,
                self.east_m + self.velocity_east_m_s * t_s,
                self.alt_m + self.velocity_up_m_s * t_s)

    def velocity_at(self, t_s: float) -> tuple[float, float, float]:
        """Velocity (north, east, up) at ``t_s``: a track's segment's, or the constant one."""
        return self.state_at(t_s)[1]

    def evaluation_model(self, ownship: Ownship) -> VehicleModel:
        """An equipped intruder's vehicle model in the fast-time loop: its own ``vehicle``,
        ``max_turn_rate_deg_s`` and ``max_accel_m_s2`` where given, else the ownship's; its own
        horizontal speed; the ownship's climb limit, or its own climb rate if that is larger."""
        return Ownship(vehicle=self.vehicle or ownship.vehicle, north_m=self.north_m, east_m=self.east_m,
                       alt_m=self.alt_m, speed_m_s=math.hypot(self.velocity_north_m_s, self.velocity_east_m_s),
                       max_turn_rate_deg_s=(ownship.max_turn_rate_deg_s if self.max_turn_rate_deg_s is None
                                            else self.max_turn_rate_deg_s),
                       max_accel_m_s2=ownship.max_accel_m_s2 if self.max_accel_m_s2 is None else self.max_accel_m_s2,
                       max_climb_rate_m_s=max(ownship.max_climb_rate_m_s, abs(self.velocity_up_m_s)),
                       waypoints=()).evaluation_model()


@dataclass(frozen=True, kw_only=True)
class ZoneSettings:
    r1_m: float = ResolverParams.r1_m
    r2_m: float = ResolverParams.r2_m
    margin_m: float = ResolverParams.margin_m
    r3_m: float | None = None  # the zones' vertical semi-axis; None: none (the cylinder)


@dataclass(frozen=True, kw_only=True)
class ResolverSettings:
    mode: str = DEFAULT_RESOLVER
    detection_range_m: float = ResolverParams.detection_range_m
    lookahead_s: float = ResolverParams.lookahead_s
    vertical_separation_m: float = ResolverParams.vertical_separation_m
    unsafe_check: bool = ResolverParams.unsafe_check  # paper mode only: sec. 4.2
    min_alt_m: float = ResolverParams.min_alt_m  # the floor and ceiling of vertical resolutions
    max_alt_m: float = ResolverParams.max_alt_m


@dataclass(frozen=True, kw_only=True)
class SimulationSettings:
    dt_s: float = 0.5
    time_limit_s: float | None = None  # None: derived from the route length


@dataclass(frozen=True, kw_only=True)
class Scenario:
    id: str
    origin: OriginDeg
    ownship: Ownship
    intruders: tuple[Intruder, ...]
    zone: ZoneSettings = field(default_factory=ZoneSettings)
    resolver: ResolverSettings = field(default_factory=ResolverSettings)
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    sensor: SensorParams | None = None  # None: perfect sensing (the resolver sees the truth)

    @property
    def category(self) -> str:
        return self.id.split("-", 1)[0]

    def route_length_m(self) -> float:
        points = [(self.ownship.north_m, self.ownship.east_m)] + [(w.north_m, w.east_m) for w in self.ownship.waypoints]
        return sum(math.dist(p, q) for p, q in zip(points, points[1:]))

    def resolver_params(self) -> ResolverParams:
        return resolver_params(self.zone, self.resolver)

    def time_limit_s(self) -> float:
        if self.simulation.time_limit_s is not None:
            return self.simulation.time_limit_s
        return 2.0 * self.route_length_m() / self.ownship.speed_m_s + 120.0


# --- field tables ---------------------------------------------------------------------

ORIGIN_FIELDS = {
    "lat_deg": Field(kind="number", check=latitude),
    "lon_deg": Field(kind="number", check=longitude),
    "alt_m": Field(kind="number", default=0.0),
}
WAYPOINT_FIELDS = {
    "north_m": Field(kind="number"),
    "east_m": Field(kind="number"),
    "alt_m": Field(kind="number"),
}
OWNSHIP_FIELDS = {
    "vehicle": Field(kind="string", default="plane", check=one_of(VEHICLES)),
    "north_m": Field(kind="number", default=0.0),
    "east_m": Field(kind="number", default=0.0),
    "alt_m": Field(kind="number"),
    "speed_m_s": Field(kind="number", check=positive),
    "max_turn_rate_deg_s": Field(kind="number", default=15.0, check=positive),
    "max_accel_m_s2": Field(kind="number", default=3.0, check=positive),
    "max_climb_rate_m_s": Field(kind="number", default=5.0, check=positive),
    "icao": Field(kind="string", default=None, check=icao_address),
    "waypoints": Field(kind="array"),
}
INTRUDER_FIELDS = {
    "icao": Field(kind="string", check=icao_address),
    "callsign": Field(kind="string", default=None, check=lambda v: None if len(v) <= 8 else "must be at most 8 characters"),
    "north_m": Field(kind="number"),
    "east_m": Field(kind="number"),
    "alt_m": Field(kind="number"),
    "velocity_north_m_s": Field(kind="number"),
    "velocity_east_m_s": Field(kind="number"),
    "velocity_up_m_s": Field(kind="number", default=0.0),
    "track": Field(kind="array", default=None),
    "equipped": Field(kind="bool", default=False),
    "vehicle": Field(kind="string", default=None, check=one_of(VEHICLES)),
    "max_turn_rate_deg_s": Field(kind="number", default=None, check=positive),
    "max_accel_m_s2": Field(kind="number", default=None, check=positive),
}
#: The keys that only an equipped intruder takes.
EQUIPPED_KEYS = ("vehicle", "max_turn_rate_deg_s", "max_accel_m_s2")
#: An intruder with a ``track``: its position and velocity keys may be given, and are ignored.
TRACKED_INTRUDER_FIELDS = {
    **INTRUDER_FIELDS,
    **{k: Field(kind="number", default=None) for k in ("north_m", "east_m", "alt_m", "velocity_north_m_s",
                                                       "velocity_east_m_s", "velocity_up_m_s")},
}
TRACK_POINT_FIELDS = {
    "t_s": Field(kind="number"),
    "north_m": Field(kind="number"),
    "east_m": Field(kind="number"),
    "alt_m": Field(kind="number"),
}
ZONE_FIELDS = {
    "r1_m": Field(kind="number", default=ZoneSettings.r1_m, check=positive),
    "r2_m": Field(kind="number", default=ZoneSettings.r2_m, check=positive),
    "margin_m": Field(kind="number", default=ZoneSettings.margin_m, check=non_negative),
    "r3_m": Field(kind="number", default=None, check=positive),
}
RESOLVER_FIELDS = {
    "mode": Field(kind="string", default=ResolverSettings.mode, check=one_of(RESOLVER_MODES)),
    "detection_range_m": Field(kind="number", default=ResolverSettings.detection_range_m, check=positive),
    "lookahead_s": Field(kind="number", default=ResolverSettings.lookahead_s, check=positive),
    "vertical_separation_m": Field(kind="number", default=ResolverSettings.vertical_separation_m, check=non_negative),
    "unsafe_check": Field(kind="bool", default=ResolverSettings.unsafe_check),
    "min_alt_m": Field(kind="number", default=ResolverSettings.min_alt_m),
    "max_alt_m": Field(kind="number", default=ResolverSettings.max_alt_m),
}
SIMULATION_FIELDS = {
    "dt_s": Field(kind="number", default=SimulationSettings.dt_s, check=time_step),
    "time_limit_s": Field(kind="number", default=SimulationSettings.time_limit_s, check=positive),
}


def _integer(low: int, high: int | None = None):
    def check(v):
        if float(v).is_integer() and v >= low and (high is None or v <= high):
            return None
        return f"must be an integer within [{low}, {high}]" if high is not None else f"must be an integer >= {low}"
    return check


SENSOR_FIELDS = {
    "rate_hz": Field(kind="number", default=SensorParams.rate_hz, check=rate_hz),
    "latency_s": Field(kind="number", default=SensorParams.latency_s, check=non_negative),
    "position_sigma_m": Field(kind="number", default=SensorParams.position_sigma_m, check=non_negative),
    "velocity_sigma_m_s": Field(kind="number", default=SensorParams.velocity_sigma_m_s, check=non_negative),
    "dropout": Field(kind="number", default=SensorParams.dropout,
                     check=lambda v: None if 0 <= v < 1 else "must be within [0, 1)"),
    "seed": Field(kind="number", default=SensorParams.seed, check=_integer(0, 0xFFFFFFFF)),
    "nacp": Field(kind="number", default=SensorParams.nacp, check=_integer(0, 11)),
    "nacv": Field(kind="number", default=SensorParams.nacv, check=_integer(0, 4)),
}
#: The sensor keys that are integers (the schema reads every number as a float).
_SENSOR_INTEGERS = ("seed", "nacp", "nacv")
TOP_FIELDS = {
    "id": Field(kind="string", default=None),
    "origin": Field(kind="table", default=None),
    "ownship": Field(kind="table"),
    "intruders": Field(kind="array", default=()),
    "zone": Field(kind="table", default=None),
    "resolver": Field(kind="table", default=None),
    "simulation": Field(kind="table", default=None),
    "sensor": Field(kind="table", default=None),
}


def scenario_from_dict(data: Any, source: str, default_id: str = "scenario") -> Scenario:
    """Validate one scenario object (a parsed TOML document or JSON line)."""
    top = read_section(data, TOP_FIELDS, source, "")
    origin = DEFAULT_ORIGIN
    if top["origin"] is not None:
        origin = OriginDeg(**read_section(top["origin"], ORIGIN_FIELDS, source, "origin"))

    own = read_section(top["ownship"], OWNSHIP_FIELDS, source, "ownship")
    if not own["waypoints"]:
        raise ConfigError(source, "ownship.waypoints", "must hold at least one waypoint")
    own["waypoints"] = tuple(
        Waypoint(**read_section(w, WAYPOINT_FIELDS, source, f"ownship.waypoints[{i}]"))
        for i, w in enumerate(own["waypoints"])
    )
    if own["icao"] is not None:
        own["icao"] = own["icao"].upper()
    ownship = Ownship(**own)

    intruders: list[Intruder] = []
    for i, raw in enumerate(top["intruders"]):
        tracked = isinstance(raw, dict) and "track" in raw
        values = read_section(raw, TRACKED_INTRUDER_FIELDS if tracked else INTRUDER_FIELDS, source, f"intruders[{i}]")
        values["icao"] = values["icao"].upper()
        if any(values["icao"] == other.icao for other in intruders):
            raise ConfigError(source, f"intruders[{i}].icao", f"duplicate ICAO address {values['icao']!r}")
        for key in EQUIPPED_KEYS:
            if values[key] is not None and not values["equipped"]:
                raise ConfigError(source, f"intruders[{i}].{key}", f"only for an equipped intruder (equipped = true), "
                                  f"got {values[key]!r}")
        if tracked:
            if values["equipped"]:
                raise ConfigError(source, f"intruders[{i}].equipped", "an equipped intruder flies a constant velocity "
                                  "(its route is the line along it): not with a track, got true")
            track = read_track(values["track"], source, f"intruders[{i}].track")
            values = {k: values[k] for k in ("icao", "callsign")}
            values["track"] = track
        elif values["equipped"] and math.hypot(values["velocity_north_m_s"], values["velocity_east_m_s"]) <= 0.0:
            raise ConfigError(source, f"intruders[{i}].equipped", "an equipped intruder needs a horizontal velocity "
                              "(its speed and route), got true with velocity_north_m_s = velocity_east_m_s = 0")
        intruders.append(Intruder(**values))

    zone = read_zone(top["zone"] or {}, source)
    resolver = read_resolver(top["resolver"] or {}, source)
    simulation = SimulationSettings(**read_section(top["simulation"] or {}, SIMULATION_FIELDS, source, "simulation"))
    sensor = None if top["sensor"] is None else read_sensor(top["sensor"], source)
    return Scenario(id=top["id"] or default_id, origin=origin, ownship=ownship, intruders=tuple(intruders), zone=zone,
                    resolver=resolver, simulation=simulation, sensor=sensor)


def read_track(raw, source: str, where: str) -> tuple[TrackPoint, ...]:
    """An intruder's ``track`` array, checked: at least 2 points, ``t_s`` from 0 and strictly increasing."""
    points = tuple(TrackPoint(**read_section(p, TRACK_POINT_FIELDS, source, f"{where}[{k}]"))
                   for k, p in enumerate(raw))
    problem = tracks.track_problem([p.t_s for p in points])
    if problem is not None:
        index, reason = problem
        if index is None:
            raise ConfigError(source, where, reason)
        raise ConfigError(source, f"{where}[{index}].t_s", f"{reason}, got {points[index].t_s!r}")
    return points


def read_zone(raw, source: str) -> ZoneSettings:
    """A ``[zone]`` table (of a scenario or a vehicle config), checked."""
    zone = ZoneSettings(**read_section(raw, ZONE_FIELDS, source, "zone"))
    if zone.r2_m > zone.r1_m:
        raise ConfigError(source, "zone.r2_m", f"must not exceed r1_m = {zone.r1_m:g}, got {zone.r2_m:g}")
    return zone


def read_resolver(raw, source: str) -> ResolverSettings:
    """A ``[resolver]`` table, checked."""
    resolver = ResolverSettings(**read_section(raw, RESOLVER_FIELDS, source, "resolver"))
    if resolver.max_alt_m <= resolver.min_alt_m:
        raise ConfigError(source, "resolver.max_alt_m",
                          f"must be above min_alt_m = {resolver.min_alt_m:g}, got {resolver.max_alt_m:g}")
    return resolver


def read_sensor(raw, source: str) -> SensorParams:
    """A ``[sensor]`` table (:class:`~companion.core.sensing.SensorParams`), checked."""
    values = read_section(raw, SENSOR_FIELDS, source, "sensor")
    for key in _SENSOR_INTEGERS:
        if values[key] is not None:
            values[key] = int(values[key])
    try:
        return SensorParams(**values)
    except ValueError as exc:  # the field checks above are SensorParams' own; this is a safety net
        raise ConfigError(source, "sensor", str(exc)) from None


def read_sensor_option(text: str) -> SensorParams:
    """The sensor of a ``--sensor`` option: a preset name (:data:`~companion.core.sensing.PRESETS`) or the
    path of a TOML file holding a ``[sensor]`` table. A bad one is a :class:`ConfigError`."""
    if text in PRESETS:
        return PRESETS[text]
    path = Path(text)
    if path.suffix.lower() != ".toml" and not path.exists():
        raise ConfigError(text, "<sensor>", f"neither a sensor preset ({', '.join(PRESETS)}) nor a TOML file")
    data = read_toml(path)
    if "sensor" not in data:
        raise ConfigError(text, "sensor", "missing: the file needs a [sensor] table")
    return read_sensor(data["sensor"], text)


def resolver_params(zone: ZoneSettings, resolver: ResolverSettings) -> ResolverParams:
    """The zone and resolver settings as the core's resolvers take them."""
    return ResolverParams(r1_m=zone.r1_m, r2_m=zone.r2_m, margin_m=zone.margin_m,
                          r3_m=math.inf if zone.r3_m is None else zone.r3_m,
                          detection_range_m=resolver.detection_range_m, lookahead_s=resolver.lookahead_s,
                          vertical_separation_m=resolver.vertical_separation_m, unsafe_check=resolver.unsafe_check,
                          min_alt_m=resolver.min_alt_m, max_alt_m=resolver.max_alt_m)


def load_scenario(path: str | Path) -> Scenario:
    """Read one TOML scenario; its id is the file's stem unless it names one."""
    return scenario_from_dict(read_toml(path), str(path), default_id=Path(path).stem)


def iter_encounters(path: str | Path) -> Iterator[Scenario]:
    """Read an encounter set: one JSON scenario object with an ``"id"`` per line."""
    path = Path(path)
    seen: set[str] = set()
    lines = read_text(path).splitlines()
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        source = f"{path}:{number}"
        data = encounter_object(line, source)
        if data["id"] in seen:
            raise ConfigError(source, "id", f"duplicate id {data['id']!r}")
        seen.add(data["id"])
        yield scenario_from_dict(data, source)


def encounter_object(line: str | bytes, source: str) -> dict:
    """One line of an encounter set as its JSON object, with its id checked."""
    try:
        data = json.loads(line)
    except json.JSONDecodeError as exc:
        raise ConfigError(source, "<json>", exc.msg) from None
    if not isinstance(data, dict) or not isinstance(data.get("id"), str) or not data["id"]:
        raise ConfigError(source, "id", "missing: every encounter needs a non-empty string id")
    return data


def load_encounters(path: str | Path) -> list[Scenario]:
    return list(iter_encounters(path))


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The schema object of a scenario (for writing encounter sets)."""
    data = asdict(scenario)
    data["ownship"]["waypoints"] = [asdict(w) for w in scenario.ownship.waypoints]
    data["intruders"] = [_intruder_to_dict(i) for i in scenario.intruders]
    data["ownship"] = {k: v for k, v in data["ownship"].items() if v is not None}
    data["simulation"] = {k: v for k, v in data["simulation"].items() if v is not None}
    data["zone"] = {k: v for k, v in data["zone"].items() if v is not None}  # r3_m: only when given
    if scenario.sensor is None:
        del data["sensor"]  # perfect sensing: sets without a sensor are written as before
    else:
        data["sensor"] = {k: v for k, v in data["sensor"].items() if v is not None}
    return data


_KINEMATIC_KEYS = ("north_m", "east_m", "alt_m", "velocity_north_m_s", "velocity_east_m_s", "velocity_up_m_s")


def _intruder_to_dict(intruder: Intruder) -> dict[str, Any]:
    """An intruder's schema object: a tracked one is written with its track alone (the position and
    velocity keys it would ignore are left out)."""
    data = {k: v for k, v in asdict(intruder).items() if v is not None}
    if not intruder.equipped:
        del data["equipped"]  # the default: sets without equipped intruders are written as before
    if intruder.track is not None:
        for k in _KINEMATIC_KEYS:
            del data[k]
        data["track"] = [asdict(p) for p in intruder.track]
    return data

"""VEHICLE.toml: the daemon's configuration, checked like a scenario.

Theory of operation
-------------------
A vehicle config has the sections ``[link]``, ``[vehicle]``, ``[zone]``, ``[resolver]``,
``[traffic]``, ``[guidance]``, ``[logs]`` and the optional ``[origin]`` and ``[signing]``
(MAVLink 2 signing: the key, read and checked here, is never shown); every key carries
its unit in its name and is documented in docs/config.md. Each section is checked
against a field table with the machinery of :mod:`companion.config.schema` (its
:class:`~companion.config.schema.ConfigError`: one line naming the file, the key, the value
and the reason); the tables a scenario shares (``[vehicle]``'s keys with ``[ownship]``,
``[zone]``, ``[resolver]``, ``[origin]``) are the scenario schema's, defaults included. A mission scenario (the core schema, recognised by its ``[ownship]``
table) can be given instead: the vehicle, zone, resolver and origin come from it and the
rest takes its defaults, which is what ``companion sitl`` does.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from companion.config.scenario import (
    ORIGIN_FIELDS,
    OWNSHIP_FIELDS,
    OriginDeg,
    read_resolver,
    read_zone,
    resolver_params,
    scenario_from_dict,
    vehicle_model,
)
from companion.config.schema import (
    ConfigError,
    Field,
    FlagError,
    at_least_2_hz,
    count,
    defaults,
    non_empty,
    non_negative,
    one_of,
    positive,
    rate_hz,
    read_section,
    read_toml,
    system_id,
    system_id_or_zero,
)
from companion.core import frames
from companion.core.resolvers import ResolverParams, make_resolver
from companion.daemon.guidance import ON_EXIT, GuidanceConfig
from companion.daemon.session import SessionConfig
from companion.protocol.autopilots import AUTOPILOTS
from companion.protocol.signing import key_from_passphrase, load_key_file

# Defaults are the config classes' own, so that a key left out and a class built without it agree.
LINK_FIELDS = {
    "connect": Field(kind="string", default=None),
    "autopilot": Field(kind="string", default=GuidanceConfig.autopilot, check=one_of(AUTOPILOTS)),
    "system_id": Field(kind="number", default=SessionConfig.system_id, check=system_id),
    "component_id": Field(kind="number", default=SessionConfig.component_id, check=system_id),
    "autopilot_system_id": Field(kind="number", default=SessionConfig.autopilot_system_id, check=system_id_or_zero),
    "heartbeat_timeout_s": Field(kind="number", default=SessionConfig.heartbeat_timeout_s, check=positive),
    "position_rate_hz": Field(kind="number", default=SessionConfig.position_rate_hz, check=rate_hz),
    "request_timeout_s": Field(kind="number", default=SessionConfig.request_timeout_s, check=positive),
    "request_retries": Field(kind="number", default=SessionConfig.request_retries, check=count),
    "mission_poll_s": Field(kind="number", default=SessionConfig.mission_poll_s, check=positive),
}
#: A scenario's ``[ownship]`` keys but its position and route; its ``vehicle`` is ``type`` here.
VEHICLE_FIELDS = {"type": OWNSHIP_FIELDS["vehicle"]} | {
    key: OWNSHIP_FIELDS[key] for key in ("speed_m_s", "max_turn_rate_deg_s", "max_accel_m_s2", "max_climb_rate_m_s", "icao")}
TRAFFIC_FIELDS = {
    "stale_s": Field(kind="number", default=SessionConfig.stale_s, check=positive),
    "max_tracks": Field(kind="number", default=SessionConfig.max_tracks, check=count),
    "cooperative": Field(kind="bool", default=SessionConfig.cooperative_traffic),
    "adsb_rate_hz": Field(kind="number", default=SessionConfig.adsb_rate_hz, check=rate_hz),
    "adsb_silence_s": Field(kind="number", default=SessionConfig.adsb_silence_s, check=non_negative),
}
GUIDANCE_FIELDS = {
    "command_period_s": Field(kind="number", default=GuidanceConfig.command_period_s, check=at_least_2_hz),
    "clear_hold_s": Field(kind="number", default=GuidanceConfig.clear_hold_s, check=non_negative),
    "reentry_guard_s": Field(kind="number", default=GuidanceConfig.reentry_guard_s, check=non_negative),
    "reentry_confirm_s": Field(kind="number", default=GuidanceConfig.reentry_confirm_s, check=non_negative),
    "mode_timeout_s": Field(kind="number", default=GuidanceConfig.mode_timeout_s, check=positive),
    "mode_retries": Field(kind="number", default=GuidanceConfig.mode_retries, check=count),
    "plane_command": Field(kind="string", default=GuidanceConfig.plane_command, check=one_of(("change_heading", "reposition"))),
    "reposition_distance_m": Field(kind="number", default=GuidanceConfig.reposition_distance_m, check=positive),
    "onboard_avoidance": Field(kind="string", default=SessionConfig.onboard_avoidance, check=one_of(("warn", "refuse", "ignore"))),
    "on_exit": Field(kind="string", default=GuidanceConfig.on_exit, check=one_of(ON_EXIT)),
}
LOGS_FIELDS = {
    "dir": Field(kind="string", default="logs"),
    "tlog": Field(kind="bool", default=True),
    "decisions": Field(kind="bool", default=True),
}
SIGNING_FIELDS = {
    "key_file": Field(kind="string", default=None),
    "passphrase": Field(kind="string", default=None),
    "state_file": Field(kind="string", default=None, check=non_empty),
    "accept_unsigned_adsb": Field(kind="bool", default=False),
}
VEHICLE_TOP_FIELDS = {
    "link": Field(kind="table", default=None), "vehicle": Field(kind="table"), "zone": Field(kind="table", default=None),
    "resolver": Field(kind="table", default=None), "traffic": Field(kind="table", default=None), "guidance": Field(kind="table", default=None),
    "logs": Field(kind="table", default=None), "origin": Field(kind="table", default=None), "signing": Field(kind="table", default=None),
}


@dataclass(frozen=True, kw_only=True)
class SigningConfig:
    key: bytes = field(repr=False)
    key_source: str  # what the start-up line says: the key file's path, or "passphrase"
    state_file: Path | None = None  # None: signing-state.json in the log directory
    accept_unsigned_adsb: bool = SIGNING_FIELDS["accept_unsigned_adsb"].default


@dataclass(frozen=True, kw_only=True)
class DaemonConfig:
    source: str
    connect: str | None
    session: SessionConfig
    guidance: GuidanceConfig
    resolver_name: str
    resolver_params: ResolverParams
    origin: frames.Origin | None
    log_dir: Path
    tlog: bool = LOGS_FIELDS["tlog"].default
    decisions: bool = LOGS_FIELDS["decisions"].default
    signing: SigningConfig | None = None

    def make_resolver(self):
        return make_resolver(self.resolver_name, self.resolver_params)

    def with_resolver(self, name: str) -> "DaemonConfig":
        return replace(self, resolver_name=name)

    @property
    def autopilot(self) -> str:
        return self.guidance.autopilot

    def with_autopilot(self, name: str) -> "DaemonConfig":
        return replace(self, guidance=replace(self.guidance, autopilot=name))


def _guidance_config(vehicle: str, speed, model, climb, g: dict,
                     autopilot: str = GuidanceConfig.autopilot) -> GuidanceConfig:
    return GuidanceConfig(vehicle=vehicle, speed_m_s=speed, turn_rate_rad_s=model.turn_rate_limit_rad_s(), max_climb_rate_m_s=climb,
                          command_period_s=g["command_period_s"], clear_hold_s=g["clear_hold_s"],
                          reentry_guard_s=g["reentry_guard_s"], reentry_confirm_s=g["reentry_confirm_s"],
                          mode_timeout_s=g["mode_timeout_s"], mode_retries=int(g["mode_retries"]),
                          plane_command=g["plane_command"], reposition_distance_m=g["reposition_distance_m"],
                          autopilot=autopilot, on_exit=g["on_exit"])


def read_key_file(path: str, source: str, key: str) -> bytes:
    """The signing key in a key file named by a config's ``key``; a :class:`ConfigError` (never showing the
    key) if there is none."""
    try:
        return load_key_file(path)
    except ValueError as exc:
        raise ConfigError(source, key, _key_file_reason(exc, path)) from None


def key_file_flag(path: str, flag: str) -> bytes:
    """The signing key in a key file named by a command-line flag; a :class:`FlagError` (never showing the
    key) if there is none."""
    try:
        return load_key_file(path)
    except ValueError as exc:
        raise FlagError(flag, _key_file_reason(exc, path)) from None


def _key_file_reason(exc: ValueError, path) -> str:
    return f"{exc}, got {str(path)!r}"


def _signing_config(raw, source: str) -> SigningConfig | None:
    # checked before the table so that a passphrase of the wrong type is not echoed either
    if isinstance(raw, dict) and "passphrase" in raw and not (isinstance(raw["passphrase"], str) and raw["passphrase"]):
        raise ConfigError(source, "signing.passphrase", "must be a non-empty string, got <hidden>")
    sig = read_section(raw, SIGNING_FIELDS, source, "signing")
    if sig["key_file"] is not None and sig["passphrase"] is not None:
        raise ConfigError(source, "signing.passphrase", "give key_file or passphrase, not both, got <hidden>")
    if sig["key_file"] is not None:
        key, key_source = read_key_file(sig["key_file"], source, "signing.key_file"), sig["key_file"]
    elif sig["passphrase"] is not None:
        key, key_source = key_from_passphrase(sig["passphrase"]), "passphrase"
    elif sig["state_file"] is not None or sig["accept_unsigned_adsb"]:
        raise ConfigError(source, "signing", "key_file or passphrase missing (without one the link is unsigned)")
    else:
        return None
    state = Path(sig["state_file"]) if sig["state_file"] is not None else None
    return SigningConfig(key=key, key_source=key_source, state_file=state, accept_unsigned_adsb=sig["accept_unsigned_adsb"])


#: Keys read under their old names too (old: new), for configs written before the rename.
RENAMED_GUIDANCE_KEYS = {"ardupilot_avoidance": "onboard_avoidance"}  # it governs PX4's NAV_TRAFF_AVOID as well


def _renamed(raw, renames: dict[str, str], source: str, where: str):
    """``raw`` with old key names read as their new ones; both names at once is an error."""
    if not isinstance(raw, dict):
        return raw  # read_section says what is wrong with it
    out = dict(raw)
    for old, new in renames.items():
        if old in out:
            if new in out:
                raise ConfigError(source, f"{where}.{old}", f"the old name of {where}.{new}, which is given too")
            out[new] = out.pop(old)
    return out


def config_from_dict(data, source: str) -> DaemonConfig:
    """A vehicle config, or a scenario (with ``[ownship]``), validated."""
    if isinstance(data, dict) and "ownship" in data:
        return _from_scenario(scenario_from_dict(data, source, Path(source).stem), source)
    top = read_section(data, VEHICLE_TOP_FIELDS, source, "")
    link = read_section(top["link"] or {}, LINK_FIELDS, source, "link")
    veh = read_section(top["vehicle"], VEHICLE_FIELDS, source, "vehicle")
    zone = read_zone(top["zone"] or {}, source)
    res = read_resolver(top["resolver"] or {}, source)
    traffic = read_section(top["traffic"] or {}, TRAFFIC_FIELDS, source, "traffic")
    guid = read_section(_renamed(top["guidance"] or {}, RENAMED_GUIDANCE_KEYS, source, "guidance"), GUIDANCE_FIELDS,
                        source, "guidance")
    logs = read_section(top["logs"] or {}, LOGS_FIELDS, source, "logs")
    signing = _signing_config(top["signing"], source) if top["signing"] is not None else None
    origin = None
    if top["origin"] is not None:
        origin = OriginDeg(**read_section(top["origin"], ORIGIN_FIELDS, source, "origin")).to_radians()
    session = SessionConfig(system_id=int(link["system_id"]), component_id=int(link["component_id"]),
                            autopilot_system_id=int(link["autopilot_system_id"]),
                            heartbeat_timeout_s=link["heartbeat_timeout_s"], position_rate_hz=link["position_rate_hz"],
                            request_timeout_s=link["request_timeout_s"], request_retries=int(link["request_retries"]),
                            onboard_avoidance=guid["onboard_avoidance"],
                            own_icao=int(veh["icao"], 16) if veh["icao"] else None, stale_s=traffic["stale_s"],
                            max_tracks=int(traffic["max_tracks"]), cooperative_traffic=traffic["cooperative"],
                            adsb_rate_hz=traffic["adsb_rate_hz"], adsb_silence_s=traffic["adsb_silence_s"],
                            mission_poll_s=link["mission_poll_s"])
    model = vehicle_model(veh["type"], veh["speed_m_s"], veh["max_turn_rate_deg_s"], veh["max_accel_m_s2"],
                          veh["max_climb_rate_m_s"])
    guidance = _guidance_config(veh["type"], veh["speed_m_s"], model, veh["max_climb_rate_m_s"], guid,
                                link["autopilot"])
    return DaemonConfig(source=source, connect=link["connect"], session=session, guidance=guidance, resolver_name=res.mode, resolver_params=resolver_params(zone, res), origin=origin,
                        log_dir=Path(logs["dir"]),
                        tlog=logs["tlog"], decisions=logs["decisions"], signing=signing)


def _from_scenario(scenario, source: str) -> DaemonConfig:
    own = scenario.ownship
    guid = defaults(GUIDANCE_FIELDS)
    session = SessionConfig(own_icao=int(own.icao, 16) if own.icao else None)
    guidance = _guidance_config(own.vehicle, own.speed_m_s, own.model(), own.max_climb_rate_m_s, guid)
    return DaemonConfig(source=source, connect=None, session=session, guidance=guidance, resolver_name=scenario.resolver.mode, resolver_params=scenario.resolver_params(),
                        origin=scenario.origin.to_radians(), log_dir=Path(LOGS_FIELDS["dir"].default))


def load_config(path: str | Path) -> DaemonConfig:
    return config_from_dict(read_toml(path), str(path))

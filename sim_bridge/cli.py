"""``sim-bridge SCENARIO.toml [--out CONN ...] [--speedup K] [--seed S] [--trace DIR] ...``"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from companion.config.scenario import Scenario, load_scenario
from companion.config.schema import ConfigError, FlagError
from companion.core.sensing import SensorParams
from companion.protocol.autopilots import AUTOPILOTS
from companion.protocol.endpoints import ConnectionStringError, parse_connection
from companion.protocol.signing import Signing, key_from_passphrase, load_key_file
from sim_bridge.links import open_link
from sim_bridge.shell import Shell, TraceWriter, local_address
from sim_bridge.traffic import RandomTrafficSpec
from sim_bridge.vehicle import SimOptions, SimVehicle

DEFAULT_OUT = "udpout:127.0.0.1:14550"
#: What ArduPilot takes unsigned on a signed port (GCS_Signing.cpp): the radios' own reports.
UNSIGNED_ACCEPTED_IDS = (109, 166)  # RADIO_STATUS, RADIO


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _non_negative(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _probability(text: str) -> float:
    value = float(text)
    if not 0 <= value < 1:
        raise argparse.ArgumentTypeError(f"must be within [0, 1), got {text}")
    return value


def _share(text: str) -> float:
    value = float(text)
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"must be within [0, 1], got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sim-bridge",
        description="Run one scenario as a MAVLink 2 vehicle (ArduPilot or PX4 semantics, system 1, component 1) "
                    "with its intruders sent as ADSB_VEHICLE.")
    p.add_argument("scenario", type=Path, help="scenario TOML file")
    p.add_argument("--out", action="append", metavar="CONN",
                   help=f"connection string: udpout:HOST:PORT, udpin:HOST:PORT, tcpin:HOST:PORT, tcp:HOST:PORT; "
                        f"repeat for several clients (default {DEFAULT_OUT})")
    p.add_argument("--speedup", type=_positive, default=1.0, metavar="K", help="run K times faster than real time")
    p.add_argument("--seed", type=int, default=None, metavar="S",
                   help="seed of the sensor model and the random traffic (default: the scenario's [sensor] seed, "
                        "else 0)")
    p.add_argument("--trace", type=Path, metavar="DIR", help="write the ground truth to DIR/<scenario stem>.csv")
    p.add_argument("--autopilot", choices=AUTOPILOTS, default=SimOptions.autopilot,
                   help=f"autopilot semantics: modes, parameters, mission numbering, guided/offboard "
                        f"(default {SimOptions.autopilot})")
    start = p.add_mutually_exclusive_group()
    start.add_argument("--start-now", action="store_true",
                       help="start the scenario clock at once instead of holding at t = 0 "
                            "until MAV_CMD_MISSION_START or SIM_START = 1")
    start.add_argument("--start-grounded", action="store_true",
                       help="start disarmed on the ground at home (clock running) for an arm/takeoff flow")
    p.add_argument("--duration", type=_positive, metavar="S", help="stop after S seconds of scenario time")
    # The ADS-B receiver: the scenario's [sensor] table (docs/config.md) unless a flag says otherwise.
    p.add_argument("--adsb-rate", type=_positive, default=None, metavar="HZ",
                   help=f"ADSB_VEHICLE rate per intruder (default: the scenario's sensor.rate_hz, else "
                        f"{SensorParams.rate_hz:g})")
    p.add_argument("--adsb-position-sigma", type=_non_negative, default=None, metavar="M",
                   help="ADS-B position noise, standard deviation per axis (m; default: the scenario's "
                        "sensor.position_sigma_m, else 0)")
    p.add_argument("--adsb-velocity-sigma", type=_non_negative, default=None, metavar="M_S",
                   help="ADS-B velocity noise, standard deviation per axis (m/s; default: the scenario's "
                        "sensor.velocity_sigma_m_s, else 0)")
    p.add_argument("--adsb-dropout", type=_probability, default=None, metavar="P",
                   help="probability that an ADS-B report is lost (default: the scenario's sensor.dropout, else 0)")
    p.add_argument("--adsb-latency", type=_non_negative, default=None, metavar="S",
                   help="age of the state an ADS-B report carries (s; default: the scenario's sensor.latency_s, "
                        "else 0)")
    p.add_argument("--adsb-ownship", action="store_true",
                   help="also send the ownship's own ADS-B Out as ADSB_VEHICLE (needs ownship.icao in the scenario)")
    signing = p.add_mutually_exclusive_group()
    signing.add_argument("--signing-key-file", type=Path, metavar="PATH",
                         help="MAVLink 2 signing with this key (32 raw bytes or 64 hex digits): everything sent is "
                              "signed, unsigned and badly signed messages are ignored (but RADIO_STATUS, RADIO)")
    signing.add_argument("--signing-passphrase", metavar="TEXT",
                         help="as --signing-key-file, the key being SHA-256 of TEXT (MAVProxy's `signing setup TEXT`)")
    p.add_argument("--random-traffic", type=int, default=0, metavar="N",
                   help="besides the scenario's intruders, N at a time of an endless random stream: each appears, "
                        "crosses and leaves, then another takes its place (seeded by --seed; default 0: none)")
    p.add_argument("--random-conflicts", type=_share, default=RandomTrafficSpec.conflict_share, metavar="P",
                   help=f"share of the random intruders aimed at the ownship (default {RandomTrafficSpec.conflict_share})")
    p.add_argument("--loop-mission", action="store_true",
                   help="end the scenario's mission with a DO_JUMP back to its first waypoint, repeated for ever")
    p.add_argument("--quiet", action="store_true", help="no start-up line")
    p.add_argument("--verbose", action="store_true", help="print every message received (but heartbeats) to stderr")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
    except ConfigError as exc:
        print(f"sim-bridge: {exc}", file=sys.stderr)
        return 2
    try:
        endpoints = [parse_connection(c, serial=False) for c in (args.out or [DEFAULT_OUT])]
    except ConnectionStringError as exc:
        print(f"sim-bridge: {exc}", file=sys.stderr)
        return 2
    if args.adsb_rate is not None and args.adsb_rate > 50:
        print("sim-bridge: --adsb-rate must be at most 50 Hz", file=sys.stderr)
        return 2
    try:
        signing = _signing(args)
    except FlagError as exc:
        print(f"sim-bridge: {exc.flag}: {exc.reason}", file=sys.stderr)
        return 2
    sensor = resolve_sensor(args, scenario)
    options = SimOptions(start_now=args.start_now, start_grounded=args.start_grounded, adsb_rate_hz=sensor.rate_hz,
                         sensor=sensor, seed=sensor.seed, adsb_ownship=args.adsb_ownship, autopilot=args.autopilot,
                         random_traffic=RandomTrafficSpec(args.random_traffic, args.random_conflicts)
                         if args.random_traffic > 0 else None, loop_mission=args.loop_mission)
    vehicle = SimVehicle(scenario, options)
    links = []
    try:
        for endpoint in endpoints:
            links.append(open_link(endpoint, signing))
    except OSError as exc:
        print(f"sim-bridge: cannot open {endpoint}: {exc.strerror or exc}", file=sys.stderr)
        for link in links:
            link.close()
        return 2
    trace = TraceWriter(args.trace / f"{args.scenario.stem}.csv", vehicle.traffic.width) if args.trace else None
    if not args.quiet:
        state = "started" if vehicle.started else "held at t = 0 (MAV_CMD_MISSION_START or SIM_START = 1 starts it)"
        print(f"sim-bridge: {scenario.id}: {args.autopilot} {scenario.ownship.vehicle}, "
              f"{len(scenario.intruders)} intruder(s), "
              f"speedup {args.speedup:g}, {state}{'; signed' if signing else ''}; "
              f"links: {', '.join(local_address(link) for link in links)}",
              flush=True)
    return Shell(vehicle, links, args.speedup, trace, args.duration, verbose=args.verbose).run()


#: The ``--adsb-*`` flags and ``--seed``, by the sensor key each overrides.
SENSOR_FLAGS = {"rate_hz": "adsb_rate", "position_sigma_m": "adsb_position_sigma",
                "velocity_sigma_m_s": "adsb_velocity_sigma", "dropout": "adsb_dropout", "latency_s": "adsb_latency",
                "seed": "seed"}


def resolve_sensor(args, scenario: Scenario) -> SensorParams:
    """The receiver to simulate: the scenario's ``[sensor]`` (a perfect 2 Hz one without it, seed 0), each key
    a flag gives replaced by the flag's value. Its ``seed`` is the run's (sensor noise and random traffic)."""
    given = {key: getattr(args, flag) for key, flag in SENSOR_FLAGS.items() if getattr(args, flag) is not None}
    return replace(scenario.sensor or SensorParams(), **given)


def _signing(args) -> Signing | None:
    """The signing state the flags ask for; a FlagError (never showing the key) if they are bad."""
    if args.signing_passphrase is not None:
        try:
            key = key_from_passphrase(args.signing_passphrase)
        except ValueError as exc:
            raise FlagError("--signing-passphrase", f"{exc}, got <hidden>") from None
    elif args.signing_key_file is not None:
        try:
            key = load_key_file(args.signing_key_file)
        except ValueError as exc:
            raise FlagError("--signing-key-file", f"{exc}, got {str(args.signing_key_file)!r}") from None
    else:
        return None
    return Signing(key, allow_unsigned=UNSIGNED_ACCEPTED_IDS)


if __name__ == "__main__":
    sys.exit(main())

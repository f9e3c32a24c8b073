"""``companion sitl``: its flags, and the run they ask for: beside sim-bridge (:class:`companion.sitl.bundled.SitlRun`),
or with ``--ardupilot PATH`` / ``--px4 PATH`` beside a real SITL binary (:class:`companion.sitl.real.RealSitlRun`,
:class:`companion.sitl.real_px4.Px4SitlRun`; docs/real_sitl.md). Each prints the summary and writes what the flags
ask for (:mod:`companion.sitl.outputs`); the children always get SIGTERM, also on Ctrl-C or a SIGTERM of ours."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

from companion.config.scenario import RESOLVER_MODES, load_scenario
from companion.config.schema import FlagError
from companion.core import compiled
from companion.daemon.config import key_file_flag
from companion.protocol import autopilots
from companion.protocol.signing import key_from_passphrase
from companion.sitl.bundled import MAX_PX4_SPEEDUP, SitlRun
from companion.sitl.outputs import format_daemon_line, format_summary, write_outputs
from companion.sitl.processes import SitlError, interrupt
from companion.sitl.real import RealSitlRun
from companion.sitl.real_px4 import PX4_AIRFRAMES, Px4SitlRun, px4_romfs


def cmd_sitl(args) -> int:
    # The resolver's compiled loops built (the first time ever) here, before the daemon starts: its
    # start-up then only loads them.
    compiled()
    if args.ardupilot or args.px4:  # a real autopilot binary instead of sim-bridge
        return cmd_sitl_real(args)
    if args.speedup is None:
        args.speedup = 10.0
    log_dir = args.log_dir or str(Path("out") / "sitl" / Path(args.scenario).stem)
    through_mavsdk = autopilots.family(args.autopilot).through_mavsdk
    if through_mavsdk and (args.signing_key_file or args.signing_passphrase):
        print("companion: sitl: signing is not available with --autopilot px4 (the daemon's MAVSDK link is unsigned)",
              file=sys.stderr)
        return 2
    if through_mavsdk and args.speedup > MAX_PX4_SPEEDUP:
        print(f"companion: sitl: --speedup {args.speedup:g}: at most {MAX_PX4_SPEEDUP:g} with --autopilot px4 (MAVSDK's "
              f"round trips are wall time, and the simulated PX4 leaves OFFBOARD after COM_OF_LOSS_T = 1 s of "
              f"simulated time without a setpoint)", file=sys.stderr)
        return 2
    run = SitlRun(args.scenario, args.speedup, args.resolver, log_dir, args.trace, seed=args.seed,
                  autopilot=args.autopilot, signing_key=_signing_key(args))
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        run.start()
        reached = run.run_to_end()
    except SitlError as exc:
        print(f"companion: sitl: {exc}", file=sys.stderr)
        return 1
    finally:  # also on Ctrl-C / SIGTERM: never leave the simulator or the daemon behind
        run.stop()
        signal.signal(signal.SIGTERM, previous)
    summary, trace, result = run.summary(reached)
    print(format_summary(summary))
    write_outputs(args, summary, run.scenario, trace, run.resolver, result)
    run.cleanup()
    return 0


def _signing_key(args) -> bytes | None:
    """The key the flags give; a FlagError naming the flag (never the key) if they are bad."""
    if args.signing_passphrase is not None:
        try:
            return key_from_passphrase(args.signing_passphrase)
        except ValueError as exc:
            raise FlagError("--signing-passphrase", f"{exc}, got <hidden>") from None
    if args.signing_key_file is not None:
        return key_file_flag(args.signing_key_file, "--signing-key-file")
    return None


def add_sitl_parser(sub) -> None:
    p = sub.add_parser("sitl", help="fly a scenario through sim-bridge and the daemon over loopback UDP")
    p.add_argument("scenario", help="a TOML scenario")
    p.add_argument("--speedup", type=float, default=None, metavar="K", help="simulated time K times the wall clock "
                                                                           "(default 10; 1 with --ardupilot/--px4)")
    p.add_argument("--resolver", choices=RESOLVER_MODES, help="default: the scenario's")
    p.add_argument("--plot", metavar="OUT.png")
    p.add_argument("--json", metavar="OUT")
    p.add_argument("--trace", metavar="DIR", help="write the ground truth to DIR/<scenario stem>.csv")
    p.add_argument("--log-dir", metavar="DIR", help="the daemon's tlog and decision log (default out/sitl/<scenario stem>)")
    p.add_argument("--seed", type=int, default=None,
                   help="the simulator's sensor-noise seed (default: the scenario's [sensor] seed, else 0)")
    p.add_argument("--autopilot", choices=autopilots.AUTOPILOTS, default="ardupilot",
                   help="the simulator's flavour and the daemon's backend (px4: MAVSDK offboard; docs/px4.md)")
    real = p.add_mutually_exclusive_group()
    real.add_argument("--ardupilot", metavar="PATH", help="fly beside this ArduPilot SITL binary (arducopter or "
                                                           "arduplane, by the scenario's vehicle) instead of sim-bridge "
                                                           "(docs/real_sitl.md)")
    real.add_argument("--px4", metavar="PATH", help="fly beside this PX4 SITL binary (SIH) with the daemon's "
                                                     "--autopilot px4 path (docs/real_sitl.md)")
    p.add_argument("--defaults", metavar="PARM", action="append",
                   help="with --ardupilot: a defaults file for the SITL (repeatable; default: ArduPilot's "
                        "Tools/autotest copter or plane defaults found from the binary)")
    p.add_argument("--ardupilot-avoidance", action="store_true",
                   help="with --ardupilot: leave ArduPilot's own ADS-B avoidance on (AVD_ENABLE=1; default 0)")
    p.add_argument("--verbose", action="store_true", help="with --ardupilot/--px4: say each set-up step")
    signing = p.add_mutually_exclusive_group()
    signing.add_argument("--signing-key-file", metavar="PATH",
                         help="sign the simulator's and the daemon's link with this key "
                              "(32 raw bytes or 64 hex digits)")
    signing.add_argument("--signing-passphrase", metavar="TEXT", help="... with SHA-256 of TEXT as the key")
    p.set_defaults(func=cmd_sitl)


def check_binary(path: str, flag: str) -> str | None:
    """None if ``path`` is an executable file, else the one-line reason."""
    if not os.path.isfile(path):
        return f"{flag} {path}: no such file"
    if not os.access(path, os.X_OK):
        return f"{flag} {path}: not executable"
    return None


def cmd_sitl_real(args) -> int:
    """``companion sitl --ardupilot PATH`` and ``companion sitl --px4 PATH`` (docs/real_sitl.md)."""
    flag, path = ("--ardupilot", args.ardupilot) if args.ardupilot else ("--px4", args.px4)
    problem = check_binary(path, flag)
    if problem is None and args.ardupilot:
        vehicle = load_scenario(args.scenario).ownship.vehicle
        other = "plane" if vehicle == "copter" else "copter"
        if other in Path(path).name and vehicle not in Path(path).name:
            problem = f"--ardupilot {path}: a {other} binary, but {args.scenario} flies a {vehicle}"
    if problem is None and args.px4:
        vehicle = load_scenario(args.scenario).ownship.vehicle
        if vehicle not in PX4_AIRFRAMES:
            problem = (f"--px4: {args.scenario} flies a {vehicle}; the harness flies PX4's SIH "
                       f"{', '.join(PX4_AIRFRAMES)} ({', '.join(m for _, m in PX4_AIRFRAMES.values())}) only")
        elif not px4_romfs(Path(path)).is_dir():
            problem = f"--px4 {path}: no ROMFS at {px4_romfs(Path(path))} (the build's etc/ beside bin/)"
        elif args.defaults or args.ardupilot_avoidance:
            problem = "--px4: --defaults and --ardupilot-avoidance are for --ardupilot"
    if problem is None and (args.signing_key_file or args.signing_passphrase):
        problem = f"{flag}: signing is not set up on a real SITL by this harness; fly it unsigned"
    if problem:
        print(f"companion: sitl: {problem}", file=sys.stderr)
        return 2
    for d in args.defaults or []:
        if not os.path.isfile(d):
            print(f"companion: sitl: --defaults {d}: no such file", file=sys.stderr)
            return 2
    speedup = args.speedup if args.speedup is not None else 1.0
    run_class = Px4SitlRun if args.px4 else RealSitlRun
    log_dir = args.log_dir or str(Path("out") / f"sitl_{run_class.autopilot}" / Path(args.scenario).stem)
    if args.px4:
        run = Px4SitlRun(Path(args.scenario), Path(path), speedup, args.resolver, Path(log_dir), quiet=not args.verbose)
    else:
        run = RealSitlRun(Path(args.scenario), Path(path), speedup, args.resolver, Path(log_dir),
                          [Path(d) for d in args.defaults] if args.defaults else None, args.ardupilot_avoidance,
                          quiet=not args.verbose)
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        run.start()
        run.run_to_end()
    except SitlError as exc:
        print(f"companion: sitl: {exc}", file=sys.stderr)
        return 1
    finally:
        run.stop()
        signal.signal(signal.SIGTERM, previous)
    result = run.summary(Path(args.trace) if args.trace else None)
    s = result.summary
    print(format_summary(s))
    print(format_daemon_line(s))
    write_outputs(args, s, run.scenario, result.trace, run.resolver, result.outcome)
    run.cleanup()
    return 0

"""``companion run --config VEHICLE.toml --connect CONN``: the daemon's loop.

Theory of operation
-------------------
One thread. Each turn the loop waits (at most ``TICK_S``) for input, drains everything
that has arrived through the :class:`~companion.daemon.link.Link`, hands each record to
the pure :class:`~companion.daemon.session.Session`, then lets it tick (heartbeat,
retries, link health) and decide once (if anything new arrived), and sends what it
returned. Draining before deciding is what keeps the latency low under a flood: one
decision per batch, not one per message. Events go to the JSON-lines decision log, the
important ones also to stdout. SIGINT and SIGTERM end the loop at the next turn; a vehicle
we hold in GUIDED is handed back as ``guidance.on_exit`` says (the mode change is repeated
until the heartbeat shows it, for at most :data:`EXIT_CONFIRM_S`), an ``exit`` record and
the summary end the decision log, and the status is 0. Nothing received can stop the loop.

Counters. Every ``COUNTERS_PERIOD_S`` of wall time, and once at exit, the decision log gets
a ``counters`` record: every codec counter (``codec``: frames by outcome, garbage bytes and
runs), the traffic table's (``traffic``: accepted, each drop reason) and the session's
(``session``). Every ``STATUS_PERIOD_S`` the autopilot (and so the ground station) gets a
STATUSTEXT summary of them, ``DAA: rx R drop D trk T`` (:func:`status_summary`).
On a signed link (``[signing]`` in the config, or ``--signing-key-file``) the signing
timestamp goes to its state file every ``STATE_PERIOD_S`` and on exit
(:mod:`companion.daemon.signing`), and whenever frames were dropped for their signature
since the last write a ``signing_dropped`` event gives the link's counts so far.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections import deque
from dataclasses import replace
from pathlib import Path

from companion.config.scenario import RESOLVER_MODES
from companion.core import compiled
from companion.daemon.config import DaemonConfig, SigningConfig, key_file_flag, load_config
from companion.daemon.link import Link, open_link
from companion.daemon.session import Session
from companion.daemon.signing import SigningState
from companion.extras import require
from companion.protocol import StatusText
from companion.protocol import constants as C
from companion.protocol.autopilots import AUTOPILOTS, family
from companion.protocol.endpoints import ConnectionStringError
from companion.protocol.signing import REFUSED

TICK_S = 0.02
#: On exit, how long (wall time) to wait for the heartbeat to show the mode handed back, and how
#: often to ask again meanwhile.
EXIT_CONFIRM_S = 2.0
EXIT_RESEND_S = 0.5
#: The summary's turn_ms percentiles are over this many of the latest turns that sent something.
LATENCY_TURNS = 10_000
#: Events worth a line on stdout (the rest go to the decision log only).
LOUD_EVENTS = {"autopilot_found", "autopilot_silent", "autopilot_back", "autopilot_rebooted", "mission", "phase",
               "onboard_avoidance", "vehicle_type_mismatch", "mission_download_failed", "fallback_reposition",
               "mode_refused", "signing_dropped", "command_refused", "mission_changed", "no_mission",
               "adsb_stream_off", "adsb_disabled", "adsb_silent", "adsb_radius_short", "stream_refused", "daemon_stalled", "take_up"}
COUNTERS_PERIOD_S = 10.0
STATUS_PERIOD_S = 30.0
#: Session counters that are input dropped as bad (the rest count what was received or done).
SESSION_DROPS = ("handler_errors", "bad_own_position")
#: A loop turn this much later than the last one is a stall of the daemon itself (Session.stalled): PX4's
#: COM_OF_LOSS_T (1 s) less a command period, so that a stall long enough for PX4's offboard-loss failsafe is
#: noticed as ours (turns are normally 20 ms apart; a loaded 2-core machine showed gaps near 0.5 s).
STALL_S = 0.75


def status_summary(counters: dict) -> str:
    """A ``counters`` record in a STATUSTEXT's 50 characters: messages received (valid MAVLink), input dropped
    (codec: frames and garbage runs, signature refusals; traffic: reports; session: bad own positions and handler
    errors), tracks, and what is wrong with the ADS-B feed, if anything (Session.adsb_status)."""
    codec, traffic = counters["codec"], counters["traffic"] or {}
    dropped = codec["malformed"] + sum(codec.get(name, 0) for name in REFUSED) + \
        sum((traffic.get("dropped") or {}).values()) + \
        sum(counters["session"].get(name, 0) for name in SESSION_DROPS)
    adsb = counters.get("adsb", "ok")
    feed = f" ADSB {adsb.upper()}" if adsb in ("disabled", "stream_off", "silent") else ""
    return f"DAA: rx {codec['received'] + codec['unknown']} drop {dropped} trk {traffic.get('tracks', 0)}{feed}"[:50]


class DecisionLog:
    def __init__(self, path: Path | None):
        self.file = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.file = path.open("a", buffering=1 << 16)

    def write(self, record: dict) -> None:
        if self.file is not None:
            self.file.write(json.dumps(record, separators=(",", ":"), default=str) + "\n")

    def close(self) -> None:
        if self.file is not None:
            self.file.close()


class Daemon:
    """The loop around one :class:`Session` and one :class:`Link`."""

    def __init__(self, config: DaemonConfig, link, log_dir: Path | None = None, quiet: bool = False,
                 out=sys.stdout, *, signing: SigningState | None = None, tlog_path: Path | None = None,
                 stamp: str | None = None, clock=time.monotonic, wall_clock=time.time):
        """The loop over ``link`` (a :class:`Link`, a MAVSDK link, or an in-memory
        :class:`~companion.protocol.memory.MemoryLink`), already open: :meth:`open` builds the link the
        config and a connection string name, as ``companion run`` does. ``signing`` is the state of the
        link's signing (saved by the loop), ``tlog_path`` where the link writes its tlog (for the log only).
        ``clock`` is the loop's monotonic time (turns, periods, the exit's deadlines), ``wall_clock`` the
        time stamped on the logs and sent with the link's records."""
        self.config = config
        self.quiet = quiet
        self.out = out
        self.clock = clock
        self.wall_clock = wall_clock
        log_dir = Path(log_dir) if log_dir is not None else config.log_dir
        stamp = stamp or time.strftime("%Y%m%d-%H%M%S")
        self.tlog_path = tlog_path
        self.decisions_path = log_dir / f"daemon-{stamp}.jsonl" if config.decisions else None
        self.signing = signing
        self.link = link
        self._signing_drops = dict.fromkeys(REFUSED, 0)
        self.session = Session(config.session, config.guidance, config.make_resolver(), config.origin)
        self.log = DecisionLog(self.decisions_path)
        self.stop = False
        self.stop_signal: str | None = None
        # the latest turns only: a list of every turn grows for as long as the daemon runs (megabytes a day)
        self.latency_s: deque[float] = deque(maxlen=LATENCY_TURNS)
        self.max_turn_s = 0.0
        self.turn_errors = 0
        self._last_turn_wall: float | None = None
        self._next_counters_wall = clock() + COUNTERS_PERIOD_S
        self._next_status_wall = clock() + STATUS_PERIOD_S

    @classmethod
    def open(cls, config: DaemonConfig, connect: str, log_dir: Path | None = None, quiet: bool = False,
             out=sys.stdout) -> "Daemon":
        """The daemon on the link ``connect`` names (with its tlog and signing state, as the config says)."""
        log_dir = Path(log_dir) if log_dir is not None else config.log_dir
        stamp = time.strftime("%Y%m%d-%H%M%S")
        tlog_path = log_dir / f"daemon-{stamp}.tlog" if config.tlog else None
        signing = SigningState(config.signing, log_dir, config.source) if config.signing is not None else None
        if family(config.autopilot).through_mavsdk:
            require("mavsdk", "px4", "the PX4 path (--autopilot px4)")
            from companion.daemon.mavsdk_link import MavsdkLink  # MAVSDK's native library: loaded only for PX4

            tlog_path = None  # MAVSDK hands out no raw packets
            link = MavsdkLink(connect, config.guidance.vehicle, config.session.system_id,
                              config.session.component_id)
        else:
            link: Link = open_link(connect, config.session.system_id, config.session.component_id,
                                   tlog_path, signing.signing if signing is not None else None)
        return cls(config, link, log_dir, quiet, out, signing=signing, tlog_path=tlog_path, stamp=stamp)

    def say(self, text: str) -> None:
        if not self.quiet:
            print(f"companion: {text}", file=self.out, flush=True)

    def run(self, duration_s: float | None = None) -> int:
        previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        session, link = self.session, self.link
        port = f" (local port {link.local_port})" if link.local_port else ""
        self.say(f"daemon {self.config.session.system_id}/{self.config.session.component_id} on "
                 f"{link.endpoint}{port}, resolver {self.config.resolver_name}, vehicle {self.config.guidance.vehicle}; "
                 f"tlog {self.tlog_path}, decisions {self.decisions_path}")
        if self.signing is not None:
            self.say(f"signed link: key from {self.signing.key_source}, timestamps in {self.signing.path}, "
                     f"unsigned ADSB_VEHICLE {'accepted' if self.signing.accept_unsigned_adsb else 'dropped'}")
        start = self.clock()
        status = 0
        try:
            while not self.stop:
                wall = self.clock()
                try:
                    self._turn()
                except Exception as exc:  # noqa: BLE001 - one bad turn must not end the daemon
                    self.turn_errors += 1
                    if self.turn_errors <= 5:
                        self.say(f"error in a loop turn (continuing): {exc!r}")
                    time.sleep(TICK_S)
                if session.fatal:
                    self.say(f"error: {session.fatal}")
                    status = 3
                    break
                if duration_s is not None and wall - start >= duration_s:
                    break
        finally:
            self._finish()  # under our handlers still: a second signal must not cut the hand-back short
            for s, handler in previous.items():
                signal.signal(s, handler)
        return status

    def _turn(self) -> None:
        session, link = self.session, self.link
        link.wait(TICK_S)
        wall = self.clock()  # after the wait: the time the input is handled at
        if self._last_turn_wall is not None and wall - self._last_turn_wall > STALL_S:
            session.stalled(wall, wall - self._last_turn_wall)  # before what queued up meanwhile is handled
        self._last_turn_wall = wall
        out: list = []
        arrived = link.receive(self.wall_clock())
        for inbound in arrived:
            out += session.handle(inbound, wall)
        if session.target is not None and link.target_system != session.target[0]:
            link.set_target(session.target[0])
        out += session.tick(wall)
        out += session.decide(wall)
        out += self._periodic(wall)
        if out:
            link.send(out, self.wall_clock())
            if arrived:
                self.latency_s.append(self.clock() - wall)
        self._log_events(wall)
        if self.signing is not None and self.signing.due(wall):
            self._save_signing()
        turn = self.clock() - wall  # the work of this turn, not its wait
        if turn > self.max_turn_s:
            self.max_turn_s = turn

    def _counters(self) -> dict:
        s = self.session
        return {"event": "counters", "wall_s": round(self.wall_clock(), 3), "codec": self.link.decode_stats,
                "traffic": s.traffic.counters() if s.traffic is not None else None, "session": dict(s.counters),
                "adsb": s.adsb_status()}

    def _periodic(self, wall: float) -> list:
        """The ``counters`` record when it is due, and the STATUSTEXT to send when that is."""
        counters = None
        if wall >= self._next_counters_wall:
            self._next_counters_wall = wall + COUNTERS_PERIOD_S
            counters = self._counters()
            self.log.write(counters)
        if wall < self._next_status_wall:
            return []
        self._next_status_wall = wall + STATUS_PERIOD_S
        return [StatusText(severity=C.MAV_SEVERITY_INFO, text=status_summary(counters or self._counters()))]

    def _save_signing(self) -> None:
        if not self.signing.save() and self.signing.write_errors == 1:
            self.say(f"cannot write the signing state file {self.signing.path} (continuing; counted)")
        stats = self.link.decode_stats
        drops = {name: stats[name] for name in REFUSED}
        if drops != self._signing_drops:
            self._signing_drops = drops
            self.session.events.append({"event": "signing_dropped", **drops})

    def _on_signal(self, signum, _frame):
        self.stop = True
        self.stop_signal = signal.Signals(signum).name

    def _hand_back(self) -> dict:
        """Give back a vehicle we hold; wait (briefly) for the heartbeat to show it."""
        session, link = self.session, self.link
        records, mode = session.hand_back(self.clock())
        if records:
            link.send(records, self.wall_clock())
        confirmed = mode is None
        if mode is not None:
            set_mode = [r for r in records if getattr(r, "command", None) == C.MAV_CMD_DO_SET_MODE]
            deadline = self.clock() + EXIT_CONFIRM_S
            resend = self.clock() + EXIT_RESEND_S
            while not confirmed and self.clock() < deadline:
                link.wait(TICK_S)
                wall = self.clock()
                for inbound in link.receive(self.wall_clock()):
                    session.handle(inbound, wall)  # what it answers is not sent: we are leaving
                confirmed = session.guidance.mode == mode
                if not confirmed and wall >= resend:
                    resend = wall + EXIT_RESEND_S
                    link.send(set_mode, self.wall_clock())
        return {"event": "exit", "signal": self.stop_signal, "on_exit": self.config.guidance.on_exit,
                "handed_back": self.session.autopilot.mode_name(mode) if mode is not None else None,
                "confirmed": confirmed}

    def _log_events(self, wall: float) -> None:
        events = self.session.drain_events()
        if not events:
            return
        boot = self.session.autopilot_time_s(wall)
        now = self.wall_clock()
        for e in events:
            e.setdefault("t_s", None)
            if e["t_s"] is None and boot is not None:
                e["t_s"] = round(boot, 3)
            e["wall_s"] = round(now, 3)
            self.log.write(e)
            if e["event"] in LOUD_EVENTS:
                detail = e.get("text") or ", ".join(f"{k}={v}" for k, v in e.items()
                                                    if k not in ("event", "wall_s", "t_s"))
                self.say(f"[{e['event']}] {detail}")

    def _finish(self) -> None:
        exit_record = self._hand_back()
        summary = self.session.summary()
        summary["link"] = self.link.decode_stats | {"sent": self.link.sent, "send_errors": self.link.send_errors}
        summary["max_turn_ms"] = round(1e3 * self.max_turn_s, 3)
        summary["turn_errors"] = self.turn_errors
        if self.signing is not None:
            self._save_signing()
            summary["signing"] = {"timestamp_10us": self.signing.signing.timestamp,
                                  "state_file": str(self.signing.path), "state_write_errors": self.signing.write_errors}
        if self.latency_s:
            lat = sorted(self.latency_s)
            summary["turn_ms"] = {"n": len(lat), "p50": round(1e3 * lat[len(lat) // 2], 3),
                                  "p99": round(1e3 * lat[min(len(lat) - 1, int(0.99 * len(lat)))], 3),
                                  "max": round(1e3 * lat[-1], 3)}
        self._log_events(self.clock())
        self.log.write(self._counters())
        self.log.write(exit_record | {"wall_s": round(self.wall_clock(), 3)})
        if exit_record["handed_back"] is not None or exit_record["signal"]:
            handed = exit_record["handed_back"]
            self.say(f"[exit] {exit_record['signal'] or 'stopping'}: on_exit {exit_record['on_exit']}, " +
                     (f"handed back in {handed} ({'confirmed' if exit_record['confirmed'] else 'not confirmed'})"
                      if handed is not None else "nothing to hand back (the daemon did not hold the vehicle)"))
        self.log.write({"event": "summary", "wall_s": round(self.wall_clock(), 3), **summary})
        self.log.close()
        self.link.close()
        traffic = summary["traffic"] or {}
        self.say(f"stopped; received {summary['link']['received']} messages ({summary['link']['malformed']} malformed, "
                 f"{summary['link']['unknown']} unknown{self._signing_text(summary['link'])}), "
                 f"sent {summary['link']['sent']}; "
                 f"{summary['conflicts']} conflict(s), {summary['guided_entries']} {self._mode('GUIDED')} entr(y/ies), "
                 f"{summary['auto_returns']} return(s) to {self._mode('AUTO')}; traffic accepted "
                 f"{traffic.get('accepted', 0)}, "
                 f"dropped {sum((traffic.get('dropped') or {}).values())}")

    def _mode(self, role: str) -> str:
        """The autopilot's own name of the daemon's GUIDED or AUTO (PX4: OFFBOARD, MISSION)."""
        return self.session.autopilot.role_label(role)

    def _signing_text(self, link: dict) -> str:
        if self.signing is None:
            return ""
        return (f", {link['unsigned']} unsigned, {link['bad_signature']} badly signed, {link['replayed']} replayed "
                f"dropped; {link['unsigned_accepted']} unsigned accepted")


def cmd_run(args) -> int:
    config = load_config(args.config)
    if args.resolver:
        config = config.with_resolver(args.resolver)
    if args.autopilot:
        config = config.with_autopilot(args.autopilot)
    if args.signing_key_file:
        key = key_file_flag(args.signing_key_file, "--signing-key-file")
        signing = replace(config.signing, key=key, key_source=args.signing_key_file) if config.signing else \
            SigningConfig(key=key, key_source=args.signing_key_file)
        config = replace(config, signing=signing)
    if family(config.autopilot).through_mavsdk and config.signing is not None:
        print(f"companion: {args.config}: signing: not available with autopilot px4 (the MAVSDK link is unsigned; "
              f"sign the link between MAVSDK and PX4 with a MAVLink router instead)", file=sys.stderr)
        return 2
    connect = args.connect or config.connect
    if not connect:
        print(f"companion: {args.config}: link.connect: missing (give --connect CONN)", file=sys.stderr)
        return 2
    compiled()  # the resolver's compiled loops loaded (compiled, the first time ever) now, not at the first conflict
    try:
        daemon = Daemon.open(config, connect, Path(args.log_dir) if args.log_dir else None, quiet=args.quiet)
    except ConnectionStringError as exc:
        print(f"companion: --connect: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"companion: --connect: cannot open {connect}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    return daemon.run(args.duration)


def add_run_parser(sub) -> None:
    p = sub.add_parser("run", help="the companion daemon: ADS-B in, avoidance commands out, mission resumed")
    p.add_argument("--config", required=True, metavar="VEHICLE.toml",
                   help="vehicle config (docs/config.md), or a scenario TOML")
    p.add_argument("--connect", metavar="CONN",
                   help="udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or DEVICE,BAUD; with "
                        "--autopilot px4 also MAVSDK's URLs (udpin://0.0.0.0:14540, serial:///dev/ttyACM0:921600) "
                        "(default: the config's link.connect)")
    p.add_argument("--resolver", choices=RESOLVER_MODES, help="override the config's resolver")
    p.add_argument("--autopilot", choices=AUTOPILOTS,
                   help="ardupilot: pymavlink; px4: MAVSDK, offboard (default: the config's link.autopilot; "
                        "docs/px4.md)")
    p.add_argument("--log-dir", metavar="DIR", help="where the tlog and the decision log go (default: logs.dir)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of wall time")
    p.add_argument("--signing-key-file", metavar="PATH",
                   help="sign the link with this key (32 raw bytes or 64 hex digits); overrides the config's key")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_run)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="companion-run")
    sub = parser.add_subparsers(dest="command", required=True)
    add_run_parser(sub)
    args = parser.parse_args(["run", *(argv if argv is not None else sys.argv[1:])])
    return args.func(args)

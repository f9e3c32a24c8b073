"""``companion sitl SCENARIO.toml``: the simulator, the daemon and the summary, in one command.

Theory of operation
-------------------
:class:`SitlRun` starts ``sim-bridge`` as its own process on loopback with two UDP
links (ports picked by the simulator, read from its start-up line): one for the daemon
and one for a small ground station of our own, the *observer*. It then starts the
daemon (``companion run``, its own process) against the first link. The observer asks
for heartbeats at 10 Hz, records every mode change with the autopilot's clock, and,
once the daemon says it has the mission, starts the held scenario with
MAV_CMD_MISSION_START, exactly as a pilot's ground station would. The run ends when
the autopilot reports the mission complete (MISSION_CURRENT state COMPLETE or
MISSION_ITEM_REACHED of the last item), or at the scenario's time limit; then both
processes get SIGTERM.

The summary is computed from the simulator's ground truth (``--trace``) with
:func:`companion.core.metrics.outcome`; the trace's ``avoiding`` column is the time the
vehicle spent in GUIDED, and ``mode_changes`` counts the mode changes the observer saw
between the start and the end of the mission. Nothing here depends on how the daemon
works inside: it is driven only through its command line and observed only through
MAVLink, so the same run can be pointed at a real ArduPilot SITL. ``--autopilot px4`` runs the
simulator's PX4 flavour and the daemon's MAVSDK backend (docs/px4.md); the observer then reads
PX4's modes.

With a signing key (``--signing-key-file`` or ``--signing-passphrase``) the key is written
to a key file in the run's temporary directory (mode 0600, so no passphrase is on a child's
command line) and given to both processes; the observer signs with it too, since the
simulator, like ArduPilot with signing on, ignores unsigned commands.
"""

from __future__ import annotations

import math
import os
import re
import socket
import tempfile
import time
from pathlib import Path

import numpy as np

from companion.config.scenario import load_scenario
from companion.config.traces import read_trace
from companion.core.metrics import outcome
from companion.core.simulate import Trace
from companion.protocol import CommandAck, Heartbeat, MavlinkCodec, MissionCurrent, MissionItemReached, autopilots
from companion.protocol import constants as C
from companion.protocol.commands import command_long
from companion.protocol.signing import Signing
from companion.sitl.processes import Process, SitlError, python_module
from companion.sitl.truth import guided_intervals

OBSERVER_IDS = (255, 190)
#: The daemon's setpoints (4 Hz of autopilot time) go through MAVSDK one at a time, behind its mode changes,
#: whose round trips are wall time; the simulated PX4's COM_OF_LOSS_T (1 s) is simulated time. Beyond x10 a
#: round trip of tens of milliseconds becomes a setpoint gap near that timeout.
MAX_PX4_SPEEDUP = 10.0
_PORT_RE = re.compile(r"local port (\d+)")


class Observer:
    """Our ground station on the simulator's second link: modes, mission progress, commands."""

    def __init__(self, port: int, vehicle: str, autopilot: str = "ardupilot", signing: Signing | None = None):
        self.vehicle = vehicle
        self.autopilot = autopilot
        self.model = autopilots.autopilot(autopilot, vehicle)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.remote = ("127.0.0.1", port)
        self.codec = MavlinkCodec(*OBSERVER_IDS, signing)
        self.decoder = MavlinkCodec(*OBSERVER_IDS, signing)
        self.boot_s = 0.0
        self.mode: int | None = None
        self.modes: list[tuple[float, int]] = []  # (boot s, custom mode) at each change
        self.acks: list[CommandAck] = []
        self.reached: set[int] = set()
        self.mission_total: int | None = None
        self.complete_boot_s: float | None = None
        self.started_boot_s: float | None = None
        self._next_heartbeat = 0.0

    def set_remote(self, port: int) -> None:
        self.remote = ("127.0.0.1", port)

    def send(self, record) -> None:
        try:
            self.sock.sendto(self.codec.encode(record), self.remote)
        except OSError:
            pass

    def command(self, command: int, *params: float) -> None:
        self.send(command_long(command, *params))

    def set_mode(self, name: str) -> None:
        """``name``: the autopilot's own mode name (ArduPilot's LOITER, PX4's HOLD, ...)."""
        self.command(C.MAV_CMD_DO_SET_MODE, *self.model.set_mode_params(self.model.mode_number(name)))

    def mode_name(self, custom_mode: int) -> str:
        return self.model.mode_label(custom_mode)

    def poll(self) -> None:
        now = time.monotonic()
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + 1.0
            self.send(Heartbeat(type=C.MAV_TYPE_GCS, autopilot=C.MAV_AUTOPILOT_INVALID, base_mode=0, custom_mode=0, system_status=C.MAV_STATE_ACTIVE, mavlink_version=3))
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except (BlockingIOError, OSError):
                return
            for inbound in self.decoder.feed(data, datagram=True):
                self._handle(inbound)

    def _handle(self, inbound) -> None:
        rec = inbound.record
        if inbound.system_id != 1:
            return
        t = getattr(rec, "time_boot_ms", None)
        if t is not None:
            self.boot_s = t / 1000.0
        if isinstance(rec, Heartbeat) and inbound.component_id == 1:
            if rec.custom_mode != self.mode:
                self.mode = rec.custom_mode
                self.modes.append((self.boot_s, rec.custom_mode))
        elif isinstance(rec, CommandAck):
            self.acks.append(rec)
            if rec.command == C.MAV_CMD_MISSION_START and rec.result == C.MAV_RESULT_ACCEPTED \
                    and self.started_boot_s is None:
                self.started_boot_s = self.boot_s
                self.modes = [(self.boot_s, self.mode)]
        elif isinstance(rec, MissionItemReached):
            self.reached.add(rec.seq)
            if self.mission_total is not None and rec.seq >= self.mission_total and self.complete_boot_s is None:
                self.complete_boot_s = self.boot_s
        elif isinstance(rec, MissionCurrent):
            if rec.total != 65535:
                self.mission_total = rec.total
            if rec.mission_state == C.MISSION_STATE_COMPLETE and self.complete_boot_s is None \
                    and self.started_boot_s is not None:
                self.complete_boot_s = self.boot_s

    def acked(self, command: int) -> CommandAck | None:
        return next((a for a in reversed(self.acks) if a.command == command), None)

    def close(self) -> None:
        self.sock.close()


class SitlRun:
    """One scenario through sim-bridge and the daemon (see the module docstring)."""

    def __init__(self, scenario_path: str | Path, speedup: float = 10.0, resolver: str | None = None,
                 log_dir: str | Path | None = None, trace_dir: str | Path | None = None, seed: int | None = None,
                 sim_args: list[str] | None = None, sim_port: int | None = None, quiet: bool = True,
                 autopilot: str = "ardupilot", signing_key: bytes | None = None,
                 daemon_config: str | Path | None = None):
        self.scenario_path = Path(scenario_path)
        self.scenario = load_scenario(self.scenario_path)
        self.speedup = speedup
        self.resolver = resolver or self.scenario.resolver.mode
        self._tmp = tempfile.TemporaryDirectory(prefix="companion-sitl-")
        self.log_dir = Path(log_dir) if log_dir else Path(self._tmp.name) / "logs"
        self.trace_dir = Path(trace_dir) if trace_dir else Path(self._tmp.name) / "trace"
        self.seed = seed  # sim-bridge's --seed; None: the scenario's [sensor] seed, else 0
        self.sim_args = sim_args or []
        self.sim_port = sim_port
        self.quiet = quiet
        self.autopilot = autopilot
        self.daemon_config = daemon_config  # a VEHICLE.toml for the daemon; default: the scenario
        self.sim: Process | None = None
        self.daemon: Process | None = None
        self.observer: Observer | None = None
        self.time_limit_s = self.scenario.time_limit_s()
        self.env = dict(os.environ, PYTHONUNBUFFERED="1")
        self._daemon_started = math.inf
        self.signing_key = signing_key
        self.key_args: list[str] = []
        if signing_key is not None:
            key_file = Path(self._tmp.name) / "signing.key"
            key_file.touch(mode=0o600)
            key_file.write_text(signing_key.hex() + "\n")
            self.key_args = ["--signing-key-file", str(key_file)]

    # --- processes ---------------------------------------------------------------------

    def start_sim(self, start_now: bool = False) -> None:
        port = self.sim_port if self.sim_port is not None else 0
        argv = python_module("sim_bridge.cli") + [
            str(self.scenario_path), "--out", f"udpin:127.0.0.1:{port}", "--out", "udpin:127.0.0.1:0",
            "--speedup", f"{self.speedup:g}", *(["--seed", str(self.seed)] if self.seed is not None else []),
            "--trace", str(self.trace_dir),
            "--duration", f"{self.time_limit_s + 60:g}", "--autopilot", self.autopilot, *self.key_args,
            *self.sim_args]
        if start_now:
            argv.append("--start-now")
        self.sim = Process("sim-bridge", argv, self.env)
        line = self.sim.wait_line("links:", 15.0)
        ports = [int(p) for p in _PORT_RE.findall(line)]
        if len(ports) != 2:
            raise SitlError(f"sim-bridge: cannot read its ports from {line!r}")
        self.daemon_port, observer_port = ports
        self.sim_port = self.daemon_port
        if self.observer is None:
            signing = Signing(self.signing_key) if self.signing_key is not None else None
            self.observer = Observer(observer_port, self.scenario.ownship.vehicle, self.autopilot, signing)
        else:
            self.observer.set_remote(observer_port)

    def start_daemon(self) -> None:
        self._daemon_started = time.time() - 1.0  # file times may be rounded to the second
        argv = python_module("companion.cli") + [
            "run", "--config", str(self.daemon_config or self.scenario_path), "--connect",
            f"udpout:127.0.0.1:{self.daemon_port}", "--log-dir", str(self.log_dir), "--resolver", self.resolver,
            "--autopilot", self.autopilot, "--duration", f"{self.time_limit_s / self.speedup + 120:g}",
            *self.key_args]
        self.daemon = Process("daemon", argv, self.env)

    def start(self, timeout_s: float = 30.0) -> None:
        """Both processes up, the daemon holding the mission, the scenario started."""
        self.start_sim()
        self.start_daemon()
        self.daemon.wait_line("[mission]", timeout_s)
        self.start_mission(timeout_s)

    def start_mission(self, timeout_s: float = 30.0) -> None:
        """The ground station starts the held scenario, as a pilot's would (MAV_CMD_MISSION_START)."""
        self.wait(lambda: self.observer.mode is not None, timeout_s, "no heartbeat from the simulator")
        self.observer.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 100_000)  # heartbeats at 10 Hz: every mode change
        deadline = time.monotonic() + timeout_s
        while self.observer.acked(C.MAV_CMD_MISSION_START) is None:
            if time.monotonic() > deadline:
                raise SitlError("the simulator did not accept MAV_CMD_MISSION_START")
            self.observer.command(C.MAV_CMD_MISSION_START)
            self.pump(0.3)
        # A held PX4 shows HOLD until the start switches it to MISSION: the run's modes begin in the mission.
        obs = self.observer
        auto = obs.model.modes["AUTO"]
        self.wait(lambda: any(m == auto for _, m in obs.modes), timeout_s, "the mission to start")
        obs.modes = obs.modes[next(i for i, (_, m) in enumerate(obs.modes) if m == auto):]

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            self.observer.poll()
            if time.monotonic() >= end:
                return
            time.sleep(0.005)

    def wait(self, predicate, timeout_s: float, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                raise SitlError(f"timed out waiting for {what}")
            self.pump(0.01)

    def run_to_end(self) -> bool:
        """Until the mission is complete or the time limit; True if complete."""
        wall_limit = (self.time_limit_s + 10.0) / self.speedup + 10.0
        deadline = time.monotonic() + wall_limit
        while time.monotonic() < deadline:
            self.pump(0.02)
            if self.observer.complete_boot_s is not None:
                self.pump(min(1.0, 2.0 / self.speedup))
                return True
            if not self.sim.alive:
                return False
        return False

    def stop(self) -> None:
        for proc in (self.daemon, self.sim):
            if proc is not None:
                proc.stop()
        if self.observer is not None:
            self.observer.close()

    def cleanup(self) -> None:
        self._tmp.cleanup()

    # --- results -----------------------------------------------------------------------

    @property
    def trace_path(self) -> Path:
        return self.trace_dir / f"{self.scenario_path.stem}.csv"

    def files(self, suffix: str) -> list[Path]:
        """This run's daemon logs (a reused log directory keeps earlier runs' too)."""
        return sorted(p for p in self.log_dir.glob(f"daemon-*{suffix}") if p.stat().st_mtime >= self._daemon_started)

    def guided_intervals(self) -> list[tuple[float, float]]:
        """Scenario-time intervals spent in GUIDED."""
        obs = self.observer
        start = obs.started_boot_s or 0.0
        end = obs.complete_boot_s if obs.complete_boot_s is not None else obs.boot_s
        guided = obs.model.modes["GUIDED"]
        return guided_intervals(obs.modes, guided, start, end)

    def _modes_flown(self) -> list[tuple[float, int]]:
        """The mode at the start and every change before the mission ended."""
        obs = self.observer
        end = obs.complete_boot_s if obs.complete_boot_s is not None else math.inf
        return obs.modes[:1] + [(t, m) for t, m in obs.modes[1:] if t < end]

    def mode_changes(self) -> int:
        return max(len(self._modes_flown()) - 1, 0)

    def mode_sequence(self) -> list[str]:
        return [self.observer.mode_name(m) for _, m in self._modes_flown()]

    def trace(self, reached: bool) -> Trace:
        _, rows = read_trace(self.trace_path)
        obs = self.observer
        if obs.complete_boot_s is not None and obs.started_boot_s is not None:
            # the simulator runs on while the processes stop: the mission ends where the autopilot said so
            rows = rows[rows[:, 0] <= obs.complete_boot_s - obs.started_boot_s + 1e-6]
        t = rows[:, 0]
        own = rows[:, 1:4]
        n = len(self.scenario.intruders)
        intr = rows[:, 4:4 + 3 * n].reshape(len(rows), n, 3)
        d = np.diff(own[:, :2], axis=0, prepend=own[:1, :2])
        heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        avoiding = np.zeros(len(t), bool)
        for a, b in self.guided_intervals():
            avoiding |= (t >= a) & (t < b)
        dt = self.scenario.simulation.dt_s
        return Trace(t, own, heading, intr, avoiding, np.full((len(t), 2), np.nan), reached, dt)

    def summary(self, reached: bool) -> tuple[dict, Trace, object]:
        trace = self.trace(reached)
        result = outcome(self.scenario, trace, self.resolver)
        sequence = self.mode_sequence()
        summary = {
            "scenario": self.scenario.id, "resolver": self.resolver, "autopilot": self.autopilot,
            "speedup": self.speedup,
            "min_separation_m": None if result.min_separation_m is None else round(result.min_separation_m, 1),
            "los": result.los, "nmac": result.nmac, "reached": result.reached,
            "extra_path": round(result.extra_path, 4), "avoidance_s": round(result.avoidance_s, 1),
            "alt_deviation_m": round(result.alt_deviation_m, 1),
            "mode_changes": self.mode_changes(), "modes": sequence,
            "final_mode": sequence[-1] if sequence else None,
            "duration_s": round(result.duration_s, 1),
            "tlog": [str(p) for p in self.files(".tlog")], "decisions": [str(p) for p in self.files(".jsonl")],
            "trace": str(self.trace_path),
        }
        return summary, trace, result

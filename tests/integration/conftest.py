"""What the integration tests share, as fixtures (test modules import nothing from one another).

Every test under tests/integration is marked ``integration`` here (``-m "not integration"`` runs the unit
tests alone); the slowest are marked ``slow`` where they are defined.

Ports: components bind port 0 and say which port they got (sim-bridge's start-up line, the daemon's
``local port``); a test's own sockets are bound before their port is handed on. The one exception is
:func:`mavsdk_udp_port`: MAVSDK listens on a port it is given and cannot report one it picked.
"""

from __future__ import annotations

import json
import math
import os
import re
import select
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from pymavlink import mavutil

from companion.core import frames
from companion.protocol import (
    AdsbVehicle,
    CommandLong,
    GlobalPositionInt,
    Heartbeat,
    MavlinkCodec,
    MissionCurrent,
    ardupilot,
)
from companion.protocol import constants as C
from companion.protocol.signing import Signing, key_from_passphrase
from companion.sitl.bundled import SitlRun

REPO = Path(__file__).resolve().parents[2]
CONFIGS = REPO / "configs"
#: The speed-up of the bundled SITL runs unless a test says otherwise.
SITL_SPEEDUP = 40.0
HERE = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config, items):
    for item in items:
        if HERE in Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.integration)


# --- sim-bridge as a process --------------------------------------------------------------------------------


class SimProcess:
    """``sim-bridge`` in a subprocess; ``ports`` are the local ports it printed, in link order."""

    def __init__(self, scenario: Path, *args: str, timeout_s: float = 30.0):
        cmd = [sys.executable, "-m", "sim_bridge.cli", str(scenario), *args]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        self.stderr = ""
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        self.banner = self.proc.stdout.readline() if ready else ""  # printed once the sockets are open
        if not self.banner:
            self.stop()
            raise RuntimeError(f"sim-bridge did not start within {timeout_s} s: {self.stderr}")
        self.ports = [int(p) for p in re.findall(r"(?:local port |tcpin:[\d.]+:)(\d+)", self.banner)]

    def stop(self) -> str:
        if self.proc.stdout.closed:
            return self.stderr
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.stderr = self.proc.stderr.read()
        self.proc.stdout.close()
        self.proc.stderr.close()
        return self.stderr

    def wait(self, timeout_s: float) -> int:
        return self.proc.wait(timeout_s)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


@pytest.fixture
def sim_process():
    """``sim_process(scenario, *args)``: a :class:`SimProcess` (a context manager), stopped at the end of the
    test whatever happens."""
    started: list[SimProcess] = []

    def start(scenario: Path, *args: str, **kw) -> SimProcess:
        sim = SimProcess(scenario, *args, **kw)
        started.append(sim)
        return sim

    yield start
    for sim in started:
        sim.stop()


@pytest.fixture
def mavsdk_udp_port():
    """``mavsdk_udp_port()``: a UDP port free a moment ago, for MAVSDK to listen on (``udpin://``). MAVSDK binds
    the port it is given and cannot report one it picked, so here alone a port is chosen for another to bind
    (a small race: another process may take it meanwhile)."""
    def pick() -> int:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]

    return pick


@pytest.fixture
def udp_socket():
    """``udp_socket()``: a UDP socket bound to 127.0.0.1 on a port of its own (``getsockname()[1]``), closed at
    the end of the test: hand its port on to whoever must send to it."""
    made: list[socket.socket] = []

    def make() -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


# --- the bundled SITL: sim-bridge and `companion run` as processes (SitlRun) --------------------------------


def _tlog_messages(path: Path, types: list[str]):
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    while True:
        msg = log.recv_match(type=types)
        if msg is None:
            return out
        out.append(msg)


def _sent_by_daemon(run: SitlRun, types: list[str]):
    return [m for p in run.files(".tlog") for m in _tlog_messages(p, types)
            if m.get_srcSystem() == 1 and m.get_srcComponent() == 191]


def _set_modes(run: SitlRun):
    return [ardupilot.mode_name(run.scenario.ownship.vehicle, int(m.param2))
            for m in _sent_by_daemon(run, ["COMMAND_LONG"]) if m.command == C.MAV_CMD_DO_SET_MODE]


def _decisions(run: SitlRun) -> list[dict]:
    return [json.loads(line) for p in run.files(".jsonl") for line in p.read_text().splitlines()]


@pytest.fixture
def sent_by_daemon():
    """``sent_by_daemon(run, types)``: the messages of those types in the daemon's tlog that the daemon sent."""
    return _sent_by_daemon


@pytest.fixture
def set_modes():
    """``set_modes(run)``: the modes the daemon asked for (DO_SET_MODE in its tlog), by name."""
    return _set_modes


@pytest.fixture
def decisions():
    """``decisions(run)``: every record of the daemon's decision log."""
    return _decisions


@pytest.fixture
def sitl(tmp_path):
    """``sitl(scenario_name, cls=SitlRun, **kw)``: a SitlRun of configs/NAME (x40 unless ``speedup`` is given),
    logging under tmp_path; stopped and cleaned up at the end of the test."""
    runs = []

    def make(name, cls=SitlRun, **kw):
        run = cls(CONFIGS / name, kw.pop("speedup", SITL_SPEEDUP), log_dir=tmp_path / "logs",
                  trace_dir=tmp_path / "trace", **kw)
        runs.append(run)
        return run

    yield make
    for run in runs:
        run.stop()
        run.cleanup()


def _vehicle_config(path: Path, link: str = "", guidance: str = "") -> Path:
    """paper_case1_crossing.toml's plane, zone and origin as a VEHICLE.toml, with extra keys."""
    path.write_text(f"""
[link]
{link}
[vehicle]
type = "plane"
speed_m_s = 20.0
max_turn_rate_deg_s = 15.0
[zone]
r1_m = 120.0
r2_m = 60.0
margin_m = 20.0
[resolver]
mode = "cone"
[origin]
lat_deg = 52.0705
lon_deg = 4.3007
[guidance]
{guidance}
""")
    return path


@pytest.fixture
def vehicle_config():
    """``vehicle_config(path, link="", guidance="")``: paper case 1's plane as a VEHICLE.toml at path, with extra
    keys in [link] and [guidance]."""
    return _vehicle_config


class CuttableLink:
    """A UDP relay between the daemon and the simulator that can be cut (both ways) and restored."""

    def __init__(self, sim_port: int):
        self.daemon_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.daemon_side.bind(("127.0.0.1", 0))
        self.sim_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sim_side.bind(("127.0.0.1", 0))
        self.port = self.daemon_side.getsockname()[1]
        self.sim = ("127.0.0.1", sim_port)
        self.daemon = None
        self.cut = False
        self.running = True
        self.thread = threading.Thread(target=self._relay, daemon=True)
        self.thread.start()

    def _relay(self):
        while self.running:
            ready, _, _ = select.select([self.daemon_side, self.sim_side], [], [], 0.05)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                    if sock is self.daemon_side:
                        self.daemon = addr
                        if not self.cut:
                            self.sim_side.sendto(data, self.sim)
                    elif self.daemon is not None and not self.cut:
                        self.daemon_side.sendto(data, self.daemon)
                except OSError:
                    pass

    def close(self):
        self.running = False
        self.thread.join(1.0)
        self.daemon_side.close()
        self.sim_side.close()


class RelayedRun(SitlRun):
    """SitlRun with the daemon's link through a CuttableLink (``run.relay.cut = True`` cuts it)."""

    relay: CuttableLink | None = None

    def start_daemon(self):
        self.relay = CuttableLink(self.daemon_port)
        self.daemon_port = self.relay.port
        super().start_daemon()

    def stop(self):
        super().stop()
        if self.relay is not None:
            self.relay.close()


@pytest.fixture
def runs(sitl):
    """``runs(relayed=False, **kw)``: paper case 1 with the cone resolver, at x20 unless told otherwise; with
    ``relayed`` the daemon's link goes through a relay that can be cut (``run.relay.cut``)."""
    def make(relayed: bool = False, **kw):
        return sitl("paper_case1_crossing.toml", RelayedRun if relayed else SitlRun,
                    **{"speedup": 20.0, "resolver": "cone", **kw})

    return make


# --- a stranger on the link ---------------------------------------------------------------------------------

WRONG_KEY = key_from_passphrase("not the key")
FAKE_ICAO = 0xBADBAD


class Spoofer:
    """A process without the key, on its own socket: floods ``targets`` (ports) until stopped, with what would
    hurt if believed (the autopilot's HEARTBEAT in another mode, its position and mission state, commands, an
    ADS-B intruder on the route), unsigned and signed with a wrong key, and signed frames it captured from the
    simulator's port ``capture_port``; ``extra()`` adds frames each round."""

    def __init__(self, targets: list[int], capture_port: int, origin, extra=None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.targets = [("127.0.0.1", p) for p in targets]
        self.capture = ("127.0.0.1", capture_port)
        self.extra = extra
        self.unsigned = MavlinkCodec(1, 1)  # as the autopilot
        self.gcs = MavlinkCodec(255, 190)  # as the observer's ground station
        self.wrong = MavlinkCodec(1, 1, Signing(WRONG_KEY))
        lat, lon, _ = frames.local_to_geodetic(1500.0, 0.0, 120.0, origin)
        self.fake = AdsbVehicle(icao_address=FAKE_ICAO, lat_deg=math.degrees(float(lat)), lon_deg=math.degrees(float(lon)), altitude_type=1, altitude_m=120.0 + origin.alt_m,
                                heading_deg=180.0, horizontal_velocity_m_s=20.0, vertical_velocity_m_s=0.0, callsign="FAKE", emitter_type=1, tslc_s=0.0, flags=0x1F, squawk=1200)
        self.captured: list[bytes] = []
        self.sent = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _frames(self) -> list[bytes]:
        plane = ardupilot.PLANE_MODES
        spoofs = [Heartbeat(type=C.MAV_TYPE_FIXED_WING, autopilot=3, base_mode=C.MAV_MODE_FLAG_SAFETY_ARMED, custom_mode=plane["LOITER"], system_status=4, mavlink_version=3),
                  GlobalPositionInt(time_boot_ms=1000, lat_deg=10.0, lon_deg=10.0, alt_m=500.0, relative_alt_m=500.0),
                  MissionCurrent(seq=0, total=9, mission_state=1, mission_mode=0)]
        out = [self.unsigned.encode(r) for r in spoofs] + [self.wrong.encode(r) for r in spoofs]
        out.append(self.unsigned.encode(self.fake))
        out.append(self.gcs.encode(CommandLong(target_system=1, target_component=1, command=C.MAV_CMD_DO_SET_MODE, confirmation=0, param1=C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                               param2=plane["RTL"])))
        out.append(self.gcs.encode(CommandLong(target_system=1, target_component=191, command=C.MAV_CMD_DO_SET_MODE, confirmation=0, param1=1.0, param2=plane["MANUAL"])))
        out += self.captured[-3:]
        if self.extra is not None:
            out += self.extra()
        return out

    def _run(self) -> None:
        # an unsigned heartbeat makes us a peer of the simulator's second link: it streams to us, signed
        self.sock.sendto(self.gcs.encode(Heartbeat(type=C.MAV_TYPE_GCS, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3)), self.capture)
        while not self.stop.is_set():
            while True:
                try:
                    data, _ = self.sock.recvfrom(65535)
                except (BlockingIOError, OSError):
                    break
                if data[0] == 0xFD and data[2] & 1 and len(self.captured) < 50:
                    self.captured.append(data)
            for frame in self._frames():
                for target in self.targets:
                    self.sock.sendto(frame, target)
                    self.sent += 1
            self.stop.wait(0.02)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(2.0)
        self.sock.close()


@pytest.fixture
def spoofer():
    """``spoofer(run, targets, extra=None)``: a :class:`Spoofer` (a context manager) for a started SitlRun:
    flooding the ports ``targets``, capturing from the observer's port of the simulator, its fake intruder
    placed by the run's origin."""
    def make(run: SitlRun, targets: list[int], extra=None) -> Spoofer:
        o = run.scenario.origin
        return Spoofer(targets, run.observer.remote[1], frames.Origin.from_degrees(o.lat_deg, o.lon_deg, o.alt_m),
                       extra)

    return make


def daemon_port(run: SitlRun, timeout_s: float = 10.0) -> int:
    """The local port a started daemon printed (it binds port 0)."""
    return int(re.search(r"local port (\d+)", run.daemon.wait_line("local port", timeout_s)).group(1))


@pytest.fixture
def local_port_of():
    """``local_port_of(run)``: the local port a SitlRun's daemon bound and printed."""
    return daemon_port

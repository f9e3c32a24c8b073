"""``companion sitl SCENARIO.toml --ardupilot PATH``: a scenario flown beside a real ArduPilot SITL binary.

Theory of operation
-------------------
:class:`RealSitlRun` plays the two parts a test pilot plays around ArduPilot SITL: the
ground station and the world. It owns no autopilot logic; everything it learns comes
from MAVLink, everything it asks for goes through MAVLink.

Processes and links (loopback only). The harness listens on ``127.0.0.1:<ephemeral>``
and starts the daemon (``companion run --connect tcpin:127.0.0.1:<ephemeral>``); then
it starts the SITL binary in a temporary working directory (its ``eeprom.bin`` and logs
go there) with ``--serial0 tcpclient:...`` (the harness: the "ground station", SERIAL0)
and ``--serial1 tcpclient:...`` (the daemon, SERIAL1, so ``SR1_*``/``MAV2_*`` are the
daemon's stream rates), SERIAL2 off. ArduPilot's own ``tcp:N`` ports would listen on
every interface, and a fixed 5760 collides with any other SITL on the machine; the
client form needs neither. The SITL exits by itself if its parent (this process) dies.

Set-up, in ArduPilot's order: heartbeats on SERIAL0; HEARTBEAT and GLOBAL_POSITION_INT
at 10 Hz and MISSION_CURRENT at 2 Hz by SET_MESSAGE_INTERVAL (on SERIAL0 only: the
daemon's port keeps its defaults, the ADS-B stream rate included, which the daemon must
ask for itself); the parameters of :func:`parameter_plan`, each read back first, so a
name the firmware does not have (``WP_SPD`` on 4.6, ``WPNAV_SPEED`` on 4.7) is reported
"absent" and its alternative used; the mission (MISSION_COUNT, then one MISSION_ITEM_INT
per MISSION_REQUEST(_INT), until MISSION_ACK) built by :func:`build_mission`: home,
NAV_TAKEOFF to the scenario start's altitude, a run-in (copter: a point ``RUN_IN_COPTER_M``
behind the start on the first leg's line; plane: a turn point beyond the take-off
climb-out and a point ``RUN_IN_PLANE_M`` behind the start, the plane taking off away from
the leg so that it can turn round onto it), the start, the scenario's waypoints. Then
the daemon must report the new mission (``[mission] count=``), the vehicle is put in
AUTO and armed (retried until ArduPilot's pre-arm checks pass; a copter may arm and take
off in AUTO with ``AUTO_OPTIONS`` = 3).

Scenario clock: t = 0 is the first GLOBAL_POSITION_INT, once the run-in has been
reached, at which the vehicle is past the start point along the first leg (linearly
interpolated between two fixes), or, if ArduPilot moves on first, the MISSION_CURRENT
or MISSION_ITEM_REACHED that says it has. Times are the autopilot's ``time_boot_ms``, so
``--speedup`` changes nothing but the wall clock. From t = 0 each intruder is sent to
ArduPilot on SERIAL0 as ADSB_VEHICLE once a second of autopilot time (position from
the scenario's constant velocity, geometric AMSL altitude, valid coordinates, altitude,
heading, velocity and callsign), as a receiver on the autopilot would deliver it; with
``ADSB_TYPE`` set, ArduPilot keeps its own list and forwards it on each port at that
port's ADS-B stream rate (it does not route ADSB_VEHICLE between ports).

Truth: the autopilot's own GLOBAL_POSITION_INT (10 Hz) in the scenario's local frame
(:func:`companion.core.frames.geodetic_to_local` about ``[origin]``, which is home)
and the intruders' scenario positions at the same times, resampled onto a uniform
``TRACE_DT_S`` grid from t = 0 into a :class:`companion.core.simulate.Trace` scored by
:func:`companion.core.metrics.outcome`; ``avoiding`` is the time in GUIDED, and the mode
changes (HEARTBEAT ``custom_mode``) are counted from t = 0. The run ends when the last
scenario waypoint is reached (MISSION_ITEM_REACHED of its item, or MISSION_CURRENT past
it) or at the scenario's time limit; the daemon and the SITL then get SIGTERM, in a
``finally``. Every wait is bounded in wall time, scaled by the speed-up where the
autopilot's clock is what is awaited.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from companion.core import frames
from companion.core.metrics import outcome
from companion.core.simulate import Trace
from companion.sitl.bundled import SitlError, _Process, _python_module, write_outputs
from companion.protocol import (AdsbVehicle, CommandAck, GlobalPositionInt, Heartbeat, MavlinkCodec, MissionAck,
                                MissionCount, MissionCurrent, MissionItemInt, MissionItemReached, MissionRequest,
                                MissionRequestInt, ParamRequestRead, ParamSet, ParamValue, StatusText)
from companion.protocol import constants as C
from companion.protocol import modes, px4
from companion.protocol.commands import command_long
from companion.config.scenario import Scenario, load_scenario
from companion.evaluation.traces import write_trace

GCS_IDS = (255, 190)
#: the daemon's stdout when it holds a mission: "[mission] count=N" (first) or "[mission_changed] ... N item(s)"
_MISSION_RE = re.compile(r"\[mission(?:_changed)?\].*?(?:count=(\d+)|(\d+) item)")
ADSB_RECEIVER_IDS = (255, 156)  # MAV_COMP_ID_ADSB: the traffic comes from "a receiver", not the GCS
AUTOPILOT_IDS = (1, 1)
TRACE_DT_S = 0.1  # the position stream's period: LoS is judged at every fix
ADSB_PERIOD_S = 1.0  # autopilot time between two reports of one intruder (a 1090ES receiver's rate)
RUN_IN_COPTER_M = 200.0
RUN_IN_PLANE_M = 800.0
PLANE_TURN_OFFSET_M = 200.0
PLANE_TAKEOFF_PITCH_DEG = 15.0
POSITION_RATE_HZ = 10.0
SITL_RCIN_PORT = 5501  # ArduPilot SITL's RC input (AP_RCProtocol_UDP), + 10 x instance
BOOT_TIMEOUT_S = 60.0  # wall: the binary up and its first heartbeat
PARAM_TIMEOUT_S = 3.0
MISSION_TIMEOUT_S = 20.0
DAEMON_MISSION_TIMEOUT_S = 30.0
ARM_TIMEOUT_S = 180.0  # autopilot time: EKF and GPS settle (about 30 s), pre-arm checks pass
STOP_TIMEOUT_S = 10.0
#: PX4 SITL's UDP ports for instance 0 (px4-rc.mavlink; instance N adds N): its GCS link listens on 18570 (we send
#: from 14550), its onboard/API link sends to 14540 (the daemon) from 14580; also its payload, gimbal and SIH
#: display links, all bound on every interface.
PX4_GCS_LISTEN_PORT = 18570
PX4_GCS_PORT = 14550
PX4_API_PORT = 14540
PX4_UDP_PORTS = (PX4_GCS_LISTEN_PORT, PX4_GCS_PORT, PX4_API_PORT, 14580, 14280, 13030, 19450)
PX4_INSTANCES = 10  # from 10 on PX4 sends every onboard link to 14549
#: PX4 SIH airframes by scenario vehicle: (PX4_SYS_AUTOSTART, PX4_SIM_MODEL)
PX4_AIRFRAMES = {"copter": (10040, "sihsim_quadx")}
#: sim-time allowance between arming and t = 0 beyond the run-in path flown at speed.
APPROACH_MARGIN_S = 240.0


@dataclass(frozen=True)
class ParamChoice:
    """One setting: the first of ``names`` the firmware has gets ``values[i]`` (same index)."""

    what: str
    names: tuple[str, ...]
    values: tuple[float, ...]
    required: bool = True
    integer: bool = False  # an integer parameter (PX4 takes and sends those bytewise)


@dataclass
class ParamResult:
    what: str
    name: str | None  # None: none of the names exists on this firmware
    value: float | None
    before: float | None = None
    tried: tuple[str, ...] = ()


def parameter_plan(scenario: Scenario, ardupilot_avoidance: bool = False) -> list[ParamChoice]:
    """The parameters a run sets, by purpose, with the alternative names older or newer firmware uses."""
    own = scenario.ownship
    plan = [
        ParamChoice("ADS-B in over MAVLink", ("ADSB_TYPE", "ADSB_ENABLE"), (1, 1)),
        ParamChoice("ArduPilot's own avoidance", ("AVD_ENABLE",), (1 if ardupilot_avoidance else 0,),
                    required=False),
    ]
    if own.vehicle == "copter":
        cm = own.speed_m_s * 100.0
        plan += [
            ParamChoice("waypoint speed", ("WPNAV_SPEED", "WP_SPD"), (cm, own.speed_m_s)),
            ParamChoice("waypoint acceleration", ("WPNAV_ACCEL", "WP_ACC"),
                        (own.max_accel_m_s2 * 100.0, own.max_accel_m_s2), required=False),
            ParamChoice("arm and take off in AUTO", ("AUTO_OPTIONS",), (3,)),
        ]
    else:
        plan += [ParamChoice("cruise airspeed", ("AIRSPEED_CRUISE", "TRIM_ARSPD_CM"),
                             (own.speed_m_s, own.speed_m_s * 100.0))]
    return plan


def defaults_text(plan: list[ParamChoice]) -> str:
    """The plan as an ArduPilot defaults file: every alternative name with its value (the firmware ignores the
    names it does not have), so the values hold from boot, before the daemon first reads them."""
    lines = ["# written by companion sitl --ardupilot (companion/sitl/real.py)"]
    lines += [f"{name} {value:g}" for choice in plan for name, value in zip(choice.names, choice.values)]
    return "\n".join(lines) + "\n"


def px4_parameter_plan(scenario: Scenario) -> list[ParamChoice]:
    """What a run beside PX4 sets (on the GCS link, after boot: PX4 SITL has no defaults file). The maximum
    speed first: PX4 keeps MPC_XY_CRUISE at or below MPC_XY_VEL_MAX. COM_OF_LOSS_T is left as PX4 SITL's
    start script makes it (1 s times the speed factor: one second of wall time)."""
    own = scenario.ownship
    return [
        ParamChoice("PX4's own traffic avoidance", ("NAV_TRAFF_AVOID",), (0,), integer=True),
        ParamChoice("offboard-loss failsafe: Hold (docs/px4.md)", ("COM_OBL_RC_ACT",), (5,), integer=True),
        ParamChoice("maximum horizontal speed", ("MPC_XY_VEL_MAX",), (own.speed_m_s,)),
        ParamChoice("waypoint speed", ("MPC_XY_CRUISE",), (own.speed_m_s,)),
        ParamChoice("horizontal acceleration", ("MPC_ACC_HOR",), (own.max_accel_m_s2,), required=False),
    ]


@dataclass(frozen=True)
class MissionPlan:
    items: tuple[MissionItemInt, ...]
    run_in_seq: int  # the last item before the start
    start_seq: int
    last_seq: int
    home_heading_deg: float
    run_in_path_m: float


def _leg_unit(scenario: Scenario) -> np.ndarray:
    own = scenario.ownship
    first = own.waypoints[0]
    d = np.array([first.north_m - own.north_m, first.east_m - own.east_m])
    n = float(np.hypot(*d))
    if n < 1e-6:
        raise SitlError("the scenario's first waypoint is its start point: no first-leg direction for the run-in")
    return d / n


def build_mission(scenario: Scenario, home_item: bool = True) -> MissionPlan:
    """The mission uploaded: seq 0 is home as ArduPilot numbers it; with ``home_item`` False, PX4's numbering
    (no home item: seq 0 is the take-off, which is at home, and yaw is NaN, "the vehicle's own", in every item)."""
    own = scenario.ownship
    origin = frames.Origin.from_degrees(scenario.origin.lat_deg, scenario.origin.lon_deg, scenario.origin.alt_m)
    u = _leg_unit(scenario)
    left = np.array([-u[1], u[0]])
    start = np.array([own.north_m, own.east_m])
    leg_deg = math.degrees(math.atan2(u[1], u[0])) % 360.0
    points: list[tuple[int, float, float, float, float]] = []  # (command, north, east, alt, param1)
    if own.vehicle == "copter":
        run_in = [start - u * RUN_IN_COPTER_M]
        home_heading = leg_deg
        path = float(np.hypot(*run_in[0])) + RUN_IN_COPTER_M
    else:
        # The plane takes off away from the leg (home heading reversed), climbs out, turns round a point
        # offset to one side, lines up on a point behind the start and flies the last RUN_IN_PLANE_M on the leg.
        turn = start - u * (2.0 * RUN_IN_PLANE_M) + left * PLANE_TURN_OFFSET_M
        run_in = [turn, start - u * RUN_IN_PLANE_M]
        home_heading = (leg_deg + 180.0) % 360.0
        path = float(np.hypot(*turn)) + float(np.hypot(*(run_in[1] - turn))) + RUN_IN_PLANE_M
    points.append((C.MAV_CMD_NAV_TAKEOFF, math.nan, math.nan, own.alt_m,
                   PLANE_TAKEOFF_PITCH_DEG if own.vehicle == "plane" else 0.0))
    points += [(C.MAV_CMD_NAV_WAYPOINT, p[0], p[1], own.alt_m, 0.0) for p in run_in]
    points.append((C.MAV_CMD_NAV_WAYPOINT, own.north_m, own.east_m, own.alt_m, 0.0))
    points += [(C.MAV_CMD_NAV_WAYPOINT, w.north_m, w.east_m, w.alt_m, 0.0) for w in own.waypoints]
    items = [MissionItemInt(target_system=AUTOPILOT_IDS[0], target_component=AUTOPILOT_IDS[1], seq=0,
                            frame=C.MAV_FRAME_GLOBAL_INT, command=C.MAV_CMD_NAV_WAYPOINT, current=0, autocontinue=1,
                            x=scenario.origin.lat_deg, y=scenario.origin.lon_deg, z=scenario.origin.alt_m)][:int(home_item)]
    yaw = 0.0 if home_item else math.nan
    for command, north, east, alt, p1 in points:
        if math.isnan(north) and home_item:
            lat_deg = lon_deg = 0.0  # NAV_TAKEOFF: where the vehicle is
        elif math.isnan(north):
            lat_deg, lon_deg = scenario.origin.lat_deg, scenario.origin.lon_deg  # PX4: take off at home
        else:
            lat, lon, _ = frames.local_to_geodetic(north, east, alt, origin)
            lat_deg, lon_deg = float(np.degrees(lat)), float(np.degrees(lon))
        items.append(MissionItemInt(target_system=AUTOPILOT_IDS[0], target_component=AUTOPILOT_IDS[1], seq=len(items),
                                    frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=command, current=0,
                                    autocontinue=1, param1=p1, param4=yaw, x=lat_deg, y=lon_deg, z=alt))
    start_seq = int(home_item) + 1 + len(run_in)
    return MissionPlan(tuple(items), start_seq - 1, start_seq, len(items) - 1, home_heading, path)


def adsb_report(scenario: Scenario, index: int, t_s: float, origin: frames.Origin) -> AdsbVehicle:
    """What a receiver would report of intruder ``index`` at scenario time ``t_s``."""
    intr = scenario.intruders[index]
    north, east, alt = intr.position_at(t_s)
    ahead, behind = np.array(intr.position_at(t_s + 0.5)), np.array(intr.position_at(t_s - 0.5))
    vn, ve, vu = ahead - behind  # over one second
    lat, lon, amsl = frames.local_to_geodetic(north, east, alt, origin)
    flags = (C.ADSB_FLAGS_VALID_COORDS | C.ADSB_FLAGS_VALID_ALTITUDE | C.ADSB_FLAGS_VALID_HEADING
             | C.ADSB_FLAGS_VALID_VELOCITY | C.ADSB_FLAGS_VERTICAL_VELOCITY_VALID)
    if intr.callsign:
        flags |= C.ADSB_FLAGS_VALID_CALLSIGN
    return AdsbVehicle(icao_address=int(intr.icao, 16), lat_deg=float(np.degrees(lat)), lon_deg=float(np.degrees(lon)),
                       altitude_type=C.ADSB_ALTITUDE_TYPE_GEOMETRIC, altitude_m=float(amsl), heading_deg=math.degrees(math.atan2(ve, vn)) % 360.0,
                       horizontal_velocity_m_s=float(math.hypot(vn, ve)), vertical_velocity_m_s=float(vu), callsign=intr.callsign or "", emitter_type=C.ADSB_EMITTER_TYPE_LIGHT, tslc_s=0.0,
                       flags=flags, squawk=1200)


class GroundStation:
    """The harness's end of the autopilot's ground-station link. This one is ArduPilot's SERIAL0: a TCP server on
    loopback that the SITL connects to (:class:`UdpGroundStation` is PX4's)."""

    link_name = "SERIAL0"
    datagrams = False  # what _receive returns: a stream's bytes, or whole UDP datagrams

    def __init__(self, vehicle: str, autopilot: str = "ardupilot", autopilot_ids: tuple[int, int] = AUTOPILOT_IDS):
        self.vehicle = vehicle
        self.autopilot_ids = autopilot_ids  # the autopilot's (system, component): all else on the link is ignored
        self.autopilot = autopilot
        self.daa_modes = modes.daa_modes(autopilot, vehicle)
        self.sock: socket.socket | None = None
        self._open()
        self.codec = MavlinkCodec(*GCS_IDS)
        self.adsb_codec = MavlinkCodec(*ADSB_RECEIVER_IDS)
        self.boot_s = 0.0
        self.heartbeat: Heartbeat | None = None
        self.mode: int | None = None
        self.modes: list[tuple[float, int]] = []
        self.positions: list[tuple[float, float, float, float]] = []  # boot s, lat deg, lon deg, alt AMSL m
        self.position_hook = None
        self.params: dict[str, float] = {}
        self.acks: list[CommandAck] = []
        self.texts: list[tuple[float, str]] = []
        self.mission_current: MissionCurrent | None = None
        self.reached: dict[int, float] = {}  # seq -> boot s
        self.mission_requests: list[int] = []
        self.mission_ack: MissionAck | None = None
        self.sent_adsb = 0
        self._next_heartbeat = 0.0

    def _open(self) -> None:
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(1)
        self.port = self.listener.getsockname()[1]

    def accept(self, timeout_s: float, alive) -> None:
        self.listener.settimeout(0.2)
        deadline = time.monotonic() + timeout_s
        while self.sock is None:
            if time.monotonic() > deadline or not alive():
                raise SitlError(f"the SITL did not connect to SERIAL0 (127.0.0.1:{self.port}) within {timeout_s:g} s")
            try:
                sock, _ = self.listener.accept()
            except socket.timeout:
                continue
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setblocking(False)
            self.sock = sock

    def _transmit(self, data: bytes) -> None:
        self.sock.sendall(data)

    def _receive(self) -> bytes | None:
        """What has arrived (None: nothing more for now)."""
        try:
            data = self.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return None
        if not data:
            raise SitlError("the SITL closed SERIAL0")
        return data

    def send(self, record, codec: MavlinkCodec | None = None) -> None:
        if self.sock is None:
            return
        try:
            self._transmit((codec or self.codec).encode(record))
        except (BlockingIOError, InterruptedError):
            pass  # a full send buffer: the next period sends again
        except OSError as exc:
            raise SitlError(f"{self.link_name} link to the SITL lost: {exc}") from None

    def command(self, command: int, *params: float) -> None:
        self.send(command_long(command, *params, target_system=self.autopilot_ids[0]))

    def set_mode(self, name: str) -> None:
        """DO_SET_MODE to the daemon's mode ``name`` ("AUTO", "GUIDED", "HOLD") in this autopilot's encoding."""
        self.command(C.MAV_CMD_DO_SET_MODE, *modes.set_mode_params(self.autopilot, self.daa_modes[name]))

    def param_set(self, name: str, value: float, integer: bool = False) -> None:
        if integer and self.autopilot == "px4":  # bytewise: the int32's bits in the float
            self.send(ParamSet(target_system=self.autopilot_ids[0], target_component=self.autopilot_ids[1], param_id=name,
                              param_value=px4.int_to_bytewise(int(value)), param_type=C.MAV_PARAM_TYPE_INT32))
        else:
            self.send(ParamSet(target_system=self.autopilot_ids[0], target_component=self.autopilot_ids[1], param_id=name,
                              param_value=float(value), param_type=C.MAV_PARAM_TYPE_REAL32))

    def poll(self) -> None:
        now = time.monotonic()
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + 1.0
            self.send(Heartbeat(type=C.MAV_TYPE_GCS, autopilot=C.MAV_AUTOPILOT_INVALID, base_mode=0, custom_mode=0, system_status=C.MAV_STATE_ACTIVE, mavlink_version=3))
        if self.sock is None:
            return
        while True:
            try:
                data = self._receive()
            except OSError as exc:
                raise SitlError(f"{self.link_name} link to the SITL lost: {exc}") from None
            if data is None:
                return
            for inbound in self.codec.feed(data, datagram=self.datagrams):
                if (inbound.system_id, inbound.component_id) == self.autopilot_ids:
                    self._handle(inbound.record)

    def _handle(self, rec) -> None:
        t = getattr(rec, "time_boot_ms", None)
        if t is not None:
            self.boot_s = t / 1000.0
        if isinstance(rec, Heartbeat):
            self.heartbeat = rec
            if rec.custom_mode != self.mode:
                self.mode = rec.custom_mode
                self.modes.append((self.boot_s, rec.custom_mode))
        elif isinstance(rec, GlobalPositionInt):
            self.positions.append((self.boot_s, rec.lat_deg, rec.lon_deg, rec.alt_m))
            if self.position_hook is not None:
                self.position_hook()
        elif isinstance(rec, ParamValue):
            value = rec.param_value
            if self.autopilot == "px4" and rec.param_type != C.MAV_PARAM_TYPE_REAL32:
                value = px4.bytewise_to_int(value)
            self.params[rec.param_id] = float(value) if value is not None else math.nan
        elif isinstance(rec, CommandAck):
            self.acks.append(rec)
        elif isinstance(rec, StatusText):
            self.texts.append((self.boot_s, rec.text))
        elif isinstance(rec, MissionCurrent):
            self.mission_current = rec
        elif isinstance(rec, MissionItemReached):
            self.reached.setdefault(rec.seq, self.boot_s)
        elif isinstance(rec, (MissionRequestInt, MissionRequest)):
            self.mission_requests.append(rec.seq)
        elif isinstance(rec, MissionAck):
            self.mission_ack = rec

    @property
    def armed(self) -> bool:
        return self.heartbeat is not None and bool(self.heartbeat.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED)

    def acked(self, command: int, since: int = 0) -> CommandAck | None:
        return next((a for a in reversed(self.acks[since:]) if a.command == command), None)

    def mode_name(self, custom_mode: int | None) -> str:
        if custom_mode is None:
            return "-"
        return modes.mode_name(self.autopilot, self.vehicle, custom_mode) or str(custom_mode)

    def last_text(self, prefix: str = "") -> str | None:
        return next((t for _, t in reversed(self.texts) if t.startswith(prefix)), None)

    def close(self) -> None:
        for s in (self.sock, self.listener):
            if s is not None:
                s.close()


class UdpGroundStation(GroundStation):
    """PX4's GCS link: a UDP socket bound on loopback (``port``) that sends to the port PX4 listens on
    (``remote_port``). PX4 answers whoever last sent to it, and datagrams from anything but that port (another
    PX4 instance's GCS link sends to 14550 until a ground station speaks to it) are dropped."""

    link_name = "GCS link"
    datagrams = True

    def __init__(self, vehicle: str, autopilot: str, port: int, remote_port: int, autopilot_ids: tuple[int, int]):
        self.port, self.remote = port, ("127.0.0.1", remote_port)
        super().__init__(vehicle, autopilot, autopilot_ids)

    def _open(self) -> None:
        self.listener = None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", self.port))  # OSError if taken: the caller tries the next instance
        self.sock.setblocking(False)

    def accept(self, timeout_s: float, alive) -> None:
        """Nothing to accept on UDP: the first heartbeat is what says PX4 is there."""

    def _transmit(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.remote)
        except ConnectionRefusedError:
            pass  # PX4 not listening yet (an ICMP port-unreachable)

    def _receive(self) -> bytes | None:
        while True:
            try:
                data, source = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return None
            except ConnectionRefusedError:
                continue
            if source == self.remote:
                return data


class _ProcessIn(_Process):
    """:class:`companion.sitl.bundled._Process` started in a working directory of its own."""

    def __init__(self, name: str, argv: list[str], env, cwd: Path):
        self.name = name
        self.lines: list[str] = []
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
                                     env=env, cwd=cwd, start_new_session=True)
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()


def _udp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def _free_instances(ports, count: int):
    """The instance numbers below ``count`` whose UDP ports (``ports(instance)``, which the SITL binds on every
    interface) are all free now, so that two runs (or another SITL) on one machine do not share a port."""
    return (i for i in range(count) if all(_udp_port_free(p) for p in ports(i)))


def _free_instance() -> int:
    """An ArduPilot SITL instance whose RC-in UDP port (5501 + 10 x instance, on every interface) is free."""
    instance = next(_free_instances(lambda i: [SITL_RCIN_PORT + 10 * i], 32), None)
    if instance is None:
        raise SitlError(f"no free SITL instance: UDP ports {SITL_RCIN_PORT}..{SITL_RCIN_PORT + 310} are all taken")
    return instance


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def find_defaults(binary: Path, vehicle: str) -> Path | None:
    """ArduPilot's autotest defaults for the vehicle, found from the binary's place in its source tree."""
    names = {"copter": ["default_params/copter.parm"], "plane": ["default_params/plane.parm", "models/plane.parm"]}
    for parent in binary.resolve().parents:
        for name in names[vehicle]:
            p = parent / "Tools" / "autotest" / name
            if p.is_file():
                return p
    return None


@dataclass
class RealSitlResult:
    summary: dict
    trace: Trace
    outcome: object


@dataclass
class RealSitlRun:
    """One scenario beside one ArduPilot SITL binary and the daemon (see the module docstring). What differs beside
    PX4 (the links, the start, the parameters, the mission numbering) is overridden by :class:`Px4SitlRun`."""

    autopilot = "ardupilot"  # the daemon's --autopilot, and the mode names
    flag = "--ardupilot"
    label = "ardupilot-sitl"
    home_item = True  # the mission's item 0 is home
    #: read with the plan's parameters: the system id, and the plane's airspeed-sensor settings
    extra_params = ("SYSID_THISMAV", "MAV_SYSID", "ARSPD_TYPE", "ARSPD_USE")

    scenario_path: Path
    binary: Path
    speedup: float = 1.0
    resolver: str | None = None
    log_dir: Path | None = None
    defaults: list[Path] | None = None
    ardupilot_avoidance: bool = False
    daemon_config: Path | None = None
    quiet: bool = True
    scenario: Scenario = field(init=False)

    def __post_init__(self):
        self.scenario_path = Path(self.scenario_path)
        self.binary = Path(self.binary)
        self.scenario = load_scenario(self.scenario_path)
        self.resolver = self.resolver or self.scenario.resolver.mode
        self._tmp = tempfile.TemporaryDirectory(prefix=f"companion-{self.autopilot}-")
        self.work_dir = Path(self._tmp.name)
        self.log_dir = Path(self.log_dir) if self.log_dir else self.work_dir / "logs"
        self.origin = frames.Origin.from_degrees(self.scenario.origin.lat_deg, self.scenario.origin.lon_deg,
                                                 self.scenario.origin.alt_m)
        self.vehicle = self.scenario.ownship.vehicle
        self.plan = build_mission(self.scenario, self.home_item)
        self.gcs: GroundStation | None = None
        self.sitl: _Process | None = None
        self.daemon: _Process | None = None
        self.param_results: list[ParamResult] = []
        self.sitl_argv: list[str] = []
        self.t0_boot_s: float | None = None
        self.end_boot_s: float | None = None
        self.reached = False
        self._next_adsb_t = 0.0
        self._daemon_started = math.inf
        self._env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.events: list[str] = []

    # --- processes ---------------------------------------------------------------------

    def _say(self, text: str) -> None:
        self.events.append(text)
        if not self.quiet:
            print(f"companion: sitl: {text}", file=sys.stderr, flush=True)

    def _wall(self, autopilot_s: float) -> float:
        """Wall seconds to allow for ``autopilot_s`` of autopilot time (the SITL may run slower than asked)."""
        return autopilot_s / self.speedup * 1.5 + 10.0

    def start_daemon(self, connect: str) -> None:
        self._daemon_started = time.time() - 1.0
        limit = self.scenario.time_limit_s() + APPROACH_MARGIN_S + ARM_TIMEOUT_S + self.plan.run_in_path_m
        argv = _python_module("companion.cli") + [
            "run", "--config", str(self.daemon_config or self.scenario_path), "--connect", connect,
            "--log-dir", str(self.log_dir), "--resolver", self.resolver, "--autopilot", self.autopilot,
            "--duration", f"{self._wall(limit) + 60:g}"]
        self.daemon = _Process("daemon", argv, self._env)
        self.daemon.wait_line(f"on {connect}", 30.0)

    def open_links(self) -> str:
        """The ground station's link; returns the daemon's --connect. ArduPilot: both are TCP servers of ours."""
        self.gcs = GroundStation(self.vehicle, self.autopilot)
        self._daemon_port = _free_tcp_port()
        return f"tcpin:127.0.0.1:{self._daemon_port}"

    def start_sitl(self) -> None:
        daemon_port = self._daemon_port
        defaults = self.defaults if self.defaults is not None else [find_defaults(self.binary, self.vehicle)]
        if any(d is None for d in defaults):
            raise SitlError(f"no ArduPilot defaults file for a {self.vehicle} near {self.binary} "
                            f"(Tools/autotest/default_params/...); give --defaults PATH")
        ours = self.work_dir / "companion.parm"
        ours.write_text(defaults_text(parameter_plan(self.scenario, self.ardupilot_avoidance)))
        defaults = [*defaults, ours]
        o = self.scenario.origin
        argv = [str(self.binary.resolve()), "--model", "+" if self.vehicle == "copter" else "plane",
                "--speedup", f"{self.speedup:g}", "--defaults", ",".join(str(Path(d).resolve()) for d in defaults),
                f"-I{_free_instance()}", "--home", f"{o.lat_deg:.7f},{o.lon_deg:.7f},{o.alt_m:g},{self.plan.home_heading_deg:.1f}",
                "--serial0", f"tcpclient:127.0.0.1:{self.gcs.port}", "--serial1",
                f"tcpclient:127.0.0.1:{daemon_port}", "--serial2", "none", "-w"]
        sitl_dir = self.work_dir / "sitl"
        sitl_dir.mkdir()
        self.sitl_argv = argv
        self.sitl = _ProcessIn("sitl", argv, self._env, sitl_dir)

    def start(self) -> None:
        self.start_daemon(self.open_links())
        self.start_sitl()
        self.gcs.accept(BOOT_TIMEOUT_S, lambda: self.sitl.alive)
        self.wait(lambda: self.gcs.heartbeat is not None, BOOT_TIMEOUT_S, "the SITL's first heartbeat")
        if self.gcs.heartbeat.type != C.MAV_TYPES[self.vehicle]:
            raise SitlError(f"{self.flag} {self.binary}: its heartbeat says MAV_TYPE {self.gcs.heartbeat.type}, "
                            f"not a {self.vehicle} ({C.MAV_TYPES[self.vehicle]}) as the scenario flies")
        deadline = time.monotonic() + 30.0
        while len(self.gcs.positions) < 2:
            if time.monotonic() > deadline:
                raise SitlError("timed out (30 s) waiting for GLOBAL_POSITION_INT from the SITL")
            for msg_id, rate in ((0, POSITION_RATE_HZ), (33, POSITION_RATE_HZ), (42, 2.0)):
                self.gcs.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate)
            self.pump(2.0)
        self.set_parameters()
        daemon_lines = len(self.daemon.lines)
        self.upload_mission()
        self.wait_daemon_mission(daemon_lines)
        self.arm_in_auto()

    def stop(self) -> None:
        for proc in (self.daemon, self.sitl):
            if proc is not None:
                proc.stop(STOP_TIMEOUT_S)
        if self.gcs is not None:
            self.gcs.close()

    def cleanup(self) -> None:
        self._tmp.cleanup()

    def pump(self, seconds: float = 0.0) -> None:
        end = time.monotonic() + seconds
        while True:
            self.gcs.poll()
            if self.sitl is not None and not self.sitl.alive:
                raise SitlError(f"the SITL exited (status {self.sitl.proc.returncode}); output: "
                                f"{' | '.join(self.sitl.lines[-5:])}")
            if time.monotonic() >= end:
                return
            time.sleep(0.005)

    def wait(self, predicate, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                raise SitlError(f"timed out ({timeout_s:g} s) waiting for {what}")
            self.pump(0.01)

    # --- set-up ------------------------------------------------------------------------

    def read_params(self, names: list[str]) -> dict[str, float]:
        """The values of those of ``names`` the firmware has (unknown names get no answer: absent)."""
        found: dict[str, float] = {}
        for _ in range(3):
            missing = [n for n in names if n not in found]
            if not missing:
                break
            for n in missing:
                self.gcs.params.pop(n, None)
                self.gcs.send(ParamRequestRead(target_system=self.gcs.autopilot_ids[0],
                                                   target_component=self.gcs.autopilot_ids[1], param_id=n, param_index=-1))
            deadline = time.monotonic() + PARAM_TIMEOUT_S / 3
            while time.monotonic() < deadline and any(n not in self.gcs.params for n in missing):
                self.pump(0.01)
            found.update({n: self.gcs.params[n] for n in missing if n in self.gcs.params})
        return found

    def set_param(self, name: str, value: float, integer: bool = False) -> None:
        for _ in range(5):
            self.gcs.params.pop(name, None)
            self.gcs.param_set(name, value, integer)
            deadline = time.monotonic() + PARAM_TIMEOUT_S / 3
            while time.monotonic() < deadline and name not in self.gcs.params:
                self.pump(0.01)
            got = self.gcs.params.get(name)
            if got is not None and abs(got - value) <= 1e-3 * max(1.0, abs(value)):
                return
        raise SitlError(f"the SITL did not take {name} = {value:g} (it answers {self.gcs.params.get(name)})")

    def parameter_plan(self) -> list[ParamChoice]:
        return parameter_plan(self.scenario, self.ardupilot_avoidance)

    def set_parameters(self) -> None:
        plan = self.parameter_plan()
        known = self.read_params(sorted({n for p in plan for n in p.names} | set(self.extra_params)))
        for choice in plan:
            name = next((n for n in choice.names if n in known), None)
            if name is None:
                if choice.required:
                    raise SitlError(f"this firmware has none of {', '.join(choice.names)} ({choice.what})")
                self.param_results.append(ParamResult(choice.what, None, None, tried=choice.names))
                continue
            value = choice.values[choice.names.index(name)]
            if abs(known[name] - value) > 1e-3 * max(1.0, abs(value)):  # the defaults file did not hold: set it
                self.set_param(name, value, choice.integer)
            self.param_results.append(ParamResult(choice.what, name, value, known[name], choice.names))
        if self.vehicle == "plane" and known.get("ARSPD_TYPE", 1) == 0 and "ARSPD_USE" in known:
            self.set_param("ARSPD_USE", 0)  # no airspeed sensor: fly on the synthetic airspeed
            self.param_results.append(ParamResult("no airspeed sensor", "ARSPD_USE", 0, known["ARSPD_USE"]))
        sysid = next((known[n] for n in ("SYSID_THISMAV", "MAV_SYSID", "MAV_SYS_ID") if n in known), None)
        if sysid is not None and int(sysid) != self.gcs.autopilot_ids[0]:
            raise SitlError(f"the SITL's system id is {int(sysid)}, not {self.gcs.autopilot_ids[0]}")
        for r in self.param_results:
            self._say(f"param {r.name} = {r.value:g} (read back {r.before:g}; {r.what})"
                      if r.name else f"param {'/'.join(r.tried)}: absent ({r.what})")

    def upload_mission(self) -> None:
        items = self.plan.items
        gcs = self.gcs
        gcs.mission_ack = None
        gcs.mission_requests.clear()
        deadline = time.monotonic() + MISSION_TIMEOUT_S
        sent_count = -math.inf
        served = 0
        while gcs.mission_ack is None or gcs.mission_ack.type != 0:
            now = time.monotonic()
            if now > deadline:
                ack = gcs.mission_ack.type if gcs.mission_ack is not None else None
                raise SitlError(f"mission upload of {len(items)} items not acknowledged (MISSION_ACK {ack})")
            if gcs.mission_ack is not None and gcs.mission_ack.type != 0:
                raise SitlError(f"the SITL refused the mission: MISSION_ACK type {gcs.mission_ack.type}; "
                                f"{gcs.last_text() or ''}")
            if not gcs.mission_requests and now - sent_count > 1.0:
                gcs.send(MissionCount(target_system=gcs.autopilot_ids[0], target_component=gcs.autopilot_ids[1],
                                       count=len(items), mission_type=0))
                sent_count = now
            while served < len(gcs.mission_requests):
                seq = gcs.mission_requests[served]
                served += 1
                if 0 <= seq < len(items):
                    gcs.send(replace(items[seq], target_system=gcs.autopilot_ids[0]))
            self.pump(0.01)
        self._say(f"mission: {len(items)} items, start point item {self.plan.start_seq}, "
                  f"final waypoint item {self.plan.last_seq}")

    def wait_daemon_mission(self, since_line: int) -> None:
        """The daemon must hold the uploaded mission before the vehicle flies it."""
        deadline = time.monotonic() + DAEMON_MISSION_TIMEOUT_S
        while time.monotonic() < deadline:
            for line in self.daemon.lines[since_line:]:
                found = _MISSION_RE.search(line)
                if found:
                    count = int(found.group(1) or found.group(2))
                    if count >= len(self.scenario.ownship.waypoints) + 2:
                        self._say(f"daemon has the mission ({line.strip()})")
                        return
            if not self.daemon.alive:
                break
            self.pump(0.05)
        raise SitlError(f"the daemon did not report the uploaded mission within {DAEMON_MISSION_TIMEOUT_S:g} s; "
                        f"its output: {' | '.join(self.daemon.lines[-5:])}")

    def arm_in_auto(self) -> None:
        gcs = self.gcs
        auto = gcs.daa_modes["AUTO"]
        deadline = time.monotonic() + self._wall(ARM_TIMEOUT_S)
        next_try = 0.0
        while not (gcs.armed and gcs.mode == auto):
            now = time.monotonic()
            if now > deadline:
                raise SitlError(f"could not arm in AUTO within {ARM_TIMEOUT_S:g} s of autopilot time (mode "
                                f"{gcs.mode_name(gcs.mode)}, armed {gcs.armed}); last pre-arm message: "
                                f"{gcs.last_text('PreArm') or gcs.last_text('Arm') or '-'}")
            if now >= next_try:
                next_try = now + max(0.5, 2.0 / self.speedup)
                if gcs.mode != auto:
                    gcs.set_mode("AUTO")
                elif not gcs.armed:
                    gcs.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            self.pump(0.02)
        self._say(f"armed in {gcs.mode_name(auto)} at boot {gcs.boot_s:.1f} s")

    # --- the scenario ------------------------------------------------------------------

    def _local(self, lat_deg, lon_deg, alt_m) -> np.ndarray:
        return frames.geodetic_to_local(np.radians(lat_deg), np.radians(lon_deg), alt_m, self.origin)

    def _on_position(self) -> None:
        gcs = self.gcs
        if self.t0_boot_s is None:
            self._check_start()
        if self.t0_boot_s is None:
            return
        t = gcs.boot_s - self.t0_boot_s
        if t >= self._next_adsb_t:
            self._next_adsb_t = math.floor(t / ADSB_PERIOD_S) * ADSB_PERIOD_S + ADSB_PERIOD_S
            for i in range(len(self.scenario.intruders)):
                gcs.send(adsb_report(self.scenario, i, t, self.origin), gcs.adsb_codec)
                gcs.sent_adsb += 1

    def _check_start(self) -> None:
        gcs, plan = self.gcs, self.plan
        current = self._current_seq()
        if plan.run_in_seq not in gcs.reached and current < plan.start_seq:
            return
        passed = current > plan.start_seq or any(s > plan.start_seq for s in gcs.reached)
        own = self.scenario.ownship
        u = _leg_unit(self.scenario)
        (b1, *p1), (b0, *p0) = gcs.positions[-1], gcs.positions[-2] if len(gcs.positions) > 1 else gcs.positions[-1]
        a1 = float(np.dot(self._local(*p1)[:2] - (own.north_m, own.east_m), u))
        a0 = float(np.dot(self._local(*p0)[:2] - (own.north_m, own.east_m), u))
        if a1 >= 0.0 and current >= plan.start_seq:
            frac = (0.0 - a0) / (a1 - a0) if a1 > a0 and a0 < 0.0 else 1.0
            self.t0_boot_s = b0 + frac * (b1 - b0)
            self._say(f"t = 0 at boot {self.t0_boot_s:.2f} s: past the start point on the first leg")
        elif passed:
            self.t0_boot_s = gcs.boot_s
            self._say(f"t = 0 at boot {self.t0_boot_s:.2f} s: the autopilot moved past the start item "
                      f"(along-track {a1:.1f} m)")

    def _current_seq(self) -> int:
        """The item being flown: MISSION_CURRENT's, or the one after the last MISSION_ITEM_REACHED if later."""
        current = self.gcs.mission_current.seq if self.gcs.mission_current is not None else 0
        return max([current] + [seq + 1 for seq in self.gcs.reached])

    def run_to_end(self, during=None) -> bool:
        """Fly from the start to the last waypoint or the time limit; True if it was reached. ``during(run)``, if
        given, is called after each pump from t = 0 (a test's fault injection); True from it ends the run there."""
        gcs, plan = self.gcs, self.plan
        gcs.position_hook = self._on_position
        approach_s = plan.run_in_path_m / self.scenario.ownship.speed_m_s * 2.0 + APPROACH_MARGIN_S
        deadline = time.monotonic() + self._wall(approach_s)
        while self.t0_boot_s is None:
            if time.monotonic() > deadline:
                raise SitlError(f"the vehicle did not reach the scenario start (item {plan.start_seq}) within "
                                f"{approach_s:.0f} s of autopilot time (mode {gcs.mode_name(gcs.mode)}, item "
                                f"{self._current_seq()}; "
                                f"{gcs.last_text() or ''})")
            self.pump(0.01)
        limit = self.scenario.time_limit_s()
        deadline = time.monotonic() + self._wall(limit)
        while time.monotonic() < deadline:
            self.pump(0.01)
            if during is not None and during(self):
                self.end_boot_s = gcs.boot_s
                return False
            current = self._current_seq()
            if plan.last_seq in gcs.reached or (current > plan.last_seq) or (
                    gcs.mission_current is not None and gcs.mission_current.mission_state == C.MISSION_STATE_COMPLETE):
                self.reached = True
                self.end_boot_s = gcs.reached.get(plan.last_seq, gcs.boot_s)
                self.pump(min(2.0, 2.0 / self.speedup))
                return True
            if gcs.boot_s - self.t0_boot_s > limit:
                break
        self.end_boot_s = min(gcs.boot_s, self.t0_boot_s + limit)
        return False

    # --- results -----------------------------------------------------------------------

    def files(self, suffix: str) -> list[Path]:
        return sorted(p for p in self.log_dir.glob(f"daemon-*{suffix}") if p.stat().st_mtime >= self._daemon_started)

    def decision_records(self) -> list[dict]:
        out = []
        for p in self.files(".jsonl"):
            for line in p.read_text().splitlines():
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError:
                    pass
        return out

    def daemon_report(self) -> dict:
        """What the daemon's decision log says it saw and did."""
        records = self.decision_records()
        tracks = max([((r.get("traffic") or {}).get("tracks", 0)) for r in records if r.get("event") == "counters"]
                     + [0])
        summary = next((r for r in reversed(records) if r.get("event") == "summary"), {})
        traffic = summary.get("traffic") or {}
        return {"max_tracks": tracks, "traffic_accepted": traffic.get("accepted", 0),
                "conflicts": summary.get("conflicts"), "guided_entries": summary.get("guided_entries"),
                "auto_returns": summary.get("auto_returns"),
                "decisions": sum(1 for r in records if r.get("event") == "decision")}

    def _modes_flown(self) -> list[tuple[float, int]]:
        """The mode at t = 0 and every change after it, up to the end."""
        modes = self.gcs.modes
        t0, end = self.t0_boot_s, self.end_boot_s if self.end_boot_s is not None else math.inf
        before = [m for m in modes if m[0] <= t0]
        return before[-1:] + [m for m in modes if t0 < m[0] < end]

    def guided_intervals(self) -> list[tuple[float, float]]:
        guided = self.gcs.daa_modes["GUIDED"]
        out, since = [], None
        for t, mode in self._modes_flown() + [(self.end_boot_s, None)]:
            if mode == guided and since is None:
                since = t
            elif mode != guided and since is not None:
                out.append((since - self.t0_boot_s, t - self.t0_boot_s))
                since = None
        return out

    def trace(self) -> Trace:
        p = np.array(self.gcs.positions)
        keep = (p[:, 0] >= self.t0_boot_s - 1.0) & (p[:, 0] <= self.end_boot_s + 1.0)
        p = p[keep]
        t_fix = p[:, 0] - self.t0_boot_s
        own_fix = self._local(p[:, 1], p[:, 2], p[:, 3])
        t = np.arange(0.0, self.end_boot_s - self.t0_boot_s + 1e-9, TRACE_DT_S)
        own = np.column_stack([np.interp(t, t_fix, own_fix[:, k]) for k in range(3)])
        intr = np.array([[i.position_at(tk) for i in self.scenario.intruders] for tk in t]).reshape(
            len(t), len(self.scenario.intruders), 3)
        d = np.diff(own[:, :2], axis=0, prepend=own[:1, :2])
        heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        avoiding = np.zeros(len(t), bool)
        for a, b in self.guided_intervals():
            avoiding |= (t >= a) & (t < b)
        return Trace(t, own, heading, intr, avoiding, np.full((len(t), 2), np.nan), self.reached, TRACE_DT_S)

    def summary(self, trace_dir: Path | None = None) -> RealSitlResult:
        if self.t0_boot_s is None or self.end_boot_s is None:
            raise SitlError("the run never reached the scenario start: no summary")
        trace = self.trace()
        result = outcome(self.scenario, trace, self.resolver)
        flown = self._modes_flown()
        sequence = [self.gcs.mode_name(m) for _, m in flown]
        guided, auto = (self.gcs.mode_name(self.gcs.daa_modes[m]) for m in ("GUIDED", "AUTO"))
        trace_path = None
        if trace_dir is not None:
            trace_path = write_trace(Path(trace_dir) / f"{self.scenario_path.stem}.csv", trace.t_s, trace.own_nea_m,
                                     trace.intruder_nea_m)
        summary = {
            "scenario": self.scenario.id, "resolver": self.resolver, "autopilot": f"{self.label} {self.vehicle}",
            "speedup": self.speedup,
            "min_separation_m": None if result.min_separation_m is None else round(result.min_separation_m, 1),
            "los": result.los, "nmac": result.nmac, "reached": result.reached,
            "extra_path": round(result.extra_path, 4), "avoidance_s": round(result.avoidance_s, 1),
            "mode_changes": max(len(flown) - 1, 0), "modes": sequence, "final_mode": sequence[-1] if sequence else None,
            "duration_s": round(result.duration_s, 1),
            "guided_entries_seen": sequence.count(guided),
            "auto_returns_seen": sum(1 for a, b in zip(sequence, sequence[1:]) if a == guided and b == auto),
            "adsb_sent": self.gcs.sent_adsb, "daemon": self.daemon_report(),
            "t0_boot_s": round(self.t0_boot_s, 2), "guided_s": [[round(a, 1), round(b, 1)] for a, b in
                                                                self.guided_intervals()],
            "params": {r.name or "/".join(r.tried): r.value for r in self.param_results},
            "binary": str(self.binary), "sitl_command": " ".join(self.sitl_argv),
            "tlog": [str(p) for p in self.files(".tlog")], "decisions": [str(p) for p in self.files(".jsonl")],
            "trace": str(trace_path) if trace_path else None,
        }
        return RealSitlResult(summary, trace, result)


class Px4SitlRun(RealSitlRun):
    """One scenario beside a PX4 SITL binary (SIH physics, no Gazebo) and the daemon's ``--autopilot px4`` path.

    PX4 is started with ``PX4_SYS_AUTOSTART`` (SIH quadrotor) and ``PX4_HOME_*`` at the scenario's origin, in a
    fresh working directory (its ``parameters.bson``), ``-i`` a free instance: its GCS link listens on
    UDP 18570 + N (the harness is the ground station there, from 127.0.0.1:14550 + N), its onboard link sends to
    14540 + N (the daemon, MAVSDK ``udpin://127.0.0.1:14540+N``). Parameters are PARAM_SET after boot
    (:func:`px4_parameter_plan`, integers bytewise); the mission is numbered from 0 with no home item; the
    vehicle is put in MISSION and armed; the rest (the clock, ADS-B on the GCS link, truth, the end) is
    :class:`RealSitlRun`'s."""

    autopilot = "px4"
    flag = "--px4"
    label = "px4-sitl"
    home_item = False
    extra_params = ("MAV_SYS_ID",)

    def open_links(self) -> str:
        for instance in _free_instances(lambda i: [p + i for p in PX4_UDP_PORTS], PX4_INSTANCES):
            try:
                # PX4 SITL's rcS sets MAV_SYS_ID to instance + 1
                self.gcs = UdpGroundStation(self.vehicle, self.autopilot, PX4_GCS_PORT + instance,
                                            PX4_GCS_LISTEN_PORT + instance, (instance + 1, 1))
            except OSError:
                continue  # taken since it was checked: another run
            self.instance = instance
            return f"udpin://127.0.0.1:{PX4_API_PORT + instance}"
        raise SitlError(f"no free PX4 instance 0..{PX4_INSTANCES - 1}: UDP ports "
                        f"{', '.join(f'{p}+N' for p in PX4_UDP_PORTS)} are taken for each")

    @property
    def romfs(self) -> Path:
        return px4_romfs(self.binary)

    def start_sitl(self) -> None:
        if self.vehicle not in PX4_AIRFRAMES:
            raise SitlError(f"--px4: the harness flies PX4's SIH {', '.join(PX4_AIRFRAMES)} only, and "
                            f"{self.scenario_path.name} flies a {self.vehicle}")
        if not self.romfs.is_dir():
            raise SitlError(f"--px4 {self.binary}: no ROMFS at {self.romfs} (the build's etc/)")
        autostart, model = PX4_AIRFRAMES[self.vehicle]
        o = self.scenario.origin
        env = {"PX4_SYS_AUTOSTART": str(autostart), "PX4_SIMULATOR": "sihsim", "PX4_SIM_MODEL": model,
               "PX4_HOME_LAT": f"{o.lat_deg:.7f}", "PX4_HOME_LON": f"{o.lon_deg:.7f}", "PX4_HOME_ALT": f"{o.alt_m:g}"}
        if self.speedup != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = f"{self.speedup:g}"
        sitl_dir = self.work_dir / "px4"
        sitl_dir.mkdir()
        argv = [str(self.binary.resolve()), "-d", "-w", str(sitl_dir), "-i", str(self.instance),
                str(self.romfs.resolve())]
        self.sitl_argv = [f"{k}={v}" for k, v in env.items()] + argv
        self.sitl = _ProcessIn("px4", argv, {**self._env, **env}, sitl_dir)

    def parameter_plan(self) -> list[ParamChoice]:
        return px4_parameter_plan(self.scenario)


def px4_romfs(binary: Path) -> Path:
    """PX4 SITL's ROMFS, ``etc`` beside the build's ``bin/px4``."""
    return Path(binary).resolve().parent.parent / "etc"


def format_daemon_line(s: dict) -> str:
    d = s["daemon"]
    return (f"daemon: tracks max {d['max_tracks']}, traffic accepted {d['traffic_accepted']}, conflicts "
            f"{d['conflicts']}, GUIDED entries {d['guided_entries']}, returns to AUTO {d['auto_returns']}; "
            f"ADSB_VEHICLE sent to the autopilot {s['adsb_sent']}")


def check_binary(path: str, flag: str) -> str | None:
    """None if ``path`` is an executable file, else the one-line reason."""
    if not os.path.isfile(path):
        return f"{flag} {path}: no such file"
    if not os.access(path, os.X_OK):
        return f"{flag} {path}: not executable"
    return None


def cmd_sitl_real(args) -> int:
    """``companion sitl --ardupilot PATH`` and ``companion sitl --px4 PATH`` (see the module docstring)."""
    from companion.sitl.bundled import _interrupt, format_summary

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
    log_dir = args.log_dir or str(Path("out") / f"sitl_{'ardupilot' if args.ardupilot else 'px4'}"
                                  / Path(args.scenario).stem)
    if args.px4:
        run = Px4SitlRun(Path(args.scenario), Path(path), speedup, args.resolver, Path(log_dir), quiet=not args.verbose)
    else:
        run = RealSitlRun(Path(args.scenario), Path(path), speedup, args.resolver, Path(log_dir),
                          [Path(d) for d in args.defaults] if args.defaults else None, args.ardupilot_avoidance,
                          quiet=not args.verbose)
    previous = signal.signal(signal.SIGTERM, _interrupt)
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

"""The harness's end of a real SITL's ground-station link: :class:`GroundStation` (ArduPilot's SERIAL0, a TCP
server on loopback that the SITL connects to) and :class:`UdpGroundStation` (PX4's GCS link, UDP). It sends
heartbeats, commands, parameters, mission items and, from an ADS-B receiver's component, traffic reports; it
records what the autopilot says (modes with its clock, positions, parameters, acks, texts, mission progress).
The autopilot's encodings (modes, DO_SET_MODE, parameters) are :mod:`companion.protocol.autopilots`'."""

from __future__ import annotations

import math
import socket
import time

from companion.protocol import (
    CommandAck,
    GlobalPositionInt,
    Heartbeat,
    MavlinkCodec,
    MissionAck,
    MissionCurrent,
    MissionItemReached,
    MissionRequest,
    MissionRequestInt,
    ParamSet,
    ParamValue,
    StatusText,
    autopilots,
)
from companion.protocol import constants as C
from companion.protocol.commands import command_long
from companion.sitl.plans import AUTOPILOT_IDS
from companion.sitl.processes import SitlError

GCS_IDS = (255, 190)
ADSB_RECEIVER_IDS = (255, 156)  # MAV_COMP_ID_ADSB: the traffic comes from "a receiver", not the GCS


class GroundStation:
    """The harness's end of the autopilot's ground-station link. This one is ArduPilot's SERIAL0: a TCP server on
    loopback that the SITL connects to (:class:`UdpGroundStation` is PX4's)."""

    link_name = "SERIAL0"
    datagrams = False  # what _receive returns: a stream's bytes, or whole UDP datagrams

    def __init__(self, vehicle: str, autopilot: str = "ardupilot", autopilot_ids: tuple[int, int] = AUTOPILOT_IDS):
        self.vehicle = vehicle
        self.autopilot_ids = autopilot_ids  # the autopilot's (system, component): all else on the link is ignored
        self.autopilot = autopilot
        self.model = autopilots.autopilot(autopilot, vehicle)
        self.daa_modes = self.model.modes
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
        self.command(C.MAV_CMD_DO_SET_MODE, *self.model.set_mode_params(self.daa_modes[name]))

    def param_set(self, name: str, value: float, integer: bool = False) -> None:
        param_value, param_type = self.model.encode_param(value, integer)
        self.send(ParamSet(target_system=self.autopilot_ids[0], target_component=self.autopilot_ids[1], param_id=name,
                           param_value=param_value, param_type=param_type))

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
            value = self.model.decode_param(rec.param_value, rec.param_type)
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
        return self.model.mode_label(custom_mode)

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

"""The daemon's link to the autopilot: sockets or a serial port, the codec, the tlog.

Theory of operation
-------------------
:func:`open_link` takes a pymavlink-style connection string (parsed by
:func:`companion.protocol.endpoints.parse_connection`, as the simulator's are):

==========================  =====================================================================
``udpin:HOST:PORT``         bind HOST:PORT and wait for the autopilot to talk (``udp:`` too)
``udpout:HOST:PORT``        send to HOST:PORT from an ephemeral port, read replies there
``tcp:HOST:PORT``           connect to a TCP server (reconnecting every second)
``tcpin:HOST:PORT``         accept one TCP client at a time
``DEVICE[,BAUD]``           a serial port (default 57600 baud), e.g. ``/dev/ttyAMA0,921600``
==========================  =====================================================================

A :class:`Link` hands out decoded :class:`~companion.protocol.Inbound` records
(:meth:`Link.receive`) and sends records (:meth:`Link.send`); it never raises on what
it receives. We know whom we are sending to: on UDP every sender's address is
remembered by its MAVLink system id, and records go to the autopilot's address (set
with :meth:`Link.set_target`), not to whoever spoke last. Once the autopilot has an
address, messages claiming its system id from any other address are dropped and counted
(``other_address``) until that address has been silent for ``ADDRESS_HOLD_S``: on an
unsigned UDP link a stranger can otherwise both speak for the autopilot and, by doing so,
redirect our commands to itself; an autopilot that restarts on a new port is followed
after the hold. Every UDP datagram is
decoded on its own (a packet cut short at its end is malformed, never joined to the
next datagram), with one parser per peer. On a signed link every parser shares the
link's :class:`~companion.protocol.signing.Signing`, so timestamps are one per stream
whatever address a peer speaks from.

The tlog (:class:`Tlog`) is the format of MAVProxy and mavlogdump.py: each packet
received or sent, prefixed with the wall time in microseconds as a big-endian uint64.
Received bytes are cut into packets by their MAVLink framing for it; bytes that are
not MAVLink are not logged (they are counted by the codec).
"""

from __future__ import annotations

import errno
import math
import os
import select
import socket
import struct
import termios
import time
from pathlib import Path

from companion.protocol import CodecStats, Inbound, MavlinkCodec
from companion.protocol.endpoints import Endpoint, parse_connection
from companion.protocol.signing import Signing

MAX_DATAGRAMS_PER_READ = 512
UDP_RECEIVE_BUFFER_BYTES = 8 * 1024 * 1024
#: How long the autopilot's UDP address must be silent before another address may speak for it (s, wall).
ADDRESS_HOLD_S = 3.0


class Tlog:
    """A telemetry log: ``uint64 big-endian microseconds`` + packet, for each packet."""

    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.file = path.open("ab", buffering=1 << 16)
        self._pending = b""

    def write_packet(self, packet: bytes, wall_s: float | None = None) -> None:
        self.file.write(struct.pack(">Q", int((wall_s if wall_s is not None else time.time()) * 1e6)) + packet)

    def write_received(self, data: bytes, wall_s: float, stream: bool = False) -> None:
        if stream:
            data, self._pending = self._pending + data, b""
        stamp = struct.pack(">Q", int(wall_s * 1e6))
        packets, rest = split_packets(data)
        for packet in packets:
            self.file.write(stamp + packet)
        if stream:
            self._pending = rest[-300:]

    def close(self) -> None:
        self.file.close()


def split_packets(data: bytes) -> tuple[list[bytes], bytes]:
    """The whole MAVLink 1/2 packets in ``data`` (by framing only) and the incomplete tail."""
    packets, i, n = [], 0, len(data)
    while i < n:
        b = data[i]
        if b == 0xFD:
            if i + 3 > n:
                break
            length = data[i + 1] + 12 + (13 if data[i + 2] & 1 else 0)
        elif b == 0xFE:
            if i + 2 > n:
                break
            length = data[i + 1] + 8
        else:
            i += 1
            continue
        if i + length > n:
            break
        packets.append(data[i:i + length])
        i += length
    return packets, data[i:]


class Link:
    """One connection to the autopilot (see the module docstring)."""

    def __init__(self, endpoint: Endpoint, system_id: int = 1, component_id: int = 191,
                 signing: Signing | None = None):
        self.endpoint = endpoint
        self.signing = signing
        self.encoder = MavlinkCodec(system_id, component_id, signing)
        self.tlog: Tlog | None = None  # set by open_link once the link is open
        self.sock: socket.socket | None = None
        self.listener: socket.socket | None = None
        self.fd: int | None = None
        self._codecs: dict = {}
        self._past_stats = CodecStats().as_dict()
        self._heard: dict[int, tuple[tuple, float]] = {}  # system id -> (its UDP address, when it last spoke)
        self.other_address = 0
        self.target_system: int | None = None
        self.remote: tuple | None = None
        self.sent = 0
        self.send_errors = 0
        self._next_connect = 0.0
        self._open()

    # --- opening -----------------------------------------------------------------------

    def _open(self) -> None:
        ep = self.endpoint
        if ep.scheme in ("udpin", "udpout"):
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RECEIVE_BUFFER_BYTES)
            if ep.scheme == "udpin":
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.sock.bind((ep.host, ep.port))
            else:
                self.sock.bind(("0.0.0.0" if ep.host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0))
                self.remote = (socket.gethostbyname(ep.host), ep.port)
            self.sock.setblocking(False)
        elif ep.scheme == "tcpin":
            self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.listener.bind((ep.host, ep.port))
            self.listener.listen(1)
            self.listener.setblocking(False)
        elif ep.scheme == "tcp":
            self._connect()
        else:
            self._open_serial()

    def _connect(self) -> None:
        self._next_connect = time.monotonic() + 1.0
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.settimeout(0.5)
        try:
            sock.connect((self.endpoint.host, self.endpoint.port))
        except OSError:
            sock.close()
            return
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)
        self.sock = sock
        self._forget_codecs()

    def _open_serial(self) -> None:
        ep = self.endpoint
        fd = os.open(ep.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        attrs = termios.tcgetattr(fd)
        speed = getattr(termios, f"B{ep.baud}")
        attrs[0] = 0  # iflag: raw
        attrs[1] = 0  # oflag
        attrs[2] = termios.CS8 | termios.CREAD | termios.CLOCAL  # cflag
        attrs[3] = 0  # lflag
        attrs[4] = attrs[5] = speed
        attrs[6][termios.VMIN] = 0
        attrs[6][termios.VTIME] = 0
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
        self.fd = fd

    @property
    def local_port(self) -> int | None:
        s = self.sock or self.listener
        return s.getsockname()[1] if s is not None else None

    def fileno(self) -> int | None:
        if self.fd is not None:
            return self.fd
        if self.sock is not None:
            return self.sock.fileno()
        if self.listener is not None:
            return self.listener.fileno()
        return None

    def set_target(self, system_id: int) -> None:
        """Send to the address that system spoke from (UDP in)."""
        self.target_system = system_id

    # --- receiving ---------------------------------------------------------------------

    def wait(self, timeout_s: float) -> bool:
        """Block until something can be read or ``timeout_s`` passed."""
        if self.endpoint.scheme == "tcp" and self.sock is None:
            if time.monotonic() >= self._next_connect:
                self._connect()
            if self.sock is None:
                time.sleep(min(timeout_s, 0.05))
                return False
        fd = self.fileno()
        if fd is None:
            time.sleep(timeout_s)
            return False
        try:
            readable, _, _ = select.select([fd], [], [], timeout_s)
        except (OSError, ValueError):
            return False
        return bool(readable)

    def receive(self, wall_s: float | None = None) -> list[Inbound]:
        """Everything that has arrived (without blocking), decoded."""
        wall = time.time() if wall_s is None else wall_s
        ep = self.endpoint
        out: list[Inbound] = []
        if ep.scheme in ("udpin", "udpout"):
            for _ in range(MAX_DATAGRAMS_PER_READ):
                try:
                    data, addr = self.sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # e.g. ICMP port unreachable while the peer is down
                    break
                codec = self._codecs.get(addr)
                if codec is None:
                    if len(self._codecs) > 64:
                        self._forget_codecs()
                    codec = self._codecs[addr] = self._new_codec()
                records = codec.feed(data, datagram=True)
                if self.tlog is not None:
                    self.tlog.write_received(data, wall)
                for inbound in records:
                    if inbound.system_id == self.target_system and not self._from_target(addr, wall):
                        self.other_address += 1
                        continue
                    self._heard[inbound.system_id] = (addr, wall)
                    out.append(inbound)
            return out
        if ep.scheme == "tcpin" and self.sock is None:
            try:
                sock, _ = self.listener.accept()
                sock.setblocking(False)
                self.sock = sock
                self._forget_codecs()
            except (BlockingIOError, OSError):
                return out
        if self.sock is None and self.fd is None:
            return out  # TCP not (re)connected yet
        chunks = []
        for _ in range(64):
            try:
                if self.fd is not None:
                    data = os.read(self.fd, 65536)
                else:
                    data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                    break
                self._drop_stream()
                break
            if not data:
                if self.fd is None:
                    self._drop_stream()
                break
            chunks.append(data)
        codec = self._codecs.get("stream")
        if codec is None:
            codec = self._codecs["stream"] = self._new_codec()
        for data in chunks:
            if self.tlog is not None:
                self.tlog.write_received(data, wall, stream=True)
            out += codec.feed(data)
        return out

    def _from_target(self, addr, wall: float) -> bool:
        """Whether a message claiming the autopilot's system id may be believed to come from it."""
        known, heard = self._heard.get(self.target_system, (None, -math.inf))
        return known is None or addr == known or wall - heard >= ADDRESS_HOLD_S

    def _new_codec(self) -> MavlinkCodec:
        """A parser for one peer or stream; every one of a link shares its signing state."""
        return MavlinkCodec(self.encoder.system_id, self.encoder.component_id, self.signing)

    def _drop_stream(self) -> None:
        if self.sock is not None:
            self.sock.close()
        self.sock = None
        self._forget_codecs()

    def _forget_codecs(self) -> None:
        for codec in self._codecs.values():
            _add_stats(self._past_stats, codec.stats)
        self._codecs.clear()

    @property
    def decode_stats(self) -> dict:
        """Every codec counter (:class:`~companion.protocol.CodecStats`), summed over peers past and present."""
        totals = dict(self._past_stats, other_address=self.other_address)
        for codec in self._codecs.values():
            _add_stats(totals, codec.stats)
        return totals

    # --- sending -----------------------------------------------------------------------

    def send(self, records, wall_s: float | None = None) -> None:
        for record in records:
            data = self.encoder.encode(record)
            if self.tlog is not None:
                self.tlog.write_packet(data, wall_s)
            self._write(data)

    def _write(self, data: bytes) -> None:
        try:
            if self.fd is not None:
                os.write(self.fd, data)
            elif self.endpoint.scheme == "udpout":
                self.sock.sendto(data, self.remote)
            elif self.endpoint.scheme == "udpin":
                addr = self._heard[self.target_system][0] if self.target_system in self._heard else None
                targets = [addr] if addr else list(dict.fromkeys(a for a, _ in self._heard.values()))
                for a in targets:
                    self.sock.sendto(data, a)
            elif self.sock is not None:
                self.sock.sendall(data)
            else:
                return
            self.sent += 1
        except OSError:
            self.send_errors += 1
            if self.endpoint.scheme in ("tcp", "tcpin"):
                self._drop_stream()

    def close(self) -> None:
        for s in (self.sock, self.listener):
            if s is not None:
                s.close()
        if self.fd is not None:
            os.close(self.fd)
        if self.tlog is not None:
            self.tlog.close()


def _add_stats(totals: dict, stats: CodecStats) -> None:
    for name, value in stats.as_dict().items():
        totals[name] += value


def open_link(connect: str, system_id: int = 1, component_id: int = 191, tlog_path: Path | None = None,
              signing: Signing | None = None) -> Link:
    link = Link(parse_connection(connect), system_id, component_id, signing=signing)
    if tlog_path is not None:  # only once the link is open: a bad connection leaves no empty log behind
        link.tlog = Tlog(tlog_path)
    return link

"""In-memory MAVLink links, no sockets: two codecs joined by byte queues.

``a, b = link_pair()``; ``a.send(record)`` encodes with a's ids, ``b.receive()``
decodes everything sent so far into :class:`Inbound` items. Bytes really cross
the codec, so scaling and sequence numbers are exercised as on a socket.

``autopilot, link = daemon_link_pair()`` joins a :class:`MemoryEnd` (the autopilot) to a
:class:`MemoryLink`, which has the interface of the daemon's
:class:`~companion.daemon.link.Link` (``wait``, ``receive``, ``send``, ``set_target``,
``decode_stats``, ``sent``, ``send_errors``, ``close``), so a whole
:class:`~companion.daemon.run.Daemon` runs over memory. Each send into a
:class:`MemoryLink` is one datagram (decoded on its own, as the UDP link does).
:meth:`MemoryLink.wait` never blocks: when nothing is queued it calls ``on_wait(timeout_s)``
(if given), where a test advances its clock and lets the other end speak.
"""

from __future__ import annotations

from collections import deque
from typing import Callable

from companion.protocol.codec import Inbound, MavlinkCodec


class MemoryEnd:
    def __init__(self, system_id: int, component_id: int):
        self.codec = MavlinkCodec(system_id, component_id)
        self.peer: "MemoryEnd | MemoryLink | None" = None
        self._inbox = bytearray()

    def send(self, *records) -> None:
        for record in records:
            self.send_bytes(self.codec.encode(record))

    def send_bytes(self, data: bytes) -> None:
        if self.peer is None:
            raise RuntimeError("MemoryEnd: not joined to a peer (use link_pair or daemon_link_pair)")
        self.peer.deliver(data)

    def deliver(self, data: bytes) -> None:
        """Bytes from the peer (a stream: frames may be split across deliveries)."""
        self._inbox += data

    def receive(self) -> list[Inbound]:
        data, self._inbox = bytes(self._inbox), bytearray()
        return self.codec.feed(data)


def link_pair(a_ids: tuple[int, int] = (1, 1), b_ids: tuple[int, int] = (255, 190)) -> tuple[MemoryEnd, MemoryEnd]:
    """Two joined ends: by default a vehicle (1/1) and a ground station (255/190)."""
    a, b = MemoryEnd(*a_ids), MemoryEnd(*b_ids)
    a.peer, b.peer = b, a
    return a, b


class MemoryLink:
    """The daemon's link over memory (see the module docstring); its peer is a :class:`MemoryEnd`."""

    endpoint = "memory"
    local_port = None
    tlog = None

    def __init__(self, system_id: int = 1, component_id: int = 191, signing=None,
                 on_wait: Callable[[float], None] | None = None):
        self.encoder = MavlinkCodec(system_id, component_id, signing)
        self.decoder = MavlinkCodec(system_id, component_id, signing)
        self.peer: MemoryEnd | None = None
        self.on_wait = on_wait
        self._datagrams: deque[bytes] = deque()
        self.target_system: int | None = None
        self.other_address = 0
        self.sent = 0
        self.send_errors = 0
        self.closed = False

    def deliver(self, data: bytes) -> None:
        self._datagrams.append(bytes(data))

    def wait(self, timeout_s: float) -> bool:
        if not self._datagrams and self.on_wait is not None:
            self.on_wait(timeout_s)
        return bool(self._datagrams)

    def receive(self, wall_s: float | None = None) -> list[Inbound]:
        out: list[Inbound] = []
        while self._datagrams:
            out += self.decoder.feed(self._datagrams.popleft(), datagram=True)
        return out

    def set_target(self, system_id: int) -> None:
        self.target_system = system_id

    def send(self, records, wall_s: float | None = None) -> None:
        for record in records:
            data = self.encoder.encode(record)
            if self.peer is None or self.closed:
                self.send_errors += 1
                continue
            self.peer.deliver(data)
            self.sent += 1

    @property
    def decode_stats(self) -> dict:
        return dict(self.decoder.stats.as_dict(), other_address=self.other_address)

    def close(self) -> None:
        self.closed = True


def daemon_link_pair(autopilot_ids: tuple[int, int] = (1, 1), daemon_ids: tuple[int, int] = (1, 191),
                     on_wait: Callable[[float], None] | None = None) -> tuple[MemoryEnd, MemoryLink]:
    """An autopilot's end and the daemon's :class:`MemoryLink`, joined."""
    autopilot, link = MemoryEnd(*autopilot_ids), MemoryLink(*daemon_ids, on_wait=on_wait)
    autopilot.peer, link.peer = link, autopilot
    return autopilot, link

"""An in-memory MAVLink link pair for tests: two codecs joined by byte queues, no sockets.

``a, b = link_pair()``; ``a.send(record)`` encodes with a's ids, ``b.receive()``
decodes everything sent so far into :class:`Inbound` items. Bytes really cross
the codec, so scaling and sequence numbers are exercised as on a socket.
"""

from __future__ import annotations

from companion.protocol.codec import Inbound, MavlinkCodec


class MemoryEnd:
    def __init__(self, system_id: int, component_id: int):
        self.codec = MavlinkCodec(system_id, component_id)
        self.peer: "MemoryEnd | None" = None
        self._inbox = bytearray()

    def send(self, *records) -> None:
        for record in records:
            self.peer._inbox += self.codec.encode(record)

    def send_bytes(self, data: bytes) -> None:
        self.peer._inbox += data

    def receive(self) -> list[Inbound]:
        data, self._inbox = bytes(self._inbox), bytearray()
        return self.codec.feed(data)


def link_pair(a_ids: tuple[int, int] = (1, 1), b_ids: tuple[int, int] = (255, 190)) -> tuple[MemoryEnd, MemoryEnd]:
    """Two joined ends: by default a vehicle (1/1) and a ground station (255/190)."""
    a, b = MemoryEnd(*a_ids), MemoryEnd(*b_ids)
    a.peer, b.peer = b, a
    return a, b

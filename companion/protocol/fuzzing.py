"""Random and mutated MAVLink frames, and the check that the codec's counters add up.

Pure: bytes in, bytes out (and a codec's counters). Shared by tests/unit/test_protocol_fuzz.py
(a few thousand frames under hypothesis), the integration test that injects frames into a running
daemon, and benchmarks/bench_fuzz.py (a million); the daemon-side harness that feeds what decodes
on into a session is :mod:`companion.daemon.fuzzing`. Everything is drawn from one
``random.Random``, so a seed replays a run.

Each :class:`Case` is one datagram: bytes and, when the mutation determines it, the exact
outcome the codec must count (``expected``: counter name -> how many). Mutations that can
cut a frame anywhere (bit flips, insertions, splices, a changed length byte, random bytes)
have no exact outcome: for them :class:`Ledger` checks that every byte is accounted for
(garbage, or part of a frame with exactly one outcome) and that the datagram made at least
one outcome.
"""

from __future__ import annotations

import random
import struct
from collections import Counter
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.protocol import constants as C
from companion.protocol.codec import FRAME_DROP_REASONS, CodecStats, MavlinkCodec
from companion.protocol.records import RECORD_TYPES, AdsbVehicle

#: Every outcome a frame can have: one of these counters grows by one per frame.
FRAME_OUTCOMES = ("received", "unknown") + FRAME_DROP_REASONS
_RECORD_IDS = sorted(i for i, cls in mavlink.mavlink_map.items() if cls.msgname in RECORD_TYPES)
_OTHER_IDS = sorted(i for i, cls in mavlink.mavlink_map.items() if cls.msgname not in RECORD_TYPES)
#: Message ids with no message in the dialect, MAVLink 1 (< 256) and 2.
_FREE_V1_IDS = [i for i in range(256) if i not in mavlink.mavlink_map]
ADSB_ID = mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE
ADSB_FLAGS = (C.ADSB_FLAGS_VALID_COORDS | C.ADSB_FLAGS_VALID_ALTITUDE | C.ADSB_FLAGS_VALID_VELOCITY
              | C.ADSB_FLAGS_VALID_HEADING | C.ADSB_FLAGS_VERTICAL_VELOCITY_VALID)


def crc(header_and_payload: bytes, crc_extra: int) -> bytes:
    """The X.25 checksum of a frame (without its magic byte), with the message's CRC_EXTRA."""
    x = mavlink.x25crc(header_and_payload)
    x.accumulate(bytes([crc_extra]))
    return struct.pack("<H", x.crc)


def build_frame(msg_id: int, payload: bytes, version: int = 2, system_id: int = 1, component_id: int = 1,
                seq: int = 0, incompat_flags: int = 0, length: int | None = None,
                crc_extra: int | None = None) -> bytes:
    """A MAVLink 1 or 2 frame with a correct CRC (unless ``crc_extra`` says otherwise).

    ``length`` overrides the length byte (the payload is sent as given)."""
    n = len(payload) if length is None else length
    if version == 1:
        header = struct.pack("<BBBBB", n, seq, system_id, component_id, msg_id)
        magic = mavlink.PROTOCOL_MARKER_V1
    else:
        header = struct.pack("<BBBBBBBBB", n, incompat_flags, 0, seq, system_id, component_id, msg_id & 0xFF,
                             (msg_id >> 8) & 0xFF, msg_id >> 16)
        magic = mavlink.PROTOCOL_MARKER_V2
    if crc_extra is None:
        cls = mavlink.mavlink_map.get(msg_id)
        crc_extra = cls.crc_extra if cls is not None else 0
    return bytes([magic]) + header + payload + crc(header + payload, crc_extra)


def trimmed(payload: bytes) -> bytes:
    """MAVLink 2 drops trailing zeros, keeping at least one byte."""
    n = len(payload)
    while n > 1 and payload[n - 1] == 0:
        n -= 1
    return payload[:n]


def random_adsb_payload(rng: random.Random) -> bytes:
    """An ADSB_VEHICLE payload whose fields are mostly sane and sometimes absurd (anything the wire can carry)."""
    def pick(sane, lo, hi):
        r = rng.random()
        return sane if r < 0.7 else rng.choice((lo, hi)) if r < 0.8 else rng.randint(lo, hi)

    lat = pick(rng.randint(-89_0000000, 89_0000000), -2**31, 2**31 - 1)
    lon = pick(rng.randint(-179_0000000, 179_0000000), -2**31, 2**31 - 1)
    alt = pick(rng.randint(-400_000, 15_000_000), -2**31, 2**31 - 1)
    heading = pick(rng.randint(0, 35999), 0, 65535)
    speed = pick(rng.randint(0, 30_000), 0, 65535)
    climb = pick(rng.randint(-2000, 2000), -32768, 32767)
    flags = ADSB_FLAGS if rng.random() < 0.7 else rng.randint(0, 0xFFFF)
    tslc = pick(rng.randint(0, 3), 0, 255)
    icao = rng.choice((rng.randint(1, 0xFFFFFF), rng.randint(1, 50), 0, 2**32 - 1))
    callsign = bytes(rng.choice(b"ABCXYZ0129 \x00\xff") for _ in range(9))
    return mavlink.MAVLink_adsb_vehicle_message.unpacker.pack(
        icao, lat, lon, alt, heading, speed, climb, flags, rng.randint(0, 0o7777), rng.randint(0, 1), callsign,
        rng.randint(0, 20), tslc)


@dataclass(frozen=True)
class Case:
    kind: str
    data: bytes
    expected: Counter | None  # the exact outcome counts, when the mutation determines them


class FrameFuzzer:
    """An endless supply of :class:`Case` s, valid and mutated, from ``rng``."""

    #: mutation -> weight. Exact outcomes: intact, absurd_adsb, two_frames, extended, bad_crc, truncated,
    #: bad_length, unknown_id, bad_flags. The rest may cut frames anywhere.
    WEIGHTS = {"intact": 6, "absurd_adsb": 10, "two_frames": 3, "extended": 2, "bad_crc": 3, "truncated": 3,
               "bad_length": 3,
               "unknown_id": 3, "bad_flags": 2, "bit_flips": 6, "insertion": 3, "splice": 3, "length_byte": 3,
               "random_bytes": 3}

    def __init__(self, rng: random.Random):
        self.rng = rng
        self._kinds = list(self.WEIGHTS)
        self._weights = list(self.WEIGHTS.values())
        self._seq = 0

    def payload(self, msg_id: int) -> bytes:
        """A random payload of the message's full size: random fields, NaN and inf included."""
        if msg_id == ADSB_ID:
            return random_adsb_payload(self.rng)
        size = mavlink.mavlink_map[msg_id].unpacker.size
        return self.rng.randbytes(size)

    def frame(self, msg_id: int | None = None) -> tuple[bytes, str]:
        """A valid frame (either version) and the counter it must land in."""
        rng = self.rng
        if msg_id is None:
            msg_id = rng.choice(_RECORD_IDS) if rng.random() < 0.8 else rng.choice(_OTHER_IDS)
        version = 1 if msg_id < 256 and rng.random() < 0.3 else 2
        payload = self.payload(msg_id)
        if version == 2:
            payload = trimmed(payload)
        self._seq = (self._seq + 1) & 0xFF
        data = build_frame(msg_id, payload, version, rng.randint(1, 255), rng.randint(0, 255), self._seq)
        return data, "received" if mavlink.mavlink_map[msg_id].msgname in RECORD_TYPES else "unknown"

    def case(self) -> Case:
        rng = self.rng
        kind = rng.choices(self._kinds, self._weights)[0]
        if kind == "absurd_adsb":
            data, outcome = self.frame(ADSB_ID)
            return Case(kind, data, Counter({outcome: 1}))
        data, outcome = self.frame()
        if kind == "intact":
            return Case(kind, data, Counter({outcome: 1}))
        if kind == "two_frames":  # two frames in one datagram, often of different versions
            second, outcome2 = self.frame()
            return Case(kind, data + second, Counter({outcome: 1}) + Counter({outcome2: 1}))
        if kind == "bad_crc":
            i = len(data) - 1 - rng.randint(0, 1)
            return Case(kind, data[:i] + bytes([data[i] ^ rng.randint(1, 255)]) + data[i + 1:],
                        Counter({"bad_crc": 1}))
        if kind == "truncated":
            return Case(kind, data[:rng.randint(1, len(data) - 1)], Counter({"truncated": 1}))
        msg_id = data[5] if data[0] == mavlink.PROTOCOL_MARKER_V1 else int.from_bytes(data[7:10], "little")
        full = mavlink.mavlink_map[msg_id].unpacker.size
        if kind == "extended":  # MAVLink 2 with extension fields newer than ours: taken, the extra bytes ignored
            payload = self.payload(msg_id) + rng.randbytes(rng.randint(1, max(1, 255 - full)))
            return Case(kind, build_frame(msg_id, payload[:255], 2), Counter({outcome: 1}))
        if kind == "bad_length":  # a consistent frame, CRC and all, whose length the message cannot have:
            # empty, or longer than the message in MAVLink 1 (which has no extensions)
            long_v1 = msg_id < 256 and full < 255 and rng.random() < 0.7
            n = rng.randint(full + 1, 255) if long_v1 else 0
            version = 1 if long_v1 or (msg_id < 256 and rng.random() < 0.5) else 2
            return Case(kind, build_frame(msg_id, rng.randbytes(n), version),
                        Counter({"bad_length": 1}))
        if kind == "unknown_id":
            if rng.random() < 0.3:
                msg_id, version = rng.choice(_FREE_V1_IDS), 1
            else:
                msg_id, version = rng.randint(0, 2**24 - 1), 2
                while msg_id in mavlink.mavlink_map:
                    msg_id = rng.randint(0, 2**24 - 1)
            return Case(kind, build_frame(msg_id, rng.randbytes(rng.randint(0, 255)), version,
                                          crc_extra=rng.randint(0, 255)), Counter({"unknown_id": 1}))
        if kind == "bad_flags":  # any incompat flag but "signed" (which would make the frame 13 bytes longer)
            msg_id = rng.choice(_RECORD_IDS)
            frame = build_frame(msg_id, trimmed(self.payload(msg_id)), 2, incompat_flags=rng.randint(1, 127) * 2)
            return Case(kind, frame, Counter({"bad_flags": 1}))
        buf = bytearray(data)
        if kind == "bit_flips":
            for _ in range(rng.randint(1, 8)):
                buf[rng.randrange(len(buf))] ^= 1 << rng.randrange(8)
        elif kind == "insertion":
            i = rng.randint(0, len(buf))
            buf[i:i] = rng.randbytes(rng.randint(1, 16))
        elif kind == "splice":  # the head of one frame, the tail of another
            other, _ = self.frame()
            buf = buf[:rng.randint(0, len(buf))] + other[rng.randint(0, len(other) - 1):]
        elif kind == "length_byte":
            buf[1] = rng.randint(0, 255)
        else:  # random bytes, with the odd magic byte
            buf = bytearray(rng.randbytes(rng.randint(1, 300)))
            for _ in range(rng.randint(0, 3)):
                buf[rng.randrange(len(buf))] = rng.choice((mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2))
        return Case(kind, bytes(buf), None)


def outcomes(stats: CodecStats) -> Counter:
    return Counter({name: getattr(stats, name) for name in FRAME_OUTCOMES + ("garbage_runs",)})


class Ledger:
    """Feeds cases one datagram at a time and checks after each that the counters add up.

    After every datagram: bytes fed == garbage bytes + bytes of frames with an outcome
    (nothing is left pending), and the datagram made at least one outcome (a frame's, or a
    run of garbage). For cases with an exact outcome: the counters grew by exactly that.
    ``errors`` lists what did not add up (empty: all did)."""

    MAX_ERRORS_KEPT = 20  # the first few mismatches are enough to see what went wrong

    def __init__(self, codec: MavlinkCodec | None = None):
        self.codec = codec or MavlinkCodec()
        self.cases: Counter[str] = Counter()  # by kind
        self.exact = 0  # cases with an exact outcome
        self.frames_sent = 0  # frames in those cases
        self.errors: list[str] = []
        self.error_count = 0

    def feed(self, case: Case) -> list:
        stats = self.codec.stats
        before = outcomes(stats)
        bytes_before = stats.garbage_bytes + stats.frame_bytes
        inbound = self.codec.feed(case.data, datagram=True)
        grew = outcomes(stats) - before
        self.cases[case.kind] += 1
        if stats.garbage_bytes + stats.frame_bytes - bytes_before != len(case.data) or self.codec.pending_bytes():
            self._error(f"{case.kind}: bytes not accounted for in {case.data.hex()}")
        if not grew:
            self._error(f"{case.kind}: no outcome for {case.data.hex()}")
        if case.expected is not None:
            self.exact += 1
            self.frames_sent += sum(case.expected.values())
            if grew != case.expected:
                self._error(f"{case.kind}: expected {dict(case.expected)}, got {dict(grew)} for {case.data.hex()}")
        if len(inbound) != grew["received"]:
            self._error(f"{case.kind}: {len(inbound)} records for {grew['received']} received")
        return inbound

    def _error(self, text: str) -> None:
        self.error_count += 1
        if len(self.errors) < self.MAX_ERRORS_KEPT:
            self.errors.append(text)

    def totals(self) -> dict:
        s = self.codec.stats
        return {"bytes_in": s.bytes_in, "garbage_bytes": s.garbage_bytes, "frame_bytes": s.frame_bytes,
                **outcomes(s)}

    def balanced(self) -> bool:
        """Totals add up: every byte is garbage or in a frame; every frame has one outcome."""
        s = self.codec.stats
        return not self.error_count and s.bytes_in == s.garbage_bytes + s.frame_bytes + self.codec.pending_bytes()


def adsb_records(inbound) -> list[AdsbVehicle]:
    return [i.record for i in inbound if isinstance(i.record, AdsbVehicle)]

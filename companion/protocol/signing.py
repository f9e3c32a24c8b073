"""MAVLink 2 message signing: keys, timestamps, and the check of a received frame.

Theory of operation
-------------------
A signed MAVLink 2 frame has the SIGNED incompatibility flag and, after its CRC, 13 bytes: the
link id, a 48-bit timestamp (10 us units since 2015-01-01 UTC) and the first 6 bytes of
SHA-256(key + the frame up to the signature). :class:`Signing` is what one end of a signed link
keeps, shared by every codec of that link (one per peer): the key, ``timestamp`` (the newest
timestamp sent or accepted), the newest accepted per stream (link id, system, component) and
``floor``, the timestamp persisted by the previous run: nothing at or below it is accepted, and
everything sent is above it, so a frame captured before a restart cannot be replayed after it.

:meth:`Signing.check` returns why a frame is refused (``unsigned``, ``bad_signature``,
``replayed``), ``unsigned_accepted`` for an unsigned message whose id is in ``allow_unsigned``,
or None for a good signed frame. The signature is checked before its timestamp is believed:
pymavlink's own check records a stream's timestamp first, so one forged frame with a far-future
timestamp would silence that stream; that is why the codec checks frames here and not with
pymavlink's ``signing.secret_key``. A stream not heard before is accepted if its timestamp is at
most a minute behind ours, as the MAVLink signing spec says.

The one piece of I/O here is :func:`load_key_file`, so that the daemon, sim-bridge and
``companion sitl`` read key files alike; each says in its own words what is wrong.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from pathlib import Path

SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01T00:00:00Z
TIMESTAMP_UNITS_PER_S = 100_000  # 10 us
KEY_BYTES = 32
SIGNATURE_BYTES = 13
IFLAG_SIGNED = 0x01
NEW_STREAM_WINDOW_S = 60.0

UNSIGNED = "unsigned"
UNSIGNED_ACCEPTED = "unsigned_accepted"
BAD_SIGNATURE = "bad_signature"
REPLAYED = "replayed"
#: Verdicts that drop the frame (also the names of their counters in the codec's stats).
REFUSED = (UNSIGNED, BAD_SIGNATURE, REPLAYED)


def timestamp_from_unix(unix_s: float) -> int:
    """A signing timestamp (10 us units since 2015-01-01) from a Unix time."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * TIMESTAMP_UNITS_PER_S))


def key_from_passphrase(passphrase: str) -> bytes:
    """The key MAVProxy's ``signing setup PASSPHRASE`` installs: SHA-256 of the passphrase (UTF-8)."""
    if not passphrase:
        raise ValueError("must not be empty")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def key_from_file_bytes(data: bytes) -> bytes:
    """A key file's key: exactly 32 raw bytes, or 64 hex digits (surrounding whitespace ignored)."""
    if len(data) == KEY_BYTES:
        return bytes(data)
    text = data.strip()
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise ValueError(f"must hold {KEY_BYTES} raw bytes or {2 * KEY_BYTES} hex digits, holds {len(data)} bytes")


def load_key_file(path: str | Path) -> bytes:
    """The key in a key file; ValueError with the reason (never the file's bytes) if there is none."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read the key file: {exc.strerror or exc}") from None
    return key_from_file_bytes(data)


class Signing:
    """The signing state of one link (see the module docstring). ``key`` is never shown."""

    def __init__(self, key: bytes, link_id: int = 0, floor: int = 0, allow_unsigned=(), clock=time.time):
        if len(key) != KEY_BYTES:
            raise ValueError(f"a signing key has {KEY_BYTES} bytes")
        self.key = bytes(key)
        self.link_id = link_id
        self.floor = floor
        self.timestamp = floor
        self.streams: dict[tuple[int, int, int], int] = {}
        self.allow_unsigned = frozenset(allow_unsigned)
        self.clock = clock

    def __repr__(self) -> str:
        return f"Signing(key=<hidden>, link_id={self.link_id}, timestamp={self.timestamp})"

    def next_timestamp(self) -> int:
        """The timestamp of the next frame sent: above every one sent or accepted, and at least the clock's."""
        self.timestamp = max(self.timestamp + 1, timestamp_from_unix(self.clock()))
        return self.timestamp

    def check(self, frame: bytes) -> str | None:
        """The verdict on one whole received frame (MAVLink 1 or 2, CRC already checked)."""
        if len(frame) < 10 or frame[0] != 0xFD or not frame[2] & IFLAG_SIGNED:
            msg_id = frame[5] if frame[0] == 0xFE else int.from_bytes(frame[7:10], "little")
            return UNSIGNED_ACCEPTED if msg_id in self.allow_unsigned else UNSIGNED
        digest = hashlib.sha256(self.key + bytes(frame[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(frame[-6:])):
            return BAD_SIGNATURE
        stamp = int.from_bytes(frame[-12:-6], "little")
        stream = (frame[-13], frame[5], frame[6])
        last = self.streams.get(stream)
        if stamp <= self.floor or (last is not None and stamp <= last) or \
                (last is None and stamp + NEW_STREAM_WINDOW_S * TIMESTAMP_UNITS_PER_S < self.timestamp):
            return REPLAYED
        self.streams[stream] = stamp
        self.timestamp = max(self.timestamp, stamp)
        return None

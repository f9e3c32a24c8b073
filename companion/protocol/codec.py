"""A MAVLink codec: bytes in -> typed records out, record in -> bytes out. No I/O.

Theory of operation
-------------------
:class:`MavlinkCodec` wraps pymavlink's generated ``MAVLink`` class, which is
nearly I/O-free: ``parse_char`` turns bytes into messages (MAVLink 1 or 2, one a
call) and ``pack`` turns a message into (MAVLink 2) bytes. The codec keeps one parser state, so give each byte stream
(a TCP connection, a UDP peer) its own codec. :meth:`MavlinkCodec.feed`
returns :class:`Inbound` items (the sender's system/component and the record)
and never raises; everything it drops is counted in ``stats`` under its reason
(:class:`CodecStats`). MAVLink 1 and 2 frames may be mixed in one stream.
:meth:`MavlinkCodec.encode` packs a record with this codec's own
system/component id and sequence number. Both directions go through
:data:`companion.protocol.fields.FIELD_TABLE`.

Given a :class:`~companion.protocol.signing.Signing` (shared by every codec of one
link), the codec signs what it encodes and checks every frame it decodes: unsigned
frames (but for the ids the signing state allows), bad signatures and replayed or old
timestamps are dropped and counted in ``stats.unsigned``, ``stats.bad_signature`` and
``stats.replayed``; allowed unsigned frames are counted in ``stats.unsigned_accepted``.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field, fields
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.protocol.fields import field_map
from companion.protocol.records import RECORD_TYPES, record_fields
from companion.protocol.signing import REFUSED, Signing

_INT_RANGES = {
    "int8_t": (-2**7, 2**7 - 1), "uint8_t": (0, 2**8 - 1),
    "int16_t": (-2**15, 2**15 - 1), "uint16_t": (0, 2**16 - 1),
    "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1),
    "int64_t": (-2**63, 2**63 - 1), "uint64_t": (0, 2**64 - 1),
}


@dataclass(frozen=True, slots=True)
class Inbound:
    """One decoded message and who sent it."""

    system_id: int
    component_id: int
    record: Any


#: Why a frame is dropped: one counter each in :class:`CodecStats`.
FRAME_DROP_REASONS = ("bad_crc", "truncated", "bad_length", "unknown_id", "bad_flags", "bad_signature", "unsigned",
                      "replayed", "bad_record", "bad_frame", "parser_error")
#: pymavlink's BAD_DATA reasons (the start of its MAVError text) -> ours; the rest are ``bad_frame``.
_BAD_DATA_REASONS = (("invalid MAVLink CRC", "bad_crc"), ("invalid incompat_flags", "bad_flags"),
                     ("Invalid signature", "bad_signature"), ("invalid MAVLink message length", "bad_length"),
                     ("Unable to unpack MAVLink payload", "bad_length"), ("Bad message of type", "bad_length"),
                     ("Unable to instantiate", "bad_record"))


@dataclass
class CodecStats:
    """What :meth:`MavlinkCodec.feed` made of its input.

    Bytes that are not MAVLink (before a magic byte 0xFD/0xFE) are counted in bytes
    (``garbage_bytes``) and in runs (``garbage_runs``: each unbroken run within one feed
    call); they are not frames. Everything from a magic byte on is a frame, cut where
    pymavlink's parser cuts it (the length byte says where it ends), and each frame is
    counted exactly once: ``received`` (a record), ``unknown`` (a message of the dialect
    without a record type here) or one reason of :data:`FRAME_DROP_REASONS`:

    ``bad_crc``        the checksum (with the message's CRC_EXTRA) does not match
    ``truncated``      a datagram ended inside the frame (a stream waits for the rest instead)
    ``bad_length``     the CRC holds but the payload is empty, or (MAVLink 1) longer than the message's
    ``unknown_id``     no such message id in the dialect: its CRC_EXTRA is unknown, so the
                       CRC cannot be checked (a flipped id byte lands here, not in bad_crc)
    ``bad_flags``      MAVLink 2 incompat_flags other than "signed"
    ``bad_signature``  a signed frame whose signature is refused (signed with another key, or altered)
    ``unsigned``       on a signed link: no signature (and not an id the link takes unsigned)
    ``replayed``       on a signed link: a timestamp not newer than its stream's, or than the persisted one
    ``bad_record``     the payload unpacks but does not make a record
    ``bad_frame``      any other reason pymavlink gives
    ``parser_error``   pymavlink raised: whatever it held is dropped with a fresh parser

    Every byte fed is in exactly one of ``garbage_bytes``, ``frame_bytes`` (frames with an
    outcome) or the parser's buffer (:meth:`MavlinkCodec.pending_bytes`, always 0 after a
    datagram), which is what the fuzz test checks.
    """

    bytes_in: int = 0
    received: int = 0  # decoded into records
    unknown: int = 0  # valid MAVLink without a record type here
    unknown_by_name: Counter = field(default_factory=Counter)
    garbage_bytes: int = 0
    garbage_runs: int = 0
    frame_bytes: int = 0
    bad_crc: int = 0
    truncated: int = 0
    bad_length: int = 0
    extended: int = 0  # MAVLink 2 frames taken with extension fields newer than our definitions (not a drop)
    unknown_id: int = 0
    bad_flags: int = 0
    bad_signature: int = 0
    unsigned: int = 0
    replayed: int = 0
    bad_record: int = 0
    bad_frame: int = 0
    parser_error: int = 0
    unsigned_accepted: int = 0  # on a signed link, unsigned but of an id the link takes unsigned: not a drop

    @property
    def dropped_frames(self) -> int:
        return sum(getattr(self, reason) for reason in FRAME_DROP_REASONS)

    @property
    def refused(self) -> int:
        """Frames dropped for their signature (well formed, but not trusted)."""
        return sum(getattr(self, reason) for reason in REFUSED)

    @property
    def malformed(self) -> int:
        """Dropped frames but those refused for their signature, plus runs of garbage: input that was not
        well-formed MAVLink of this dialect."""
        return self.dropped_frames - self.refused + self.garbage_runs

    def as_dict(self) -> dict:
        """The counters by name (``malformed`` included), e.g. for a log record."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "unknown_by_name"}
        out["malformed"] = self.malformed
        return out


class _MessageSpec:
    """How one record type maps onto its pymavlink message class."""

    def __init__(self, record_cls):
        self.record_cls = record_cls
        self.msg_cls = getattr(mavlink, f"MAVLink_{record_cls.MESSAGE.lower()}_message")
        self.fields = field_map(record_cls.MESSAGE, record_fields(record_cls))
        types = dict(zip(self.msg_cls.fieldnames, self.msg_cls.fieldtypes))
        arrays = dict(zip(self.msg_cls.ordered_fieldnames, self.msg_cls.array_lengths))
        self.types = types
        self.defaults: dict[str, Any] = {}
        for name in self.msg_cls.fieldnames:
            kind, length = types[name], arrays.get(name, 0)
            if kind == "char":
                self.defaults[name] = b""
            elif length:
                self.defaults[name] = [0.0 if kind in ("float", "double") else 0] * length
            else:
                self.defaults[name] = 0.0 if kind in ("float", "double") else 0
        for _, mav_name, _ in self.fields:
            if mav_name not in types:
                raise TypeError(f"{record_cls.__name__}: {record_cls.MESSAGE} has no field {mav_name!r}")

    def decode(self, msg) -> Any:
        values = {}
        for name, mav_name, scale in self.fields:
            raw = getattr(msg, mav_name)
            values[name] = scale.decode(raw, msg) if scale is not None else raw
        return self.record_cls(**values)

    def encode_kwargs(self, record) -> dict[str, Any]:
        kwargs = dict(self.defaults)
        for name, mav_name, scale in self.fields:
            value = getattr(record, name)
            raw = scale.encode(value, record) if scale is not None else value
            kind = self.types[mav_name]
            if kind in _INT_RANGES and not isinstance(raw, (list, tuple, bytes)):
                lo, hi = _INT_RANGES[kind]
                raw = 0 if raw is None or (isinstance(raw, float) and not math.isfinite(raw)) else int(raw)
                raw = max(lo, min(hi, raw))
            elif kind in ("float", "double") and not isinstance(raw, (list, tuple)):
                raw = math.nan if raw is None else float(raw)
            elif kind == "char" and isinstance(raw, str):
                raw = raw.encode("ascii", errors="replace")
            kwargs[mav_name] = raw
        return kwargs


_SPECS: dict[str, _MessageSpec] = {name: _MessageSpec(cls) for name, cls in RECORD_TYPES.items()}
_SPECS_BY_CLASS: dict[type, _MessageSpec] = {spec.record_cls: spec for spec in _SPECS.values()}
_SPECS_BY_ID: dict[int, _MessageSpec] = {spec.msg_cls.id: spec for spec in _SPECS.values()}


def message_id(record_or_cls) -> int:
    """The MAVLink message id of a record (or record class)."""
    cls = record_or_cls if isinstance(record_or_cls, type) else type(record_or_cls)
    return _SPECS_BY_CLASS[cls].msg_cls.id


def raw_fields(record) -> tuple[str, dict[str, Any]]:
    """A record as its MAVLink message's name and raw (scaled-integer) fields, for a peer that takes messages
    as named fields (MAVSDK's mavlink_direct); text as str."""
    spec = _SPECS_BY_CLASS[type(record)]
    kwargs = spec.encode_kwargs(record)
    return spec.record_cls.MESSAGE, {k: v.decode("ascii") if isinstance(v, bytes) else v for k, v in kwargs.items()}


def record_type_for_id(msg_id: int):
    """The record class of a MAVLink message id, or ``None``."""
    spec = _SPECS_BY_ID.get(msg_id)
    return spec.record_cls if spec is not None else None


class MavlinkCodec:
    """Decode a byte stream into :class:`Inbound` records; encode records into packets.

    Parameters
    ----------
    system_id, component_id:
        Written into every packet :meth:`encode` produces.
    signing:
        The link's signing state, or None for an unsigned link.
    """

    def __init__(self, system_id: int = 255, component_id: int = 190, signing: Signing | None = None):
        self.system_id, self.component_id = system_id, component_id
        self._mav = self._new_mav()
        self._mav.robust_parsing = True
        self.stats = CodecStats()
        self.signing = signing
        # Signed packets get a packer of their own: with the key set on the parser, pymavlink would
        # check incoming signatures itself, without saying why it refused one.
        self._signer = None
        if signing is not None:
            self._signer = self._new_mav()
            self._signer.signing.secret_key = signing.key
            self._signer.signing.link_id = signing.link_id
            self._signer.signing.sign_outgoing = True

    def feed(self, data: bytes, datagram: bool = False) -> list[Inbound]:
        """All complete messages in ``data`` (plus what earlier calls left over).

        With ``datagram=True`` (UDP) ``data`` is a whole datagram: a packet cut
        short at its end is counted as ``truncated`` and forgotten, so that it
        cannot swallow the next datagram.
        """
        out: list[Inbound] = []
        stats = self.stats
        stats.bytes_in += len(data)
        chunk = bytes(data)
        while True:
            held = self._mav.buf_len() + len(chunk)
            try:
                msg = self._mav.parse_char(chunk)
            except Exception:  # noqa: BLE001 - pymavlink raises on some input even when robust
                self._drop("parser_error", held)
                self._mav = self._fresh_parser()
                break
            chunk = b""
            if msg is None:
                break
            self._accept(msg, held - self._mav.buf_len(), out)
        if datagram and self._mav.buf_len() > 0:
            self._drop("truncated", self._mav.buf_len())
            self._mav = self._fresh_parser()
        return out

    def pending_bytes(self) -> int:
        """Bytes held for a frame not complete yet (a stream's next feed may finish it)."""
        return self._mav.buf_len()

    def _new_mav(self):
        return mavlink.MAVLink(None, srcSystem=self.system_id, srcComponent=self.component_id)

    def _fresh_parser(self):
        mav = self._new_mav()
        mav.robust_parsing = True
        mav.seq = self._mav.seq
        return mav

    def _drop(self, reason: str, nbytes: int) -> None:
        setattr(self.stats, reason, getattr(self.stats, reason) + 1)
        self.stats.frame_bytes += nbytes

    def _accept(self, msg, nbytes: int, out: list[Inbound]) -> None:
        name = msg.get_type()
        if name == "BAD_DATA":
            reason = msg.reason
            if reason == "Bad prefix":
                self.stats.garbage_runs += 1
                self.stats.garbage_bytes += nbytes
                return
            self._drop(next((ours for theirs, ours in _BAD_DATA_REASONS if reason.startswith(theirs)), "bad_frame"),
                       nbytes)
            return
        if name.startswith("UNKNOWN_"):
            self._drop("unknown_id", nbytes)
            return
        # pymavlink pads a short payload with zeros (MAVLink 2 trims trailing zeros) and cuts a long one. A long
        # MAVLink 2 payload is a newer definition's extension fields (PX4's MISSION_CURRENT and MISSION_ACK, say),
        # which MAVLink 2 receivers are to ignore; MAVLink 1 has no extensions, and nothing packs an empty one.
        mlen = msg.get_header().mlen
        if mlen == 0 or (mlen > msg.unpacker.size and msg.get_msgbuf()[0] != mavlink.PROTOCOL_MARKER_V2):
            self._drop("bad_length", nbytes)
            return
        if mlen > msg.unpacker.size:
            self.stats.extended += 1  # taken: the fields we know, the newer ones ignored
        if self.signing is not None:
            verdict = self.signing.check(msg.get_msgbuf())
            if verdict in REFUSED:
                self._drop(verdict, nbytes)
                return
            if verdict is not None:
                setattr(self.stats, verdict, getattr(self.stats, verdict) + 1)
        spec = _SPECS.get(name)
        if spec is None:
            self.stats.unknown += 1
            self.stats.unknown_by_name[name] += 1
            self.stats.frame_bytes += nbytes
            return
        try:
            record = spec.decode(msg)
        except Exception:  # noqa: BLE001 - a payload we cannot convert is dropped, counted
            self._drop("bad_record", nbytes)
            return
        self.stats.received += 1
        self.stats.frame_bytes += nbytes
        out.append(Inbound(msg.get_srcSystem(), msg.get_srcComponent(), record))

    def encode(self, record) -> bytes:
        """One MAVLink 2 packet carrying ``record``."""
        spec = _SPECS_BY_CLASS.get(type(record))
        if spec is None:
            raise TypeError(f"no MAVLink message for {type(record).__name__}")
        msg = spec.msg_cls(**spec.encode_kwargs(record))
        mav = self._mav
        if self._signer is not None and self.signing is not None:
            mav = self._signer
            mav.signing.timestamp = self.signing.next_timestamp()
        data = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return data

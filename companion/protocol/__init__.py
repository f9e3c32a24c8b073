"""MAVLink <-> typed records, shared by the daemon and sim_bridge. Opens no sockets.

``MavlinkCodec`` (``feed(bytes) -> [Inbound]``, ``encode(record) -> bytes``), the
records in :mod:`companion.protocol.records`, the scaled-integer table in
:mod:`companion.protocol.fields`, the MAVLink/ArduPilot numbers in
:mod:`companion.protocol.constants`, command/target builders in
:mod:`companion.protocol.commands` and an in-memory link pair for tests in
:mod:`companion.protocol.memory`.
"""

from companion.protocol.codec import CodecStats, Inbound, MavlinkCodec, message_id, raw_fields, record_type_for_id
from companion.protocol.records import *  # noqa: F401,F403
from companion.protocol.records import RECORD_TYPES

__all__ = ["CodecStats", "Inbound", "MavlinkCodec", "message_id", "raw_fields", "record_type_for_id", "RECORD_TYPES"] + [
    cls.__name__ for cls in RECORD_TYPES.values()]

"""Records the protocol layer does not have yet, and how the daemon puts them on the wire.

COLLISION (247) is not (yet) a record of :mod:`companion.protocol`; until it is, the
daemon defines it here and packs it with pymavlink's generated class. All of its fields
are plain floats and small integers (no scaled integers), so no field table is needed.
:func:`encode` is the one place the daemon turns a record into bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.protocol import MavlinkCodec

MAV_COLLISION_SRC_ADSB = mavlink.MAV_COLLISION_SRC_ADSB
MAV_COLLISION_SRC_MAVLINK_GPS_GLOBAL_INT = mavlink.MAV_COLLISION_SRC_MAVLINK_GPS_GLOBAL_INT
MAV_COLLISION_ACTION_NONE = mavlink.MAV_COLLISION_ACTION_NONE
MAV_COLLISION_ACTION_REPORT = mavlink.MAV_COLLISION_ACTION_REPORT
MAV_COLLISION_ACTION_MOVE_HORIZONTALLY = mavlink.MAV_COLLISION_ACTION_MOVE_HORIZONTALLY
MAV_COLLISION_THREAT_LEVEL_NONE = mavlink.MAV_COLLISION_THREAT_LEVEL_NONE
MAV_COLLISION_THREAT_LEVEL_LOW = mavlink.MAV_COLLISION_THREAT_LEVEL_LOW
MAV_COLLISION_THREAT_LEVEL_HIGH = mavlink.MAV_COLLISION_THREAT_LEVEL_HIGH
MAV_TYPE_ONBOARD_CONTROLLER = mavlink.MAV_TYPE_ONBOARD_CONTROLLER
MAV_COMP_ID_ONBOARD_COMPUTER = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191


@dataclass(frozen=True, slots=True)
class Collision:
    """COLLISION (247): a threat we are acting on (or, with threat level NONE, no longer)."""

    MESSAGE = "COLLISION"

    src: int = MAV_COLLISION_SRC_ADSB
    id: int = 0  # ICAO address, or MAVLink system id
    action: int = MAV_COLLISION_ACTION_NONE
    threat_level: int = MAV_COLLISION_THREAT_LEVEL_NONE
    time_to_minimum_delta_s: float = 0.0
    altitude_minimum_delta_m: float = 0.0
    horizontal_minimum_delta_m: float = 0.0


def encode(codec: MavlinkCodec, record) -> bytes:
    """One MAVLink 2 packet for ``record`` with ``codec``'s ids and sequence numbers."""
    if isinstance(record, Collision):
        msg = mavlink.MAVLink_collision_message(
            record.src, record.id & 0xFFFFFFFF, record.action, record.threat_level,
            float(record.time_to_minimum_delta_s), float(record.altitude_minimum_delta_m),
            float(record.horizontal_minimum_delta_m))
        mav = codec._mav  # share the codec's sequence numbers (see the report: protocol should own this)
        data = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return data
    return codec.encode(record)

"""The vehicle side of the MAVLink mission protocol. No I/O; the caller gives the time.

Theory of operation
-------------------
:class:`MissionServer` holds the mission as MISSION_ITEM_INT records (item 0
is home, as on ArduPilot, when a ``home_item`` is given; without one, as on
PX4, every item is the client's) and answers the protocol messages, returning the
records to send back to the client that spoke:

* upload: MISSION_COUNT starts a transfer; the server asks for each item with
  MISSION_REQUEST_INT, takes MISSION_ITEM_INT (or the deprecated MISSION_ITEM)
  in sequence, and ends with MISSION_ACK. If the client goes quiet the request
  is repeated every :data:`RETRY_S` seconds up to :data:`MAX_RETRIES` times,
  then the transfer is cancelled (MISSION_ACK OPERATION_CANCELLED), as the
  protocol describes. A second client trying to upload meanwhile is DENIED.
* download: MISSION_REQUEST_LIST -> MISSION_COUNT; each MISSION_REQUEST_INT
  (MISSION_REQUEST) -> MISSION_ITEM_INT (MISSION_ITEM); the client's retries
  drive it, so the server keeps no state.
* MISSION_CLEAR_ALL, MISSION_SET_CURRENT; fence and rally lists are empty and
  uploads of them are UNSUPPORTED.

A completed upload is handed to ``on_mission`` (which may reject it with a
MAV_MISSION_RESULT), so the autopilot sees only whole, accepted missions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Callable

from companion.protocol import MissionAck, MissionCount, MissionItem, MissionItemInt, MissionRequest, MissionRequestInt
from companion.protocol import constants as C
from companion.protocol.fields import GLOBAL_FRAMES
from companion.protocol.records import record_fields

RETRY_S = 1.0
MAX_RETRIES = 5
MAX_ITEMS = 700


@dataclass
class _Upload:
    peer: Any
    system_id: int
    component_id: int
    count: int
    items: list
    last_s: float
    retries: int = 0


class MissionServer:
    """Mission storage and the vehicle's half of the mission protocol.

    Parameters
    ----------
    home_item:
        A callable returning the current home as a MISSION_ITEM_INT (seq 0), which
        replaces whatever a client uploads as item 0 (ArduPilot); ``None``: the
        mission has no home item (PX4).
    on_mission:
        Called with the full item list of a finished upload; returns
        ``MAV_MISSION_ACCEPTED`` or an error result.
    """

    def __init__(self, home_item: Callable[[], MissionItemInt] | None,
                 on_mission: Callable[[list[MissionItemInt]], int]):
        self.home_item = home_item
        self.on_mission = on_mission
        self.items: list[MissionItemInt] = self._empty()
        self.upload: _Upload | None = None
        self.ignored = 0  # protocol messages out of place

    # each handler returns [(record, peer)]

    def handle_count(self, msg: MissionCount, peer, sysid: int, compid: int, now_s: float):
        if msg.mission_type != C.MAV_MISSION_TYPE_MISSION:
            result = C.MAV_MISSION_ACCEPTED if msg.count == 0 else C.MAV_MISSION_UNSUPPORTED
            return [(self._ack(sysid, compid, result, msg.mission_type), peer)]
        if self.upload is not None and self.upload.peer != peer and now_s - self.upload.last_s < RETRY_S * MAX_RETRIES:
            return [(self._ack(sysid, compid, C.MAV_MISSION_DENIED), peer)]
        if msg.count > MAX_ITEMS:
            return [(self._ack(sysid, compid, C.MAV_MISSION_NO_SPACE), peer)]
        if msg.count == 0:
            self.upload = None
            result = self.on_mission(self._empty())
            if result == C.MAV_MISSION_ACCEPTED:
                self.items = self._empty()
            return [(self._ack(sysid, compid, result), peer)]
        self.upload = _Upload(peer, sysid, compid, msg.count, [], now_s)
        return [(self._request(self.upload), peer)]

    def handle_item(self, msg: MissionItemInt | MissionItem, peer, sysid: int, compid: int, now_s: float):
        up = self.upload
        if up is None or up.peer != peer or msg.mission_type != C.MAV_MISSION_TYPE_MISSION:
            self.ignored += 1
            return []
        if msg.seq != len(up.items):
            self.ignored += 1  # a duplicate or one from the future: ask again for the one we want
            up.last_s = now_s
            return [(self._request(up), peer)]
        item = msg if isinstance(msg, MissionItemInt) else _as(MissionItemInt, msg)
        problem = self._check(item)
        if problem is not None:
            self.upload = None
            return [(self._ack(sysid, compid, problem), peer)]
        up.items.append(replace(item, target_system=0, target_component=0, current=0))
        up.last_s, up.retries = now_s, 0
        if len(up.items) < up.count:
            return [(self._request(up), peer)]
        self.upload = None
        items = [self.home_item()] + up.items[1:] if self.home_item else list(up.items)
        result = self.on_mission(items)
        if result == C.MAV_MISSION_ACCEPTED:
            self.items = items
        return [(self._ack(sysid, compid, result), peer)]

    def _check(self, item: MissionItemInt) -> int | None:
        if item.seq == 0 and self.home_item is not None:
            return None  # home: replaced by ours
        if item.frame in GLOBAL_FRAMES:
            if not (math.isfinite(item.x) and -90.0 <= item.x <= 90.0):
                return C.MAV_MISSION_INVALID_PARAM5_X
            if not (math.isfinite(item.y) and -180.0 <= item.y <= 180.0):
                return C.MAV_MISSION_INVALID_PARAM6_Y
            if not math.isfinite(item.z):
                return C.MAV_MISSION_INVALID_PARAM7
            return None
        if item.frame in (C.MAV_FRAME_MISSION, C.MAV_FRAME_LOCAL_NED):
            return None
        return C.MAV_MISSION_UNSUPPORTED_FRAME

    def handle_request_list(self, mission_type: int, peer, sysid: int, compid: int):
        count = len(self.items) if mission_type == C.MAV_MISSION_TYPE_MISSION else 0
        return [(MissionCount(target_system=sysid, target_component=compid, count=count, mission_type=mission_type), peer)]

    def handle_request(self, msg: MissionRequestInt | MissionRequest, peer, sysid: int, compid: int):
        if msg.mission_type != C.MAV_MISSION_TYPE_MISSION or not 0 <= msg.seq < len(self.items):
            return [(self._ack(sysid, compid, C.MAV_MISSION_INVALID_SEQUENCE, msg.mission_type), peer)]
        item = self.home_item() if msg.seq == 0 and self.home_item else self.items[msg.seq]
        item = replace(item, target_system=sysid, target_component=compid, seq=msg.seq)
        if isinstance(msg, MissionRequest):
            return [(_as(MissionItem, item), peer)]
        return [(item, peer)]

    def handle_clear(self, mission_type: int, peer, sysid: int, compid: int):
        if mission_type in (C.MAV_MISSION_TYPE_MISSION, C.MAV_MISSION_TYPE_ALL):
            result = self.on_mission(self._empty())
            if result == C.MAV_MISSION_ACCEPTED:
                self.items = self._empty()
                self.upload = None
            return [(self._ack(sysid, compid, result, mission_type), peer)]
        return [(self._ack(sysid, compid, C.MAV_MISSION_ACCEPTED, mission_type), peer)]

    def _empty(self) -> list[MissionItemInt]:
        """The list of a cleared mission: just home, or nothing."""
        return [self.home_item()] if self.home_item is not None else []

    def tick(self, now_s: float):
        """Repeat an unanswered request, or give the transfer up."""
        up = self.upload
        if up is None or now_s - up.last_s < RETRY_S:
            return []
        up.retries += 1
        up.last_s = now_s
        if up.retries > MAX_RETRIES:
            self.upload = None
            return [(self._ack(up.system_id, up.component_id, C.MAV_MISSION_OPERATION_CANCELLED), up.peer)]
        return [(self._request(up), up.peer)]

    @staticmethod
    def _request(up: _Upload) -> MissionRequestInt:
        return MissionRequestInt(target_system=up.system_id, target_component=up.component_id, seq=len(up.items), mission_type=C.MAV_MISSION_TYPE_MISSION)

    @staticmethod
    def _ack(sysid: int, compid: int, result: int, mission_type: int = 0) -> MissionAck:
        return MissionAck(target_system=sysid, target_component=compid, type=result, mission_type=mission_type)


def _as(cls, item):
    """MISSION_ITEM and MISSION_ITEM_INT carry the same fields (the records keep x/y in degrees either way)."""
    return cls(**{name: getattr(item, name) for name in record_fields(cls)})

"""The autopilot's mission as the session reads it. Pure.

* :class:`MissionDownload`: one reading (MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT ...
  -> MISSION_ACK), each step sent again after a timeout until out of tries.
* :func:`mission_key`: items as comparable values, to tell a changed mission from one read again.
* :func:`protects_a_mission`: whether the mission holds a waypoint to fly.
* :func:`route_items`: the items with positions, in the local frame, and the DO_JUMPs, for guidance.

Which item is the first to fly (ArduPilot's item 0 is home, PX4's is not) comes from the autopilot's
description (:mod:`companion.protocol.autopilots`), passed in.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from companion.core import frames
from companion.daemon.guidance_route import NAV_WITH_POSITION, RouteItem
from companion.protocol import MissionAck, MissionCount, MissionItemInt, MissionRequestInt, MissionRequestList
from companion.protocol import constants as C

GLOBAL_ALT_FRAMES = frozenset({C.MAV_FRAME_GLOBAL, C.MAV_FRAME_GLOBAL_INT})
RELATIVE_ALT_FRAMES = frozenset({C.MAV_FRAME_GLOBAL_RELATIVE_ALT, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                 C.MAV_FRAME_GLOBAL_TERRAIN_ALT, C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})


@dataclass(kw_only=True)
class MissionDownload:
    """One reading of the mission from the autopilot ``target`` (system, component): the count once it
    came, the items received by seq, when the last step went (wall time) and how often it was repeated."""

    target: tuple[int, int]
    count: int | None = None
    items: dict = field(default_factory=dict)
    started_wall: float = 0.0
    last_wall: float = -math.inf
    tries: int = 0

    def next_missing(self) -> int | None:
        """The lowest seq not received yet."""
        return next((s for s in range(self.count) if s not in self.items), None)

    def receive(self, rec: MissionCount | MissionItemInt, wall_s: float) -> tuple[list, bool]:
        """MISSION_COUNT or MISSION_ITEM_INT: the next request to send, and whether the mission is complete
        (then :meth:`complete` and :meth:`ack`). Another mission type, or an item out of place, is ignored."""
        if isinstance(rec, MissionCount):
            if rec.mission_type != C.MAV_MISSION_TYPE_MISSION:
                return [], False
            self.count, self.items, self.last_wall, self.tries = rec.count, {}, wall_s, 0
            if rec.count == 0:
                return [], True
            return [self._request_item(0)], False
        if self.count is None or rec.mission_type != C.MAV_MISSION_TYPE_MISSION or not 0 <= rec.seq < self.count:
            return [], False
        self.items[rec.seq] = rec
        self.last_wall, self.tries = wall_s, 0
        nxt = self.next_missing()
        if nxt is None:
            return [], True
        return [self._request_item(nxt)], False

    def repeat(self, wall_s: float, timeout_s: float, retries: int) -> tuple[list, bool]:
        """The step to send again once ``timeout_s`` has passed without an answer, and whether the reading
        has failed (out of ``retries``)."""
        if wall_s - self.last_wall < timeout_s:
            return [], False
        self.tries += 1
        self.last_wall = wall_s
        if self.tries > retries:
            return [], True
        if self.count is None:
            sys, comp = self.target
            return [MissionRequestList(target_system=sys, target_component=comp,
                                       mission_type=C.MAV_MISSION_TYPE_MISSION)], False
        return [self._request_item(self.next_missing() or 0)], False

    def complete(self) -> list[MissionItemInt]:
        """The items, in seq order."""
        return [self.items[s] for s in range(self.count or 0)]

    def ack(self) -> MissionAck:
        sys, comp = self.target
        return MissionAck(target_system=sys, target_component=comp, type=C.MAV_MISSION_ACCEPTED,
                          mission_type=C.MAV_MISSION_TYPE_MISSION)

    def _request_item(self, seq: int) -> MissionRequestInt:
        sys, comp = self.target
        return MissionRequestInt(target_system=sys, target_component=comp, seq=seq,
                                 mission_type=C.MAV_MISSION_TYPE_MISSION)


def mission_key(items: list[MissionItemInt]) -> list[tuple]:
    """Mission items as comparable values: a NaN parameter (a yaw left to the autopilot, as QGroundControl
    writes it) equals itself, so an unchanged mission read again is not news."""
    return [tuple(None if isinstance(v, float) and math.isnan(v) else v for v in dataclasses.astuple(it))
            for it in items]


def protects_a_mission(items: list[MissionItemInt] | None, first_item_seq: int) -> bool:
    """Whether the mission read holds a waypoint to fly (ArduPilot's item 0, home, is none)."""
    return any(it.seq >= first_item_seq and it.command in NAV_WITH_POSITION and not (it.x == 0 and it.y == 0)
               for it in items or ())


def route_items(mission_items: list[MissionItemInt], origin: frames.Origin, home_alt_amsl_m: float | None,
                home_is_item_0: bool) -> tuple[list[RouteItem], dict[int, int]]:
    """The items guidance flies (those with a position, in the local frame of ``origin``; item 0 too when it
    is home) and the DO_JUMPs that jump (the DO_JUMP's seq -> the seq it jumps to). A relative altitude
    is above home: ``home_alt_amsl_m`` (HOME_POSITION), else item 0 when it is home in a global frame,
    else the origin's."""
    items = []
    # DO_JUMP param1: the seq to jump to, param2: how many times (-1: for ever, 0: never)
    jumps = {it.seq: int(it.param1) for it in mission_items
             if it.command == C.MAV_CMD_DO_JUMP and int(it.param2) != 0}
    home_alt = home_alt_amsl_m
    if home_alt is None and home_is_item_0 and mission_items and mission_items[0].frame in GLOBAL_ALT_FRAMES:
        home_alt = mission_items[0].z
    for it in mission_items:
        has_pos = (it.seq == 0 and home_is_item_0) or it.command in NAV_WITH_POSITION
        if not has_pos or it.frame not in GLOBAL_ALT_FRAMES | RELATIVE_ALT_FRAMES or (it.x == 0 and it.y == 0):
            continue
        if it.frame in GLOBAL_ALT_FRAMES:
            alt_amsl = it.z
        else:
            alt_amsl = it.z + (home_alt if home_alt is not None else origin.alt_m)
        n, e, a = frames.geodetic_to_local(math.radians(it.x), math.radians(it.y), alt_amsl, origin)
        items.append(RouteItem(seq=it.seq, north_m=float(n), east_m=float(e), alt_m=float(a)))
    return items, jumps

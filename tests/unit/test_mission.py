"""The mission as the session reads it, alone: the download's steps, comparing missions, the route items."""

from __future__ import annotations

import math

import pytest

from companion.core import frames
from companion.daemon.mission import MissionDownload, mission_key, protects_a_mission, route_items
from companion.protocol import MissionCount, MissionItemInt, MissionRequestInt, MissionRequestList
from companion.protocol import constants as C

ORIGIN = frames.Origin.from_degrees(52.0, 4.0, 10.0)


def item(seq, **kw):
    kw.setdefault("x", 52.0 + 0.01 * seq)
    kw.setdefault("y", 4.0)
    kw.setdefault("frame", C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    return MissionItemInt(seq=seq, **kw)


def test_a_download_asks_item_by_item_and_completes_with_an_ack():
    d = MissionDownload(target=(1, 1))
    out, done = d.receive(MissionCount(count=2), 1.0)
    assert not done and out == [MissionRequestInt(target_system=1, target_component=1, seq=0,
                                                  mission_type=C.MAV_MISSION_TYPE_MISSION)]
    assert d.receive(item(5), 1.1) == ([], False)  # out of place
    out, done = d.receive(item(0), 1.2)
    assert not done and out[0].seq == 1
    out, done = d.receive(item(1), 1.3)
    assert done and out == [] and [i.seq for i in d.complete()] == [0, 1]
    assert d.ack().type == C.MAV_MISSION_ACCEPTED and d.ack().target_system == 1


def test_an_empty_mission_is_complete_at_once_and_other_types_are_ignored():
    d = MissionDownload(target=(1, 1))
    assert d.receive(MissionCount(count=3, mission_type=C.MAV_MISSION_TYPE_FENCE), 0.0) == ([], False)
    assert d.receive(MissionCount(count=0), 0.0) == ([], True)
    assert d.complete() == []


def test_a_silent_step_is_repeated_after_the_timeout_until_out_of_tries():
    d = MissionDownload(target=(1, 1), last_wall=0.0)
    assert d.repeat(1.0, 1.5, 2) == ([], False)
    out, failed = d.repeat(1.5, 1.5, 2)
    assert not failed and isinstance(out[0], MissionRequestList)
    d.receive(MissionCount(count=2), 2.0)
    d.receive(item(0), 2.1)
    out, failed = d.repeat(4.0, 1.5, 2)
    assert not failed and out[0].seq == 1  # the first item still missing
    assert d.repeat(6.0, 1.5, 2)[1] is False
    assert d.repeat(8.0, 1.5, 2) == ([], True)


def test_missions_compare_by_value_with_nan_equal_to_itself():
    a = [item(0), item(1, param4=math.nan)]
    b = [item(0), item(1, param4=math.nan)]
    assert mission_key(a) == mission_key(b)
    assert mission_key(a) != mission_key([item(0), item(1, param4=1.0)])


def test_a_mission_is_protected_only_with_a_waypoint_to_fly():
    home = item(0)
    assert not protects_a_mission([home], first_item_seq=1)  # ArduPilot: item 0 is home
    assert protects_a_mission([home], first_item_seq=0)  # PX4: item 0 is flown
    assert not protects_a_mission([home, item(1, x=0.0, y=0.0)], first_item_seq=1)
    assert not protects_a_mission(None, first_item_seq=1)


def test_route_items_are_local_with_relative_altitudes_above_home_and_jumps_that_jump():
    mission = [item(0, frame=C.MAV_FRAME_GLOBAL, z=50.0, x=52.0), item(1, z=100.0),
               item(2, command=C.MAV_CMD_DO_JUMP, param1=1.0, param2=-1.0, x=0.0, y=0.0),
               item(3, command=C.MAV_CMD_DO_JUMP, param1=1.0, param2=0.0, x=0.0, y=0.0)]
    items, jumps = route_items(mission, ORIGIN, None, home_is_item_0=True)
    assert [i.seq for i in items] == [0, 1] and jumps == {2: 1}
    assert items[1].alt_m == pytest.approx(50.0 + 100.0 - 10.0, abs=0.01)  # above home (item 0), local frame
    assert items[1].north_m == pytest.approx(1113.0, rel=0.01)
    items, _ = route_items(mission, ORIGIN, 30.0, home_is_item_0=True)
    assert items[1].alt_m == pytest.approx(30.0 + 100.0 - 10.0, abs=0.01)  # HOME_POSITION's altitude first
    items, _ = route_items(mission, ORIGIN, None, home_is_item_0=False)
    assert [i.seq for i in items] == [0, 1]  # PX4: item 0 is a waypoint like any
    assert items[1].alt_m == pytest.approx(100.0, abs=0.01)  # above the origin: no home known

"""The route guidance judges, alone: the items ahead through a DO_JUMP, the leg, the heading judged."""

from __future__ import annotations

import math

import pytest

from companion.daemon.guidance_route import OwnshipFix, RouteItem, ahead, build_leg, route_target

MISSION = [RouteItem(seq=0, north_m=0.0, east_m=0.0, alt_m=0.0),
           RouteItem(seq=1, north_m=3000.0, east_m=0.0, alt_m=120.0),
           RouteItem(seq=2, north_m=3000.0, east_m=2000.0, alt_m=120.0),
           RouteItem(seq=3, north_m=0.0, east_m=2000.0, alt_m=120.0)]


def fix(north, east, course_rad=0.0):
    return OwnshipFix(t_s=0.0, north_m=north, east_m=east, alt_m=120.0, velocity_north_m_s=20.0 * math.cos(course_rad),
                      velocity_east_m_s=20.0 * math.sin(course_rad), climb_m_s=0.0, heading_rad=course_rad)


def test_ahead_goes_round_a_do_jump_once_and_skips_home():
    assert [i.seq for i in ahead(MISSION, {}, 0, first_item_seq=1)] == [1, 2, 3]
    assert [i.seq for i in ahead(MISSION, {4: 1}, 3, first_item_seq=1)] == [3, 1, 2, 3]
    assert [i.seq for i in ahead(MISSION, {}, 0, first_item_seq=0)] == [0, 1, 2, 3]


def test_a_leg_starts_at_the_item_before_or_at_the_vehicle():
    kw = dict(first_item_seq=1, route_mode="leg", lookahead_m=400.0)
    leg = build_leg(MISSION, {}, 2, fix(1500.0, 100.0), from_vehicle=False, **kw)
    assert leg.seqs == [2, 3] and leg.seq == 2 and leg.alts_m == [120.0, 120.0]
    assert leg.routes.waypoints_ne_m[0, 0] == pytest.approx([3000.0, 2000.0])
    target = route_target(leg, fix(3000.0, 1000.0, math.pi / 2), 100.0, on_route=True)
    assert target.desired_heading_rad == pytest.approx(math.pi / 2, abs=0.05)  # along the leg, east
    leg = build_leg(MISSION, {}, 2, fix(1500.0, 100.0), from_vehicle=True, **kw)
    assert route_target(leg, fix(1500.0, 100.0), 100.0, on_route=False).desired_heading_rad == pytest.approx(
        math.atan2(1900.0, 1500.0), abs=0.05)  # straight from here to item 2
    assert build_leg(MISSION, {}, 9, fix(0.0, 0.0), from_vehicle=False, **kw) is None


def test_a_waypoint_passed_moves_the_leg_on():
    leg = build_leg(MISSION, {}, 1, fix(0.0, 0.0), first_item_seq=1, from_vehicle=False, route_mode="leg",
                    lookahead_m=400.0)
    route_target(leg, fix(3010.0, 0.0), 100.0, on_route=True)
    assert leg.seq == 2

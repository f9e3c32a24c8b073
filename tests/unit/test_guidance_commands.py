"""The records guidance sends, built alone from plain numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.resolvers import Traffic
from companion.daemon import guidance_commands as commands
from companion.daemon.guidance_route import OwnshipFix
from companion.daemon.traffic import TrafficSnapshot
from companion.protocol import constants as C
from companion.protocol.commands import ALTITUDE_ONLY


def test_a_velocity_target_flies_the_heading_at_the_speed_with_the_climb_and_yaw():
    t = commands.velocity_target(12.3456, math.radians(90.0), 10.0, 2.0, 1, 1)
    assert t.type_mask == commands.VELOCITY_YAW_MASK and t.time_boot_ms == 12345
    assert (t.velocity_north_m_s, t.velocity_east_m_s, t.velocity_down_m_s) == pytest.approx((0.0, 10.0, -2.0))
    assert t.yaw_rad == pytest.approx(math.pi / 2)


def test_the_climb_is_proportional_and_limited():
    assert commands.climb_rate(110.0, 100.0, 3.0) == 3.0
    assert commands.climb_rate(102.0, 100.0, 3.0) == pytest.approx(1.0)
    assert commands.climb_rate(0.0, 100.0, 3.0) == -3.0


def test_change_heading_is_a_course_in_degrees_and_reposition_a_point():
    c = commands.change_heading(-math.pi / 2, 5.2, 1, 1)
    assert c.command == C.MAV_CMD_GUIDED_CHANGE_HEADING and c.param2 == pytest.approx(270.0) and c.param3 == 5.2
    r = commands.reposition(52.1, 4.2, 150.0, 1, 1)
    assert r.command == C.MAV_CMD_DO_REPOSITION and (r.x, r.y, r.z) == (52.1, 4.2, 150.0)
    assert r.param2 == C.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE and math.isnan(r.param4)
    a = commands.altitude_target(1.0, 150.0, 1, 1)
    assert a.type_mask == ALTITUDE_ONLY and a.alt_m == 150.0


def test_collision_gives_the_closest_approach_on_straight_lines():
    traffic = Traffic(np.array([[1000.0, 100.0]]), np.array([150.0]), np.array([[-20.0, 0.0]]), np.zeros(1))
    snap = TrafficSnapshot(t_s=0.0, traffic=traffic, keys=(("adsb", 7),), labels=("000007",), age_s=np.zeros(1))
    fix = OwnshipFix(t_s=0.0, north_m=0.0, east_m=0.0, alt_m=100.0, velocity_north_m_s=30.0, velocity_east_m_s=0.0,
                     climb_m_s=0.0, heading_rad=0.0)
    c = commands.collision(("adsb", 7), snap, fix)
    assert c.src == C.MAV_COLLISION_SRC_ADSB and c.id == 7 and c.threat_level == C.MAV_COLLISION_THREAT_LEVEL_HIGH
    assert c.time_to_minimum_delta_s == pytest.approx(20.0) and c.horizontal_minimum_delta_m == pytest.approx(100.0)
    assert c.altitude_minimum_delta_m == pytest.approx(50.0)
    over = commands.collision(("mavlink", 3), snap, fix, over=True)  # not in the snapshot: zeros
    assert over.src == C.MAV_COLLISION_SRC_MAVLINK_GPS_GLOBAL_INT and over.time_to_minimum_delta_s == 0.0
    assert over.threat_level == C.MAV_COLLISION_THREAT_LEVEL_NONE and over.action == C.MAV_COLLISION_ACTION_NONE

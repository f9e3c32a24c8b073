"""What a real autopilot showed: the leg flown after a waypoint switch, hand-overs we were party to
(ArduPilot's AVOID_ADSB giving GUIDED back, PX4's offboard-loss Hold after our silence), a stand-down
left in GUIDED, and the exit hand-back that must keep a copter's altitude without a pilot."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.core.geometry import wrap_angle
from companion.core.resolvers import Decision
from companion.daemon.guidance import Guidance, GuidanceConfig, OwnshipFix, Phase, RouteItem
from companion.protocol import CommandLong, MissionSetCurrent, SetPositionTargetGlobalInt, ardupilot, px4
from companion.protocol import constants as C
from companion.protocol.autopilots import family
from tests.unit.guidance_helpers import (
    HOLD,
    MISSION,
    OFFBOARD,
    ORIGIN,
    ScriptedResolver,
    make,
    make_px4,
    of,
    run,
    set_modes,
    snapshot,
)

ROUTE_OFFSET_RAD = math.radians(10.0)


class RouteFollowingResolver(ScriptedResolver):
    """Avoids by turning 10 deg off the route heading it is given: its first command shows which leg was judged."""

    def decide(self, own, traffic, route, state):
        heading = float(route.desired_heading_rad)
        if self.avoiding:
            return Decision(heading + ROUTE_OFFSET_RAD, True, 0), state
        return Decision(heading, False, -1), state


def straight_copter():
    """A copter flying north: home -> wp1 1000 m north -> wp2 1000 m further (a waypoint on a straight line)."""
    cfg = GuidanceConfig(vehicle="copter", speed_m_s=15.0, turn_rate_rad_s=0.2)
    resolver = RouteFollowingResolver()
    g = Guidance(cfg, resolver, ORIGIN)
    g.set_mission([RouteItem(seq=0, north_m=0.0, east_m=0.0, alt_m=0.0), RouteItem(seq=1, north_m=1000.0, east_m=0.0, alt_m=120.0), RouteItem(seq=2, north_m=2000.0, east_m=0.0, alt_m=120.0)])
    g.on_mission_current(1, C.MISSION_STATE_ACTIVE)
    modes = ardupilot.mode_table("copter")
    g.on_heartbeat(modes["AUTO"], True, 0.0)
    return g, resolver, modes


def corner_copter():
    """home -> wp1 1000 m north -> wp2 1000 m east of wp1."""
    g, resolver, modes = straight_copter()
    g.set_mission([RouteItem(seq=0, north_m=0.0, east_m=0.0, alt_m=0.0), RouteItem(seq=1, north_m=1000.0, east_m=0.0, alt_m=120.0), RouteItem(seq=2, north_m=1000.0, east_m=1000.0, alt_m=120.0)])
    return g, resolver, modes


def copter_fix(t, north, east, vn, ve):
    return OwnshipFix(t_s=t, north_m=north, east_m=east, alt_m=120.0, velocity_north_m_s=vn, velocity_east_m_s=ve, climb_m_s=0.0, heading_rad=math.atan2(ve, vn))


def first_velocity_heading(out) -> float:
    sp = of(out, SetPositionTargetGlobalInt)[0]
    return math.atan2(sp.velocity_east_m_s, sp.velocity_north_m_s)


def test_a_conflict_just_after_a_waypoint_switch_is_steered_along_the_next_leg_not_back():
    """Beside ArduCopter: MISSION_CURRENT (1 Hz) still named the waypoint just passed when the intruder was
    first seen, and the first velocity command pointed back at it (265 deg against a route of 85)."""
    g, resolver, _ = straight_copter()
    t = 0.0
    for north in np.arange(900.0, 1050.0, 7.5):  # through wp1 at 15 m/s; MISSION_CURRENT still says 1
        g.decide(copter_fix(t, north, 0.0, 15.0, 0.0), snapshot(t))
        t += 0.5
    resolver.avoiding = True
    heading = first_velocity_heading(g.decide(copter_fix(t, 1050.0, 0.0, 15.0, 0.0), snapshot(t)))
    assert abs(float(wrap_angle(heading - ROUTE_OFFSET_RAD))) < math.radians(5.0), math.degrees(heading)


def test_mission_item_reached_moves_the_leg_on_before_mission_current():
    g, resolver, _ = corner_copter()
    g.decide(copter_fix(0.0, 940.0, 0.0, 10.0, 0.0), snapshot(0.0))  # 60 m short: not passed by position
    g.on_item_reached(1)
    resolver.avoiding = True
    heading = first_velocity_heading(g.decide(copter_fix(0.1, 941.0, 0.0, 10.0, 0.0), snapshot(0.1)))
    bearing_to_wp2 = math.atan2(1000.0, 59.0)
    assert abs(float(wrap_angle(heading - bearing_to_wp2 - ROUTE_OFFSET_RAD))) < math.radians(15.0)


def taken_by_autopilot_avoidance():
    """Avoiding in GUIDED, then ArduPilot's AVOID_ADSB takes the vehicle (AVD_F_ACTION >= 2)."""
    g, resolver, modes = make("copter")
    resolver.avoiding = True
    run(g, 0.0, 1.0)
    g.on_heartbeat(modes["GUIDED"], True, 1.0)
    run(g, 1.0, 2.0)
    g.on_heartbeat(modes["AVOID_ADSB"], True, 2.0)
    assert g.phase == Phase.STOOD_DOWN
    assert [r for r in run(g, 2.0, 5.0) if isinstance(r, (CommandLong, SetPositionTargetGlobalInt))] == []
    return g, resolver, modes


def test_guided_given_back_by_ardupilots_avoidance_is_taken_up_and_handed_back_to_the_mission():
    g, resolver, modes = taken_by_autopilot_avoidance()
    resolver.avoiding = False
    g.on_heartbeat(modes["GUIDED"], True, 5.0)  # AVD_F_RCVRY = 1: back to the mode it took it from
    out = run(g, 5.0, 5.1)
    assert [r.param2 for r in of(out, CommandLong, C.MAV_CMD_DO_SET_MODE)] == [modes["AUTO"]]
    assert [r.seq for r in of(out, MissionSetCurrent)] == [1]
    assert g.phase == Phase.REJOIN
    g.on_heartbeat(modes["AUTO"], True, 5.5)
    assert g.phase == Phase.STOOD_DOWN and (g.guided_entries, g.auto_returns) == (1, 1)  # ArduPilot's conflict
    run(g, 5.5, 8.0)
    assert g.phase == Phase.MONITOR  # clear for clear_hold_s in AUTO: watching again
    assert [e["after"] for e in g.events if e["event"] == "take_up"] == ["autopilot_avoidance"]


def test_guided_given_back_in_a_conflict_goes_back_to_the_mission_without_fighting_ardupilots_avoidance():
    g, resolver, modes = taken_by_autopilot_avoidance()  # the resolver still sees the conflict
    g.on_heartbeat(modes["GUIDED"], True, 5.0)
    out = run(g, 5.0, 5.1)
    assert [r.param2 for r in of(out, CommandLong, C.MAV_CMD_DO_SET_MODE)] == [modes["AUTO"]]
    assert not of(out, SetPositionTargetGlobalInt) and g.guided_entries == 1
    g.on_heartbeat(modes["AUTO"], True, 5.5)
    assert g.phase == Phase.STOOD_DOWN and g.auto_returns == 1
    # the conflict is ArduPilot's now: not taken again from AUTO while it lasts (that was the flapping)
    assert not of(run(g, 5.5, 15.0), CommandLong, C.MAV_CMD_DO_SET_MODE) and g.guided_entries == 1


def test_a_pilot_choosing_guided_after_another_mode_is_left_alone():
    g, resolver, modes = taken_by_autopilot_avoidance()
    g.on_heartbeat(modes["LOITER"], True, 5.0)  # the pilot's
    g.on_heartbeat(modes["GUIDED"], True, 6.0)  # the pilot's too ("fly to here")
    assert [r for r in run(g, 6.0, 9.0) if isinstance(r, (CommandLong, SetPositionTargetGlobalInt))] == []
    assert g.phase == Phase.STOOD_DOWN


def px4_in_offboard():
    """A PX4 copter the daemon steers in OFFBOARD from t = 1 s to 2 s."""
    g, resolver = make_px4("copter")
    resolver.avoiding = True
    run(g, 0.0, 1.0)
    g.on_heartbeat(OFFBOARD, True, 1.0)
    run(g, 1.0, 2.0)
    return g, resolver


def px4_offboard_then_silent():
    g, resolver = px4_in_offboard()
    g.link_lost(2.0)  # the daemon stalled (or the link went): no setpoints, PX4 holds after COM_OF_LOSS_T
    g.stale()
    out = g.on_heartbeat(HOLD, True, 8.0)
    assert g.phase == Phase.STOOD_DOWN and "taking it up again" in out[0].text
    g.on_mission_current(0, C.MISSION_STATE_ACTIVE)
    return g, resolver


def test_px4_hold_after_our_silence_is_handed_back_to_the_mission_when_clear():
    g, resolver = px4_offboard_then_silent()
    resolver.avoiding = False
    out = run(g, 8.0, 8.1)
    assert set_modes(out) == ["MISSION"] and g.phase == Phase.REJOIN
    g.on_heartbeat(MISSION, True, 8.5)
    assert g.phase == Phase.MONITOR


def test_px4_hold_heartbeats_while_the_mission_is_on_its_way_are_not_a_pilot_s_hold():
    """Handing back from PX4's Hold after our silence: heartbeats still showing that Hold (queued before the
    switch, or before PX4 acted on it) are our switch on its way, not a pilot choosing Hold (the SITL loop
    stood down here beside a stale Hold and left the vehicle in it, one run in five); another mode is."""
    g, resolver = px4_offboard_then_silent()
    resolver.avoiding = False
    assert set_modes(run(g, 8.0, 8.1)) == ["MISSION"] and g.phase == Phase.REJOIN
    g.on_heartbeat(HOLD, True, 8.2)
    assert g.phase == Phase.REJOIN
    g.on_heartbeat(MISSION, True, 8.5)
    assert g.phase == Phase.MONITOR and g.auto_returns == 1
    g, resolver = px4_offboard_then_silent()
    resolver.avoiding = False
    run(g, 8.0, 8.1)
    g.on_heartbeat(px4.custom_mode(px4.MAIN_MODE_AUTO, px4.SUB_MODE_AUTO_RTL), True, 8.2)  # someone's RTL
    assert g.phase == Phase.STOOD_DOWN


def test_px4_hold_after_our_silence_in_a_conflict_is_steered_again():
    g, resolver = px4_offboard_then_silent()
    out = run(g, 8.0, 8.1)
    assert set_modes(out) == ["OFFBOARD"] and of(out, SetPositionTargetGlobalInt) and g.phase == Phase.AVOID


def test_px4_hold_chosen_while_we_steer_is_the_pilots():
    g, resolver = px4_in_offboard()
    g.on_heartbeat(HOLD, True, 2.0)  # no silence of ours: someone chose Hold
    assert g.phase == Phase.STOOD_DOWN
    assert [r for r in run(g, 2.0, 6.0) if isinstance(r, (CommandLong, SetPositionTargetGlobalInt))] == []


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_stand_down_in_our_guided_asks_for_hold(autopilot):
    if autopilot == "px4":
        g, resolver = make_px4("copter")
        guided, hold = OFFBOARD, HOLD
    else:
        g, resolver, modes = make("copter")
        guided, hold = modes["GUIDED"], modes["BRAKE"]
    resolver.avoiding = True
    run(g, 0.0, 1.0)
    g.on_heartbeat(guided, True, 1.0)
    resolver.avoiding = False
    out = []
    t = 1.0
    while g.phase != Phase.STOOD_DOWN and t < 30.0:  # AUTO asked for, never taken: retries, then stands down
        out = run(g, t, t + 0.5)
        t += 0.5
    assert g.phase == Phase.STOOD_DOWN
    asked = [r for r in of(out, CommandLong, C.MAV_CMD_DO_SET_MODE)]
    assert asked and (asked[-1].param2, asked[-1].param3) == _mode_params(autopilot, hold)


def _mode_params(autopilot, custom_mode):
    return family(autopilot)("copter").set_mode_params(custom_mode)[1:]


@pytest.mark.parametrize("on_exit, mode", [("hold", "BRAKE"), ("loiter", "LOITER"), ("mission", "AUTO")])
def test_a_copters_exit_hand_back_keeps_its_altitude_unless_loiter_is_asked_for(on_exit, mode):
    g, resolver, modes = make("copter")
    g.config = dataclasses.replace(g.config, on_exit=on_exit)
    resolver.avoiding = True
    run(g, 0.0, 1.0)
    g.on_heartbeat(modes["GUIDED"], True, 1.0)
    out, asked = g.hand_back(1.0)
    assert asked == modes[mode]
    assert [r.param2 for r in of(out, CommandLong, C.MAV_CMD_DO_SET_MODE)] == [modes[mode]]

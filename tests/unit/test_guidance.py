"""The guidance state machine alone: records in, records out, time passed in (no resolver geometry)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.core import frames
from companion.daemon.guidance import GuidanceConfig, OwnshipFix, Phase, RouteItem
from companion.daemon.guidance_commands import VELOCITY_YAW_MASK
from companion.protocol import (
    Collision,
    CommandInt,
    CommandLong,
    MissionSetCurrent,
    SetPositionTargetGlobalInt,
    StatusText,
    ardupilot,
)
from companion.protocol import constants as C
from tests.unit.guidance_helpers import ORIGIN, ScriptedResolver, fix, make, of, run, snapshot


def test_monitor_sends_nothing_without_a_conflict():
    g, resolver, modes = make()
    assert run(g, 0.0, 5.0) == []
    assert g.phase == Phase.MONITOR


def test_conflict_enters_guided_once_and_commands_at_4_hz():
    g, resolver, modes = make()
    resolver.avoiding, resolver.heading_rad = True, math.radians(40.0)
    out = run(g, 0.0, 0.1)
    assert [r.param2 for r in of(out, CommandLong, C.MAV_CMD_DO_SET_MODE)] == [modes["GUIDED"]]
    assert of(out, StatusText) and of(out, Collision)[0].threat_level == 2
    g.on_heartbeat(modes["GUIDED"], True, 0.5)
    stamped = run(g, 0.1, 5.1, stamped=True)
    out = [r for _, r in stamped]
    times = [t for t, r in stamped if isinstance(r, CommandInt) and r.command == C.MAV_CMD_GUIDED_CHANGE_HEADING]
    assert max(np.diff(times)) <= 0.5 + 1e-9  # >= 2 Hz
    heading = of(out, CommandInt, C.MAV_CMD_GUIDED_CHANGE_HEADING)
    assert heading[0].param2 == pytest.approx(40.0) and heading[0].param3 == pytest.approx(20.0 * math.radians(15.0))
    assert not of(out, CommandLong, C.MAV_CMD_DO_SET_MODE)


def test_clear_for_the_hold_time_rejoins_at_the_leg_flown_then_monitors():
    g, resolver, modes = make()
    resolver.avoiding = True
    run(g, 0.0, 1.0)
    g.on_heartbeat(modes["GUIDED"], True, 1.0)
    resolver.avoiding = False
    out = run(g, 1.0, 2.5)
    assert not of(out, MissionSetCurrent)  # still inside clear_hold_s
    out = run(g, 2.5, 3.5)
    assert [r.seq for r in of(out, MissionSetCurrent)] == [1]
    assert [r.param2 for r in of(out, CommandLong, C.MAV_CMD_DO_SET_MODE)] == [modes["AUTO"]]
    assert g.phase == Phase.REJOIN
    assert of(out, Collision)[-1].threat_level == 0
    g.on_heartbeat(modes["AUTO"], True, 4.0)
    assert g.phase == Phase.MONITOR and g.guided_entries == 1 and g.auto_returns == 1


def test_waypoint_passed_while_avoiding_resumes_at_the_next_item():
    g, resolver, modes = make()
    resolver.avoiding = True
    g.decide(fix(0.0, north=2900.0), snapshot(0.0))
    g.on_heartbeat(modes["GUIDED"], True, 0.5)
    g.decide(fix(1.0, north=3050.0), snapshot(1.0))  # beyond the end of leg 1
    resolver.avoiding = False
    out = []
    for k in range(40):
        out += g.decide(fix(1.1 + 0.1 * k, north=3050.0), snapshot(1.1 + 0.1 * k))
    assert [r.seq for r in of(out, MissionSetCurrent)] == [2]


@pytest.mark.parametrize("mode", ["RTL", "LOITER", "MANUAL", "AVOID_ADSB"])
def test_someone_else_changing_the_mode_makes_it_stand_down(mode):
    g, resolver, modes = make()
    resolver.avoiding = True
    run(g, 0.0, 1.0)
    g.on_heartbeat(modes["GUIDED"], True, 1.0)
    out = g.on_heartbeat(modes[mode], True, 1.5)
    assert g.phase == Phase.STOOD_DOWN
    assert any("standing down" in r.text for r in of(out, StatusText))
    assert [r for r in run(g, 1.5, 5.0) if not isinstance(r, StatusText)] == []
    g.on_heartbeat(modes["AUTO"], True, 6.0)  # the pilot hands back while the conflict lasts:
    assert [r for r in run(g, 6.0, 9.0) if not isinstance(r, StatusText)] == []  # not snatched back
    assert g.phase == Phase.STOOD_DOWN
    resolver.avoiding = False
    run(g, 9.0, 11.5)
    assert g.phase == Phase.MONITOR  # AUTO and clear for clear_hold_s: watching again


def test_auto_heartbeat_before_the_switch_lands_is_not_a_pilot():
    g, resolver, modes = make()
    resolver.avoiding = True
    run(g, 0.0, 0.2)
    g.on_heartbeat(modes["AUTO"], True, 0.3)
    assert g.phase == Phase.AVOID


def test_refused_guided_is_retried_then_stood_down():
    g, resolver, modes = make()
    resolver.avoiding = True
    out = run(g, 0.0, 10.0)
    assert len(of(out, CommandLong, C.MAV_CMD_DO_SET_MODE)) == 3
    assert g.phase == Phase.STOOD_DOWN


def test_plane_without_change_heading_falls_back_to_reposition_ahead():
    g, resolver, modes = make()
    resolver.avoiding, resolver.heading_rad = True, math.radians(90.0)
    run(g, 0.0, 0.2)
    g.on_heartbeat(modes["GUIDED"], True, 0.2)
    g.on_ack(C.MAV_CMD_GUIDED_CHANGE_HEADING, C.MAV_RESULT_UNSUPPORTED, 0.3)
    out = run(g, 0.3, 1.0)
    rep = of(out, CommandInt, C.MAV_CMD_DO_REPOSITION)
    assert rep
    n, e, _ = frames.geodetic_to_local(math.radians(rep[0].x), math.radians(rep[0].y), rep[0].z, ORIGIN)
    assert e > 400.0 and abs(n - 20.0 * 0.3) < 30.0  # a point ahead along 090


def test_copter_gets_velocity_and_yaw_targets():
    g, resolver, modes = make("copter")
    resolver.avoiding, resolver.heading_rad = True, math.radians(90.0)
    out = run(g, 0.0, 0.2)
    target = of(out, SetPositionTargetGlobalInt)[0]
    assert target.type_mask == VELOCITY_YAW_MASK
    assert target.velocity_north_m_s == pytest.approx(0.0, abs=1e-9) and target.velocity_east_m_s == pytest.approx(10.0)
    assert target.yaw_rad == pytest.approx(math.pi / 2)


def test_a_vertical_resolution_is_flown_by_the_climb_of_the_velocity_target_then_the_route_again():
    g, resolver, modes = make("copter")
    resolver.avoiding, resolver.alt_m = True, 60.0  # 60 m below the route's 120 m
    out = run(g, 0.0, 0.2)
    assert resolver.route_alt_m == pytest.approx(120.0)  # the resolver knows the route's altitude
    target = of(out, SetPositionTargetGlobalInt)[0]
    assert target.velocity_down_m_s > 0.0  # descending (NED: down positive), at the climb limit
    resolver.alt_m = None  # the resolution ends (still avoiding by heading): back up to the route
    out = run(g, 0.2, 0.4)
    assert of(out, SetPositionTargetGlobalInt)[0].velocity_down_m_s == pytest.approx(0.0)  # fix at 120 m


def test_a_plane_is_given_the_resolution_altitude_when_it_starts_and_the_route_s_when_it_ends():
    g, resolver, modes = make("plane")
    resolver.avoiding = True
    out = run(g, 0.0, 1.0)
    altitudes = [r.alt_m for r in of(out, SetPositionTargetGlobalInt)]
    assert altitudes == [pytest.approx(120.0)]  # once for the leg, as before
    resolver.alt_m = 200.0
    out = run(g, 1.0, 2.0)
    assert [r.alt_m for r in of(out, SetPositionTargetGlobalInt)] == [pytest.approx(200.0)]  # at once, once
    resolver.alt_m = None
    out = run(g, 2.0, 3.0)
    assert [r.alt_m for r in of(out, SetPositionTargetGlobalInt)] == [pytest.approx(120.0)]


def _avoid_and_rejoin(g, resolver, modes):
    resolver.avoiding = True
    run(g, 0.0, 1.0)
    g.on_heartbeat(modes["GUIDED"], True, 1.0)
    resolver.avoiding = False
    run(g, 1.0, 3.5)
    g.on_heartbeat(modes["AUTO"], True, 3.5)
    assert g.phase == Phase.MONITOR


def test_a_short_blip_just_after_the_return_does_not_take_the_vehicle_again():
    g, resolver, modes = make()
    _avoid_and_rejoin(g, resolver, modes)
    resolver.avoiding = True  # a noisy report or two: 1 s of "conflict"
    out = run(g, 3.5, 4.5)
    resolver.avoiding = False
    out += run(g, 4.5, 6.0)
    assert not of(out, CommandLong, C.MAV_CMD_DO_SET_MODE) and g.guided_entries == 1


def test_a_lasting_conflict_after_the_return_is_still_avoided():
    g, resolver, modes = make()
    _avoid_and_rejoin(g, resolver, modes)
    resolver.avoiding = True
    out = run(g, 3.5, 6.5)
    assert [r.param2 for r in of(out, CommandLong, C.MAV_CMD_DO_SET_MODE)] == [modes["GUIDED"]]
    assert g.phase == Phase.AVOID and g.guided_entries == 2


def test_after_the_guard_a_new_conflict_is_acted_on_at_once():
    g, resolver, modes = make()
    _avoid_and_rejoin(g, resolver, modes)
    run(g, 3.5, 3.5 + g.config.reentry_guard_s + 0.5)
    resolver.avoiding = True
    out = run(g, 20.0, 20.1)
    assert of(out, CommandLong, C.MAV_CMD_DO_SET_MODE)


def _set_mode_times(stamped):
    return [round(t, 2) for t, r in stamped if isinstance(r, CommandLong) and r.command == C.MAV_CMD_DO_SET_MODE]


@pytest.mark.parametrize("result", [C.MAV_RESULT_DENIED, C.MAV_RESULT_TEMPORARILY_REJECTED, C.MAV_RESULT_FAILED])
def test_refused_guided_is_retried_after_0_5_then_1_s_then_stood_down_and_said(result):
    g, resolver, modes = make()
    resolver.avoiding = True
    stamped = run(g, 0.0, 0.1, stamped=True)
    assert g.on_ack(C.MAV_CMD_DO_SET_MODE, result, 0.05) == []
    stamped += run(g, 0.1, 0.65, stamped=True)
    assert g.on_ack(C.MAV_CMD_DO_SET_MODE, result, 0.65) == []
    stamped += run(g, 0.7, 1.75, stamped=True)
    assert _set_mode_times(stamped) == [0.0, 0.6, 1.7]  # 0.5 s after the first refusal, 1 s after the second
    out = g.on_ack(C.MAV_CMD_DO_SET_MODE, result, 1.75)  # the third refusal: mode_retries used up
    assert g.phase == Phase.STOOD_DOWN
    assert any("GUIDED refused" in r.text and "standing down" in r.text for r in of(out, StatusText))
    assert of(out, Collision)[-1].threat_level == 0
    assert [r for r in run(g, 1.8, 5.0) if not isinstance(r, StatusText)] == []
    kinds = [e["event"] for e in g.events]
    assert kinds.count("mode_refused") == 3 and "mode_retry" in kinds


def test_refused_auto_on_the_return_is_retried_with_backoff_then_stood_down():
    g, resolver, modes = make()
    resolver.avoiding = True
    run(g, 0.0, 1.0)
    g.on_heartbeat(modes["GUIDED"], True, 1.0)
    resolver.avoiding = False
    run(g, 1.0, 3.5)
    assert g.phase == Phase.REJOIN
    t0 = g._pending.sent_s
    g.on_ack(C.MAV_CMD_DO_SET_MODE, C.MAV_RESULT_TEMPORARILY_REJECTED, t0)
    stamped = run(g, 3.5, t0 + 0.45, stamped=True)
    assert _set_mode_times(stamped) == []
    stamped = run(g, t0 + 0.45, t0 + 0.6, stamped=True)
    assert len(_set_mode_times(stamped)) == 1 and of([r for _, r in stamped], CommandLong)[0].param2 == modes["AUTO"]
    g.on_ack(C.MAV_CMD_DO_SET_MODE, C.MAV_RESULT_TEMPORARILY_REJECTED, t0 + 0.6)
    g.on_ack(C.MAV_CMD_DO_SET_MODE, C.MAV_RESULT_TEMPORARILY_REJECTED, t0 + 1.0)  # an old ack: not a new try
    stamped = run(g, t0 + 0.6, t0 + 1.8, stamped=True)
    assert len(_set_mode_times(stamped)) == 1  # 1 s after the second refusal
    out = g.on_ack(C.MAV_CMD_DO_SET_MODE, C.MAV_RESULT_TEMPORARILY_REJECTED, t0 + 1.8)
    assert g.phase == Phase.STOOD_DOWN and any("AUTO refused" in r.text for r in of(out, StatusText))


def _heading_times(stamped):
    return [round(t, 2) for t, r in stamped if isinstance(r, CommandInt)]


@pytest.mark.parametrize("command", ["change_heading", "reposition"])
def test_refused_heading_command_backs_off_0_5_then_1_s_then_stands_down(command):
    g, resolver, modes = make()
    g.plane_command = command
    cmd = C.MAV_CMD_GUIDED_CHANGE_HEADING if command == "change_heading" else C.MAV_CMD_DO_REPOSITION
    resolver.avoiding, resolver.heading_rad = True, math.radians(60.0)
    run(g, 0.0, 0.2)
    g.on_ack(cmd, C.MAV_RESULT_FAILED, 0.2)  # sent before GUIDED landed: refused by design, not counted
    g.on_heartbeat(modes["GUIDED"], True, 0.2)
    run(g, 0.2, 1.0)
    assert g.on_ack(cmd, C.MAV_RESULT_ACCEPTED, 1.0) == []
    assert g.on_ack(cmd, C.MAV_RESULT_DENIED, 1.0) == []
    assert g.on_ack(cmd, C.MAV_RESULT_DENIED, 1.0) == []  # the ack of one already in flight: the same refusal
    stamped = run(g, 1.0, 2.0, stamped=True)
    assert _heading_times(stamped)[0] == 1.5  # paused 0.5 s, then at once
    g.on_ack(cmd, C.MAV_RESULT_TEMPORARILY_REJECTED, 2.0)
    stamped = run(g, 2.0, 3.5, stamped=True)
    assert _heading_times(stamped)[0] == 3.0  # paused 1 s
    assert g.phase == Phase.AVOID and g.plane_command == command  # a refusal is not a missing command
    out = g.on_ack(cmd, C.MAV_RESULT_FAILED, 3.5)
    assert g.phase == Phase.STOOD_DOWN and any("heading refused" in r.text for r in of(out, StatusText))
    assert [r for r in run(g, 3.5, 6.0) if not isinstance(r, StatusText)] == []


def test_an_accepted_heading_command_resets_the_refusals():
    g, resolver, modes = make()
    resolver.avoiding = True
    run(g, 0.0, 0.2)
    g.on_heartbeat(modes["GUIDED"], True, 0.2)
    for k in range(5):  # refused, then accepted, five times over: never three in a row
        t = 0.2 + 2.0 * k
        run(g, t, t + 0.3)
        g.on_ack(C.MAV_CMD_GUIDED_CHANGE_HEADING, C.MAV_RESULT_FAILED, t + 0.3)
        run(g, t + 0.3, t + 2.0)
        g.on_ack(C.MAV_CMD_GUIDED_CHANGE_HEADING, C.MAV_RESULT_ACCEPTED, t + 2.0)
    assert g.phase == Phase.AVOID


def test_after_a_silence_an_avoidance_is_judged_again_from_scratch():
    g, resolver, modes = make()
    resolver.avoiding = True
    run(g, 0.0, 1.0)
    g.on_heartbeat(modes["GUIDED"], True, 1.0)
    resolver.avoiding = False
    run(g, 1.0, 2.8)  # clear for 1.8 s of the 2 s hold when the link goes
    g.link_lost(2.8)
    g.stale()  # back 10 s later
    g.on_heartbeat(modes["GUIDED"], True, 12.8)
    assert run(g, 12.8, 13.5) == []  # no fix-independent mission state yet: nothing is commanded
    g.on_mission_current(1, C.MISSION_STATE_PAUSED)
    stamped = run(g, 13.5, 15.4, stamped=True)
    assert not of([r for _, r in stamped], MissionSetCurrent)  # the clear hold starts again
    assert _heading_times(stamped)[0] == 13.5  # and the heading is commanded at once
    out = run(g, 15.4, 16.0)
    assert of(out, MissionSetCurrent) and g.phase == Phase.REJOIN


def test_a_guided_switch_lost_in_a_silence_is_asked_for_again_at_once():
    g, resolver, modes = make()
    resolver.avoiding = True
    run(g, 0.0, 0.2)
    g.link_lost(0.2)
    g.stale()
    g.on_heartbeat(modes["AUTO"], True, 5.0)
    g.on_mission_current(1, C.MISSION_STATE_ACTIVE)
    stamped = run(g, 5.0, 5.2, stamped=True)
    assert _set_mode_times(stamped) == [5.0]


@pytest.mark.parametrize("on_exit, mode", [("mission", "AUTO"), ("hold", "LOITER"), ("none", None)])
def test_hand_back_on_exit(on_exit, mode):
    g, resolver, modes = make()
    g.config = dataclasses.replace(g.config, on_exit=on_exit)
    assert g.hand_back(0.0) == ([], None)  # monitoring: nothing is held
    resolver.avoiding = True
    run(g, 0.0, 1.0)
    g.on_heartbeat(modes["GUIDED"], True, 1.0)
    out, asked = g.hand_back(1.0)
    assert asked == (None if mode is None else modes[mode])
    assert [r.param2 for r in of(out, CommandLong, C.MAV_CMD_DO_SET_MODE)] == ([] if mode is None else [modes[mode]])
    assert [r.seq for r in of(out, MissionSetCurrent)] == ([1] if on_exit == "mission" else [])
    assert of(out, StatusText) and of(out, Collision)[-1].threat_level == 0
    assert [e["on_exit"] for e in g.events if e["event"] == "hand_back"] == [on_exit, on_exit]
    assert g.phase == Phase.STOOD_DOWN  # the mode asked for is not someone else's to stand down for
    assert g.on_heartbeat(modes[mode or "GUIDED"], True, 1.5) == []


def test_hand_back_to_the_mission_just_after_a_silence_leaves_the_item_to_auto():
    g, resolver, modes = make()
    g.config = dataclasses.replace(g.config, on_exit="mission")
    resolver.avoiding = True
    run(g, 0.0, 1.0)
    g.stale()  # back from a silence, no MISSION_CURRENT yet
    out, asked = g.hand_back(2.0)
    assert asked == modes["AUTO"] and not of(out, MissionSetCurrent)
    assert of(out, StatusText)[0].text == "DAA: exiting, AUTO"


def test_a_do_jump_loop_is_flown_round_and_a_jump_back_starts_the_leg_at_the_vehicle():
    g, resolver, modes = make()
    square = [RouteItem(seq=0, north_m=0.0, east_m=0.0, alt_m=0.0), RouteItem(seq=1, north_m=3000.0, east_m=0.0, alt_m=120.0), RouteItem(seq=2, north_m=3000.0, east_m=2000.0, alt_m=120.0),
              RouteItem(seq=3, north_m=0.0, east_m=2000.0, alt_m=120.0)]
    g.set_mission(square, jumps={4: 1})  # item 4: DO_JUMP to item 1, for ever
    g.on_mission_current(3, C.MISSION_STATE_ACTIVE)
    here = OwnshipFix(t_s=0.0, north_m=1500.0, east_m=2000.0, alt_m=120.0, velocity_north_m_s=-20.0, velocity_east_m_s=0.0, climb_m_s=0.0, heading_rad=math.pi)
    g.decide(here, snapshot(0.0))
    # after item 3 the route goes on to item 1 (the loop), not to its end
    assert g.leg.seqs == [3, 1, 2, 3]
    route = g._route_target(here)
    assert route.desired_heading_rad == pytest.approx(math.pi, abs=0.05)  # south, to item 3
    assert route.next_heading_rad == pytest.approx(math.atan2(-2000.0, 3000.0), abs=0.05)  # then to item 1
    # the autopilot jumps back to item 1 near item 3: the leg starts where the vehicle is, not at home
    g.on_mission_current(1, C.MISSION_STATE_ACTIVE)
    near_3 = OwnshipFix(t_s=1.0, north_m=10.0, east_m=1990.0, alt_m=120.0, velocity_north_m_s=-20.0, velocity_east_m_s=0.0, climb_m_s=0.0, heading_rad=math.pi)
    g.decide(near_3, snapshot(1.0))
    assert g.leg.seqs == [1, 2, 3, 1, 2, 3]  # and once more round the loop
    assert g.leg.routes.waypoints_ne_m[0, 0] == pytest.approx([3000.0, 0.0])
    assert g._route_target(near_3).desired_heading_rad == pytest.approx(math.atan2(-1990.0, 2990.0), abs=0.05)


def test_a_session_reads_do_jumps_that_jump_and_ignores_those_that_do_not():
    from companion.daemon.session import Session, SessionConfig
    from companion.protocol import GlobalPositionInt, Heartbeat, Inbound, MissionCount, MissionItemInt

    cfg = GuidanceConfig(vehicle="plane", speed_m_s=20.0, turn_rate_rad_s=math.radians(15.0))
    s = Session(SessionConfig(), cfg, ScriptedResolver(), ORIGIN)
    s.handle(Inbound(1, 1, Heartbeat(type=C.MAV_TYPE_FIXED_WING, autopilot=C.MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode=C.MAV_MODE_FLAG_SAFETY_ARMED,
                                     custom_mode=ardupilot.PLANE_MODES["AUTO"], system_status=4)), 0.0)
    s.handle(Inbound(1, 1, GlobalPositionInt(time_boot_ms=1000, lat_deg=52.0, lon_deg=4.0, alt_m=120.0, relative_alt_m=120.0)), 0.0)
    items = [MissionItemInt(target_system=0, target_component=0, seq=0, frame=C.MAV_FRAME_GLOBAL, x=52.0, y=4.0, z=0.0),
             MissionItemInt(target_system=0, target_component=0, seq=1, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x=52.03, y=4.0, z=120.0),
             MissionItemInt(target_system=0, target_component=0, seq=2, frame=C.MAV_FRAME_MISSION, command=C.MAV_CMD_DO_JUMP, param1=1.0, param2=0.0),
             MissionItemInt(target_system=0, target_component=0, seq=3, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x=52.03, y=4.03, z=120.0),
             MissionItemInt(target_system=0, target_component=0, seq=4, frame=C.MAV_FRAME_MISSION, command=C.MAV_CMD_DO_JUMP, param1=1.0, param2=-1.0)]
    s.handle(Inbound(1, 1, MissionCount(target_system=0, target_component=0, count=len(items))), 0.0)
    for item in items:
        s.handle(Inbound(1, 1, item), 0.0)
    assert s.guidance.jumps == {4: 1}  # item 2 repeats 0 times: it never jumps
    assert [i.seq for i in s.guidance.mission] == [0, 1, 3]

"""The PX4 flavour of SimVehicle, in memory (no sockets): modes, offboard, mission numbering, parameters."""

from __future__ import annotations

import math

import pytest

from companion.protocol import (
    CommandAck,
    CommandInt,
    Heartbeat,
    MissionAck,
    MissionCount,
    MissionCurrent,
    MissionItemInt,
    MissionItemReached,
    MissionRequestInt,
    MissionRequestList,
    MissionSetCurrent,
    ParamRequestRead,
    ParamSet,
    ParamValue,
    SetMode,
    SetPositionTargetGlobalInt,
    SetPositionTargetLocalNed,
    StatusText,
    ardupilot,
)
from companion.protocol import constants as C
from companion.protocol import px4 as P
from tests.unit.sim_link import COPTER, PLANE, Link, make

VELOCITY_YAW = 0b100111000111  # vx vy vz + yaw
POSITION_ONLY = 0b110111111000


def px4(path=COPTER, **options) -> Link:
    return make(path, autopilot="px4", **options)


def mode(link: Link) -> str:
    return link.vehicle.flavour.mode_label()


def set_mode(link: Link, name: str) -> int:
    main, sub = P.MODES[name]
    return link.command(C.MAV_CMD_DO_SET_MODE, C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)[0].result


def velocity(link: Link, vn: float, ve: float, yaw_deg: float = 0.0):
    return link.send(SetPositionTargetLocalNed(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_LOCAL_NED, type_mask=VELOCITY_YAW, north_m=0, east_m=0, down_m=0, velocity_north_m_s=vn, velocity_east_m_s=ve, velocity_down_m_s=0.0,
                                               accel_north_m_s2=0, accel_east_m_s2=0, accel_down_m_s2=0, yaw_rad=math.radians(yaw_deg)))


def stream(link: Link, seconds: float, vn: float, ve: float, yaw_deg: float = 0.0, every_s: float = 0.2):
    for _ in range(int(round(seconds / every_s))):
        velocity(link, vn, ve, yaw_deg)
        link.run(every_s)


def test_custom_mode_encoding_is_main_16_sub_24():
    assert P.custom_mode(*P.MODES["MISSION"]) == (4 << 16) | (4 << 24)
    assert P.custom_mode(*P.MODES["HOLD"]) == (4 << 16) | (3 << 24)
    assert P.custom_mode(*P.MODES["OFFBOARD"]) == 6 << 16
    assert P.split_custom_mode(P.custom_mode(4, 5)) == (4, 5) and P.mode_name(4, 5) == "RTL"
    assert P.mode_name(6, 3) == "OFFBOARD"  # sub modes only count in AUTO
    assert P.bytewise_to_int(P.int_to_bytewise(123456)) == 123456


def test_heartbeat_is_px4_hold_while_held_and_mission_once_started():
    link = px4()
    hb = Link.latest(Heartbeat, link.run(1.0))
    assert hb.autopilot == P.MAV_AUTOPILOT_PX4 == 12
    assert hb.base_mode & C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED
    assert P.split_custom_mode(hb.custom_mode) == (4, 3)  # AUTO.LOITER = Hold
    assert set_mode(link, "MISSION") == C.MAV_RESULT_ACCEPTED
    assert link.vehicle.started  # switching to MISSION starts the held scenario (MAVSDK's start_mission)
    hb = Link.latest(Heartbeat, link.run(1.0))
    assert P.split_custom_mode(hb.custom_mode) == (4, 4)
    assert link.vehicle.autopilot.state.velocity_north_m_s > 5.0


def test_sim_start_param_releases_the_hold_into_mission():
    link = px4()
    [value] = link.send(ParamSet(target_system=1, target_component=1, param_id="SIM_START", param_value=P.int_to_bytewise(1), param_type=C.MAV_PARAM_TYPE_INT32))
    assert P.bytewise_to_int(value.param_value) == 1 and mode(link) == "MISSION"


def test_manual_modes_are_rejected_without_rc_and_unknown_modes_denied():
    link = px4(start_now=True)
    for name in ("POSCTL", "ALTCTL", "MANUAL", "STABILIZED", "ACRO"):
        assert set_mode(link, name) == C.MAV_RESULT_TEMPORARILY_REJECTED
    # As PX4's commander: an unknown AUTO sub mode is rejected, an unknown main mode changes nothing.
    assert link.command(C.MAV_CMD_DO_SET_MODE, 1, 4, 9)[0].result == C.MAV_RESULT_TEMPORARILY_REJECTED
    assert link.command(C.MAV_CMD_DO_SET_MODE, 1, 9, 0)[0].result == C.MAV_RESULT_ACCEPTED
    assert mode(link) == "MISSION"
    assert set_mode(link, "HOLD") == C.MAV_RESULT_ACCEPTED
    assert link.command(C.MAV_CMD_DO_SET_MODE, 1, 4, 0)[0].result == C.MAV_RESULT_ACCEPTED  # AUTO alone: MISSION
    assert mode(link) == "MISSION"
    assert set_mode(link, "RTL") == C.MAV_RESULT_ACCEPTED and mode(link) == "RTL"
    assert set_mode(link, "LAND") == C.MAV_RESULT_ACCEPTED and mode(link) == "LAND"


def test_set_mode_message_takes_px4_custom_mode():
    link = px4(start_now=True)
    [ack] = link.send(SetMode(target_system=1, base_mode=C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode=P.custom_mode(4, 3)))
    assert ack.command == 11 and ack.result == C.MAV_RESULT_ACCEPTED and mode(link) == "HOLD"


def test_offboard_needs_a_live_setpoint_stream():
    link = px4(start_now=True)
    assert set_mode(link, "OFFBOARD") == C.MAV_RESULT_TEMPORARILY_REJECTED  # nothing streamed yet
    velocity(link, 0.0, 5.0)
    link.run(1.5)  # older than COM_OF_LOSS_T = 1 s
    assert set_mode(link, "OFFBOARD") == C.MAV_RESULT_TEMPORARILY_REJECTED
    assert mode(link) == "MISSION"
    velocity(link, 0.0, 5.0)
    assert set_mode(link, "OFFBOARD") == C.MAV_RESULT_ACCEPTED and mode(link) == "OFFBOARD"


def test_setpoints_outside_offboard_do_not_steer():
    link = px4(start_now=True)
    stream(link, 3.0, 0.0, 5.0)
    s = link.vehicle.autopilot.state
    assert mode(link) == "MISSION" and abs(s.velocity_east_m_s) < 0.1 and s.velocity_north_m_s > 5.0


def test_offboard_velocity_and_yaw_are_followed_while_streaming_then_loss_is_hold():
    link = px4(start_now=True)
    velocity(link, 0.0, 6.0, 90.0)
    assert set_mode(link, "OFFBOARD") == C.MAV_RESULT_ACCEPTED
    stream(link, 8.0, 0.0, 6.0, 90.0, every_s=0.5)  # 2 Hz for 8 s: no ArduCopter-like stop after 3 s
    s = link.vehicle.autopilot.state
    assert s.velocity_east_m_s == pytest.approx(6.0, abs=0.1) and abs(s.velocity_north_m_s) < 0.1
    assert s.heading_rad == pytest.approx(math.pi / 2, abs=0.02)
    assert mode(link) == "OFFBOARD"
    velocity(link, 0.0, 6.0, 90.0)  # the last one
    out = link.run(0.9)  # the stream stops; within COM_OF_LOSS_T it keeps flying the last setpoint
    assert mode(link) == "OFFBOARD" and link.vehicle.autopilot.state.velocity_east_m_s > 5.9
    out = link.run(0.4)
    assert mode(link) == "HOLD"
    assert any(isinstance(r, StatusText) and "offboard" in r.text for r in out)
    link.run(10.0)
    s = link.vehicle.autopilot.state
    assert math.hypot(s.velocity_north_m_s, s.velocity_east_m_s) < 0.1  # braked and holding


def test_offboard_loss_action_follows_com_obl_rc_act():
    link = px4(start_now=True)
    link.send(ParamSet(target_system=1, target_component=1, param_id="COM_OBL_RC_ACT", param_value=P.int_to_bytewise(3), param_type=C.MAV_PARAM_TYPE_INT32))
    velocity(link, 0.0, 5.0)
    assert set_mode(link, "OFFBOARD") == C.MAV_RESULT_ACCEPTED
    link.run(1.5)
    assert mode(link) == "RTL"


def test_offboard_position_target_global_and_local():
    link = px4(start_now=True)
    v = link.vehicle
    lat, lon, _ = v.to_geodetic(100.0, 200.0, 0.0)
    target = SetPositionTargetGlobalInt(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, type_mask=POSITION_ONLY, lat_deg=lat, lon_deg=lon, alt_m=40.0)
    link.send(target)
    assert set_mode(link, "OFFBOARD") == C.MAV_RESULT_ACCEPTED
    for _ in range(60):
        link.send(target)
        link.run(0.5)
    s = v.autopilot.state
    assert math.hypot(s.north_m - 100.0, s.east_m - 200.0) < 1.0 and s.alt_m == pytest.approx(40.0, abs=0.5)
    local = SetPositionTargetLocalNed(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_LOCAL_NED, type_mask=POSITION_ONLY, north_m=120.0, east_m=180.0, down_m=-45.0)
    for _ in range(20):
        link.send(local)
        link.run(0.5)
    s = v.autopilot.state
    assert math.hypot(s.north_m - 120.0, s.east_m - 180.0) < 1.0 and s.alt_m == pytest.approx(45.0, abs=0.5)


def test_plane_offboard_velocity_is_a_course_and_position_is_circled():
    link = px4(PLANE, start_now=True)
    ap = link.vehicle.autopilot
    velocity(link, 0.0, -10.0)  # west
    assert set_mode(link, "OFFBOARD") == C.MAV_RESULT_ACCEPTED
    stream(link, 40.0, 0.0, -10.0, every_s=0.5)
    assert ap.state.course_rad == pytest.approx(-math.pi / 2, abs=0.05)
    centre = (ap.state.north_m + 500.0, ap.state.east_m)
    target = SetPositionTargetLocalNed(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_LOCAL_NED, type_mask=POSITION_ONLY, north_m=centre[0], east_m=centre[1],
                                       down_m=-ap.state.alt_m)
    distances = []
    for i in range(400):
        link.send(target)
        link.run(0.5)
        if i > 250:
            distances.append(math.hypot(ap.state.north_m - centre[0], ap.state.east_m - centre[1]))
    radius = max(80.0, 1.3 * ap.min_turn_radius_m())
    assert min(distances) > 0.8 * radius and max(distances) < 1.25 * radius


def test_mission_has_no_home_item_and_numbers_from_zero():
    link = px4(start_now=True)
    [count] = link.send(MissionRequestList(target_system=1, target_component=1, mission_type=0))
    assert count.count == 2  # the scenario's two waypoints, no home
    [item] = link.send(MissionRequestInt(target_system=1, target_component=1, seq=0, mission_type=0))
    assert item.command == C.MAV_CMD_NAV_WAYPOINT and item.frame == C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    lat, _, _ = link.vehicle.to_geodetic(600.0, 0.0, 0.0)
    assert item.x == pytest.approx(lat, abs=1e-6)
    out = link.run(2.0)
    assert Link.latest(MissionCurrent, out).seq == 0 and Link.latest(MissionCurrent, out).total == 2
    out = link.run(70.0)
    reached = [r.seq for r in out if isinstance(r, MissionItemReached)]
    assert reached[:1] == [0] and Link.latest(MissionCurrent, out).seq == 1


def test_mission_upload_item_0_is_flown_and_set_current_uses_client_numbers():
    link = px4()
    v = link.vehicle
    points = [(100.0, 0.0), (100.0, 100.0), (0.0, 100.0)]
    [req] = link.send(MissionCount(target_system=1, target_component=1, count=len(points), mission_type=0))
    assert req.seq == 0
    for k, (n, e) in enumerate(points):
        lat, lon, _ = v.to_geodetic(n, e, 0.0)
        [reply] = link.send(MissionItemInt(target_system=1, target_component=1, seq=k, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_NAV_WAYPOINT,
                                           current=0, autocontinue=1, param1=0, param2=0, param3=0, param4=0, x=lat, y=lon, z=50.0))
    assert isinstance(reply, MissionAck) and reply.type == C.MAV_MISSION_ACCEPTED
    assert len(v.mission.items) == 3 and len(v.autopilot.mission) == 4  # the autopilot's own home + 3
    [current] = link.send(MissionSetCurrent(target_system=1, target_component=1, seq=2))
    assert current.seq == 2 and v.autopilot.current_seq == 3
    assert link.send(MissionSetCurrent(target_system=1, target_component=1, seq=3)) == []  # no item 3
    [current] = link.send(MissionSetCurrent(target_system=1, target_component=1, seq=0))
    assert current.seq == 0 and v.autopilot.current_seq == 1
    ack = link.command(C.MAV_CMD_MISSION_START, 0)[0]
    assert ack.result == C.MAV_RESULT_ACCEPTED and mode(link) == "MISSION"
    out = link.run(60.0)
    assert [r.seq for r in out if isinstance(r, MissionItemReached)][:1] == [0]  # item 0 is a real waypoint


def test_hold_keeps_the_current_item_and_mission_resumes_there():
    link = px4(start_now=True)
    ap = link.vehicle.autopilot
    link.run(70.0)  # past waypoint 0, on the way to 1
    assert ap.current_seq == 2
    assert set_mode(link, "HOLD") == C.MAV_RESULT_ACCEPTED
    link.run(20.0)
    held = (ap.state.north_m, ap.state.east_m)
    link.run(10.0)
    assert math.hypot(ap.state.north_m - held[0], ap.state.east_m - held[1]) < 0.5
    assert Link.latest(MissionCurrent, link.run(1.0)).seq == 1
    assert set_mode(link, "MISSION") == C.MAV_RESULT_ACCEPTED
    out = link.run(80.0)
    assert [r.seq for r in out if isinstance(r, MissionItemReached)] == [1]
    assert math.hypot(ap.state.north_m - 600.0, ap.state.east_m - 600.0) < 2.0


def test_plane_stays_in_mission_loitering_at_its_end():
    link = px4(PLANE, start_now=True)
    link.run(400.0)
    ap = link.vehicle.autopilot
    assert ap.mission_complete and mode(link) == "MISSION"


def test_parameters_are_px4_names_with_bytewise_integers():
    link = px4()
    [p] = link.send(ParamRequestRead(target_system=1, target_component=1, param_id="MIS_TAKEOFF_ALT", param_index=-1))
    assert p.param_type == C.MAV_PARAM_TYPE_REAL32 and p.param_value == pytest.approx(2.5)
    [p] = link.send(ParamRequestRead(target_system=1, target_component=1, param_id="CAL_GYRO0_ID", param_index=-1))
    assert p.param_type == C.MAV_PARAM_TYPE_INT32 and P.bytewise_to_int(p.param_value) != 0
    assert link.send(ParamRequestRead(target_system=1, target_component=1, param_id="WPNAV_SPEED", param_index=-1)) == []  # no ArduPilot names
    [p] = link.send(ParamSet(target_system=1, target_component=1, param_id="COM_OBL_RC_ACT", param_value=P.int_to_bytewise(5), param_type=C.MAV_PARAM_TYPE_INT32))
    assert P.bytewise_to_int(p.param_value) == 5
    [p] = link.send(ParamSet(target_system=1, target_component=1, param_id="COM_OBL_RC_ACT", param_value=4.0, param_type=C.MAV_PARAM_TYPE_INT32))  # a casting client: taken too
    assert P.bytewise_to_int(p.param_value) == 4
    [p] = link.send(ParamSet(target_system=1, target_component=1, param_id="MPC_XY_CRUISE", param_value=6.0, param_type=C.MAV_PARAM_TYPE_REAL32))
    assert p.param_value == 6.0 and link.vehicle.autopilot.limits.cruise_speed_m_s == 6.0


def test_grounded_px4_takes_off_to_mis_takeoff_alt_then_holds():
    link = px4(start_grounded=True)
    ap = link.vehicle.autopilot
    assert mode(link) == "HOLD" and not ap.armed
    assert link.command(C.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7)[0].result == C.MAV_RESULT_TEMPORARILY_REJECTED
    link.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    link.send(ParamSet(target_system=1, target_component=1, param_id="MIS_TAKEOFF_ALT", param_value=12.0, param_type=C.MAV_PARAM_TYPE_REAL32))
    assert link.command(C.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7)[0].result == C.MAV_RESULT_ACCEPTED
    assert mode(link) == "TAKEOFF"
    link.run(15.0)
    assert mode(link) == "HOLD" and ap.state.alt_m == pytest.approx(12.0, abs=0.6)


def test_autopilot_version_says_px4_and_bytewise():
    link = px4()
    out = link.command(C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)
    version = out[1]
    assert version.capabilities & P.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert not version.capabilities & C.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert version.flight_sw_version >> 24 == 1


def test_ardupilot_flavour_is_unchanged():
    link = make(COPTER)
    hb = Link.latest(Heartbeat, link.run(1.0))
    assert hb.autopilot == C.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == ardupilot.COPTER_MODES["AUTO"]
    [count] = link.send(MissionRequestList(target_system=1, target_component=1, mission_type=0))
    assert count.count == 3  # home + 2
    [p] = link.send(ParamRequestRead(target_system=1, target_component=1, param_id="SIM_START", param_index=-1))
    assert p.param_value == 0.0 and isinstance(p, ParamValue)
    assert isinstance(link.command(C.MAV_CMD_DO_SET_MODE, 1, 4)[0], CommandAck)


def test_reposition_needs_the_change_mode_flag_and_flies_in_hold():
    link = px4(start_now=True)
    lat, lon, _ = link.vehicle.to_geodetic(50.0, 100.0, 0.0)
    no_flag = CommandInt(target_system=1, target_component=1, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_DO_REPOSITION, current=0, autocontinue=0, param1=-1, param2=0, param3=0,
                         param4=math.nan, x=lat, y=lon, z=30.0)
    assert link.send(no_flag)[0].result == C.MAV_RESULT_UNSUPPORTED and mode(link) == "MISSION"
    flagged = CommandInt(target_system=1, target_component=1, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_DO_REPOSITION, current=0, autocontinue=0, param1=-1,
                         param2=C.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, param3=0, param4=math.nan, x=lat, y=lon, z=30.0)
    assert link.send(flagged)[0].result == C.MAV_RESULT_ACCEPTED and mode(link) == "HOLD"
    link.run(40.0)
    s = link.vehicle.autopilot.state
    assert math.hypot(s.north_m - 50.0, s.east_m - 100.0) < 1.0 and s.alt_m == pytest.approx(30.0, abs=0.5)
    assert mode(link) == "HOLD"

"""SimVehicle through an in-memory MAVLink link: commands, modes, guided targets, params, streams.

No sockets and no clocks: the test owns the boot clock and the wall clock, and
every record crosses the real codec in both directions.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.config.scenario import load_scenario
from companion.protocol import (
    AdsbVehicle,
    CommandAck,
    CommandInt,
    CommandLong,
    GlobalPositionInt,
    Heartbeat,
    MavlinkCodec,
    MissionCurrent,
    MissionItemReached,
    ParamRequestList,
    ParamSet,
    ParamValue,
    SetMode,
    SetPositionTargetGlobalInt,
    SetPositionTargetLocalNed,
    ardupilot,
)
from companion.protocol import constants as C
from sim_bridge.autopilot import Mode
from sim_bridge.vehicle import SimOptions, SimVehicle
from tests.unit.sim_link import COPTER, PLANE, Link, make

IGNORE_ALL_BUT_POSITION = 0b110111111000
IGNORE_ALL_BUT_VELOCITY = 0b110111000111


def test_ack_is_addressed_to_the_sender_and_unknown_commands_are_unsupported():
    link = make()
    acks = link.send(CommandLong(target_system=1, target_component=1, command=31999), sysid=42, compid=77)
    assert acks == [CommandAck(command=31999, result=C.MAV_RESULT_UNSUPPORTED, progress=0, result_param2=0, target_system=42, target_component=77)]


def test_commands_for_other_systems_are_ignored():
    link = make()
    assert link.send(CommandLong(target_system=7, target_component=1, command=C.MAV_CMD_COMPONENT_ARM_DISARM, confirmation=0, param1=1.0)) == []
    assert link.vehicle.counters.ignored == 1


@pytest.mark.parametrize("command,params", [
    (C.MAV_CMD_DO_CHANGE_SPEED, (1, 11.0)),  # above the scenario's 10 m/s
    (C.MAV_CMD_DO_CHANGE_SPEED, (1, math.nan)),
    (C.MAV_CMD_CONDITION_YAW, (361.0, 10.0, 1, 0)),
    (C.MAV_CMD_CONDITION_YAW, (10.0, 10.0, 1, 2)),
    (C.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, -5.0)),
    (C.MAV_CMD_DO_SET_MODE, (1, 42)),
    (C.MAV_CMD_COMPONENT_ARM_DISARM, (0.5,)),
    (C.MAV_CMD_SET_MESSAGE_INTERVAL, (33, -5)),
])
def test_out_of_range_values_are_denied(command, params):
    link = make()
    ack, = link.command(command, *params)
    assert ack.result == C.MAV_RESULT_DENIED


def test_start_hold_and_mission_start():
    link = make()
    link.run(2.0)
    assert link.vehicle.t_s == 0.0 and link.vehicle.autopilot.state.north_m == 0.0
    ack, *_ = link.command(C.MAV_CMD_MISSION_START)
    assert ack.result == C.MAV_RESULT_ACCEPTED
    link.run(2.0)
    assert link.vehicle.t_s == pytest.approx(2.0)
    assert link.vehicle.autopilot.state.north_m == pytest.approx(20.0)


def test_disarm_in_flight_is_denied_unless_forced():
    link = make(start_now=True)
    assert link.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 0)[0].result == C.MAV_RESULT_DENIED
    assert link.vehicle.autopilot.armed


def test_set_mode_message_is_acked_like_ardupilot():
    link = make()
    ack, = link.send(SetMode(target_system=1, base_mode=C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode=ardupilot.COPTER_MODES["LOITER"]))
    assert (ack.command, ack.result) == (11, C.MAV_RESULT_ACCEPTED)
    assert link.vehicle.autopilot.mode is Mode.LOITER and link.vehicle.custom_mode == 5


def test_heartbeat_carries_armed_flag_and_custom_mode():
    link = make(start_grounded=True)
    hb = link.latest(Heartbeat, link.run(1.0))
    assert hb.autopilot == C.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == C.MAV_TYPE_QUADROTOR
    assert not hb.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == ardupilot.COPTER_MODES["STABILIZE"]
    link.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    hb = link.latest(Heartbeat, link.run(1.0))
    assert hb.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED


def test_copter_takeoff_needs_guided_and_arming():
    link = make(start_grounded=True)
    assert link.command(C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20.0)[0].result == C.MAV_RESULT_FAILED
    link.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert link.command(C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20.0)[0].result == C.MAV_RESULT_FAILED
    link.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.COPTER_MODES["GUIDED"])
    assert link.command(C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20.0)[0].result == C.MAV_RESULT_ACCEPTED
    link.run(15.0)
    s = link.vehicle.autopilot.state
    assert s.alt_m == pytest.approx(20.0, abs=0.6) and math.hypot(s.north_m, s.east_m) < 0.01


def test_copter_guided_global_position_target():
    link = make(start_now=True)
    link.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.COPTER_MODES["GUIDED"])
    lat, lon, _ = link.vehicle.to_geodetic(-100.0, 200.0, 0.0)
    link.send(SetPositionTargetGlobalInt(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, type_mask=IGNORE_ALL_BUT_POSITION,
                                         lat_deg=lat, lon_deg=lon, alt_m=70.0))
    link.run(60.0)
    s = link.vehicle.autopilot.state
    assert (s.north_m, s.east_m, s.alt_m) == pytest.approx((-100.0, 200.0, 70.0), abs=0.5)


def test_copter_guided_velocity_target_times_out_after_3_s():
    link = make(start_now=True)
    link.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.COPTER_MODES["GUIDED"])
    target = SetPositionTargetLocalNed(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_LOCAL_NED, type_mask=IGNORE_ALL_BUT_VELOCITY,
                                       velocity_north_m_s=0.0, velocity_east_m_s=4.0, velocity_down_m_s=-1.0)
    for _ in range(8):  # a client repeats its target, here at 1 Hz
        link.send(target)
        link.run(1.0)
    s = link.vehicle.autopilot.state
    assert s.velocity_east_m_s == pytest.approx(4.0, abs=0.01) and s.velocity_up_m_s == pytest.approx(1.0, abs=0.01)
    link.run(6.0)
    assert link.vehicle.autopilot.state.ground_speed_m_s < 0.05  # stopped after the timeout


def test_copter_local_offset_and_body_frames():
    link = make(start_now=True)
    link.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.COPTER_MODES["GUIDED"])
    link.run(5.0)
    here = link.vehicle.autopilot.state
    link.send(SetPositionTargetLocalNed(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_LOCAL_OFFSET_NED, type_mask=IGNORE_ALL_BUT_POSITION,
                                        north_m=0.0, east_m=50.0, down_m=-10.0))
    link.run(30.0)
    s = link.vehicle.autopilot.state
    assert (s.north_m, s.east_m, s.alt_m) == pytest.approx((here.north_m, here.east_m + 50, here.alt_m + 10), abs=0.5)


def test_copter_yaw_target_and_condition_yaw():
    link = make(start_now=True)
    link.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.COPTER_MODES["GUIDED"])
    link.run(10.0)
    mask = IGNORE_ALL_BUT_POSITION & ~C.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    s = link.vehicle.autopilot.state
    link.send(SetPositionTargetLocalNed(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_LOCAL_NED, type_mask=mask, north_m=s.north_m, east_m=s.east_m, down_m=-s.alt_m,
                                        yaw_rad=math.radians(-90)))
    link.run(5.0)
    assert link.vehicle.autopilot.state.heading_rad == pytest.approx(math.radians(-90), abs=1e-6)
    link.command(C.MAV_CMD_CONDITION_YAW, 45.0, 10.0, 1, 1)  # 45 deg clockwise, relative, at 10 deg/s
    link.run(2.0)
    assert math.degrees(link.vehicle.autopilot.state.heading_rad) == pytest.approx(-70.0, abs=1e-4)
    link.run(5.0)
    assert math.degrees(link.vehicle.autopilot.state.heading_rad) == pytest.approx(-45.0, abs=1e-4)


def test_targets_outside_guided_are_ignored():
    link = make(start_now=True)
    link.send(SetPositionTargetLocalNed(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_LOCAL_NED, type_mask=IGNORE_ALL_BUT_VELOCITY,
                                        velocity_east_m_s=5.0))
    link.run(2.0)
    assert link.vehicle.autopilot.state.velocity_east_m_s == pytest.approx(0.0, abs=1e-9)


def test_copter_reposition_is_denied_outside_guided_without_the_change_mode_flag():
    link = make(start_now=True)
    lat, lon, _ = link.vehicle.to_geodetic(0.0, 100.0, 0.0)
    cmd = CommandInt(target_system=1, target_component=1, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_DO_REPOSITION, current=0, autocontinue=0, param1=-1, param2=0, param3=0, param4=math.nan,
                     x=lat, y=lon, z=50.0)
    assert link.send(cmd)[0].result == C.MAV_RESULT_DENIED
    assert link.send(replace(cmd, param2=1.0))[0].result == C.MAV_RESULT_ACCEPTED
    assert link.vehicle.autopilot.mode is Mode.GUIDED
    link.run(40.0)
    s = link.vehicle.autopilot.state
    assert (s.north_m, s.east_m) == pytest.approx((0.0, 100.0), abs=0.5)


def test_plane_guided_uses_only_the_altitude_of_a_global_position_target():
    link = make(PLANE, start_now=True)
    link.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.PLANE_MODES["GUIDED"])
    lat, lon, _ = link.vehicle.to_geodetic(-5000.0, -5000.0, 0.0)
    link.send(SetPositionTargetGlobalInt(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, type_mask=IGNORE_ALL_BUT_POSITION,
                                         lat_deg=lat, lon_deg=lon, alt_m=200.0))
    link.run(60.0)
    s = link.vehicle.autopilot.state
    assert s.alt_m == pytest.approx(200.0, abs=0.5)
    assert math.hypot(s.north_m, s.east_m) < 400  # still circling where GUIDED began, not off to the target


def test_plane_change_heading_only_in_guided_and_not_for_copters():
    plane = make(PLANE, start_now=True)
    assert plane.command(C.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 270.0)[0].result == C.MAV_RESULT_FAILED
    plane.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.PLANE_MODES["GUIDED"])
    assert plane.command(C.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 400.0)[0].result == C.MAV_RESULT_DENIED
    assert plane.command(C.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 270.0)[0].result == C.MAV_RESULT_ACCEPTED
    plane.run(20.0)
    assert math.degrees(plane.vehicle.autopilot.state.heading_rad) == pytest.approx(-90.0, abs=1e-6)
    copter = make()
    assert copter.command(C.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 270.0)[0].result == C.MAV_RESULT_UNSUPPORTED


def test_plane_reposition_circles_the_point():
    link = make(PLANE, start_now=True)
    lat, lon, _ = link.vehicle.to_geodetic(1000.0, 1000.0, 0.0)
    ack, = link.send(CommandInt(target_system=1, target_component=1, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_DO_REPOSITION, current=0, autocontinue=0, param1=-1,
                                param2=C.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, param3=0, param4=0, x=lat, y=lon, z=150.0))
    assert ack.result == C.MAV_RESULT_ACCEPTED
    link.run(150.0)
    radii = []
    for _ in range(60):
        link.run(1.0)
        s = link.vehicle.autopilot.state
        radii.append(math.hypot(s.north_m - 1000.0, s.east_m - 1000.0))
    assert 60.0 < min(radii) and max(radii) < 160.0
    assert link.vehicle.autopilot.state.alt_m == pytest.approx(150.0, abs=0.5)


def test_rtl_copter_lands_at_home_and_disarms():
    link = make(start_now=True)
    link.run(20.0)
    link.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.COPTER_MODES["RTL"])
    link.run(120.0)
    ap = link.vehicle.autopilot
    assert ap.landed and not ap.armed
    assert (ap.state.north_m, ap.state.east_m, ap.state.alt_m) == pytest.approx((0.0, 0.0, 0.0), abs=2.0)


def test_auto_mission_reports_each_item_and_current():
    link = make(start_now=True)
    records = link.run(200.0)
    reached = [r.seq for r in records if isinstance(r, MissionItemReached)]
    assert reached == [1, 2]
    last = link.latest(MissionCurrent, records)
    assert (last.seq, last.total, last.mission_state) == (2, 2, C.MISSION_STATE_COMPLETE)
    s = link.vehicle.autopilot.state
    assert (s.north_m, s.east_m, s.alt_m) == pytest.approx((600.0, 600.0, 60.0), abs=0.5)


def test_do_change_speed_slows_the_copter_within_limits():
    link = make(start_now=True)
    assert link.command(C.MAV_CMD_DO_CHANGE_SPEED, 1, 4.0)[0].result == C.MAV_RESULT_ACCEPTED
    link.run(5.0)
    assert link.vehicle.autopilot.state.ground_speed_m_s == pytest.approx(4.0, abs=1e-6)


def test_params_list_set_and_refuse():
    link = make()
    values = link.send(ParamRequestList(target_system=1, target_component=1))
    assert len(values) == values[0].param_count and {v.param_index for v in values} == set(range(len(values)))
    reply, = link.send(ParamSet(target_system=1, target_component=1, param_id="WPNAV_SPEED", param_value=800.0))
    assert reply.param_value == 800.0 and link.vehicle.autopilot.limits.cruise_speed_m_s == 8.0
    reply, = link.send(ParamSet(target_system=1, target_component=1, param_id="SYSID_THISMAV", param_value=9.0))
    assert reply.param_value == 1.0
    assert link.send(ParamSet(target_system=1, target_component=1, param_id="NO_SUCH_PARAM", param_value=1.0)) == []


def test_message_interval_and_streams_follow_the_boot_clock():
    link = make()
    ack, = link.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 100_000)
    assert ack.result == C.MAV_RESULT_ACCEPTED
    positions = [r for r in link.run(2.0) if isinstance(r, GlobalPositionInt)]
    assert len(positions) in (20, 21)
    assert np.allclose(np.diff([p.time_boot_ms for p in positions]), 100)
    assert link.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, 30_000, 1000)[0].result == C.MAV_RESULT_DENIED


def test_adsb_reports_are_the_scripted_tracks():
    link = make(start_now=True)
    records = link.run(10.0)
    reports = [r for r in records if isinstance(r, AdsbVehicle)]
    assert len(reports) == 2 * 2 * 10 or len(reports) == 2 * 21
    last = [r for r in reports if r.icao_address == 0xA1B2C3][-1]
    north, east, alt = link.vehicle.to_local(last.lat_deg, last.lon_deg, last.altitude_m)
    intruder = link.vehicle.scenario.intruders[0]
    assert (north, east, alt) == pytest.approx(intruder.position_at(link.vehicle.t_s), abs=0.02)


def test_sensor_model_is_seeded():
    from companion.core.sensing import SensorParams
    sensor = SensorParams(position_sigma_m=5.0, velocity_sigma_m_s=0.5, dropout=0.3, latency_s=1.0)
    runs = []
    for seed in (7, 7, 8):
        link = make(start_now=True, sensor=sensor, seed=seed)
        runs.append([(r.icao_address, r.lat_deg, r.lon_deg) for r in link.run(20.0) if isinstance(r, AdsbVehicle)])
    assert runs[0] == runs[1] and runs[0] != runs[2]
    assert 0.5 * 80 < len(runs[0]) < 0.9 * 80  # ~30 % of 2 x 40 reports lost


def test_trace_follows_vehicle_limits_and_intruder_tracks():
    for path in (COPTER, PLANE):
        scenario = load_scenario(path)
        link = make(path, start_now=True)
        link.run(40.0)
        link.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.mode_table(scenario.ownship.vehicle)["GUIDED"])
        lat, lon, _ = link.vehicle.to_geodetic(-800.0, 300.0, 0.0)
        link.send(CommandInt(target_system=1, target_component=1, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_DO_REPOSITION, current=0, autocontinue=0, param1=-1, param2=1, param3=0, param4=0,
                             x=lat, y=lon, z=90.0))
        link.run(60.0)
        rows = np.array(link.vehicle.trace_rows)
        t, own, intruders = rows[:, 0], rows[:, 1:4], rows[:, 4:]
        dt = scenario.simulation.dt_s
        assert np.allclose(np.diff(t), dt)
        v = np.diff(own, axis=0) / dt
        horizontal = np.hypot(v[:, 0], v[:, 1])
        own_limits = scenario.ownship
        assert horizontal.max() <= own_limits.speed_m_s + 1e-6
        assert np.abs(v[:, 2]).max() <= own_limits.max_climb_rate_m_s + 1e-6
        if own_limits.vehicle == "plane":
            course = np.arctan2(v[:, 1], v[:, 0])
            turn = np.abs((np.diff(course) + np.pi) % (2 * np.pi) - np.pi) / dt
            assert turn.max() <= math.radians(own_limits.max_turn_rate_deg_s) + 1e-6
        else:
            accel = np.hypot(*np.diff(v[:, :2], axis=0).T) / dt
            assert accel.max() <= own_limits.max_accel_m_s2 + 1e-6
        for k, intruder in enumerate(scenario.intruders):
            expected = np.array([intruder.position_at(ti) for ti in t])
            assert np.allclose(intruders[:, 3 * k:3 * k + 3], expected, atol=1e-9)


def test_handle_never_raises_on_odd_values():
    link = make(start_now=True)
    nan, inf = math.nan, math.inf
    odd = [
        CommandLong(target_system=1, target_component=1, command=C.MAV_CMD_DO_SET_MODE, confirmation=0, param1=nan, param2=nan),
        CommandLong(target_system=1, target_component=1, command=C.MAV_CMD_MISSION_START, confirmation=0, param1=inf),
        CommandLong(target_system=1, target_component=1, command=C.MAV_CMD_REQUEST_MESSAGE, confirmation=0, param1=nan),
        CommandLong(target_system=1, target_component=1, command=C.MAV_CMD_SET_MESSAGE_INTERVAL, confirmation=0, param1=inf, param2=nan),
        CommandLong(target_system=1, target_component=1, command=C.MAV_CMD_DO_SET_MISSION_CURRENT, confirmation=0, param1=nan),
        CommandInt(target_system=1, target_component=1, frame=99, command=C.MAV_CMD_DO_REPOSITION, current=0, autocontinue=0, param1=-1, param2=1, param3=0, param4=0, x=1e9, y=1e9, z=nan),
        SetPositionTargetGlobalInt(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=99, type_mask=0, lat_deg=91.0, lon_deg=500.0, alt_m=nan),
        SetPositionTargetLocalNed(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_LOCAL_NED, type_mask=0, north_m=nan, east_m=inf, down_m=3e38),
        ParamSet(target_system=1, target_component=1, param_id="WPNAV_SPEED", param_value=nan),
    ]
    link.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.COPTER_MODES["GUIDED"])
    for record in odd:
        link.send(record)
    link.run(5.0)
    s = link.vehicle.autopilot.state
    assert all(math.isfinite(v) for v in (s.north_m, s.east_m, s.alt_m, s.heading_rad))
    assert isinstance(link.send(ParamRequestList(target_system=1, target_component=1))[0], ParamValue)


def test_request_data_stream_sets_group_rates():
    from companion.protocol import Attitude, RequestDataStream
    link = make()
    link.send(RequestDataStream(target_system=1, target_component=1, req_stream_id=10, req_message_rate=2, start_stop=1))  # EXTRA1 (ATTITUDE) at 2 Hz
    assert len([r for r in link.run(5.0) if isinstance(r, Attitude)]) in (10, 11)
    link.send(RequestDataStream(target_system=1, target_component=1, req_stream_id=0, req_message_rate=0, start_stop=0))  # all off
    records = link.run(3.0)
    assert not any(isinstance(r, (Attitude, GlobalPositionInt)) for r in records)
    assert any(isinstance(r, Heartbeat) for r in records)


def test_acceleration_only_target_keeps_the_present_target():
    link = make(start_now=True)
    link.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.COPTER_MODES["GUIDED"])
    link.send(SetPositionTargetLocalNed(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_LOCAL_NED, type_mask=IGNORE_ALL_BUT_POSITION, north_m=0.0, east_m=300.0, down_m=-50.0))
    link.run(5.0)
    link.send(SetPositionTargetLocalNed(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_LOCAL_NED, type_mask=0b110000111111, accel_north_m_s2=1.0))
    link.run(60.0)
    s = link.vehicle.autopilot.state
    assert (s.north_m, s.east_m) == pytest.approx((0.0, 300.0), abs=0.5)


def test_plane_reposition_outside_guided_needs_the_flag():
    link = make(PLANE, start_now=True)
    lat, lon, _ = link.vehicle.to_geodetic(500.0, 0.0, 0.0)
    ack, = link.send(CommandInt(target_system=1, target_component=1, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_DO_REPOSITION, current=0, autocontinue=0, param1=-1, param2=0, param3=0, param4=0,
                                x=lat, y=lon, z=100.0))
    assert ack.result == C.MAV_RESULT_FAILED and link.vehicle.autopilot.mode is Mode.MISSION


def test_message_intervals_are_per_client():
    vehicle = SimVehicle(load_scenario(COPTER), SimOptions(epoch_unix_s=0.0))
    codec = MavlinkCodec(1, 1)

    def handle(record, peer):
        inbound = codec.feed(MavlinkCodec(255, 190).encode(record))[0]
        return vehicle.handle(inbound, peer, 0.0)

    handle(CommandLong(target_system=1, target_component=1, command=C.MAV_CMD_SET_MESSAGE_INTERVAL, confirmation=0, param1=33, param2=-1), "companion")
    handle(CommandLong(target_system=1, target_component=1, command=C.MAV_CMD_SET_MESSAGE_INTERVAL, confirmation=0, param1=246, param2=1_000_000), "gcs")
    handle(CommandLong(target_system=1, target_component=1, command=C.MAV_CMD_SET_MESSAGE_INTERVAL, confirmation=0, param1=246, param2=100_000), "router")
    out = vehicle.advance(2.0, 2.0)
    positions = [o for o in out if isinstance(o.record, GlobalPositionInt)]
    assert positions and all(o.peer is None and o.exclude == {"companion"} for o in positions)
    adsb_gcs = [o for o in out if isinstance(o.record, AdsbVehicle) and o.peer == "gcs"]
    adsb_router = [o for o in out if isinstance(o.record, AdsbVehicle) and o.peer == "router"]
    adsb_all = [o for o in out if isinstance(o.record, AdsbVehicle) and o.peer is None]
    assert len(adsb_gcs) == 2 * 3 and len(adsb_all) == 2 * 5  # 1 Hz for the gcs, 2 Hz for the others
    assert len(adsb_router) == 2 * 5  # asked for 10 Hz: no faster than the receiver's 2 Hz (SIM_ADSB_RATE)
    assert all(o.exclude == {"gcs", "router"} for o in adsb_all)
    ack, = handle(CommandLong(target_system=1, target_component=1, command=C.MAV_CMD_GET_MESSAGE_INTERVAL, confirmation=0, param1=246), "gcs")[1:]
    assert ack.record.interval_us == 1_000_000
    handle(CommandLong(target_system=1, target_component=1, command=C.MAV_CMD_SET_MESSAGE_INTERVAL, confirmation=0, param1=33, param2=0), "companion")  # back to the default
    out = vehicle.advance(3.0, 3.0)
    assert all(o.exclude == frozenset() for o in out if isinstance(o.record, GlobalPositionInt))


def test_sim_start_cannot_be_undone():
    link = make()
    assert link.send(ParamSet(target_system=1, target_component=1, param_id="SIM_START", param_value=1.0))[0].param_value == 1.0
    assert link.send(ParamSet(target_system=1, target_component=1, param_id="SIM_START", param_value=0.0))[0].param_value == 1.0
    link.run(1.0)
    assert link.vehicle.started and link.vehicle.t_s > 0.9


def test_a_daemon_style_avoidance_and_rejoin():
    """GUIDED, velocity + yaw targets in GLOBAL_INT (as the companion sends), then back to AUTO at an item."""
    from companion.protocol import MissionSetCurrent
    link = make(start_now=True)
    link.run(10.0)
    link.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.COPTER_MODES["GUIDED"])
    mask = 0b100111000111  # ignore position, acceleration and yaw rate
    for _ in range(10):
        link.send(SetPositionTargetGlobalInt(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_GLOBAL_INT, type_mask=mask, lat_deg=0, lon_deg=0, alt_m=0,
                                             velocity_north_m_s=0.0, velocity_east_m_s=10.0, velocity_down_m_s=0.0, accel_north_m_s2=0, accel_east_m_s2=0, accel_down_m_s2=0, yaw_rad=math.pi / 2, yaw_rate_rad_s=0.0))
        link.run(1.0)
    s = link.vehicle.autopilot.state
    assert s.velocity_east_m_s == pytest.approx(10.0, abs=1e-6) and s.heading_rad == pytest.approx(math.pi / 2)
    assert s.alt_m == pytest.approx(50.0, abs=1e-6)
    link.send(MissionSetCurrent(target_system=1, target_component=1, seq=1))
    link.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.COPTER_MODES["AUTO"])
    records = link.run(120.0)
    assert [r.seq for r in records if isinstance(r, MissionItemReached)] == [1, 2]


def test_copter_yaw_rate_target_spins_in_place():
    link = make(start_now=True)
    link.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.COPTER_MODES["GUIDED"])
    link.run(8.0)  # brake to a hover
    s = link.vehicle.autopilot.state
    mask = IGNORE_ALL_BUT_POSITION & ~C.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    link.send(SetPositionTargetLocalNed(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_LOCAL_NED, type_mask=mask, north_m=s.north_m, east_m=s.east_m, down_m=-s.alt_m,
                                        yaw_rate_rad_s=math.radians(30)))
    before = link.vehicle.autopilot.state.heading_rad
    link.run(2.0)
    turned = (link.vehicle.autopilot.state.heading_rad - before + math.pi) % (2 * math.pi) - math.pi
    assert math.degrees(turned) == pytest.approx(60.0, abs=3.1)  # 30 deg/s for 2 s (one step either way)


def test_nav_controller_output_and_position_target_report_the_guided_point():
    from companion.protocol import NavControllerOutput, PositionTargetGlobalInt
    link = make(start_now=True)
    link.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.COPTER_MODES["GUIDED"])
    lat, lon, _ = link.vehicle.to_geodetic(0.0, 400.0, 0.0)
    link.send(SetPositionTargetGlobalInt(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, type_mask=IGNORE_ALL_BUT_POSITION,
                                         lat_deg=lat, lon_deg=lon, alt_m=50.0))
    records = link.run(3.0)
    nav = link.latest(NavControllerOutput, records)
    s = link.vehicle.autopilot.state
    assert nav.wp_distance_m == round(math.hypot(s.north_m, 400.0 - s.east_m))
    assert nav.target_bearing_deg == pytest.approx(round(math.degrees(math.atan2(400.0 - s.east_m, -s.north_m))))
    target = link.latest(PositionTargetGlobalInt, records)
    assert (target.lat_deg, target.lon_deg) == pytest.approx((lat, lon), abs=1e-7)
    link.command(C.MAV_CMD_DO_SET_MODE, 1, ardupilot.COPTER_MODES["AUTO"])
    assert not any(isinstance(r, PositionTargetGlobalInt) for r in link.run(3.0)[5:])


def test_ownship_icao_parameter_and_optional_own_adsb_report():
    import dataclasses
    scenario = load_scenario(COPTER)
    scenario = dataclasses.replace(scenario, ownship=dataclasses.replace(scenario.ownship, icao="C0FFEE"))
    plain = Link(SimVehicle(scenario, SimOptions(start_now=True, epoch_unix_s=0.0)))
    value, = plain.send(ParamSet(target_system=1, target_component=1, param_id="ADSB_ICAO_ID", param_value=5.0))
    assert value.param_value == 0xC0FFEE  # read-only
    assert 0xC0FFEE not in {r.icao_address for r in plain.run(2.0) if isinstance(r, AdsbVehicle)}
    own = Link(SimVehicle(scenario, SimOptions(start_now=True, epoch_unix_s=0.0, adsb_ownship=True)))
    reports = [r for r in own.run(2.0) if isinstance(r, AdsbVehicle) and r.icao_address == 0xC0FFEE]
    assert reports and reports[-1].emitter_type == C.ADSB_EMITTER_TYPE_UAV
    assert reports[-1].horizontal_velocity_m_s == pytest.approx(10.0)


@pytest.mark.parametrize("path", [COPTER, PLANE])
def test_grounded_start_arm_and_mission_start_flies_the_route(path):
    link = make(path, start_grounded=True)
    assert len(link.vehicle.mission.items) == 2 + len(load_scenario(path).ownship.waypoints)  # home, takeoff, route
    link.run(3.0)
    assert link.vehicle.autopilot.state.alt_m == 0.0 and link.vehicle.t_s > 0  # the clock runs on the ground
    link.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    ack, *_ = link.command(C.MAV_CMD_MISSION_START)
    assert ack.result == C.MAV_RESULT_ACCEPTED
    records = link.run(200.0)
    reached = [r.seq for r in records if isinstance(r, MissionItemReached)]
    assert reached[:2] == [1, 2]  # the takeoff, then the first waypoint
    assert link.vehicle.autopilot.flying


def test_plane_reposition_radius_and_direction():
    link = make(PLANE, start_now=True)
    lat, lon, _ = link.vehicle.to_geodetic(2000.0, 0.0, 0.0)
    link.send(CommandInt(target_system=1, target_component=1, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_DO_REPOSITION, current=0, autocontinue=0, param1=-1,
                         param2=C.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, param3=300.0, param4=1.0, x=lat, y=lon, z=120.0))
    link.run(200.0)
    samples = []
    for _ in range(40):
        link.run(1.0)
        s = link.vehicle.autopilot.state
        samples.append((math.hypot(s.north_m - 2000.0, s.east_m), math.atan2(s.east_m, s.north_m - 2000.0)))
    assert all(250 < r < 350 for r, _ in samples)
    turning = [(b - a + math.pi) % (2 * math.pi) - math.pi for (_, a), (_, b) in zip(samples, samples[1:])]
    assert all(t < 0 for t in turning)  # counter-clockwise seen from above: bearing from the centre decreases

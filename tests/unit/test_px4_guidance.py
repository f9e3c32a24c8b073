"""Guidance and session with ``autopilot = "px4"``: OFFBOARD/MISSION, PX4's DO_SET_MODE, velocity for
every vehicle, item 0 flown; and MAVSDK's plugin objects mapped to the records a MAVLink link decodes."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import pytest

from companion.daemon.guidance import GuidanceConfig, Phase
from companion.daemon.guidance_commands import VELOCITY_YAW_MASK
from companion.daemon.mavsdk_link import mavsdk_url
from companion.daemon.session import Session, SessionConfig
from companion.protocol import (
    CommandInt,
    CommandLong,
    Inbound,
    MissionCount,
    MissionSetCurrent,
    ParamRequestRead,
    ParamValue,
    SetPositionTargetGlobalInt,
    StatusText,
    px4,
)
from companion.protocol import constants as C
from companion.protocol import mavsdk_records as R
from companion.protocol.endpoints import ConnectionStringError
from tests.unit.guidance_helpers import HOLD, MISSION, OFFBOARD, ORIGIN, ScriptedResolver, make_px4, of, run, set_modes


@pytest.mark.parametrize("vehicle", ["plane", "copter"])
def test_px4_conflict_is_offboard_velocity_and_yaw_then_mission_at_the_leg_item(vehicle):
    g, resolver = make_px4(vehicle)
    resolver.avoiding, resolver.heading_rad = True, math.radians(40.0)
    out = run(g, 0.0, 1.0)
    assert set_modes(out) == ["OFFBOARD"]
    sm = of(out, CommandLong, C.MAV_CMD_DO_SET_MODE)[0]
    assert (sm.param1, sm.param2, sm.param3) == (C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4.MAIN_MODE_OFFBOARD, 0)
    setpoints = of(out, SetPositionTargetGlobalInt)
    assert len(setpoints) >= 4 and all(s.type_mask == VELOCITY_YAW_MASK for s in setpoints)
    assert not of(out, CommandInt)  # a plane too: PX4 takes no GUIDED_CHANGE_HEADING
    assert setpoints[-1].velocity_north_m_s == pytest.approx(20.0 * math.cos(math.radians(40.0)))
    assert setpoints[-1].yaw_rad == pytest.approx(math.radians(40.0))
    g.on_heartbeat(OFFBOARD, True, 1.0)
    resolver.avoiding = False
    out = run(g, 1.0, 4.0)
    assert set_modes(out) == ["MISSION"]
    sm = of(out, CommandLong, C.MAV_CMD_DO_SET_MODE)[0]
    assert (sm.param2, sm.param3) == (px4.MAIN_MODE_AUTO, px4.SUB_MODE_AUTO_MISSION)
    assert [r.seq for r in of(out, MissionSetCurrent)] == [0]  # item 0 is a waypoint on PX4, resumed at
    g.on_heartbeat(MISSION, True, 4.0)
    assert g.phase == Phase.MONITOR and g.auto_returns == 1


def test_px4_failsafe_hold_during_avoidance_stands_down_and_says_so():
    g, resolver = make_px4()
    resolver.avoiding = True
    run(g, 0.0, 0.5)
    g.on_heartbeat(OFFBOARD, True, 0.5)
    out = g.on_heartbeat(HOLD, True, 1.5)  # the offboard stream stopped: PX4 went to Hold
    assert g.phase == Phase.STOOD_DOWN
    assert any("HOLD" in r.text for r in out if hasattr(r, "text"))


def test_px4_session_reads_px4s_avoidance_param_and_counts_item_0_as_a_waypoint():
    cfg = GuidanceConfig(vehicle="plane", speed_m_s=20.0, turn_rate_rad_s=math.radians(15.0), autopilot="px4")
    s = Session(SessionConfig(), cfg, ScriptedResolver(), ORIGIN)
    hb = R.heartbeat("MISSION", True, "plane")
    out = s.handle(Inbound(1, 1, hb), 0.0) + s.tick(0.0)
    assert [r.param_id for r in out if isinstance(r, ParamRequestRead)] == ["NAV_TRAFF_AVOID"]  # no AVD_*
    pos = SimpleNamespace(latitude_deg=52.0, longitude_deg=4.0, absolute_altitude_m=120.0, relative_altitude_m=120.0)
    s.handle(Inbound(1, 1, R.global_position(1000, pos, None, 0.0)), 0.0)
    s.handle(Inbound(1, 1, MissionCount(target_system=0, target_component=0, count=2, mission_type=C.MAV_MISSION_TYPE_MISSION)), 0.0)
    for seq, north_m in ((0, 3000.0), (1, 3500.0)):
        item = SimpleNamespace(seq=seq, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_NAV_WAYPOINT,
                               current=int(seq == 0), autocontinue=1, param1=0.0, param2=0.0, param3=0.0, param4=0.0,
                               x=int((52.0 + north_m / 111_250.0) * 1e7), y=40_000_000, z=120.0, mission_type=0)
        s.handle(Inbound(1, 1, R.mission_item(item)), 0.0)
    assert [i.seq for i in s.guidance.mission] == [0, 1]
    assert s.guidance.mission[0].north_m == pytest.approx(3000.0, abs=30.0)
    assert s.guidance.mission[0].alt_m == pytest.approx(120.0)


def test_flight_mode_names_map_to_px4_custom_modes_and_back():
    for name in ("MISSION", "HOLD", "OFFBOARD", "RETURN_TO_LAUNCH", "LAND", "TAKEOFF", "POSCTL"):
        custom = R.flight_mode_custom_mode(name)
        assert px4.custom_mode_name(custom) == ("RTL" if name == "RETURN_TO_LAUNCH" else name)
    assert R.flight_mode_custom_mode("UNKNOWN") == 0
    hb = R.heartbeat("OFFBOARD", False, "copter")
    assert (hb.autopilot, hb.type, hb.custom_mode) == (px4.MAV_AUTOPILOT_PX4, C.MAV_TYPE_QUADROTOR, OFFBOARD)
    assert not hb.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED
    assert R.heartbeat("MISSION", True, "plane").base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED


def adsb(**kw):
    base = dict(icao_address=0xA1B2C3, latitude_deg=52.1, longitude_deg=4.3, altitude_type=1,
                absolute_altitude_m=120.0, heading_deg=243.4, horizontal_velocity_m_s=13.4, vertical_velocity_m_s=0.0,
                callsign="INTR1 ", emitter_type=1, squawk=1200, tslc_s=0)
    return SimpleNamespace(**(base | kw))


def test_transponder_vehicle_gets_the_flags_its_finite_values_earn():
    full = R.adsb_vehicle(adsb())
    assert full.flags & C.ADSB_FLAGS_VALID_COORDS and full.flags & C.ADSB_FLAGS_VALID_HEADING
    assert full.callsign == "INTR1" and full.altitude_m == 120.0 and full.icao_address == 0xA1B2C3
    blind = R.adsb_vehicle(adsb(latitude_deg=math.nan, heading_deg=math.nan, vertical_velocity_m_s=math.inf))
    assert not blind.flags & (C.ADSB_FLAGS_VALID_COORDS | C.ADSB_FLAGS_VALID_HEADING
                              | C.ADSB_FLAGS_VERTICAL_VELOCITY_VALID)
    assert blind.vertical_velocity_m_s == 0.0


def test_mission_progress_states_and_attitude_clock():
    assert R.mission_current(0, 3, True).mission_state == C.MISSION_STATE_ACTIVE
    assert R.mission_current(1, 3, False).mission_state == C.MISSION_STATE_PAUSED
    assert R.mission_current(3, 3, True).mission_state == C.MISSION_STATE_COMPLETE
    assert R.mission_current(0, 0, False).mission_state == C.MISSION_STATE_NO_MISSION
    euler = SimpleNamespace(roll_deg=10.0, pitch_deg=0.0, yaw_deg=90.0, timestamp_us=12_345_000)
    att = R.attitude(euler)
    assert att.time_boot_ms == 12_345 and att.yaw_rad == pytest.approx(math.pi / 2)


def test_connection_strings_become_mavsdk_urls():
    assert mavsdk_url("udpin:0.0.0.0:14540") == "udpin://0.0.0.0:14540"
    assert mavsdk_url("udpout:127.0.0.1:14580") == "udpout://127.0.0.1:14580"
    assert mavsdk_url("tcp:10.0.0.2:5760") == "tcpout://10.0.0.2:5760"
    assert mavsdk_url("/dev/ttyACM0,921600") == "serial:///dev/ttyACM0:921600"
    assert mavsdk_url("serial:///dev/ttyS1:57600") == "serial:///dev/ttyS1:57600"
    with pytest.raises(ConnectionStringError, match="ftp"):
        mavsdk_url("ftp://x:1")
    with pytest.raises(ConnectionStringError):
        mavsdk_url("udpin:nohostport")


def test_config_link_autopilot(tmp_path):
    from companion.config.schema import ConfigError
    from companion.daemon.config import load_config

    good = tmp_path / "v.toml"
    good.write_text('[link]\nautopilot = "px4"\n[vehicle]\ntype = "copter"\nspeed_m_s = 10.0\n')
    assert load_config(good).autopilot == "px4"
    assert dataclasses.replace(load_config(good).guidance, autopilot="ardupilot").autopilot == "ardupilot"
    bad = tmp_path / "bad.toml"
    bad.write_text('[link]\nautopilot = "inav"\n[vehicle]\ntype = "copter"\nspeed_m_s = 10.0\n')
    with pytest.raises(ConfigError, match="link.autopilot"):
        load_config(bad)


@pytest.mark.parametrize("value, policy, warned, fatal", [(1.0, "warn", False, False), (2.0, "warn", True, False),
                                                         (4.0, "refuse", True, True), (3.0, "ignore", False, False)])
def test_px4s_own_traffic_avoidance_taking_the_vehicle_is_warned_of_or_refused(value, policy, warned, fatal):
    cfg = GuidanceConfig(vehicle="copter", speed_m_s=10.0, turn_rate_rad_s=0.3, autopilot="px4")
    s = Session(SessionConfig(onboard_avoidance=policy), cfg, ScriptedResolver(), ORIGIN)
    s.handle(Inbound(1, 1, R.heartbeat("MISSION", True, "copter")), 0.0)
    s.handle(Inbound(1, 1, ParamValue(param_id="NAV_TRAFF_AVOID", param_value=value, param_type=C.MAV_PARAM_TYPE_INT32)), 0.0)
    texts = [r.text for r in s.tick(0.1) if isinstance(r, StatusText)]
    assert ("DAA: NAV_TRAFF_AVOID>=2 overrides us" in texts) == warned
    assert (s.fatal is not None) == fatal
    assert not fatal or "NAV_TRAFF_AVOID" in s.fatal

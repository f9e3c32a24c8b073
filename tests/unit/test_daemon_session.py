"""The daemon's pure MAVLink session: discovery, stream requests, AVD_* checks, silence, reboot."""


import pytest

from companion.protocol import (
    CommandLong,
    GlobalPositionInt,
    Heartbeat,
    MissionCount,
    MissionCurrent,
    MissionItemInt,
    MissionRequestInt,
    MissionRequestList,
    ParamRequestRead,
    ParamValue,
    StatusText,
)
from companion.protocol import constants as C
from tests.unit.session_helpers import AP, feed, hb, make


def test_finds_the_autopilot_not_a_ground_station_and_asks_for_streams_params_and_mission():
    s = make()
    feed(s, Heartbeat(type=C.MAV_TYPE_GCS, autopilot=C.MAV_AUTOPILOT_INVALID), 0.0, src=(255, 190))
    assert s.target is None
    feed(s, hb(), 0.0)
    assert s.target == AP
    out = s.tick(0.0)
    intervals = {int(r.param1): r.param2 for r in out if isinstance(r, CommandLong)
                 and r.command == C.MAV_CMD_SET_MESSAGE_INTERVAL}
    assert intervals[33] == 100_000  # GLOBAL_POSITION_INT at 10 Hz
    asked = [int(r.param1) for r in out if isinstance(r, CommandLong) and r.command == C.MAV_CMD_GET_MESSAGE_INTERVAL]
    assert asked == [246]  # what ADSB_VEHICLE rate do we get? (ArduCopter's default on a telemetry port is 0)
    assert {r.param_id for r in out if isinstance(r, ParamRequestRead)} == {"AVD_ENABLE", "AVD_F_ACTION",
                                                                            "AVD_F_RCVRY", "ADSB_TYPE",
                                                                            "ADSB_LIST_RADIUS", "ADSB_ICAO_ID"}
    assert any(isinstance(r, MissionRequestList) for r in out)
    assert any(isinstance(r, Heartbeat) and r.type == 18 for r in out)  # MAV_TYPE_ONBOARD_CONTROLLER


def test_mission_download_item_by_item():
    s = make()
    feed(s, hb(), 0.0)
    s.tick(0.0)
    out = feed(s, MissionCount(target_system=1, target_component=191, count=2), 0.1)
    assert [r.seq for r in out if isinstance(r, MissionRequestInt)] == [0]
    out = feed(s, MissionItemInt(target_system=1, target_component=191, seq=0, frame=C.MAV_FRAME_GLOBAL, x=52.0, y=4.0, z=0.0), 0.2)
    assert [r.seq for r in out if isinstance(r, MissionRequestInt)] == [1]
    feed(s, MissionItemInt(target_system=1, target_component=191, seq=1, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x=52.01, y=4.0, z=100.0), 0.3)
    assert len(s.mission_items) == 2


@pytest.mark.parametrize("policy, action, fatal", [("warn", 3, False), ("refuse", 3, True), ("refuse", 1, False),
                                                   ("ignore", 3, False)])
def test_onboard_avoidance_parameters_warn_or_refuse(policy, action, fatal):
    s = make(onboard_avoidance=policy)
    feed(s, hb(), 0.0)
    feed(s, ParamValue(param_id="AVD_ENABLE", param_value=1.0), 0.1)
    feed(s, ParamValue(param_id="AVD_F_ACTION", param_value=float(action)), 0.1)
    feed(s, ParamValue(param_id="AVD_F_RCVRY", param_value=1.0), 0.1)  # resume the previous mode: our GUIDED
    feed(s, ParamValue(param_id="AVD_F_RCVRY", param_value=1.0), 0.15)  # a repeated answer is not said again
    assert (s.fatal is not None) == fatal
    warned = [r for r in s.tick(0.2) if isinstance(r, StatusText) and "AVD_F_ACTION" in r.text]
    assert len(warned) == (1 if action >= 2 and policy != "ignore" else 0)
    said = [e["text"] for e in s.drain_events() if e["event"] == "onboard_avoidance"]
    assert all("AVD_F_RCVRY=1" in t and "hands the vehicle back to AUTO" in t for t in said)


@pytest.mark.parametrize("configured, value, used, warned", [
    (None, float(0xABC123), 0xABC123, False),  # no vehicle.icao: the autopilot's ADS-B out address is ours
    (None, 0.0, None, False),  # 0: generated at random by the autopilot, not known here
    (None, -1.0, None, False),  # -1: the transponder's own
    (0xABC123, float(0xABC123), 0xABC123, False),
    (0xABC123, float(0x123456), 0xABC123, True),  # the config's kept, and the difference said
])
def test_our_icao_address_is_the_autopilots_adsb_icao_id_unless_the_config_names_one(configured, value, used, warned):
    s = make(own_icao=configured)
    feed(s, hb(), 0.0)
    s.tick(0.0)
    feed(s, ParamValue(param_id="ADSB_ICAO_ID", param_value=value), 0.1)
    assert s.own_icao == used
    events = {e["event"] for e in s.drain_events()}
    assert ("own_icao" in events) == (configured is None and used is not None)
    assert ("own_icao_mismatch" in events) == warned
    said = [r.text for r in s.tick(0.2) if isinstance(r, StatusText) and "icao" in r.text]
    assert bool(said) == warned


def test_an_address_learnt_after_the_traffic_table_is_made_drops_our_own_transponder_from_then_on():
    from companion.protocol import AdsbVehicle

    s = make()
    feed(s, hb(), 0.0)
    feed(s, GlobalPositionInt(time_boot_ms=1_000, lat_deg=52.0, lon_deg=4.0, alt_m=100.0, relative_alt_m=100.0), 0.0)
    assert s.traffic is not None and s.traffic.own_icao is None
    feed(s, ParamValue(param_id="ADSB_ICAO_ID", param_value=float(0xABC123)), 0.1)
    ours = AdsbVehicle(icao_address=0xABC123, lat_deg=52.0, lon_deg=4.0, altitude_m=100.0, flags=0x3)
    feed(s, ours, 0.2)
    assert s.traffic.own_icao == 0xABC123 and s.traffic.dropped["own_icao"] == 1


def test_silence_and_return_are_noticed_and_a_reboot_starts_over():
    s = make()
    feed(s, hb(), 0.0)
    feed(s, GlobalPositionInt(time_boot_ms=50_000, lat_deg=52.0, lon_deg=4.0, alt_m=100.0, relative_alt_m=100.0), 0.0)
    s.tick(0.0)
    assert s.alive
    s.tick(4.0)
    assert not s.alive and s.counters["link_lost"] == 1
    assert s.decide(4.0) == []
    out = feed(s, hb(), 5.0)
    assert s.alive and any(isinstance(r, StatusText) and "back" in r.text for r in out)
    out = feed(s, GlobalPositionInt(time_boot_ms=1_000, lat_deg=52.0, lon_deg=4.0, alt_m=100.0, relative_alt_m=100.0), 5.1)  # time_boot_ms went backwards
    assert s.counters["autopilot_reboots"] == 1
    assert any(isinstance(r, MissionRequestList) for r in s.tick(5.2))


def test_garbage_values_never_raise():
    s = make()
    feed(s, hb(), 0.0)
    for rec in (GlobalPositionInt(time_boot_ms=0, lat_deg=float("nan"), lon_deg=4.0, alt_m=100.0), GlobalPositionInt(time_boot_ms=0, lat_deg=95.0, lon_deg=4.0, alt_m=1.0),
                MissionItemInt(target_system=1, target_component=191, seq=7), MissionCount(target_system=1, target_component=191, count=-1), ParamValue(param_id="\x00", param_value=float("inf"))):
        feed(s, rec, 0.1)
    s.tick(0.2)
    s.decide(0.2)
    assert s.counters["bad_own_position"] == 2


def test_other_systems_positions_are_traffic_and_our_own_echo_is_ignored():
    s = make()
    feed(s, hb(), 0.0)
    feed(s, GlobalPositionInt(time_boot_ms=1_000, lat_deg=52.0, lon_deg=4.0, alt_m=100.0, relative_alt_m=100.0), 0.0)
    feed(s, GlobalPositionInt(time_boot_ms=0, lat_deg=52.005, lon_deg=4.0, alt_m=100.0, relative_alt_m=100.0, velocity_north_m_s=-10.0), 0.1, src=(7, 1))
    feed(s, Heartbeat(type=18, autopilot=8), 0.1, src=(1, 191))  # our own heartbeat, routed back to us
    assert s.traffic.snapshot(1.1).labels == ("sys7",)
    assert s.counters["own_echo"] == 1


def test_a_changed_mission_is_read_again_once_and_total_0_means_not_supported():
    s = make()
    feed(s, hb(), 0.0)
    s.tick(0.0)
    feed(s, MissionCount(target_system=1, target_component=191, count=1), 0.1)
    feed(s, MissionItemInt(target_system=1, target_component=191, seq=0, frame=C.MAV_FRAME_GLOBAL, x=52.0, y=4.0, z=0.0), 0.2)
    assert len(s.mission_items) == 1
    feed(s, MissionCurrent(seq=0, total=0, mission_state=0, mission_mode=0), 0.3)  # old firmware: total not supported
    assert not any(isinstance(r, MissionRequestList) for r in s.tick(0.4))
    feed(s, MissionCurrent(seq=1, total=3, mission_state=C.MISSION_STATE_ACTIVE, mission_mode=1), 0.5)  # someone uploaded 3 items
    assert any(isinstance(r, MissionRequestList) for r in s.tick(0.6))


def test_adsb_before_the_autopilot_is_known_is_counted_not_taken():
    from companion.protocol import AdsbVehicle

    s = make()
    feed(s, AdsbVehicle(icao_address=0xABCDEF, lat_deg=52.0, lon_deg=4.01, flags=0x3), 0.0, src=(9, 1))
    assert s.counters["adsb"] == 1 and s.counters["adsb_before_autopilot"] == 1 and s.traffic is None

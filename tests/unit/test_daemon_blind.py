"""What beside a real autopilot left the daemon blind or unprotected without a word: an ADSB_VEHICLE stream
rate of 0 on its port, ADS-B disabled, a silent feed, a mission uploaded after start-up (or changed, or
cleared), and the positions an autopilot sends before its first GPS fix counted as drops."""

from __future__ import annotations

from companion.daemon import run
from companion.protocol import (
    AdsbVehicle,
    CommandAck,
    CommandLong,
    GlobalPositionInt,
    MessageInterval,
    MissionCount,
    MissionItemInt,
    MissionRequestList,
    ParamValue,
    StatusText,
)
from companion.protocol import constants as C
from tests.unit.session_helpers import feed, hb, make

ADSB = 246


def texts(out):
    return [r.text for r in out if isinstance(r, StatusText)]


def events(s, kind):
    return [e for e in s.drain_events() if e["event"] == kind]


def acked(s, wall, n):
    """The autopilot accepts the ``n`` oldest SET_MESSAGE_INTERVAL asked for (in order, as ArduPilot answers)."""
    out = []
    for _ in range(n):
        out += feed(s, CommandAck(command=C.MAV_CMD_SET_MESSAGE_INTERVAL, result=C.MAV_RESULT_ACCEPTED, progress=0, result_param2=0, target_system=1, target_component=191), wall)
    feed(s, hb(), wall + 2.0)
    return out + s.tick(wall + 2.0)


def asked(out, command):
    return [r for r in out if isinstance(r, CommandLong) and r.command == command]


def started(**kw):
    s = make(**kw)
    feed(s, hb(), 0.0)
    out = s.tick(0.0)
    assert [int(r.param1) for r in asked(out, C.MAV_CMD_GET_MESSAGE_INTERVAL)] == [ADSB]
    acked(s, 0.1, 3)  # position, mission state, home
    return s


def test_an_adsb_stream_that_is_off_is_raised_then_checked_and_its_absence_said_on_every_channel():
    s = started()
    feed(s, MessageInterval(message_id=ADSB, interval_us=-1), 0.3)  # MAVn_ADSB = 0 on this port
    out = s.tick(2.0)
    assert [(int(r.param1), r.param2) for r in asked(out, C.MAV_CMD_SET_MESSAGE_INTERVAL)] == [(ADSB, 40_000.0)]
    out = acked(s, 2.1, 1)
    assert [int(r.param1) for r in asked(out, C.MAV_CMD_GET_MESSAGE_INTERVAL)] == [ADSB]
    feed(s, MessageInterval(message_id=ADSB, interval_us=-1), 4.2)  # still none: refused in silence (or another router eats it)
    feed(s, hb(), 4.3)
    said = texts(s.tick(4.3))
    assert any("NO ADSB_VEHICLE" in t for t in said)
    assert "MAV" in events(s, "adsb_stream_off")[0]["text"]
    assert s.adsb_status() == "stream_off"
    counters = {"codec": {"received": 10, "unknown": 0, "malformed": 0}, "traffic": None,
                "session": dict(s.counters), "adsb": s.adsb_status()}
    assert run.status_summary(counters).endswith("ADSB STREAM_OFF")


def test_a_faster_stream_the_user_set_is_kept_and_not_reported():
    s = started()
    feed(s, MessageInterval(message_id=ADSB, interval_us=20_000), 0.3)  # SRn_ADSB = 50
    out = s.tick(2.0)
    assert not asked(out, C.MAV_CMD_SET_MESSAGE_INTERVAL)
    assert not any("ADSB" in t for t in texts(out)) and s.adsb_interval_us == 20_000


def test_an_autopilot_that_cannot_say_its_interval_is_asked_for_the_rate_all_the_same():
    s = started()
    feed(s, CommandAck(command=C.MAV_CMD_GET_MESSAGE_INTERVAL, result=C.MAV_RESULT_UNSUPPORTED, progress=0, result_param2=0, target_system=1, target_component=191), 0.3)
    out = s.tick(2.0)
    assert [int(r.param1) for r in asked(out, C.MAV_CMD_SET_MESSAGE_INTERVAL)] == [ADSB]


def test_adsb_disabled_on_the_autopilot_is_said():
    s = make()
    feed(s, hb(), 0.0)
    feed(s, ParamValue(param_id="ADSB_TYPE", param_value=0.0), 0.1)
    assert any("ADSB_TYPE=0" in t for t in texts(s.tick(0.2)))
    assert s.adsb_status() == "disabled"


def test_adsb_enabled_later_is_followed_from_the_autopilots_broadcast():
    s = make()
    feed(s, hb(), 0.0)
    feed(s, ParamValue(param_id="ADSB_TYPE", param_value=0.0), 0.1)
    assert s.adsb_status() == "disabled"
    feed(s, ParamValue(param_id="ADSB_TYPE", param_value=1.0), 5.0)  # a ground station set it: ArduPilot broadcasts PARAM_VALUE
    assert s.adsb_status() != "disabled"


def test_a_list_radius_short_of_the_detection_range_is_said():
    s = make()
    feed(s, hb(), 0.0)
    feed(s, ParamValue(param_id="ADSB_LIST_RADIUS", param_value=1000.0), 0.1)  # the resolver looks 2000 m out
    assert any("ADSB_LIST_RADIUS 1000m" in t for t in texts(s.tick(0.2)))
    feed(s, ParamValue(param_id="ADSB_LIST_RADIUS", param_value=10000.0), 0.3)
    assert not any("ADSB_LIST_RADIUS" in t for t in texts(s.tick(0.4)))


def test_no_adsb_for_a_minute_while_armed_is_said_once_per_silence():
    s = make(adsb_silence_s=60.0)
    feed(s, hb(), 0.0)
    said = []
    for k in range(1, 1300):  # 130 s of autopilot time; the wall runs with it
        wall = 0.1 * k
        feed(s, GlobalPositionInt(time_boot_ms=100 * k, lat_deg=52.0, lon_deg=4.0, alt_m=100.0, relative_alt_m=100.0), wall)
        if k % 10 == 0:
            feed(s, hb(), wall)
        if k == 900:  # a report at 90 s, then silence again
            feed(s, AdsbVehicle(icao_address=0xABCDEF, lat_deg=52.001, lon_deg=4.0, altitude_m=100.0, flags=0x3), wall,
                 src=(9, 1))
        said += [(round(wall), t) for t in texts(s.tick(wall)) if "no ADS-B" in t]
    assert [w for w, _ in said] == [60]  # at 60 s, not again before 90 + 60 s
    assert s.counters["adsb_silent"] == 1


def test_silence_on_a_stream_the_autopilot_confirmed_is_an_empty_sky_logged_not_shouted():
    s = started(adsb_silence_s=60.0)
    feed(s, MessageInterval(message_id=ADSB, interval_us=40_000), 0.3)  # it streams to us
    loud = []
    for k in range(4, 700):
        wall = 0.1 * k
        feed(s, GlobalPositionInt(time_boot_ms=100 * k, lat_deg=52.0, lon_deg=4.0, alt_m=100.0, relative_alt_m=100.0), wall)
        if k % 10 == 0:
            feed(s, hb(), wall)
        loud += [t for t in texts(s.tick(wall)) if "ADS-B" in t]
    assert loud == [] and s.adsb_status() in ("ok", "unknown")
    assert [e["interval_us"] for e in events(s, "adsb_quiet")] == [40_000]


def test_positions_before_the_first_fix_are_not_drops_but_zeros_after_it_are():
    s = make()
    feed(s, hb(), 0.0)
    for k in range(5):
        feed(s, GlobalPositionInt(time_boot_ms=100 * k, lat_deg=0.0, lon_deg=0.0, alt_m=0.0, relative_alt_m=0.0), 0.1 * k)
    assert s.counters["own_position_before_fix"] == 5 and s.counters["bad_own_position"] == 0
    feed(s, GlobalPositionInt(time_boot_ms=600, lat_deg=52.0, lon_deg=4.0, alt_m=100.0, relative_alt_m=100.0), 0.6)
    feed(s, GlobalPositionInt(time_boot_ms=700, lat_deg=0.0, lon_deg=0.0, alt_m=0.0, relative_alt_m=0.0), 0.7)
    assert s.counters["bad_own_position"] == 1


def mission(s, wall, n):
    feed(s, MissionCount(target_system=1, target_component=191, count=n), wall)
    for seq in range(n):  # yaw NaN (param4): left to the autopilot, as QGroundControl writes it
        feed(s, MissionItemInt(target_system=1, target_component=191, seq=seq, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_NAV_WAYPOINT,
                               param4=float("nan"), x=52.0 + 0.01 * seq, y=4.0, z=100.0), wall)


def ticked(s, wall):
    feed(s, hb(), wall)  # the autopilot is alive throughout
    return s.tick(wall)


def test_a_mission_uploaded_after_start_up_is_read_and_followed_and_its_absence_said_while_armed():
    s = make(mission_poll_s=10.0)
    feed(s, hb(), 0.0)
    ticked(s, 0.0)
    feed(s, GlobalPositionInt(time_boot_ms=100, lat_deg=52.0, lon_deg=4.0, alt_m=100.0, relative_alt_m=100.0), 0.1)
    mission(s, 0.2, 0)  # nothing on the vehicle yet
    out = ticked(s, 0.3)
    assert any("no mission" in t for t in texts(out))
    assert events(s, "no_mission")
    assert not any("no mission" in t for t in texts(ticked(s, 5.0)))  # said every 30 s, not every turn
    out = ticked(s, 10.5)  # the poll
    assert any(isinstance(r, MissionRequestList) for r in out)
    mission(s, 10.6, 3)  # uploaded meanwhile
    changed = events(s, "mission_changed")
    assert changed and changed[0]["count"] == 3
    assert [i.seq for i in s.guidance.mission] == [0, 1, 2]
    assert not any("no mission" in t for t in texts(ticked(s, 20.0)))
    assert any(isinstance(r, MissionRequestList) for r in ticked(s, 20.7))
    mission(s, 20.8, 3)  # the same again: not news
    assert not events(s, "mission_changed")
    ticked(s, 31.0)
    mission(s, 31.1, 0)  # cleared in flight
    assert events(s, "mission_changed")[0]["count"] == 0 and s.guidance.mission == []
    assert any("no mission" in t for t in texts(ticked(s, 31.2)))


def test_a_stall_of_the_daemon_is_judged_from_scratch():
    s = make()
    feed(s, hb(), 0.0)
    feed(s, GlobalPositionInt(time_boot_ms=100, lat_deg=52.0, lon_deg=4.0, alt_m=100.0, relative_alt_m=100.0), 0.1)
    assert s.fix is not None
    s.stalled(6.0, 5.9)
    assert s.fix is None and s.counters["stalls"] == 1
    assert [e["gap_s"] for e in events(s, "daemon_stalled")] == [5.9]

"""The ADS-B feed checks alone: the interval asked, raised and checked; what is said when traffic cannot reach us."""

from __future__ import annotations

from companion.daemon.adsb_feed import ADSB_VEHICLE_ID, AdsbFeed
from companion.daemon.requests import Requests
from companion.protocol import MessageInterval
from companion.protocol import constants as C


def feed(silence_s=60.0):
    events, said = [], []
    streams = Requests()
    f = AdsbFeed(rate_hz=25.0, silence_s=silence_s, stream_setting="SRn_ADSB", streams=streams,
                 event=lambda wall, kind, **kw: events.append(kind),
                 blind=lambda kind, text, short: said.append(kind))
    f.start((1, 1))
    return f, streams, events, said


def test_it_asks_first_then_raises_a_stream_that_is_off_and_checks_again():
    f, streams, events, said = feed()
    (check,) = f.checks.repeat(0.0, 1.5, 3)[0]
    assert check.command == C.MAV_CMD_GET_MESSAGE_INTERVAL and check.param1 == ADSB_VEHICLE_ID
    f.message_interval(MessageInterval(message_id=ADSB_VEHICLE_ID, interval_us=0), 0.1)
    assert events == ["adsb_stream_raise"] and f.interval_set and not f.checks
    (raise_,) = streams.repeat(0.1, 1.5, 3)[0]
    assert raise_.command == C.MAV_CMD_SET_MESSAGE_INTERVAL and raise_.param2 == 40_000.0
    f.check_interval()  # the session does so on the SET_MESSAGE_INTERVAL ack
    f.message_interval(MessageInterval(message_id=ADSB_VEHICLE_ID, interval_us=0), 0.5)
    assert said == ["adsb_stream_off"] and f.status(None, 0) == "stream_off"


def test_a_faster_rate_the_user_set_is_kept():
    f, streams, events, said = feed()
    f.message_interval(MessageInterval(message_id=ADSB_VEHICLE_ID, interval_us=20_000), 0.1)
    assert events == ["adsb_stream"] and not streams and not said and f.interval_us == 20_000
    f.message_interval(MessageInterval(message_id=ADSB_VEHICLE_ID, interval_us=0), 0.2)  # not asked: ignored
    assert f.interval_us == 20_000


def test_an_autopilot_that_cannot_say_is_asked_for_the_rate_once():
    f, streams, _, _ = feed()
    f.interval_refused()
    assert ADSB_VEHICLE_ID in streams and not f.checks
    del streams[ADSB_VEHICLE_ID]
    f.no_interval_answer()
    assert not streams


def test_parameters_that_keep_traffic_from_us_are_said():
    f, _, _, said = feed()
    f.list_radius(10_000.0, 5000.0)
    f.receiver("ADSB_TYPE", 1.0)
    assert said == []
    f.list_radius(2000.0, 5000.0)
    f.receiver("ADSB_TYPE", 0.0)
    assert said == ["adsb_radius_short", "adsb_disabled"]
    assert f.status(0.0, 10) == "disabled"


def test_a_silence_while_armed_is_said_once_and_a_report_ends_it():
    f, _, events, said = feed(silence_s=60.0)
    f.watch(100.0, "unknown", 0.0)  # the watch starts
    f.watch(159.0, "unknown", 0.0)
    assert said == []
    f.watch(160.0, "unknown", 0.0)
    f.watch(200.0, "silent", 0.0)
    assert said == ["adsb_silent"] and f.status(None, 0) == "silent"
    f.report(201.0)
    assert f.status(None, 1) == "ok"
    f.disarmed()
    assert f.last_report_s is None
    f.interval_us = 40_000  # the autopilot said it streams: an empty sky, logged only
    f.watch(300.0, "ok", 0.0)
    f.watch(360.0, "ok", 0.0)
    assert said == ["adsb_silent"] and events[-1] == "adsb_quiet"


def test_nothing_is_watched_when_the_feed_is_known_off_or_the_watch_is_disabled():
    f, _, _, said = feed(silence_s=0.0)
    f.watch(0.0, "unknown", 0.0)
    f.watch(1000.0, "unknown", 0.0)
    f2, _, _, said2 = feed()
    f2.watch(0.0, "stream_off", 0.0)
    f2.watch(1000.0, "stream_off", 0.0)
    assert said == said2 == []

"""The daemon's traffic table: validity flags, own ICAO, ageing by tslc, expiry, size bound, projection."""

import dataclasses
import math

import numpy as np
import pytest

from companion.core import frames
from companion.daemon.traffic import TrafficTable
from companion.protocol import AdsbVehicle, GlobalPositionInt
from companion.protocol import constants as C
from companion.protocol.memory import link_pair

ORIGIN = frames.Origin.from_degrees(52.0705, 4.3007, 0.0)
VALID = (C.ADSB_FLAGS_VALID_COORDS | C.ADSB_FLAGS_VALID_ALTITUDE | C.ADSB_FLAGS_VALID_VELOCITY
         | C.ADSB_FLAGS_VALID_HEADING | C.ADSB_FLAGS_VERTICAL_VELOCITY_VALID)


def geo(north_m, east_m, alt_m=120.0):
    lat, lon, alt = frames.local_to_geodetic(north_m, east_m, alt_m, ORIGIN)
    return math.degrees(float(lat)), math.degrees(float(lon)), float(alt)


def report(icao=0xA1B2C3, north_m=1000.0, east_m=0.0, alt_m=120.0, heading_deg=270.0, speed_m_s=10.0,
           climb_m_s=0.0, flags=VALID, tslc_s=0):
    lat, lon, alt = geo(north_m, east_m, alt_m)
    return AdsbVehicle(icao_address=icao, lat_deg=lat, lon_deg=lon, altitude_type=C.ADSB_ALTITUDE_TYPE_GEOMETRIC,
                       altitude_m=alt, heading_deg=heading_deg, horizontal_velocity_m_s=speed_m_s,
                       vertical_velocity_m_s=climb_m_s, callsign="INTR1", tslc_s=tslc_s, flags=flags)


def through_wire(rec):
    """The record as the daemon sees it: encoded and decoded by the protocol layer."""
    a, b = link_pair()
    a.send(rec)
    return b.receive()[0].record


def test_valid_report_is_projected_to_the_decision_time():
    table = TrafficTable(ORIGIN)
    assert table.ingest_adsb(through_wire(report(north_m=1000, east_m=500, heading_deg=270, speed_m_s=10,
                                                 climb_m_s=1.0)), now_s=10.0)
    snap = table.snapshot(12.0)
    assert snap.labels == ("A1B2C3",)
    np.testing.assert_allclose(snap.traffic.position_ne_m[0], [1000.0, 480.0], atol=0.05)
    np.testing.assert_allclose(snap.traffic.velocity_ne_m_s[0], [0.0, -10.0], atol=0.01)
    assert snap.traffic.alt_m[0] == pytest.approx(122.0, abs=0.01)
    assert snap.age_s[0] == pytest.approx(2.0)


@pytest.mark.parametrize("missing, reason", [(C.ADSB_FLAGS_VALID_COORDS, "no_valid_coords"),
                                             (C.ADSB_FLAGS_VALID_ALTITUDE, "no_valid_altitude")])
def test_reports_without_valid_position_or_altitude_are_dropped(missing, reason):
    table = TrafficTable(ORIGIN)
    assert not table.ingest_adsb(report(flags=VALID & ~missing), 0.0)
    assert len(table) == 0 and table.dropped[reason] == 1


def test_velocity_only_with_its_flags():
    table = TrafficTable(ORIGIN)
    table.ingest_adsb(report(flags=VALID & ~C.ADSB_FLAGS_VALID_VELOCITY & ~C.ADSB_FLAGS_VERTICAL_VELOCITY_VALID,
                             climb_m_s=3.0), 0.0)
    snap = table.snapshot(0.0)
    np.testing.assert_allclose(snap.traffic.velocity_ne_m_s[0], [0.0, 0.0])
    assert snap.traffic.climb_m_s[0] == 0.0


def test_speed_without_heading_takes_its_direction_from_the_track():
    table = TrafficTable(ORIGIN)
    no_heading = VALID & ~C.ADSB_FLAGS_VALID_HEADING
    table.ingest_adsb(report(north_m=1000, east_m=0, flags=no_heading, heading_deg=None), 0.0)
    table.ingest_adsb(report(north_m=1000, east_m=10, flags=no_heading, heading_deg=None), 1.0)
    v = table.snapshot(1.0).traffic.velocity_ne_m_s[0]
    np.testing.assert_allclose(v, [0.0, 10.0], atol=0.05)


def test_own_icao_and_icao_zero_are_dropped():
    table = TrafficTable(ORIGIN, own_icao=0xABCDEF)
    assert not table.ingest_adsb(report(icao=0xABCDEF), 0.0)
    assert not table.ingest_adsb(report(icao=0), 0.0)
    assert table.dropped["own_icao"] == 1 and table.dropped["icao_zero"] == 1


def test_another_uav_with_an_address_gets_the_vertical_sense_agreed_by_address():
    table = TrafficTable(ORIGIN, own_icao=0xA00000)
    uav = C.ADSB_EMITTER_TYPE_UAV
    for icao, emitter, east_m in ((0x900000, uav, 0.0), (0xB00000, uav, 300.0), (0xC00000, C.ADSB_EMITTER_TYPE_LIGHT,
                                                                                  600.0)):
        rec = dataclasses.replace(report(icao=icao, east_m=east_m), emitter_type=emitter)
        assert table.ingest_adsb(through_wire(rec), 0.0)
    own = GlobalPositionInt(time_boot_ms=0, lat_deg=geo(0, 900)[0], lon_deg=geo(0, 900)[1], alt_m=120.0,
                            relative_alt_m=120.0, velocity_north_m_s=0.0, velocity_east_m_s=0.0,
                            velocity_down_m_s=0.0, heading_deg=0.0)
    table.ingest_position(7, own, 0.0)  # a cooperative MAVLink system: no address to agree by
    snap = table.snapshot(0.5)
    assert snap.labels == ("900000", "B00000", "C00000", "sys7")
    # below a lower address we climb, below a higher one we descend; manned or without an address: our own choice
    assert snap.traffic.vertical_sense.tolist() == [1, -1, 0, 0]
    from companion.core.resolvers import ResolverParams
    from companion.daemon.traffic import within_reach

    near = within_reach(snap, np.array([0.0, 0.0]), 120.0, 20.0, ResolverParams(detection_range_m=1070.0))
    # C00000 beyond range: the senses follow the slots kept
    assert near.labels == ("900000", "B00000", "sys7") and near.traffic.vertical_sense.tolist() == [1, -1, 0]
    assert TrafficTable(ORIGIN).snapshot(0.0).traffic.vertical_sense is None  # our address not known: nothing agreed
    unknown = TrafficTable(ORIGIN)
    unknown.ingest_adsb(dataclasses.replace(report(icao=0x900000), emitter_type=uav), 0.0)
    assert unknown.snapshot(0.5).traffic.vertical_sense is None


def test_tslc_ages_the_report_and_stale_tracks_expire():
    table = TrafficTable(ORIGIN, stale_s=5.0)
    table.ingest_adsb(report(tslc_s=3), 100.0)
    snap = table.snapshot(101.0)
    assert snap.age_s[0] == pytest.approx(4.0)
    # the projection starts from the observation time, 3 s before arrival
    assert snap.traffic.position_ne_m[0, 1] == pytest.approx(-40.0, abs=0.05)
    assert len(table.snapshot(102.5).keys) == 0
    assert table.expired == 1
    assert not table.ingest_adsb(report(tslc_s=6), 200.0)
    assert table.dropped["stale"] == 1


def test_out_of_order_report_does_not_move_the_track_back():
    table = TrafficTable(ORIGIN)
    table.ingest_adsb(report(north_m=1000), 10.0)
    assert table.ingest_adsb(report(north_m=900, tslc_s=2), 11.0)  # taken in; judged by the tracker
    assert table.snapshot(11.0).traffic.position_ne_m[0, 0] == pytest.approx(1000.0, abs=0.1)
    assert table.dropped == {"out_of_order": 1} and table.accepted == 1


def test_bounded_size_drops_the_farthest_first():
    table = TrafficTable(ORIGIN, max_tracks=3)
    lat, lon, _ = geo(0.0, 0.0)
    table.set_ownship(lat, lon)
    for i, d in enumerate([1000, 3000, 2000]):
        table.ingest_adsb(report(icao=i + 1, north_m=d), 0.0)
    assert table.ingest_adsb(report(icao=10, north_m=500), 0.0)  # nearer: the 3000 m one goes
    assert sorted(k[1] for k in table.tracks) == [1, 3, 10]
    assert not table.ingest_adsb(report(icao=11, north_m=9000), 0.0)  # farther than all: not taken
    assert table.dropped["table_full"] == 1 and table.evicted == 1


NAN, INF = float("nan"), float("inf")


@pytest.mark.parametrize("field, value, reason", [
    ("lat_deg", NAN, "not_finite"), ("lon_deg", INF, "not_finite"), ("altitude_m", NAN, "not_finite"),
    ("heading_deg", NAN, "not_finite"), ("horizontal_velocity_m_s", -INF, "not_finite"),
    ("vertical_velocity_m_s", NAN, "not_finite"), ("tslc_s", INF, "not_finite"),
    ("lat_deg", 95.0, "bad_position"), ("lon_deg", -180.5, "bad_position"),
    ("altitude_m", 1e6, "bad_altitude"), ("altitude_m", -1000.0, "bad_altitude"),
    ("horizontal_velocity_m_s", 900.0, "bad_velocity"), ("vertical_velocity_m_s", -700.0, "bad_velocity"),
    ("heading_deg", 400.0, "bad_heading"), ("heading_deg", -1.0, "bad_heading"),
    ("tslc_s", -1.0, "future"), ("tslc_s", 6.0, "stale"), ("icao_address", 0, "icao_zero"),
    ("flags", VALID & ~C.ADSB_FLAGS_VALID_COORDS, "no_valid_coords"),
    ("flags", VALID & ~C.ADSB_FLAGS_VALID_ALTITUDE, "no_valid_altitude")])
def test_absurd_values_are_counted_and_dropped(field, value, reason):
    table = TrafficTable(ORIGIN)
    assert not table.ingest_adsb(dataclasses.replace(report(), **{field: value}), 0.0)
    assert table.dropped == {reason: 1} and len(table) == 0


def test_a_transponder_without_a_fix_reports_no_position():
    table = TrafficTable(ORIGIN)
    assert not table.ingest_adsb(dataclasses.replace(report(), lat_deg=0.0, lon_deg=0.0), 0.0)
    assert table.dropped == {"no_position": 1}


def test_a_report_that_jumps_kilometres_is_dropped_and_the_track_stays():
    table = TrafficTable(ORIGIN)
    table.ingest_adsb(report(north_m=1000), 10.0)
    table.ingest_adsb(report(north_m=9000), 10.5)  # 8 km in 0.5 s
    assert table.dropped == {"jump": 1}
    table.ingest_adsb(report(north_m=995), 11.0)  # the real track goes on
    table.ingest_adsb(report(north_m=-7000), 11.5)  # a second, different jump: not confirmed
    assert table.dropped == {"jump": 2} and table.relocated == 0 and table.accepted == 2
    # still, 1000 m then 995 m: the track halfway from where it was (POSITION_SMOOTHING)
    assert table.snapshot(11.5).traffic.position_ne_m[0, 0] == pytest.approx(997.5, abs=0.5)


def test_a_track_that_really_moved_is_followed_after_two_consistent_reports():
    table = TrafficTable(ORIGIN)
    table.ingest_adsb(report(north_m=1000), 10.0)
    table.ingest_adsb(report(north_m=9000), 10.5)  # applied in one flush with the next: rounds keep the order
    table.ingest_adsb(report(north_m=8995), 11.0)  # agrees with the jumped-to position
    assert table.dropped == {"jump": 1} and table.relocated == 1 and table.accepted == 2
    assert table.snapshot(11.0).traffic.position_ne_m[0, 0] == pytest.approx(8995.0, abs=0.5)


def test_a_jump_after_the_track_went_stale_is_a_new_start():
    table = TrafficTable(ORIGIN, stale_s=5.0)
    table.ingest_adsb(report(north_m=1000), 10.0)
    assert table.ingest_adsb(report(north_m=9000), 16.0)  # the old observation would have expired
    assert not table.dropped and table.relocated == 0


def test_speed_within_reach_and_the_antimeridian_are_not_jumps():
    table = TrafficTable(ORIGIN)
    table.ingest_adsb(report(north_m=1000), 10.0)
    assert table.ingest_adsb(report(north_m=1000 + 590 * 5), 15.0)  # 590 m/s for 5 s: fast, possible
    near = frames.Origin.from_degrees(0.0, 179.9999, 0.0)
    table = TrafficTable(near)
    west = AdsbVehicle(icao_address=5, lat_deg=1.0, lon_deg=179.9999, altitude_m=100.0, flags=VALID)
    east = dataclasses.replace(west, lon_deg=-179.9999)
    assert table.ingest_adsb(west, 0.0) and table.ingest_adsb(east, 1.0)


def test_every_report_is_accepted_or_dropped_for_one_reason():
    table = TrafficTable(ORIGIN, max_tracks=3)
    lat, lon, _ = geo(0.0, 0.0)
    table.set_ownship(lat, lon)
    given = [report(icao=i % 7 + 1, north_m=500 + 700 * (i % 5), tslc_s=i % 3) for i in range(40)]
    given += [dataclasses.replace(report(), altitude_m=NAN), report(icao=1, north_m=50_000), report(icao=0)]
    for i, rec in enumerate(given):
        table.ingest_adsb(rec, 100.0 + 0.1 * i)
    assert table.accepted + sum(table.dropped.values()) == len(given)
    assert len(table) <= 3


def test_global_position_from_another_system_is_cooperative_traffic():
    table = TrafficTable(ORIGIN, ignore_systems={1})
    lat, lon, alt = geo(200.0, 300.0, 80.0)
    rec = GlobalPositionInt(time_boot_ms=0, lat_deg=lat, lon_deg=lon, alt_m=alt, relative_alt_m=80.0, velocity_north_m_s=5.0, velocity_east_m_s=0.0, velocity_down_m_s=-1.0, heading_deg=0.0)
    assert not table.ingest_position(1, rec, 0.0)  # our own autopilot
    assert table.ingest_position(7, rec, 0.0)
    snap = table.snapshot(1.0)
    assert snap.labels == ("sys7",)
    np.testing.assert_allclose(snap.traffic.position_ne_m[0], [205.0, 300.0], atol=0.05)
    assert snap.traffic.climb_m_s[0] == pytest.approx(1.0)


def test_empty_table_gives_empty_traffic():
    snap = TrafficTable(ORIGIN).snapshot(0.0)
    assert snap.traffic.position_ne_m.shape == (0, 2) and snap.traffic.alt_m.shape == (0,)


def test_within_reach_keeps_what_can_matter_in_the_lookahead():
    from companion.core.resolvers import ResolverParams
    from companion.daemon.traffic import within_reach

    table = TrafficTable(ORIGIN)
    table.ingest_adsb(report(icao=1, north_m=1000, east_m=0, heading_deg=180, speed_m_s=20), 0.0)  # head-on
    table.ingest_adsb(report(icao=2, north_m=1900, east_m=0, heading_deg=0, speed_m_s=20), 0.0)  # flying away
    table.ingest_adsb(report(icao=3, north_m=500, east_m=0, alt_m=400.0), 0.0)  # far above
    table.ingest_adsb(report(icao=4, north_m=-3000, east_m=0, heading_deg=0, speed_m_s=60), 0.0)  # beyond range
    # far below now, climbing through our level within the look-ahead
    table.ingest_adsb(report(icao=5, north_m=1500, east_m=0, alt_m=-200.0, heading_deg=180, speed_m_s=20,
                             climb_m_s=8.0), 0.0)
    snap = within_reach(table.snapshot(0.0), np.array([0.0, 0.0]), 120.0, 20.0, ResolverParams(lookahead_s=60.0))
    assert snap.labels == ("000001", "000005")
    # the ownship descending at 8 m/s towards the one far above: it comes into the band too
    descending = within_reach(table.snapshot(0.0), np.array([0.0, 0.0]), 120.0, 20.0, ResolverParams(lookahead_s=60.0),
                              own_climb_m_s=-8.0)
    assert "000003" not in descending.labels
    climbing = within_reach(table.snapshot(0.0), np.array([0.0, 0.0]), 120.0, 20.0, ResolverParams(lookahead_s=60.0),
                            own_climb_m_s=4.0)
    assert "000003" in climbing.labels
    assert snap.traffic.position_ne_m.shape == (2, 2) and snap.age_s.shape == (2,)
    # climbed 250 m away from the route's 120 m (a vertical resolution): the head-on is still weighed,
    # for the route it flies back to, and the one 280 m above the route is now in our band
    climbed = within_reach(table.snapshot(0.0), np.array([0.0, 0.0]), 370.0, 20.0, ResolverParams(lookahead_s=60.0),
                           route_alt_m=120.0)
    assert climbed.labels == ("000001", "000003", "000005")
    # the one flying away, turning at 6 deg/s (its reports say so): its circle may matter, so it stays
    for k in range(1, 6):
        h = 6.0 * k
        table.ingest_adsb(report(icao=2, north_m=1500 + 20 * k, east_m=2.0 * k * k, heading_deg=h, speed_m_s=20),
                          float(k))
    turning = within_reach(table.snapshot(5.0), np.array([0.0, 0.0]), 120.0, 20.0, ResolverParams(lookahead_s=60.0))
    assert "000002" in turning.labels and turning.traffic.turn_rate_rad_s[turning.labels.index("000002")] > 0.05


def test_within_reach_allows_for_zones_that_grow_with_prediction_time():
    from companion.core.resolvers import ResolverParams, make_resolver
    from companion.daemon.traffic import within_reach

    params = ResolverParams(lookahead_s=60.0)
    # A fast one passing abeam, 150 m beyond what a zone of today's size reaches in the look-ahead, but
    # within what the cone's zone grows by (5 % of 80 m/s over 60 s: 240 m).
    abeam_m = 20.0 * 60.0 + params.r1_m + params.margin_m + 150.0
    table = TrafficTable(ORIGIN)
    table.ingest_adsb(report(icao=1, north_m=-500, east_m=abeam_m, heading_deg=0, speed_m_s=80), 0.0)
    cone = make_resolver("cone", params)
    assert cone.growth_of_speed == pytest.approx(0.05)
    kept = within_reach(table.snapshot(0.0), np.array([0.0, 0.0]), 120.0, 20.0, params,
                        growth_of_speed=cone.growth_of_speed)
    assert kept.labels == ("000001",)
    assert within_reach(table.snapshot(0.0), np.array([0.0, 0.0]), 120.0, 20.0, params).labels == ()


def test_within_reach_keeps_only_the_nearest_when_asked():
    from companion.core.resolvers import ResolverParams
    from companion.daemon.traffic import within_reach

    table = TrafficTable(ORIGIN)
    for i, d in enumerate([900, 300, 600, 1200]):
        table.ingest_adsb(report(icao=i + 1, north_m=d, heading_deg=180, speed_m_s=10), 0.0)
    snap = within_reach(table.snapshot(0.0), np.array([0.0, 0.0]), 120.0, 20.0, ResolverParams(), max_tracks=2)
    assert sorted(snap.labels) == ["000002", "000003"]


def test_velocity_is_smoothed_over_successive_reports_unless_it_manoeuvres():
    table = TrafficTable(ORIGIN)
    table.ingest_adsb(report(heading_deg=270, speed_m_s=10), 0.0)
    table.ingest_adsb(report(heading_deg=270, speed_m_s=15), 0.5)
    v = table.snapshot(0.5).traffic.velocity_ne_m_s[0]
    assert v[1] == pytest.approx(-12.0, abs=0.01)  # 40 % of the way from 10 to 15 m/s: noise, perhaps
    table.ingest_adsb(report(heading_deg=270, speed_m_s=20), 1.0)  # 8 m/s from the track's: a manoeuvre
    assert table.snapshot(1.0).traffic.velocity_ne_m_s[0][1] == pytest.approx(-20.0, abs=0.01)
    table.ingest_adsb(report(heading_deg=270, speed_m_s=25), 10.0)  # after a long gap: as reported
    assert table.snapshot(10.0).traffic.velocity_ne_m_s[0][1] == pytest.approx(-25.0, abs=0.01)


@pytest.mark.parametrize("changes, reason", [
    ({"lat_deg": NAN}, "not_finite"), ({"velocity_down_m_s": INF}, "not_finite"),
    ({"lat_deg": 0.0, "lon_deg": 0.0}, "no_position"), ({"lon_deg": 200.0}, "bad_position"),
    ({"alt_m": 30_000.0}, "bad_altitude"), ({"velocity_north_m_s": 700.0}, "bad_velocity")])
def test_bad_cooperative_positions_are_counted_and_dropped(changes, reason):
    lat, lon, alt = geo(200.0, 300.0, 80.0)
    rec = GlobalPositionInt(time_boot_ms=0, lat_deg=lat, lon_deg=lon, alt_m=alt, relative_alt_m=80.0, velocity_north_m_s=5.0, velocity_east_m_s=0.0, velocity_down_m_s=-1.0, heading_deg=0.0)
    table = TrafficTable(ORIGIN)
    assert not table.ingest_position(7, dataclasses.replace(rec, **changes), 0.0)
    assert table.dropped == {reason: 1}

"""The batch-native tracker (core/tracking.py) and the fast-time loop flying through it.

The daemon's table is the same tracker as a batch of one (tests/unit/test_traffic_table.py tests
it through ADSB_VEHICLE records); here: the bank's rules over many rows at once, and that what the
fast-time loop believed of an intruder is what the daemon's table believes from the same reports.
"""

import dataclasses
import math

import numpy as np
import pytest

from companion.config.scenario import Intruder, Ownship, Scenario, Waypoint, load_scenario
from companion.core import frames, tracking
from companion.core.sensing import PRESETS, SensorParams
from companion.core.simulate import simulate_batch
from companion.daemon.traffic import TrafficTable
from companion.protocol import AdsbVehicle
from companion.protocol import constants as C

V = tracking.VELOCITY
VALID = (C.ADSB_FLAGS_VALID_COORDS | C.ADSB_FLAGS_VALID_ALTITUDE | C.ADSB_FLAGS_VALID_VELOCITY
         | C.ADSB_FLAGS_VALID_HEADING | C.ADSB_FLAGS_VERTICAL_VELOCITY_VALID)


def one(bank, row, slot, pos, vel=(0.0, 0.0, 0.0), t=0.0, kind=V, new=None):
    out = bank.update(np.array([row]), np.array([slot]), np.array([pos], float), np.array([vel], float),
                      np.array([kind]), np.array([t]), None if new is None else np.array([new]))
    return int(out[0])


def test_rows_are_independent_and_each_follows_the_rules():
    bank = tracking.TrackBank(3, 2, stale_s=5.0)
    # row 0 slot 0: a jump kept aside, then confirmed; row 1 slot 1: out of order; row 2: smoothed
    out = bank.update(np.array([0, 1, 2]), np.array([0, 1, 0]), np.array([[0, 0, 0], [100, 0, 0], [0, 0, 0]], float),
                      np.array([[10, 0, 0], [0, 0, 0], [10, 0, 0]], float), np.full(3, V), np.array([0.0, 5.0, 0.0]))
    assert list(out) == [tracking.ACCEPTED] * 3
    out = bank.update(np.array([0, 1, 2]), np.array([0, 1, 0]),
                      np.array([[9000, 0, 0], [90, 0, 0], [5, 0, 0]], float),
                      np.array([[10, 0, 0], [0, 0, 0], [14, 0, 0]], float), np.full(3, V), np.array([1.0, 4.0, 1.0]))
    assert list(out) == [tracking.JUMP, tracking.OUT_OF_ORDER, tracking.ACCEPTED]
    assert bank.position_m[0, 0, 0] == 0.0 and bank.position_m[1, 1, 0] == 100.0
    assert bank.velocity_m_s[2, 0, 0] == pytest.approx(10 + tracking.VELOCITY_SMOOTHING * 4)
    # reported at 5 m, dead-reckoned to 10 m: the track between them
    assert bank.position_m[2, 0, 0] == pytest.approx(10 + tracking.POSITION_SMOOTHING * (5 - 10))
    assert one(bank, 0, 0, (9005, 0, 0), vel=(12, 0, 0), t=1.5) == tracking.RELOCATED  # agrees with the kept-aside report
    assert bank.position_m[0, 0, 0] == 9005.0 and bank.reports[0, 0] == 2
    assert bank.velocity_m_s[0, 0, 0] == 12.0  # a restart is not smoothed


def test_speed_only_takes_its_direction_from_the_track():
    bank = tracking.TrackBank(1, 1, stale_s=5.0)
    one(bank, 0, 0, (0, 0, 0), vel=(10, 0, 1), kind=tracking.SPEED_ONLY)
    assert not bank.velocity_known[0, 0] and list(bank.velocity_m_s[0, 0]) == [0, 0, 1]  # no direction yet
    one(bank, 0, 0, (0, 10, 0), vel=(10, 0, 1), t=1.0, kind=tracking.SPEED_ONLY)
    np.testing.assert_allclose(bank.velocity_m_s[0, 0], [0, 10, 1])


def test_expiry_projection_and_a_new_aircraft_in_a_slot():
    bank = tracking.TrackBank(2, 1, stale_s=5.0)
    bank.update(np.array([0, 1]), np.array([0, 0]), np.zeros((2, 3)), np.array([[1, 2, 3], [0, 0, 0]], float),
                np.full(2, V), np.array([0.0, 4.0]))
    position, velocity, age, live = bank.project(np.array([2.0, 4.0]))
    np.testing.assert_allclose(position[0, 0], [2, 4, 6])
    assert list(age[:, 0]) == [2.0, 0.0] and live.all()
    rows, slots = bank.expire(6.0)  # row 0 observed at 0: older than 5 s; row 1 at 4: not
    assert list(rows) == [0] and not bank.live[0, 0] and bank.live[1, 0]
    assert one(bank, 1, 0, (5000, 0, 0), t=4.5, new=True) == tracking.ACCEPTED  # not a jump: someone else
    assert bank.reports[1, 0] == 1


def test_a_steady_turn_is_estimated_and_a_restart_forgets_it():
    bank = tracking.TrackBank(1, 1, stale_s=5.0)
    rate = math.radians(6.0)  # clockwise
    for k in range(25):
        h = rate * k
        one(bank, 0, 0, (30 * k * math.cos(h), 30 * k * math.sin(h), 0), vel=(30 * math.cos(h), 30 * math.sin(h), 0),
            t=float(k))
    # the track's velocity turns on at its rate between reports: it does not lag, and the rate converges
    assert bank.turn_rate_rad_s[0, 0] == pytest.approx(rate, rel=0.02)
    h = rate * 24
    assert math.atan2(bank.velocity_m_s[0, 0, 1], bank.velocity_m_s[0, 0, 0]) == pytest.approx(h, abs=1e-3)
    one(bank, 0, 0, (5000, 0, 0), vel=(30, 0, 0), t=25.0, new=True)
    assert bank.turn_rate_rad_s[0, 0] == 0.0


def test_a_manoeuvre_is_taken_at_once_and_noise_is_smoothed():
    """A velocity more than MANOEUVRE_M_S from the track's (turned on at its rate) is a manoeuvre: taken as
    reported, the position too; within it, velocity and position are smoothed."""
    bank = tracking.TrackBank(1, 2, stale_s=5.0)
    bank.update(np.array([0, 0]), np.array([0, 1]), np.zeros((2, 3)), np.array([[50, 0, 0], [50, 0, 0]], float),
                np.full(2, V), np.zeros(2))
    # slot 0 reports 3 m/s off (noise) and climbing at 2 m/s, slot 1 a 30 deg turn at 50 m/s (25 m/s off)
    # climbing at 2 m/s, each 10 m off position
    turned = np.append(50.0 * np.array([math.cos(math.radians(30)), math.sin(math.radians(30))]), 2.0)
    bank.update(np.array([0, 0]), np.array([0, 1]), np.array([[60, 0, 0], [60, 0, 0]], float),
                np.array([[53, 0, 2], turned], float), np.full(2, V), np.ones(2))
    assert bank.velocity_m_s[0, 0, 0] == pytest.approx(50 + tracking.VELOCITY_SMOOTHING * 3)
    # the climb smoothed more than the horizontal velocity: over a look-ahead its noise is the larger error
    assert tracking.CLIMB_SMOOTHING < tracking.VELOCITY_SMOOTHING
    assert bank.velocity_m_s[0, 0, 2] == pytest.approx(tracking.CLIMB_SMOOTHING * 2)
    assert bank.position_m[0, 0, 0] == pytest.approx(50 + tracking.POSITION_SMOOTHING * 10)
    np.testing.assert_allclose(bank.velocity_m_s[0, 1], turned)
    assert bank.position_m[0, 1, 0] == 60.0


def _crossing(sensor, icao="A00001", seed=0, ident="straight-x"):
    own = Ownship(vehicle="plane", north_m=0.0, east_m=0.0, alt_m=100.0, speed_m_s=20.0, max_turn_rate_deg_s=15.0,
                  max_accel_m_s2=3.0, max_climb_rate_m_s=5.0,
                  waypoints=(Waypoint(north_m=3000.0, east_m=0.0, alt_m=100.0),))
    intruder = Intruder(icao=icao, north_m=1500.0, east_m=-1500.0 + 40.0 * seed, alt_m=100.0,
                        velocity_north_m_s=0.0, velocity_east_m_s=20.0)
    return Scenario(id=ident, origin=frames_origin(), ownship=own, intruders=(intruder,), sensor=sensor)


def frames_origin():
    from companion.config.scenario import DEFAULT_ORIGIN
    return DEFAULT_ORIGIN


def test_a_perfect_sensor_flies_exactly_as_the_truth():
    scenarios = [_crossing(None, seed=k, ident=f"straight-{k}") for k in range(4)]
    plain = simulate_batch(scenarios)
    sensed = simulate_batch([dataclasses.replace(s, sensor=PRESETS["perfect"]) for s in scenarios])
    for a, b in zip(plain, sensed):
        np.testing.assert_array_equal(a.own_nea_m, b.own_nea_m)
        np.testing.assert_array_equal(b.believed_nea_m, b.intruder_nea_m)
        assert a.reported_nea_m is None and b.reported_nea_m is not None


def test_an_encounter_hears_the_same_reports_alone_and_in_a_batch():
    sensor = PRESETS["adsb"]
    scenarios = [_crossing(sensor, seed=k, ident=f"straight-{k}") for k in range(3)]
    alone = simulate_batch([scenarios[1]])[0]
    batched = simulate_batch(scenarios)[1]
    np.testing.assert_array_equal(alone.reported_nea_m, batched.reported_nea_m)
    np.testing.assert_array_equal(alone.own_nea_m, batched.own_nea_m)
    reseeded = simulate_batch([dataclasses.replace(scenarios[1], sensor=dataclasses.replace(sensor, seed=5))])[0]
    assert not np.array_equal(np.isnan(alone.reported_nea_m), np.isnan(reseeded.reported_nea_m))


def test_leaving_what_was_heard_out_of_the_traces_flies_the_same():
    scenarios = [_crossing(PRESETS["adsb"], seed=k, ident=f"straight-{k}") for k in range(3)]
    for full, lean in zip(simulate_batch(scenarios), simulate_batch(scenarios, heard=False)):
        np.testing.assert_array_equal(full.own_nea_m, lean.own_nea_m)
        np.testing.assert_array_equal(full.avoiding, lean.avoiding)
        np.testing.assert_array_equal(full.intruder_nea_m, lean.intruder_nea_m)
        assert full.believed_nea_m is not None and np.isfinite(full.reported_nea_m).any()
        assert lean.reported_nea_m is None and lean.reported_velocity_m_s is None and lean.believed_nea_m is None


def test_what_the_fast_time_loop_believed_is_what_the_daemon_believes():
    """The trace's reports replayed into the daemon's table as ADSB_VEHICLE records, at the times the
    loop heard them: at every step the daemon's track is the one the resolver was given. The sensor
    is harsh enough that reports are lost (gaps dead-reckoned, a track expiring) and some jump."""
    sensor = SensorParams(rate_hz=1.0, latency_s=1.0, position_sigma_m=300.0, velocity_sigma_m_s=2.0, dropout=0.5,
                          seed=3)
    scenario = load_scenario("configs/track_turning_intruder.toml")
    # an origin 1 km up: the noisy altitudes stay within the table's band of believable ones
    scenario = dataclasses.replace(scenario, sensor=sensor, origin=dataclasses.replace(scenario.origin, alt_m=1000.0))
    trace = simulate_batch([scenario])[0]
    origin = scenario.origin.to_radians()
    table = TrafficTable(origin)
    lost_steps = 0
    for k, t in enumerate(trace.t_s):
        for j, intruder in enumerate(scenario.intruders):
            p, v = trace.reported_nea_m[k, j], trace.reported_velocity_m_s[k, j]
            if np.isnan(p[0]):
                lost_steps += 1
                continue
            lat, lon, alt = frames.local_to_geodetic(p[0], p[1], p[2], origin)
            heading = math.degrees(math.atan2(v[1], v[0])) % 360.0
            table.ingest_adsb(AdsbVehicle(icao_address=int(intruder.icao, 16), lat_deg=math.degrees(float(lat)),
                                          lon_deg=math.degrees(float(lon)), altitude_m=float(alt),
                                          heading_deg=heading, horizontal_velocity_m_s=math.hypot(v[0], v[1]),
                                          vertical_velocity_m_s=float(v[2]), tslc_s=sensor.latency_s,
                                          flags=VALID), float(t))
        snap = table.snapshot(float(t))
        believed = trace.believed_nea_m[k, 0]
        if np.isnan(believed[0]):
            assert snap.labels == ()
        else:
            assert len(snap.labels) == 1
            np.testing.assert_allclose([*snap.traffic.position_ne_m[0], snap.traffic.alt_m[0]], believed, atol=0.05)
    assert lost_steps > 10 and table.dropped["jump"] >= 1 and table.expired >= 1

"""Scripted traffic and the ADS-B sensor model (the core's, companion.core.sensing)."""

from dataclasses import replace

import numpy as np
import pytest

from companion.config.scenario import Intruder, load_scenario
from companion.core.sensing import SensorParams, draw, encounter_generator, sense
from companion.protocol import AdsbVehicle
from sim_bridge import cli as sim_cli
from sim_bridge.traffic import RandomTrafficSource, RandomTrafficSpec, TrafficSource
from sim_bridge.vehicle import SimOptions, SimVehicle
from tests.unit.sim_link import COPTER, Link

INTRUDERS = [Intruder(icao="ABC123", north_m=100.0, east_m=-200.0, alt_m=50.0, velocity_north_m_s=10.0, velocity_east_m_s=20.0, velocity_up_m_s=-1.0, callsign="ONE"),
             Intruder(icao="00BEEF", north_m=0.0, east_m=0.0, alt_m=300.0, velocity_north_m_s=-5.0, velocity_east_m_s=0.0, velocity_up_m_s=0.0)]


def test_truth_is_the_constant_velocity_track():
    truth = TrafficSource(INTRUDERS).truth(10.0)
    np.testing.assert_allclose(truth, [[200.0, 0.0, 40.0], [-50.0, 0.0, 300.0]])


def test_a_perfect_sensor_reports_the_truth():
    reports = TrafficSource(INTRUDERS).reports(3.0)
    assert [r.index for r in reports] == [0, 1]
    assert (reports[0].north_m, reports[0].east_m, reports[0].alt_m) == (130.0, -140.0, 47.0)
    assert reports[0].ground_speed_m_s == pytest.approx(np.hypot(10, 20)) and reports[0].tslc_s == 0.0


def test_latency_reports_an_older_state():
    report = TrafficSource(INTRUDERS, SensorParams(latency_s=2.0)).reports(5.0)[0]
    assert (report.north_m, report.east_m) == (130.0, -140.0) and report.tslc_s == 2.0


def test_noise_has_the_configured_spread_and_is_seeded():
    sensor = SensorParams(position_sigma_m=10.0, velocity_sigma_m_s=1.0)
    a, b = TrafficSource(INTRUDERS[:1], sensor, seed=3), TrafficSource(INTRUDERS[:1], sensor, seed=3)
    ra = [a.reports(1.0)[0] for _ in range(2000)]
    rb = [b.reports(1.0)[0] for _ in range(2000)]
    assert ra == rb
    errors = np.array([r.north_m - 110.0 for r in ra])
    assert abs(errors.mean()) < 1.0 and 9.0 < errors.std() < 11.0
    verrors = np.array([r.velocity_east_m_s - 20.0 for r in ra])
    assert 0.9 < verrors.std() < 1.1


def test_dropouts_lose_about_the_configured_share():
    traffic = TrafficSource(INTRUDERS, SensorParams(dropout=0.25), seed=1)
    kept = sum(len(traffic.reports(float(t))) for t in range(2000))
    assert kept / 4000 == pytest.approx(0.75, abs=0.03)


@pytest.mark.parametrize("kwargs,match", [({"position_sigma_m": -1}, ">= 0"), ({"dropout": 1.0}, r"\[0, 1\)")])
def test_bad_sensor_settings_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SensorParams(**kwargs)


def test_no_intruders():
    assert TrafficSource([]).truth(5.0).shape == (0, 3) and TrafficSource([]).reports(1.0) == []


def test_reports_are_the_cores_sense_on_the_encounters_stream():
    sensor = SensorParams(latency_s=1.5, position_sigma_m=12.0, velocity_sigma_m_s=0.8, dropout=0.3)
    source = TrafficSource(INTRUDERS, sensor, seed=9, encounter_id="crossing-4")
    rng = encounter_generator(9, "crossing-4")
    kept = 0
    for t in np.arange(0.0, 30.0, 0.5):
        states = [i.state_at(max(0.0, t - 1.5)) for i in INTRUDERS]
        pos, vel, lost = sense(sensor, np.array([p for p, _ in states]), np.array([v for _, v in states]),
                               draw(rng, len(INTRUDERS)))
        reports = source.reports(float(t))
        assert [r.index for r in reports] == [k for k in range(len(INTRUDERS)) if not lost[k]]
        for r in reports:
            assert (r.north_m, r.east_m, r.alt_m) == tuple(pos[r.index])
            assert (r.velocity_north_m_s, r.velocity_east_m_s, r.velocity_up_m_s) == tuple(vel[r.index])
            assert r.tslc_s == 1.5
        kept += len(reports)
    assert 0 < kept < 2 * 60


def test_the_stream_depends_on_the_encounter_id():
    sensor = SensorParams(position_sigma_m=10.0)
    a = TrafficSource(INTRUDERS, sensor, seed=1, encounter_id="a").reports(1.0)
    assert a == TrafficSource(INTRUDERS, sensor, seed=1, encounter_id="a").reports(1.0)
    assert a[0].north_m != TrafficSource(INTRUDERS, sensor, seed=1, encounter_id="b").reports(1.0)[0].north_m


def test_random_traffic_draws_for_empty_slots_too():
    # The scripted intruders' noise is the same with empty random slots beside them: every column is drawn.
    sensor = SensorParams(position_sigma_m=10.0)
    random = RandomTrafficSource(INTRUDERS[:1], RandomTrafficSpec(2), sensor, seed=4, encounter_id="x")
    assert random.current()[1:] == [None, None]
    rng = encounter_generator(4, "x")
    for t in (0.0, 0.5, 1.0):
        (report,) = random.reports(t)
        expected = INTRUDERS[0].position_at(t)[0] + 10.0 * draw(rng, 3)[0, 0]
        assert report.north_m == expected


def _sensed_scenario():
    sensor = SensorParams(rate_hz=1.0, latency_s=1.0, position_sigma_m=15.0, velocity_sigma_m_s=1.0, dropout=0.1,
                          seed=42)
    return replace(load_scenario(COPTER), sensor=sensor)


def test_sim_bridge_takes_the_scenarios_sensor_and_the_flags_override_it():
    scenario = _sensed_scenario()
    args = sim_cli.build_parser().parse_args(["x.toml"])
    assert sim_cli.resolve_sensor(args, scenario) == scenario.sensor
    args = sim_cli.build_parser().parse_args(["x.toml", "--adsb-rate", "4", "--adsb-dropout", "0", "--seed", "7",
                                              "--adsb-position-sigma", "2", "--adsb-velocity-sigma", "0.5",
                                              "--adsb-latency", "0.25"])
    assert sim_cli.resolve_sensor(args, scenario) == SensorParams(rate_hz=4.0, latency_s=0.25, position_sigma_m=2.0,
                                                                  velocity_sigma_m_s=0.5, dropout=0.0, seed=7)
    plain = replace(scenario, sensor=None)  # no [sensor]: perfect at 2 Hz, seed 0, unless the flags say otherwise
    assert sim_cli.resolve_sensor(sim_cli.build_parser().parse_args(["x.toml"]), plain) == SensorParams()
    args = sim_cli.build_parser().parse_args(["x.toml", "--adsb-dropout", "0.3"])
    assert sim_cli.resolve_sensor(args, plain) == SensorParams(dropout=0.3)


def test_sim_vehicle_reports_at_the_sensors_rate_and_latency():
    scenario = _sensed_scenario()
    sensor = scenario.sensor
    link = Link(SimVehicle(scenario, SimOptions(epoch_unix_s=0.0, start_now=True, adsb_rate_hz=sensor.rate_hz,
                                                sensor=sensor, seed=sensor.seed)))
    reports = [r for r in link.run(20.0) if isinstance(r, AdsbVehicle)]
    assert 0.8 * 20 * len(scenario.intruders) < len(reports) <= 21 * len(scenario.intruders)
    assert all(r.tslc_s == 1 for r in reports)

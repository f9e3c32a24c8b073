"""Scripted traffic and the ADS-B sensor model."""

import numpy as np
import pytest

from companion.config.scenario import Intruder
from sim_bridge.traffic import SensorModel, TrafficSource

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
    report = TrafficSource(INTRUDERS, SensorModel(latency_s=2.0)).reports(5.0)[0]
    assert (report.north_m, report.east_m) == (130.0, -140.0) and report.tslc_s == 2.0


def test_noise_has_the_configured_spread_and_is_seeded():
    sensor = SensorModel(position_sigma_m=10.0, velocity_sigma_m_s=1.0)
    a, b = TrafficSource(INTRUDERS[:1], sensor, seed=3), TrafficSource(INTRUDERS[:1], sensor, seed=3)
    ra = [a.reports(1.0)[0] for _ in range(2000)]
    rb = [b.reports(1.0)[0] for _ in range(2000)]
    assert ra == rb
    errors = np.array([r.north_m - 110.0 for r in ra])
    assert abs(errors.mean()) < 1.0 and 9.0 < errors.std() < 11.0
    verrors = np.array([r.velocity_east_m_s - 20.0 for r in ra])
    assert 0.9 < verrors.std() < 1.1


def test_dropouts_lose_about_the_configured_share():
    traffic = TrafficSource(INTRUDERS, SensorModel(dropout=0.25), seed=1)
    kept = sum(len(traffic.reports(float(t))) for t in range(2000))
    assert kept / 4000 == pytest.approx(0.75, abs=0.03)


@pytest.mark.parametrize("kwargs,match", [({"position_sigma_m": -1}, ">= 0"), ({"dropout": 1.0}, r"\[0, 1\)")])
def test_bad_sensor_settings_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SensorModel(**kwargs)


def test_no_intruders():
    assert TrafficSource([]).truth(5.0).shape == (0, 3) and TrafficSource([]).reports(1.0) == []

"""The ADS-B sensor model of companion.core.sensing: categories, checks, noise, losses and its streams."""

import math

import numpy as np
import pytest

from companion.core.sensing import (
    DRAWS,
    PRESETS,
    SensorParams,
    draw,
    encounter_generator,
    nacp_for_sigma,
    nacv_for_sigma,
    sense,
)


@pytest.mark.parametrize("sigma, nacp", [(0.0, 11), (1.0, 11), (2.0, 10), (10.0, 9), (15.0, 8), (50.0, 7),
                                         (100.0, 6), (10_000.0, 0)])
def test_nacp_from_the_position_sigma(sigma, nacp):
    assert nacp_for_sigma(sigma) == nacp
    assert SensorParams(position_sigma_m=sigma).reported_nacp == nacp


@pytest.mark.parametrize("sigma, nacv", [(0.0, 4), (0.1, 4), (0.2, 3), (1.0, 2), (3.0, 1), (5.0, 0)])
def test_nacv_from_the_velocity_sigma(sigma, nacv):
    assert nacv_for_sigma(sigma) == nacv
    assert SensorParams(velocity_sigma_m_s=sigma).reported_nacv == nacv


def test_given_categories_win_over_the_sigmas():
    sensor = SensorParams(position_sigma_m=50.0, velocity_sigma_m_s=3.0, nacp=9, nacv=2)
    assert (sensor.reported_nacp, sensor.reported_nacv) == (9, 2)
    assert (PRESETS["adsb"].reported_nacp, PRESETS["adsb"].reported_nacv) == (8, 2)


@pytest.mark.parametrize("kwargs, field", [
    ({"rate_hz": 0.0}, "rate_hz"), ({"rate_hz": 60.0}, "rate_hz"), ({"rate_hz": math.nan}, "rate_hz"),
    ({"latency_s": -1.0}, "latency_s"), ({"position_sigma_m": -0.1}, "position_sigma_m"),
    ({"velocity_sigma_m_s": math.inf}, "velocity_sigma_m_s"), ({"dropout": 1.0}, "dropout"),
    ({"dropout": -0.1}, "dropout"), ({"nacp": 12}, "nacp"), ({"nacv": -1}, "nacv"),
])
def test_bad_values_name_the_field_and_the_value(kwargs, field):
    with pytest.raises(ValueError) as info:
        SensorParams(**kwargs)
    message = str(info.value)
    assert message.startswith(f"{field} must be") and repr(next(iter(kwargs.values()))) in message


def test_zero_sigmas_report_the_truth():
    rng = np.random.default_rng(1)
    position, velocity = rng.normal(size=(5, 3)) * 1000.0, rng.normal(size=(5, 3)) * 20.0
    pos, vel, lost = sense(SensorParams(), position, velocity, draw(rng, 5))
    assert (pos == position).all() and (vel == velocity).all() and not lost.any()
    assert pos.shape == (5, 3) and lost.shape == (5,)


@pytest.mark.parametrize("dropout", [0.05, 0.1, 0.3])
def test_the_loss_rate_is_the_dropout(dropout):
    n = 40_000
    _, _, lost = sense(SensorParams(dropout=dropout), np.zeros((n, 3)), np.zeros((n, 3)),
                       draw(encounter_generator(5, "loss"), n))
    bound = 5.0 * math.sqrt(n * dropout * (1.0 - dropout))  # five binomial standard deviations
    assert abs(int(lost.sum()) - n * dropout) < bound


def test_the_noise_spread_is_the_sigma():
    n = 40_000
    sensor = SensorParams(position_sigma_m=15.0, velocity_sigma_m_s=1.0)
    position, velocity = np.full((n, 3), 100.0), np.full((n, 3), -5.0)
    pos, vel, _ = sense(sensor, position, velocity, draw(encounter_generator(2, "noise"), n))
    np.testing.assert_allclose((pos - position).std(axis=0), 15.0, rtol=0.03)
    np.testing.assert_allclose((vel - velocity).std(axis=0), 1.0, rtol=0.03)
    assert np.abs((pos - position).mean(axis=0)).max() < 0.5


def test_the_stream_is_fixed_by_the_seed_and_the_encounter_id():
    a = draw(encounter_generator(7, "headon-3"), 4)
    assert a.shape == (4, DRAWS)
    assert (a == draw(encounter_generator(7, "headon-3"), 4)).all()
    assert not np.isclose(a, draw(encounter_generator(7, "headon-4"), 4)).any()
    assert not np.isclose(a, draw(encounter_generator(8, "headon-3"), 4)).any()


@pytest.mark.parametrize("intruders", [0, 1, 3])
def test_drawing_reports_one_at_a_time_equals_drawing_them_at_once(intruders):
    # The simulator draws report by report, the batch evaluator may draw K reports in one call.
    at_once = encounter_generator(11, "crossing-1").standard_normal((25, intruders, DRAWS))
    rng = encounter_generator(11, "crossing-1")
    one_by_one = np.stack([draw(rng, intruders) for _ in range(25)])
    assert (at_once == one_by_one).all()


def test_presets():
    assert PRESETS["perfect"] == SensorParams()
    adsb, poor = PRESETS["adsb"], PRESETS["adsb_poor"]
    assert (adsb.rate_hz, adsb.latency_s, adsb.position_sigma_m, adsb.velocity_sigma_m_s, adsb.dropout) == (
        1.0, 1.0, 15.0, 1.0, 0.1)
    assert poor.position_sigma_m > adsb.position_sigma_m and poor.dropout > adsb.dropout

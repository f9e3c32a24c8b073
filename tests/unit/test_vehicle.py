"""Vehicle models stay within their limits, and one vehicle steps as a batch does."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.core.vehicle import CopterModel, PlaneModel, Setpoint, VehicleLimits, level_flight_state, step_arrays


@settings(max_examples=100, deadline=None)
@given(st.floats(10, 40), st.floats(3, 30), st.lists(st.floats(-math.pi, math.pi), min_size=1, max_size=40))
def test_plane_speed_constant_and_turn_rate_bounded(speed, rate_deg, courses):
    model = PlaneModel(speed, math.radians(rate_deg))
    state = level_flight_state(0.0, 0.0, 100.0, 0.0, speed)
    for course in courses:
        new = model.step(state, Setpoint(course, speed, 100.0), 0.5)
        chord = math.hypot(new.north_m - state.north_m, new.east_m - state.east_m)
        assert chord <= speed * 0.5 + 1e-9
        turned = abs((new.heading_rad - state.heading_rad + math.pi) % (2 * math.pi) - math.pi)
        assert turned <= math.radians(rate_deg) * 0.5 + 1e-9
        assert new.ground_speed_m_s == pytest.approx(speed)
        state = new


def test_plane_flies_a_full_circle_back_to_its_start():
    rate = math.radians(15.0)
    model = PlaneModel(20.0, rate)
    state = level_flight_state(0.0, 0.0, 100.0, 0.0, 20.0)
    steps = int(round(2 * math.pi / rate / 0.5))
    for _ in range(steps):
        state = model.step(state, Setpoint(state.heading_rad + 1.0, 20.0, 100.0), 0.5)  # always turn right
    assert math.hypot(state.north_m, state.east_m) < 1e-6


@settings(max_examples=100, deadline=None)
@given(st.floats(3, 20), st.floats(0.5, 6), st.lists(st.tuples(st.floats(-math.pi, math.pi), st.floats(0, 30)),
                                                     min_size=1, max_size=40))
def test_copter_acceleration_and_speed_bounded(speed, accel, commands):
    model = CopterModel(speed, accel)
    state = level_flight_state(0.0, 0.0, 50.0, 0.0, 0.0)
    for course, want in commands:
        new = model.step(state, Setpoint(course, want, 50.0), 0.5)
        dv = math.hypot(new.velocity_north_m_s - state.velocity_north_m_s,
                        new.velocity_east_m_s - state.velocity_east_m_s)
        assert dv <= accel * 0.5 + 1e-9
        assert new.ground_speed_m_s <= speed + 1e-9
        state = new


@pytest.mark.parametrize("model", [PlaneModel(20.0, 0.3, max_climb_rate_m_s=4.0), CopterModel(10.0, 3.0, 2.0)])
def test_climb_rate_limited_and_altitude_reached(model):
    state = level_flight_state(0.0, 0.0, 100.0, 0.0, model.speed_m_s)
    limit = model.max_climb_rate_m_s
    for _ in range(200):
        new = model.step(state, Setpoint(0.0, model.speed_m_s, 200.0), 0.5)
        assert new.alt_m - state.alt_m <= limit * 0.5 + 1e-9
        state = new
    assert state.alt_m == pytest.approx(200.0, abs=0.5)


def test_batch_step_equals_single_steps():
    plane, copter = PlaneModel(20.0, 0.25), CopterModel(12.0, 3.0)
    singles = [level_flight_state(0.0, 0.0, 100.0, 0.3, 20.0), level_flight_state(5.0, 5.0, 80.0, -1.0, 12.0)]
    setpoints = [Setpoint(1.5, 20.0, 110.0), Setpoint(2.5, 12.0, 70.0)]
    expected = [plane.step(singles[0], setpoints[0], 0.5), copter.step(singles[1], setpoints[1], 0.5)]
    batch = level_flight_state(np.array([0.0, 5.0]), np.array([0.0, 5.0]), np.array([100.0, 80.0]),
                               np.array([0.3, -1.0]), np.array([20.0, 12.0]))
    limits = VehicleLimits.stack([plane.limits(), copter.limits()])
    got = step_arrays(batch, Setpoint(np.array([1.5, 2.5]), np.array([20.0, 12.0]), np.array([110.0, 70.0])),
                      limits, 0.5)
    for i, want in enumerate(expected):
        for field in want.__slots__:
            assert getattr(got, field)[i] == pytest.approx(getattr(want, field))

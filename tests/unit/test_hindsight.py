"""Hindsight: whether one held setpoint, knowing the intruders' future, keeps separation."""

import math

import numpy as np
import pytest

from companion.config.scenario import scenario_from_dict
from companion.core.metrics import intruder_states, outcome
from companion.core.simulate import simulate, simulate_batch
from companion.evaluation import hindsight
from companion.evaluation.encounters import generate


def head_on(vehicle: str = "plane", intruder_north_m: float = 3000.0, alt_m: float = 60.0, **intruder) -> object:
    """The ownship flies north at 20 m/s from the origin to 4 km; an intruder comes south at 40 m/s."""
    own = {"vehicle": vehicle, "north_m": 0.0, "east_m": 0.0, "alt_m": alt_m, "speed_m_s": 20.0,
           "waypoints": [{"north_m": 4000.0, "east_m": 0.0, "alt_m": alt_m}]}
    intr = {"icao": "A00001", "north_m": intruder_north_m, "east_m": 0.0, "alt_m": alt_m,
            "velocity_north_m_s": -40.0, "velocity_east_m_s": 0.0, "velocity_up_m_s": 0.0} | intruder
    return scenario_from_dict({"id": "headon-1", "ownship": own, "intruders": [intr],
                               "zone": {"r1_m": 120.0, "r2_m": 60.0, "margin_m": 20.0}}, "test")


def judged(scenario, t0_s: float) -> hindsight.Hindsight:
    return hindsight.escapes([scenario], [simulate(scenario, "none")], [t0_s])[0]


def test_a_head_on_meeting_seen_far_away_is_escapable_by_a_turn():
    s = head_on()
    assert outcome(s, simulate(s, "none"), "none").los  # flown straight it is lost
    h = judged(s, hindsight.first_sight_s(s, simulate(s, "none")))
    assert h.escapable and h.t0_s == 17.0  # 2 km apart after 1000 m / 60 m/s (16.7 s), on the 0.5 s grid
    assert h.offset_rad != 0.0 and h.speed_m_s == 20.0


def test_a_head_on_meeting_is_escapable_ten_seconds_before_it_and_not_three():
    # 10 s: a turn of 20 deg takes a 20 m/s plane the 60 m across the ellipse; 3 s: its turn rate does not.
    s = head_on()
    assert judged(s, 50.0 - 10.0).escapable
    assert not judged(s, 50.0 - 3.0).escapable


def test_a_loss_before_the_decision_time_is_no_ones_to_avoid():
    s = head_on(intruder_north_m=100.0)  # inside the zone from the start
    assert not judged(s, 0.0).escapable


@pytest.mark.parametrize("vehicle", ["plane", "copter"])
def test_a_meeting_no_turn_escapes_is_escaped_by_climbing_to_the_ceiling(vehicle):
    # Zones 1 km wide. At 50 s the intruders are 2 km apart: no turn takes the ownship 1 km aside in time,
    # a climb from 30 m (the floor) to the 120 m ceiling, 110 m above the intruder at 10 m, does (a turn
    # buying it the time). Earlier a turn alone does it; ten seconds later nothing does.
    s = scenario_from_dict({"id": "wide", "ownship": {"vehicle": vehicle, "north_m": 0.0, "east_m": 0.0, "alt_m": 30.0,
                                                      "speed_m_s": 20.0,
                                                      "waypoints": [{"north_m": 4000.0, "east_m": 0.0, "alt_m": 30.0}]},
                            "intruders": [{"icao": "A00001", "north_m": 5000.0, "east_m": 0.0, "alt_m": 10.0,
                                           "velocity_north_m_s": -40.0, "velocity_east_m_s": 0.0,
                                           "velocity_up_m_s": 0.0}],
                            "zone": {"r1_m": 1000.0, "r2_m": 1000.0, "margin_m": 20.0}}, "test")
    route = simulate(s, "none")
    h = judged(s, 50.0)
    assert h.escapable and h.alt_m == 120.0
    assert not hindsight.escapes([s], [route], [50.0], vertical=False)[0].escapable
    assert hindsight.escapes([s], [route], [40.0], vertical=False)[0].escapable
    assert not judged(s, 60.0).escapable


def test_escapable_at_the_routes_end_only_where_the_route_itself_keeps_separation():
    scenarios = [scenario_from_dict(e, "gen") for e in generate(24, seed=5)]
    traces = simulate_batch(scenarios, "none")
    results = hindsight.escapes(scenarios, traces, [math.inf] * len(scenarios))
    lost = [outcome(s, t, "none").los for s, t in zip(scenarios, traces)]
    assert any(lost) and not all(lost)
    for h, was_lost in zip(results, lost):
        if was_lost:
            assert not h.escapable  # lost on the route before any decision
    # Seen at first sight, every one of these generated meetings is escapable.
    first = [hindsight.first_sight_s(s, t) for s, t in zip(scenarios, traces)]
    assert all(h.escapable for h in hindsight.escapes(scenarios, traces, first, chunk=5))


def test_chunks_do_not_change_the_answers():
    scenarios = [scenario_from_dict(e, "gen") for e in generate(10, seed=8)]
    traces = simulate_batch(scenarios, "none")
    first = [hindsight.first_sight_s(s, t) + 20.0 for s, t in zip(scenarios, traces)]
    assert hindsight.escapes(scenarios, traces, first, chunk=1) == hindsight.escapes(scenarios, traces, first, chunk=7)


def test_the_intruders_states_are_the_ones_fast_time_flies():
    scenarios = [scenario_from_dict(e, "gen") for e in generate(6, seed=2)]
    for s in scenarios:
        trace = simulate(s, "none")
        position, velocity = intruder_states(s, trace.t_s)
        np.testing.assert_array_equal(position, trace.intruder_nea_m)
        assert velocity.shape == position.shape

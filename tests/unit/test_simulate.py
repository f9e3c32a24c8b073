"""The fast-time loop: invariance, batching, the metrics' definitions."""

import math
import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.config.scenario import scenario_from_dict
from companion.core.metrics import alt_deviation_m, heading_reversals, outcome
from companion.core.simulate import simulate, simulate_batch
from companion.evaluation.encounters import generate


def transformed(data, angle, dn, de):
    """The whole encounter rotated by ``angle`` about the origin and moved by (dn, de)."""
    c, s = math.cos(angle), math.sin(angle)

    def point(n, e):
        return c * n - s * e + dn, s * n + c * e + de

    out = {k: v for k, v in data.items()}
    own = dict(data["ownship"])
    own["north_m"], own["east_m"] = point(own["north_m"], own["east_m"])
    own["waypoints"] = [dict(w, **dict(zip(("north_m", "east_m"), point(w["north_m"], w["east_m"]))))
                        for w in own["waypoints"]]
    out["ownship"] = own
    intruders = []
    for i in data["intruders"]:
        j = dict(i)
        j["north_m"], j["east_m"] = point(i["north_m"], i["east_m"])
        j["velocity_north_m_s"] = c * i["velocity_north_m_s"] - s * i["velocity_east_m_s"]
        j["velocity_east_m_s"] = s * i["velocity_north_m_s"] + c * i["velocity_east_m_s"]
        intruders.append(j)
    out["intruders"] = intruders
    return out


ENCOUNTERS = generate(14, seed=11)


@settings(max_examples=12, deadline=None)
@given(st.sampled_from(range(len(ENCOUNTERS))), st.floats(-math.pi, math.pi), st.floats(-5e3, 5e3),
       st.floats(-5e3, 5e3), st.sampled_from(["cone", "paper"]))
def test_outcomes_unchanged_under_rotation_and_translation(k, angle, dn, de, resolver):
    base = scenario_from_dict(ENCOUNTERS[k], "gen")
    moved = scenario_from_dict(transformed(ENCOUNTERS[k], angle, dn, de), "gen")
    a, b = outcome(base, simulate(base, resolver), resolver), outcome(moved, simulate(moved, resolver), resolver)
    assert a.los == b.los and a.nmac == b.nmac and a.reached == b.reached
    if a.min_separation_m is not None:
        # Candidate headings are offsets from the route heading, so the only differences are rounding.
        assert b.min_separation_m == pytest.approx(a.min_separation_m, abs=0.5)
    assert b.extra_path == pytest.approx(a.extra_path, abs=2e-3)


def test_batch_gives_the_same_traces_as_one_at_a_time():
    scenarios = [scenario_from_dict(e, "gen") for e in ENCOUNTERS]
    batch = simulate_batch(scenarios, "cone")
    for s, t in zip(scenarios, batch):
        alone = simulate(s, "cone")
        np.testing.assert_allclose(alone.own_nea_m, t.own_nea_m, atol=1e-9)
        assert alone.reached == t.reached


@pytest.mark.parametrize("resolver", ["cone", "paper"])
def test_encounters_with_their_own_zones_fly_in_one_batch_as_each_alone(resolver):
    """Zone sizes, margins, detection range and look-ahead differ per encounter: one batch (per-row
    settings) gives exactly the traces each gives flown alone."""
    settings = [({"r1_m": 80.0 + 20 * (k % 4), "r2_m": 40.0 + 5 * (k % 3), "margin_m": 10.0 * (k % 3)},
                 {"detection_range_m": 1500.0 + 500 * (k % 3), "lookahead_s": 60.0 + 15 * (k % 4),
                  "vertical_separation_m": 80.0 + 20 * (k % 2), "unsafe_check": k % 2 == 0})
                 for k in range(len(ENCOUNTERS))]
    scenarios = [scenario_from_dict(dict(e, zone=z, resolver=dict(r, mode=resolver)), "gen")
                 for e, (z, r) in zip(ENCOUNTERS, settings)]
    batch = simulate_batch(scenarios)
    assert len({s.resolver_params() for s in scenarios}) >= 10  # nearly every one its own
    for s, t in zip(scenarios, batch):
        alone = simulate(s)
        np.testing.assert_array_equal(alone.own_nea_m, t.own_nea_m)
        np.testing.assert_array_equal(alone.avoiding, t.avoiding)


def test_trace_starts_at_t0_on_the_start_and_keeps_the_intruders_on_their_tracks():
    s = scenario_from_dict(ENCOUNTERS[0], "gen")
    trace = simulate(s, "cone")
    assert trace.t_s[0] == 0.0 and np.allclose(np.diff(trace.t_s), s.simulation.dt_s)
    assert trace.own_nea_m[0] == pytest.approx([s.ownship.north_m, s.ownship.east_m, s.ownship.alt_m])
    for j, intr in enumerate(s.intruders):
        expected = np.array([intr.position_at(t) for t in trace.t_s])
        np.testing.assert_allclose(trace.intruder_nea_m[:, j], expected)


def test_metrics_on_a_synthetic_head_on():
    data = {"id": "headon-x", "ownship": {"alt_m": 100.0, "speed_m_s": 20.0,
                                         "waypoints": [{"north_m": 3000.0, "east_m": 0.0, "alt_m": 100.0}]},
            "intruders": [{"icao": "ABCDEF", "north_m": 2000.0, "east_m": 0.0, "alt_m": 105.0,
                           "velocity_north_m_s": -20.0, "velocity_east_m_s": 0.0}]}
    s = scenario_from_dict(data, "x")
    result = outcome(s, simulate(s, "none"), "none")
    assert result.nmac and result.los and result.min_separation_m == pytest.approx(0.0, abs=1e-6)
    assert result.reached and result.extra_path == pytest.approx(0.0, abs=1e-3)
    assert result.category == "headon" and result.avoidance_s == 0.0


def test_heading_reversals_count_turn_direction_changes():
    dt = 0.5
    right = np.cumsum(np.full(10, math.radians(5)))
    weave = np.concatenate([right, right[-1] - np.cumsum(np.full(10, math.radians(5))),
                            -np.cumsum(np.full(10, math.radians(5))) + right[-1] - right[-1]])
    assert heading_reversals(right, dt) == 0
    assert heading_reversals(weave, dt) == 1
    assert heading_reversals(np.zeros(20), dt) == 0


def test_the_altitude_deviation_is_measured_from_the_route_s_altitude_along_its_legs():
    """A route climbing from 100 m to 200 m over 1000 m north, then level east: a point halfway up the
    first leg flown at 180 m is 30 m above it; a point on the second leg at 190 m, 10 m below."""
    point = types.SimpleNamespace
    scenario = point(ownship=point(north_m=0.0, east_m=0.0, alt_m=100.0,
                                   waypoints=[point(north_m=1000.0, east_m=0.0, alt_m=200.0),
                                              point(north_m=1000.0, east_m=1000.0, alt_m=200.0)]))
    assert alt_deviation_m(scenario, np.array([[500.0, 5.0, 180.0]])) == pytest.approx(30.0)
    assert alt_deviation_m(scenario, np.array([[1010.0, 600.0, 190.0], [0.0, 0.0, 100.0]])) == pytest.approx(10.0)

"""Equipped intruders: they run the same resolver against the ownship and the other intruders.

The pair properties (cone against cone, head-on, crossing at 90 deg and overtaking, several offsets
and speeds each): no LoS or NMAC (as companion.core.metrics judges them); head-on, both turn to the
same side of their own course (both right or both left: their lateral moves add, never mirror
into each other); crossing at 90 deg at the same time and speed, both turn right (mirrored, each
passing behind the other, they would meet); crossing and overtaking, the closest approach is at least the smaller of what
each achieves alone against the other unequipped (to within 1 m: the worst case measured is 0.7 m
less, overtaking). Head-on it is a few metres less than alone
(both hand back to their routes together) but never inside the margin: at least r2 + margin.
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from companion.config.scenario import load_scenario, scenario_from_dict, scenario_to_dict
from companion.config.schema import ConfigError
from companion.core.metrics import outcome
from companion.core.sensing import PRESETS
from companion.core.simulate import simulate, simulate_batch

ROOT = Path(__file__).resolve().parents[2]
ZONE_R2_M, MARGIN_M = 60.0, 20.0  # the defaults


def scenario(own, intr, equipped, mode="cone", vehicle="plane", extra=(), alt_m=120.0):
    """Ownship (north, east, course, speed) flying straight along its course; one intruder likewise."""
    (n0, e0, c0, s0), (n1, e1, c1, s1) = own, intr
    data = {
        "id": "eq", "ownship": {"vehicle": vehicle, "north_m": n0, "east_m": e0, "alt_m": alt_m, "speed_m_s": s0,
                                "waypoints": [{"north_m": n0 + 6000.0 * math.cos(c0),
                                               "east_m": e0 + 6000.0 * math.sin(c0), "alt_m": alt_m}]},
        "intruders": [{"icao": "ABC123", "north_m": n1, "east_m": e1, "alt_m": alt_m,
                       "velocity_north_m_s": s1 * math.cos(c1), "velocity_east_m_s": s1 * math.sin(c1),
                       "equipped": equipped}, *extra],
        "resolver": {"mode": mode}, "simulation": {"time_limit_s": 260.0},
    }
    return scenario_from_dict(data, "test")


def head_on():
    """Meeting at t = 60 s with a lateral offset."""
    return [((0.0, 0.0, 0.0, s0), (60.0 * (s0 + s1), off, math.pi, s1))
            for off in (-60.0, -25.0, 0.0, 25.0, 60.0) for s0, s1 in ((22.0, 22.0), (22.0, 16.0), (18.0, 28.0))]


def crossing():
    """From the east or the west at 90 deg, reaching the crossing point 0 or +-3 s after the ownship."""
    out = []
    for side in (1.0, -1.0):
        for lag in (-3.0, 0.0, 3.0):
            for s0, s1 in ((22.0, 22.0), (22.0, 16.0), (18.0, 28.0)):
                out.append(((0.0, 0.0, 0.0, s0), (60.0 * s0, side * s1 * (60.0 + lag), -side * math.pi / 2, s1)))
    return out


def overtaking():
    """Same course, catching up at t ~ 60 s: a faster one behind, or the ownship faster behind it."""
    return [((0.0, 0.0, 0.0, s0), (-(s1 - s0) * 60.0, off, 0.0, s1))
            for off in (-40.0, 0.0, 40.0) for s0, s1 in ((22.0, 32.0), (15.0, 25.0), (28.0, 18.0))]


def lateral(points, start, course):
    """Signed cross-track of ``points`` (T, 3) from the line through ``start`` along ``course``: right positive."""
    rel = points[:, :2] - np.array(start[:2])
    return -rel[:, 0] * math.sin(course) + rel[:, 1] * math.cos(course)


def largest(x):
    return float(x[np.argmax(np.abs(x))])


def fly(geometries, equipped=True, mode="cone"):
    scenarios = [scenario(own, intr, equipped, mode) for own, intr in geometries]
    return scenarios, simulate_batch(scenarios)


def test_head_on_both_turn_to_the_same_side_and_keep_the_margin():
    geometries = head_on()
    scenarios, traces = fly(geometries)
    for (own, intr), s, t in zip(geometries, scenarios, traces):
        o = outcome(s, t, "cone")
        assert not o.los and not o.nmac, (own, intr)
        assert o.min_separation_m >= ZONE_R2_M + MARGIN_M - 1.0, (own, intr, o.min_separation_m)
        own_dev = largest(lateral(t.own_nea_m, own, own[2]))
        intr_dev = largest(lateral(t.intruder_nea_m[:, 0], intr, intr[2]))
        assert t.intruder_avoiding is not None and (t.avoiding.any() or t.intruder_avoiding.any())
        # Same side of their own courses (opposite courses: apart from each other), never mirrored (a few
        # metres one way is the other settling back once the first one's turn has freed its route).
        if min(abs(own_dev), abs(intr_dev)) > 5.0:
            assert own_dev * intr_dev >= 0.0, (own, intr, own_dev, intr_dev)
        assert max(abs(own_dev), abs(intr_dev)) > 1.0
        # The lateral moves add up: passing no closer abeam than the offset they started with.
        cpa = np.argmin(np.hypot(*(t.own_nea_m[:, :2] - t.intruder_nea_m[:, 0, :2]).T))
        abeam = abs(t.own_nea_m[cpa, 1] - t.intruder_nea_m[cpa, 0, 1])
        assert abeam >= abs(intr[1]) - 1.0


def test_exactly_head_on_both_turn_right():
    (own, intr), = [g for g in head_on() if g[1][1] == 0.0 and g[0][3] == g[1][3]]
    t = simulate(scenario(own, intr, True))
    assert largest(lateral(t.own_nea_m, own, own[2])) > 10.0
    assert largest(lateral(t.intruder_nea_m[:, 0], intr, intr[2])) > 10.0


def test_crossing_at_90_deg_at_the_same_time_and_speed_both_turn_right():
    # Each is the other's mirror image: passing behind each other (one right, one left) they would meet.
    for own, intr in crossing():
        if own[3] == intr[3] and abs(intr[1]) == 60.0 * intr[3]:
            t = simulate(scenario(own, intr, True))
            assert largest(lateral(t.own_nea_m, own, own[2])) > 10.0, intr
            assert largest(lateral(t.intruder_nea_m[:, 0], intr, intr[2])) > 10.0, intr


@pytest.mark.parametrize("geometries", [crossing(), overtaking()], ids=["crossing", "overtaking"])
def test_crossing_and_overtaking_at_least_as_far_apart_as_either_alone(geometries):
    scenarios, both = fly(geometries)
    _, own_alone = fly(geometries, equipped=False)
    _, intruder_alone = fly([(intr, own) for own, intr in geometries], equipped=False)  # the roles swapped
    manoeuvred = 0
    for g, s, b, o, i in zip(geometries, scenarios, both, own_alone, intruder_alone):
        ob = outcome(s, b, "cone")
        assert not ob.los and not ob.nmac, g
        alone = min(outcome(s, o, "cone").min_separation_m, outcome(s, i, "cone").min_separation_m)
        # No closer than either alone, or clear by the margin at least: alone, a zone that grows with
        # prediction time may take one wider than the margin asks.
        assert ob.min_separation_m >= min(alone, ZONE_R2_M + MARGIN_M) - 1.0, (g, ob.min_separation_m, alone)
        manoeuvred += bool(b.avoiding.any() or b.intruder_avoiding.any())
    assert manoeuvred >= len(geometries) // 2  # the set is made of conflicts


def seen_late(geometries, own_icao, alt_m=120.0, above_m=0.0, sensor=None):
    """The pairs seen late (a detection range of 500 m: about 16 s of warning at these speeds), the ownship
    with an ADS-B address of its own (the intruder's is ABC123) or none, ``above_m`` above the intruder, hearing
    it through ``sensor`` (a preset's name) or seeing it."""
    scenarios = []
    for own, intr in geometries:
        s = scenario(own, intr, True, alt_m=alt_m)
        ownship = dataclasses.replace(s.ownship, icao=own_icao, alt_m=alt_m + above_m, waypoints=tuple(
            dataclasses.replace(w, alt_m=alt_m + above_m) for w in s.ownship.waypoints))
        scenarios.append(dataclasses.replace(s, ownship=ownship, sensor=sensor and PRESETS[sensor],
                                             resolver=dataclasses.replace(s.resolver, detection_range_m=500.0)))
    return scenarios, simulate_batch(scenarios)


@pytest.mark.parametrize("own_icao", ["ABC000", "ABC999"])
def test_seen_late_level_under_the_ceiling_only_the_lower_address_descends(own_icao):
    # Without addresses both descend from the 120 m ceiling in every pair, and one crossing pair met (2.4 m: an NMAC).
    for s, t in zip(*seen_late(crossing() + head_on(), own_icao)):
        assert not outcome(s, t, "cone").nmac
        own_down, intruder_down = t.own_nea_m[:, 2].min() < 110.0, t.intruder_nea_m[:, 0, 2].min() < 110.0
        assert not (own_down and intruder_down)
        assert not (own_down if own_icao > "ABC123" else intruder_down)
        assert np.abs(t.own_nea_m[-1, 2] - 120.0) < 1.0  # back at the route's altitude


def test_seen_late_level_between_floor_and_ceiling_one_climbs_and_one_descends():
    parted = 0
    for s, t in zip(*seen_late(head_on(), "ABC000", alt_m=80.0)):
        assert not outcome(s, t, "cone").nmac
        own_move = largest(t.own_nea_m[:, 2] - 80.0)
        intruder_move = largest(t.intruder_nea_m[:, 0, 2] - 80.0)
        assert own_move <= 1.0 and intruder_move >= -1.0  # the lower address (ours) down, the other up
        parted += own_move < -10.0 and intruder_move > 10.0
    assert parted >= len(head_on()) // 2


@pytest.mark.parametrize("above_m", [0.0, 5.0])
def test_seen_late_through_adsb_noise_they_part_vertically_by_the_closest_approach(above_m):
    # 15 m of altitude noise a report: the two read "level" differently, and without the reversal both went
    # the same way in 3 (level) and 8 (5 m apart) of these 33 pairs, under 30 m apart as they passed.
    for s, t in zip(*seen_late(crossing() + head_on(), "ABC000", alt_m=80.0, above_m=above_m, sensor="adsb")):
        assert not outcome(s, t, "cone").nmac
        k = np.argmin(np.hypot(*(t.own_nea_m[:, :2] - t.intruder_nea_m[:, 0, :2]).T))
        assert abs(t.own_nea_m[k, 2] - t.intruder_nea_m[k, 0, 2]) >= 30.0


def test_copters_head_on():
    own, intr = (0.0, 0.0, 0.0, 10.0), (1200.0, 20.0, math.pi, 10.0)
    s = scenario(own, intr, True, vehicle="copter")
    assert s.intruders[0].evaluation_model(s.ownship).limits().is_copter  # the ownship's type by default
    t = simulate(s)
    o = outcome(s, t, "cone")
    assert not o.los and not o.nmac
    assert largest(lateral(t.own_nea_m, own, 0.0)) * largest(lateral(t.intruder_nea_m[:, 0], intr, math.pi)) >= 0.0


def test_equipped_intruders_avoid_each_other_too():
    """Two equipped intruders head-on with each other, far from the ownship: each sees the other."""
    other = {"icao": "DEF456", "north_m": 3000.0, "east_m": 3600.0, "alt_m": 120.0, "velocity_north_m_s": 0.0,
             "velocity_east_m_s": -20.0, "equipped": True}
    s = scenario((0.0, 0.0, 0.0, 22.0), (3000.0, 1000.0, math.pi / 2, 20.0), True, extra=[other])
    t = simulate(s)
    a, b = t.intruder_nea_m[:, 0], t.intruder_nea_m[:, 1]
    assert np.hypot(*(a[:, :2] - b[:, :2]).T).min() >= ZONE_R2_M + MARGIN_M - 1.0
    assert t.intruder_avoiding is not None and t.intruder_avoiding.any(axis=0).all()
    assert not t.avoiding.any()  # the ownship never met them


def test_an_unthreatened_equipped_intruder_flies_its_velocity():
    s = scenario((0.0, 0.0, 0.0, 22.0), (0.0, 3000.0, 0.3, 18.0), True)
    s = dataclasses.replace(s, intruders=(dataclasses.replace(s.intruders[0], velocity_up_m_s=1.5),))
    t = simulate(s)
    straight = np.array([s.intruders[0].position_at(x) for x in t.t_s])
    assert np.abs(t.intruder_nea_m[:, 0] - straight).max() < 1e-6
    assert t.intruder_avoiding is not None and not t.intruder_avoiding.any()


def test_batching_keeps_unequipped_encounters_as_they_were():
    geometries = head_on()[:4]
    unequipped = [scenario(own, intr, False) for own, intr in geometries]
    equipped = [scenario(own, intr, True) for own, intr in geometries]
    mixed = simulate_batch([x for pair in zip(unequipped, equipped) for x in pair])
    for alone, together in zip(simulate_batch(unequipped), mixed[::2]):
        assert together.intruder_avoiding is None
        assert np.array_equal(alone.own_nea_m, together.own_nea_m)
        assert np.array_equal(alone.intruder_nea_m, together.intruder_nea_m)
    for alone, together in zip(simulate_batch(equipped), mixed[1::2]):
        assert np.array_equal(alone.own_nea_m, together.own_nea_m)
        assert np.array_equal(alone.intruder_nea_m, together.intruder_nea_m)


def test_example_config():
    s = load_scenario(ROOT / "configs" / "equipped_headon.toml")
    assert s.intruders[0].equipped
    t = simulate(s)
    o = outcome(s, t, "cone")
    assert not o.los and not o.nmac and o.reached
    assert t.intruder_avoiding is not None and t.intruder_avoiding.any() and t.avoiding.any()
    own_dev = largest(lateral(t.own_nea_m, (0.0, 0.0), 0.0))
    intr_dev = largest(lateral(t.intruder_nea_m[:, 0], (4000.0, 30.0), math.pi))
    assert own_dev * intr_dev > 0.0


def base(**intruder):
    data = scenario_to_dict(scenario((0.0, 0.0, 0.0, 22.0), (2000.0, 0.0, math.pi, 20.0), False))
    data["intruders"][0].update(intruder)
    return data


def test_schema():
    assert "equipped" not in scenario_to_dict(scenario((0.0, 0.0, 0.0, 22.0), (2000.0, 0.0, math.pi, 20.0),
                                                       False))["intruders"][0]
    s = scenario_from_dict(base(equipped=True, vehicle="copter", max_accel_m_s2=4.0, max_turn_rate_deg_s=20.0), "t")
    i = s.intruders[0]
    assert i.equipped and scenario_from_dict(scenario_to_dict(s), "t") == s
    limits = i.evaluation_model(s.ownship).limits()
    assert limits.is_copter and limits.speed_m_s == pytest.approx(20.0) and limits.max_accel_m_s2 == 4.0
    plane = scenario_from_dict(base(equipped=True), "t").intruders[0].evaluation_model(s.ownship).limits()
    assert not plane.is_copter and plane.max_turn_rate_rad_s == pytest.approx(math.radians(15.0))
    with pytest.raises(ConfigError, match=r"intruders\[0\]\.equipped: .*not with a track"):
        scenario_from_dict(base(equipped=True, track=[{"t_s": 0, "north_m": 0, "east_m": 0, "alt_m": 120},
                                                      {"t_s": 10, "north_m": 100, "east_m": 0, "alt_m": 120}]), "t")
    with pytest.raises(ConfigError, match=r"intruders\[0\]\.vehicle: only for an equipped intruder"):
        scenario_from_dict(base(vehicle="plane"), "t")
    with pytest.raises(ConfigError, match=r"intruders\[0\]\.equipped: .*horizontal velocity"):
        scenario_from_dict(base(equipped=True, velocity_north_m_s=0.0, velocity_east_m_s=0.0), "t")
    with pytest.raises(ConfigError, match=r"intruders\[0\]\.vehicle"):
        scenario_from_dict(base(equipped=True, vehicle="blimp"), "t")


def test_loss_of_separation_follows_the_course_an_equipped_intruder_flies():
    # Equipped, the intruder starts north-bound but turns east; from then on its zone lies
    # east-west, so an ownship 100 m east of it (inside r1 along, outside r2 across) has lost
    # separation, which a zone left on the starting course would miss.
    from companion.core.simulate import Trace

    s = scenario_from_dict({
        "ownship": {"alt_m": 120.0, "speed_m_s": 20.0, "waypoints": [{"north_m": 3000.0, "east_m": 0.0, "alt_m": 120.0}]},
        "intruders": [{"icao": "A1B2C3", "north_m": 0.0, "east_m": 0.0, "alt_m": 120.0, "velocity_north_m_s": 10.0,
                       "velocity_east_m_s": 0.0, "equipped": True}]}, "x")
    t = np.arange(0.0, 30.0, 1.0)
    intr = np.zeros((len(t), 1, 3))
    intr[:, 0, 0] = np.minimum(t, 10.0) * 10.0  # north for 10 s, then east at 10 m/s
    intr[:, 0, 1] = np.maximum(t - 10.0, 0.0) * 10.0
    intr[:, 0, 2] = 120.0
    own = intr[:, 0, :] + np.array([0.0, 100.0, 0.0])
    own[t < 15.0, 1] += 1000.0  # far away until well after the turn
    trace = Trace(t_s=t, own_nea_m=own, own_heading_rad=np.zeros_like(t), intruder_nea_m=intr,
                  avoiding=np.zeros(len(t), bool), aim_ne_m=np.full((len(t), 2), np.nan), reached=False, dt_s=1.0)
    assert outcome(s, trace, "cone").los
    unequipped = dataclasses.replace(s, intruders=(dataclasses.replace(s.intruders[0], equipped=False),))
    assert not outcome(unequipped, trace, "cone").los  # judged on its starting (northbound) course

"""Risk ratios of paired outcomes (companion.evaluation.risk): known counts, zero events, the interval."""

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from companion.evaluation.risk import paired_counts, risk_ratio, risk_ratio_from_counts, risk_ratios


def table(a, b, c, d):
    """Per-encounter events (resolver, baseline) that give the paired table a, b, c, d."""
    x = [True] * a + [True] * b + [False] * c + [False] * d
    y = [True] * a + [False] * b + [True] * c + [False] * d
    return x, y


def test_known_counts_give_known_ratio_and_interval():
    # 10 both, 5 resolver only, 30 baseline only, 55 neither: 15 / 40 events.
    r = risk_ratio(*table(10, 5, 30, 55))
    assert (r.events, r.baseline_events, r.n) == (15, 40, 100)
    assert r.ratio == pytest.approx(15 / 40)
    assert r.ci95 == pytest.approx((0.23404, 0.60086), abs=1e-5)


def test_with_many_events_the_interval_is_the_paired_delta_method_one():
    # Asymptotically the Bonett-Price interval agrees with the log-Wald interval for matched pairs,
    # var(log RR) = (b + c) / ((a + b) (a + c)).
    a, b, c, d = 1000, 500, 3000, 5500
    r = risk_ratio_from_counts(a, b, c, d)
    half = 1.959963984540054 * math.sqrt((b + c) / ((a + b) * (a + c)))
    assert r.ratio == pytest.approx(1500 / 4000)
    assert r.ci95 == pytest.approx((r.ratio * math.exp(-half), r.ratio * math.exp(half)), rel=5e-3)


def test_the_interval_contains_the_estimate_for_every_small_table():
    for a in range(4):
        for b in range(4):
            for c in range(4):
                r = risk_ratio_from_counts(a, b, c, 5)
                if a + c == 0:
                    assert r.ratio is None and r.ci95 is None
                    continue
                low, high = r.ci95
                assert 0.0 <= low <= r.ratio <= high < math.inf, (a, b, c)


def test_no_event_under_the_resolver_gives_zero_with_a_finite_upper_bound():
    r = risk_ratio(*table(0, 0, 300, 0))
    assert r.ratio == 0.0 and r.ci95[0] == 0.0
    assert 0.005 < r.ci95[1] < 0.02  # about the rule of three, 3 / 300, over a certain baseline
    few = risk_ratio(*table(0, 0, 5, 295))
    assert few.ratio == 0.0 and few.ci95[0] == 0.0 and 0.1 < few.ci95[1] < 1.0  # 0 of 300 vs 5: less sure


def test_no_event_under_the_baseline_is_undefined_never_nan():
    for counts in [(0, 0, 0, 50), (0, 3, 0, 47), (0, 0, 0, 0)]:
        r = risk_ratio_from_counts(*counts)
        assert r.ratio is None and r.ci95 is None
    outcomes = [SimpleNamespace(id=f"clear-{i}", category="clear", nmac=False, los=i < 2) for i in range(10)]
    baseline = [SimpleNamespace(id=o.id, category="clear", nmac=False, los=False) for o in outcomes]
    text = json.dumps(risk_ratios(outcomes, baseline), allow_nan=False)
    assert json.loads(text)["all"] == {"nmac_risk_ratio": None, "nmac_risk_ratio_ci95": None,
                                       "los_risk_ratio": None, "los_risk_ratio_ci95": None}


def test_identical_resolvers_give_ratio_one():
    rng = np.random.default_rng(3)
    events = rng.random(200) < 0.3
    r = risk_ratio(events, events)
    assert r.ratio == 1.0
    low, high = r.ci95
    assert low <= 1.0 <= high and high / low < 1.2  # paired: agreement everywhere is a tight interval


def test_pairing_narrows_the_interval_against_independent_samples():
    # Same margins (40 vs 50 of 100), strongly concordant vs not at all: the paired interval knows.
    concordant = risk_ratio_from_counts(40, 0, 10, 50).ci95
    discordant = risk_ratio_from_counts(0, 40, 50, 10).ci95
    assert concordant[1] / concordant[0] < discordant[1] / discordant[0]


def test_deterministic_and_independent_of_encounter_order():
    # Closed form: no seed to fix; the same encounters in any order give the same interval.
    rng = np.random.default_rng(11)
    x, y = rng.random(500) < 0.2, rng.random(500) < 0.4
    order = rng.permutation(500)
    assert risk_ratio(x, y) == risk_ratio(x, y) == risk_ratio(x[order], y[order])


@pytest.mark.parametrize("p", [
    (0.05, 0.05, 0.20, 0.70),  # both, resolver only, baseline only, neither: ratio 0.4
    (0.0, 0.003, 0.30, 0.697),  # a rare event against a frequent one: ratio 0.01
    (0.01, 0.002, 0.02, 0.968),  # rare under both
])
def test_coverage_is_about_95_percent(p):
    rng = np.random.default_rng(2026)
    truth = (p[0] + p[1]) / (p[0] + p[2])
    hits = 0
    for counts in rng.multinomial(300, p, size=2000):
        low, high = risk_ratio_from_counts(*map(int, counts)).ci95
        hits += low <= truth <= high
    assert 0.93 <= hits / 2000 <= 0.97


def test_per_category_and_overall_paired_by_id():
    baseline = [SimpleNamespace(id=f"{c}-{i}", category=c, nmac=i < 4, los=i < 8)
                for c in ("crossing", "headon") for i in range(10)]
    # The resolver's outcomes in another order: pairing is by id, not by position.
    resolver = [SimpleNamespace(id=o.id, category=o.category, nmac=o.id == "crossing-0", los=o.nmac)
                for o in reversed(baseline)]
    out = risk_ratios(resolver, baseline)
    assert sorted(out["by_category"]) == ["crossing", "headon"]
    assert out["by_category"]["crossing"]["nmac_risk_ratio"] == pytest.approx(1 / 4)
    assert out["by_category"]["headon"]["nmac_risk_ratio"] == 0.0
    assert out["all"]["nmac_risk_ratio"] == pytest.approx(1 / 8)
    assert out["all"]["los_risk_ratio"] == pytest.approx(8 / 16)
    for entry in [out["all"], *out["by_category"].values()]:
        low, high = entry["los_risk_ratio_ci95"]
        assert low <= entry["los_risk_ratio"] <= high
    with pytest.raises(ValueError, match="no baseline"):
        risk_ratios(resolver, baseline[:5])


def test_paired_counts_checks_its_input():
    assert paired_counts([True, True, False, False], [True, False, True, False]) == (1, 1, 1, 1)
    with pytest.raises(ValueError):
        paired_counts([True], [True, False])

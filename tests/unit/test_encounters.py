"""The encounter generator: deterministic, in schema, and honest about its categories."""

from companion.config.scenario import scenario_from_dict
from companion.core.metrics import outcome
from companion.core.simulate import simulate_batch
from companion.evaluation.encounters import CATEGORIES, generate


def test_same_seed_same_set_and_every_category_present():
    a, b = generate(21, seed=5), generate(21, seed=5)
    assert a == b and a != generate(21, seed=6)
    assert {e["id"].split("-")[0] for e in a} == set(CATEGORIES)
    for e in a:
        scenario_from_dict(e, "gen")  # every encounter is valid in the schema


def test_conflicts_are_conflicts_and_clear_ones_are_clear():
    scenarios = [scenario_from_dict(e, "gen") for e in generate(70, seed=9)]
    results = [outcome(s, t, "none") for s, t in zip(scenarios, simulate_batch(scenarios, "none"))]
    for r in results:
        if r.category in ("clear", "vertical"):
            assert not r.los, r.id
        elif r.category != "multi":
            assert r.los, r.id  # flying the route into it is a loss of separation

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


def test_generated_addresses_stay_valid_past_24_bits():
    from companion.config.scenario import scenario_from_dict
    from companion.evaluation.encounter_models import generate_range
    from companion.evaluation.encounters import icao_address

    assert icao_address(0xA00000, 5) == "A00005"  # as before, while it fits
    assert icao_address(0xA00000, 0x1000000 - 0xA00000) == "000001"  # then around, past 0
    assert icao_address(0xB00000, 0x4FFFFF) == "FFFFFF"
    # the straight generator's 393,216th encounter once had the address 000000, which a scenario refuses
    for e in generate_range("straight", 1, 393214, 393218, None):
        scenario_from_dict(e, "generated")


def test_conflicting_intruders_do_not_start_in_loss_of_separation():
    import numpy as np

    from companion.config.scenario import scenario_from_dict
    from companion.core.metrics import outcome
    from companion.core.simulate import simulate_batch
    from companion.evaluation.encounter_models import generate_range
    # crossing-47600 of seed 1 was drawn starting 4.7 m from the ownship: an NMAC before any decision
    e = generate_range("straight", 1, 47600, 47601, None)[0]
    o, it = e["ownship"], e["intruders"][0]
    assert np.hypot(it["north_m"] - o["north_m"], it["east_m"] - o["east_m"]) > 120.0
    scenario = scenario_from_dict(e, "generated")
    assert not outcome(scenario, simulate_batch([scenario], "cone")[0], "cone").nmac

"""The paper's simulated cases (figs. 5-9) behave as the paper describes."""

from pathlib import Path

import numpy as np
import pytest

from companion.config.scenario import load_scenario
from companion.core.metrics import outcome
from companion.core.simulate import simulate

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def fly(name, resolver=None):
    scenario = load_scenario(CONFIGS / f"{name}.toml")
    trace = simulate(scenario, resolver)
    return scenario, trace, outcome(scenario, trace, resolver or scenario.resolver.mode)


@pytest.mark.parametrize("name", ["paper_case1_crossing", "paper_case2_tailchase"])
def test_cases_1_and_2_are_collisions_that_both_resolvers_avoid(name):
    assert fly(name, "none")[2].nmac  # a real conflict: flying the route collides
    for resolver in ("paper", "cone"):
        result = fly(name, resolver)[2]
        assert not result.los and not result.nmac and result.reached, resolver


def test_special_case_flies_straight_to_the_waypoint():
    # Fig. 7: the intruder is in detection range but not on the path.
    for resolver in ("paper", "cone"):
        _, trace, result = fly("paper_fig7_special_case", resolver)
        assert np.abs(trace.own_nea_m[:, 1]).max() < 1e-6, resolver
        assert result.avoidance_s == 0.0 and result.reached
    # Without the unsafe check the paper's rule would turn away all the same.
    from dataclasses import replace
    scenario = load_scenario(CONFIGS / "paper_fig7_special_case.toml")
    unchecked = replace(scenario, resolver=replace(scenario.resolver, unsafe_check=False))
    assert np.abs(simulate(unchecked, "paper").own_nea_m[:, 1]).max() > 50.0


def test_tail_chase_without_unsafe_check_weaves_and_fails_with_it_it_avoids():
    # Fig. 8: directions that vary wildly from step to step and fail to avoid the object;
    # fig. 9: with the unsafe check a safe avoidance manoeuvre.
    _, _, fig8 = fly("paper_fig8_tailchase_no_unsafe_check")
    _, _, fig9 = fly("paper_fig9_tailchase_unsafe_check")
    assert fig8.los and not fig8.reached
    assert fig8.heading_reversals >= 3 * max(fig9.heading_reversals, 1)
    assert not fig9.los and not fig9.nmac and fig9.reached


def test_the_paper_cases_match_their_golden_outcomes():
    # Regression against the figures recorded when the resolvers were measured (docs/resolver.md).
    golden = {
        ("paper_case1_crossing", "paper"): (104.2, False),
        ("paper_case2_tailchase", "paper"): (120.1, False),
        ("paper_fig8_tailchase_no_unsafe_check", "paper"): (93.4, True),
    }
    for (name, resolver), (separation, los) in golden.items():
        result = fly(name, resolver)[2]
        assert result.min_separation_m == pytest.approx(separation, abs=0.1)
        assert result.los is los

"""Golden regression of the ``cone`` resolver: any change in what it decides fails here.

What is recorded (``tests/golden/cone/``)
-----------------------------------------
Cases: the paper's scenarios ``configs/paper_case1_crossing.toml``, ``paper_case2_tailchase.toml``
and ``paper_fig7_special_case.toml`` (figs. 8 and 9 are case 2's geometry, which ``cone`` flies
the same), each flown with ``cone`` whatever mode the file names, and the generated encounters in
``tests/golden/cone/encounters.jsonl`` (eight of ``generate(28, seed=4242)`` from
:mod:`companion.evaluation.encounters`, stored as data so that a change to the generator does not
move them: crossings, a head-on, a tail chase, an overtake, two multi-intruder encounters, copters,
doglegs and a clear one).

For each case, flown in fast time through the core (:mod:`companion.core.simulate`):

* ``<case>.csv``: one row per decision step, ``step, avoiding, threat_index, heading_rad``
  (the commanded heading, radians clockwise from north), floats written with ``repr`` so they
  round-trip exactly;
* ``summary.json``: the outcome of each case (:func:`companion.core.metrics.outcome`: minimum
  separation, LoS, NMAC, reached, extra path, avoidance time, reversals, duration) and its final
  ownship position, from all cases flown together in lockstep as the evaluator flies them.

Floats are compared to 1e-9 relative (and 1e-9 absolute, headings modulo 2 pi), which is far
below anything a behaviour change produces, yet allows for a reordered floating-point sum.

Regenerating
------------
Only when a change of behaviour is intended (and say why in the commit)::

    .venv/bin/python tests/unit/test_cone_golden.py --regenerate
    # or, equivalently
    CONE_GOLDEN_REGENERATE=1 .venv/bin/python -m pytest tests/unit/test_cone_golden.py

then review the diff of ``tests/golden/cone/``.
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.config.scenario import load_encounters, load_scenario
from companion.core.metrics import outcome
from companion.core.resolvers import ConeResolver
from companion.core.simulate import _fly, simulate_batch

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "golden" / "cone"
PAPER_CASES = ("paper_case1_crossing", "paper_case2_tailchase", "paper_fig7_special_case")
#: ``simulate_batch``'s default: the route follower's carrot distance.
ROUTE_LOOKAHEAD_M = 400.0
RTOL = 1e-9
ATOL = 1e-9
REGENERATE = bool(os.environ.get("CONE_GOLDEN_REGENERATE"))


def scenarios() -> list:
    cases = [load_scenario(ROOT / "configs" / f"{name}.toml") for name in PAPER_CASES]
    return cases + load_encounters(GOLDEN / "encounters.jsonl")


class _Recording(ConeResolver):
    """``cone`` that keeps every decision it returns (flown one ownship at a time: row 0)."""

    def __init__(self, params):
        super().__init__(params)
        self.log: list[tuple[int, int, float]] = []

    def decide_batch(self, own, traffic, route, state):
        decisions, state = super().decide_batch(own, traffic, route, state)
        self.log.append((int(decisions.avoiding[0]), int(decisions.threat_index[0]), float(decisions.heading_rad[0])))
        return decisions, state


def decisions_of(scenario) -> list[tuple[int, int, float]]:
    resolver = _Recording(scenario.resolver_params())
    _fly(resolver, scenario.simulation.dt_s, [scenario], ROUTE_LOOKAHEAD_M)
    return resolver.log


def summaries(cases) -> dict[str, dict]:
    out = {}
    for scenario, trace in zip(cases, simulate_batch(cases, "cone")):
        o = outcome(scenario, trace, "cone")
        out[scenario.id] = {
            "min_separation_m": o.min_separation_m, "los": o.los, "nmac": o.nmac, "reached": o.reached,
            "extra_path": o.extra_path, "avoidance_s": o.avoidance_s, "heading_reversals": o.heading_reversals,
            "duration_s": o.duration_s, "steps": int(len(trace.t_s)),
            "final_nea_m": [float(x) for x in trace.own_nea_m[-1]],
        }
    return out


def write_decisions(path: Path, rows) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["step", "avoiding", "threat_index", "heading_rad"])
        for k, (avoiding, threat, heading) in enumerate(rows):
            w.writerow([k, avoiding, threat, repr(heading)])


def read_decisions(path: Path) -> list[tuple[int, int, float]]:
    with path.open(newline="") as f:
        return [(int(r["avoiding"]), int(r["threat_index"]), float(r["heading_rad"])) for r in csv.DictReader(f)]


def regenerate() -> None:
    cases = scenarios()
    for scenario in cases:
        write_decisions(GOLDEN / f"{scenario.id}.csv", decisions_of(scenario))
    (GOLDEN / "summary.json").write_text(json.dumps(summaries(cases), indent=1, sort_keys=True) + "\n")


def _close(got: float | None, want: float | None) -> bool:
    if got is None or want is None:
        return got is want
    return math.isclose(got, want, rel_tol=RTOL, abs_tol=ATOL)


@pytest.fixture(scope="module")
def cases():
    if REGENERATE:
        regenerate()
    return scenarios()


def test_golden_set_is_complete(cases):
    ids = [s.id for s in cases]
    assert len(ids) == len(set(ids)) == len(PAPER_CASES) + 8
    assert sorted(p.stem for p in GOLDEN.glob("*.csv")) == sorted(ids)


@pytest.mark.parametrize("index", range(len(PAPER_CASES) + 8))
def test_decisions_match_the_golden_record(cases, index):
    scenario = cases[index]
    want = read_decisions(GOLDEN / f"{scenario.id}.csv")
    got = decisions_of(scenario)
    assert len(got) == len(want), f"{scenario.id}: {len(got)} decisions, golden has {len(want)}"
    got_a, want_a = np.array(got), np.array(want)
    bad = np.flatnonzero(got_a[:, 0] != want_a[:, 0])
    assert not bad.size, f"{scenario.id}: avoiding differs first at step {bad[0]}"
    bad = np.flatnonzero(got_a[:, 1] != want_a[:, 1])
    assert not bad.size, f"{scenario.id}: threat index differs first at step {bad[0]}"
    # Headings modulo 2 pi: a command at +-pi may come out on either side of the wrap.
    diff = np.abs((got_a[:, 2] - want_a[:, 2] + np.pi) % (2 * np.pi) - np.pi)
    bad = np.flatnonzero(diff > ATOL + RTOL * np.abs(want_a[:, 2]))
    assert not bad.size, f"{scenario.id}: heading differs first at step {bad[0]} by {diff[bad[0]]:.3g} rad"


def test_outcomes_match_the_golden_summary(cases):
    want = json.loads((GOLDEN / "summary.json").read_text())
    got = summaries(cases)
    assert sorted(got) == sorted(want)
    for case, g in got.items():
        w = want[case]
        for key in ("los", "nmac", "reached", "heading_reversals", "steps"):
            assert g[key] == w[key], (case, key)
        for key in ("min_separation_m", "extra_path", "avoidance_s", "duration_s"):
            assert _close(g[key], w[key]), (case, key, g[key], w[key])
        assert all(_close(a, b) for a, b in zip(g["final_nea_m"], w["final_nea_m"])), (case, "final_nea_m")


if __name__ == "__main__":
    if sys.argv[1:] != ["--regenerate"]:
        sys.exit(f"usage: {sys.argv[0]} --regenerate   (rewrites {GOLDEN.relative_to(ROOT)}/)")
    regenerate()
    print(f"wrote {GOLDEN}")

"""Mergeable partial summaries (companion.evaluation.summary), the counts-based risk ratios, the sharded
engine's pieces run in this process (companion.evaluation.scale), and encounters by index range."""

import json
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from companion.config.scenario import scenario_from_dict
from companion.evaluation import encounter_models as em
from companion.evaluation import scale
from companion.evaluation import summary as S
from companion.evaluation.encounters import generate
from companion.evaluation.evaluate import add_risk_ratios, run_all, summarise
from companion.evaluation.risk import paired_counts, risk_ratios, risk_ratios_from_counts

MODELS_DIR = Path(os.environ.get(em.ENV_VAR) or "/work/shared/encounter-models")


def fake(rng, k, resolver):
    return SimpleNamespace(id=f"{'ab'[k % 2]}-{k}", category="ab"[k % 2], resolver=resolver,
                           nmac=bool(rng.random() < 0.2), los=bool(rng.random() < 0.4), reached=bool(rng.random() < 0.9),
                           extra_path=float(rng.gamma(1.0, 0.02) - 0.001), avoidance_s=float(rng.uniform(0, 80)),
                           heading_reversals=int(rng.integers(0, 4)), alt_deviation_m=float(rng.uniform(0, 120)),
                           min_separation_m=None if rng.random() < 0.1 else float(rng.uniform(0, 500)))


@pytest.fixture
def outcomes():
    rng = np.random.default_rng(7)
    return [fake(rng, k, "cone") for k in range(2000)], [fake(rng, k, "none") for k in range(2000)]


def test_merging_shards_in_any_split_and_order_gives_the_same_summary(outcomes):
    cone, none = outcomes
    whole = S.shard_summary([cone, none], len(cone), 1)
    for cuts in ([0, 2000], [0, 1, 999, 1500, 2000], list(range(0, 2001, 250))):
        parts = [S.shard_summary([cone[a:b], none[a:b]], b - a, 1) for a, b in zip(cuts, cuts[1:])]
        assert S.merged(parts) == whole
        assert S.merged(reversed(parts)) == whole
    assert json.loads(json.dumps(whole)) == whole  # JSON-ready, exactly


def test_finalised_counts_equal_the_list_summary_and_quantiles_are_within_their_bins(outcomes):
    cone, none = outcomes
    final = S.finalise(S.shard_summary([cone, none], len(cone), 1), ["none", "cone"], "none")
    assert list(final) == ["none", "cone"]
    exact = {"cone": summarise(cone), "none": summarise(none)}
    add_risk_ratios(exact, {"cone": cone, "none": none}, "none", none)
    for name in ("cone", "none"):
        for where in ["all", "a", "b"]:
            got = final[name]["all"] if where == "all" else final[name]["by_category"][where]
            want = exact[name]["all"] if where == "all" else exact[name]["by_category"][where]
            assert set(got) == set(want)
            for key, value in want.items():
                if key == "extra_path_p95":
                    assert got[key] == pytest.approx(value, abs=S.EXTRA_PATH_BIN / 2 + 1e-12)
                elif key == "min_separation_median_m":
                    assert got[key] == pytest.approx(value, abs=S.MIN_SEP_BIN_M / 2 + 1e-12)
                elif key == "alt_deviation_p95_m":
                    assert got[key] == pytest.approx(value, abs=S.ALT_DEV_BIN_M / 2 + 1e-12)
                elif isinstance(value, float):
                    assert got[key] == pytest.approx(value, abs=1e-9)
                else:
                    assert got[key] == value  # counts, risk ratios and their intervals: the same numbers
    assert final["cone"]["baseline"] == "none" and "baseline" not in final["none"]


def test_risk_ratios_from_counts_is_what_the_list_based_one_computes(outcomes):
    cone, none = outcomes
    tables = {c: {e: paired_counts([getattr(o, e) for o in cone if o.category == c],
                                   [getattr(o, e) for o in none if o.category == c]) for e in ("nmac", "los")}
              for c in "ab"}
    assert risk_ratios_from_counts(tables) == risk_ratios(cone, none)
    assert risk_ratios_from_counts({"x": {"nmac": (0, 0, 0, 5), "los": (0, 1, 0, 4)}})["all"]["nmac_risk_ratio"] is None


def test_histogram_quantiles():
    assert S.hist_quantile({}, 0.5, 1.0) is None
    assert S.hist_quantile({"3": 1}, 0.95, 1.0) == 3.5
    hist = {"-2": 1, "0": 1, "5": 2}  # values in [-2,-1), [0,1), [5,6) x2
    assert S.hist_quantile(hist, 0.0, 1.0) == -1.5
    middles = [-1.5, 0.5, 5.5, 5.5]
    for q in (0.3, 0.5, 0.95, 1.0):
        assert S.hist_quantile(hist, q, 1.0) == pytest.approx(np.percentile(middles, 100 * q))


def test_pairs_must_line_up(outcomes):
    cone, none = outcomes
    with pytest.raises(ValueError):
        S.add_pairs(S.empty(), cone[:3], none[1:4])


def test_ranges_of_straight_encounters_do_not_depend_on_the_split():
    whole = em.generate_range("straight", 5, 0, 30)
    assert em.generate_range("straight", 5, 7, 19) == whole[7:19]
    assert [e["id"] for e in whole[:7]] == [e["id"] for e in generate(7, 5)]  # the same ids and kinds
    assert whole != em.generate_range("straight", 6, 0, 30)
    for e in whole:
        scenario_from_dict(e, "range")


@pytest.mark.skipif(not (MODELS_DIR / em.MODEL_FILES["glider"]).is_file(), reason="no encounter-model files")
def test_ranges_of_model_encounters_do_not_depend_on_the_split_and_leave_generate_model_alone():
    whole = em.generate_range("glider", 2, 0, 6, MODELS_DIR)
    assert json.dumps(em.generate_range("glider", 2, 3, 5, MODELS_DIR)) == json.dumps(whole[3:5])
    # the cached networks draw what the file's own networks draw
    model = em.read_model("glider", MODELS_DIR)
    rng = em.index_generator(2, 4)
    own = em.straight._ownship(rng)
    intruder, _ = em.build_encounter(rng, model, own, f"{0xB00004:06X}")
    assert json.dumps(intruder) == json.dumps(whole[4]["intruders"][0])
    assert [e["id"] for e in whole] == [f"glider-{k:05d}" for k in range(6)]


def test_set_shards_cover_every_line_once(tmp_path):
    path = tmp_path / "set.jsonl"
    lines = [json.dumps(e) for e in generate(11, 3)]
    path.write_text(lines[0] + "\n\n" + "\n".join(lines[1:]) + "\n\n")
    source = scale.set_source(path)
    for size in (1, 3, 4, 11, 50):
        plan = scale.Plan(source, ("none",), shard_size=size)
        got = [s.id for shard in scale.shards(source, size) for s in scale._encounters(plan.source, shard)]
        assert got == [json.loads(line)["id"] for line in lines]


@pytest.mark.parametrize("n", [1, 5, 1023, 1024, 2048, 2049, 3000, 4096, 10_000, 1_000_000])
def test_default_shards_are_equal_and_even_in_number_so_that_two_workers_finish_together(n):
    sizes = [s.stop - s.start for s in scale.shards(scale.model_source("straight", n, 1, None))]
    assert sum(sizes) == n and max(sizes) <= scale.SHARD_SIZE
    assert max(sizes) - min(sizes) < len(sizes)  # only the last is shorter, by less than one encounter a shard
    if n >= 2 * scale.MIN_SPLIT:
        assert len(sizes) % 2 == 0
        assert min(sizes) >= scale.MIN_SPLIT // 2
    else:
        assert sizes == [n]
    assert {10_000: 6, 3000: 2, 4096: 2, 2049: 2}.get(n, len(sizes)) == len(sizes)


def test_a_sets_default_shards_are_cut_from_its_length(tmp_path):
    path = tmp_path / "set.jsonl"
    lines = [json.dumps(e) for e in generate(1100, 3)]
    path.write_text("\n\n".join(lines) + "\n")  # blank lines are not encounters
    source = scale.set_source(path)
    cut = scale.shards(source)
    assert [(s.start, s.stop) for s in cut] == [(0, 550), (550, 1100)]
    plan = scale.Plan(source, ("none",))
    assert [s.id for s in scale._encounters(source, cut[1])][:1] == [json.loads(lines[550])["id"]]
    assert plan.arguments()["shard_size"] is None  # a rerun cuts the same shards from the same file


def test_a_set_flown_in_shards_gives_the_in_memory_counts(tmp_path):
    path = tmp_path / "set.jsonl"
    encounters = generate(21, 9)
    path.write_text("".join(json.dumps(e) + "\n" for e in encounters))
    plan = scale.Plan(scale.set_source(path), ("cone",), baseline="none", shard_size=8)
    result = scale.run(plan, workers=1, progress=False)
    assert (result.complete, result.shards, result.summary["encounters"]) == (True, 3, 21)
    final = S.finalise(result.summary, ["none", "cone"], "none")
    scenarios = [scenario_from_dict(e, "x") for e in encounters]
    cone, none = run_all(scenarios, "cone", workers=1, progress=False), run_all(scenarios, "none", workers=1,
                                                                                 progress=False)
    exact = {"cone": summarise(cone)}
    add_risk_ratios(exact, {"cone": cone}, "none", none)
    for key in ("n", "nmac_rate", "los_rate", "nmac_risk_ratio", "los_risk_ratio_ci95", "reached_rate"):
        assert final["cone"]["all"][key] == exact["cone"]["all"][key]
    assert final["cone"]["all"]["extra_path_mean"] == pytest.approx(exact["cone"]["all"]["extra_path_mean"], abs=1e-9)


def test_a_run_directory_refuses_other_arguments(tmp_path):
    plan = scale.Plan(scale.model_source("straight", 3, 1, None), ("none",), shard_size=2)
    scale.run(plan, tmp_path / "run", workers=1, progress=False)
    with pytest.raises(scale.RunMismatch, match="seed"):
        scale.run(scale.Plan(scale.model_source("straight", 3, 2, None), ("none",), shard_size=2), tmp_path / "run",
                  workers=1, progress=False)

"""The evaluate/simulate/generate commands end to end, checked the way outsiders check them:
from the trace files alone."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from companion.config.scenario import load_encounters
from companion.config.traces import read_trace


def companion(*args, timeout=300):
    proc = subprocess.run([sys.executable, "-m", "companion.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    d = tmp_path_factory.mktemp("evaluate")
    encounters = d / "set.jsonl"
    companion("encounters", "generate", "--n", 28, "--seed", 4, "-o", encounters)
    out = companion("evaluate", encounters, "--resolver", "cone", "--trace", d / "traces", "--json", d / "out.json",
                    "--plot", d / "stats.png", "--workers", 2, "--quiet")
    return d, encounters, out


def test_evaluate_writes_a_table_json_plot_and_one_trace_per_encounter(evaluated):
    d, encounters, out = evaluated
    scenarios = load_encounters(encounters)
    assert "| all | cone | 28 |" in out
    assert (d / "stats.png").stat().st_size > 10_000
    result = json.loads((d / "out.json").read_text())["cone"]
    assert len(result["encounters"]) == 28 and result["summary"]["all"]["n"] == 28
    for s in scenarios:
        header, rows = read_trace(d / "traces" / f"{s.id}.csv")
        expected = ["t_s", "own_north_m", "own_east_m", "own_alt_m"]
        for j in range(len(s.intruders)):
            expected += [f"int{j}_north_m", f"int{j}_east_m", f"int{j}_alt_m"]
        assert header == expected
        assert rows[0, 0] == 0.0 and np.allclose(np.diff(rows[:, 0]), 0.5)
        assert rows[0, 1:4] == pytest.approx([s.ownship.north_m, s.ownship.east_m, s.ownship.alt_m], abs=1e-3)


def test_traces_obey_the_vehicle_limits_and_the_scripted_tracks(evaluated):
    d, encounters, _ = evaluated
    for s in load_encounters(encounters):
        _, rows = read_trace(d / "traces" / f"{s.id}.csv")
        t, own = rows[:, 0], rows[:, 1:4]
        step = np.diff(own[:, :2], axis=0)
        speed = np.hypot(step[:, 0], step[:, 1]) / np.diff(t)
        assert speed.max() <= s.ownship.speed_m_s + 0.01
        course = np.arctan2(step[:, 1], step[:, 0])
        rate = np.abs((np.diff(course) + math.pi) % (2 * math.pi) - math.pi) / 0.5
        # Every vehicle keeps to the turn rate its scenario names (a copter to its acceleration too).
        assert rate.max() <= math.radians(s.ownship.max_turn_rate_deg_s) + 2e-3
        if s.ownship.vehicle == "plane":
            assert speed.min() >= s.ownship.speed_m_s - 0.05  # constant airspeed: chords of arcs
        else:
            accel = np.hypot(*np.diff(step, axis=0).T) / 0.5**2
            assert accel.max() <= s.ownship.max_accel_m_s2 + 0.05
        for j, intr in enumerate(s.intruders):
            track = rows[:, 4 + 3 * j: 7 + 3 * j]
            expected = np.array([intr.position_at(x) for x in t])
            assert np.abs(track - expected).max() < 2e-3


def test_outcomes_recomputed_from_traces_agree(evaluated):
    d, encounters, _ = evaluated
    result = {e["id"]: e for e in json.loads((d / "out.json").read_text())["cone"]["encounters"]}
    for s in load_encounters(encounters):
        _, rows = read_trace(d / "traces" / f"{s.id}.csv")
        own = rows[:, 1:4]
        los = nmac = False
        for j, intr in enumerate(s.intruders):
            rel = own - rows[:, 4 + 3 * j: 7 + 3 * j]
            course = math.atan2(intr.velocity_east_m_s, intr.velocity_north_m_s)
            along = rel[:, 0] * math.cos(course) + rel[:, 1] * math.sin(course)
            across = -rel[:, 0] * math.sin(course) + rel[:, 1] * math.cos(course)
            close = np.abs(rel[:, 2]) < 100.0
            los |= bool((((along / s.zone.r1_m) ** 2 + (across / s.zone.r2_m) ** 2 <= 1.0) & close).any())
            nmac |= bool(((np.hypot(rel[:, 0], rel[:, 1]) < 15.0) & (np.abs(rel[:, 2]) < 10.0)).any())
        final = s.ownship.waypoints[-1]
        reached = math.dist(own[-1], (final.north_m, final.east_m, final.alt_m)) <= 30.0 + 1e-3
        r = result[s.id]
        assert (r["los"], r["nmac"], r["reached"]) == (los, nmac, reached), s.id
        assert not los and reached  # the default resolver on this set


def test_simulate_writes_trace_and_plot(tmp_path):
    out = companion("simulate", "configs/paper_case1_crossing.toml", "--plot", tmp_path / "c1.png", "--trace",
                    tmp_path)
    assert "los=False" in out and "reached=True" in out
    assert (tmp_path / "c1.png").stat().st_size > 10_000
    header, rows = read_trace(tmp_path / "paper_case1_crossing.csv")
    assert header[:4] == ["t_s", "own_north_m", "own_east_m", "own_alt_m"] and len(header) == 7


def test_evaluate_with_a_baseline_writes_risk_ratios_per_category_and_overall(evaluated, tmp_path):
    _, encounters, _ = evaluated
    out = companion("evaluate", encounters, "--resolver", "cone", "--baseline", "none", "--json", tmp_path / "r.json",
                    "--workers", 2, "--quiet")
    assert "| all | cone | none | 28 |" in out and "| all | none | 28 |" in out

    def no_nan(text):
        raise AssertionError(f"{text} in the JSON")

    result = json.loads((tmp_path / "r.json").read_text(), parse_constant=no_nan)
    assert len(result["none"]["encounters"]) == 28  # the baseline, flown on the same encounters
    summary = result["cone"]["summary"]
    assert summary["baseline"] == "none"
    for entry in [summary["all"], *summary["by_category"].values()]:
        for event in ("nmac", "los"):
            ratio, ci = entry[f"{event}_risk_ratio"], entry[f"{event}_risk_ratio_ci95"]
            assert (ratio is None) == (ci is None)
            if ratio is not None:
                assert len(ci) == 2 and ci[0] <= ratio <= ci[1]
    assert summary["by_category"]["clear"]["los_risk_ratio"] is None  # no LoS without a resolver: undefined
    assert summary["all"]["los_risk_ratio"] == 0.0  # the default resolver loses no separation on this set

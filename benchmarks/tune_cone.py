"""Design study for the ``cone`` resolver: each design constant varied alone around the default,
on one encounter set, all printed as a table (the figures docs/resolver.md quotes).

    python benchmarks/tune_cone.py [ENCOUNTERS.jsonl ...] [--workers N]

Without a file it generates 700 encounters (seed 7). 2800 encounters take about 15 minutes on two cores.
"""

from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np

from companion.config.scenario import load_encounters, scenario_from_dict
from companion.core.metrics import outcome
from companion.core.simulate import simulate_batch
from companion.evaluation.encounters import generate

# (label, lookahead_s, route_lookahead_m, resolver options)
VARIANTS = [
    ("default (lookahead 90 s, exit inflation 0.05, step 5 deg)", 90.0, 400.0, {}),
    ("lookahead 45 s", 45.0, 400.0, {}),
    ("lookahead 60 s", 60.0, 400.0, {}),
    ("lookahead 120 s", 120.0, 400.0, {}),
    ("exit inflation 0", 90.0, 400.0, {"exit_inflation": 0.0}),
    ("exit inflation 0.15", 90.0, 400.0, {"exit_inflation": 0.15}),
    ("exit inflation 0.3", 90.0, 400.0, {"exit_inflation": 0.3}),
    ("choice inflation 0 (exit 0.05)", 90.0, 400.0, {"choice_inflation": 0.0}),
    ("turn as 1 chord", 90.0, 400.0, {"arc_pieces": 1}),
    ("turn as 8 chords", 90.0, 400.0, {"arc_pieces": 8}),
    ("no settling", 90.0, 400.0, {"settle_deg": 0.0}),
    ("no turn pricing (weight 0)", 90.0, 400.0, {"turn_weight": 0.0}),
    ("heading step 3 deg", 90.0, 400.0, {"heading_step_deg": 3.0}),
    ("heading step 10 deg", 90.0, 400.0, {"heading_step_deg": 10.0}),
    ("side free (limit 0 deg)", 90.0, 400.0, {"progress_limit_deg": 0.0}),
    ("side locked (limit 180 deg)", 90.0, 400.0, {"progress_limit_deg": 180.0}),
    ("route lookahead 200 m", 90.0, 200.0, {}),
    ("route lookahead 800 m", 90.0, 800.0, {}),
]


def run(job):
    label, lookahead, route_lookahead, options, scenarios = job
    scenarios = [replace(s, resolver=replace(s.resolver, lookahead_s=lookahead)) for s in scenarios]
    traces = simulate_batch(scenarios, "cone", route_lookahead_m=route_lookahead, **options)
    return label, [outcome(s, t, "cone") for s, t in zip(scenarios, traces)]


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("encounters", nargs="*", help="encounter sets, flown together")
    parser.add_argument("--workers", type=int, default=os.cpu_count())
    args = parser.parse_args()
    if args.encounters:
        scenarios = [s for path in args.encounters for s in load_encounters(path)]
    else:
        scenarios = [scenario_from_dict(e, "generated") for e in generate(700, seed=7)]
    chunks = [scenarios[i:i + 64] for i in range(0, len(scenarios), 64)]
    jobs = [(label, la, rl, opts, chunk) for label, la, rl, opts in VARIANTS for chunk in chunks]
    results: dict[str, list] = {label: [] for label, *_ in VARIANTS}
    with ProcessPoolExecutor(args.workers) as pool:
        for done, (label, outs) in enumerate(pool.map(run, jobs), start=1):
            results[label] += outs
            print(f"\r{done}/{len(jobs)} batches", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    print(f"{len(scenarios)} encounters")
    print("| variant | NMAC % | LoS % | reached % | extra mean % | extra p95 % | extra p95 conflicts % "
          "| clear/vertical max extra % | reversals mean | avoiding s |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for label, outs in results.items():
        n = len(outs)
        extra = np.array([o.extra_path for o in outs])
        conflict = np.array([o.extra_path for o in outs if o.category not in ("clear", "vertical")])
        quiet = np.array([o.extra_path for o in outs if o.category in ("clear", "vertical")] or [0.0])
        print(f"| {label} | {100 * sum(o.nmac for o in outs) / n:.2f} | {100 * sum(o.los for o in outs) / n:.2f} "
              f"| {100 * sum(o.reached for o in outs) / n:.1f} | {100 * extra.mean():.2f} "
              f"| {100 * np.percentile(extra, 95):.2f} | {100 * np.percentile(conflict, 95):.2f} "
              f"| {100 * quiet.max():.2f} | {np.mean([o.heading_reversals for o in outs]):.2f} "
              f"| {np.mean([o.avoidance_s for o in outs]):.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Fast-time evaluation throughput: encounters per second on one core.

    python benchmarks/bench_evaluate.py [--n N] [--resolver NAME ...]

Generates N mixed encounters (default 4096: two batches; seed 3; 3 km routes, about 150 s of flight each),
flies them on one worker process and prints encounters per second and
simulated seconds per wall second, for each resolver, in three worlds: as generated (one zone for
all), with every encounter its own zone, margin, detection range and look-ahead (as recorded and
hidden sets have: per-row settings in one batch), and the latter through the ``adsb`` sensor and
the daemon's tracker.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from companion.config.scenario import scenario_from_dict
from companion.core.sensing import PRESETS
from companion.evaluation.encounters import generate
from companion.evaluation.evaluate import run_all

#: The sensor as an encounter set's line carries it.
PRESETS_ADSB = {k: v for k, v in vars(PRESETS["adsb"]).items() if v is not None}


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=4096)
    parser.add_argument("--resolver", nargs="*", default=["cone", "paper", "none"])
    args = parser.parse_args()
    generated = generate(args.n, seed=3)
    rng = np.random.default_rng(3)
    own_zones = [dict(e, zone={"r1_m": float(r1), "r2_m": float(r1 * rng.uniform(0.4, 0.7)),
                               "margin_m": float(rng.uniform(10, 30))},
                      resolver={"detection_range_m": float(rng.uniform(1500, 3000)),
                                "lookahead_s": float(rng.uniform(60, 120))})
                 for e, r1 in zip(generated, rng.uniform(80, 160, len(generated)))]
    worlds = {"one zone": [scenario_from_dict(e, "generated") for e in generated],
              "own zones": [scenario_from_dict(e, "generated") for e in own_zones],
              "own zones, adsb sensing": [scenario_from_dict(dict(e, sensor=PRESETS_ADSB), "generated")
                                          for e in own_zones]}
    print(f"evaluate, one core, {args.n} encounters")
    print(f"{'world':>24} {'resolver':>9} {'enc/s':>8} {'mean flight s':>14} {'sim s / wall s':>15} {'wall s':>8}")
    for world, scenarios in worlds.items():
        for name in args.resolver:
            t0 = time.perf_counter()
            outcomes = run_all(scenarios, name, workers=1, progress=False)
            wall = time.perf_counter() - t0
            flight = float(np.mean([o.duration_s for o in outcomes]))
            print(f"{world:>24} {name:>9} {args.n / wall:>8.0f} {flight:>14.0f} {args.n * flight / wall:>15.0f} "
                  f"{wall:>8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

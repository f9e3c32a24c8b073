"""Fast-time evaluation throughput: encounters per second on one core.

    python benchmarks/bench_evaluate.py [--n N] [--resolver NAME ...]

Generates N mixed encounters (default 1024, seed 3; 3 km routes, about 150 s of flight each),
flies them on one worker process and prints encounters per second and
simulated seconds per wall second, for each resolver.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from companion.config.scenario import scenario_from_dict
from companion.evaluation.encounters import generate
from companion.evaluation.evaluate import run_all


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=1024)
    parser.add_argument("--resolver", nargs="*", default=["cone", "paper", "none"])
    args = parser.parse_args()
    scenarios = [scenario_from_dict(e, "generated") for e in generate(args.n, seed=3)]
    print(f"evaluate, one core, {args.n} encounters")
    print(f"{'resolver':>9} {'enc/s':>8} {'mean flight s':>14} {'sim s / wall s':>15} {'wall s':>8}")
    for name in args.resolver:
        t0 = time.perf_counter()
        outcomes = run_all(scenarios, name, workers=1, progress=False)
        wall = time.perf_counter() - t0
        flight = float(np.mean([o.duration_s for o in outcomes]))
        print(f"{name:>9} {args.n / wall:>8.0f} {flight:>14.0f} {args.n * flight / wall:>15.0f} {wall:>8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

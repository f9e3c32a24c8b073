"""One guidance decision of the default resolver at N = 1, 10, 100, 1000 intruders.

    python benchmarks/bench_resolver.py [--repeat R]

Traffic is spread over a 10 km square around the ownship at random courses and
speeds (seeded); intruder 0 is head-on, so the ``avoiding`` decision runs the full
heading fan, and ``monitoring`` moves it out of the way. Figures are medians
over R calls of ``ConeResolver.decide`` (the call the daemon makes), with the
10th and 90th percentiles: this is a shared machine and means would mislead.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from companion.core.resolvers import ConeResolver, OwnshipKinematics, ResolverParams, RouteTarget, Traffic


def traffic(n: int, conflict: bool, rng) -> Traffic:
    pos = rng.uniform(-5000, 5000, (n, 2))
    course = rng.uniform(-math.pi, math.pi, n)
    speed = rng.uniform(5, 40, n)
    vel = np.stack([speed * np.cos(course), speed * np.sin(course)], axis=-1)
    pos[0], vel[0] = ((1200.0, 0.0), (-20.0, 0.0)) if conflict else ((1200.0, 3000.0), (0.0, 20.0))
    return Traffic(pos, np.full(n, 120.0) + rng.uniform(-50, 50, n), vel, np.zeros(n))


def time_calls(fn, repeat: int) -> np.ndarray:
    fn()
    out = np.empty(repeat)
    for i in range(repeat):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=2000)
    args = parser.parse_args()
    rng = np.random.default_rng(1)
    resolver = ConeResolver(ResolverParams())
    own = OwnshipKinematics(np.zeros(2), 120.0, np.array([20.0, 0.0]), 0.0, 0.0, 20.0, math.radians(15.0))
    route = RouteTarget(0.0, np.array([3000.0, 0.0]))
    print("cone resolver, one decision (ConeResolver.decide)")
    print(f"{'N':>5} {'state':>11} {'threats':>8} {'median us':>10} {'p10 us':>8} {'p90 us':>8}")
    for n in (1, 10, 100, 1000):
        for conflict in (False, True):
            t = traffic(n, conflict, rng)
            decision, state = resolver.decide(own, t, route)
            batch_own = OwnshipKinematics.one(*(getattr(own, f) for f in OwnshipKinematics.__dataclass_fields__))
            batch_traffic = Traffic.one(t.position_ne_m, t.alt_m, t.velocity_ne_m_s, t.climb_m_s, np.ones(n, bool))
            threats = int(resolver.threats(batch_own, batch_traffic).sum())
            label = "avoiding" if decision.avoiding else "monitoring"
            repeat = args.repeat if n < 1000 else max(args.repeat // 10, 50)
            times = time_calls(lambda: resolver.decide(own, t, route, state), repeat) * 1e6
            print(f"{n:>5} {label:>11} {threats:>8} {np.median(times):>10.0f} {np.percentile(times, 10):>8.0f} "
                  f"{np.percentile(times, 90):>8.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

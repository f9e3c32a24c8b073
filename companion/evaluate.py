"""Fast-time evaluation of encounter sets: every encounter flown, outcomes summarised.

The shell around :mod:`companion.core.simulate`: worker processes, a progress
bar, traces written by the workers, a summary by category (the id's prefix
before the first ``-``).
"""

from __future__ import annotations

import os
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np
from tqdm import tqdm

from companion.core.metrics import Outcome, outcome
from companion.core.simulate import simulate
from companion.traces import write_trace


def run_one(job: tuple) -> Outcome:
    scenario, resolver, trace_dir = job
    name = resolver or scenario.resolver.mode
    trace = simulate(scenario, name)
    if trace_dir is not None:
        write_trace(Path(trace_dir) / f"{scenario.id}.csv", trace.t_s, trace.own_nea_m, trace.intruder_nea_m)
    return outcome(scenario, trace, name)


def run_all(scenarios, resolver: str | None, trace_dir: str | Path | None = None, workers: int | None = None,
            progress: bool = True, label: str = "") -> list[Outcome]:
    """Outcomes in input order; ``resolver=None`` uses each scenario's own mode."""
    jobs = [(s, resolver, trace_dir) for s in scenarios]
    workers = workers or os.cpu_count() or 1
    bar = tqdm(total=len(jobs), desc=label or resolver or "evaluate", unit="enc", disable=not progress,
               dynamic_ncols=True)
    try:
        if workers == 1 or len(jobs) < 8:
            results = []
            for job in jobs:
                results.append(run_one(job))
                bar.update()
            return results
        chunk = max(1, min(32, len(jobs) // (workers * 4)))
        with ProcessPoolExecutor(max_workers=workers) as pool:
            results = []
            for result in pool.map(run_one, jobs, chunksize=chunk):
                results.append(result)
                bar.update()
            return results
    finally:
        bar.close()


def _stats(outcomes: list[Outcome]) -> dict:
    n = len(outcomes)
    if n == 0:
        return {"n": 0}
    extra = np.array([o.extra_path for o in outcomes])
    seps = [o.min_separation_m for o in outcomes if o.min_separation_m is not None]
    return {
        "n": n,
        "nmac_rate": sum(o.nmac for o in outcomes) / n,
        "los_rate": sum(o.los for o in outcomes) / n,
        "reached_rate": sum(o.reached for o in outcomes) / n,
        "extra_path_mean": float(extra.mean()),
        "extra_path_p95": float(np.percentile(extra, 95)),
        "min_separation_median_m": float(np.median(seps)) if seps else None,
        "avoidance_s_mean": float(np.mean([o.avoidance_s for o in outcomes])),
        "heading_reversals_mean": float(np.mean([o.heading_reversals for o in outcomes])),
    }


def summarise(outcomes: list[Outcome]) -> dict:
    by_category = defaultdict(list)
    for o in outcomes:
        by_category[o.category].append(o)
    return {"all": _stats(outcomes), "by_category": {c: _stats(v) for c, v in sorted(by_category.items())}}


def format_table(summaries: dict[str, dict]) -> str:
    """A Markdown table: a row per category and resolver."""
    lines = ["| category | resolver | n | NMAC % | LoS % | reached % | extra path mean % | extra path p95 % "
             "| median min sep m | avoiding s | reversals |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    categories = sorted({c for s in summaries.values() for c in s["by_category"]}) + ["all"]
    for category in categories:
        for name, summary in summaries.items():
            s = summary["all"] if category == "all" else summary["by_category"].get(category)
            if not s or not s["n"]:
                continue
            sep = "-" if s["min_separation_median_m"] is None else f"{s['min_separation_median_m']:.0f}"
            lines.append(
                f"| {category} | {name} | {s['n']} | {100 * s['nmac_rate']:.1f} | {100 * s['los_rate']:.1f} "
                f"| {100 * s['reached_rate']:.1f} | {100 * s['extra_path_mean']:.2f} | {100 * s['extra_path_p95']:.2f} "
                f"| {sep} | {s['avoidance_s_mean']:.1f} | {s['heading_reversals_mean']:.1f} |")
    return "\n".join(lines)


def outcomes_json(outcomes_by_resolver: dict[str, list[Outcome]], summaries: dict[str, dict]) -> dict:
    return {name: {"summary": summaries[name], "encounters": [asdict(o) for o in outcomes]}
            for name, outcomes in outcomes_by_resolver.items()}

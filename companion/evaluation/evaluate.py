"""Fast-time evaluation of encounter sets: every encounter flown, outcomes summarised.

The shell around :mod:`companion.core.simulate`: worker processes, a progress
bar, traces written by the workers, a summary by category (the id's prefix
before the first ``-``). Every outcome is kept in memory (exact percentiles, ``--json`` per
encounter, plots); for runs too large for that, :mod:`companion.evaluation.scale` flies shards
on Dask and merges their partial summaries (:mod:`companion.evaluation.summary`).
"""

from __future__ import annotations

import functools
import os
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from contextlib import nullcontext
from dataclasses import asdict
from pathlib import Path
from typing import cast

import numpy as np
from tqdm import tqdm

from companion.config.traces import write_trace
from companion.core.metrics import Outcome, outcome
from companion.core.simulate import simulate_batch

#: Encounters flown in lockstep per batch: large enough to amortise numpy's per-call cost (most of a
#: step's work is per call, not per row: straight encounters fly at about 185 encounters per CPU second
#: in batches of 1024, 370 in batches of 2048 with the resolver's calls as wide, 390 in batches of 4096),
#: small enough to keep every worker busy and a worker's memory low (about 430 MB at 2048 for GA
#: encounters through ADS-B-like sensing; 790 MB at 4096). docs/scale.md has the figures.
BATCH = 2048
#: What glibc's malloc is asked for once per evaluating process (mallopt): blocks up to 32 MiB (the
#: resolver's largest temporaries) from its heap rather than each mapped and unmapped anew, and freed
#: memory kept for the next step. The page faults of that churn cost up to half the run time and
#: made it vary by as much from run to run (docs/scale.md).
MMAP_THRESHOLD_B = 32 * 2**20
TRIM_THRESHOLD_B = 2**30


@functools.cache  # once per process
def keep_freed_memory() -> None:
    """Tune glibc's malloc for the simulation (:data:`MMAP_THRESHOLD_B`); nothing where the C library is
    not glibc."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):  # not glibc (musl, macOS, Windows): its own allocator
        return
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's malloc.h
    mallopt(m_mmap_threshold, MMAP_THRESHOLD_B)
    mallopt(m_trim_threshold, TRIM_THRESHOLD_B)


def batches(scenarios, size: int) -> list[list[int]]:
    """The indices of ``scenarios`` in batches of at most ``size``, by number of intruders, then time limit.

    A batch has as many intruder slots as its most crowded encounter, and the resolver's arrays are as
    wide as the slots any row finds a threat in, so encounters with as many intruders fly together. A
    batch flies until its last encounter ends, and a route's length sets its time limit and, roughly, its
    flight, so encounters of like length fly together instead of most rows waiting for the longest."""
    order = sorted(range(len(scenarios)), key=lambda i: (len(scenarios[i].intruders), scenarios[i].time_limit_s()))
    return [order[i:i + size] for i in range(0, len(order), size)]


def run_batch(job: tuple) -> list[Outcome]:
    scenarios, resolver, trace_dir = job
    keep_freed_memory()  # in this process, which may be a pool's or a Dask cluster's worker
    traces = simulate_batch(scenarios, resolver, heard=False)  # outcomes need the truth only
    results = []
    for scenario, trace in zip(scenarios, traces):
        if trace_dir is not None:
            write_trace(Path(trace_dir) / f"{scenario.id}.csv", trace.t_s, trace.own_nea_m, trace.intruder_nea_m)
        results.append(outcome(scenario, trace, resolver or scenario.resolver.mode))
    return results


def run_all(scenarios, resolver: str | None, trace_dir: str | Path | None = None, workers: int | None = None,
            progress: bool = True, label: str = "") -> list[Outcome]:
    """Outcomes in input order; ``resolver=None`` uses each scenario's own mode."""
    workers = workers or os.cpu_count() or 1
    size = max(1, min(BATCH, -(-len(scenarios) // workers)))
    chunks = batches(scenarios, size)
    jobs = [([scenarios[i] for i in chunk], resolver, trace_dir) for chunk in chunks]
    bar = tqdm(total=len(scenarios), desc=label or resolver or "evaluate", unit="enc", disable=not progress,
               dynamic_ncols=True)
    results: list[Outcome | None] = [None] * len(scenarios)
    try:
        serial = workers == 1 or len(jobs) == 1
        with nullcontext() if serial else ProcessPoolExecutor(max_workers=workers) as pool:
            for chunk, batch in zip(chunks, (map if serial else pool.map)(run_batch, jobs)):
                for i, o in zip(chunk, batch):
                    results[i] = o
                bar.update(len(batch))
        return cast("list[Outcome]", results)  # every slot filled: each scenario is in one batch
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
        "alt_deviation_p95_m": float(np.percentile([o.alt_deviation_m for o in outcomes], 95)),
    }


def summarise(outcomes: list[Outcome]) -> dict:
    by_category = defaultdict(list)
    for o in outcomes:
        by_category[o.category].append(o)
    return {"all": _stats(outcomes), "by_category": {c: _stats(v) for c, v in sorted(by_category.items())}}


def format_table(summaries: dict[str, dict]) -> str:
    """A Markdown table: a row per category and resolver."""
    lines = ["| category | resolver | n | NMAC % | LoS % | reached % | extra path mean % | extra path p95 % "
             "| median min sep m | avoiding s | reversals | alt dev p95 m |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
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
                f"| {sep} | {s['avoidance_s_mean']:.1f} | {s['heading_reversals_mean']:.1f} "
                f"| {s['alt_deviation_p95_m']:.0f} |")
    return "\n".join(lines)


def outcomes_json(outcomes_by_resolver: dict[str, list[Outcome]], summaries: dict[str, dict]) -> dict:
    return {name: {"summary": summaries[name], "encounters": [asdict(o) for o in outcomes]}
            for name, outcomes in outcomes_by_resolver.items()}


def add_risk_ratios(summaries: dict[str, dict], outcomes_by_resolver: dict[str, list[Outcome]],
                    baseline: str, baseline_outcomes: list[Outcome]) -> None:
    """Put each resolver's NMAC and LoS risk ratios against ``baseline`` into its summary, in place:
    the ``*_risk_ratio`` and ``*_risk_ratio_ci95`` keys beside the rates, per category and under
    ``all``, and ``"baseline"`` in the summary. The baseline's own summary is left as it is."""
    from companion.evaluation.risk import risk_ratios

    for name, outcomes in outcomes_by_resolver.items():
        if name == baseline:
            continue
        ratios = risk_ratios(outcomes, baseline_outcomes)
        summary = summaries[name]
        summary["baseline"] = baseline
        summary["all"].update(ratios["all"])
        for category, entry in ratios["by_category"].items():
            summary["by_category"][category].update(entry)


def format_risk_table(summaries: dict[str, dict]) -> str:
    """A Markdown table of the risk ratios :func:`add_risk_ratios` added: a row per category and resolver."""
    def ratio(s: dict, event: str) -> str:
        r, ci = s.get(f"{event}_risk_ratio"), s.get(f"{event}_risk_ratio_ci95")
        return "- | -" if r is None else f"{r:.3f} | {ci[0]:.3f} - {ci[1]:.3f}"

    names = [name for name, s in summaries.items() if "baseline" in s]
    lines = ["| category | resolver | baseline | n | NMAC risk ratio | NMAC 95 % CI | LoS risk ratio | LoS 95 % CI |",
             "|---|---|---|---:|---:|---:|---:|---:|"]
    categories = sorted({c for name in names for c in summaries[name]["by_category"]}) + ["all"]
    for category in categories:
        for name in names:
            summary = summaries[name]
            s = summary["all"] if category == "all" else summary["by_category"].get(category)
            if not s or not s["n"]:
                continue
            lines.append(f"| {category} | {name} | {summary['baseline']} | {s['n']} | {ratio(s, 'nmac')} "
                         f"| {ratio(s, 'los')} |")
    return "\n".join(lines)

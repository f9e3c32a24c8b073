"""Mergeable partial summaries of an evaluation: what a shard of encounters returns instead of its outcomes.

Theory of operation
-------------------
A *partial summary* holds, per resolver and category, integers only:

* ``n``, ``nmac``, ``los``, ``reached``, ``reversals``: counts and sums;
* ``extra_path_nano``, ``avoidance_nano``: the sums of the extra path (a fraction of the route) and
  of the time avoiding (s), each encounter's value rounded to an integer number of 1e-9 first
  (the mean then differs from the float mean by less than 1e-9);
* ``extra_path_hist``, ``min_sep_hist`` and ``alt_dev_hist``: fixed-bin histograms, sparse (``{bin: count}``,
  the bin ``floor(value / width)``): :data:`EXTRA_PATH_BIN` = 1e-4 (0.01 percentage points of extra path),
  :data:`MIN_SEP_BIN_M` = 1 m, :data:`ALT_DEV_BIN_M` = 1 m of altitude deviation. No range limit: a bin
  exists when an encounter falls in it;

and per resolver, category and event (:data:`~companion.evaluation.risk.EVENTS`) the paired
``[a, b, c, d]`` counts against the baseline (both, resolver only, baseline only, neither), from
which :func:`companion.evaluation.risk.risk_ratios_from_counts` gives the ratios and their intervals.

Everything is an integer, so :func:`merge` is exact, associative and commutative: the merged
summary does not depend on how the encounters were split into shards, on the order the shards
finish or on the number of workers. Its size is bounded by the number of histogram bins in use
(thousands), not by the number of encounters. :func:`finalise` turns it into the summary that
:func:`companion.evaluation.evaluate.summarise` makes from a list of outcomes (same keys; the
p95 of extra path and the median of min separation are read from the histograms, numpy's linear
interpolation between the two order statistics with each taken as the middle of its bin: within
half a bin, 0.005 percentage points and 0.5 m, of the exact value). Pure: no I/O; JSON-ready (bins as strings).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

from companion.evaluation.risk import EVENTS, risk_ratios_from_counts

#: Histogram bin widths: extra path (a fraction of the route) and minimum separation (m).
EXTRA_PATH_BIN = 1e-4
MIN_SEP_BIN_M = 1.0
ALT_DEV_BIN_M = 1.0
#: Sums of floats are kept as integers of this unit.
NANO = 1e-9
_COUNTS = ("n", "nmac", "los", "reached", "reversals", "extra_path_nano", "avoidance_nano", "min_sep_n")


def empty() -> dict:
    """The summary of no encounters (the identity of :func:`merge`)."""
    return {"encounters": 0, "resolvers": {}, "pairs": {}}


def _stats() -> dict:
    return {**{k: 0 for k in _COUNTS}, "extra_path_hist": {}, "min_sep_hist": {}, "alt_dev_hist": {}}


def _bin(value: float, width: float) -> str:
    return str(math.floor(value / width))


def add_outcomes(summary: dict, outcomes: Iterable) -> None:
    """Count outcomes (:class:`~companion.core.metrics.Outcome`) into ``summary``, in place, under each
    one's resolver and category. An encounter flown by several resolvers is counted once in
    ``encounters`` only by :func:`shard_summary`."""
    for o in outcomes:
        s = summary["resolvers"].setdefault(o.resolver, {}).setdefault(o.category, _stats())
        s["n"] += 1
        s["nmac"] += int(o.nmac)
        s["los"] += int(o.los)
        s["reached"] += int(o.reached)
        s["reversals"] += int(o.heading_reversals)
        s["extra_path_nano"] += round(o.extra_path / NANO)
        s["avoidance_nano"] += round(o.avoidance_s / NANO)
        b = _bin(o.extra_path, EXTRA_PATH_BIN)
        s["extra_path_hist"][b] = s["extra_path_hist"].get(b, 0) + 1
        b = _bin(o.alt_deviation_m, ALT_DEV_BIN_M)
        s["alt_dev_hist"][b] = s["alt_dev_hist"].get(b, 0) + 1
        if o.min_separation_m is not None:
            s["min_sep_n"] += 1
            b = _bin(o.min_separation_m, MIN_SEP_BIN_M)
            s["min_sep_hist"][b] = s["min_sep_hist"].get(b, 0) + 1


def add_pairs(summary: dict, outcomes: Sequence, baseline: Sequence) -> None:
    """Count the paired 2x2 tables of ``outcomes`` against ``baseline`` (element i of each is one
    encounter) into ``summary``, in place, per resolver (each outcome's), category and event."""
    if len(outcomes) != len(baseline):
        raise ValueError(f"{len(outcomes)} outcomes against {len(baseline)} baseline outcomes")
    for o, b in zip(outcomes, baseline):
        if o.id != b.id:
            raise ValueError(f"encounter {o.id!r} paired with baseline {b.id!r}")
        cells = summary["pairs"].setdefault(o.resolver, {}).setdefault(o.category, {e: [0, 0, 0, 0] for e in EVENTS})
        for event in EVENTS:
            x, y = bool(getattr(o, event)), bool(getattr(b, event))
            cells[event][(0 if y else 1) if x else (2 if y else 3)] += 1


def shard_summary(outcomes_by_run: Sequence[Sequence], encounters: int, baseline_at: int | None = None) -> dict:
    """The partial summary of one shard: ``outcomes_by_run`` a list of outcomes per resolver flown (each
    aligned with the shard's ``encounters``); ``baseline_at`` the baseline's index among them (every other
    run is paired against it), None without one."""
    summary = empty()
    summary["encounters"] = encounters
    for i, outcomes in enumerate(outcomes_by_run):
        add_outcomes(summary, outcomes)
        if baseline_at is not None and i != baseline_at:
            add_pairs(summary, outcomes, outcomes_by_run[baseline_at])
    return summary


def _merge_hist(into: dict, other: dict) -> None:
    for b, k in other.items():
        into[b] = into.get(b, 0) + k


def _merge_stats(into: dict, other: dict) -> None:
    for k in _COUNTS:
        into[k] += other[k]
    _merge_hist(into["extra_path_hist"], other["extra_path_hist"])
    _merge_hist(into["min_sep_hist"], other["min_sep_hist"])
    _merge_hist(into["alt_dev_hist"], other["alt_dev_hist"])


def merge(into: dict, other: dict) -> dict:
    """Add ``other`` into ``into`` (in place) and return ``into``."""
    into["encounters"] += other["encounters"]
    for name, categories in other["resolvers"].items():
        mine = into["resolvers"].setdefault(name, {})
        for category, stats in categories.items():
            _merge_stats(mine.setdefault(category, _stats()), stats)
    for name, categories in other["pairs"].items():
        mine = into["pairs"].setdefault(name, {})
        for category, cells in categories.items():
            target = mine.setdefault(category, {e: [0, 0, 0, 0] for e in EVENTS})
            for event in EVENTS:
                target[event] = [x + y for x, y in zip(target[event], cells[event])]
    return into


def merged(summaries: Iterable[dict]) -> dict:
    out = empty()
    for s in summaries:
        merge(out, s)
    return out


def hist_quantile(hist: dict, q: float, width: float) -> float | None:
    """The ``q`` quantile (0..1) of a histogram as numpy's default (linear) computes it, between the order
    statistics at ranks ``floor(q (n - 1))`` and the next, each taken as the middle of its bin: within
    half a bin of the exact quantile."""
    n = sum(hist.values())
    if n == 0:
        return None
    rank = q * (n - 1)
    low = math.floor(rank)
    wanted = (low, min(low + 1, n - 1))
    found: list[float] = []
    seen = 0
    for b in sorted(hist, key=int):
        seen += hist[b]
        while len(found) < 2 and seen > wanted[len(found)]:
            found.append((int(b) + 0.5) * width)
        if len(found) == 2:
            break
    return found[0] + (rank - low) * (found[1] - found[0])


def _finish(s: dict) -> dict:
    n = s["n"]
    if n == 0:
        return {"n": 0}
    sep = hist_quantile(s["min_sep_hist"], 0.5, MIN_SEP_BIN_M)
    return {
        "n": n,
        "nmac_rate": s["nmac"] / n,
        "los_rate": s["los"] / n,
        "reached_rate": s["reached"] / n,
        "extra_path_mean": s["extra_path_nano"] * NANO / n,
        "extra_path_p95": hist_quantile(s["extra_path_hist"], 0.95, EXTRA_PATH_BIN),
        "min_separation_median_m": sep,
        "avoidance_s_mean": s["avoidance_nano"] * NANO / n,
        "heading_reversals_mean": s["reversals"] / n,
        "alt_deviation_p95_m": hist_quantile(s["alt_dev_hist"], 0.95, ALT_DEV_BIN_M),
    }


def finalise(summary: dict, order: Sequence[str] = (), baseline: str | None = None) -> dict[str, dict]:
    """Per resolver (those named in ``order`` first, in that order, then the others sorted): the
    summary :func:`~companion.evaluation.evaluate.summarise` makes, and with a ``baseline`` the
    risk ratios :func:`~companion.evaluation.evaluate.add_risk_ratios` adds."""
    names = [n for n in order if n in summary["resolvers"]]
    names += sorted(n for n in summary["resolvers"] if n not in names)
    out: dict[str, dict] = {}
    for name in names:
        categories = summary["resolvers"][name]
        total = _stats()
        for category in sorted(categories):
            _merge_stats(total, categories[category])
        out[name] = {"all": _finish(total), "by_category": {c: _finish(categories[c]) for c in sorted(categories)}}
        if baseline is not None and name != baseline and name in summary["pairs"]:
            ratios = risk_ratios_from_counts({c: {e: tuple(v) for e, v in cells.items()}
                                              for c, cells in summary["pairs"][name].items()})
            out[name]["baseline"] = baseline
            out[name]["all"].update(ratios["all"])
            for category, entry in ratios["by_category"].items():
                out[name]["by_category"][category].update(entry)
    return out

"""Risk ratios: how often an event (NMAC, LoS) happens with a resolver relative to a baseline.

The risk ratio of an event is P(event | resolver) / P(event | baseline), both flown on the same
encounters. The outcomes are therefore paired: per encounter, one of four cells of a 2x2 table,

==================  ====================  =======================
.                   baseline has event    baseline has none
resolver has event  ``a`` (both)          ``b`` (resolver only)
resolver has none   ``c`` (baseline only) ``d`` (neither)
==================  ====================  =======================

and the ratio is ``(a + b) / (a + c)``. Its 95 % confidence interval is the Bonett-Price hybrid
Wilson score interval for a ratio of paired proportions (Bonett and Price, *Statistics in
Medicine* 25, 2006; described in Fagerland, Lydersen and Laake, *Statistical Analysis of
Contingency Tables*, ch. 8, "The paired 2x2 table"): with ``n* = a + b + c`` (the ``d`` encounters
where neither has the event carry no information about the ratio), a Wilson score interval
``[l1, u1]`` for ``(a + b) / n*`` and ``[l2, u2]`` for ``(a + c) / n*``, both at a critical
value ``z * A / (B + C)`` that accounts for the pairing,

    A = sqrt((b + c + 2) / ((a + b + 1) (a + c + 1)))
    B = sqrt((1 - (a + b + 1) / (n* + 2)) / (a + b + 1))
    C = sqrt((1 - (a + c + 1) / (n* + 2)) / (a + c + 1))

and the interval ``[l1 / u2, u1 / l2]``. It uses the pairing (two resolvers that agree on most
encounters get a narrow interval, unlike the Katz interval for independent samples), and it
needs no continuity correction for zero counts: with no event under the resolver the ratio is
0, the lower bound 0 and the upper bound finite. It always contains the point estimate (each
Wilson interval contains its proportion). When the baseline has no event the ratio is undefined:
``None`` for the ratio and its interval.

The interval is closed-form, so it needs no seed and does not depend on the encounters' order.
(A percentile bootstrap over encounters would suit the pairing too, but with no event in a
category, the usual case for a good resolver, every resample gives 0 and the interval collapses
to [0, 0]; the log-Wald interval with a 0.5 correction covers only about 80 % when the resolver
has a couple of events against many.) Pure: numpy, no I/O.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

#: The two-sided 95 % normal quantile.
Z95 = 1.959963984540054

#: The events compared: an :class:`~companion.core.metrics.Outcome` attribute each.
EVENTS = ("nmac", "los")


@dataclass(frozen=True)
class RiskRatio:
    ratio: float | None  # None: the baseline has no event
    ci95: tuple[float, float] | None
    events: int  # encounters with the event under the resolver (a + b)
    baseline_events: int  # ... under the baseline (a + c)
    n: int


def paired_counts(events: Sequence[bool] | np.ndarray, baseline_events: Sequence[bool] | np.ndarray
                  ) -> tuple[int, int, int, int]:
    """``(a, b, c, d)``: both, resolver only, baseline only, neither (element i of each is one encounter)."""
    x = np.asarray(events, dtype=bool)
    y = np.asarray(baseline_events, dtype=bool)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"paired outcomes need two 1-D arrays of one length, got {x.shape} and {y.shape}")
    return (int(np.count_nonzero(x & y)), int(np.count_nonzero(x & ~y)), int(np.count_nonzero(~x & y)),
            int(np.count_nonzero(~x & ~y)))


def risk_ratio_from_counts(a: int, b: int, c: int, d: int, z: float = Z95) -> RiskRatio:
    """The ratio ``(a + b) / (a + c)`` and its Bonett-Price interval (see the module's docstring)."""
    if min(a, b, c, d) < 0:
        raise ValueError(f"negative count in {(a, b, c, d)}")
    events, baseline_events = a + b, a + c
    if baseline_events == 0:
        return RiskRatio(None, None, events, baseline_events, a + b + c + d)
    informative = a + b + c
    big_a = math.sqrt((b + c + 2) / ((events + 1) * (baseline_events + 1)))
    big_b = math.sqrt((1 - (events + 1) / (informative + 2)) / (events + 1))
    big_c = math.sqrt((1 - (baseline_events + 1) / (informative + 2)) / (baseline_events + 1))
    zz = z * big_a / (big_b + big_c)
    l1, u1 = _wilson(events, informative, zz)
    l2, u2 = _wilson(baseline_events, informative, zz)
    return RiskRatio(events / baseline_events, (l1 / u2, u1 / l2), events, baseline_events, a + b + c + d)


def _wilson(k: int, n: int, z: float) -> tuple[float, float]:
    """The Wilson score interval for ``k`` of ``n`` (``n > 0``) at critical value ``z``."""
    root = z * math.sqrt(z * z + 4 * k * (1 - k / n))
    return (2 * k + z * z - root) / (2 * (n + z * z)), (2 * k + z * z + root) / (2 * (n + z * z))


def risk_ratio(events: Sequence[bool] | np.ndarray, baseline_events: Sequence[bool] | np.ndarray,
               z: float = Z95) -> RiskRatio:
    """The risk ratio of paired per-encounter events: resolver over baseline."""
    return risk_ratio_from_counts(*paired_counts(events, baseline_events), z=z)


def risk_ratios(outcomes: Iterable, baseline: Iterable) -> dict:
    """Per category and overall, for each event in :data:`EVENTS`: ``{"all": {...}, "by_category": {c: {...}}}``.

    ``outcomes`` and ``baseline`` are outcomes (``id``, ``category`` and the events) of one
    resolver and of the baseline; they are paired by ``id``, and every outcome needs its baseline.
    Each ``{...}`` holds ``<event>_risk_ratio`` (a float or None) and ``<event>_risk_ratio_ci95``
    (``[low, high]`` or None): JSON-ready, never NaN or inf. The pairs are counted into 2x2 tables
    and handed to :func:`risk_ratios_from_counts`.
    """
    by_id = {o.id: o for o in baseline}
    pairs: dict[str, list] = defaultdict(list)
    for o in outcomes:
        if o.id not in by_id:
            raise ValueError(f"encounter {o.id!r} has no baseline outcome")
        pairs[o.category].append((o, by_id[o.id]))
    tables = {c: {event: paired_counts([getattr(o, event) for o, _ in p], [getattr(b, event) for _, b in p])
                  for event in EVENTS} for c, p in pairs.items()}
    return risk_ratios_from_counts(tables)


def risk_ratios_from_counts(tables: Mapping[str, Mapping[str, Sequence[int]]]) -> dict:
    """:func:`risk_ratios` from the paired tables alone: ``tables[category][event]`` is ``(a, b, c, d)``
    (every event of :data:`EVENTS` in every category). ``"all"`` is the sum of the categories' tables.
    Counts merge by addition, so tables summed over shards of encounters give the ratios of the whole."""
    total = {event: [0, 0, 0, 0] for event in EVENTS}
    for c in sorted(tables):
        for event in EVENTS:
            total[event] = [x + int(y) for x, y in zip(total[event], tables[c][event])]
    return {"all": _entry(total), "by_category": {c: _entry(tables[c]) for c in sorted(tables)}}


def _entry(cells: Mapping[str, Sequence[int]]) -> dict:
    entry: dict = {}
    for event in EVENTS:
        a, b, c, d = (int(x) for x in cells[event])
        r = risk_ratio_from_counts(a, b, c, d)
        entry[f"{event}_risk_ratio"] = r.ratio
        entry[f"{event}_risk_ratio_ci95"] = None if r.ci95 is None else [r.ci95[0], r.ci95[1]]
    return entry

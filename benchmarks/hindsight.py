"""Where a resolver's losses of separation come from: the floor, late warning, or its choice.

For every encounter of each set: flown by ``none`` (the route), and by the resolver with perfect
sensing and through a sensor preset. Each of the resolver's losses of separation is put in one of
three classes by :mod:`companion.evaluation.hindsight` (one setpoint held, knowing the intruders'
future):

* **floor**: no held setpoint escapes from the moment an intruder first comes within detection
  range (no resolver acting on what it sees could have kept separation that way);
* **late**: one escapes from first sight, none from when the resolver first left the route (or it
  never did): what the resolver saw came too late (an intruder turning onto us, a track that lagged);
* **choice**: one escapes from when the resolver first left the route: it acted in time and chose a
  path that still lost separation (knowing only the intruders' present, not their future).

Beside them: how many of the choice losses a course alone (no climb, no stop) escapes, and how many
of all the resolver's losses the route itself would not have had (the manoeuvre made them).

Prints a Markdown table, writes ``OUT/hindsight.json`` and a stacked-bar plot ``OUT/hindsight.png``.

    python benchmarks/hindsight.py out/world/sets/recorded_tuning.jsonl out/world/sets/ga.jsonl --out out/hindsight
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from tqdm import tqdm

from companion.config.scenario import load_encounters
from companion.core.metrics import outcome
from companion.core.sensing import PRESETS
from companion.core.simulate import simulate_batch
from companion.evaluation import hindsight

CLASSES = ("floor", "late", "choice")
#: Encounters flown and judged at a time (traces of a batch are kept until it is judged).
BATCH = 256


def classify(scenarios, resolver: str, sensings: list[str | None]) -> dict:
    """For one set and each sensing (None: the truth): counts of encounters, ``none``'s and the resolver's
    losses, unescapable ones, and the resolver's losses by class (module docstring) with their ids."""
    keys = ("none_los", "unescapable", "los", "induced", "choice_by_course", *CLASSES)
    results = {sensor: {"n": len(scenarios)} | dict.fromkeys(keys, 0) | {"ids": {c: [] for c in CLASSES}}
               for sensor in sensings}
    with tqdm(total=len(scenarios), desc=f"{resolver}", unit="enc", file=sys.stderr) as bar:
        for b in range(0, len(scenarios), BATCH):
            part = scenarios[b:b + BATCH]
            route = simulate_batch(part, "none")
            route_lost = [outcome(s, t, "none").los for s, t in zip(part, route)]
            sight = hindsight.escapes(part, route, [hindsight.first_sight_s(s, t) for s, t in zip(part, route)])
            for sensor in sensings:
                counts = results[sensor]
                counts["none_los"] += sum(route_lost)
                counts["unescapable"] += sum(not h.escapable for h in sight)
                _judge(part, route, route_lost, sight, resolver, sensor, counts)
            bar.update(len(part))
    return results


def _judge(part, route, route_lost, sight, resolver: str, sensor: str | None, counts: dict) -> None:
    """Fly ``part`` with the resolver through ``sensor`` and add its losses, by class, to ``counts``."""
    flown = part if sensor is None else [dataclasses.replace(s, sensor=PRESETS[sensor]) for s in part]
    traces = simulate_batch(flown, resolver)
    losers = [i for i, (s, t) in enumerate(zip(flown, traces)) if outcome(s, t, resolver).los]

    def from_acting(rows: list[int], **kinds) -> list[hindsight.Hindsight]:
        return hindsight.escapes([part[i] for i in rows], [route[i] for i in rows],
                                 [hindsight.first_avoiding_s(traces[i]) for i in rows], **kinds)

    chose = []
    for i, h in zip(losers, from_acting(losers)):
        cls = "floor" if not sight[i].escapable else "choice" if h.escapable else "late"
        counts[cls] += 1
        counts["ids"][cls].append(part[i].id)
        chose += [i] if cls == "choice" else []
    counts["choice_by_course"] += sum(h.escapable for h in from_acting(chose, vertical=False, stop=False))
    counts["los"] += len(losers)
    counts["induced"] += sum(not route_lost[i] for i in losers)


def table(results: dict) -> str:
    lines = ["| set | sensing | n | none LoS % | unescapable from first sight % | resolver LoS % "
             "| of which floor / late / choice % | choice: a course alone escapes % | the route kept separation % |",
             "|---|---|---:|---:|---:|---:|---|---:|---:|"]
    for (name, sensing), r in results.items():
        pct = {k: 100.0 * r[k] / r["n"] for k in ("none_los", "unescapable", "los", "choice_by_course", "induced", *CLASSES)}
        lines.append(f"| {name} | {sensing} | {r['n']} | {pct['none_los']:.1f} | {pct['unescapable']:.2f} "
                     f"| {pct['los']:.2f} | {' / '.join(f'{pct[c]:.2f}' for c in CLASSES)} | {pct['choice_by_course']:.2f} | {pct['induced']:.2f} |")
    return "\n".join(lines)


def plot(results: dict, resolver: str, path: Path) -> None:
    import numpy as np

    from companion.extras import require

    require("matplotlib", "plots", "plotting").use("Agg")
    import matplotlib.pyplot as plt

    keys = list(results)
    x = np.arange(len(keys))
    fig, ax = plt.subplots(figsize=(max(8, 1.3 * len(keys)), 5))
    bottom = np.zeros(len(keys))
    for c, colour in zip(CLASSES, ("0.55", "C3", "C0")):
        values = np.array([100.0 * results[k][c] / results[k]["n"] for k in keys])
        ax.bar(x, values, 0.6, bottom=bottom, label=c, color=colour)
        bottom += values
    ax.plot(x, [100.0 * results[k]["unescapable"] / results[k]["n"] for k in keys], "k_", markersize=30,
            label="unescapable from first sight")
    ax.set_xticks(x, [f"{n}\n{s}" for n, s in keys], fontsize=8)
    ax.set_ylabel(f"{resolver} losses of separation [% of encounters]")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{resolver}'s losses of separation. floor: no escape from first sight; late: one only\n"
                 "before it acted; choice: one when it acted (one setpoint held, knowing the future)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("sets", nargs="+", type=Path, help="encounter sets (.jsonl or .toml)")
    p.add_argument("--resolver", default="cone")
    p.add_argument("--sensor", default="adsb", choices=sorted(PRESETS), help="the sensing beside the truth")
    p.add_argument("--out", type=Path, default=Path("out/hindsight"))
    args = p.parse_args(argv)
    results = {}
    for path in args.sets:
        scenarios = load_encounters(path)
        for sensor, counts in classify(scenarios, args.resolver, [None, args.sensor]).items():
            results[(path.stem, sensor or "truth")] = counts
    text = table(results)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "hindsight.json").write_text(json.dumps({f"{n} | {s}": r for (n, s), r in results.items()}, indent=1))
    plot(results, args.resolver, args.out / "hindsight.png")
    print(f"json: {args.out / 'hindsight.json'}  plot: {args.out / 'hindsight.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The world as it is: every kind of encounter set, flown with and without ADS-B-like sensing.

Builds the sets (straight-line; each MIT LL encounter model; recorded traffic from the `traffic`
library's sample flights, split by aircraft into the part looked at while building the evaluator
and an unseen part), flies ``none``, ``paper`` and ``cone`` on each, with perfect sensing and
through a sensor preset (the daemon's tracker in the loop), and prints one Markdown table (the
README's), writes every summary to ``OUT/world.json`` and plots LoS and NMAC by set to
``OUT/world.png``. The sets are written to ``OUT/sets/`` so that each figure can be re-made with
``companion evaluate``.

    python benchmarks/world.py --models-dir ../shared/encounter-models \\
        --traffic-samples out/traffic/traffic/data/samples --out out/world
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path

from companion.config.scenario import load_encounters
from companion.core.sensing import PRESETS
from companion.evaluation.encounter_models import generate_model
from companion.evaluation.evaluate import run_all, summarise
from companion.evaluation.recorded import from_recordings
from companion.evaluation.risk import risk_ratios

MODELS = ("ga", "ga_adsb", "rotorcraft", "glider", "paraglider")
RESOLVERS = ("none", "paper", "cone")
#: The aircraft of the recorded samples that were looked at while from-adsb and the evaluator were
#: built (the "tuning" part); every other aircraft is the unseen part.
TUNING_AIRCRAFT = ("0B206F", "39AC45", "39B861", "3ECA6A", "4076F1", "49D1D3", "4B43AC", "DD0891", "DDB18B")
#: The sample flights read: every glider, survey and ambulance flight, and the first 8 calibration flights.
SAMPLE_GROUPS = (("gliders", None), ("surveys", None), ("ambulances", None), ("calibration", 8))


def _write(path: Path, encounters: list[dict]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(e) + "\n" for e in encounters))
    return path


def build_sets(out: Path, n: int, seed: int, models_dir: str | None, samples: Path | None,
               per_window: int) -> dict[str, Path]:
    sets = {"straight": _write(out / "straight.jsonl", generate_model("straight", n, seed, None))}
    if models_dir:
        for model in MODELS:
            sets[model] = _write(out / f"{model}.jsonl", generate_model(model, n, seed, models_dir))
    if samples:
        files = []
        for group, first in SAMPLE_GROUPS:
            files += sorted((samples / group).glob("*.json.gz"))[:first]
        if not files:
            sys.exit(f"world: no sample flights under {samples}")
        recorded, _ = from_recordings(files, seed=seed, per_window=per_window)
        looked_at = tuple(f"recorded-{icao}-" for icao in TUNING_AIRCRAFT)
        sets["recorded (tuning)"] = _write(out / "recorded_tuning.jsonl",
                                           [e for e in recorded if e["id"].startswith(looked_at)])
        sets["recorded (unseen)"] = _write(out / "recorded_unseen.jsonl",
                                           [e for e in recorded if not e["id"].startswith(looked_at)])
    return sets


def fly(path: Path, sensor: str | None, workers: int | None) -> dict:
    scenarios = load_encounters(path)
    if sensor is not None:
        scenarios = [dataclasses.replace(s, sensor=PRESETS[sensor]) for s in scenarios]
    outcomes = {name: run_all(scenarios, name, workers=workers, label=f"{path.stem} {name} {sensor or 'truth'}")
                for name in RESOLVERS}
    result = {name: summarise(v)["all"] for name, v in outcomes.items()}
    for name in ("paper", "cone"):
        result[name].update(risk_ratios(outcomes[name], outcomes["none"])["all"])
    return result


def _ratio(s: dict, event: str) -> str:
    r, ci = s.get(f"{event}_risk_ratio"), s.get(f"{event}_risk_ratio_ci95")
    return "-" if r is None else f"{r:.3f} ({ci[0]:.3f}-{ci[1]:.3f})"


def table(results: dict) -> str:
    lines = ["| set | sensing | n | LoS % none / paper / cone | NMAC % none / paper / cone "
             "| cone LoS risk ratio (95 % CI) | cone NMAC risk ratio (95 % CI) | cone extra path p95 % | cone reached % |",
             "|---|---|---:|---|---|---|---|---:|---:|"]

    def rates(r: dict, metric: str) -> str:
        return " / ".join(f"{100 * r[x][metric]:.1f}" for x in RESOLVERS)

    for (name, sensing), r in results.items():
        lines.append(f"| {name} | {sensing} | {r['cone']['n']} | {rates(r, 'los_rate')} | {rates(r, 'nmac_rate')} "
                     f"| {_ratio(r['cone'], 'los')} | {_ratio(r['cone'], 'nmac')} "
                     f"| {100 * r['cone']['extra_path_p95']:.2f} | {100 * r['cone']['reached_rate']:.1f} |")
    return "\n".join(lines)


def plot(results: dict, path: Path) -> None:
    import numpy as np

    from companion.extras import require

    require("matplotlib", "plots", "plotting").use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(name for name, _ in results))
    sensings = list(dict.fromkeys(s for _, s in results))
    fig, axes = plt.subplots(1, 2, figsize=(14, 5))
    x = np.arange(len(names))
    bars = [(resolver, sensing) for resolver in RESOLVERS for sensing in sensings]
    width = 0.8 / len(bars)
    for ax, metric in zip(axes, ("los_rate", "nmac_rate")):
        for b, (resolver, sensing) in enumerate(bars):
            values = [100 * results[(n, sensing)][resolver][metric] if (n, sensing) in results else 0.0 for n in names]
            ax.bar(x + b * width, values, width, label=f"{resolver}, {sensing}", color=f"C{RESOLVERS.index(resolver)}",
                   hatch="//" if sensing != "truth" else None, alpha=0.6 if sensing != "truth" else 0.9)
        ax.set_xticks(x + width * (len(bars) - 1) / 2, names, rotation=25, ha="right")
        ax.set_ylabel(f"{metric.replace('_rate', '').upper()} [% of encounters]")
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Losses of separation and NMACs by encounter set, perfect sensing (truth) and ADS-B-like sensing")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=Path("out/world"))
    p.add_argument("--n", type=int, default=1000, help="encounters per generated set (default 1000)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--models-dir", help="the MIT LL encounter-model files (default: $COMPANION_ENCOUNTER_MODELS)")
    p.add_argument("--traffic-samples", type=Path, help="the traffic library's data/samples folder")
    p.add_argument("--per-window", type=int, default=4,
                   help="placements of each recorded window against a drone route (default 4)")
    p.add_argument("--sensor", default="adsb", choices=sorted(PRESETS), help="the sensing compared with the truth")
    p.add_argument("--workers", type=int, default=None)
    args = p.parse_args(argv)
    models_dir = args.models_dir or os.environ.get("COMPANION_ENCOUNTER_MODELS")
    sets = build_sets(args.out / "sets", args.n, args.seed, models_dir, args.traffic_samples, args.per_window)
    results = {}
    for name, path in sets.items():
        for sensing in ("truth", args.sensor):
            results[(name, sensing)] = fly(path, None if sensing == "truth" else sensing, args.workers)
    text = table(results)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "world.json").write_text(json.dumps({f"{n} | {s}": r for (n, s), r in results.items()}, indent=1))
    (args.out / "world.md").write_text(text + "\n")
    plot(results, args.out / "world.png")
    print(f"sets: {args.out / 'sets'}  json: {args.out / 'world.json'}  plot: {args.out / 'world.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

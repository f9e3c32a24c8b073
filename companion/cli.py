"""``companion``: the command line.

    companion simulate SCENARIO.toml [--resolver NAME] [--plot OUT.png] [--trace DIR] [--sensor FILE|PRESET]
    companion evaluate ENCOUNTERS.jsonl [--resolver NAME[,NAME...]] [--trace DIR] [--json OUT]
                                        [--plot OUT.png] [--workers N] [--baseline NAME] [--sensor FILE|PRESET]
    companion evaluate [ENCOUNTERS.jsonl | --model NAME --n N --seed S] [--cluster tcp://HOST:8786 | --workers N]
                       [--out DIR [--outcomes] [--max-shards K]] [--shard-size N] [--stream]   (docs/scale.md)
    companion encounters generate --n N --seed S -o FILE [--model NAME] [--models-dir DIR]
    companion encounters from-adsb INPUT... -o FILE --seed S [--window-s S] [--max-gap-s S] [--per-window N]

Bad input ends with one line on stderr naming the file, the key and the reason (a ``ConfigError``), or
``<command line>``, the flag and the reason (a ``FlagError``), and exit status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from collections import defaultdict
from pathlib import Path

from companion.config.scenario import RESOLVER_MODES, Scenario, load_encounters, load_scenario, read_sensor_option
from companion.config.schema import ConfigError, FlagError
from companion.core.sensing import PRESETS
from companion.evaluation.encounter_models import MODELS as GENERATE_MODELS
from companion.extras import MissingExtra


def _resolver_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    for name in names:
        if name not in RESOLVER_MODES:
            raise argparse.ArgumentTypeError(f"unknown resolver {name!r} (known: {', '.join(RESOLVER_MODES)})")
    return names


def _resolver(text: str) -> str:
    names = _resolver_list(text)
    if len(names) != 1:
        raise argparse.ArgumentTypeError("give exactly one resolver")
    return names[0]


def _with_sensor(scenarios: list[Scenario], option: str | None) -> list[Scenario]:
    """The scenarios with ``--sensor``'s sensor (a preset or a ``[sensor]`` TOML file) in place of their own,
    its seed kept (each encounter's stream comes from that seed and its id); unchanged without the option."""
    if option is None:
        return scenarios
    sensor = read_sensor_option(option)
    return [dataclasses.replace(s, sensor=sensor) for s in scenarios]


def cmd_simulate(args) -> int:
    from companion.config.traces import write_trace
    from companion.core.metrics import outcome
    from companion.core.simulate import simulate

    if args.id is not None:
        scenario = next((s for s in load_encounters(args.scenario) if s.id == args.id), None)
        if scenario is None:
            raise ConfigError(args.scenario, "id", f"no encounter with id {args.id!r}")
    else:
        scenario = load_scenario(args.scenario)
    (scenario,) = _with_sensor([scenario], args.sensor)
    name = args.resolver or scenario.resolver.mode
    trace = simulate(scenario, name)
    result = outcome(scenario, trace, name)
    sep = "n/a" if result.min_separation_m is None else f"{result.min_separation_m:.1f}"
    print(f"{scenario.id} [{name}] min_separation_m={sep} los={result.los} nmac={result.nmac} "
          f"reached={result.reached} extra_path={100 * result.extra_path:.2f}% avoidance_s={result.avoidance_s:.1f} "
          f"heading_reversals={result.heading_reversals} duration_s={result.duration_s:.1f}")
    if args.trace:
        path = write_trace(Path(args.trace) / f"{args.id or Path(args.scenario).stem}.csv", trace.t_s, trace.own_nea_m,
                           trace.intruder_nea_m)
        print(f"trace: {path}")
    if args.plot:
        from companion.evaluation.plots import plot_trajectory

        print(f"plot: {plot_trajectory(scenario, trace, name, args.plot, result)}")
    return 0


def cmd_evaluate(args) -> int:
    from companion.evaluation.evaluate import (
        add_risk_ratios,
        outcomes_json,
        run_all,
        summarise,
    )

    if _streaming(args):
        return _evaluate_streaming(args)
    if args.encounters is None:
        raise FlagError("ENCOUNTERS", "give an encounter set (JSON Lines) or --model NAME --n N --seed S")
    scenarios = load_encounters(args.encounters)
    if not scenarios:
        raise ConfigError(args.encounters, "<file>", "holds no encounters")
    scenarios = _with_sensor(scenarios, args.sensor)
    outcomes_by_resolver = defaultdict(list)
    for name in args.resolver or [None]:
        trace_dir = None
        if args.trace:
            trace_dir = Path(args.trace) / name if args.resolver and len(args.resolver) > 1 else Path(args.trace)
        for result in run_all(scenarios, name, trace_dir, args.workers, progress=not args.quiet):
            outcomes_by_resolver[result.resolver].append(result)
    if args.baseline:
        # The baseline on the same encounters: reused if it was among the resolvers flown, else flown
        # here (no traces) and shown first.
        if args.resolver and args.baseline in args.resolver:
            baseline_outcomes = outcomes_by_resolver[args.baseline]
        else:
            baseline_outcomes = run_all(scenarios, args.baseline, None, args.workers, progress=not args.quiet,
                                        label=f"{args.baseline} (baseline)")
            if args.baseline not in outcomes_by_resolver:
                outcomes_by_resolver = {args.baseline: baseline_outcomes, **outcomes_by_resolver}
    summaries = {name: summarise(v) for name, v in outcomes_by_resolver.items()}
    if args.baseline:
        add_risk_ratios(summaries, outcomes_by_resolver, args.baseline, baseline_outcomes)
    _print_summaries(summaries, args.baseline)
    if args.json:
        _write_json(args.json, outcomes_json(outcomes_by_resolver, summaries))
        print(f"json: {args.json}")
    if args.plot:
        from companion.evaluation.plots import plot_evaluation

        print(f"plot: {plot_evaluation(summaries, outcomes_by_resolver, args.plot)}")
    return 0


def _print_summaries(summaries: dict, baseline: str | None) -> None:
    from companion.evaluation.evaluate import format_risk_table, format_table

    print(format_table(summaries))
    if baseline:
        print()
        print(format_risk_table(summaries))


def _write_json(path: str, data) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(data, indent=1))


def _streaming(args) -> bool:
    """The sharded engine (companion.evaluation.scale): generated encounters, a cluster, a run directory,
    or asked for; else the in-memory path (every outcome kept: --json per encounter, --plot)."""
    return bool(args.model or args.cluster or args.out or args.stream)


def _evaluate_streaming(args) -> int:
    from companion.evaluation import scale
    from companion.evaluation.encounter_models import ModelError, models_dir
    from companion.evaluation.summary import finalise

    if args.model and args.encounters:
        raise FlagError("--model", f"give an encounter set or --model, not both (got {args.encounters!r} too)")
    if args.plot:
        raise FlagError("--plot", "needs every outcome in memory: not with --model, --cluster, --out or --stream "
                                  "(run it on a set file without those)")
    if args.outcomes and not args.out:
        raise FlagError("--outcomes", "writes its shards under --out DIR: give --out")
    for flag, value in (("--shard-size", args.shard_size), ("--max-shards", args.max_shards),
                        ("--workers", args.workers)):
        if value is not None and value < 1:
            raise FlagError(flag, f"must be >= 1, got {value}")
    if args.model:
        if args.n is None or args.seed is None:
            raise FlagError("--model", "needs --n N and --seed S")
        if args.n < 1:
            raise FlagError("--n", f"must be >= 1, got {args.n}")
        if args.seed < 0:
            raise FlagError("--seed", f"must be >= 0, got {args.seed}")
        if args.model != "straight":
            try:
                models_dir(args.models_dir)
            except ModelError as exc:
                raise FlagError("--models-dir", str(exc)) from None
        source = scale.model_source(args.model, args.n, args.seed, args.models_dir)
    elif args.encounters is None:
        raise FlagError("ENCOUNTERS", "give an encounter set (JSON Lines) or --model NAME --n N --seed S")
    else:
        source = scale.set_source(args.encounters)
    sensor = None if args.sensor is None else read_sensor_option(args.sensor)
    runs = tuple(args.resolver) if args.resolver else (None,)
    plan = scale.Plan(source, runs, args.baseline, sensor, args.shard_size,
                      None if args.trace is None else str(Path(args.trace).resolve()), bool(args.outcomes))
    try:
        result = scale.run(plan, args.out, args.workers, args.cluster, args.max_shards, progress=not args.quiet)
    except scale.RunMismatch as exc:
        raise FlagError("--out", str(exc)) from None
    if not result.complete:
        print(f"stopped with {result.finished} of {result.shards} shards finished ({result.summary['encounters']} "
              f"encounters): run again with the same arguments to continue")
        return 3
    if result.summary["encounters"] == 0:
        raise ConfigError(args.encounters or args.model, "<file>", "holds no encounters")
    order = ([args.baseline] if args.baseline and args.baseline not in (args.resolver or []) else [])
    order += list(args.resolver or [])
    summaries = finalise(result.summary, order, args.baseline)
    _print_summaries(summaries, args.baseline)
    if args.json:
        _write_json(args.json, {name: {"summary": s} for name, s in summaries.items()})
        note = "" if args.outcomes else " (summaries only: per-encounter outcomes with --out DIR --outcomes)"
        print(f"json: {args.json}{note}")
    if args.out:
        print(f"run: {args.out} (summary.json, shards/{', outcomes/' if args.outcomes else ''})")
    return 0


def cmd_generate(args) -> int:
    from companion.evaluation.encounter_models import ModelError, generate_model

    try:
        encounters = generate_model(args.model, args.n, args.seed, args.models_dir)
    except ModelError as exc:
        raise FlagError("--models-dir", str(exc)) from None  # a missing or unreadable parameter file
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("".join(json.dumps(e) + "\n" for e in encounters))
    print(f"wrote {len(encounters)} encounters to {out}")
    return 0


def cmd_from_adsb(args) -> int:
    from companion.evaluation.recorded import from_recordings

    for flag, value in (("--window-s", args.window_s), ("--max-gap-s", args.max_gap_s), ("--per-window", args.per_window)):
        if not value > 0:
            raise FlagError(flag, f"must be > 0, got {value}")
    encounters, summary = from_recordings(args.inputs, args.seed, args.window_s, args.max_gap_s, args.per_window)
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("".join(json.dumps(e) + "\n" for e in encounters))
    print(f"read {summary['reports']} reports of {summary['aircraft']} aircraft ({summary['skipped']} without a "
          f"position skipped): {summary['windows']} windows; wrote {len(encounters)} encounters to {out}")
    return 0


SENSOR_HELP = (f"the ADS-B receiver every encounter flies with, in place of its own [sensor]: a preset "
               f"({', '.join(PRESETS)}) or a TOML file with a [sensor] table (docs/config.md)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="companion", description="Detect-and-avoid companion for UAVs.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("simulate", help="fly one scenario in fast time and plot it")
    p.add_argument("scenario", help="a TOML scenario, or an encounter set with --id")
    p.add_argument("--id", help="the encounter to fly from a JSON Lines encounter set")
    p.add_argument("--resolver", type=_resolver, help=f"one of {', '.join(RESOLVER_MODES)} (default: the scenario's)")
    p.add_argument("--plot", metavar="OUT.png")
    p.add_argument("--trace", metavar="DIR")
    p.add_argument("--sensor", metavar="FILE|PRESET", help=SENSOR_HELP)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("evaluate", help="fly an encounter set in fast time and summarise the outcomes")
    p.add_argument("encounters", nargs="?", help="a JSON Lines encounter set (or --model to generate them)")
    p.add_argument("--resolver", type=_resolver_list,
                   help="a resolver or a comma-separated list, compared side by side (default: each encounter's)")
    p.add_argument("--trace", metavar="DIR", help="write DIR/<id>.csv (DIR/<resolver>/<id>.csv for several)")
    p.add_argument("--json", metavar="OUT")
    p.add_argument("--plot", metavar="OUT.png")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes (default: one per core); with the sharded engine a local Dask cluster "
                        "of N processes on 127.0.0.1, 1 = in this process")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--baseline", type=_resolver, metavar="NAME",
                   help="also fly this resolver (usually none) on the same encounters and report NMAC and LoS "
                        "risk ratios against it, with 95 %% confidence intervals")
    p.add_argument("--sensor", metavar="FILE|PRESET", help=SENSOR_HELP)
    big = p.add_argument_group(
        "at scale (docs/scale.md)", "with any of --model, --cluster, --out, --stream the encounters are flown in "
        "shards and only their summaries merged (memory flat; extra path p95 and median min separation from "
        "histograms of 0.01 %% and 1 m bins); no --plot, --json holds the summaries")
    big.add_argument("--model", choices=GENERATE_MODELS,
                       help="generate the encounters on the workers (encounter_models.generate_range) instead of a set")
    big.add_argument("--n", type=int, help="with --model: how many encounters")
    big.add_argument("--seed", type=int, help="with --model: the seed (encounter k drawn from (seed, k))")
    big.add_argument("--models-dir", metavar="DIR",
                       help="the encounter-model parameter files (default: $COMPANION_ENCOUNTER_MODELS)")
    big.add_argument("--cluster", metavar="tcp://HOST:8786", help="an existing Dask scheduler's address")
    big.add_argument("--out", metavar="DIR", help="the run's directory: its arguments, each finished shard's "
                       "summary and summary.json; a rerun with the same arguments continues from it")
    big.add_argument("--outcomes", action="store_true", help="also write per-encounter outcomes as shards "
                       "(DIR/outcomes/NNNNNN.jsonl)")
    big.add_argument("--shard-size", type=int,
                     help="encounters per shard (default: at most 2048, equal shards, an even number of them)")
    big.add_argument("--max-shards", type=int, metavar="K",
                       help="fly at most K shards this time, then stop (exit status 3; rerun to continue)")
    big.add_argument("--stream", action="store_true", help="the sharded engine on a set file without --out")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("encounters", help="encounter sets")
    enc = p.add_subparsers(dest="action", required=True)
    g = enc.add_parser("generate", help="write a mixed random encounter set (JSON Lines)")
    g.add_argument("--n", type=int, required=True)
    g.add_argument("--seed", type=int, required=True)
    g.add_argument("-o", "--output", required=True)
    g.add_argument("--model", default="straight", choices=GENERATE_MODELS,
                   help="straight: straight-line intruders by category (the default); the others: intruder tracks "
                        "sampled from the MIT Lincoln Laboratory encounter models")
    g.add_argument("--models-dir", metavar="DIR",
                   help="the encounter-model parameter files (default: $COMPANION_ENCOUNTER_MODELS)")
    g.set_defaults(func=cmd_generate)
    g = enc.add_parser("from-adsb", help="encounter sets from recorded ADS-B (tlog, OpenSky CSV/JSON) placed on "
                                         "random drone routes")
    g.add_argument("inputs", nargs="+", metavar="INPUT", help="a .tlog, or OpenSky-style state vectors (.csv, .json)")
    g.add_argument("-o", "--output", required=True)
    g.add_argument("--seed", type=int, required=True)
    g.add_argument("--window-s", type=float, default=240.0, help="length of each recorded window (default 240)")
    g.add_argument("--max-gap-s", type=float, default=10.0,
                   help="a sampling gap longer than this splits a flight (default 10)")
    g.add_argument("--per-window", type=int, default=1, help="placements of each window (default 1)")
    g.set_defaults(func=cmd_from_adsb)

    from companion.daemon.run import add_run_parser
    from companion.sitl.cli import add_sitl_parser

    add_run_parser(sub)
    add_sitl_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, FlagError, MissingExtra) as exc:
        print(f"companion: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader went away (`| head`): not an error of ours; keep Python's exit quiet.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())

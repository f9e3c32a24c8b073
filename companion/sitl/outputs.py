"""What a ``companion sitl`` run of either kind prints and writes: the summary line, the daemon's line (beside
a real SITL binary), and the logs, trace, JSON and plot the flags ask for."""

from __future__ import annotations

import json
from pathlib import Path

from companion.core.simulate import Trace


def format_summary(s: dict) -> str:
    sep = "n/a" if s["min_separation_m"] is None else f"{s['min_separation_m']:.1f}"
    return (f"{s['scenario']} [{s['resolver']}, {s['autopilot']}, sitl x{s['speedup']:g}] min_separation_m={sep} los={s['los']} "
            f"nmac={s['nmac']} reached={s['reached']} extra_path={100 * s['extra_path']:.2f}% "
            f"avoidance_s={s['avoidance_s']:.1f} alt_deviation_m={s['alt_deviation_m']:.1f} mode_changes={s['mode_changes']} ({' -> '.join(s['modes'])})")


def format_daemon_line(s: dict) -> str:
    d = s["daemon"]
    return (f"daemon: tracks max {d['max_tracks']}, traffic accepted {d['traffic_accepted']}, conflicts "
            f"{d['conflicts']}, GUIDED entries {d['guided_entries']}, returns to AUTO {d['auto_returns']}; "
            f"ADSB_VEHICLE sent to the autopilot {s['adsb_sent']}")


def write_outputs(args, summary: dict, scenario, trace: Trace, resolver: str, result) -> None:
    """Where the logs are, and the trace, JSON and plot the flags ask for (a sitl run of either kind)."""
    print(f"tlog: {', '.join(summary['tlog'])}\ndecisions: {', '.join(summary['decisions'])}")
    if args.trace and summary.get("trace"):
        print(f"trace: {summary['trace']}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=1))
        print(f"json: {args.json}")
    if args.plot:
        from companion.evaluation.plots import plot_trajectory

        print(f"plot: {plot_trajectory(scenario, trace, resolver, args.plot, result)}")

"""The soak run: the daemon flies at least a simulated hour of endless random traffic.

    python benchmarks/soak.py [--sim-s 3600] [--speedup 30] [--traffic 8] [--conflicts 0.3] [--seed 1]

sim-bridge flies ``configs/soak_loop.toml`` (a plane on a 4 km square, ``--loop-mission``: a
DO_JUMP back to the first waypoint for ever) with ``--random-traffic N``: N intruders at a time
appearing, crossing and leaving, a share of them aimed at the ownship. The daemon (``companion
run``, its own process) and our observer are started as by ``companion sitl``
(:class:`companion.sitl.bundled.SitlRun`). Meanwhile this script samples the daemon's resident
memory (VmRSS from /proc/PID/status) every second of wall time; afterwards it reads the daemon's
decision log (decisions per simulated second, in ten windows) and the simulator's ground truth
(losses of separation: the ownship inside an intruder's r1/r2 ellipse, co-altitude).

Targets, after the warm-up (the first ``--warmup`` share of the run): RSS at the end at most 10 %
above RSS at the end of the warm-up, and every window's decision rate at least 90 % of the median
window's. It prints the figures, saves a plot (``--out``/soak.png) and a JSON summary, and exits 1
if a target is missed, the daemon died or did not exit cleanly (status 0 on SIGTERM), or the
simulated time was not reached.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from companion.config.traces import read_trace
from companion.core.metrics import CO_ALTITUDE_M, NMAC_HORIZONTAL_M, NMAC_VERTICAL_M
from companion.protocol import ardupilot
from companion.sitl.bundled import SitlRun

ROOT = Path(__file__).resolve().parents[1]

SCENARIO = ROOT / "configs" / "soak_loop.toml"
WINDOWS = 10
RSS_GROWTH_MAX = 0.10
RATE_MIN_SHARE = 0.90


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def ground_truth(path: Path, r1_m: float, r2_m: float) -> dict:
    """Losses of separation, NMACs and the closest approach from the simulator's trace. Each slot's
    intruder flies a constant velocity, so its velocity is the difference of successive rows (a
    new intruder in the slot comes after at least one empty, NaN, row)."""
    _, rows = read_trace(path)
    t, own = rows[:, 0], rows[:, 1:4]
    k = (rows.shape[1] - 4) // 3
    intr = rows[:, 4:].reshape(len(rows), k, 3)
    dt = np.diff(t)[:, None]
    vel = (intr[1:, :, :2] - intr[:-1, :, :2]) / dt[..., None]
    d = own[1:, None, :2] - intr[1:, :, :2]
    horizontal = np.hypot(d[..., 0], d[..., 1])
    vertical = np.abs(own[1:, None, 2] - intr[1:, :, 2])
    co_alt = vertical < CO_ALTITUDE_M  # False where NaN
    course = np.arctan2(vel[..., 1], vel[..., 0])
    along = d[..., 0] * np.cos(course) + d[..., 1] * np.sin(course)
    across = -d[..., 0] * np.sin(course) + d[..., 1] * np.cos(course)
    inside = ((along / r1_m) ** 2 + (across / r2_m) ** 2 <= 1.0) & co_alt
    nmac = (horizontal < NMAC_HORIZONTAL_M) & (vertical < NMAC_VERTICAL_M)
    # an episode: a slot entering the state (LoS or NMAC) from outside it
    def episodes(mask):
        return int(np.count_nonzero(mask[1:] & ~mask[:-1]) + np.count_nonzero(mask[0]))
    present = np.isfinite(intr[:, :, 0])
    arrivals = int(np.count_nonzero(present[1:] & ~present[:-1]) + np.count_nonzero(present[0]))
    sep = np.where(co_alt, horizontal, np.inf)
    closest = sep.min(axis=1)
    return {"los": episodes(inside), "los_s": float(inside.any(axis=1).sum() * np.median(dt)),
            "nmac": episodes(nmac), "intruders": arrivals,
            "min_separation_m": None if not np.isfinite(closest).any() else round(float(closest.min()), 1),
            "within_500_m": episodes(sep < 500.0),
            "t_s": t[1:], "closest_m": closest}


def decision_windows(events: list[dict], t0_s: float, sim_s: float) -> list[float]:
    """Decisions per simulated second in each of WINDOWS equal windows of the run."""
    times = np.array([e["t_s"] for e in events if e.get("event") == "decision" and e.get("t_s") is not None])
    edges = t0_s + np.linspace(0.0, sim_s, WINDOWS + 1)
    counts, _ = np.histogram(times, edges)
    return [round(float(c) / (sim_s / WINDOWS), 2) for c in counts]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sim-s", type=float, default=3600.0, help="simulated seconds to fly (default 3600)")
    p.add_argument("--speedup", type=float, default=10.0,
                   help="simulated time K times the wall clock (default 10: what two shared cores hold at 10 "
                        "decisions/s; at 20 the daemon falls behind)")
    p.add_argument("--traffic", type=int, default=8, help="random intruders at a time (default 8)")
    p.add_argument("--conflicts", type=float, default=0.3, help="share aimed at the ownship (default 0.3)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--warmup", type=float, default=0.1, help="share of the run before RSS is judged (default 0.1)")
    p.add_argument("--out", default=str(ROOT / "out" / "soak"), help="plot, summary and logs (default out/soak)")
    p.add_argument("--no-plot", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for old in (out / "logs").glob("daemon-*"):
        old.unlink()
    sim_args = ["--random-traffic", str(args.traffic), "--random-conflicts", f"{args.conflicts:g}", "--loop-mission"]
    run = SitlRun(SCENARIO, args.speedup, log_dir=out / "logs", trace_dir=out / "trace", seed=args.seed,
                  sim_args=sim_args)
    run.time_limit_s = args.sim_s  # the simulator's and the daemon's own limits follow it
    samples: list[tuple[float, float, int]] = []  # (sim s, wall s, RSS kB)
    problems: list[str] = []
    wall0 = time.monotonic()
    daemon_status = None
    try:
        run.start()
        obs = run.observer
        from tqdm import tqdm

        bar = tqdm(total=round(args.sim_s), unit="sim s", disable=args.quiet, dynamic_ncols=True)
        next_sample = 0.0
        while True:
            run.pump(0.1)
            sim_t = obs.boot_s - obs.started_boot_s
            wall = time.monotonic()
            if wall >= next_sample:
                next_sample = wall + 1.0
                kb = rss_kb(run.daemon.proc.pid)
                if kb is not None:
                    samples.append((sim_t, wall - wall0, kb))
                bar.set_postfix(rss_mb=f"{(kb or 0) / 1024:.1f}", guided=sum(
                    1 for a, b in zip(obs.modes, obs.modes[1:]) if b[1] == ardupilot.PLANE_MODES["GUIDED"]))
            bar.update(max(0, min(round(sim_t), round(args.sim_s)) - bar.n))
            if sim_t >= args.sim_s:
                break
            if not run.daemon.alive or not run.sim.alive:
                problems.append(f"{'daemon' if not run.daemon.alive else 'simulator'} died at t = {sim_t:.0f} s: "
                                + " | ".join((run.daemon if not run.daemon.alive else run.sim).lines[-5:]))
                break
        bar.close()
    finally:
        run.stop()
        daemon_status = run.daemon.proc.returncode if run.daemon is not None else None
    wall_s = time.monotonic() - wall0
    if daemon_status != 0:
        problems.append(f"the daemon's exit status on SIGTERM was {daemon_status}")

    events = [json.loads(line) for path in run.files(".jsonl") for line in path.read_text().splitlines() if line]
    summary = next((e for e in reversed(events) if e.get("event") == "summary"), {})
    t0 = run.observer.started_boot_s or 0.0
    rates = decision_windows(events, t0, args.sim_s)
    median_rate = float(np.median(rates))
    low = [i for i, r in enumerate(rates) if r < RATE_MIN_SHARE * median_rate]
    if low:
        problems.append(f"decision rate below {RATE_MIN_SHARE:.0%} of the median ({median_rate:g}/s) in windows {low}")
    warm = [s for s in samples if s[0] >= args.warmup * args.sim_s]
    rss = {}
    if warm:
        start_kb, end_kb = warm[0][2], warm[-1][2]
        rss = {"first_mb": round(samples[0][2] / 1024, 1), "after_warmup_mb": round(start_kb / 1024, 1),
               "end_mb": round(end_kb / 1024, 1), "max_mb": round(max(s[2] for s in samples) / 1024, 1),
               "growth": round(end_kb / start_kb - 1.0, 4)}
        if rss["growth"] >= RSS_GROWTH_MAX:
            problems.append(f"RSS grew {rss['growth']:.1%} after the warm-up (target < {RSS_GROWTH_MAX:.0%})")
    else:
        problems.append("no RSS sample after the warm-up")
    zone = run.scenario.zone
    truth = ground_truth(run.trace_path, zone.r1_m, zone.r2_m)
    modes = run.observer.modes
    guided = ardupilot.mode_table(run.scenario.ownship.vehicle)["GUIDED"]
    guided_entries = sum(1 for a, b in zip(modes, modes[1:]) if b[1] == guided and a[1] != guided)
    figures = {
        "sim_s": args.sim_s, "speedup": args.speedup, "wall_s": round(wall_s, 1), "traffic": args.traffic,
        "conflict_share": args.conflicts, "seed": args.seed, "rss": rss,
        "decisions_per_sim_s": rates, "decisions": summary.get("counters", {}).get("decisions"),
        "conflicts": summary.get("conflicts"), "guided_entries_daemon": summary.get("guided_entries"),
        "auto_returns": summary.get("auto_returns"), "guided_entries_observed": guided_entries,
        "mode_changes": len(modes) - 1, "intruders": truth["intruders"], "within_500_m": truth["within_500_m"],
        "los": truth["los"], "los_s": truth["los_s"], "nmac": truth["nmac"],
        "min_separation_m": truth["min_separation_m"],
        "counters": summary.get("counters"), "traffic_table": summary.get("traffic"),
        "turn_ms": summary.get("turn_ms"), "max_turn_ms": summary.get("max_turn_ms"),
        "daemon_exit_status": daemon_status, "problems": problems,
    }
    (out / "soak.json").write_text(json.dumps(figures, indent=1))
    print(f"soak: {args.sim_s:g} simulated s at x{args.speedup:g} in {wall_s:.0f} s wall; {args.traffic} random "
          f"intruders at a time ({args.conflicts:.0%} aimed at us), seed {args.seed}")
    if rss:
        print(f"  daemon RSS MB: first {rss['first_mb']}, after warm-up {rss['after_warmup_mb']}, end {rss['end_mb']}, "
              f"max {rss['max_mb']}; growth after warm-up {100 * rss['growth']:+.1f} % (target < 10 %)")
    print(f"  decisions per simulated s, {WINDOWS} windows: {' '.join(f'{r:g}' for r in rates)} "
          f"(median {median_rate:g}; target: each >= {RATE_MIN_SHARE:.0%} of it)")
    print(f"  traffic: {truth['intruders']} intruders, {truth['within_500_m']} within 500 m co-altitude; daemon: "
          f"{figures['conflicts']} conflicts, {figures['guided_entries_daemon']} GUIDED entries "
          f"({guided_entries} seen by the simulator), {figures['auto_returns']} returns to AUTO")
    print(f"  ground truth: LoS {truth['los']} ({truth['los_s']:.1f} s), NMAC {truth['nmac']}, min separation "
          f"{truth['min_separation_m']} m")
    counters = figures["counters"] or {}
    print(f"  counters: {json.dumps(counters, separators=(',', ':'))}")
    print(f"  traffic table: {json.dumps(figures['traffic_table'], separators=(',', ':'))}; turn ms "
          f"{figures['turn_ms']}, max {figures['max_turn_ms']}; exit status {daemon_status}")
    if not args.no_plot:
        print(f"  plot: {plot(out / 'soak.png', samples, rates, args, truth, zone)}")
    print(f"  summary: {out / 'soak.json'}; logs: {out / 'logs'}; ground truth: {run.trace_path}")
    for problem in problems:
        print(f"soak: FAILED: {problem}")
    if not problems:
        print("soak: all targets met")
    return 1 if problems else 0


def plot(path: Path, samples, rates, args, truth, zone) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    sim = np.array([s[0] for s in samples]) / 60.0
    axes[0].plot(sim, np.array([s[2] for s in samples]) / 1024.0)
    axes[0].axvline(args.warmup * args.sim_s / 60.0, color="grey", ls="--", label="end of warm-up")
    axes[0].set_ylabel("daemon RSS (MB)")
    axes[0].legend(loc="lower right")
    width = args.sim_s / WINDOWS / 60.0
    axes[1].bar((np.arange(WINDOWS) + 0.5) * width, rates, width=0.9 * width)
    axes[1].set_ylabel("decisions / simulated s")
    closest = np.where(np.isfinite(truth["closest_m"]), truth["closest_m"], np.nan)
    axes[2].plot(truth["t_s"] / 60.0, closest, lw=0.6)
    axes[2].axhline(zone.r2_m, color="red", ls="--", label=f"r2 = {zone.r2_m:g} m")
    axes[2].set_yscale("log")
    axes[2].set_ylabel("nearest co-altitude intruder (m)")
    axes[2].set_xlabel("simulated time (min)")
    axes[2].legend(loc="lower right")
    fig.suptitle(f"soak: {args.sim_s / 3600:g} simulated h at x{args.speedup:g}, {args.traffic} random intruders, "
                 f"LoS {truth['los']}, NMAC {truth['nmac']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":
    sys.exit(main())

"""Evaluation at scale: the sharded engine serially and on a local Dask cluster, and one large run.

    python benchmarks/bench_scale.py [--n N] [--model NAME] [--resolver NAME] [--sensor PRESET]
                                     [--big N] [--big-workers W] [--out DIR] [--outcomes]

Runs ``companion evaluate --model NAME --n N --seed 1`` as a command, once with ``--workers 1``
(in one process) and once with ``--workers 2`` (a local Dask cluster of 2 worker processes), and
prints encounters per second for each, their ratio, and whether the two summaries are identical
(they must be). Wall times include the start-up (and the cluster's). ``--big N`` then runs N
encounters on ``--big-workers`` workers into ``--out`` and prints its wall time and the peak
memory of the whole process tree (the command, the scheduler and the workers, sampled every 0.2 s):
their proportional set sizes summed (a library page that every worker maps counts once, as in
physical memory), and beside it their resident set sizes summed (every shared page counted in each
process: an upper bound). The default (8,192 straight encounters, cone: four shards, so that two
workers share them) takes about a minute on two cores.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from companion.evaluation.scale import default_shard_size


def tree_memory(pid: int) -> tuple[int, int]:
    """The memory of ``pid`` and its descendants, in bytes (0 when gone): their proportional set sizes summed
    (a page shared by k of them counts 1/k in each: the libraries every worker maps, Numba's LLVM among
    them, count once, as in physical memory), and their resident set sizes summed (shared pages counted
    in every process that maps them: an upper bound)."""
    try:
        import psutil
    except ImportError:  # without psutil (it comes with dask[distributed]): the process alone, from /proc
        try:
            fields = dict(line.split(":", 1) for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines()[1:])
            return int(fields["Pss"].split()[0]) * 1024, int(fields["Rss"].split()[0]) * 1024
        except (OSError, KeyError, ValueError):
            return 0, 0
    try:
        root = psutil.Process(pid)
        processes = [root, *root.children(recursive=True)]
    except psutil.Error:
        return 0, 0
    pss = rss = 0
    for process in processes:
        try:
            info = process.memory_full_info()
        except psutil.Error:
            continue
        pss, rss = pss + info.pss, rss + info.rss
    return pss, rss


def children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def become_subreaper() -> None:
    """Have this process adopt its orphaned descendants (Linux): the local cluster's workers are children of a
    fork server that the command does not wait for, so their CPU times reach RUSAGE_CHILDREN only once this
    process reaps them (:func:`reap_orphans`)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER
    except (OSError, AttributeError):
        pass  # elsewhere the workers' CPU times may be missing from the figures


def reap_orphans(timeout_s: float = 10.0) -> None:
    """Wait for the descendants left when the command exits (the fork server and its workers, closing)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            time.sleep(0.02)


def evaluate(args: list[str], out: Path) -> tuple[float, float, tuple[int, int], dict]:
    """Run ``companion evaluate ARGS --out OUT --quiet``: wall seconds, CPU seconds of the whole process tree
    (every process of it reaped here or by the command), the tree's peak memory (PSS and RSS
    sums, :func:`tree_memory`), the merged summary."""
    cpu0 = children_cpu_s()
    cmd = [sys.executable, "-m", "companion.cli", "evaluate", *args, "--out", str(out), "--quiet"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peak_pss = peak_rss = 0
    stop = threading.Event()

    def sample():
        nonlocal peak_pss, peak_rss
        while not stop.is_set():
            pss, rss = tree_memory(proc.pid)
            peak_pss, peak_rss = max(peak_pss, pss), max(peak_rss, rss)
            stop.wait(0.2)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    stdout, stderr = proc.communicate()
    wall = time.perf_counter() - t0
    stop.set()
    sampler.join()
    reap_orphans()
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{stderr}")
    summary = json.loads((out / "summary.json").read_text())["summary"]
    return wall, children_cpu_s() - cpu0, (peak_pss, peak_rss), summary


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=8192)
    parser.add_argument("--model", default="straight")
    parser.add_argument("--models-dir", default=None)
    parser.add_argument("--resolver", default="cone")
    parser.add_argument("--sensor", default=None, help="a sensor preset for every encounter (e.g. adsb)")
    parser.add_argument("--big", type=int, default=0, help="also run this many encounters (e.g. 1000000)")
    parser.add_argument("--big-workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", default=None, help="the large run's directory (kept; default: a temporary one)")
    parser.add_argument("--outcomes", action="store_true",
                        help="the large run also writes per-encounter outcomes (to find its rare events again)")
    args = parser.parse_args()
    become_subreaper()
    common = ["--model", args.model, "--seed", "1", "--resolver", args.resolver]
    if args.models_dir:
        common += ["--models-dir", args.models_dir]
    if args.sensor:
        common += ["--sensor", args.sensor]
    scratch = Path(tempfile.mkdtemp(prefix="bench_scale_"))
    try:
        print(f"evaluate --model {args.model} --resolver {args.resolver}{' --sensor ' + args.sensor if args.sensor else ''}"
              f", {args.n} encounters, seed 1 ({os.cpu_count()} cores)")
        load = os.getloadavg()[0]
        print(f"load average before: {load:.2f}" + (" (other processes are running: the figures below are skewed)"
                                                     if load > 0.5 else ""))
        print(f"{'engine':>34} {'wall s':>8} {'enc/s':>8} {'enc/s/worker':>13} {'CPU s':>7} {'enc/CPU s':>10} "
              f"{'peak MB PSS':>12} {'RSS sum':>8}")
        results = {}
        for workers in (1, 2):
            wall, cpu, peak, summary = evaluate(common + ["--n", str(args.n), "--workers", str(workers)],
                                                scratch / f"w{workers}")
            results[workers] = (wall, summary, cpu)
            engine = "in one process (--workers 1)" if workers == 1 else f"local Dask, --workers {workers}"
            print(f"{engine:>34} {wall:>8.1f} {args.n / wall:>8.1f} {args.n / wall / workers:>13.1f} {cpu:>7.1f} "
                  f"{args.n / cpu:>10.1f} {peak[0] / 2**20:>12.0f} {peak[1] / 2**20:>8.0f}")
        print(f"speed-up 1 -> 2 workers: {results[1][0] / results[2][0]:.2f}x in wall time; "
              f"{2 * results[1][2] / results[2][2]:.2f}x if each worker had a core to itself (2 x the ratio of CPU "
              f"times: other load on the machine does not change it); summaries identical: "
              f"{results[1][1] == results[2][1]}")
        if args.big:
            out = Path(args.out) if args.out else scratch / "big"
            if out.exists() and not (out / "run.json").exists():
                raise SystemExit(f"{out} exists and is not a run directory")
            # A run directory with finished shards is resumed: the rates are of what this call flies.
            done = len(list((out / "shards").glob("*.json"))) if out.exists() else 0
            flown = max(1, args.big - done * default_shard_size(args.big))
            resumed = f", resuming after {done} finished shards" if done else ""
            wall, cpu, peak, summary = evaluate(common + ["--n", str(args.big), "--workers", str(args.big_workers)]
                                                + (["--outcomes"] if args.outcomes else []), out)
            print(f"large run: {args.big} encounters on {args.big_workers} workers{resumed}: {flown} flown in "
                  f"{wall:.0f} s wall ({flown / wall:.1f} enc/s, {wall / 60:.1f} min), {cpu:.0f} CPU s "
                  f"({flown / cpu:.1f} enc per CPU s), peak memory {peak[0] / 2**20:.0f} MB PSS, {peak[1] / 2**20:.0f} MB "
                  f"RSS summed (all processes), {summary['encounters']} encounters in the summary; run directory {out}")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Evaluation at scale: shards of encounters flown on Dask (or serially), summaries streamed and merged.

Theory of operation
-------------------
A run is a list of *shards*, fixed by the arguments alone (never by the number of workers): a
range of encounter indices of a generated model (``("model", name, seed, start, stop)``: the
worker draws them with :func:`companion.evaluation.encounter_models.generate_range`, each from
``(seed, index)``), or a range of lines of an encounter set (its byte offset, so a worker reads its
lines alone; the file must be where the workers can read it). A task carries that description,
never encounters, and returns the shard's partial summary (:mod:`companion.evaluation.summary`:
integers, a few kilobytes), so nothing large crosses the network. Each shard flies every resolver
(and the baseline) on its encounters, in lockstep batches of
:data:`~companion.evaluation.evaluate.BATCH`, so the paired 2x2 tables are counted where the
pairs are.

The client merges the partial summaries as they arrive. They are integers, so the merge is exact
and its order does not matter: the same arguments give the same summary on any number of
workers and any cluster. Memory is flat: the client holds the merged summary and a window of
tasks in flight (two per worker thread), not the outcomes.

With ``out_dir`` the arguments are written to ``out_dir/run.json`` and each finished shard's
summary to ``out_dir/shards/NNNNNN.json`` (written to a temporary name, then renamed: a file
there is whole). A restart with the same arguments loads those and flies the others; other
arguments are refused (:class:`RunMismatch`). ``outcomes`` writes each shard's per-encounter
outcomes to ``out_dir/outcomes/NNNNNN.jsonl`` (on the worker: a shared file system on a cluster).

Engines: ``cluster`` (a scheduler's address, ``tcp://host:8786``) uses an existing Dask cluster;
``workers > 1`` starts a local one of that many single-threaded worker processes on 127.0.0.1;
``workers == 1``, or Dask not installed, flies the shards in this process.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import uuid
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

from companion.config.scenario import encounter_object, scenario_from_dict
from companion.config.schema import ConfigError
from companion.evaluation import summary as S
from companion.evaluation.evaluate import BATCH, batches, run_batch

#: Encounters per shard at most unless told otherwise: one lockstep batch, a few seconds of work.
SHARD_SIZE = BATCH
#: A run of fewer encounters than twice this is one shard: narrower lockstep batches cost more per encounter
#: (512 about 45 % more than 2048, docs/scale.md).
MIN_SPLIT = 512
RUN_FILE = "run.json"
SUMMARY_FILE = "summary.json"


class RunMismatch(ValueError):
    """``out_dir`` holds a run made with other arguments."""


@dataclass(frozen=True)
class Shard:
    index: int
    start: int  # the first encounter's index in the run
    stop: int
    offset: int | None = None  # a set's shard: the byte offset of its first line
    line: int | None = None  # ... and that line's number (1-based), for error messages


@dataclass(frozen=True)
class Plan:
    """What a run flies: its source (``{"kind": "model", ...}`` or ``{"kind": "set", ...}``), its resolvers
    (None: each encounter's own), the baseline, the sensor in place of each encounter's (a
    :class:`~companion.core.sensing.SensorParams`), the shard size, and the side outputs."""

    source: dict
    runs: tuple[str | None, ...]
    baseline: str | None = None
    sensor: object | None = None
    shard_size: int | None = None  # None: default_shard_size of the run's length
    trace_dir: str | None = None
    outcomes: bool = False

    def flown(self) -> tuple[str | None, ...]:
        """The resolvers each shard flies: the runs, then the baseline if it is not among them."""
        return self.runs + ((self.baseline,) if self.baseline is not None and self.baseline not in self.runs else ())

    def arguments(self) -> dict:
        """Everything that decides the summary and the side outputs, JSON-ready (for ``run.json``); the package's
        version too (a run is not continued by another release; within one, by code changed meanwhile, it would be)."""
        from companion import __version__

        return json.loads(json.dumps({
            "version": __version__, "source": self.source, "runs": list(self.runs), "baseline": self.baseline,
            "sensor": None if self.sensor is None else asdict(self.sensor),  # type: ignore
            "shard_size": self.shard_size, "trace_dir": self.trace_dir, "outcomes": self.outcomes}))


def model_source(name: str, n: int, seed: int, models_dir: str | os.PathLike | None) -> dict:
    chosen = models_dir or os.environ.get("COMPANION_ENCOUNTER_MODELS")
    where = None if name == "straight" or not chosen else str(Path(chosen).resolve())
    return {"kind": "model", "model": name, "n": int(n), "seed": int(seed), "models_dir": where}


def set_source(path: str | os.PathLike) -> dict:
    p = Path(path).resolve()
    if not p.is_file():
        raise ConfigError(str(path), "<file>", "not found")
    return {"kind": "set", "path": str(p), "bytes": p.stat().st_size}


def default_shard_size(n: int) -> int:
    """The shard size of a run of ``n`` encounters unless told otherwise: at most :data:`SHARD_SIZE`, the
    shards as equal as they can be and, from ``2 * MIN_SPLIT`` encounters up, an even number of them. A run's
    last shard is otherwise a remainder, and an odd count leaves one of two workers idle at the end: 10,000
    encounters were 4 shards of 2048 and one of 1808, three for one worker and two for the other, where 6 of
    1667 are three each."""
    if n < 2 * MIN_SPLIT:
        return max(n, 1)
    count = -(-n // SHARD_SIZE)
    count += count % 2
    return -(-n // count)


def _set_length(path: str) -> int:
    with open(path, "rb") as f:
        return sum(1 for raw in f if raw.strip())


def shards(source: dict, shard_size: int | None = None) -> list[Shard]:
    """The run's shards, in order (``shard_size`` None: :func:`default_shard_size`); a set's are found by a
    pass over the file (its line offsets), after one that counts its lines when the size depends on it."""
    if shard_size is None:
        shard_size = default_shard_size(source["n"] if source["kind"] == "model" else _set_length(source["path"]))
    if shard_size < 1:
        raise ValueError(f"shard size must be >= 1, got {shard_size}")
    if source["kind"] == "model":
        n = source["n"]
        return [Shard(i, s, min(s + shard_size, n)) for i, s in enumerate(range(0, n, shard_size))]
    out: list[Shard] = []
    count = offset = 0
    start_offset = start_line = 0
    with open(source["path"], "rb") as f:
        for number, raw in enumerate(f, start=1):
            if raw.strip():
                if count % shard_size == 0:
                    if count:
                        out.append(Shard(len(out), count - shard_size, count, start_offset, start_line))
                    start_offset, start_line = offset, number
                count += 1
            offset += len(raw)
    if count:
        first = (count - 1) // shard_size * shard_size
        out.append(Shard(len(out), first, count, start_offset, start_line))
    return out


def _encounters(source: dict, shard: Shard) -> Iterator:
    if source["kind"] == "model":
        from companion.evaluation.encounter_models import generate_range

        for e in generate_range(source["model"], source["seed"], shard.start, shard.stop, source["models_dir"]):
            yield scenario_from_dict(e, f"{source['model']}:{source['seed']}")
        return
    path = source["path"]
    left = shard.stop - shard.start
    with open(path, "rb") as f:
        f.seek(shard.offset or 0)
        number = (shard.line or 1) - 1
        while left:
            raw = f.readline()
            number += 1
            if not raw:
                raise ConfigError(path, "<file>", f"ended before line {number}: changed since the run began?")
            if not raw.strip():
                continue
            where = f"{path}:{number}"
            yield scenario_from_dict(encounter_object(raw, where), where)
            left -= 1


def run_shard(plan: Plan, shard: Shard, out_dir: str | None = None) -> dict:
    """Fly one shard (on a worker): its partial summary; its outcomes to ``out_dir/outcomes`` if asked."""
    scenarios = list(_encounters(plan.source, shard))
    if plan.sensor is not None:
        scenarios = [dataclasses.replace(s, sensor=plan.sensor) for s in scenarios]
    by_run: dict[str | None, list] = {}
    for name in plan.flown():
        trace_dir = None
        if plan.trace_dir is not None and name in plan.runs:
            trace_dir = Path(plan.trace_dir) / name if len(plan.runs) > 1 and name else Path(plan.trace_dir)
        outcomes: list = [None] * len(scenarios)
        for chunk in batches(scenarios, BATCH):
            for i, o in zip(chunk, run_batch(([scenarios[i] for i in chunk], name, trace_dir))):
                outcomes[i] = o
        by_run[name] = outcomes
    flown = plan.flown()
    baseline_at = None if plan.baseline is None else flown.index(plan.baseline)
    summary = S.shard_summary([by_run[r] for r in flown], len(scenarios), baseline_at)
    if plan.outcomes and out_dir is not None:
        rows = "".join(json.dumps(asdict(o)) + "\n" for r in plan.flown() for o in by_run[r])
        _write_atomic(Path(out_dir) / "outcomes" / f"{shard.index:06d}.jsonl", rows)
    return summary


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _shard_file(out_dir: Path, shard: Shard) -> Path:
    return out_dir / "shards" / f"{shard.index:06d}.json"


def prepare_out_dir(out_dir: Path, plan: Plan) -> None:
    """Write ``run.json``, or check that the one there holds the same arguments."""
    arguments = plan.arguments()
    run_file = out_dir / RUN_FILE
    if run_file.exists():
        there = json.loads(run_file.read_text())
        if there != arguments:
            keys = sorted(k for k in set(there) | set(arguments) if there.get(k) != arguments.get(k))
            details = "; ".join(f"{k}: {json.dumps(there.get(k))} there, {json.dumps(arguments.get(k))} now"
                                for k in keys)
            raise RunMismatch(f"{out_dir} holds a run made with other arguments ({details}): give the same "
                              f"arguments to continue it, or another --out to start a new run")
        return
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_atomic(run_file, json.dumps(arguments, indent=1, sort_keys=True) + "\n")


@dataclass
class Result:
    summary: dict  # the merged partial summary (summary.py)
    shards: int
    finished: int  # shards in the summary
    resumed: int  # ... of which were on disk already
    engine: str

    @property
    def complete(self) -> bool:
        return self.finished == self.shards


def run(plan: Plan, out_dir: str | os.PathLike | None = None, workers: int | None = None, cluster: str | None = None,
        max_shards: int | None = None, progress: bool = True, log: Callable[[str], None] | None = None) -> Result:
    """Fly a plan's shards (those not finished in ``out_dir``) and merge their summaries."""
    from tqdm import tqdm

    log = log or (lambda line: tqdm.write(line, file=sys.stderr))  # above the bar, not through it
    everything = shards(plan.source, plan.shard_size)
    total = everything[-1].stop if everything else 0
    merged = S.empty()
    todo = everything
    resumed = 0
    where = None
    if out_dir is not None:
        where = Path(out_dir)
        prepare_out_dir(where, plan)
        todo = []
        for shard in everything:
            path = _shard_file(where, shard)
            try:
                part = json.loads(path.read_text())
            except FileNotFoundError:
                todo.append(shard)
            except (OSError, json.JSONDecodeError) as exc:  # not written by us (ours are renamed into place whole)
                log(f"{path}: unreadable ({exc}): flying that shard again")
                todo.append(shard)
            else:
                S.merge(merged, part)
                resumed += 1
        if resumed:
            log(f"resuming {where}: {resumed} of {len(everything)} shards finished, {len(todo)} to fly")
    if max_shards is not None:
        todo = todo[:max_shards]
    bar = tqdm(total=total, initial=merged["encounters"], desc="evaluate", unit="enc", disable=not progress,
               dynamic_ncols=True, smoothing=0.1)
    finished = resumed

    def done(shard: Shard, part: dict) -> None:
        nonlocal finished
        if where is not None:
            _write_atomic(_shard_file(where, shard), json.dumps(part, sort_keys=True))
        S.merge(merged, part)
        finished += 1
        bar.update(part["encounters"])

    engine = "serial"
    try:
        if todo and (cluster is not None or (workers or os.cpu_count() or 1) > 1) and _have_dask(log):
            engine = _run_dask(plan, todo, done, None if where is None else str(where), workers, cluster, log)
        else:
            for shard in todo:
                done(shard, run_shard(plan, shard, None if where is None else str(where)))
    finally:
        bar.close()
    result = Result(merged, len(everything), finished, resumed, engine)
    if where is not None and result.complete:
        _write_atomic(where / SUMMARY_FILE, json.dumps({"arguments": plan.arguments(), "summary": merged},
                                                       sort_keys=True) + "\n")
    return result


def _have_dask(log) -> bool:
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        log("dask is not installed: flying the shards in this process (pip install 'companion-daa[scale]')")
        return False
    return True


def _run_dask(plan: Plan, todo: list[Shard], done, out_dir: str | None, workers: int | None, cluster: str | None,
              log) -> str:
    import logging

    from dask.distributed import Client, LocalCluster

    if cluster is not None:
        with Client(cluster) as client:
            engine = f"dask, cluster {cluster}"
            _fly_shards(client, engine, plan, todo, done, out_dir, log)
        return engine
    # Logs quieter than CRITICAL are silenced: closing the cluster races the workers' heartbeats, which
    # then log a CommClosedError traceback (dask/distributed#7105, #7192); a shard's own failure still
    # reaches us as its future's exception. (The MALLOC_TRIM_THRESHOLD_ that Dask's nannies give their
    # workers is overridden in each by run_batch's allocator settings.)
    with _forked_workers(), LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                                         processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                         silence_logs=logging.CRITICAL) as local, Client(local) as client:
        engine = f"dask, local cluster of {len(local.workers)} worker processes"
        _fly_shards(client, engine, plan, todo, done, out_dir, log)
    return engine


def _forked_workers():
    """The local cluster's workers forked from a server process that has imported Dask once (as Dask's own tests
    start theirs), where Dask would spawn each afresh and the user has not chosen otherwise: a cluster of 2 then
    starts and closes about 0.4 s sooner (docs/scale.md), which is a tenth of a run of 4096 encounters."""
    import contextlib
    import multiprocessing

    import dask

    key = "distributed.worker.multiprocessing-method"
    if dask.config.get(key) != "spawn" or "forkserver" not in multiprocessing.get_all_start_methods():
        return contextlib.nullcontext()
    return dask.config.set({key: "forkserver"})


def _fly_shards(client, engine: str, plan: Plan, todo: list[Shard], done, out_dir: str | None, log) -> None:
    """Fly ``todo`` on ``client``'s cluster, two tasks per worker thread in flight, ``done`` called as each returns."""
    import importlib.util

    from dask.distributed import as_completed

    threads = max(1, sum(client.nthreads().values()))
    served = "" if importlib.util.find_spec("bokeh") else " (served once bokeh is installed: pip install 'bokeh>=3.1')"
    log(f"{engine}: {threads} worker threads; dashboard {client.dashboard_link}{served}")
    run_id = uuid.uuid4().hex[:8]
    pending = iter(todo)
    shard_of = {}

    def submit():
        shard = next(pending, None)
        if shard is None:
            return None
        future = client.submit(run_shard, plan, shard, out_dir, key=f"companion-shard-{run_id}-{shard.index}",
                               retries=1)
        shard_of[future.key] = shard
        return future

    window = [f for f in (submit() for _ in range(2 * threads)) if f is not None]
    queue = as_completed(window)
    for future in queue:
        shard = shard_of.pop(future.key)
        part = future.result()
        future.release()
        done(shard, part)
        more = submit()
        if more is not None:
            queue.add(more)

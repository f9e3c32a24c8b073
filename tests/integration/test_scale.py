"""`companion evaluate` at scale, as a command: a local Dask cluster of 2 worker processes on 127.0.0.1 gives
the serial summary; an interrupted run continues from its shards to the uninterrupted run's summary; a run
directory refuses other arguments."""

import json
import subprocess
import sys

import pytest

pytest.importorskip("dask.distributed")

#: 63 straight encounters (every category 9 times) in shards of 8: 8 shards, the last short.
RUN = ["--model", "straight", "--n", "63", "--seed", "11", "--resolver", "cone", "--baseline", "none",
       "--shard-size", "8", "--quiet"]


def evaluate(*args, status=0, timeout=240):
    proc = subprocess.run([sys.executable, "-m", "companion.cli", "evaluate", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == status, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc


def summary(run_dir):
    return json.loads((run_dir / "summary.json").read_text())["summary"]


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    d = tmp_path_factory.mktemp("serial") / "run"
    out = evaluate(*RUN, "--workers", 1, "--out", d).stdout
    return d, out


def test_two_local_workers_give_the_serial_summary(serial, tmp_path):
    serial_dir, serial_out = serial
    proc = evaluate(*RUN, "--workers", 2, "--out", tmp_path / "run", "--json", tmp_path / "s.json")
    assert summary(tmp_path / "run") == summary(serial_dir)
    assert "local cluster of 2 worker processes" in proc.stderr and "dashboard http://127.0.0.1:" in proc.stderr
    table = lambda text: [line for line in text.splitlines() if line.startswith("|")]  # noqa: E731
    assert table(proc.stdout) == table(serial_out)
    assert "| all | cone | 63 |" in proc.stdout and "| all | cone | none | 63 |" in proc.stdout
    assert json.loads((tmp_path / "s.json").read_text())["cone"]["summary"]["all"]["n"] == 63


def test_an_interrupted_run_continues_to_the_uninterrupted_summary(serial, tmp_path):
    d = tmp_path / "run"
    out = evaluate(*RUN, "--workers", 2, "--out", d, "--max-shards", 3, "--outcomes", status=3).stdout
    assert "3 of 8 shards finished" in out
    shard_files = sorted((d / "shards").glob("*.json"))
    assert len(shard_files) == 3 and not (d / "summary.json").exists()
    shard_files[1].unlink()  # killed before its summary was written ...
    (d / "shards" / ".000004.json.dead.tmp").write_text("{half a")  # ... or while writing one
    proc = evaluate(*RUN, "--workers", 1, "--out", d, "--outcomes")
    assert "resuming" in proc.stderr and "2 of 8 shards finished, 6 to fly" in proc.stderr
    assert summary(d) == summary(serial[0])
    rows = [json.loads(line) for p in sorted((d / "outcomes").glob("*.jsonl")) for line in p.read_text().splitlines()]
    assert len(rows) == 2 * 63 and {r["resolver"] for r in rows} == {"cone", "none"}
    again = evaluate(*RUN, "--workers", 1, "--out", d, "--outcomes")  # everything finished: nothing to fly
    assert "8 of 8 shards finished, 0 to fly" in again.stderr and summary(d) == summary(serial[0])


def test_a_run_directory_refuses_other_arguments(serial):
    other = [a if a != "11" else "12" for a in RUN]
    proc = evaluate(*other, "--workers", 1, "--out", serial[0], status=2)
    assert "holds a run made with other arguments" in proc.stderr and '"seed": 11' in proc.stderr


def test_a_set_file_on_two_workers_gives_the_in_memory_counts(tmp_path):
    subprocess.run([sys.executable, "-m", "companion.cli", "encounters", "generate", "--n", "14", "--seed", "2", "-o",
                    tmp_path / "set.jsonl"], check=True, capture_output=True, timeout=60)
    memory = evaluate(tmp_path / "set.jsonl", "--resolver", "cone", "--baseline", "none", "--workers", 1, "--quiet",
                      "--json", tmp_path / "memory.json")
    streamed = evaluate(tmp_path / "set.jsonl", "--resolver", "cone", "--baseline", "none", "--workers", 2, "--stream",
                        "--shard-size", 4, "--quiet", "--json", tmp_path / "streamed.json")
    a = json.loads((tmp_path / "memory.json").read_text())["cone"]["summary"]["all"]
    b = json.loads((tmp_path / "streamed.json").read_text())["cone"]["summary"]["all"]
    for key in ("n", "nmac_rate", "los_rate", "reached_rate", "nmac_risk_ratio_ci95", "los_risk_ratio_ci95"):
        assert a[key] == b[key]
    assert b["extra_path_mean"] == pytest.approx(a["extra_path_mean"], abs=1e-9)
    assert "| all | cone | 14 |" in memory.stdout and "| all | cone | 14 |" in streamed.stdout

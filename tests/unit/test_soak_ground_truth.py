"""The soak's loss-of-separation count from a ground-truth trace whose intruder slots change hands."""

import importlib.util
from pathlib import Path

import numpy as np

from companion.config.traces import write_trace

SOAK = Path(__file__).resolve().parents[2] / "benchmarks" / "soak.py"


def load_soak():
    spec = importlib.util.spec_from_file_location("soak", SOAK)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_losses_are_counted_per_intruder_from_slots_that_are_refilled(tmp_path):
    t = np.arange(0.0, 200.0, 0.5)
    own = np.column_stack([np.zeros_like(t), 20.0 * t, np.full_like(t, 100.0)])
    intr = np.full((len(t), 2, 3), np.nan)
    first = t < 80.0  # slot 0: flies north through the ownship at t = 50 ...
    n, level = first.sum(), 100.0
    intr[first, 0] = np.column_stack([15.0 * (t[first] - 50.0), np.full(n, 1000.0), np.full(n, level)])
    second = t >= 90.0  # ... then, after an empty spell, another one passes 400 m away
    n = second.sum()
    intr[second, 0] = np.column_stack([np.full(n, 400.0), 20.0 * t[second] - 10.0 * (t[second] - 90.0),
                                       np.full(n, level)])
    intr[:, 1] = np.column_stack([15.0 * (t - 50.0), np.full_like(t, 1000.0), np.full_like(t, 300.0)])  # 200 m above
    path = write_trace(tmp_path / "trace.csv", t, own, intr)
    truth = load_soak().ground_truth(path, 120.0, 60.0)
    assert truth["intruders"] == 3 and truth["los"] == 1 and truth["nmac"] == 1
    assert truth["min_separation_m"] == 0.0 and truth["within_500_m"] == 2

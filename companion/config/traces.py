"""Trace files: one CSV row per time step, ownship then one position triple per intruder."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def trace_header(intruder_count: int) -> list[str]:
    cols = ["t_s", "own_north_m", "own_east_m", "own_alt_m"]
    for j in range(intruder_count):
        cols += [f"int{j}_north_m", f"int{j}_east_m", f"int{j}_alt_m"]
    return cols


def write_trace(path: str | Path, t_s: np.ndarray, own_nea_m: np.ndarray, intruder_nea_m: np.ndarray) -> Path:
    """Write ``t_s`` (T,), ``own_nea_m`` (T, 3) and ``intruder_nea_m`` (T, N, 3) as a trace CSV."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = np.column_stack([t_s, own_nea_m, intruder_nea_m.reshape(len(t_s), -1)])
    np.savetxt(path, rows, delimiter=",", header=",".join(trace_header(intruder_nea_m.shape[1])),
               comments="", fmt="%.3f")
    return path


def read_trace(path: str | Path) -> tuple[list[str], np.ndarray]:
    with Path(path).open() as f:
        header = f.readline().rstrip("\n").split(",")
        return header, np.loadtxt(f, delimiter=",", ndmin=2)

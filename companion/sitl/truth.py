"""What happened in a run beside a real SITL binary, from the autopilot's own reports and the daemon's decision
log: the modes flown from t = 0 to the end, the time in GUIDED, the ground truth resampled onto a uniform grid
(a :class:`companion.core.simulate.Trace` that :func:`companion.core.metrics.outcome` scores), and the daemon's
own counts. Pure functions of what the ground station recorded (times are the autopilot's boot seconds)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.core import frames
from companion.core.simulate import Trace

TRACE_DT_S = 0.1  # the position stream's period: LoS is judged at every fix


@dataclass
class RealSitlResult:
    summary: dict
    trace: Trace
    outcome: object


def to_local(lat_deg, lon_deg, alt_m, origin: frames.Origin) -> np.ndarray:
    """GLOBAL_POSITION_INT's degrees and AMSL metres in the scenario's local frame about ``origin``."""
    return frames.geodetic_to_local(np.radians(lat_deg), np.radians(lon_deg), alt_m, origin)


def read_decision_records(paths: list[Path]) -> list[dict]:
    """The daemon's decision-log records (JSON lines; a line cut short by its exit is skipped)."""
    out = []
    for p in paths:
        for line in p.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                pass
    return out


def daemon_report(records: list[dict]) -> dict:
    """What the daemon's decision log says it saw and did."""
    tracks = max([((r.get("traffic") or {}).get("tracks", 0)) for r in records if r.get("event") == "counters"]
                 + [0])
    summary = next((r for r in reversed(records) if r.get("event") == "summary"), {})
    traffic = summary.get("traffic") or {}
    return {"max_tracks": tracks, "traffic_accepted": traffic.get("accepted", 0),
            "conflicts": summary.get("conflicts"), "guided_entries": summary.get("guided_entries"),
            "auto_returns": summary.get("auto_returns"),
            "decisions": sum(1 for r in records if r.get("event") == "decision")}


def modes_flown(modes: list[tuple[float, int]], t0_boot_s: float, end_boot_s: float | None) -> list[tuple[float, int]]:
    """The mode at t = 0 and every change after it, up to the end."""
    t0, end = t0_boot_s, end_boot_s if end_boot_s is not None else math.inf
    before = [m for m in modes if m[0] <= t0]
    return before[-1:] + [m for m in modes if t0 < m[0] < end]


def guided_intervals(flown: list[tuple[float, int]], guided: int, t0_boot_s: float,
                     end_boot_s: float) -> list[tuple[float, float]]:
    """Scenario-time intervals spent in the custom mode ``guided``, from the modes flown."""
    out, since = [], None
    for t, mode in flown + [(end_boot_s, None)]:
        if mode == guided and since is None:
            since = t
        elif mode != guided and since is not None:
            out.append((since - t0_boot_s, t - t0_boot_s))
            since = None
    return out


def resampled_trace(positions: list[tuple[float, float, float, float]], origin: frames.Origin, intruders,
                    t0_boot_s: float, end_boot_s: float, guided: list[tuple[float, float]], reached: bool) -> Trace:
    """The fixes (boot s, lat deg, lon deg, alt AMSL m) on a :data:`TRACE_DT_S` grid from t = 0 to the end, the
    intruders' scenario positions at the same times, ``avoiding`` inside the ``guided`` intervals."""
    p = np.array(positions)
    keep = (p[:, 0] >= t0_boot_s - 1.0) & (p[:, 0] <= end_boot_s + 1.0)
    p = p[keep]
    t_fix = p[:, 0] - t0_boot_s
    own_fix = to_local(p[:, 1], p[:, 2], p[:, 3], origin)
    t = np.arange(0.0, end_boot_s - t0_boot_s + 1e-9, TRACE_DT_S)
    own = np.column_stack([np.interp(t, t_fix, own_fix[:, k]) for k in range(3)])
    intr = np.array([[i.position_at(tk) for i in intruders] for tk in t]).reshape(len(t), len(intruders), 3)
    d = np.diff(own[:, :2], axis=0, prepend=own[:1, :2])
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    avoiding = np.zeros(len(t), bool)
    for a, b in guided:
        avoiding |= (t >= a) & (t < b)
    return Trace(t, own, heading, intr, avoiding, np.full((len(t), 2), np.nan), reached, TRACE_DT_S)

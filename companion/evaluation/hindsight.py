"""Hindsight: could one manoeuvre have kept separation, knowing every intruder's future?

A resolver's losses of separation are of three kinds, and each asks for a different fix: some
encounters no manoeuvre could have saved once the intruder was in sight (the floor any resolver
has), some were saveable only earlier than the resolver acted (late detection or prediction: the
intruder turned onto us), and the rest were saveable when it acted (a poor choice). This module
tells them apart.

For an encounter and a decision time ``t0`` the ownship flies its route (the ``none`` trace) up to
``t0``, then holds one setpoint to the end: a course from a fan every ``step_deg`` around its
heading, an altitude (where it is, the floor, the ceiling of its resolver settings, within its climb
rate) and, for a copter, cruise speed or a stop. The intruders fly their true paths. The encounter
is *escapable* from ``t0`` when some candidate never loses separation (as :mod:`metrics` counts it:
inside an intruder's r1/r2 ellipse within ``CO_ALTITUDE_M``) over the time the route takes plus
:data:`AFTER_S`. One held setpoint is a lower bound on what a cleverer path could do, so "not
escapable" is an upper bound on the floor.

Every candidate of a chunk of encounters is a row of one vehicle-model batch (the models fast time
flies), stepped at the encounter's time step. No clocks, no I/O; equipped intruders (which react to
the ownship) are not supported.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from companion.core.metrics import CO_ALTITUDE_M, inside_protected_zone, intruder_states
from companion.core.simulate import Trace
from companion.core.vehicle import Setpoint, VehicleLimits, VehicleState, level_flight_state, step_arrays, take_rows

#: Separation is judged this long after the time the route takes (the ``none`` trace's): an escape
#: that only delays the meeting past the end of the route does not count.
AFTER_S = 60.0


@dataclass(frozen=True)
class Hindsight:
    """Whether one held setpoint from ``t0_s`` keeps separation, and the best candidate's closeness."""

    id: str
    t0_s: float
    escapable: bool
    #: The best candidate (the one that stays outside longest, then closest to the route's course):
    #: its course offset from the heading at ``t0_s`` (rad, clockwise), altitude (m), speed (m/s).
    offset_rad: float
    alt_m: float
    speed_m_s: float


def first_sight_s(scenario, trace: Trace) -> float:
    """When the route-flying ownship (``trace``: its ``none`` flight) first has an intruder within its
    detection range horizontally: the earliest any resolver could act."""
    d = np.hypot(*(trace.own_nea_m[:, None, :2] - trace.intruder_nea_m[..., :2]).transpose(2, 0, 1))
    seen = np.flatnonzero((d <= scenario.resolver.detection_range_m).any(axis=1))
    return float(trace.t_s[seen[0]]) if seen.size else math.inf


def first_avoiding_s(trace: Trace) -> float:
    """When a resolver's trace first departs from the route (inf: never)."""
    k = np.flatnonzero(trace.avoiding)
    return float(trace.t_s[k[0]]) if k.size else math.inf


def escapes(scenarios: Sequence, none_traces: Sequence[Trace], t0_s: Sequence[float], step_deg: float = 5.0,
            chunk: int = 64, vertical: bool = True, stop: bool = True) -> list[Hindsight]:
    """For each scenario, whether one setpoint held from its ``t0_s`` (on its ``none`` trace) keeps
    separation to the end (module docstring). A ``t0_s`` of inf is judged at the route's end.
    ``vertical`` / ``stop`` False: courses only at the altitude of ``t0_s`` / no copter stops."""
    results: list[Hindsight] = []
    for c in range(0, len(scenarios), chunk):
        part = range(c, min(c + chunk, len(scenarios)))
        results += _escapes([scenarios[i] for i in part], [none_traces[i] for i in part],
                            [t0_s[i] for i in part], (step_deg, vertical, stop))
    return results


def _candidates(scenario, heading_rad: float, alt_m: float, kinds: tuple[float, bool, bool]):
    """(offset, absolute course, altitude, speed) arrays of one encounter's held setpoints; ``kinds``:
    the course step (deg), whether altitudes other than ``alt_m`` and a copter's stop are among them."""
    step_deg, vertical, stop = kinds
    count = round(360.0 / step_deg)
    offsets = (np.arange(count) - count // 2) * (2.0 * math.pi / count)
    params = scenario.resolver_params()
    alts = np.unique([alt_m, min(params.min_alt_m, alt_m), max(params.max_alt_m, alt_m)]) if vertical else [alt_m]
    model = scenario.ownship.evaluation_model()
    speeds = [model.speed_m_s, 0.0] if stop and scenario.ownship.vehicle == "copter" else [model.speed_m_s]
    grid = np.array([(o, a, s) for s in speeds for a in alts for o in (offsets if s > 0 else offsets[:1])])
    return grid[:, 0], heading_rad + grid[:, 0], grid[:, 1], grid[:, 2]


def _escapes(scenarios, none_traces, t0_s, kinds: tuple[float, bool, bool]) -> list[Hindsight]:
    dts = {s.simulation.dt_s for s in scenarios}
    if len(dts) != 1:  # one chunk, one time grid
        return [h for s, t, t0 in zip(scenarios, none_traces, t0_s) for h in _escapes([s], [t], [t0], kinds)]
    dt = dts.pop()
    if any(getattr(i, "equipped", False) for s in scenarios for i in s.intruders):
        raise ValueError("hindsight: equipped intruders react to the ownship; their futures are not known")
    horizon = np.array([len(t.t_s) for t in none_traces]) + math.ceil(AFTER_S / dt)  # steps judged, per encounter
    steps = int(horizon.max())
    t_grid = np.arange(steps) * dt
    e, n = len(scenarios), max(1, max(len(s.intruders) for s in scenarios))
    # The intruders' true states over the whole horizon, (E, T, N): positions, courses; which slots are real.
    position = np.zeros((e, steps, n, 3))
    course = np.zeros((e, steps, n))
    real = np.zeros((e, n), bool)
    k0 = np.zeros(e, int)
    grids = []
    for i, (s, trace, t0) in enumerate(zip(scenarios, none_traces, t0_s)):
        m = len(s.intruders)
        if m:
            p, v = intruder_states(s, t_grid)
            position[i, :, :m], course[i, :, :m] = p, np.arctan2(v[..., 1], v[..., 0])
            real[i, :m] = True
        last = len(trace.t_s) - 1
        k0[i] = min(last, math.ceil(t0 / dt - 1e-9)) if math.isfinite(t0) else last
        grids.append(_candidates(s, float(trace.own_heading_rad[k0[i]]), float(trace.own_nea_m[k0[i], 2]), kinds))
    r1 = np.array([s.zone.r1_m for s in scenarios])
    r2 = np.array([s.zone.r2_m for s in scenarios])

    def lost_at(rows_enc: np.ndarray, k: np.ndarray, nea: np.ndarray) -> np.ndarray:
        """(R,) whether ownships at ``nea`` (R, 3), of encounters ``rows_enc``, at steps ``k`` are inside a
        real intruder's protected volume."""
        intr = position[rows_enc, k]  # (R, N, 3)
        inside = inside_protected_zone(nea[:, None, :2] - intr[..., :2], course[rows_enc, k],
                                       r1[rows_enc, None], r2[rows_enc, None])
        co_alt = np.abs(nea[:, None, 2] - intr[..., 2]) < CO_ALTITUDE_M
        return (inside & co_alt & real[rows_enc]).any(axis=1)

    # Up to t0 every candidate flies the route: a loss there is no one's to avoid.
    lost_before = np.full(e, np.inf)
    for i, trace in enumerate(none_traces):
        k = np.arange(k0[i] + 1)
        hit = np.flatnonzero(lost_at(np.full(len(k), i), k, trace.own_nea_m[k]))
        if hit.size:
            lost_before[i] = trace.t_s[hit[0]]
    enc = np.concatenate([np.full(len(g[0]), i) for i, g in enumerate(grids)])  # each row's encounter
    offsets, courses, alts, speeds = (np.concatenate([g[j] for g in grids]) for j in range(4))
    limits = VehicleLimits.stack([scenarios[i].ownship.evaluation_model().limits() for i in enc])
    start = np.stack([t.own_nea_m[k] for t, k in zip(none_traces, k0)])[enc]
    heading = np.array([t.own_heading_rad[k] for t, k in zip(none_traces, k0)])[enc]
    state = level_flight_state(start[:, 0], start[:, 1], start[:, 2], heading, np.asarray(limits.speed_m_s, float))
    # The state's fields as (R,) arrays, stepped in place for the rows still judged: a candidate that has
    # lost separation is dropped.
    fields = {f: np.array(np.broadcast_to(getattr(state, f), len(enc)), dtype=float) for f in VehicleState.__slots__}
    first_loss = lost_before[enc]  # a copy: rows of one encounter
    row_k0, row_end = k0[enc], horizon[enc]
    for k in range(int(k0.min()), steps):
        rows = np.flatnonzero((k >= row_k0) & (k < row_end) & np.isinf(first_loss))
        if not rows.size:
            if k >= row_k0.max():
                break
            continue
        nea = np.stack([fields["north_m"][rows], fields["east_m"][rows], fields["alt_m"][rows]], axis=-1)
        first_loss[rows[lost_at(enc[rows], np.full(len(rows), k), nea)]] = k * dt
        moved = step_arrays(VehicleState(*(fields[f][rows] for f in VehicleState.__slots__)),
                            Setpoint(courses[rows], speeds[rows], alts[rows]), take_rows(limits, rows), dt)
        for f in VehicleState.__slots__:
            fields[f][rows] = getattr(moved, f)
    results = []
    for i, s in enumerate(scenarios):
        mine = np.flatnonzero(enc == i)
        kept = np.isinf(first_loss[mine])
        # The best: kept separation (or kept it longest), then the least change from the route's setpoint.
        change = np.abs(offsets[mine]) + np.abs(alts[mine] - start[mine, 2]) / 100.0 + (speeds[mine] == 0.0)
        best = mine[np.lexsort((change, -np.where(kept, np.inf, first_loss[mine])))[0]]
        results.append(Hindsight(s.id, float(k0[i] * dt), bool(kept.any()), float(offsets[best]), float(alts[best]),
                                 float(speeds[best])))
    return results

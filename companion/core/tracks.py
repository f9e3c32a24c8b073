"""Intruder tracks: piecewise-linear positions through timed points, vectorised.

Theory of operation
-------------------
A track is ``K >= 2`` points ``(t_s, north_m, east_m, alt_m)`` with ``t_s`` from 0 and strictly
increasing. Between two points the intruder flies straight at the segment's constant velocity;
after the last point it goes on at the last segment's velocity; before ``t = 0`` it is at the
first point (the velocity reported there is the first segment's). At a point the segment that
starts there is the one flown (its velocity is reported), so a point's position is exact.

:func:`track_state` is the one implementation: it takes padded arrays over any leading shape
(encounters x intruders in the fast-time loop, one intruder for a scenario record) and a time
that broadcasts against them. Rows shorter than the longest track are padded with ``+inf``
times (see :func:`pad_tracks`), which no time reaches, so the segment found for each row is
found among its own points only. numpy only, no I/O, deterministic.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: A track as plain numbers: ``(t_s, north_m, east_m, alt_m)`` per point.
TrackRows = Sequence[Sequence[float]]


def track_state(times_s, points_nea_m, t_s) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities ``(..., 3)`` (north, east, up) at ``t_s`` along tracks.

    ``times_s`` is ``(..., K)`` (padded with ``+inf``), ``points_nea_m`` ``(..., K, 3)`` (north,
    east, altitude; padding is never read), ``t_s`` broadcasts against ``times_s[..., 0]``."""
    times = np.asarray(times_s, dtype=float)
    points = np.asarray(points_nea_m, dtype=float)
    t = np.asarray(t_s, dtype=float)
    k = times.shape[-1]
    shape = np.broadcast_shapes(times.shape[:-1], t.shape)
    tb = np.broadcast_to(times, shape + (k,))
    pb = np.broadcast_to(points, shape + (k, 3))
    tt = np.broadcast_to(t, shape)
    length = np.isfinite(tb).sum(axis=-1)
    # the segment flown: the last point at or before t, at most the last segment's start
    seg = np.clip((tb <= tt[..., None]).sum(axis=-1) - 1, 0, length - 2)[..., None]
    t0 = np.take_along_axis(tb, seg, axis=-1)[..., 0]
    t1 = np.take_along_axis(tb, seg + 1, axis=-1)[..., 0]
    p0 = np.take_along_axis(pb, seg[..., None], axis=-2)[..., 0, :]
    p1 = np.take_along_axis(pb, seg[..., None] + 1, axis=-2)[..., 0, :]
    span = t1 - t0
    f = ((np.maximum(tt, tb[..., 0]) - t0) / span)[..., None]  # before the first point: at it
    position = p0 * (1.0 - f) + p1 * f  # exact at both ends of the segment
    velocity = (p1 - p0) / span[..., None]
    return position, velocity


def pad_tracks(tracks: Sequence[TrackRows | None], width: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tracks (each a sequence of ``(t_s, north, east, alt)``, or None for no track) as padded arrays.

    Returns ``times (M, K)`` (``+inf`` padding), ``points (M, K, 3)`` (the last point repeated)
    and ``tracked (M,)``; a row without a track holds a resting two-point track that is never
    meant to be used (``tracked`` is False there)."""
    k = max([2] + [len(tr) for tr in tracks if tr is not None] + ([width] if width else []))
    m = len(tracks)
    times = np.full((m, k), np.inf)
    points = np.zeros((m, k, 3))
    tracked = np.zeros(m, bool)
    times[:, :2] = (0.0, 1.0)
    for j, tr in enumerate(tracks):
        if tr is None:
            continue
        rows = np.asarray(tr, dtype=float).reshape(len(tr), 4)
        n = len(rows)
        times[j, :2] = np.inf
        times[j, :n] = rows[:, 0]
        points[j, :n] = rows[:, 1:]
        points[j, n:] = rows[-1, 1:]
        tracked[j] = True
    return times, points, tracked


def track_problem(times_s: Sequence[float]) -> tuple[int | None, str] | None:
    """Why these point times do not make a track: ``(index of the bad point or None, reason)``, or None."""
    if len(times_s) < 2:
        return None, f"must hold at least 2 points, got {len(times_s)}"
    if times_s[0] != 0.0:
        return 0, "must be 0 (a track starts at t = 0)"
    for i in range(1, len(times_s)):
        if not times_s[i] > times_s[i - 1]:
            return i, f"must be greater than the previous point's t_s = {times_s[i - 1]:g} (strictly increasing)"
    return None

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
that broadcasts against them; :class:`Tracks` holds such arrays for a loop that asks them at
time after time. Rows shorter than the longest track are padded with ``+inf``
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
    return _along(tb, np.broadcast_to(points, shape + (k, 3)), np.broadcast_to(t, shape), _lengths(tb))


def track_states(times_s: np.ndarray, points_nea_m: np.ndarray, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``track_state(times_s, points_nea_m, t_s[:, None])`` for ``M`` tracks (``(M, K)``, ``(M, K, 3)``) over
    a run's ``T`` times: ``(T, M, 3)`` each, the same numbers, each track's segments found by a binary
    search over its points rather than a comparison of every time with every point."""
    times = np.asarray(times_s, dtype=float)
    points = np.asarray(points_nea_m, dtype=float)
    t = np.asarray(t_s, dtype=float)
    m, k = times.shape
    passed = np.stack([np.searchsorted(row, t, side="right") for row in times], axis=-1)  # points at or before t
    seg = np.clip(passed - 1, 0, _lengths(times) - 2) + np.arange(m) * k  # (T, M) flat indices
    flat_t, flat_p = times.reshape(-1), points.reshape(-1, 3)
    return _interpolate(flat_t.take(seg), flat_t.take(seg + 1), flat_p.take(seg, axis=0), flat_p.take(seg + 1, axis=0),
                        t[:, None], times[:, 0])


class Tracks:
    """Padded tracks (as :func:`track_state` takes them) asked again and again at one time for all, a
    time that mostly moves on: the fast-time loop's intruders, step after step. It keeps how many points
    of each track lie at or before the last time asked, and moves that count on by the few points passed
    since, instead of counting all ``K`` points at every call (going back in time counts afresh); the
    points are looked up in flat copies of the arrays (one ``take`` each)."""

    def __init__(self, times_s: np.ndarray, points_nea_m: np.ndarray):
        self.times_s = np.asarray(times_s, dtype=float)
        self.points_nea_m = np.asarray(points_nea_m, dtype=float)
        k = self.times_s.shape[-1]
        self._lengths = _lengths(self.times_s)
        self._first_s = self.times_s[..., 0]
        self._flat_times = self.times_s.reshape(-1)
        self._flat_points = self.points_nea_m.reshape(-1, 3)
        self._row_start = np.arange(self._lengths.size).reshape(self._lengths.shape) * k  # flat index of point 0
        self._last_point = self._row_start + k - 1
        self._passed = self._row_start.copy()  # flat index of the first point after self._last_s
        self._last_s = -np.inf

    def state(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """:func:`track_state` of every track at ``t_s`` (seconds)."""
        if t_s < self._last_s:
            self._passed = self._row_start.copy()
        self._last_s = t_s
        while True:  # +inf padding is never passed: a count stops at its track's length
            upcoming = self._flat_times.take(np.minimum(self._passed, self._last_point))
            passing = (self._passed <= self._last_point) & (upcoming <= t_s)
            if not passing.any():
                break
            self._passed += passing
        # the segment flown: as track_state finds it
        seg = self._row_start + np.clip(self._passed - self._row_start - 1, 0, self._lengths - 2)
        return _interpolate(self._flat_times.take(seg), self._flat_times.take(seg + 1),
                            self._flat_points.take(seg, axis=0), self._flat_points.take(seg + 1, axis=0),
                            t_s, self._first_s)


def _lengths(times: np.ndarray) -> np.ndarray:
    return np.isfinite(times).sum(axis=-1)


def _along(tb: np.ndarray, pb: np.ndarray, tt, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`track_state` of tracks ``tb`` (..., K), ``pb`` (..., K, 3) of ``length`` points at times ``tt``
    (shaped as ``tb[..., 0]``)."""
    # the segment flown: the last point at or before t, at most the last segment's start
    seg = np.clip((tb <= tt[..., None]).sum(axis=-1) - 1, 0, length - 2)[..., None]
    return _interpolate(np.take_along_axis(tb, seg, axis=-1)[..., 0], np.take_along_axis(tb, seg + 1, axis=-1)[..., 0],
                        np.take_along_axis(pb, seg[..., None], axis=-2)[..., 0, :],
                        np.take_along_axis(pb, seg[..., None] + 1, axis=-2)[..., 0, :], tt, tb[..., 0])


def _interpolate(t0, t1, p0, p1, tt, first_s) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity at ``tt`` on the segments from ``p0`` at ``t0`` to ``p1`` at ``t1`` of tracks
    whose first point is at ``first_s``."""
    span = t1 - t0
    f = ((np.maximum(tt, first_s) - t0) / span)[..., None]  # before the first point: at it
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

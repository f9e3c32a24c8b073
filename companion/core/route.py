"""Route following: the heading that flies the mission, as an autopilot's navigator would.

Theory of operation
-------------------
The route is the start point followed by the waypoints. ``leg`` mode steers at a
point ``lookahead_m`` ahead along the current leg (the projection of the
ownship on the leg, moved forward), so after a deviation the vehicle rejoins
the leg rather than cutting across. ``direct`` mode steers straight at the
waypoint, as the paper's ``psi_wp``. A waypoint is passed when the ownship is
beyond the end of its leg or within the acceptance radius, which grows to the
turn's anticipation distance ``R tan(turn / 2)`` so that the vehicle turns onto
the next leg along the arc that joins both, instead of overshooting.

A turn-rate-limited vehicle cannot reach a point inside its turning circle by
turning towards it: it would orbit. When the target lies inside the circle on
the side the vehicle would turn, it holds its heading until the point is
reachable, then turns (a loop-back, as an autopilot does).

Vectorised over E routes (padded to the longest; ``count`` says how many
waypoints each has); one route is a batch of one.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from companion.core.geometry import wrap_angle


def pad_to_longest(rows) -> np.ndarray:
    """Rows of unequal length as one array, each padded by repeating its last element."""
    width = max(len(r) for r in rows)
    return np.array([list(r) + [r[-1]] * (width - len(r)) for r in rows], dtype=float)


@dataclass(frozen=True)
class Routes:
    start_ne_m: np.ndarray  # (E, 2)
    waypoints_ne_m: np.ndarray  # (E, W, 2), padded by repeating the last
    count: np.ndarray  # (E,)
    mode: str = "leg"  # "leg" or "direct"
    lookahead_m: float = 400.0
    acceptance_m: float = 30.0

    @classmethod
    def from_lists(cls, starts, waypoint_lists, **kwargs) -> Routes:
        padded = pad_to_longest(waypoint_lists)
        return cls(np.asarray(starts, dtype=float).reshape(-1, 2), padded.reshape(len(waypoint_lists), -1, 2),
                   np.array([len(w) for w in waypoint_lists]), **kwargs)

    @cached_property
    def _legs(self) -> dict[str, np.ndarray]:
        """What each leg (the one ending at each waypoint) is, found once: ``(E * W, ...)`` arrays, row
        ``e * W + i`` for route ``e``'s waypoint ``i`` (see :meth:`_pick`)."""
        e, w = self.waypoints_ne_m.shape[:2]
        end = self.waypoints_ne_m
        start = np.concatenate([self.start_ne_m[:, None], end[:, :-1]], axis=1)
        leg = end - start
        turn = np.abs(self._next_headings - np.arctan2(leg[..., 1], leg[..., 0]))
        turn = np.minimum(turn % (2 * np.pi), 2 * np.pi - turn % (2 * np.pi))
        length = np.hypot(leg[..., 0], leg[..., 1])
        legs = {"start": start, "end": end, "leg": leg, "has_length": np.einsum("ewk,ewk->ew", leg, leg) > 0,
                # the turn's anticipation distance per metre of turn radius
                "anticipation": np.tan(np.minimum(turn, np.radians(150.0)) / 2.0),
                "length": length, "unit": leg / np.where(length > 1e-9, length, 1.0)[..., None],
                "next_heading": self._next_headings}
        return {name: a.reshape((e * w,) + a.shape[2:]) for name, a in legs.items()}

    def _pick(self, index: np.ndarray, *names: str) -> list[np.ndarray]:
        """The legs' ``names`` at each route's ``index``: one flat take each (cheaper than fancy indexing)."""
        at = np.arange(len(index)) * self.waypoints_ne_m.shape[1] + index
        legs = self._legs
        return [legs[name].take(at, axis=0) for name in names]

    def advance(self, position_ne_m: np.ndarray, index: np.ndarray, turn_radius_m: np.ndarray) -> np.ndarray:
        """The waypoint to fly to, after passing a reached one (at most one per call)."""
        end, leg, has_length, anticipation = self._pick(index, "end", "leg", "has_length", "anticipation")
        beyond = (np.einsum("ek,ek->e", position_ne_m - end, leg) > 0) & has_length
        near = np.hypot(*(position_ne_m - end).T) <= np.maximum(self.acceptance_m, turn_radius_m * anticipation)
        return np.where((index < self.count - 1) & (near | beyond), index + 1, index)

    @cached_property
    def _next_headings(self) -> np.ndarray:
        """(E, W) the course of the leg after each waypoint; NaN after each route's last."""
        legs = np.diff(self.waypoints_ne_m, axis=1, append=self.waypoints_ne_m[:, -1:])
        courses = np.arctan2(legs[..., 1], legs[..., 0])
        return np.where(np.arange(courses.shape[1]) < (self.count - 1)[:, None], courses, np.nan)

    def next_heading(self, index: np.ndarray) -> np.ndarray:
        """The course of the leg after ``waypoints[index]``; NaN after the last waypoint."""
        return self._pick(index, "next_heading")[0]

    def target_point(self, position_ne_m: np.ndarray, index: np.ndarray) -> np.ndarray:
        start, end, length, unit = self._pick(index, "start", "end", "length", "unit")
        if self.mode == "direct":
            return end
        ahead = np.einsum("ek,ek->e", position_ne_m - start, unit) + self.lookahead_m
        carrot = start + unit * ahead[:, None]
        return np.where((ahead >= length)[:, None], end, carrot)

    def heading(self, position_ne_m: np.ndarray, heading_rad: np.ndarray, index: np.ndarray,
                turn_radius_m: np.ndarray) -> np.ndarray:
        """The heading to fly now towards ``waypoints[index]``, (E,)."""
        target = self.target_point(position_ne_m, index)
        d = target - position_ne_m
        desired = np.arctan2(d[:, 1], d[:, 0])
        turn = wrap_angle(desired - heading_rad)
        side = np.where(turn > 0, 1.0, -1.0)  # +1: clockwise (right) turn
        centre = position_ne_m + (side * turn_radius_m)[:, None] * np.stack([-np.sin(heading_rad),
                                                                             np.cos(heading_rad)], axis=-1)
        unreachable = (np.abs(turn) > 1e-3) & (np.hypot(*(target - centre).T) < turn_radius_m)
        return np.where(unreachable, heading_rad, desired)

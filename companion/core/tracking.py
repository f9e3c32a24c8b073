"""The tracker behind the daemon's traffic table, batch-native: reports in, believed tracks out. Pure numpy.

Theory of operation
-------------------
A :class:`TrackBank` holds ``(B, S)`` track slots: ``B`` rows (the daemon is a batch of one; the
fast-time evaluator has a row per encounter) of ``S`` slots each (the daemon's table size; an
encounter's intruders). Positions are local ``(north_m, east_m, alt_m)``, velocities
``(north, east, up)`` m/s, times seconds on the caller's clock. Who a slot is (an ICAO address,
an intruder index) is the caller's business.

:meth:`TrackBank.update` takes ``M`` reports at once, at most one per slot (the caller applies a
slot's successive reports in successive calls), and applies to each, vectorised:

* **order**: a report observed before its track's last observation is dropped (``OUT_OF_ORDER``);
* **jumps**: a report farther from its track's last observation than :data:`MAX_SPEED_M_S` allows
  in the time between them (plus :data:`JUMP_SLACK_M` of position noise) is dropped (``JUMP``) and
  kept aside; when :data:`JUMP_CONFIRM_REPORTS` reports in a row agree with each other (each within
  reach of the one before) the track is taken to have really moved and starts again there
  (``RELOCATED``). A track whose last observation is older than ``stale_s`` is not compared;
* **velocity**: a report with a velocity (``VELOCITY``) is smoothed into the track's, turned on at
  the track's rate of turn to the report's time (a steady turn is followed without lag)
  (:data:`VELOCITY_SMOOTHING`, the climb :data:`CLIMB_SMOOTHING`, when the previous report is at most
  :data:`VELOCITY_SMOOTHING_GAP_S` old and neither is a restart), unless it differs from that by
  more than :data:`MANOEUVRE_M_S` (more than report noise makes: the aircraft manoeuvres), when
  it is taken as it is; a report with a speed and no
  direction (``SPEED_ONLY``: the speed in the north component) takes its direction from the
  track's last position, when it is at least :data:`MIN_DIFF_DT_S` older, else it is still; a
  report without velocity (``STILL``) leaves the track still;
* **turn rate**: successive velocities' change of course over the time between them, smoothed as
  the velocity is (:data:`VELOCITY_SMOOTHING`), when both are known and at most
  :data:`VELOCITY_SMOOTHING_GAP_S` apart; 0 for a new or restarted track;
* **position**: where a velocity is smoothed, the reported position is smoothed likewise into the
  track's dead-reckoned one (:data:`POSITION_SMOOTHING`; taken as it is in a manoeuvre, a restart or
  after a gap); NACp and NACv are kept as reported (-1: not known).

:meth:`TrackBank.expire` forgets tracks whose observation is older than ``stale_s``;
:meth:`TrackBank.project` dead-reckons every live track along its velocity to a decision time.
"""

from __future__ import annotations

import numpy as np

from companion.core.geometry import bearing, wrap_angle

#: How long a track lives unheard (s), in the daemon's table and the fast-time loop alike.
DEFAULT_STALE_S = 5.0
#: Reports faster than this are not believed (m/s); ADS-B encodes up to ~600 m/s anyway.
MAX_SPEED_M_S = 600.0
#: Position noise allowed on top of MAX_SPEED_M_S between two reports (m): ADS-B positions are good to ~100 m
#: at NACp 7, and a report's time (tslc) to a second.
JUMP_SLACK_M = 250.0
#: Consecutive reports that must agree with each other before a track that jumped is believed to be there.
JUMP_CONFIRM_REPORTS = 2
#: Two positions this far apart in time give a velocity when the report has no heading.
MIN_DIFF_DT_S = 0.3
#: Each report moves the track's velocity this fraction of the way to the reported one (an exponential
#: average: at 2 Hz a time constant of about 1 s, velocity noise divided by ~2), when the previous
#: report is at most VELOCITY_SMOOTHING_GAP_S old; after a longer gap the report is taken as it is.
VELOCITY_SMOOTHING = 0.4
VELOCITY_SMOOTHING_GAP_S = 3.0
#: The climb rate is smoothed more (the same rule, this fraction a report): over a 90 s look-ahead a
#: reported climb 1 m/s off is 90 m, and ADS-B's vertical rate is that noisy, so a level aircraft 150 m
#: above looked as if it might come down to us. Measured on the world sets (docs/resolver.md): fewer
#: manoeuvres for nothing, no more losses of separation. A manoeuvre takes the climb at once as well.
CLIMB_SMOOTHING = 0.15
_SMOOTHING_NEU = np.array([VELOCITY_SMOOTHING, VELOCITY_SMOOTHING, CLIMB_SMOOTHING])  # per component
#: A reported velocity this far (m/s, horizontally) from the track's is a manoeuvre, not noise: taken at once
#: (ADS-B velocities are good to ~1 m/s at NACv 3, a turn at 3 deg/s changes a 100 m/s velocity by 5 m/s a
#: second). Measured on the world sets (docs/resolver.md): smoothing through manoeuvres lost separation.
MANOEUVRE_M_S = 6.0
#: Each report moves the track's position this fraction of the way from where the track had it
#: dead-reckoned to the reported one (an alpha filter: ADS-B position noise halved in the resolver's view).
POSITION_SMOOTHING = 0.5

# What a report carries of its velocity.
STILL, VELOCITY, SPEED_ONLY = 0, 1, 2
# What became of a report.
ACCEPTED, RELOCATED, OUT_OF_ORDER, JUMP = 0, 1, 2, 3


class TrackBank:
    """``(B, S)`` track slots; see the module docstring. ``stale_s``: how long a track lives unheard."""

    def __init__(self, rows: int, slots: int, stale_s: float):
        if rows < 0 or slots < 1 or not stale_s > 0:
            raise ValueError(f"a track bank needs rows >= 0, slots >= 1 and stale_s > 0, got {rows}, {slots}, {stale_s}")
        self.stale_s = float(stale_s)
        shape = (rows, slots)
        self.live = np.zeros(shape, bool)
        self.position_m = np.zeros(shape + (3,))
        self.velocity_m_s = np.zeros(shape + (3,))
        self.observed_s = np.full(shape, -np.inf)
        self.reports = np.zeros(shape, np.int64)
        self.velocity_known = np.zeros(shape, bool)
        self.turn_rate_rad_s = np.zeros(shape)  # clockwise positive
        self.nacp = np.full(shape, -1, np.int8)
        self.nacv = np.full(shape, -1, np.int8)
        # Reports kept aside after a jump: where and when the last one was, and how many agree.
        self._aside_m = np.zeros(shape + (3,))
        self._aside_s = np.zeros(shape)
        self._aside_count = np.zeros(shape, np.int64)

    @property
    def shape(self) -> tuple[int, int]:
        return self.live.shape

    def update(self, row: np.ndarray, slot: np.ndarray, position_m: np.ndarray, velocity_m_s: np.ndarray,
               kind: np.ndarray, observed_s: np.ndarray, new: np.ndarray | None = None,
               nacp: np.ndarray | int = -1, nacv: np.ndarray | int = -1) -> np.ndarray:
        """Apply ``M`` reports (at most one per ``(row, slot)``); what became of each (``ACCEPTED`` ...).

        ``position_m``, ``velocity_m_s``: ``(M, 3)``; ``kind``: ``STILL``, ``VELOCITY`` or
        ``SPEED_ONLY`` per report; ``observed_s``: when its state was true; ``new``: the slot holds
        a new aircraft (its old track, if any, is forgotten)."""
        row, slot = np.asarray(row, np.intp), np.asarray(slot, np.intp)
        pos, vel = np.asarray(position_m, float), np.array(velocity_m_s, float)
        kind, observed = np.asarray(kind), np.asarray(observed_s, float)
        ix = (row, slot)
        old = self.live[ix]
        if new is not None:
            old &= ~np.asarray(new, bool)
        old_pos, old_s = self.position_m[ix], self.observed_s[ix]
        since = observed - old_s
        outcome = np.where(old & (since < 0.0), OUT_OF_ORDER, ACCEPTED)

        # A speed without a direction: the direction from the track's last position.
        speed_only = kind == SPEED_ONLY
        known = kind == VELOCITY
        if speed_only.any():
            d_ne = pos[:, :2] - old_pos[:, :2]
            d = np.hypot(d_ne[:, 0], d_ne[:, 1])
            directed = speed_only & old & (since >= MIN_DIFF_DT_S) & (d > 1e-6)
            unit = d_ne / np.where(d > 1e-6, d, 1.0)[:, None]
            speed = vel[:, 0]
            vel[:, :2] = np.where(directed[:, None], speed[:, None] * unit, np.where(speed_only[:, None], 0.0,
                                                                                       vel[:, :2]))
            known = known | directed

        # Jumps: beyond reach of the last observation (a stale one is not compared).
        jumped = (outcome == ACCEPTED) & old & (since <= self.stale_s) & _too_far(old_pos, old_s, pos, observed)
        aside_count = self._aside_count[ix]
        agree = (aside_count > 0) & ~_too_far(self._aside_m[ix], self._aside_s[ix], pos, observed)
        agreed = np.where(agree, aside_count + 1, 1)
        held = jumped & (agreed < JUMP_CONFIRM_REPORTS)
        outcome = np.where(held, JUMP, np.where(jumped, RELOCATED, outcome))
        h = (row[held], slot[held])
        self._aside_m[h], self._aside_s[h], self._aside_count[h] = pos[held], observed[held], agreed[held]

        take = (outcome == ACCEPTED) | (outcome == RELOCATED)
        continuing = take & old & (outcome == ACCEPTED)
        smooth = continuing & known & self.velocity_known[ix] & (since <= VELOCITY_SMOOTHING_GAP_S)
        old_vel = self.velocity_m_s[ix]
        old_turn = self.turn_rate_rad_s[ix]
        # The track's velocity turned on at its rate of turn to this report's time: what it expects.
        turned = old_turn * np.where(smooth, since, 0.0)
        cos, sin = np.cos(turned), np.sin(turned)
        expected = np.stack([old_vel[:, 0] * cos - old_vel[:, 1] * sin, old_vel[:, 0] * sin + old_vel[:, 1] * cos,
                             old_vel[:, 2]], axis=-1)
        change = vel[:, :2] - expected[:, :2]
        manoeuvre = np.einsum("mk,mk->m", change, change) > MANOEUVRE_M_S**2
        gain = np.where(manoeuvre[:, None], 1.0, _SMOOTHING_NEU)
        vel = np.where(smooth[:, None], expected + gain * (vel - expected), vel)
        # The course's rate of turn between the track's last velocity and this one, smoothed likewise.
        turning = smooth & (since > 1e-6)
        course_change = wrap_angle(bearing(vel[:, :2]) - bearing(old_vel[:, :2]))
        rate = course_change / np.where(turning, since, 1.0)
        turn = np.where(turning, old_turn + VELOCITY_SMOOTHING * (rate - old_turn), np.where(continuing, old_turn, 0.0))
        steady = smooth & ~manoeuvre
        predicted = old_pos + old_vel * np.where(steady, since, 0.0)[:, None]
        pos = np.where(steady[:, None], predicted + POSITION_SMOOTHING * (pos - predicted), pos)
        t = (row[take], slot[take])
        self.position_m[t] = pos[take]
        self.velocity_m_s[t] = vel[take]
        self.observed_s[t] = observed[take]
        self.velocity_known[t] = known[take]
        self.turn_rate_rad_s[t] = turn[take]
        self.reports[t] = np.where(old[take], self.reports[t] + 1, 1)
        self.live[t] = True
        self._aside_count[t] = 0
        self.nacp[t] = np.broadcast_to(np.asarray(nacp, np.int8), row.shape)[take]
        self.nacv[t] = np.broadcast_to(np.asarray(nacv, np.int8), row.shape)[take]
        return outcome

    def forget(self, row: np.ndarray | int, slot: np.ndarray | int) -> None:
        """Forget these tracks (the caller gave their slots to others)."""
        self.live[row, slot] = False
        self._aside_count[row, slot] = 0

    def expire(self, now_s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forget the tracks whose observation is older than ``stale_s`` at ``now_s`` (a time, or one per
        row); their ``(rows, slots)``."""
        now = np.asarray(now_s, float)
        gone = self.live & (self.observed_s < (now[:, None] if now.ndim else now) - self.stale_s)
        rows, slots = np.nonzero(gone)
        self.live[rows, slots] = False
        self._aside_count[rows, slots] = 0
        return rows, slots

    def project(self, t_s: float | np.ndarray, rows: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every track of ``rows`` (default all) dead-reckoned to ``t_s``: positions ``(R, S, 3)``,
        velocities ``(R, S, 3)``, ages ``(R, S)`` and which are live ``(R, S)``. A slot that is not
        live holds its last track (or zeros)."""
        sel = slice(None) if rows is None else rows
        t = np.asarray(t_s, float)
        age = (t[:, None] if t.ndim else t) - self.observed_s[sel]
        live = self.live[sel]
        age = np.where(live, age, 0.0)
        vel = self.velocity_m_s[sel]
        return self.position_m[sel] + vel * age[..., None], vel, age, live


def _too_far(p0: np.ndarray, t0: np.ndarray, p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Whether ``p`` at ``t`` is beyond reach of ``p0`` at ``t0`` at :data:`MAX_SPEED_M_S` (3D)."""
    d = p - p0
    reach = MAX_SPEED_M_S * np.abs(t - t0) + JUMP_SLACK_M  # abs: a kept-aside jump may be the newer one
    return np.einsum("mk,mk->m", d, d) > reach * reach

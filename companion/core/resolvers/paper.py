"""The paper's resolver, faithfully (Rawikara et al., secs. 3 and 4.2).

Theory of operation
-------------------
Every cycle, while an intruder is inside the detection range (and not
vertically clear), take the most threatening one, defined here as the
*nearest in horizontal range* (the paper handles one intruder and does not say
how to pick among several; the nearest is what its radar picture suggests).
Then:

1. ``g`` is the unit normal of the ownship velocity; the zone's two contact
   points for ``g`` (eqs. 4-5) give the directions ``V_g1``, ``V_g2`` from the
   ownship; the one whose normalised projection on the intruder's normalised
   velocity is most negative wins (eqs. 6-8): ``psi_cp`` is its bearing.
2. With the unsafe check (sec. 4.2, eqs. 9-13), the extreme points of the zone
   perpendicular to the line of sight give the bearings ``psi_u1``, ``psi_u2``;
   if the waypoint bearing ``psi_wp`` lies outside the arc between them the
   aircraft flies ``psi_wp``, otherwise ``psi_cp``. The paper's ``min``/``max``
   test is done on angles relative to the line of sight, so it stays right
   across +-180 deg.

Nothing else: no memory between cycles, the zone where the intruder is now,
no rule to end avoidance besides the intruder leaving the detection range.
Its weaknesses (side flipping, chasing a passing zone, LoS in crossings) are
kept on purpose: this mode is the reference the default is measured against.
"""

from __future__ import annotations

import numpy as np

from companion.core.detection import in_detection_range
from companion.core.geometry import bearing, contact_points, ellipse_zones, perpendicular, unit_vector, wrap_angle
from companion.core.resolvers.base import BatchResolver, Decisions, Traffic


class PaperResolver(BatchResolver):
    name = "paper"
    route_mode = "direct"

    def decide_batch(self, own, traffic: Traffic, route, state):
        out = Decisions.follow_route(route)
        seen = in_detection_range(own, traffic, self.params)
        rows = np.flatnonzero(seen.any(axis=1))
        if rows.size == 0:
            return out, state
        own_ne = own.position_ne_m[rows]
        rel = traffic.position_ne_m[rows] - own_ne[:, None, :]
        nearest = np.argmin(np.where(seen[rows], np.einsum("enk,enk->en", rel, rel), np.inf), axis=1)
        p = self.params.take(rows)
        v_i = traffic.velocity_ne_m_s[rows, nearest]
        zones = ellipse_zones(traffic.position_ne_m[rows, nearest], v_i, p.r1_m, p.r2_m, p.margin_m)

        # Eqs. 4-8: contact points for the normal of the ownship velocity.
        h = own.heading_rad[rows]
        g = perpendicular(unit_vector(h))
        x1, x2 = contact_points(zones, g)
        v_g = np.stack([x1, x2], axis=1) - own_ne[:, None, :]  # (R, 2 points, 2)
        v_gn = v_g / np.linalg.norm(v_g, axis=-1, keepdims=True)
        v_in = v_i / np.maximum(np.linalg.norm(v_i, axis=-1, keepdims=True), 1e-9)
        pick = np.argmin(np.einsum("rpk,rk->rp", v_gn, v_in), axis=1)
        r = np.arange(len(rows))
        psi_cp = bearing(v_g[r, pick])
        aim = own_ne + v_g[r, pick]

        psi_wp = route.desired_heading_rad[rows]
        avoid = np.where(p.unsafe_check, self._path_blocked(zones, own_ne, psi_wp), True)
        heading = np.where(avoid, psi_cp, psi_wp)
        aim = np.where(avoid[:, None], aim, np.nan)
        return out.put(rows, Decisions(heading, avoid, nearest, aim, np.full(len(rows), np.nan))), state

    @staticmethod
    def _path_blocked(zones, own_ne: np.ndarray, psi_wp: np.ndarray) -> np.ndarray:
        """Eqs. 9-13: is the waypoint bearing between the zone's extremes across the line of sight?"""
        v_c = zones.center_ne_m - own_ne
        g1 = perpendicular(v_c)  # V_c rotated by +90 deg; g2 = -g1
        xs1, xs2 = contact_points(zones, g1)  # argmin along g1, and along g2
        los = bearing(v_c)
        u1 = wrap_angle(bearing(xs1 - own_ne) - los)
        u2 = wrap_angle(bearing(xs2 - own_ne) - los)
        wp = wrap_angle(psi_wp - los)
        return (np.minimum(u1, u2) <= wp) & (wp <= np.maximum(u1, u2))

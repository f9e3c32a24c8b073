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

import math

import numpy as np

from companion.core.geometry import contact_points, ellipse_zones, wrap_angle
from companion.core.resolvers.base import (Decision, OwnshipKinematics, ResolverParams, RouteTarget, Traffic,
                                           in_detection_range)


class PaperResolver:
    name = "paper"

    def __init__(self, params: ResolverParams | None = None):
        self.params = params or ResolverParams()

    def initial_state(self) -> None:
        return None

    def decide(self, own: OwnshipKinematics, traffic: Traffic, route: RouteTarget, state: None):
        psi_wp = route.desired_heading_rad
        seen = np.flatnonzero(in_detection_range(own, traffic, self.params)) if len(traffic) else ()
        if len(seen) == 0:
            return Decision(psi_wp, False), state
        rel = traffic.position_ne_m[seen] - own.position_ne_m
        threat = int(seen[np.argmin((rel * rel).sum(-1))])
        p = self.params
        zone = ellipse_zones(traffic.position_ne_m[threat:threat + 1], traffic.velocity_ne_m_s[threat:threat + 1],
                             p.r1_m, p.r2_m, p.margin_m)
        own_ne = own.position_ne_m

        # Eqs. 4-8: contact points for the normal of the ownship velocity.
        h = own.heading_rad
        g = np.array([-math.sin(h), math.cos(h)])
        x1, x2 = contact_points(zone, g)
        v_g = np.concatenate([x1, x2]) - own_ne  # (2, 2)
        v_gn = v_g / np.linalg.norm(v_g, axis=1, keepdims=True)
        v_i = traffic.velocity_ne_m_s[threat]
        v_in = v_i / max(float(np.hypot(*v_i)), 1e-9)
        pick = int(np.argmin(v_gn @ v_in))
        psi_cp = math.atan2(v_g[pick, 1], v_g[pick, 0])
        aim = (float(own_ne[0] + v_g[pick, 0]), float(own_ne[1] + v_g[pick, 1]))

        if p.unsafe_check and not self._path_blocked(zone, own_ne, psi_wp):
            return Decision(psi_wp, False, threat), state
        return Decision(psi_cp, True, threat, aim), state

    @staticmethod
    def _path_blocked(zone, own_ne: np.ndarray, psi_wp: float) -> bool:
        """Eqs. 9-13: is the waypoint bearing between the zone's extremes across the line of sight?"""
        v_c = zone.center_ne_m[0] - own_ne
        g1 = np.array([-v_c[1], v_c[0]])  # V_c rotated by +90 deg; g2 = -g1
        xs1, xs2 = contact_points(zone, g1)  # argmin along g1 and along g2
        d1, d2 = xs1[0] - own_ne, xs2[0] - own_ne
        los = math.atan2(v_c[1], v_c[0])
        u1 = wrap_angle(math.atan2(d1[1], d1[0]) - los)
        u2 = wrap_angle(math.atan2(d2[1], d2[0]) - los)
        wp = wrap_angle(psi_wp - los)
        return bool(min(u1, u2) <= wp <= max(u1, u2))

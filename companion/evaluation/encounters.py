"""Random encounter sets in the scenario schema, built from the closest point of approach.

Theory of operation
-------------------
Each encounter places the ownship at a random place on a random course with a
3 km route (a third of them with a dogleg). A conflicting intruder is built
backwards from its closest approach: pick the time ``t_cpa`` and the ownship's
nominal position then (flying the route unperturbed), put the intruder there
offset by a small miss distance, and fly its velocity back to t = 0. The
categories differ in the intruder's course and speed relative to the
ownship's. ``clear`` and ``vertical`` encounters are checked against the
nominal route so that they really are free of conflict: no resolver should
move for them. Everything comes from one seeded ``numpy`` generator.
"""

from __future__ import annotations

import math

import numpy as np

from companion.core.metrics import CO_ALTITUDE_M, inside_protected_zone

CATEGORIES = ("crossing", "headon", "tailchase", "overtaken", "multi", "clear", "vertical")
ZONE = {"r1_m": 120.0, "r2_m": 60.0, "margin_m": 20.0}
CLEAR_MISS_M = 4.0 * (ZONE["r1_m"] + ZONE["margin_m"])  # far outside any zone
ROUTE_M = 3000.0


def _nominal_position(start, waypoints, speed, t):
    """Where the ownship is at ``t`` flying the route straight at ``speed`` (stays at the end)."""
    points = [np.asarray(start)] + [np.array([w["north_m"], w["east_m"]]) for w in waypoints]
    left = speed * t
    for p, q in zip(points, points[1:]):
        seg = float(np.hypot(*(q - p)))
        if left <= seg:
            return p + (q - p) * (left / seg if seg else 0.0), (q - p) / (seg or 1.0)
        left -= seg
    return points[-1], (points[-1] - points[-2]) / (float(np.hypot(*(points[-1] - points[-2]))) or 1.0)


def _ownship(rng):
    copter = rng.random() < 0.2
    north, east = rng.uniform(-2000, 2000, 2)
    course = rng.uniform(-math.pi, math.pi)
    alt = float(rng.uniform(60, 150))
    waypoints = []
    if rng.random() < 1 / 3:
        first = rng.uniform(0.35, 0.65) * ROUTE_M
        turn = course + rng.choice([-1, 1]) * rng.uniform(math.radians(30), math.radians(90))
        p1 = np.array([north, east]) + first * np.array([math.cos(course), math.sin(course)])
        p2 = p1 + (ROUTE_M - first) * np.array([math.cos(turn), math.sin(turn)])
        waypoints = [p1, p2]
    else:
        waypoints = [np.array([north, east]) + ROUTE_M * np.array([math.cos(course), math.sin(course)])]
    own = {
        "vehicle": "copter" if copter else "plane",
        "north_m": round(float(north), 1), "east_m": round(float(east), 1), "alt_m": round(alt, 1),
        "speed_m_s": round(float(rng.uniform(8, 15) if copter else rng.uniform(15, 25)), 2),
        "waypoints": [{"north_m": round(float(p[0]), 1), "east_m": round(float(p[1]), 1), "alt_m": round(alt, 1)}
                      for p in waypoints],
    }
    if copter:
        own["max_accel_m_s2"] = round(float(rng.uniform(2.5, 4.0)), 2)
    else:
        own["max_turn_rate_deg_s"] = round(float(rng.uniform(10, 20)), 1)
    return own


def _route_time(own):
    points = [(own["north_m"], own["east_m"])] + [(w["north_m"], w["east_m"]) for w in own["waypoints"]]
    return sum(math.dist(p, q) for p, q in zip(points, points[1:])) / own["speed_m_s"]


def random_route(rng):
    """A random ownship and route exactly as :func:`generate` draws them (a schema dict), with
    ``at(t) -> (north_east, unit_direction)``: where it is at ``t`` flying the route unperturbed,
    and the route's duration in seconds. For other encounter builders (``evaluation.recorded``)."""
    own = _ownship(rng)
    start = (own["north_m"], own["east_m"])
    return own, lambda t: _nominal_position(start, own["waypoints"], own["speed_m_s"], t), _route_time(own)


def _intruder(rng, own, kind, icao, altitude_offset_m=0.0):
    """An intruder of ``kind`` whose track meets the ownship's nominal path, and that does not start in
    loss of separation (drawn again otherwise: a crossing aimed at the course after a waypoint turn can
    start where the ownship does, three such in a million encounters, each an NMAC before any decision)."""
    speed = own["speed_m_s"]
    start = (own["north_m"], own["east_m"])
    while True:
        t_cpa = float(rng.uniform(40.0, min(100.0, 0.8 * _route_time(own))))
        where, direction = _nominal_position(start, own["waypoints"], speed, t_cpa)
        course = math.atan2(direction[1], direction[0])
        if kind == "crossing":
            rel, v = rng.choice([-1, 1]) * rng.uniform(math.radians(45), math.radians(135)), rng.uniform(8, 25)
        elif kind == "headon":
            rel, v = math.pi + rng.uniform(-math.radians(15), math.radians(15)), rng.uniform(8, 25)
        elif kind == "tailchase":
            rel, v = rng.uniform(-math.radians(15), math.radians(15)), rng.uniform(0.3, 0.7) * speed
        else:  # overtaken
            rel, v = rng.uniform(-math.radians(15), math.radians(15)), rng.uniform(1.4, 2.0) * speed
        vel = v * np.array([math.cos(course + rel), math.sin(course + rel)])
        relative = speed * direction - vel
        across = np.array([-relative[1], relative[0]]) / (float(np.hypot(*relative)) or 1.0)
        miss = rng.uniform(-0.5, 0.5) * ZONE["r2_m"]
        meet = where + miss * across
        p0 = meet - vel * t_cpa
        starts_in_conflict = altitude_offset_m < CO_ALTITUDE_M and inside_protected_zone(
            np.asarray(start) - p0, math.atan2(vel[1], vel[0]), ZONE["r1_m"], ZONE["r2_m"])
        if not starts_in_conflict:
            break
    return {
        "icao": icao, "north_m": round(float(p0[0]), 1), "east_m": round(float(p0[1]), 1),
        "alt_m": round(own["alt_m"] + altitude_offset_m + float(rng.uniform(-15, 15)), 1),
        "velocity_north_m_s": round(float(vel[0]), 2), "velocity_east_m_s": round(float(vel[1]), 2),
        "velocity_up_m_s": 0.0,
    }


def _nominal_miss_m(own, intruder, dt=1.0):
    """The closest the intruder comes to the ownship flying its route, sampled every ``dt`` seconds."""
    points = np.array([(own["north_m"], own["east_m"])] + [(w["north_m"], w["east_m"]) for w in own["waypoints"]])
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])  # distance at each point
    times = np.arange(0.0, _route_time(own) + dt, dt)
    flown = np.minimum(own["speed_m_s"] * times, along[-1])  # staying at the end, as _nominal_position does
    north = np.interp(flown, along, points[:, 0]) - intruder["north_m"] - intruder["velocity_north_m_s"] * times
    east = np.interp(flown, along, points[:, 1]) - intruder["east_m"] - intruder["velocity_east_m_s"] * times
    return float(np.hypot(north, east).min())


def _clear_intruder(rng, own, icao):
    while True:
        rel_n, rel_e = rng.uniform(-2500, 2500, 2)
        heading, v = rng.uniform(-math.pi, math.pi), rng.uniform(8, 25)
        intruder = {
            "icao": icao, "north_m": round(own["north_m"] + rel_n, 1), "east_m": round(own["east_m"] + rel_e, 1),
            "alt_m": round(own["alt_m"] + float(rng.uniform(-15, 15)), 1),
            "velocity_north_m_s": round(v * math.cos(heading), 2), "velocity_east_m_s": round(v * math.sin(heading), 2),
            "velocity_up_m_s": 0.0,
        }
        if _nominal_miss_m(own, intruder) >= CLEAR_MISS_M:
            return intruder


def generate(n: int, seed: int) -> list[dict]:
    """``n`` encounters cycling through the categories, as schema dicts with ids (one generator for all)."""
    rng = np.random.default_rng(seed)
    return [encounter(rng, k) for k in range(n)]


def icao_address(base: int, n: int) -> str:
    """The ``n``-th generated ICAO address from ``base``: ``base + n`` while that fits in 24 bits, then on
    around them, never 0 (not an address; a scenario refuses it), as six hex digits."""
    return f"{(base - 1 + n) % 0xFFFFFF + 1:06X}"


def encounter(rng: np.random.Generator, k: int) -> dict:
    """The ``k``-th encounter of the category cycle, drawn from ``rng``."""
    kind = CATEGORIES[k % len(CATEGORIES)]
    own = _ownship(rng)

    def icao(j: int) -> str:
        return icao_address(0xA00000, 16 * k + j)

    if kind == "multi":
        count = int(rng.integers(2, 5))
        intruders = [_intruder(rng, own, str(rng.choice(["crossing", "headon", "tailchase", "overtaken"])), icao(j))
                     for j in range(count)]
    elif kind == "clear":
        intruders = [_clear_intruder(rng, own, icao(0))]
    elif kind == "vertical":
        # Above us: 150-300 m clears the 100 m vertical gate even with the +-15 m scatter.
        offset = float(rng.uniform(150, 300))
        intruders = [_intruder(rng, own, str(rng.choice(["crossing", "headon"])), icao(0), offset)]
    else:
        intruders = [_intruder(rng, own, kind, icao(0))]
    return {"id": f"{kind}-{k:05d}", "ownship": own, "intruders": intruders, "zone": dict(ZONE)}

"""Guidance on its own, driven by hand: a resolver that says what the test wants, a three-item mission,
one ownship fix and one intruder per step (ArduPilot), and the same for ``autopilot = "px4"``."""

from __future__ import annotations

import math

import numpy as np

from companion.core import frames
from companion.core.resolvers import Decision, ResolverParams, Traffic
from companion.daemon.guidance import Guidance, GuidanceConfig, OwnshipFix, RouteItem
from companion.daemon.traffic import TrafficSnapshot
from companion.protocol import CommandLong, ardupilot, px4
from companion.protocol import constants as C

ORIGIN = frames.Origin.from_degrees(52.0, 4.0, 0.0)


class ScriptedResolver:
    """Says what the test wants: ``avoiding`` with ``heading_rad``, threat in slot 0."""

    name = "scripted"
    params = ResolverParams()
    growth_of_speed = 0.0

    def __init__(self):
        self.avoiding, self.heading_rad = False, 0.0
        self.alt_m: float | None = None  # a vertical resolution while avoiding
        self.route_alt_m: float | None = None  # the route's altitude guidance gave it last

    def initial_state(self, e=1):
        return None

    def decide(self, own, traffic, route, state):
        self.route_alt_m = None if own.route_alt_m is None else float(own.route_alt_m)
        if self.avoiding:
            return Decision(self.heading_rad, True, 0, None, self.alt_m), state
        return Decision(float(route.desired_heading_rad), False, -1), state


def make(vehicle="plane"):
    cfg = GuidanceConfig(vehicle=vehicle, speed_m_s=20.0 if vehicle == "plane" else 10.0, turn_rate_rad_s=math.radians(15.0) if vehicle == "plane" else 0.3)
    resolver = ScriptedResolver()
    g = Guidance(cfg, resolver, ORIGIN)
    modes = ardupilot.mode_table(vehicle)
    g.set_mission([RouteItem(seq=0, north_m=0.0, east_m=0.0, alt_m=0.0), RouteItem(seq=1, north_m=3000.0, east_m=0.0, alt_m=120.0), RouteItem(seq=2, north_m=3000.0, east_m=2000.0, alt_m=120.0)])
    g.on_mission_current(1, C.MISSION_STATE_ACTIVE)
    g.on_heartbeat(modes["AUTO"], True, 0.0)
    return g, resolver, modes


def snapshot(t):
    traffic = Traffic(np.array([[1000.0, 0.0]]), np.array([120.0]), np.array([[-20.0, 0.0]]), np.zeros(1))
    return TrafficSnapshot(t_s=t, traffic=traffic, keys=(("adsb", 0xA1B2C3),), labels=("A1B2C3",), age_s=np.zeros(1))


def fix(t, north=None):
    return OwnshipFix(t_s=t, north_m=20.0 * t if north is None else north, east_m=0.0, alt_m=120.0, velocity_north_m_s=20.0, velocity_east_m_s=0.0, climb_m_s=0.0, heading_rad=0.0)


def run(g, t0, t1, dt=0.1, stamped=False):
    out, t = [], t0
    while t < t1 - 1e-9:
        out += [(t, r) for r in g.decide(fix(t), snapshot(t))] if stamped else g.decide(fix(t), snapshot(t))
        t += dt
    return out


def of(records, cls, command=None):
    return [r for r in records if isinstance(r, cls) and (command is None or r.command == command)]


OFFBOARD = px4.custom_mode(px4.MAIN_MODE_OFFBOARD)
MISSION = px4.custom_mode(px4.MAIN_MODE_AUTO, px4.SUB_MODE_AUTO_MISSION)
HOLD = px4.custom_mode(px4.MAIN_MODE_AUTO, px4.SUB_MODE_AUTO_LOITER)


def make_px4(vehicle="plane"):
    cfg = GuidanceConfig(vehicle=vehicle, speed_m_s=20.0, turn_rate_rad_s=math.radians(15.0), autopilot="px4")
    resolver = ScriptedResolver()
    g = Guidance(cfg, resolver, ORIGIN)
    # PX4 numbers the first waypoint 0 (no home item)
    g.set_mission([RouteItem(seq=0, north_m=3000.0, east_m=0.0, alt_m=120.0), RouteItem(seq=1, north_m=3000.0, east_m=2000.0, alt_m=120.0)])
    g.on_mission_current(0, C.MISSION_STATE_ACTIVE)
    g.on_heartbeat(MISSION, True, 0.0)
    return g, resolver


def set_modes(out):
    return [px4.mode_name(int(r.param2), int(r.param3))
            for r in of(out, CommandLong, C.MAV_CMD_DO_SET_MODE)]

"""The daemon's pure MAVLink session driven by hand: a session for a plane, an ArduPilot heartbeat, and
records fed in as if from the autopilot."""

import math

from companion.core import frames
from companion.core.resolvers import ResolverParams, make_resolver
from companion.daemon.guidance import GuidanceConfig
from companion.daemon.session import Session, SessionConfig
from companion.protocol import Heartbeat, Inbound, ardupilot
from companion.protocol import constants as C

ORIGIN = frames.Origin.from_degrees(52.0, 4.0, 0.0)
AP = (1, 1)


def make(**kw):
    cfg = SessionConfig(**kw)
    g = GuidanceConfig(vehicle="plane", speed_m_s=20.0, turn_rate_rad_s=math.radians(15.0))
    return Session(cfg, g, make_resolver("cone", ResolverParams()), ORIGIN)


def hb(mode=ardupilot.PLANE_MODES["AUTO"], mav_type=C.MAV_TYPE_FIXED_WING, autopilot=C.MAV_AUTOPILOT_ARDUPILOTMEGA):
    return Heartbeat(type=mav_type, autopilot=autopilot, base_mode=C.MAV_MODE_FLAG_SAFETY_ARMED | C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode=mode, system_status=4)


def feed(session, record, wall, src=AP):
    return session.handle(Inbound(*src, record), wall)

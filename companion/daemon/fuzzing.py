"""The daemon's side of the fuzzing: a plane's session for what comes out of the frame fuzzer
(:mod:`companion.protocol.fuzzing`), the autopilot's side of a conversation that makes it decide, and a
:class:`Harness` that feeds fuzz cases through the codec into a traffic table and a session.

Shared by tests/unit/test_protocol_fuzz.py, tests/unit/test_flood.py and benchmarks/bench_fuzz.py,
benchmarks/bench_flood.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.core import frames
from companion.core.resolvers import ResolverParams, make_resolver
from companion.daemon.guidance import GuidanceConfig
from companion.daemon.session import Session, SessionConfig
from companion.daemon.traffic import TrafficTable
from companion.protocol import (
    GlobalPositionInt,
    Heartbeat,
    Inbound,
    MissionCount,
    MissionCurrent,
    MissionItemInt,
    ardupilot,
)
from companion.protocol import constants as C
from companion.protocol.fuzzing import FrameFuzzer, Ledger, adsb_records


def fuzz_session(origin: frames.Origin, max_tracks: int = 100) -> Session:
    """A plane's session, for records that come out of the fuzzer."""
    return Session(SessionConfig(max_tracks=max_tracks), GuidanceConfig(vehicle="plane", speed_m_s=20.0, turn_rate_rad_s=math.radians(15.0)),
                   make_resolver("cone", ResolverParams()), origin)


def autopilot_says(session: Session, wall_s: float) -> int:
    """The autopilot's heartbeat, position (at 52 N 4 E, flying north) and mission state, so that traffic is taken
    and the resolver decides; the first time also the mission (to 52.9 N). How many records that was."""
    said = [Heartbeat(type=C.MAV_TYPE_FIXED_WING, autopilot=C.MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode=C.MAV_MODE_FLAG_SAFETY_ARMED,
                      custom_mode=ardupilot.PLANE_MODES["AUTO"], system_status=4),
            GlobalPositionInt(time_boot_ms=int(1000 * (1000 + wall_s)), lat_deg=52.0, lon_deg=4.0, alt_m=100.0, relative_alt_m=100.0, velocity_north_m_s=20.0)]
    if session.mission_items is None:
        said += [MissionCount(target_system=255, target_component=191, count=2), MissionItemInt(target_system=255, target_component=191, seq=0, frame=C.MAV_FRAME_GLOBAL, x=52.0, y=4.0, z=0.0),
                 MissionItemInt(target_system=255, target_component=191, seq=1, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x=52.9, y=4.0, z=100.0)]
    said.append(MissionCurrent(seq=1, total=1, mission_state=C.MISSION_STATE_ACTIVE))
    for rec in said:
        session.handle(Inbound(1, 1, rec), wall_s)
    return len(said)


@dataclass
class Harness:
    """Fuzz cases through the codec (a :class:`Ledger`), and what decodes on into a traffic table and a session
    that flies a mission (the autopilot speaks every ``autopilot_every`` cases, ``dt_s`` of time per case)."""

    origin: frames.Origin
    fuzzer: FrameFuzzer
    max_tracks: int = 100
    dt_s: float = 0.02
    autopilot_every: int = 20

    def __post_init__(self):
        self.ledger = Ledger()
        self.table = TrafficTable(self.origin, max_tracks=self.max_tracks)
        self.table.set_ownship(math.degrees(self.origin.lat_rad), math.degrees(self.origin.lon_rad))
        self.session = fuzz_session(self.origin, self.max_tracks)
        self.reports = self.handled = 0
        self.wall_s = 0.0
        self.cases = 0

    def run(self, count: int) -> None:
        session = self.session
        for _ in range(count):
            if self.cases % self.autopilot_every == 0:
                self.handled += autopilot_says(session, self.wall_s)
            inbound = self.ledger.feed(self.fuzzer.case())
            self.cases += 1
            self.wall_s += self.dt_s
            for rec in adsb_records(inbound):
                self.table.ingest_adsb(rec, self.wall_s)
                self.reports += 1
            for item in inbound:
                session.handle(item, self.wall_s)
                self.handled += 1
            session.tick(self.wall_s)
            session.decide(self.wall_s)

    @property
    def traffic_adds_up(self) -> bool:
        return self.table.accepted + sum(self.table.dropped.values()) == self.reports

"""A flood of 10,000 distinct intruders: the table stays at max_tracks, keeps the nearest, and the session decides
at its own rate (a simulated clock: no wall timing here; the figures are in benchmarks/bench_flood.py)."""

import math

import numpy as np

from companion.core import frames
from companion.daemon.fuzzing import autopilot_says, fuzz_session
from companion.daemon.session import DECISION_SLACK_S, MIN_DECISION_INTERVAL_S
from companion.daemon.traffic import TrafficTable
from companion.protocol import AdsbVehicle, Inbound
from companion.protocol.fuzzing import ADSB_FLAGS

ORIGIN = frames.Origin.from_degrees(52.0, 4.0, 0.0)
N = 10_000
NEAR = 0xC105E0


def intruders(icaos, north_m, east_m, alt_m=100.0) -> list[AdsbVehicle]:
    """ADS-B reports at these local positions, each flying straight away from the origin at 20 m/s."""
    north_m, east_m = np.asarray(north_m, float), np.asarray(east_m, float)
    lat, lon, alt = frames.local_to_geodetic(north_m, east_m, np.full(len(north_m), alt_m), ORIGIN)
    bearing = np.degrees(np.arctan2(east_m, north_m)) % 360.0
    return [AdsbVehicle(icao_address=int(i), lat_deg=float(a), lon_deg=float(o), altitude_type=1, altitude_m=float(h), heading_deg=float(b), horizontal_velocity_m_s=20.0, vertical_velocity_m_s=0.0, callsign="", emitter_type=0, tslc_s=0, flags=ADSB_FLAGS)
            for i, a, o, h, b in zip(icaos, np.degrees(lat), np.degrees(lon), alt, bearing)]


def flood(seed: int = 1) -> list[AdsbVehicle]:
    """N far intruders (5 to 50 km) with the near one (1.5 km east) in the middle."""
    rng = np.random.default_rng(seed)
    b, r = rng.uniform(-math.pi, math.pi, N), rng.uniform(5_000.0, 50_000.0, N)
    out = intruders(0x100000 + np.arange(N), r * np.cos(b), r * np.sin(b))
    out.insert(N // 2, intruders([NEAR], [0.0], [1500.0])[0])
    return out


def test_a_flood_keeps_the_table_bounded_and_the_nearest_in_it():
    table = TrafficTable(ORIGIN, max_tracks=100)
    table.set_ownship(52.0, 4.0)
    reports = flood()
    for i, rec in enumerate(reports):
        table.ingest_adsb(rec, 10.0 + i * 1e-4)  # 10,000 reports a second
        assert len(table) <= 100
    assert ("adsb", NEAR) in table.tracks
    assert table.accepted + sum(table.dropped.values()) == len(reports)
    # the 100 kept are the nearest 100 of all
    own = (52.0, 4.0)
    d = sorted(((r.lat_deg - own[0]) ** 2 + ((r.lon_deg - own[1]) * math.cos(math.radians(52.0))) ** 2, r.icao_address)
               for r in reports)
    assert set(k[1] for k in table.tracks) == {icao for _, icao in d[:100]}


def test_under_a_flood_the_session_decides_every_min_interval_no_more_no_less():
    session = fuzz_session(ORIGIN, max_tracks=100)
    reports = flood(2)
    step_s = 2e-4  # 5,000 reports a second
    wall, decisions, decided_at = 0.0, 0, []
    for i, rec in enumerate(reports):
        if i % 500 == 0:  # the autopilot's heartbeat, position and mission state at 10 Hz (500 reports = 0.1 s)
            autopilot_says(session, wall)
        session.handle(Inbound(7, 1, rec), wall)
        session.tick(wall)
        session.decide(wall)  # asked after every message, as if each came in a loop turn of its own
        if session.counters["decisions"] > decisions:
            decisions = session.counters["decisions"]
            decided_at.append(session.autopilot_time_s(wall))
        wall += step_s
    assert session.guidance.ready() and session.guidance.threat is None  # the resolver ran; nothing forced a turn
    gaps = [b - a for a, b in zip(decided_at, decided_at[1:])]
    assert min(gaps) >= MIN_DECISION_INTERVAL_S - DECISION_SLACK_S  # paced by time_boot_ms, rounding allowed for
    assert max(gaps) <= MIN_DECISION_INTERVAL_S + step_s + 1e-3  # 1 ms: time_boot_ms is whole milliseconds
    assert len(decided_at) >= int(wall / MIN_DECISION_INTERVAL_S) - 1
    assert len(session.traffic) <= 100 and ("adsb", NEAR) in session.traffic.tracks
    assert session.counters["adsb"] == len(reports) and session.counters["handler_errors"] == 0

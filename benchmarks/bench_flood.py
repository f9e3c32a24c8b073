"""A flood of 10,000 distinct intruders through the daemon's input path, in one process (no sockets).

    python benchmarks/bench_flood.py [--rounds R]

10,000 ADSB_VEHICLE reports with distinct ICAO addresses, 1 to 20 km around the ownship
(so that the 100-track table keeps evicting, and the nearest hundred are within detection
range and weighed by the resolver), are encoded once; each round sends every one of them
again, moved on by their velocity. Figures, each round and overall:

* table only: ``TrafficTable.ingest_adsb`` reports/s;
* the daemon's path: datagram -> ``MavlinkCodec.feed`` -> ``Session.handle``, with
  ``tick`` + ``decide`` after every 100 messages (one loop turn's batch): messages/s, and
  the time of each decision that ran (p50/p99/max);
* the table's size against ``max_tracks``, whether the near intruder (500 m) is in it, and
  the process's resident memory (it must not grow from round to round).
"""

from __future__ import annotations

import argparse
import math
import resource
import sys
import time

import numpy as np

from companion.core import frames
from companion.daemon.fuzzing import autopilot_says, fuzz_session
from companion.daemon.traffic import TrafficTable
from companion.protocol import AdsbVehicle, MavlinkCodec
from companion.protocol.fuzzing import ADSB_FLAGS

ORIGIN = frames.Origin.from_degrees(52.0, 4.0, 0.0)  # where autopilot_says puts the ownship
N = 10_000
NEAR = 0xC105E0
BATCH = 100
SPEED_M_S = 20.0


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def reports(round_: int, rng_seed: int = 3) -> list[AdsbVehicle]:
    rng = np.random.default_rng(rng_seed)
    b, r = rng.uniform(-math.pi, math.pi, N), rng.uniform(1_000.0, 20_000.0, N)
    b, r = np.append(b, math.pi / 2), np.append(r, 500.0)
    heading = rng.uniform(0.0, 2 * math.pi, N + 1)
    t = round_ * 1.0  # each round is a second later: every intruder has moved on
    north = r * np.cos(b) + SPEED_M_S * np.cos(heading) * t
    east = r * np.sin(b) + SPEED_M_S * np.sin(heading) * t
    lat, lon, alt = frames.local_to_geodetic(north, east, np.full(N + 1, 100.0), ORIGIN)
    icaos = np.append(0x100000 + np.arange(N), NEAR)
    return [AdsbVehicle(icao_address=int(i), lat_deg=float(a), lon_deg=float(o), altitude_type=1, altitude_m=float(h), heading_deg=float(math.degrees(g)) % 360.0, horizontal_velocity_m_s=SPEED_M_S, vertical_velocity_m_s=0.0, callsign="",
                        emitter_type=0, tslc_s=0, flags=ADSB_FLAGS) for i, a, o, h, g in zip(icaos, np.degrees(lat), np.degrees(lon), alt,
                                                                   heading)]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rounds", type=int, default=10)
    args = p.parse_args(argv)
    sender = MavlinkCodec(7, 1)
    rounds = [reports(k) for k in range(args.rounds)]
    datagrams = [[sender.encode(rec) for rec in recs] for recs in rounds]
    print(f"{N} intruders + 1 near (500 m), {args.rounds} rounds; RSS before {rss_mb():.1f} MB")

    table = TrafficTable(ORIGIN, max_tracks=100)
    table.set_ownship(52.0, 4.0)
    start = time.perf_counter()
    for k, recs in enumerate(rounds):
        for rec in recs:
            table.ingest_adsb(rec, 10.0 + k)
    elapsed = time.perf_counter() - start
    total = sum(len(r) for r in rounds)
    print(f"table only: {total / elapsed:,.0f} reports/s; {len(table)} tracks (max 100), near one kept: "
          f"{('adsb', NEAR) in table.tracks}; accepted {table.accepted}, evicted {table.evicted}, "
          f"dropped {dict(table.dropped)}")

    codec, session = MavlinkCodec(), fuzz_session(ORIGIN)
    wall = 0.0
    autopilot_says(session, wall)
    decide_s: list[float] = []
    all_start = time.perf_counter()
    for k, batch in enumerate(datagrams):
        start, before = time.perf_counter(), len(decide_s)
        for i, data in enumerate(batch):
            for inbound in codec.feed(data, datagram=True):
                session.handle(inbound, wall)
            if i % BATCH == BATCH - 1:
                wall += BATCH / 20_000.0  # as if at 20,000 messages/s
                if i % 2000 == 1999:  # the autopilot at 10 Hz
                    autopilot_says(session, wall)
                session.tick(wall)
                decisions = session.counters["decisions"]
                t0 = time.perf_counter()
                session.decide(wall)
                if session.counters["decisions"] > decisions:
                    decide_s.append(time.perf_counter() - t0)
        elapsed = time.perf_counter() - start
        print(f"  round {k}: {len(batch) / elapsed:,.0f} msg/s through codec + session, "
              f"{len(decide_s) - before} decisions, {len(session.traffic)} tracks, RSS {rss_mb():.1f} MB")
    elapsed = time.perf_counter() - all_start
    ms = np.array(decide_s) * 1e3
    print(f"codec + session: {total / elapsed:,.0f} msg/s over {total} messages; decisions {len(ms)}: "
          f"p50 {np.percentile(ms, 50):.2f} ms, p99 {np.percentile(ms, 99):.2f} ms, max {ms.max():.2f} ms")
    traffic = session.traffic
    print(f"table: {len(traffic)} tracks (max {traffic.max_tracks}), near one kept: {('adsb', NEAR) in traffic.tracks}; "
          f"accepted {traffic.accepted}, evicted {traffic.evicted}, dropped {dict(traffic.dropped)}; "
          f"codec dropped {codec.stats.malformed}; session handler errors {session.counters['handler_errors']}")
    print(f"RSS after {rss_mb():.1f} MB, peak {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.1f} MB")
    ok = len(traffic) <= traffic.max_tracks and ('adsb', NEAR) in traffic.tracks and \
        session.counters["handler_errors"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

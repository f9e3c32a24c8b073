"""A million random and mutated MAVLink frames through the codec, the traffic table and the session.

    python benchmarks/bench_fuzz.py [--datagrams N] [--seed S]

The frames come from companion/protocol/fuzzing.py (the generator the unit fuzz test uses): valid MAVLink 1
and 2 frames of the record types and of other messages, ADSB_VEHICLE with absurd field values
and a valid CRC, bit flips, truncations, insertions, splices of two frames, changed length
bytes, random message ids, bad incompat flags, random bytes. One case is one datagram
(``feed(..., datagram=True)``). Prints datagrams/s, every codec counter and every traffic drop
reason, and whether they add up: every byte is garbage or in a frame, every frame has exactly
one outcome, the cases whose outcome is determined got exactly it, and every ADS-B report
decoded was accepted or dropped for one reason. Exits 1 if anything does not add up.
"""

from __future__ import annotations

import argparse
import random
import sys
import time

from tqdm import tqdm

from companion.core import frames
from companion.daemon.fuzzing import Harness
from companion.protocol.fuzzing import FRAME_OUTCOMES, FrameFuzzer

ORIGIN = frames.Origin.from_degrees(52.0, 4.0, 0.0)
CHUNK = 10_000


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--datagrams", type=int, default=1_000_000)
    p.add_argument("--seed", type=int, default=2026)
    args = p.parse_args(argv)
    harness = Harness(ORIGIN, FrameFuzzer(random.Random(args.seed)), dt_s=0.001, autopilot_every=100)
    start = time.perf_counter()
    with tqdm(total=args.datagrams, unit="dgram", unit_scale=True, mininterval=1.0, file=sys.stderr) as bar:
        for done in range(0, args.datagrams, CHUNK):
            harness.run(min(CHUNK, args.datagrams - done))
            bar.update(min(CHUNK, args.datagrams - done))
    elapsed = time.perf_counter() - start
    ledger, table, session = harness.ledger, harness.table, harness.session
    reports, handled = harness.reports, harness.handled
    totals = ledger.totals()
    frames_out = sum(totals[name] for name in FRAME_OUTCOMES)
    print(f"{args.datagrams} datagrams ({totals['bytes_in']} bytes) in {elapsed:.1f} s: "
          f"{args.datagrams / elapsed:.0f} datagrams/s, {frames_out / elapsed:.0f} frames/s "
          f"(codec + traffic table + session, one core)")
    print("cases: " + ", ".join(f"{k} {v}" for k, v in sorted(ledger.cases.items())))
    print("codec: " + ", ".join(f"{k} {v}" for k, v in totals.items()))
    bytes_ok = totals["bytes_in"] == totals["garbage_bytes"] + totals["frame_bytes"] + ledger.codec.pending_bytes()
    print(f"bytes: in {totals['bytes_in']} = garbage {totals['garbage_bytes']} + in frames {totals['frame_bytes']} "
          f"+ pending {ledger.codec.pending_bytes()}: {'adds up' if bytes_ok else 'DOES NOT ADD UP'}")
    print(f"frames: {frames_out} with an outcome = received {totals['received']} + unknown {totals['unknown']} "
          f"+ dropped {frames_out - totals['received'] - totals['unknown']}; {ledger.exact} cases with a determined "
          f"outcome ({ledger.frames_sent} frames): {ledger.error_count} not as expected")
    for text in ledger.errors:
        print(f"  {text}")
    dropped = sum(table.dropped.values())
    traffic_ok = harness.traffic_adds_up
    print(f"traffic table: {reports} ADSB_VEHICLE reports = accepted {table.accepted} + dropped {dropped}: "
          f"{'adds up' if traffic_ok else 'DOES NOT ADD UP'}; {len(table)} tracks (max 100)")
    print("  dropped: " + ", ".join(f"{k} {v}" for k, v in sorted(table.dropped.items())))
    errors = session.counters["handler_errors"]
    print(f"session: {handled} records handled, {session.counters['decisions']} decisions, {errors} handler errors")
    ok = bytes_ok and ledger.balanced() and traffic_ok and errors == 0 and session.counters["received"] == handled
    print("all counters add up" if ok else "COUNTERS DO NOT ADD UP")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

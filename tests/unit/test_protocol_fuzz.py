"""Random and mutated frames into the codec, and what decodes on into the traffic table and the session:
nothing raises, and every frame and every ADS-B report is counted exactly once (companion/protocol/fuzzing.py, companion/daemon/fuzzing.py)."""

import random

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.core import frames
from companion.daemon.fuzzing import Harness
from companion.protocol import MavlinkCodec
from companion.protocol.fuzzing import FrameFuzzer, Ledger

ORIGIN = frames.Origin.from_degrees(52.0, 4.0, 0.0)
CASES_PER_EXAMPLE = 60
FUZZ = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(st.randoms(use_true_random=False))
def test_mutated_frames_are_each_counted_once_and_never_raise(rng):
    fuzzer, ledger = FrameFuzzer(rng), Ledger()
    for _ in range(CASES_PER_EXAMPLE):
        ledger.feed(fuzzer.case())
    assert ledger.errors == []
    assert ledger.balanced()
    # the codec still decodes a good frame afterwards
    good, outcome = fuzzer.frame()
    assert ledger.codec.feed(good, datagram=True) or outcome == "unknown"


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=600), st.booleans())
def test_random_bytes_are_all_accounted_for(data, datagram):
    codec = MavlinkCodec()
    codec.feed(data, datagram=datagram)
    s = codec.stats
    assert s.bytes_in == len(data) == s.garbage_bytes + s.frame_bytes + codec.pending_bytes()
    assert not datagram or codec.pending_bytes() == 0


@FUZZ
@given(st.randoms(use_true_random=False))
def test_whatever_decodes_goes_through_the_traffic_table_and_the_session_without_harm(rng):
    harness = Harness(ORIGIN, FrameFuzzer(rng), max_tracks=50)
    harness.run(CASES_PER_EXAMPLE)
    session = harness.session
    assert harness.ledger.errors == []
    assert harness.traffic_adds_up
    assert len(harness.table) <= 50
    assert session.counters["received"] == harness.handled
    assert session.counters["handler_errors"] == 0, dict(session.counters)


def test_the_fuzzer_is_reproducible_and_reaches_every_mutation():
    a, b = FrameFuzzer(random.Random(7)), FrameFuzzer(random.Random(7))
    cases = [a.case() for _ in range(500)]
    assert cases == [b.case() for _ in range(500)]
    assert {c.kind for c in cases} == set(FrameFuzzer.WEIGHTS)

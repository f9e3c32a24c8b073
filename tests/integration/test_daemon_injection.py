"""Bad input from another process while a real conflict is flown, on an unsigned link: random and mutated
frames (companion/protocol/fuzzing.py), absurd ADS-B, and messages that speak for the autopilot (its HEARTBEAT in
LOITER, a position far away, a finished mission) with commands, all sent to the daemon's port. The daemon
must keep running, count what it dropped, and still avoid the real intruder exactly once.

What a stranger on an unsigned link claims in the autopilot's name is dropped because it comes from another
address than the autopilot's (``other_address``); docs/safety.md has what signing adds
(tests/integration/test_signed_link.py)."""

from __future__ import annotations

import random

from companion.protocol.fuzzing import FrameFuzzer


class FuzzCases:
    """A batch of fuzz cases each round of the spoofer, counted."""

    def __init__(self, seed: int = 5):
        self.fuzzer = FrameFuzzer(random.Random(seed))
        self.cases = 0

    def __call__(self) -> list[bytes]:
        fuzz = [self.fuzzer.case().data for _ in range(20)]
        self.cases += len(fuzz)
        return fuzz


def test_unsigned_sitl_survives_garbage_absurd_adsb_and_a_stranger_speaking_for_the_autopilot(
        sitl, spoofer, local_port_of, decisions):
    run = sitl("paper_case1_crossing.toml", speedup=20.0, resolver="cone")
    run.start()
    fuzz = FuzzCases()
    with spoofer(run, [local_port_of(run)], extra=fuzz):
        assert run.run_to_end()
        assert run.daemon.alive
    run.stop()
    summary, _, _ = run.summary(True)
    assert fuzz.cases > 2000
    assert not summary["los"] and not summary["nmac"] and summary["reached"]
    assert summary["modes"] == ["AUTO", "GUIDED", "AUTO"]
    events = decisions(run)
    final = next(e for e in events if e["event"] == "summary")
    link, counters = final["link"], final["counters"]
    assert link["other_address"] > 500  # the stranger's HEARTBEAT, position and mission state, all dropped
    assert link["garbage_bytes"] > 0 and link["bad_crc"] > 0 and link["truncated"] > 0 and link["unknown_id"] > 0
    assert sum(final["traffic"]["dropped"].values()) > 100  # absurd ADS-B reports, counted by reason
    assert counters.get("handler_errors", 0) == 0 and final["turn_errors"] == 0
    assert "autopilot_reboots" not in counters
    assert (final["guided_entries"], final["auto_returns"]) == (1, 1)
    assert not any(e["event"] == "phase" and e.get("phase") == "STOOD_DOWN" for e in events)
    assert any(e["event"] == "counters" for e in events)

"""Bad input from another process while a real conflict is flown, on an unsigned link: random and mutated
frames (tests/fuzzing.py), absurd ADS-B, and messages that speak for the autopilot (its HEARTBEAT in
LOITER, a position far away, a finished mission) with commands, all sent to the daemon's port. The daemon
must keep running, count what it dropped, and still avoid the real intruder exactly once.

What a stranger on an unsigned link claims in the autopilot's name is dropped because it comes from another
address than the autopilot's (``other_address``); docs/safety.md has what signing adds
(tests/integration/test_signed_link.py)."""

from __future__ import annotations

import random
import re

from companion.sitl.bundled import SitlRun
from tests.fuzzing import FrameFuzzer
from tests.integration.test_daemon_sitl import CONFIGS, decisions
from tests.integration.test_signed_link import Spoofer, _origin


class Injector(Spoofer):
    """The spoofer's frames, unsigned, plus a batch of fuzz cases each round."""

    def __init__(self, *args, seed: int = 5):
        super().__init__(*args)
        self.fuzzer = FrameFuzzer(random.Random(seed))
        self.cases = 0

    def _frames(self) -> list[bytes]:
        fuzz = [self.fuzzer.case().data for _ in range(20)]
        self.cases += len(fuzz)
        return super()._frames() + fuzz


def test_unsigned_sitl_survives_garbage_absurd_adsb_and_a_stranger_speaking_for_the_autopilot(tmp_path):
    run = SitlRun(CONFIGS / "paper_case1_crossing.toml", 20.0, "cone", tmp_path / "logs", tmp_path / "trace")
    try:
        run.start()
        daemon_port = int(re.search(r"local port (\d+)", run.daemon.wait_line("local port", 1.0)).group(1))
        with Injector([daemon_port], run.observer.remote[1], _origin(run)) as injector:
            assert run.run_to_end()
            assert run.daemon.alive
        run.stop()
        summary, _, _ = run.summary(True)
    finally:
        run.stop()
        run.cleanup()
    assert injector.cases > 2000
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

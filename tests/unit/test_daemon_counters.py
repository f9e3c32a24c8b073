"""The daemon's counters: a periodic `counters` record in the decision log (and one at exit), a STATUSTEXT summary.
The whole loop over an in-memory link, on a test clock that moves only while the link waits."""

import json
from pathlib import Path

from companion.daemon import run
from companion.daemon.config import load_config
from companion.protocol import Heartbeat, MavlinkCodec, StatusText
from companion.protocol import constants as C
from companion.protocol.memory import daemon_link_pair

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_status_summary_fits_a_statustext():
    counters = {"codec": {"received": 12000, "unknown": 34, "malformed": 30},
                "traffic": {"tracks": 5, "dropped": {"jump": 4, "stale": 2}},
                "session": {"handler_errors": 1, "decisions": 99}}
    assert run.status_summary(counters) == "DAA: rx 12034 drop 37 trk 5"
    huge = {"codec": {"received": 10**12, "unknown": 0, "malformed": 10**12}, "traffic": None, "session": {}}
    assert len(run.status_summary(huge)) <= 50


def test_the_decision_log_gets_counters_and_the_autopilot_a_summary(tmp_path, manual_clock):
    autopilot, link = daemon_link_pair(on_wait=manual_clock.advance)  # nothing else speaks: time just passes
    daemon = run.Daemon(load_config(CONFIGS / "vehicle_plane.toml"), link, tmp_path, quiet=True, clock=manual_clock,
                        wall_clock=manual_clock.wall)
    autopilot.send(Heartbeat(type=C.MAV_TYPE_FIXED_WING, autopilot=C.MAV_AUTOPILOT_ARDUPILOTMEGA))
    autopilot.send_bytes(b"not mavlink at all")
    autopilot.send_bytes(MavlinkCodec(1, 1).encode(Heartbeat())[:7])  # each send is one datagram: cut short
    assert daemon.run(duration_s=run.STATUS_PERIOD_S + 1.0) == 0  # simulated seconds
    texts = [i.record.text for i in autopilot.receive() if isinstance(i.record, StatusText)]
    records = [json.loads(line) for path in tmp_path.glob("daemon-*.jsonl") for line in path.read_text().splitlines()]
    counters = [r for r in records if r["event"] == "counters"]
    assert len(counters) >= 3  # periodic ones, and one at exit
    last = counters[-1]["codec"]
    assert (last["received"], last["garbage_runs"], last["garbage_bytes"], last["truncated"]) == (1, 1, 18, 1)
    assert counters[-1]["session"]["received"] == 1
    assert any(t.startswith("DAA: rx 1 drop 2 trk 0") for t in texts), texts

"""The daemon's counters: a periodic `counters` record in the decision log (and one at exit), a STATUSTEXT summary.
On 127.0.0.1, bounded by the daemon's --duration."""

import json
import socket
from pathlib import Path

from companion.daemon import run
from companion.daemon.config import load_config
from companion.protocol import Heartbeat, MavlinkCodec, StatusText
from companion.protocol import constants as C

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_status_summary_fits_a_statustext():
    counters = {"codec": {"received": 12000, "unknown": 34, "malformed": 30},
                "traffic": {"tracks": 5, "dropped": {"jump": 4, "stale": 2}},
                "session": {"handler_errors": 1, "decisions": 99}}
    assert run.status_summary(counters) == "DAA: rx 12034 drop 37 trk 5"
    huge = {"codec": {"received": 10**12, "unknown": 0, "malformed": 10**12}, "traffic": None, "session": {}}
    assert len(run.status_summary(huge)) <= 50


def test_the_decision_log_gets_counters_and_the_autopilot_a_summary(tmp_path, monkeypatch):
    monkeypatch.setattr(run, "COUNTERS_PERIOD_S", 0.2)
    monkeypatch.setattr(run, "STATUS_PERIOD_S", 0.3)
    daemon = run.Daemon(load_config(CONFIGS / "vehicle_plane.toml"), "udpin:127.0.0.1:0", tmp_path, quiet=True)
    autopilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    autopilot.bind(("127.0.0.1", 0))
    autopilot.settimeout(1.0)
    try:
        to = ("127.0.0.1", daemon.link.local_port)
        autopilot.sendto(MavlinkCodec(1, 1).encode(Heartbeat(type=C.MAV_TYPE_FIXED_WING, autopilot=C.MAV_AUTOPILOT_ARDUPILOTMEGA)),
                         to)
        autopilot.sendto(b"not mavlink at all", to)
        autopilot.sendto(MavlinkCodec(1, 1).encode(Heartbeat())[:7], to)
        assert daemon.run(duration_s=0.7) == 0
        codec, texts = MavlinkCodec(), []
        autopilot.setblocking(False)
        while True:
            try:
                data = autopilot.recv(65535)
            except BlockingIOError:
                break
            texts += [i.record.text for i in codec.feed(data, datagram=True) if isinstance(i.record, StatusText)]
    finally:
        autopilot.close()
    records = [json.loads(line) for path in tmp_path.glob("daemon-*.jsonl") for line in path.read_text().splitlines()]
    counters = [r for r in records if r["event"] == "counters"]
    assert len(counters) >= 3  # periodic ones, and one at exit
    last = counters[-1]["codec"]
    assert (last["received"], last["garbage_runs"], last["garbage_bytes"], last["truncated"]) == (1, 1, 18, 1)
    assert counters[-1]["session"]["received"] == 1
    assert any(t.startswith("DAA: rx 1 drop 2 trk 0") for t in texts), texts

"""Faults over the real loop: sim-bridge and `companion run` as processes on loopback (SitlRun), with the
link cut in the middle of an avoidance, and SIGTERM in the middle of one. Checked from the simulator's
side (the observer's heartbeats, the ground truth) and from the daemon's decision log and tlog."""

from __future__ import annotations

import json
import signal
import time

import pytest

from companion.protocol import ardupilot
from companion.protocol import constants as C

GUIDED = ardupilot.PLANE_MODES["GUIDED"]


def test_link_cut_mid_avoidance_no_commands_while_silent_then_the_avoidance_is_finished(
        runs, tmp_path, vehicle_config, set_modes, sent_by_daemon, decisions):
    config = vehicle_config(tmp_path / "vehicle.toml", link="heartbeat_timeout_s = 0.5")
    run = runs(relayed=True, speedup=10.0, daemon_config=config)
    run.start()
    run.wait(lambda: run.observer.mode == GUIDED, 60.0, "GUIDED")
    run.pump(0.2)
    run.relay.cut = True  # 1.5 s of wall time: 15 s of flight with no heartbeat either way
    run.daemon.wait_line("[autopilot_silent]", 10.0)
    run.pump(1.5)
    run.relay.cut = False
    restored_wall = time.time()
    run.daemon.wait_line("[autopilot_back]", 10.0)
    assert run.run_to_end()
    run.stop()
    assert run.daemon.proc.returncode == 0
    summary, _, _ = run.summary(True)
    assert not summary["los"] and summary["reached"]
    assert summary["modes"] == ["AUTO", "GUIDED", "AUTO"] and set_modes(run) == ["GUIDED", "AUTO"]
    events = decisions(run)
    silent = next(e for e in events if e.get("event") == "autopilot_silent")
    back = next(e for e in events if e.get("event") == "autopilot_back")
    assert silent["phase"] == "AVOID"
    commands = [m for m in sent_by_daemon(run, ["COMMAND_INT", "COMMAND_LONG", "MISSION_SET_CURRENT"])
                if getattr(m, "command", None) != C.MAV_CMD_SET_MESSAGE_INTERVAL]
    assert silent["wall_s"] < restored_wall < back["wall_s"]
    assert [m for m in commands if silent["wall_s"] <= m._timestamp <= restored_wall] == []
    assert [m for m in commands if m._timestamp > back["wall_s"]]  # and commanding again once back


@pytest.mark.parametrize("on_exit, mode", [("hold", "LOITER"), ("mission", "AUTO")])
def test_sigterm_mid_avoidance_hands_the_vehicle_back_and_ends_the_log_cleanly(runs, tmp_path, on_exit, mode,
                                                                              vehicle_config, set_modes, sent_by_daemon):
    config = vehicle_config(tmp_path / "vehicle.toml", guidance=f'on_exit = "{on_exit}"')
    run = runs(daemon_config=config)
    run.start()
    run.wait(lambda: run.observer.mode == GUIDED, 60.0, "GUIDED")
    run.pump(0.3)
    run.daemon.proc.send_signal(signal.SIGTERM)
    run.wait(lambda: not run.daemon.alive, 30.0, "the daemon to exit")
    assert run.daemon.proc.wait() == 0
    run.wait(lambda: ardupilot.mode_name("plane", run.observer.mode) == mode, 10.0,
             f"the simulator's heartbeat to show {mode}")  # the simulator's own heartbeat
    lines = [line for p in run.files(".jsonl") for line in p.read_text().splitlines()]
    last = json.loads(lines[-1])  # complete: the last line parses
    assert last["event"] == "summary" and last["guided_entries"] == 1
    exit_record = next(json.loads(line) for line in lines if '"event":"exit"' in line)
    assert exit_record | {"wall_s": 0} == {"event": "exit", "signal": "SIGTERM", "on_exit": on_exit,
                                            "handed_back": mode, "confirmed": True, "wall_s": 0}
    assert set_modes(run) == ["GUIDED", mode]
    if on_exit == "mission":
        assert [m.seq for m in sent_by_daemon(run, ["MISSION_SET_CURRENT"])] == [1]
    texts = [m.text for m in sent_by_daemon(run, ["STATUSTEXT"])]
    assert any(t.startswith("DAA: exiting") for t in texts)
    run.daemon._thread.join(1.0)
    assert any("[exit] SIGTERM" in line for line in run.daemon.lines)

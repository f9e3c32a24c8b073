"""The full loop over loopback UDP: sim-bridge and `companion run` as their own processes, driven by
`companion.sitl.bundled.SitlRun` (the machinery of `companion sitl`), checked from the simulator's
ground truth and from the daemon's tlog (read back with pymavlink, as mavlogdump.py does)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from companion.sitl.bundled import SitlRun
from companion.protocol import constants as C
from tests.integration.test_sim_bridge import free_udp_port

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
SPEEDUP = 40.0


def tlog_messages(path: Path, types: list[str]):
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    while True:
        msg = log.recv_match(type=types)
        if msg is None:
            return out
        out.append(msg)


def sent_by_daemon(run: SitlRun, types: list[str]):
    return [m for p in run.files(".tlog") for m in tlog_messages(p, types)
            if m.get_srcSystem() == 1 and m.get_srcComponent() == 191]


def set_modes(run: SitlRun):
    return [C.mode_name(run.scenario.ownship.vehicle, int(m.param2))
            for m in sent_by_daemon(run, ["COMMAND_LONG"]) if m.command == C.MAV_CMD_DO_SET_MODE]


def decisions(run: SitlRun):
    return [json.loads(line) for p in run.files(".jsonl") for line in p.read_text().splitlines()]


@pytest.fixture
def sitl(tmp_path):
    runs = []

    def make(name, cls=SitlRun, **kw):
        run = cls(CONFIGS / name, kw.pop("speedup", SPEEDUP), log_dir=tmp_path / "logs",
                  trace_dir=tmp_path / "trace", **kw)
        runs.append(run)
        return run

    yield make
    for run in runs:
        run.stop()
        run.cleanup()


@pytest.mark.parametrize("scenario, resolver", [("paper_case1_crossing.toml", "paper"),
                                                ("paper_case1_crossing.toml", "cone"),
                                                ("paper_case2_tailchase.toml", "cone")])
def test_paper_cases_avoided_back_in_auto_one_guided_entry(sitl, scenario, resolver):
    run = sitl(scenario, resolver=resolver)
    run.start()
    assert run.run_to_end()
    run.stop()
    summary, _, _ = run.summary(True)
    assert not summary["los"] and not summary["nmac"] and summary["reached"]
    assert summary["modes"] == ["AUTO", "GUIDED", "AUTO"] and summary["mode_changes"] == 2
    assert set_modes(run) == ["GUIDED", "AUTO"]  # one entry, one return: no flapping
    heading = [m for m in sent_by_daemon(run, ["COMMAND_INT"]) if m.command == C.MAV_CMD_GUIDED_CHANGE_HEADING]
    assert len(heading) >= 2 * summary["avoidance_s"]  # >= 2 Hz of simulated time while avoiding
    kinds = {m.get_type() for m in sent_by_daemon(run, ["STATUSTEXT", "COLLISION", "MISSION_SET_CURRENT", "HEARTBEAT"])}
    assert kinds == {"STATUSTEXT", "COLLISION", "MISSION_SET_CURRENT", "HEARTBEAT"}
    assert any(e.get("event") == "summary" for e in decisions(run))


def test_clear_scenario_never_leaves_auto(sitl):
    run = sitl("sitl_clear.toml")
    run.start()
    assert run.run_to_end()
    run.stop()
    summary, _, _ = run.summary(True)
    assert summary["modes"] == ["AUTO"] and summary["mode_changes"] == 0 and summary["reached"]
    assert set_modes(run) == []


def test_two_intruders_at_once(sitl):
    run = sitl("sitl_two_intruders.toml")
    run.start()
    assert run.run_to_end()
    run.stop()
    summary, trace, _ = run.summary(True)
    assert not summary["los"] and summary["reached"]
    assert summary["modes"] == ["AUTO", "GUIDED", "AUTO"]
    assert set_modes(run) == ["GUIDED", "AUTO"]  # both handled in one manoeuvre
    own, intruders = trace.own_nea_m, trace.intruder_nea_m
    for j in range(2):  # clear of each of them, not just of the nearer
        assert np.hypot(*(own[:, :2] - intruders[:, j, :2]).T).min() > 100.0
    avoiding = [e for e in decisions(run) if e.get("event") == "decision" and e.get("avoiding")]
    assert any(e["tracks"] == 2 for e in avoiding)  # with both weighed at once


def test_pilot_mode_change_during_avoidance_stands_down(sitl):
    run = sitl("paper_case1_crossing.toml", resolver="cone", speedup=20.0)
    run.start()
    guided = C.PLANE_MODES["GUIDED"]
    run.wait(lambda: run.observer.mode == guided, 20.0, "GUIDED")
    run.pump(0.1)
    run.observer.set_mode("LOITER")  # the pilot takes over
    run.wait(lambda: run.observer.mode == C.PLANE_MODES["LOITER"], 5.0, "LOITER")
    changed_wall = time.time()
    run.pump(1.5)  # 30 s of simulated time
    run.stop()
    events = decisions(run)
    stood = [e for e in events if e.get("event") == "phase" and e.get("phase") == "STOOD_DOWN"]
    assert stood and "LOITER" in stood[0]["text"]
    assert run.observer.mode == C.PLANE_MODES["LOITER"]
    assert set_modes(run) == ["GUIDED"]  # it never took the vehicle back
    late = [m for m in sent_by_daemon(run, ["COMMAND_INT"]) if m._timestamp > changed_wall + 0.3]
    assert late == []  # no more steering after standing down
    texts = [m.text for m in sent_by_daemon(run, ["STATUSTEXT"])]
    assert any("standing down" in t for t in texts)


def test_daemon_rides_out_a_simulator_restart(sitl):
    run = sitl("paper_case1_crossing.toml", resolver="cone", sim_port=free_udp_port())
    run.start()
    run.pump(0.5)
    run.sim.stop()  # the autopilot goes away mid-flight ...
    run.pump(4.0)  # longer than the heartbeat timeout; our observer drains what the old simulator sent
    run.observer.started_boot_s = run.observer.complete_boot_s = None
    run.observer.mode = None
    run.observer.acks.clear()
    run.start_sim()  # ... and comes back on the same port, held at t = 0
    run.daemon.wait_line("[autopilot_back]", 10.0)
    run.wait(lambda: sum("[mission]" in line for line in run.daemon.lines) >= 2, 15.0, "a second mission download")
    run.wait(lambda: run.observer.mode is not None, 10.0, "a heartbeat")
    while run.observer.started_boot_s is None:
        run.observer.command(C.MAV_CMD_MISSION_START)
        run.pump(0.3)
    assert run.run_to_end()
    run.stop()
    assert run.daemon.proc.returncode == 0
    summary, _, _ = run.summary(True)
    assert not summary["los"] and summary["reached"] and summary["modes"] == ["AUTO", "GUIDED", "AUTO"]
    events = {e.get("event") for e in decisions(run)}
    assert {"autopilot_silent", "autopilot_back", "autopilot_rebooted"} <= events

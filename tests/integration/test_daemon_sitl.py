"""The full loop over loopback UDP: sim-bridge and `companion run` as their own processes, driven by
`companion.sitl.bundled.SitlRun` (the machinery of `companion sitl`; the `sitl` fixture), checked from the simulator's
ground truth and from the daemon's tlog (read back with pymavlink, as mavlogdump.py does)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from companion.protocol import ardupilot
from companion.protocol import constants as C


@pytest.mark.parametrize("scenario, resolver", [("paper_case1_crossing.toml", "paper"),
                                                ("paper_case1_crossing.toml", "cone"),
                                                ("paper_case2_tailchase.toml", "cone")])
@pytest.mark.slow
def test_paper_cases_avoided_back_in_auto_one_guided_entry(sitl, scenario, resolver, set_modes, sent_by_daemon,
                                                            decisions):
    # x10, not x40: the command rate and the single mode change asked for are in simulated time, so at x40 a
    # loaded 2-core machine starved the daemon into late commands and a repeated DO_SET_MODE
    run = sitl(scenario, resolver=resolver, speedup=10.0)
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


def test_clear_scenario_never_leaves_auto(sitl, set_modes):
    run = sitl("sitl_clear.toml")
    run.start()
    assert run.run_to_end()
    run.stop()
    summary, _, _ = run.summary(True)
    assert summary["modes"] == ["AUTO"] and summary["mode_changes"] == 0 and summary["reached"]
    assert set_modes(run) == []


@pytest.mark.slow
def test_two_intruders_at_once(sitl, set_modes, decisions):
    run = sitl("sitl_two_intruders.toml", speedup=10.0)  # x40 overran run_to_end's wall deadline on a loaded machine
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


def test_pilot_mode_change_during_avoidance_stands_down(sitl, set_modes, sent_by_daemon, decisions):
    run = sitl("paper_case1_crossing.toml", resolver="cone", speedup=20.0)
    run.start()
    guided = ardupilot.PLANE_MODES["GUIDED"]
    run.wait(lambda: run.observer.mode == guided, 20.0, "GUIDED")
    run.pump(0.1)
    run.observer.set_mode("LOITER")  # the pilot takes over
    run.wait(lambda: run.observer.mode == ardupilot.PLANE_MODES["LOITER"], 5.0, "LOITER")
    changed_wall = time.time()
    run.pump(1.5)  # 30 s of simulated time
    run.stop()
    events = decisions(run)
    stood = [e for e in events if e.get("event") == "phase" and e.get("phase") == "STOOD_DOWN"]
    assert stood and "LOITER" in stood[0]["text"]
    assert run.observer.mode == ardupilot.PLANE_MODES["LOITER"]
    assert set_modes(run) == ["GUIDED"]  # it never took the vehicle back
    late = [m for m in sent_by_daemon(run, ["COMMAND_INT"]) if m._timestamp > changed_wall + 0.3]
    assert late == []  # no more steering after standing down
    texts = [m.text for m in sent_by_daemon(run, ["STATUSTEXT"])]
    assert any("standing down" in t for t in texts)


@pytest.mark.slow
def test_daemon_rides_out_a_simulator_restart(sitl, decisions):
    # x20: at x40 a loaded machine overran run_to_end's wall deadline; the simulator's port is the one it picked
    # at its first start
    run = sitl("paper_case1_crossing.toml", resolver="cone", speedup=20.0)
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


@pytest.mark.parametrize("autopilot, modes", [("ardupilot", ["AUTO", "GUIDED", "AUTO"]),
                                              ("px4", ["MISSION", "OFFBOARD", "MISSION"])])
@pytest.mark.slow
def test_a_late_intruder_is_avoided_by_climbing_too_and_the_route_s_altitude_is_flown_again(sitl, autopilot, modes,
                                                                                            decisions):
    """configs/sitl_late_headon.toml: a 50 m/s head-on first seen 14 s from its zone. The daemon turns and
    climbs (the resolver's vertical resolution, towards the 120 m ceiling), in one GUIDED/OFFBOARD entry, and
    the mission brings the copter back down to its 50 m."""
    run = sitl("sitl_late_headon.toml", speedup=10.0, autopilot=autopilot)
    run.start()
    assert run.run_to_end()
    run.stop()
    summary, trace, _ = run.summary(True)
    assert not summary["los"] and not summary["nmac"] and summary["reached"]
    assert summary["modes"] == modes and summary["mode_changes"] == 2
    resolved = [e["resolution_alt_m"] for e in decisions(run) if e.get("event") == "decision" and e.get("avoiding")]
    assert resolved and set(resolved) == {120.0}  # chosen once, kept for the conflict
    alt = trace.own_nea_m[:, 2]
    assert alt.max() > 50.0 + 20.0 and summary["alt_deviation_m"] > 20.0  # it did climb
    assert abs(alt[-1] - 50.0) < 5.0  # and is back at the route's altitude

"""The PX4 loop over loopback UDP: `sim-bridge --autopilot px4` and `companion run --autopilot px4` (MAVSDK,
offboard) as their own processes, driven by SitlRun as `companion sitl --autopilot px4` does, and checked from
the simulator's ground truth, the observer's view of the modes and the daemon's decision log.

x10 is the fastest the PX4 path is run at: MAVSDK's round trips are wall time, and the simulated PX4 leaves
OFFBOARD after COM_OF_LOSS_T (1 s) of simulated time without a setpoint."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from companion.protocol import ParamSet, px4
from companion.protocol import constants as C
from companion.sitl.bundled import SitlRun

pytest.importorskip("mavsdk.asyncio")

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
SPEEDUP = 10.0


@pytest.fixture
def phases(decisions):
    """``phases(run)``: the guidance phases of the daemon's decision log, in order."""
    return lambda run: [e["phase"] for e in decisions(run) if e.get("event") == "phase"]


@pytest.fixture
def px4_sitl(sitl):
    return lambda name, **kw: sitl(name, speedup=SPEEDUP, autopilot="px4", **kw)


@pytest.mark.parametrize("scenario, resolver", [("paper_case1_crossing.toml", "paper"),
                                                ("sitl_two_intruders.toml", "cone"),
                                                ("sitl_copter_crossing.toml", "cone")])
@pytest.mark.slow
def test_px4_avoids_in_offboard_and_resumes_the_mission(px4_sitl, scenario, resolver, phases, decisions):
    run = px4_sitl(scenario, resolver=resolver)
    run.start()
    assert run.run_to_end()
    run.stop()
    summary, _, _ = run.summary(True)
    assert not summary["los"] and not summary["nmac"] and summary["reached"]
    assert summary["modes"] == ["MISSION", "OFFBOARD", "MISSION"]  # one entry, one return: no flapping
    assert summary["avoidance_s"] > 5.0
    assert phases(run) == ["AVOID", "REJOIN", "MONITOR"]
    final = [e for e in decisions(run) if e.get("event") == "summary"][-1]
    assert (final["guided_entries"], final["auto_returns"]) == (1, 1)
    assert not final["link"]["send_errors"]


def test_px4_daemon_frozen_in_offboard_is_held_by_px4_then_takes_the_vehicle_up_again_and_finishes(px4_sitl, phases,
                                                                                                  decisions):
    """Beside real PX4 a daemon frozen for 5 s in OFFBOARD came back to a vehicle that PX4 had put back in
    OFFBOARD by itself (the setpoints resumed), stood down, and left it flying a stale course. The simulated PX4
    returns to OFFBOARD when setpoints come back, as real PX4 does; the daemon must steer or hand back."""
    run = px4_sitl("sitl_copter_crossing.toml")
    run.start()
    run.wait(lambda: run.observer.mode_name(run.observer.mode) == "OFFBOARD", 30.0, "the daemon to take OFFBOARD")
    os.killpg(run.daemon.proc.pid, signal.SIGSTOP)  # nothing of the daemon runs, its MAVSDK thread included
    try:
        run.wait(lambda: run.observer.mode_name(run.observer.mode) == "HOLD", 10.0, "PX4's offboard failsafe")
        run.pump(0.8)  # frozen for about 9 s of simulated time (5 s beside real PX4), beyond the stall limit
    finally:
        os.killpg(run.daemon.proc.pid, signal.SIGCONT)
    assert run.run_to_end()
    run.stop()
    summary, _, _ = run.summary(True)
    assert summary["reached"] and not summary["los"] and not summary["nmac"]
    assert summary["modes"][:3] == ["MISSION", "OFFBOARD", "HOLD"] and summary["modes"][-1] == "MISSION"
    texts = [e.get("text", "") for e in decisions(run) if e.get("event") == "phase"]
    assert any("HOLD after our silence" in t for t in texts)
    assert phases(run)[-1] == "MONITOR"  # watching the mission again, not stood down beside a stale setpoint


def test_px4_sigterm_in_offboard_hands_the_vehicle_to_hold_and_exits_0(px4_sitl, tmp_path, vehicle_config, decisions):
    run = px4_sitl("paper_case1_crossing.toml", resolver="cone",
                   daemon_config=vehicle_config(tmp_path / "vehicle.toml", link='autopilot = "px4"'))
    run.start()
    run.wait(lambda: run.observer.mode_name(run.observer.mode) == "OFFBOARD", 30.0, "the daemon to take OFFBOARD")
    run.daemon.proc.send_signal(signal.SIGTERM)
    run.wait(lambda: not run.daemon.alive, 15.0, "the daemon to exit")
    assert run.daemon.proc.wait() == 0
    run.wait(lambda: run.observer.mode_name(run.observer.mode) == "HOLD", 10.0,
             "the simulator's heartbeat to show HOLD")  # on_exit "hold", as PX4's own Hold mode
    exit_record = next(e for e in decisions(run) if e.get("event") == "exit")
    assert (exit_record["handed_back"], exit_record["confirmed"]) == ("HOLD", True)


def test_px4_link_cut_in_offboard_is_px4s_offboard_loss_and_the_daemon_takes_the_vehicle_up_once_back(
        runs, tmp_path, vehicle_config, decisions):
    config = vehicle_config(tmp_path / "vehicle.toml", link='autopilot = "px4"\nheartbeat_timeout_s = 0.5')
    run = runs(relayed=True, speedup=SPEEDUP, autopilot="px4", daemon_config=config)
    run.start()
    run.wait(lambda: run.observer.mode_name(run.observer.mode) == "OFFBOARD", 30.0, "the daemon to take OFFBOARD")
    run.relay.cut = True  # both ways: the setpoints stop reaching PX4, its heartbeats stop reaching the daemon
    run.daemon.wait_line("[autopilot_silent]", 5.0)
    run.wait(lambda: run.observer.mode_name(run.observer.mode) == "HOLD", 5.0, "PX4's offboard failsafe")
    run.relay.cut = False
    run.daemon.wait_line("[autopilot_back]", 5.0)
    run.daemon.wait_line("HOLD after our silence", 5.0)  # PX4's failsafe, not a pilot's Hold: ours to resolve
    run.wait(lambda: run.observer.mode_name(run.observer.mode) in ("OFFBOARD", "MISSION"), 10.0,
             "the daemon to steer again or hand back to the mission")
    run.stop()
    seen = [e["phase"] for e in decisions(run) if e.get("event") == "phase"]
    assert seen[:2] == ["AVOID", "STOOD_DOWN"] and seen[2] in ("AVOID", "REJOIN")


class AvoidingPx4(SitlRun):
    """A PX4 whose own traffic avoidance would take the vehicle (NAV_TRAFF_AVOID = 2, Return), set by a ground
    station before the daemon starts."""

    def start_daemon(self):
        for _ in range(3):
            self.observer.send(ParamSet(target_system=1, target_component=1, param_id="NAV_TRAFF_AVOID", param_value=px4.int_to_bytewise(2), param_type=C.MAV_PARAM_TYPE_INT32))
            self.pump(0.1)
        super().start_daemon()


def test_px4_with_its_own_traffic_avoidance_taking_the_vehicle_the_daemon_warns(tmp_path):
    run = AvoidingPx4(CONFIGS / "sitl_copter_crossing.toml", SPEEDUP, log_dir=tmp_path / "logs", autopilot="px4")
    try:
        run.start_sim()
        run.start_daemon()  # read through MAVSDK's param plugin
        line = run.daemon.wait_line("[onboard_avoidance]", 20.0)
    finally:
        run.stop()
        run.cleanup()
    assert "NAV_TRAFF_AVOID=2" in line and "overrides OFFBOARD" in line

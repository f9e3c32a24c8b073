"""Scenarios flown beside a real ArduPilot SITL binary (`companion sitl --ardupilot`) or a real PX4 SITL binary
(`companion sitl --px4`, SIH), checked from the autopilot's own GLOBAL_POSITION_INT and the intruders' scenario
positions.

The flying tests need a binary: ARDUPILOT_SITL (arducopter or arduplane; the vehicle is read from the
name), or ARDUPILOT_SITL_COPTER / ARDUPILOT_SITL_PLANE; PX4_SITL (build/px4_sitl_default/bin/px4, its ROMFS
beside it). ARDUPILOT_SITL_SPEEDUP and PX4_SITL_SPEEDUP set the speed-up (default 5). Without them they are
skipped. The few tests at the end need no binary."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.config.scenario import load_scenario
from companion.core import frames
from companion.protocol import constants as C
from companion.sitl.plans import adsb_report, build_mission
from companion.sitl.real import RealSitlRun
from companion.sitl.real_px4 import Px4SitlRun

#: Every test here flies beside a real ArduPilot or PX4 SITL build (skipped without one).
pytestmark = [pytest.mark.real_sitl, pytest.mark.slow]

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
SPEEDUP = float(os.environ.get("ARDUPILOT_SITL_SPEEDUP", "5"))
PX4_SITL = os.environ.get("PX4_SITL")
PX4_SPEEDUP = float(os.environ.get("PX4_SITL_SPEEDUP", "5"))
needs_px4 = pytest.mark.skipif(not PX4_SITL, reason="no PX4 SITL binary: set PX4_SITL to build/px4_sitl_default/bin/px4 "
                                                    "to fly beside it (SIH; docs/real_sitl.md)")


def _binary(vehicle: str) -> str | None:
    path = os.environ.get(f"ARDUPILOT_SITL_{vehicle.upper()}")
    if path:
        return path
    path = os.environ.get("ARDUPILOT_SITL")
    if path and vehicle in Path(path).name:
        return path
    return None


def needs(vehicle: str):
    return pytest.mark.skipif(_binary(vehicle) is None,
                              reason=f"no ArduPilot SITL {vehicle} binary: set ARDUPILOT_SITL_{vehicle.upper()} "
                                     f"(or ARDUPILOT_SITL to an ardu{vehicle}) to run it (docs/real_sitl.md)")


#: scenario, vehicle, conflicts it has (each: one GUIDED entry, one return to AUTO)
CASES = [
    ("sitl_copter_crossing.toml", "copter", 1),
    ("paper_case1_crossing.toml", "plane", 1),
    ("default_mission.toml", "plane", 2),
    ("sitl_two_intruders.toml", "plane", 1),
]


@pytest.mark.parametrize("scenario, vehicle, conflicts",
                         [pytest.param(*case, marks=needs(case[1]), id=case[0].removesuffix(".toml")) for case in CASES])
def test_scenario_beside_real_ardupilot(tmp_path, scenario, vehicle, conflicts):
    run = _fly(RealSitlRun(CONFIGS / scenario, Path(_binary(vehicle)), SPEEDUP, log_dir=tmp_path / "logs"))
    _assert_avoided(run, tmp_path, conflicts)
    run.cleanup()


@needs("copter")
def test_a_vertical_resolution_beside_real_arducopter(tmp_path):
    """configs/sitl_late_headon.toml: the late head-on avoided by turning and climbing (4.6.2: up 47 m, 84.8 m)."""
    run = _fly(RealSitlRun(CONFIGS / "sitl_late_headon.toml", Path(_binary("copter")), SPEEDUP, log_dir=tmp_path / "logs"))
    s = _assert_avoided(run, tmp_path, 1)
    assert s["alt_deviation_m"] > 20.0, s
    run.cleanup()


def _fly(run: RealSitlRun, during=None) -> RealSitlRun:
    try:
        run.start()
        run.run_to_end(during)
    finally:
        run.stop()
    return run


def _assert_avoided(run: RealSitlRun, tmp_path, conflicts: int) -> dict:
    """Traffic seen, no LoS or NMAC, one entry into the daemon's GUIDED and one return to AUTO (their names on
    this autopilot) per conflict, by the heartbeats and by the daemon's own counts, the final waypoint reached."""
    s = run.summary(tmp_path / "trace").summary
    daemon = s["daemon"]
    report = f"{s['modes']} {daemon} min sep {s['min_separation_m']}"
    guided, auto = (run.gcs.mode_name(run.gcs.daa_modes[m]) for m in ("GUIDED", "AUTO"))
    assert s["adsb_sent"] > 0
    assert daemon["max_tracks"] > 0 or daemon["traffic_accepted"] > 0, f"the daemon saw no traffic: {report}"
    assert not s["los"] and not s["nmac"], report
    assert s["modes"] == [auto] + [guided, auto] * conflicts, report
    assert daemon["guided_entries"] == conflicts and daemon["auto_returns"] == conflicts, report
    assert s["reached"], report
    return s


# --- beside PX4 SITL (SIH quadrotor) ---------------------------------------------------------------

#: scenario, conflicts it has (each: one OFFBOARD entry, one return to MISSION)
PX4_CASES = [("sitl_copter_crossing.toml", 1), ("sim_copter_crossing.toml", 1), ("sitl_clear.toml", 0)]


def _px4_run(tmp_path, scenario: str, during=None) -> Px4SitlRun:
    return _fly(Px4SitlRun(CONFIGS / scenario, Path(PX4_SITL), PX4_SPEEDUP, log_dir=tmp_path / "logs"), during)


def _followed_upload(run: Px4SitlRun) -> bool:
    """The daemon started before the mission was uploaded, and followed it when its poll read it."""
    return any("[mission_changed]" in line for line in run.daemon.lines)


@needs_px4
@pytest.mark.parametrize("scenario, conflicts", PX4_CASES, ids=[c[0].removesuffix(".toml") for c in PX4_CASES])
def test_scenario_beside_real_px4(tmp_path, scenario, conflicts):
    run = _px4_run(tmp_path, scenario)
    assert _followed_upload(run), run.daemon.lines[-10:]
    _assert_avoided(run, tmp_path, conflicts)
    run.cleanup()


class _Freeze:
    """Once the vehicle is in OFFBOARD: SIGSTOP the daemon's process group for ``hold_s`` of PX4's time, then
    SIGCONT (the daemon frozen in the middle of its avoidance, PX4 left with no setpoints)."""

    def __init__(self, hold_s: float = 5.0):
        self.hold_s = hold_s
        self.stopped_boot_s: float | None = None
        self.resumed_boot_s: float | None = None

    def __call__(self, run: Px4SitlRun) -> bool:
        gcs, pgid = run.gcs, run.daemon.proc.pid  # the daemon leads its own session
        if self.stopped_boot_s is None and gcs.mode == gcs.daa_modes["GUIDED"]:
            os.killpg(pgid, signal.SIGSTOP)
            self.stopped_boot_s = gcs.boot_s
        elif self.resumed_boot_s is None and self.stopped_boot_s is not None \
                and gcs.boot_s - self.stopped_boot_s >= self.hold_s:
            os.killpg(pgid, signal.SIGCONT)
            self.resumed_boot_s = gcs.boot_s
        return False


@needs_px4
def test_frozen_daemon_in_offboard_beside_real_px4(tmp_path):
    """PX4 SITL's COM_OF_LOSS_T is 1 s times the speed factor (rcS): at x2 or less a 5 s freeze outlasts it, and
    PX4's offboard-loss failsafe (COM_OBL_RC_ACT = 5, Hold) holds the vehicle while the daemon is frozen."""
    freeze = _Freeze(5.0)
    run = Px4SitlRun(CONFIGS / "sitl_copter_crossing.toml", Path(PX4_SITL), min(PX4_SPEEDUP, 2.0),
                     log_dir=tmp_path / "logs")
    try:
        _fly(run, freeze)
    finally:
        if freeze.stopped_boot_s is not None and freeze.resumed_boot_s is None:
            os.killpg(run.daemon.proc.pid, signal.SIGCONT)
    s = run.summary(tmp_path / "trace").summary
    report = f"{s['modes']} {s['daemon']} min sep {s['min_separation_m']}"
    assert freeze.stopped_boot_s is not None and freeze.resumed_boot_s is not None, report
    assert s["reached"] and not s["los"] and not s["nmac"], report
    assert s["final_mode"] == "MISSION", report
    assert "HOLD" in s["modes"], f"PX4's offboard-loss failsafe never held the vehicle: {report}"
    phases = [r for r in run.decision_records() if r.get("event") == "phase"]
    report += f" phases after the freeze: {[(r['t_s'], r['text']) for r in phases if r['t_s'] >= freeze.stopped_boot_s]}"
    texts = [r.get("text") or "" for r in phases]
    steered_again = any(r["phase"] in ("AVOID", "REJOIN") and r["t_s"] > freeze.resumed_boot_s for r in phases)
    assert any("after our silence" in t for t in texts) or steered_again, report
    run.cleanup()


@needs_px4
def test_sigterm_in_offboard_beside_real_px4_holds(tmp_path):
    """SIGTERM while the daemon steers: it exits 0 and PX4 is left in Hold, holding its altitude."""

    def terminate(run: Px4SitlRun) -> bool:
        if run.gcs.mode == run.gcs.daa_modes["GUIDED"]:
            run.daemon.proc.send_signal(signal.SIGTERM)
            return True
        return False

    run = Px4SitlRun(CONFIGS / "sitl_copter_crossing.toml", Path(PX4_SITL), PX4_SPEEDUP, log_dir=tmp_path / "logs")
    try:
        run.start()
        run.run_to_end(terminate)
        run.wait(lambda: not run.daemon.alive, 30.0, "the daemon's exit after SIGTERM")
        status = run.daemon.proc.wait(1)
        since = run.gcs.boot_s
        run.wait(lambda: run.gcs.boot_s - since >= 20.0, run._wall(20.0), "20 s of PX4 time after the exit")
        after = [p for p in run.gcs.positions if p[0] >= since]
        modes_after = {run.gcs.mode_name(m) for t, m in run.gcs.modes if t >= since} | {run.gcs.mode_name(run.gcs.mode)}
    finally:
        run.stop()
    alt = np.array([p[3] for p in after])
    assert status == 0, run.daemon.lines[-10:]
    assert run.gcs.mode_name(run.gcs.mode) == "HOLD", modes_after
    assert alt.max() - alt.min() < 5.0, (alt.min(), alt.max())
    run.cleanup()


# --- no binary needed ------------------------------------------------------------------------------


def test_px4_refuses_a_plane_scenario(tmp_path):
    fake = tmp_path / "bin" / "px4"
    fake.parent.mkdir()
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    (tmp_path / "etc").mkdir()
    out = subprocess.run([sys.executable, "-m", "companion.cli", "sitl", str(CONFIGS / "paper_case1_crossing.toml"),
                          "--px4", str(fake)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "flies a plane" in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_px4_mission_has_no_home_item():
    s = load_scenario(CONFIGS / "sitl_copter_crossing.toml")
    plan = build_mission(s, home_item=False)
    assert [i.seq for i in plan.items] == list(range(len(plan.items)))
    assert plan.items[0].command == C.MAV_CMD_NAV_TAKEOFF
    assert (plan.items[0].x, plan.items[0].y) == (s.origin.lat_deg, s.origin.lon_deg)
    assert (plan.run_in_seq, plan.start_seq, plan.last_seq) == (1, 2, 3)


def test_missing_binary_is_one_line_and_status_2(tmp_path):
    out = subprocess.run([sys.executable, "-m", "companion.cli", "sitl", str(CONFIGS / "sitl_copter_crossing.toml"),
                          "--ardupilot", str(tmp_path / "arducopter")], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [f"companion: sitl: --ardupilot {tmp_path / 'arducopter'}: no such file"]


@pytest.mark.parametrize("scenario", ["sitl_copter_crossing.toml", "default_mission.toml"])
def test_mission_runs_in_on_the_first_leg(scenario):
    s = load_scenario(CONFIGS / scenario)
    plan = build_mission(s)
    origin = frames.Origin.from_degrees(s.origin.lat_deg, s.origin.lon_deg, s.origin.alt_m)
    items = plan.items
    assert [i.seq for i in items] == list(range(len(items)))
    assert items[1].command == C.MAV_CMD_NAV_TAKEOFF and items[1].z == s.ownship.alt_m
    local = [frames.geodetic_to_local(math.radians(i.x), math.radians(i.y), i.z + s.origin.alt_m, origin)
             for i in items]
    start = np.array([s.ownship.north_m, s.ownship.east_m])
    first = np.array([s.ownship.waypoints[0].north_m, s.ownship.waypoints[0].east_m])
    u = (first - start) / np.linalg.norm(first - start)
    run_in = local[plan.run_in_seq][:2]
    assert np.allclose(local[plan.start_seq][:2], start, atol=0.05)
    assert np.allclose(local[plan.last_seq][:2], [s.ownship.waypoints[-1].north_m, s.ownship.waypoints[-1].east_m],
                       atol=0.05)
    behind = start - run_in
    assert np.dot(behind, u) > 150.0 and abs(behind[0] * u[1] - behind[1] * u[0]) < 0.05  # on the leg's line


def test_adsb_report_is_the_scenario_track():
    s = load_scenario(CONFIGS / "sitl_copter_crossing.toml")
    origin = frames.Origin.from_degrees(s.origin.lat_deg, s.origin.lon_deg, s.origin.alt_m)
    r = adsb_report(s, 0, 10.0, origin)
    north, east, alt = frames.geodetic_to_local(math.radians(r.lat_deg), math.radians(r.lon_deg), r.altitude_m, origin)
    assert (north, east, alt) == pytest.approx((450.0, 675.0 - 150.0, 50.0), abs=0.01)
    assert r.heading_deg == pytest.approx(270.0) and r.horizontal_velocity_m_s == pytest.approx(15.0)
    assert r.altitude_type == C.ADSB_ALTITUDE_TYPE_GEOMETRIC
    assert r.flags & C.ADSB_FLAGS_VALID_COORDS and r.flags & C.ADSB_FLAGS_VALID_ALTITUDE

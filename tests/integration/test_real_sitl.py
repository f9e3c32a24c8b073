"""Scenarios flown beside a real ArduPilot SITL binary (`companion sitl --ardupilot`), checked from the
autopilot's own GLOBAL_POSITION_INT and the intruders' scenario positions.

The flying tests need a binary: ARDUPILOT_SITL (arducopter or arduplane; the vehicle is read from the
name), or ARDUPILOT_SITL_COPTER / ARDUPILOT_SITL_PLANE. ARDUPILOT_SITL_SPEEDUP sets the speed-up
(default 5). Without them they are skipped. The few tests at the end need no binary."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.core import frames
from companion.daemon.sitl_real import RealSitlRun, adsb_report, build_mission
from companion.protocol import constants as C
from companion.scenario import load_scenario

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
SPEEDUP = float(os.environ.get("ARDUPILOT_SITL_SPEEDUP", "5"))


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
    run = RealSitlRun(CONFIGS / scenario, Path(_binary(vehicle)), SPEEDUP, log_dir=tmp_path / "logs")
    try:
        run.start()
        run.run_to_end()
    finally:
        run.stop()
    s = run.summary(tmp_path / "trace").summary
    daemon = s["daemon"]
    report = f"{s['modes']} {daemon} min sep {s['min_separation_m']}"
    assert s["adsb_sent"] > 0
    assert daemon["max_tracks"] > 0 or daemon["traffic_accepted"] > 0, f"the daemon saw no traffic: {report}"
    assert not s["los"] and not s["nmac"], report
    assert s["modes"] == ["AUTO"] + ["GUIDED", "AUTO"] * conflicts, report
    assert daemon["guided_entries"] == conflicts and daemon["auto_returns"] == conflicts, report
    assert s["reached"], report
    run.cleanup()


# --- no binary needed ------------------------------------------------------------------------------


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

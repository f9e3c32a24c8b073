"""The pure pieces of the SITL harness (companion/sitl): the mission and parameter builders, the ADS-B reports, the
scenario clock and the truth of a run beside a real SITL, the summary lines and outputs, the command line's refusals.
No sockets, no processes: a run beside a real binary is fed by a stand-in ground station."""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from companion.config.scenario import load_scenario
from companion.core import frames
from companion.protocol import MissionAck, MissionCount, MissionItemInt, ParamRequestRead, autopilots
from companion.protocol import constants as C
from companion.sitl import harness, truth
from companion.sitl.cli import add_sitl_parser, check_binary, cmd_sitl_real
from companion.sitl.outputs import format_daemon_line, format_summary, write_outputs
from companion.sitl.plans import (
    RUN_IN_COPTER_M,
    RUN_IN_PLANE_M,
    adsb_report,
    build_mission,
    defaults_text,
    leg_unit,
    parameter_plan,
    px4_parameter_plan,
)
from companion.sitl.processes import SitlError, interrupt, python_module
from companion.sitl.real import RealSitlRun, find_defaults
from companion.sitl.real_px4 import Px4SitlRun, px4_romfs

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
COPTER = CONFIGS / "sitl_copter_crossing.toml"
PLANE = CONFIGS / "paper_case1_crossing.toml"


def _origin(s):
    return frames.Origin.from_degrees(s.origin.lat_deg, s.origin.lon_deg, s.origin.alt_m)


def _local(item: MissionItemInt, s) -> np.ndarray:
    return truth.to_local(item.x, item.y, item.z + s.origin.alt_m, _origin(s))


# --- plans: the mission, the parameters, the traffic ------------------------------------------------------------


def test_copter_mission_home_takeoff_run_in_start_waypoints():
    s = load_scenario(COPTER)
    plan = build_mission(s)
    items = plan.items
    assert [i.seq for i in items] == list(range(len(items)))
    assert items[0].frame == C.MAV_FRAME_GLOBAL_INT and (items[0].x, items[0].y) == (s.origin.lat_deg, s.origin.lon_deg)
    assert items[1].command == C.MAV_CMD_NAV_TAKEOFF and items[1].z == s.ownship.alt_m and items[1].param1 == 0.0
    assert (plan.run_in_seq, plan.start_seq, plan.last_seq) == (2, 3, 4)
    assert all(i.command == C.MAV_CMD_NAV_WAYPOINT and i.param4 == 0.0 for i in items[2:])
    assert _local(items[plan.run_in_seq], s)[:2] == pytest.approx([-RUN_IN_COPTER_M, 0.0], abs=0.05)
    assert _local(items[plan.last_seq], s)[:2] == pytest.approx([900.0, 0.0], abs=0.05)
    assert plan.home_heading_deg == pytest.approx(0.0)  # the first leg's course: north
    assert plan.run_in_path_m == pytest.approx(2 * RUN_IN_COPTER_M)


def test_px4_numbering_has_no_home_item_and_the_vehicles_own_yaw():
    s = load_scenario(COPTER)
    plan = build_mission(s, home_item=False)
    assert plan.items[0].command == C.MAV_CMD_NAV_TAKEOFF
    assert (plan.items[0].x, plan.items[0].y) == (s.origin.lat_deg, s.origin.lon_deg)  # take off at home
    assert (plan.run_in_seq, plan.start_seq, plan.last_seq) == (1, 2, 3)
    assert all(math.isnan(i.param4) for i in plan.items)


def test_plane_takes_off_away_from_the_leg_and_turns_onto_it():
    s = load_scenario(PLANE)
    plan = build_mission(s)
    u = leg_unit(s)
    leg_deg = math.degrees(math.atan2(u[1], u[0])) % 360.0
    assert plan.home_heading_deg == pytest.approx((leg_deg + 180.0) % 360.0)
    assert plan.items[1].param1 == pytest.approx(15.0)  # the take-off pitch
    start = np.array([s.ownship.north_m, s.ownship.east_m])
    turn, behind = (_local(plan.items[k], s)[:2] for k in (2, plan.run_in_seq))
    assert behind == pytest.approx(start - u * RUN_IN_PLANE_M, abs=0.05)
    side = turn - start
    assert abs(u[0] * side[1] - u[1] * side[0]) == pytest.approx(200.0, abs=0.05)  # offset to one side


def test_a_first_waypoint_at_the_start_has_no_leg():
    s = load_scenario(COPTER)
    own = s.ownship
    at_start = replace(own.waypoints[0], north_m=own.north_m, east_m=own.east_m)
    with pytest.raises(SitlError, match="no first-leg direction"):
        build_mission(replace(s, ownship=replace(own, waypoints=(at_start,))))


def test_adsb_report_is_the_scenario_track():
    s = load_scenario(COPTER)
    origin = _origin(s)
    r = adsb_report(s, 0, 10.0, origin)
    local = truth.to_local(r.lat_deg, r.lon_deg, r.altitude_m, origin)
    assert tuple(local) == pytest.approx((450.0, 675.0 - 150.0, 50.0), abs=0.01)
    assert r.heading_deg == pytest.approx(270.0) and r.horizontal_velocity_m_s == pytest.approx(15.0)
    assert r.vertical_velocity_m_s == pytest.approx(0.0, abs=1e-9)
    assert r.icao_address == 0xC0FFEE and r.callsign == "CROSS1" and r.squawk == 1200
    assert r.altitude_type == C.ADSB_ALTITUDE_TYPE_GEOMETRIC
    for flag in (C.ADSB_FLAGS_VALID_COORDS, C.ADSB_FLAGS_VALID_ALTITUDE, C.ADSB_FLAGS_VALID_HEADING,
                 C.ADSB_FLAGS_VALID_VELOCITY, C.ADSB_FLAGS_VALID_CALLSIGN):
        assert r.flags & flag


def test_copter_parameters_and_their_defaults_file():
    s = load_scenario(COPTER)
    plan = parameter_plan(s)
    by_what = {p.what: p for p in plan}
    assert by_what["waypoint speed"].names == ("WPNAV_SPEED", "WP_SPD")
    assert by_what["waypoint speed"].values == (1000.0, 10.0)  # cm/s, m/s
    assert by_what["ArduPilot's own avoidance"].values == (0,) and not by_what["ArduPilot's own avoidance"].required
    assert parameter_plan(s, ardupilot_avoidance=True)[1].values == (1,)
    text = defaults_text(plan)
    lines = text.splitlines()
    assert text.endswith("\n") and lines[0] == "# written by companion sitl --ardupilot (companion/sitl/real.py)"
    assert lines[1:] == ["ADSB_TYPE 1", "ADSB_ENABLE 1", "AVD_ENABLE 0", "WPNAV_SPEED 1000", "WP_SPD 10",
                         "WPNAV_ACCEL 300", "WP_ACC 3", "AUTO_OPTIONS 3"]


def test_plane_and_px4_parameters():
    plane = load_scenario(PLANE)
    cruise = parameter_plan(plane)[-1]
    assert cruise.names == ("AIRSPEED_CRUISE", "TRIM_ARSPD_CM")
    assert cruise.values == (plane.ownship.speed_m_s, plane.ownship.speed_m_s * 100.0)
    px4 = px4_parameter_plan(load_scenario(COPTER))
    assert [p.names[0] for p in px4] == ["NAV_TRAFF_AVOID", "COM_OBL_RC_ACT", "MPC_XY_VEL_MAX", "MPC_XY_CRUISE",
                                         "MPC_ACC_HOR"]
    assert [p.integer for p in px4] == [True, True, False, False, False]  # PX4 takes integers bytewise


# --- truth ------------------------------------------------------------------------------------------------------


def test_modes_flown_and_guided_intervals():
    modes = [(5.0, 3), (9.0, 10), (20.0, 4), (40.0, 3), (70.0, 6)]
    flown = truth.modes_flown(modes, 10.0, 60.0)
    assert flown == [(9.0, 10), (20.0, 4), (40.0, 3)]  # the mode at t = 0, then the changes before the end
    assert truth.modes_flown(modes, 10.0, None)[-1] == (70.0, 6)
    assert truth.guided_intervals(flown, 4, 10.0, 60.0) == [(10.0, 30.0)]
    assert truth.guided_intervals([(9.0, 4)], 4, 10.0, 60.0) == [(-1.0, 50.0)]  # still in GUIDED at the end


def test_daemon_report_from_its_decision_log(tmp_path):
    log = tmp_path / "daemon-1.jsonl"
    records = [{"event": "counters", "traffic": {"tracks": 1}}, {"event": "decision"},
               {"event": "counters", "traffic": {"tracks": 2}}, {"event": "decision"},
               {"event": "summary", "traffic": {"accepted": 57}, "conflicts": 1, "guided_entries": 1,
                "auto_returns": 1}]
    log.write_text("\n".join(json.dumps(r) for r in records) + '\n{"event": "cut sho')
    read = truth.read_decision_records([log])
    assert read == records
    assert truth.daemon_report(read) == {"max_tracks": 2, "traffic_accepted": 57, "conflicts": 1,
                                         "guided_entries": 1, "auto_returns": 1, "decisions": 2}
    assert truth.daemon_report([])["max_tracks"] == 0


def test_resampled_trace_is_on_the_grid_from_t0():
    s = load_scenario(COPTER)
    origin = _origin(s)
    fixes = []
    for k in range(0, 201):  # 0.25 s fixes, 2 m/s north, from boot 99 s
        b = 99.0 + 0.25 * k
        lat, lon, amsl = frames.local_to_geodetic(2.0 * (b - 100.0), 0.0, 50.0, origin)
        fixes.append((b, float(np.degrees(lat)), float(np.degrees(lon)), float(amsl)))
    trace = truth.resampled_trace(fixes, origin, s.intruders, 100.0, 140.0, [(5.0, 10.0)], True)
    assert trace.t_s[0] == 0.0 and trace.t_s[-1] == pytest.approx(40.0) and len(trace.t_s) == 401
    assert trace.own_nea_m[:, 0] == pytest.approx(2.0 * trace.t_s, abs=1e-3)
    assert trace.own_nea_m[:, 2] == pytest.approx(50.0, abs=1e-3)
    assert trace.intruder_nea_m[100, 0] == pytest.approx(s.intruders[0].position_at(10.0))
    assert trace.avoiding.sum() == 50 and trace.avoiding[50] and not trace.avoiding[100]


# --- a run beside a real SITL, fed by a stand-in ground station ---------------------------------------------------


class StandInGroundStation:
    """What the harness reads of :class:`companion.sitl.ground_station.GroundStation`, with no link."""

    def __init__(self, model):
        self.model, self.daa_modes = model, model.modes
        self.boot_s, self.modes, self.positions, self.reached, self.mission_current = 0.0, [], [], {}, None
        self.adsb_codec, self.sent, self.sent_adsb = object(), [], 0

    def send(self, record, codec=None):
        self.sent.append((record, codec))

    def mode_name(self, custom_mode):
        return "-" if custom_mode is None else self.model.mode_label(custom_mode)


class AnsweringGroundStation(StandInGroundStation):
    """... that answers as a firmware with ``firmware`` parameters would, and asks for every mission item."""

    autopilot_ids = (1, 1)

    def __init__(self, model, firmware: dict[str, float]):
        super().__init__(model)
        self.firmware, self.params, self.items = dict(firmware), {}, []
        self.mission_requests, self.mission_ack = [], None

    def poll(self):
        pass

    def send(self, record, codec=None):
        super().send(record, codec)
        if isinstance(record, ParamRequestRead) and record.param_id in self.firmware:
            self.params[record.param_id] = self.firmware[record.param_id]
        elif isinstance(record, MissionCount) and not self.mission_requests:
            self.mission_requests.extend(range(record.count))
        elif isinstance(record, MissionItemInt):
            self.items.append(record)
            if record.seq == len(self.mission_requests) - 1:
                self.mission_ack = MissionAck(type=0)

    def param_set(self, name, value, integer=False):
        value = self.model.decode_param(*self.model.encode_param(value, integer))  # as it goes over the link
        self.firmware[name] = self.params[name] = value


def test_set_up_reads_sets_and_uploads_through_the_ground_station(tmp_path, monkeypatch):
    monkeypatch.setattr(harness, "PARAM_TIMEOUT_S", 0.03)  # the absent names cost three rounds of it
    run = RealSitlRun(COPTER, tmp_path / "arducopter")
    try:
        gcs = run.gcs = AnsweringGroundStation(run.model, {"ADSB_TYPE": 0, "AVD_ENABLE": 0, "WPNAV_SPEED": 500,
                                                           "WPNAV_ACCEL": 250, "AUTO_OPTIONS": 3, "SYSID_THISMAV": 1})
        run.set_parameters()
        assert [(r.name, r.value, r.before) for r in run.param_results] == [
            ("ADSB_TYPE", 1, 0), ("AVD_ENABLE", 0, 0), ("WPNAV_SPEED", 1000.0, 500), ("WPNAV_ACCEL", 300.0, 250),
            ("AUTO_OPTIONS", 3, 3)]
        assert gcs.firmware["ADSB_TYPE"] == 1 and gcs.firmware["WPNAV_SPEED"] == 1000.0
        assert any("param WPNAV_SPEED = 1000 (read back 500; waypoint speed)" == e for e in run.events)
        run.upload_mission()
        assert [i.seq for i in gcs.items] == [i.seq for i in run.plan.items] and gcs.items[1] == run.plan.items[1]
        gcs.firmware.pop("AUTO_OPTIONS")
        with pytest.raises(SitlError, match="none of AUTO_OPTIONS"):
            run.set_parameters()
    finally:
        run.cleanup()
    px4 = Px4SitlRun(COPTER, tmp_path / "bin" / "px4")
    try:
        gcs = px4.gcs = AnsweringGroundStation(px4.model, {"NAV_TRAFF_AVOID": 1, "COM_OBL_RC_ACT": 0,
                                                           "MPC_XY_VEL_MAX": 12.0, "MPC_XY_CRUISE": 5.0,
                                                           "MAV_SYS_ID": 2})
        with pytest.raises(SitlError, match="system id is 2, not 1"):
            px4.set_parameters()
        assert gcs.firmware["NAV_TRAFF_AVOID"] == 0 and gcs.firmware["COM_OBL_RC_ACT"] == 5  # bytewise round trip
        assert px4.param_results[-1].name is None and px4.param_results[-1].tried == ("MPC_ACC_HOR",)
    finally:
        px4.cleanup()


def test_the_run_is_an_autopilots_run(tmp_path):
    ardupilot = RealSitlRun(COPTER, tmp_path / "arducopter", log_dir=tmp_path / "logs")
    px4 = Px4SitlRun(COPTER, tmp_path / "bin" / "px4", 5.0)
    try:
        assert ardupilot.model.home_is_item_0 and ardupilot.plan.items[0].frame == C.MAV_FRAME_GLOBAL_INT
        assert not px4.model.home_is_item_0 and px4.plan.items[0].command == C.MAV_CMD_NAV_TAKEOFF
        assert ardupilot.resolver == ardupilot.scenario.resolver.mode and px4.speedup == 5.0
        assert ardupilot._wall(30.0) == pytest.approx(30.0 * 1.5 + 10.0)
        assert px4.romfs == px4_romfs(tmp_path / "bin" / "px4") == (tmp_path / "etc").resolve()
        assert ardupilot.parameter_plan() == parameter_plan(ardupilot.scenario)
        assert px4.parameter_plan() == px4_parameter_plan(px4.scenario)
    finally:
        ardupilot.cleanup()
        px4.cleanup()


def test_clock_traffic_and_summary_of_a_flown_run(tmp_path, capsys):
    run = RealSitlRun(COPTER, tmp_path / "arducopter", 5.0, log_dir=tmp_path / "logs")
    model = autopilots.autopilot("ardupilot", "copter")
    gcs = run.gcs = StandInGroundStation(model)
    auto, guided = model.modes["AUTO"], model.modes["GUIDED"]
    gcs.modes = [(90.0, auto), (130.0, guided), (150.0, auto)]
    gcs.reached[run.plan.run_in_seq] = 99.0
    for k in range(1101):  # 10 m/s north from the run-in point (-200 m) at boot 100 s to the last waypoint
        gcs.boot_s = 100.0 + 0.1 * k
        lat, lon, amsl = frames.local_to_geodetic(-200.0 + 10.0 * (gcs.boot_s - 100.0), 0.0, 50.0, run.origin)
        gcs.positions.append((gcs.boot_s, float(np.degrees(lat)), float(np.degrees(lon)), float(amsl)))
        run._on_position()
    assert run.t0_boot_s == pytest.approx(120.0, abs=1e-6)  # past the start point, interpolated
    reports = [r for r, codec in gcs.sent if codec is gcs.adsb_codec]
    assert len(reports) == gcs.sent_adsb and gcs.sent_adsb in (90, 91)  # once a second of autopilot time, 0 .. 90 s
    assert truth.to_local(reports[10].lat_deg, reports[10].lon_deg, reports[10].altitude_m, run.origin)[:2] == \
        pytest.approx([450.0, 525.0], abs=2.0)  # at the first fix from t = 10 s
    run.end_boot_s, run.reached = 210.0, True
    try:
        result = run.summary(tmp_path / "trace")
    finally:
        run.cleanup()
    s = result.summary
    assert s["modes"] == ["AUTO", "GUIDED", "AUTO"] and s["mode_changes"] == 2 and s["final_mode"] == "AUTO"
    assert (s["guided_entries_seen"], s["auto_returns_seen"], s["guided_s"]) == (1, 1, [[10.0, 30.0]])
    assert s["autopilot"] == "ardupilot-sitl copter" and s["adsb_sent"] == len(reports) and s["t0_boot_s"] == 120.0
    assert s["reached"] and s["los"] and s["avoidance_s"] == pytest.approx(20.0, abs=0.2)  # straight through it
    assert s["daemon"]["max_tracks"] == 0 and s["tlog"] == [] and s["params"] == {}
    assert Path(s["trace"]).read_text().splitlines()[0].startswith("t_s,own_north_m")
    assert format_summary(s).startswith("sitl-copter-crossing [cone, ardupilot-sitl copter, sitl x5] min_separation_m=")
    assert format_daemon_line(s) == ("daemon: tracks max 0, traffic accepted 0, conflicts None, GUIDED entries None, "
                                     f"returns to AUTO None; ADSB_VEHICLE sent to the autopilot {len(reports)}")
    args = argparse.Namespace(trace=str(tmp_path / "trace"), json=str(tmp_path / "out" / "s.json"), plot=None)
    write_outputs(args, s, run.scenario, result.trace, run.resolver, result.outcome)
    assert json.loads((tmp_path / "out" / "s.json").read_text()) == s
    assert capsys.readouterr().out.splitlines() == ["tlog: ", "decisions: ", f"trace: {s['trace']}",
                                                    f"json: {args.json}"]


# --- summary lines, processes, the command line --------------------------------------------------------------------


def test_format_summary():
    s = {"scenario": "case1", "resolver": "cone", "autopilot": "ardupilot", "speedup": 10.0, "min_separation_m": 103.94,
         "los": False, "nmac": False, "reached": True, "extra_path": 0.01234, "avoidance_s": 12.34, "alt_deviation_m": 40.04, "mode_changes": 2,
         "modes": ["AUTO", "GUIDED", "AUTO"]}
    assert format_summary(s) == ("case1 [cone, ardupilot, sitl x10] min_separation_m=103.9 los=False nmac=False "
                                 "reached=True extra_path=1.23% avoidance_s=12.3 alt_deviation_m=40.0 mode_changes=2 "
                                 "(AUTO -> GUIDED -> AUTO)")
    assert "min_separation_m=n/a" in format_summary({**s, "min_separation_m": None})


def test_process_helpers():
    assert python_module("companion.cli")[1:] == ["-m", "companion.cli"]
    with pytest.raises(KeyboardInterrupt):
        interrupt(15, None)


def test_find_defaults_from_the_binarys_source_tree(tmp_path):
    binary = tmp_path / "ardupilot" / "build" / "sitl" / "bin" / "arducopter"
    binary.parent.mkdir(parents=True)
    assert find_defaults(binary, "copter") is None
    parm = tmp_path / "ardupilot" / "Tools" / "autotest" / "models" / "plane.parm"
    parm.parent.mkdir(parents=True)
    parm.write_text("")
    assert find_defaults(binary, "plane") == parm.resolve()


def _args(tmp_path, *argv):
    parser = argparse.ArgumentParser()
    add_sitl_parser(parser.add_subparsers())
    return parser.parse_args(["sitl", *argv])


def test_sitl_flags_and_refusals_before_anything_starts(tmp_path, capsys):
    args = _args(tmp_path, str(COPTER))
    assert (args.speedup, args.autopilot, args.ardupilot, args.px4) == (None, "ardupilot", None, None)
    assert check_binary(str(tmp_path / "none"), "--ardupilot") == f"--ardupilot {tmp_path / 'none'}: no such file"
    fake = tmp_path / "bin" / "arduplane"
    fake.parent.mkdir()
    fake.write_text("#!/bin/sh\n")
    assert check_binary(str(fake), "--ardupilot").endswith("not executable")
    fake.chmod(0o755)
    cases = [((str(COPTER), "--ardupilot", str(fake)), "a plane binary, but"),
             ((str(PLANE), "--px4", str(fake)), "flies a plane"),
             ((str(COPTER), "--px4", str(fake)), "no ROMFS at"),
             ((str(PLANE), "--ardupilot", str(fake), "--signing-passphrase", "x"), "signing is not set up")]
    for argv, words in cases:
        assert cmd_sitl_real(_args(tmp_path, *argv)) == 2
        err = capsys.readouterr().err
        assert err.startswith("companion: sitl: ") and words in err and err.count("\n") == 1, err
    (tmp_path / "etc").mkdir()
    assert cmd_sitl_real(_args(tmp_path, str(COPTER), "--px4", str(fake), "--defaults", "x.parm")) == 2
    assert "--defaults and --ardupilot-avoidance are for --ardupilot" in capsys.readouterr().err

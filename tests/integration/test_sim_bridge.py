"""sim-bridge as a process, driven over loopback by pymavlink's mavutil and raw sockets.

Every test starts its own simulator on 127.0.0.1 (``sim_process``: it binds port 0 and prints the ports it
got) with a ``--speedup`` that keeps it to a few seconds, and stops it however it ends.
"""

from __future__ import annotations

import csv
import math
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

REPO = Path(__file__).resolve().parents[2]
COPTER = REPO / "configs" / "sim_copter_crossing.toml"
PLANE = REPO / "configs" / "sim_plane_headon.toml"


def connect(port: int) -> mavutil.mavfile:
    """A GCS (255/190) talking to a sim that listens on udpin:127.0.0.1:port."""
    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert m.wait_heartbeat(timeout=5) is not None
    return m


def recv(m, kind, timeout=5.0, cond=lambda msg: True):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = m.recv_match(type=kind, blocking=True, timeout=max(0.01, deadline - time.monotonic()))
        if msg is not None and cond(msg):
            return msg
    raise AssertionError(f"no {kind} within {timeout} s")


def command(m, cmd, *params, timeout=5.0):
    p = list(params) + [0.0] * (7 - len(params))
    m.mav.command_long_send(1, 1, cmd, 0, *p)
    return recv(m, "COMMAND_ACK", timeout, lambda a: a.command == cmd)


def upload(m, items):
    """Upload ``items`` (lat, lon, rel alt) with pymavlink; returns the final MISSION_ACK."""
    m.mav.mission_count_send(1, 1, len(items), 0)
    while True:
        msg = recv(m, ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"])
        if msg.get_type() == "MISSION_ACK":
            return msg
        lat, lon, alt = items[msg.seq]
        m.mav.mission_item_int_send(1, 1, msg.seq, mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                    mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                                    int(round(lat * 1e7)), int(round(lon * 1e7)), alt, 0)


def download(m):
    m.mav.mission_request_list_send(1, 1, 0)
    count = recv(m, "MISSION_COUNT").count
    items = []
    for seq in range(count):
        m.mav.mission_request_int_send(1, 1, seq, 0)
        items.append(recv(m, "MISSION_ITEM_INT", cond=lambda i, s=seq: i.seq == s))
    m.mav.mission_ack_send(1, 1, 0, 0)
    return items


def read_trace(path: Path) -> list[dict[str, float]]:
    with path.open() as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


# --- tests -----------------------------------------------------------------------------------

def test_pymavlink_uploads_and_downloads_a_mission_and_changes_modes(sim_process):
    with sim_process(COPTER, "--out", "udpin:127.0.0.1:0", "--speedup", "10") as sim:
        m = connect(sim.ports[0])
        hb = recv(m, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 1)
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
        assert hb.custom_mode == 3 and hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # AUTO, armed

        # The scenario's route is the mission at start: home + 2 waypoints.
        assert len(download(m)) == 3
        items = [(52.0705, 4.3007, 0.0), (52.0712, 4.3007, 40.0), (52.0712, 4.3020, 45.0), (52.0705, 4.3020, 50.0)]
        ack = upload(m, items)
        assert ack.type == mavutil.mavlink.MAV_MISSION_ACCEPTED
        assert (ack.target_system, ack.target_component) == (255, 190)
        got = download(m)
        assert len(got) == 4
        assert got[0].frame == mavutil.mavlink.MAV_FRAME_GLOBAL  # item 0 is home, as on ArduPilot
        for item, (lat, lon, alt) in zip(got[1:], items[1:]):
            assert (item.x, item.y, item.z) == (int(round(lat * 1e7)), int(round(lon * 1e7)), pytest.approx(alt))

        m.set_mode("GUIDED")
        assert recv(m, "COMMAND_ACK", cond=lambda a: a.command == 176).result == 0
        recv(m, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 1 and h.custom_mode == 4)
        m.set_mode("LOITER")
        recv(m, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 1 and h.custom_mode == 5)
        m.set_mode("RTL")
        recv(m, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 1 and h.custom_mode == 6)
        # An unknown mode number is refused and changes nothing.
        assert command(m, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 99).result == mavutil.mavlink.MAV_RESULT_DENIED

        # AUTO again and MISSION_START: the new mission is flown, item by item.
        assert command(m, mavutil.mavlink.MAV_CMD_MISSION_START).result == 0
        reached = recv(m, "MISSION_ITEM_REACHED", timeout=10)
        assert reached.seq >= 1
        recv(m, "MISSION_CURRENT", cond=lambda c: c.seq >= 2 and c.total == 3, timeout=10)


def test_commands_acks_params_and_requests(sim_process, pause):
    with sim_process(COPTER, "--out", "udpin:127.0.0.1:0", "--speedup", "5") as sim:
        m = connect(sim.ports[0])
        mav = mavutil.mavlink
        assert command(m, 31999).result == mav.MAV_RESULT_UNSUPPORTED
        assert command(m, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 500.0).result == mav.MAV_RESULT_DENIED
        assert command(m, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 6.0).result == mav.MAV_RESULT_ACCEPTED
        assert command(m, mav.MAV_CMD_CONDITION_YAW, 400.0).result == mav.MAV_RESULT_DENIED
        assert command(m, mav.MAV_CMD_CONDITION_YAW, 90.0, 30.0, 1, 0).result == mav.MAV_RESULT_ACCEPTED
        assert command(m, mav.MAV_CMD_REQUEST_MESSAGE, 148).result == 0
        version = recv(m, "AUTOPILOT_VERSION")
        assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        assert command(m, mav.MAV_CMD_REQUEST_MESSAGE, 242).result == 0
        recv(m, "HOME_POSITION")

        # SET_MESSAGE_INTERVAL: GLOBAL_POSITION_INT at 20 Hz of simulated time.
        assert command(m, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 50_000).result == 0
        first = recv(m, "GLOBAL_POSITION_INT")
        stamps = [first.time_boot_ms] + [recv(m, "GLOBAL_POSITION_INT").time_boot_ms for _ in range(10)]
        gaps = [b - a for a, b in zip(stamps, stamps[1:])]
        assert min(gaps) >= 40 and max(gaps) <= 110  # 50 ms, on the 100 ms physics steps at worst
        assert command(m, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 33, -1).result == 0
        pause(0.3, "positions sent before the stream was turned off arrive (and are drained)")
        while m.recv_match(type="GLOBAL_POSITION_INT", blocking=False):
            pass
        assert m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=1.0) is None

        # Parameters: list, read, set (and a refused set keeps the value).
        m.mav.param_request_list_send(1, 1)
        first = recv(m, "PARAM_VALUE")
        names = {first.param_id} | {recv(m, "PARAM_VALUE").param_id for _ in range(first.param_count - 1)}
        assert {"SIM_START", "WPNAV_SPEED", "SYSID_THISMAV"} <= names
        m.mav.param_set_send(1, 1, b"WPNAV_SPEED", 500.0, mav.MAV_PARAM_TYPE_REAL32)
        assert recv(m, "PARAM_VALUE", cond=lambda p: p.param_id == "WPNAV_SPEED").param_value == 500.0
        m.mav.param_set_send(1, 1, b"WPNAV_SPEED", 1e6, mav.MAV_PARAM_TYPE_REAL32)
        assert recv(m, "PARAM_VALUE", cond=lambda p: p.param_id == "WPNAV_SPEED").param_value == 500.0
        m.mav.param_request_read_send(1, 1, b"SIM_START", -1)
        assert recv(m, "PARAM_VALUE", cond=lambda p: p.param_id == "SIM_START").param_value == 0.0


def test_held_until_sim_start_then_clock_runs(tmp_path, sim_process):
    with sim_process(COPTER, "--out", "udpin:127.0.0.1:0", "--speedup", "20", "--trace", str(tmp_path)) as sim:
        m = connect(sim.ports[0])
        held = [recv(m, "GLOBAL_POSITION_INT") for _ in range(3)]
        assert len({(p.lat, p.lon) for p in held}) == 1  # hanging at the start
        assert held[-1].time_boot_ms > held[0].time_boot_ms  # while the boot clock runs
        m.mav.param_set_send(1, 1, b"SIM_START", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_INT8)
        recv(m, "PARAM_VALUE", cond=lambda p: p.param_id == "SIM_START" and p.param_value == 1.0)
        moved = recv(m, "GLOBAL_POSITION_INT", cond=lambda p: p.lat > held[0].lat + 100)
        assert moved.vx > 0
        # flown on for 2 s of simulated time at least: the trace has its first rows
        recv(m, "GLOBAL_POSITION_INT", timeout=30.0, cond=lambda p: p.time_boot_ms >= moved.time_boot_ms + 2000)
    rows = read_trace(tmp_path / "sim_copter_crossing.csv")
    assert rows[0]["t_s"] == 0.0 and rows[0]["own_alt_m"] == 50.0
    from companion.config.traces import read_trace as core_read_trace
    from companion.config.traces import trace_header
    header, values = core_read_trace(tmp_path / "sim_copter_crossing.csv")  # the core reads it too
    assert header == trace_header(2) and values.shape[1] == 10
    assert [r["t_s"] for r in rows[:4]] == [0.0, 0.5, 1.0, 1.5]


def test_two_connections_both_get_the_streams(sim_process, pause):
    # the ground station's socket is bound first (port 0), its port handed to the simulator
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    gcs_port = gcs.port.getsockname()[1]
    with sim_process(COPTER, "--out", f"udpout:127.0.0.1:{gcs_port}", "--out", "udpin:127.0.0.1:0",
                     "--speedup", "5") as sim:
        companion = connect(sim.ports[1])
        for link in (gcs, companion):
            recv(link, "GLOBAL_POSITION_INT")
            recv(link, "ADSB_VEHICLE")
            recv(link, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 1)
        # An ack goes to the one that asked, addressed to it.
        companion.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = recv(companion, "COMMAND_ACK")
        assert (ack.target_system, ack.target_component) == (255, 190)
        # Message intervals are per client, as on ArduPilot: the companion turns a stream off for itself only.
        assert command(companion, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 33, -1).result == 0
        pause(0.3, "positions sent before the stream was turned off arrive (and are drained)")
        while companion.recv_match(type="GLOBAL_POSITION_INT", blocking=False):
            pass
        while gcs.recv_match(blocking=False):
            pass
        recv(gcs, "GLOBAL_POSITION_INT", timeout=2)
        assert companion.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=1.0) is None


def test_adsb_vehicles_follow_the_scripted_tracks(sim_process):
    with sim_process(COPTER, "--out", "udpin:127.0.0.1:0", "--speedup", "10", "--start-now") as sim:
        m = connect(sim.ports[0])
        seen = {}
        while len(seen) < 2:
            msg = recv(m, "ADSB_VEHICLE")
            seen[msg.ICAO_address] = msg
        a = seen[0xA1B2C3]
        flags = mavutil.mavlink
        for bit in (flags.ADSB_FLAGS_VALID_COORDS, flags.ADSB_FLAGS_VALID_ALTITUDE, flags.ADSB_FLAGS_VALID_HEADING,
                    flags.ADSB_FLAGS_VALID_VELOCITY, flags.ADSB_FLAGS_VALID_CALLSIGN, flags.ADSB_FLAGS_VALID_SQUAWK):
            assert a.flags & bit
        assert a.callsign == "INTR1" and a.squawk == 1200 and a.hor_velocity == 2000 and a.heading == 9000
        assert a.altitude_type == flags.ADSB_ALTITUDE_TYPE_GEOMETRIC and a.altitude == 55000
        b = seen[0x00BEEF]
        assert not b.flags & flags.ADSB_FLAGS_VALID_CALLSIGN
        assert b.heading == 22500 and b.ver_velocity == -100


def test_malformed_and_unknown_packets_are_dropped_without_harm(sim_process):
    with sim_process(COPTER, "--out", "udpin:127.0.0.1:0", "--speedup", "5") as sim:
        port = sim.ports[0]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
            for blob in (b"", b"\xfd", b"\xfd\xff" + bytes(300), os.urandom(2000), b"\xfe\x09" + bytes(20)):
                raw.sendto(blob, ("127.0.0.1", port))
            mav = mavutil.mavlink.MAVLink(None, 255, 190)
            vibration = mavutil.mavlink.MAVLink_vibration_message(0, 1, 2, 3, 0, 0, 0).pack(mav)
            raw.sendto(vibration, ("127.0.0.1", port))
            bad_crc = bytearray(mavutil.mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav))
            bad_crc[-2] ^= 0xFF
            raw.sendto(bytes(bad_crc), ("127.0.0.1", port))
            # Out-of-range values in a well-formed target must not hurt either.
            nan = float("nan")
            raw.sendto(mavutil.mavlink.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, 0, nan, 3e38, nan, nan, nan, nan, 0, 0, 0, nan, nan).pack(mav),
                ("127.0.0.1", port))
        m = connect(port)
        assert command(m, 31999).result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED
        assert sim.proc.poll() is None
        err = sim.stop()
    counts = re.search(r"dropped (\d+) malformed, (\d+) unknown, (\d+) failed", err)
    assert counts, err
    malformed, unknown, failed = map(int, counts.groups())
    assert malformed >= 3 and unknown >= 1 and failed == 0


def test_speedup_20_flies_the_same_trajectory_as_real_time(tmp_path, sim_process):
    real, fast = tmp_path / "real", tmp_path / "fast"
    args = ["--out", "udpin:127.0.0.1:0", "--start-now", "--duration", "3"]
    start = time.monotonic()
    with sim_process(COPTER, *args, "--trace", str(real)) as sim:
        assert sim.wait(15) == 0
    real_wall = time.monotonic() - start
    with sim_process(COPTER, *args, "--trace", str(fast), "--speedup", "20") as sim:
        assert sim.wait(15) == 0
    assert real_wall >= 2.9
    a, b = read_trace(real / COPTER.with_suffix(".csv").name), read_trace(fast / COPTER.with_suffix(".csv").name)
    assert len(a) == len(b) == 7
    step_m = 10.0 * 0.1  # one physics step at the scenario's speed
    for ra, rb in zip(a, b):
        assert ra["t_s"] == rb["t_s"]
        for key in ra:
            assert abs(ra[key] - rb[key]) <= step_m


def test_plane_guided_reposition_heading_and_altitude_only_targets(sim_process):
    with sim_process(PLANE, "--out", "udpin:127.0.0.1:0", "--speedup", "20", "--start-now") as sim:
        m = connect(sim.ports[0])
        mav = mavutil.mavlink
        start = recv(m, "GLOBAL_POSITION_INT")
        # GUIDED_CHANGE_HEADING outside GUIDED fails; in GUIDED it turns the plane east.
        assert command(m, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 90.0).result != mav.MAV_RESULT_ACCEPTED
        m.set_mode("GUIDED")
        recv(m, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 1 and h.custom_mode == 15)
        assert command(m, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 90.0).result == mav.MAV_RESULT_ACCEPTED
        east = recv(m, "GLOBAL_POSITION_INT", cond=lambda p: p.vy > 2190, timeout=10)
        assert abs(east.vx) < 250
        # The plane takes only the altitude of SET_POSITION_TARGET_GLOBAL_INT: it keeps flying east.
        m.mav.set_position_target_global_int_send(0, 1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111000,
                                                  int(47.3 * 1e7), int(8.5 * 1e7), 160.0, 0, 0, 0, 0, 0, 0, 0, 0)
        high = recv(m, "GLOBAL_POSITION_INT", cond=lambda p: p.relative_alt > 158_000, timeout=10)
        assert high.vy > 2000
        # DO_REPOSITION (COMMAND_INT) makes it circle the point.
        lat, lon = start.lat / 1e7, start.lon / 1e7
        m.mav.command_int_send(1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_DO_REPOSITION, 0, 0,
                               -1, mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, 0, int(lat * 1e7), int(lon * 1e7), 120.0)
        assert recv(m, "COMMAND_ACK", cond=lambda a: a.command == mav.MAV_CMD_DO_REPOSITION).result == 0
        recv(m, "GLOBAL_POSITION_INT", cond=lambda p: math.hypot((p.lat - start.lat) * 0.0111,
                                                                  (p.lon - start.lon) * 0.0075) < 150, timeout=15)


def test_tcpin_clients_get_streams_and_acks(sim_process):
    with sim_process(COPTER, "--out", "tcpin:127.0.0.1:0", "--speedup", "5") as sim:
        m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{sim.ports[0]}", source_system=255, source_component=190)
        assert m.wait_heartbeat(timeout=5) is not None
        recv(m, "GLOBAL_POSITION_INT")
        assert command(m, 31999).result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED
        m.close()


def test_bad_scenario_and_bad_connection_string_exit_with_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[ownship]\nspeed_m_s = -1\n")
    for args in ([str(bad)], [str(COPTER), "--out", "udpsideways:1:2"]):
        done = subprocess.run([sys.executable, "-m", "sim_bridge.cli", *args], cwd=REPO, capture_output=True,
                              text=True, timeout=20)
        assert done.returncode == 2
        assert done.stderr.startswith("sim-bridge: ") and done.stderr.count("\n") == 1


def test_trace_of_a_commanded_flight_keeps_the_limits_and_the_tracks(tmp_path, sim_process):
    from companion.config.scenario import load_scenario
    scenario = load_scenario(PLANE)
    with sim_process(PLANE, "--out", "udpin:127.0.0.1:0", "--speedup", "40", "--start-now",
                    "--trace", str(tmp_path)) as sim:
        m = connect(sim.ports[0])
        mav = mavutil.mavlink
        m.set_mode("GUIDED")
        recv(m, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 1 and h.custom_mode == 15)
        assert command(m, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 180.0).result == 0  # a U-turn at full rate
        m.mav.set_position_target_global_int_send(0, 1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111011,
                                                  0, 0, 400.0, 0, 0, 0, 0, 0, 0, 0, 0)  # a long climb
        recv(m, "GLOBAL_POSITION_INT", cond=lambda p: p.vx < -2000 and p.relative_alt > 200_000, timeout=15)
    rows = read_trace(tmp_path / "sim_plane_headon.csv")
    assert len(rows) > 40
    dt = scenario.simulation.dt_s
    own = scenario.ownship
    for prev, row, nxt in zip(rows, rows[1:], rows[2:]):
        v1 = ((row["own_north_m"] - prev["own_north_m"]) / dt, (row["own_east_m"] - prev["own_east_m"]) / dt)
        v2 = ((nxt["own_north_m"] - row["own_north_m"]) / dt, (nxt["own_east_m"] - row["own_east_m"]) / dt)
        assert math.hypot(*v1) <= own.speed_m_s + 1e-2  # 3 decimals in the file
        turn = abs((math.atan2(v2[1], v2[0]) - math.atan2(v1[1], v1[0]) + math.pi) % (2 * math.pi) - math.pi)
        assert turn / dt <= math.radians(own.max_turn_rate_deg_s) + 1e-3
        assert abs(row["own_alt_m"] - prev["own_alt_m"]) / dt <= own.max_climb_rate_m_s + 1e-2
    for row in rows:
        for k, intruder in enumerate(scenario.intruders):
            expected = intruder.position_at(row["t_s"])
            got = (row[f"int{k}_north_m"], row[f"int{k}_east_m"], row[f"int{k}_alt_m"])
            assert got == pytest.approx(expected, abs=1e-3)


def test_tcp_client_link_connects_out(sim_process):
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as server:
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        server.settimeout(5)
        port = server.getsockname()[1]
        with sim_process(COPTER, "--out", f"tcp:127.0.0.1:{port}", "--speedup", "5"):
            conn, _ = server.accept()
            with conn:
                conn.settimeout(5)
                from companion.protocol import Heartbeat, MavlinkCodec
                codec, records = MavlinkCodec(), []
                deadline = time.monotonic() + 5
                while not any(isinstance(r.record, Heartbeat) for r in records) and time.monotonic() < deadline:
                    records += codec.feed(conn.recv(4096))
                assert any(isinstance(r.record, Heartbeat) and r.system_id == 1 for r in records)


def test_same_seed_same_adsb_noise_different_seed_different(sim_process):
    from companion.protocol import AdsbVehicle, MavlinkCodec

    def first_reports(seed: str) -> list[tuple[int, float, float]]:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
            gcs.bind(("127.0.0.1", 0))
            gcs.settimeout(5)
            with sim_process(COPTER, "--out", f"udpout:127.0.0.1:{gcs.getsockname()[1]}", "--speedup", "10",
                            "--start-now", "--seed", seed, "--adsb-position-sigma", "5", "--adsb-dropout", "0.2"):
                codec, reports = MavlinkCodec(), []
                while len(reports) < 12:  # bound before the start: these are the very first reports
                    for item in codec.feed(gcs.recv(65535), datagram=True):
                        if isinstance(item.record, AdsbVehicle):
                            reports.append((item.record.icao_address, item.record.lat_deg, item.record.lon_deg))
                return reports[:12]

    a, b, c = first_reports("3"), first_reports("3"), first_reports("4")
    assert a == b
    assert not set(a) & set(c)

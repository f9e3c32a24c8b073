"""Signed links over loopback UDP: sim-bridge and `companion run` sharing a key, a spoofer that has none.

The spoofer floods both the daemon's and the simulator's port with what would hurt if believed
(the autopilot's HEARTBEAT in another mode, its GLOBAL_POSITION_INT and MISSION_CURRENT, COMMAND_LONGs,
an ADS-B intruder sitting on the route), unsigned and signed with a wrong key, and replays signed frames
it captured from the simulator. The flight must come out as without it, the counters showing why."""

from __future__ import annotations

import json
import math
import os
import re
import socket
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from companion.core import frames
from companion.sitl.bundled import SitlRun
from companion.protocol import (AdsbVehicle, CommandLong, GlobalPositionInt, Heartbeat, MavlinkCodec,
                                MissionCurrent)
from companion.protocol import constants as C
from companion.protocol.signing import Signing, key_from_passphrase
from tests.integration.test_sim_bridge import SimProcess

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
KEY = key_from_passphrase("integration key")
WRONG_KEY = key_from_passphrase("not the key")
FAKE_ICAO = 0xBADBAD


class Spoofer:
    """A process without the key, on its own socket: floods two ports until stopped."""

    def __init__(self, targets: list[int], capture_port: int, origin):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.targets = [("127.0.0.1", p) for p in targets]
        self.capture = ("127.0.0.1", capture_port)
        self.unsigned = MavlinkCodec(1, 1)  # as the autopilot
        self.gcs = MavlinkCodec(255, 190)  # as the observer's ground station
        self.wrong = MavlinkCodec(1, 1, Signing(WRONG_KEY))
        lat, lon, _ = frames.local_to_geodetic(1500.0, 0.0, 120.0, origin)
        self.fake = AdsbVehicle(icao_address=FAKE_ICAO, lat_deg=math.degrees(float(lat)), lon_deg=math.degrees(float(lon)), altitude_type=1, altitude_m=120.0 + origin.alt_m,
                                heading_deg=180.0, horizontal_velocity_m_s=20.0, vertical_velocity_m_s=0.0, callsign="FAKE", emitter_type=1, tslc_s=0.0, flags=0x1F, squawk=1200)
        self.captured: list[bytes] = []
        self.sent = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _frames(self) -> list[bytes]:
        plane = C.PLANE_MODES
        spoofs = [Heartbeat(type=C.MAV_TYPE_FIXED_WING, autopilot=3, base_mode=C.MAV_MODE_FLAG_SAFETY_ARMED, custom_mode=plane["LOITER"], system_status=4, mavlink_version=3),
                  GlobalPositionInt(time_boot_ms=1000, lat_deg=10.0, lon_deg=10.0, alt_m=500.0, relative_alt_m=500.0),
                  MissionCurrent(seq=0, total=9, mission_state=1, mission_mode=0)]
        out = [self.unsigned.encode(r) for r in spoofs] + [self.wrong.encode(r) for r in spoofs]
        out.append(self.unsigned.encode(self.fake))
        out.append(self.gcs.encode(CommandLong(target_system=1, target_component=1, command=C.MAV_CMD_DO_SET_MODE, confirmation=0, param1=C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                               param2=plane["RTL"])))
        out.append(self.gcs.encode(CommandLong(target_system=1, target_component=191, command=C.MAV_CMD_DO_SET_MODE, confirmation=0, param1=1.0, param2=plane["MANUAL"])))
        return out + self.captured[-3:]

    def _run(self) -> None:
        # an unsigned heartbeat makes us a peer of the simulator's second link: it streams to us, signed
        self.sock.sendto(self.gcs.encode(Heartbeat(type=C.MAV_TYPE_GCS, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3)), self.capture)
        while not self.stop.is_set():
            while True:
                try:
                    data, _ = self.sock.recvfrom(65535)
                except (BlockingIOError, OSError):
                    break
                if data[0] == 0xFD and data[2] & 1 and len(self.captured) < 50:
                    self.captured.append(data)
            for frame in self._frames():
                for target in self.targets:
                    self.sock.sendto(frame, target)
                    self.sent += 1
            self.stop.wait(0.02)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(2.0)
        self.sock.close()


def decisions(run: SitlRun) -> list[dict]:
    return [json.loads(line) for p in run.files(".jsonl") for line in p.read_text().splitlines()]


def test_signed_sitl_avoids_and_ignores_an_unsigned_flood(tmp_path):
    run = SitlRun(CONFIGS / "paper_case1_crossing.toml", 20.0, "cone", tmp_path / "logs", tmp_path / "trace",
                  signing_key=KEY)
    try:
        run.start()  # the mission started: the flood runs through the whole flight, the conflict included
        daemon_port = int(re.search(r"local port (\d+)", run.daemon.wait_line("local port", 1.0)).group(1))
        with Spoofer([daemon_port, run.daemon_port], run.observer.remote[1], _origin(run)) as spoofer:
            assert run.run_to_end()
        run.stop()
        summary, _, _ = run.summary(True)
    finally:
        run.stop()
        run.cleanup()
    assert spoofer.sent > 1000 and spoofer.captured  # it did flood, and it had signed frames to replay
    assert not summary["los"] and not summary["nmac"] and summary["reached"]
    assert summary["modes"] == ["AUTO", "GUIDED", "AUTO"]  # no RTL, no LOITER: the spoofed commands did nothing
    events = decisions(run)
    final = next(e for e in events if e["event"] == "summary")
    link = final["link"]
    assert link["unsigned"] > 500 and link["bad_signature"] > 500 and link["replayed"] > 0
    assert link["unsigned_accepted"] == 0 and link["malformed"] == 0
    assert "autopilot_reboots" not in final["counters"]  # the spoofed GLOBAL_POSITION_INT never arrived
    assert final["guided_entries"] == 1 and final["auto_returns"] == 1
    assert not any(e["event"] == "phase" and e.get("phase") == "STOOD_DOWN" for e in events)
    assert max(e.get("tracks", 0) for e in events if e["event"] == "decision") == 1  # never the fake intruder
    assert any(e["event"] == "signing_dropped" and e["unsigned"] > 0 for e in events)
    assert json.loads((tmp_path / "logs" / "signing-state.json").read_text())["signing_timestamp_10us"] > 0
    report = next(line for line in run.sim.lines if "stopped at" in line)
    unsigned = int(re.search(r"(\d+) unsigned", report).group(1))
    assert unsigned > 200 and int(re.search(r"(\d+) bad signature", report).group(1)) > 200


def _origin(run: SitlRun):
    o = run.scenario.origin
    return frames.Origin.from_degrees(o.lat_deg, o.lon_deg, o.alt_m)


@pytest.fixture
def mavlink2():
    """pymavlink's mavutil speaking MAVLink 2 from its first packet (it starts in MAVLink 1 and, switching
    on the first MAVLink 2 packet heard, forgets its signing set-up); MAVLink 1 is restored afterwards."""
    had, dialect = os.environ.get("MAVLINK20"), mavutil.current_dialect
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect(dialect)
    yield
    if had is None:
        del os.environ["MAVLINK20"]
    mavutil.set_dialect(dialect)


def test_pymavlink_with_the_key_commands_the_signed_simulator_without_it_is_ignored(mavlink2):
    with SimProcess(CONFIGS / "paper_case1_crossing.toml", "--out", "udpin:127.0.0.1:0", "--speedup", "1",
                    "--duration", "300", "--signing-passphrase", "integration key") as sim:
        port = sim.ports[0]
        keyed = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        keyed.setup_signing(KEY, sign_outgoing=True)
        plain = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=254, source_component=190)
        for conn in (keyed, plain):
            conn.mav.heartbeat_send(C.MAV_TYPE_GCS, 8, 0, 0, 4)
        heartbeat = keyed.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0)
        assert heartbeat is not None and heartbeat._signed  # signed, and pymavlink checked it with the key
        assert plain.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0) is not None  # readable without it

        def ack(conn, mode: str):
            while conn.recv_msg() is not None:  # what queued up meanwhile: the ack is looked for behind it
                pass
            conn.mav.command_long_send(1, 1, C.MAV_CMD_DO_SET_MODE, 0, C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                       C.PLANE_MODES[mode], 0, 0, 0, 0, 0)
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                msg = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
                if msg is not None and msg.command == C.MAV_CMD_DO_SET_MODE:
                    return msg
            return None

        assert ack(plain, "RTL") is None  # ignored, as ArduPilot with signing on ignores unsigned commands
        answer = ack(keyed, "LOITER")
        assert answer is not None and answer.result == C.MAV_RESULT_ACCEPTED and answer._signed
        deadline = time.monotonic() + 5.0
        mode = None
        while time.monotonic() < deadline and mode != C.PLANE_MODES["LOITER"]:
            msg = keyed.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            mode = msg.custom_mode if msg is not None else mode
        assert mode == C.PLANE_MODES["LOITER"]
        keyed.close()
        plain.close()
    report = next(line for line in sim.stderr.splitlines() if "stopped at" in line)
    assert int(re.search(r"(\d+) unsigned", report).group(1)) >= 2  # the plain client's heartbeat and command


def run_daemon(config: Path, log_dir: Path, frames_to_send: list[bytes], duration_s: float = 1.5) -> dict:
    """`companion run`'s Daemon in this process on udpin:127.0.0.1:0, sent ``frames_to_send`` (0.05 s
    apart) by a thread; the summary of its decision log."""
    from companion.daemon.config import load_config
    from companion.daemon.run import Daemon

    daemon = Daemon(load_config(config), "udpin:127.0.0.1:0", log_dir, quiet=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send():
        for frame in frames_to_send:
            sock.sendto(frame, ("127.0.0.1", daemon.link.local_port))
            time.sleep(0.05)

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    try:
        daemon.run(duration_s)
    finally:
        sender.join(5.0)
        sock.close()
    events = [json.loads(line) for p in log_dir.glob("*.jsonl") for line in p.read_text().splitlines()]
    return next(e for e in events if e["event"] == "summary")


def test_daemon_restart_refuses_frames_captured_before_it(tmp_path):
    state = tmp_path / "state" / "signing.json"
    config = tmp_path / "vehicle.toml"
    config.write_text(f'[vehicle]\nspeed_m_s = 20.0\n[logs]\ntlog = false\n'
                      f'[signing]\npassphrase = "integration key"\nstate_file = "{state}"\n')
    autopilot = MavlinkCodec(1, 1, Signing(KEY))
    beat = Heartbeat(type=C.MAV_TYPE_FIXED_WING, autopilot=3, base_mode=C.MAV_MODE_FLAG_SAFETY_ARMED, custom_mode=C.PLANE_MODES["AUTO"], system_status=4, mavlink_version=3)
    captured = [autopilot.encode(beat) for _ in range(10)]
    first = run_daemon(config, tmp_path / "run1", captured + [MavlinkCodec(1, 1).encode(beat)])
    assert first["link"]["received"] == 10 and first["link"]["unsigned"] == 1 and first["link"]["replayed"] == 0
    stored = json.loads(state.read_text())["signing_timestamp_10us"]
    assert stored == first["signing"]["timestamp_10us"] and stored >= int.from_bytes(captured[-1][-12:-6], "little")
    # restarted: the frames captured in the first run are refused, the autopilot's new ones taken
    fresh = [autopilot.encode(beat) for _ in range(5)]
    second = run_daemon(config, tmp_path / "run2", captured + fresh)
    assert second["link"]["replayed"] == 10 and second["link"]["received"] == 5
    assert json.loads(state.read_text())["signing_timestamp_10us"] > stored

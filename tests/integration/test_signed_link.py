"""Signed links over loopback UDP: sim-bridge and `companion run` sharing a key, a spoofer that has none.

The spoofer floods both the daemon's and the simulator's port with what would hurt if believed
(the autopilot's HEARTBEAT in another mode, its GLOBAL_POSITION_INT and MISSION_CURRENT, COMMAND_LONGs,
an ADS-B intruder sitting on the route), unsigned and signed with a wrong key, and replays signed frames
it captured from the simulator. The flight must come out as without it, the counters showing why."""

from __future__ import annotations

import json
import os
import re
import socket
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from companion.protocol import Heartbeat, MavlinkCodec, ardupilot
from companion.protocol import constants as C
from companion.protocol.signing import Signing, key_from_passphrase

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
KEY = key_from_passphrase("integration key")


def test_signed_sitl_avoids_and_ignores_an_unsigned_flood(tmp_path, sitl, spoofer, local_port_of, decisions):
    run = sitl("paper_case1_crossing.toml", speedup=20.0, resolver="cone", signing_key=KEY)
    run.start()  # the mission started: the flood runs through the whole flight, the conflict included
    with spoofer(run, [local_port_of(run), run.daemon_port]) as flood:
        assert run.run_to_end()
    run.stop()
    summary, _, _ = run.summary(True)
    assert flood.sent > 1000 and flood.captured  # it did flood, and it had signed frames to replay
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


def test_pymavlink_with_the_key_commands_the_signed_simulator_without_it_is_ignored(mavlink2, sim_process):
    with sim_process(CONFIGS / "paper_case1_crossing.toml", "--out", "udpin:127.0.0.1:0", "--speedup", "1",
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

        def ack(conn, mode: str, timeout_s: float):
            while conn.recv_msg() is not None:  # what queued up meanwhile: the ack is looked for behind it
                pass
            conn.mav.command_long_send(1, 1, C.MAV_CMD_DO_SET_MODE, 0, C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                       ardupilot.PLANE_MODES[mode], 0, 0, 0, 0, 0)
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                msg = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
                if msg is not None and msg.command == C.MAV_CMD_DO_SET_MODE:
                    return msg
            return None

        assert ack(plain, "RTL", 2.0) is None  # 2 s without an answer: ignored, as ArduPilot with signing on ignores unsigned commands
        answer = ack(keyed, "LOITER", 10.0)
        assert answer is not None and answer.result == C.MAV_RESULT_ACCEPTED and answer._signed
        deadline = time.monotonic() + 10.0
        mode = None
        while time.monotonic() < deadline and mode != ardupilot.PLANE_MODES["LOITER"]:
            msg = keyed.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            mode = msg.custom_mode if msg is not None else mode
        assert mode == ardupilot.PLANE_MODES["LOITER"]
        keyed.close()
        plain.close()
    report = next(line for line in sim.stderr.splitlines() if "stopped at" in line)
    assert int(re.search(r"(\d+) unsigned", report).group(1)) >= 2  # the plain client's heartbeat and command


#: The spacing of the frames sent to the daemon (each its own datagram, as an autopilot's would come).
FRAME_SPACING_S = 0.05


def run_daemon(config: Path, log_dir: Path, frames_to_send: list[bytes], timeout_s: float = 30.0) -> dict:
    """`companion run`'s Daemon in this process on udpin:127.0.0.1:0, sent ``frames_to_send`` (FRAME_SPACING_S
    apart) by a thread, which stops it once its link has counted every frame (taken or refused); the summary of
    its decision log."""
    from companion.daemon.config import load_config
    from companion.daemon.run import Daemon

    daemon = Daemon.open(load_config(config), "udpin:127.0.0.1:0", log_dir, quiet=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def counted() -> int:
        stats = daemon.link.decode_stats
        return sum(stats[name] for name in ("received", "unsigned", "bad_signature", "replayed"))

    def send():
        for frame in frames_to_send:
            sock.sendto(frame, ("127.0.0.1", daemon.link.local_port))
            time.sleep(FRAME_SPACING_S)
        deadline = time.monotonic() + timeout_s
        while counted() < len(frames_to_send) and time.monotonic() < deadline:
            time.sleep(0.01)
        daemon.stop = True

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    try:
        daemon.run(timeout_s + len(frames_to_send) * FRAME_SPACING_S + 5.0)  # a backstop: the sender stops it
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
    beat = Heartbeat(type=C.MAV_TYPE_FIXED_WING, autopilot=3, base_mode=C.MAV_MODE_FLAG_SAFETY_ARMED, custom_mode=ardupilot.PLANE_MODES["AUTO"], system_status=4, mavlink_version=3)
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

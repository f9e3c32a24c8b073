"""The daemon under load, over loopback UDP: command latency and sustained ADS-B ingest.

    python benchmarks/bench_daemon.py [--seconds S] [--rates R1,R2,...]

The daemon runs as its own process (``companion run``) against a fake ArduPlane played by
this script: heartbeats, GLOBAL_POSITION_INT at 10 Hz, MISSION_CURRENT, a two-item mission,
AVD_* parameters and acks, and mode changes when asked.

Latency: 100 intruders at 2 Hz each (200 ADSB_VEHICLE/s). 99 are far away and diverging;
one stays on a head-on conflict 1000 m ahead, so the daemon takes the vehicle into GUIDED
and commands MAV_CMD_GUIDED_CHANGE_HEADING. For every report of that threat we time
from the datagram leaving this script to the first GUIDED_CHANGE_HEADING coming back:
"ADSB_VEHICLE arrival to command leaving", plus two loopback hops (a few microseconds).
Targets: p50 <= 5 ms, p99 <= 20 ms.

Ingest: ADSB_VEHICLE from 10,000 distinct ICAO addresses (so the 100-track table keeps
evicting), paced at each rate for a few seconds, on top of the normal streams; the
daemon's own count of ADSB_VEHICLE received (its decision-log summary) must equal what
was sent. Target: >= 20,000 messages/s without loss.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from companion.core import frames
from companion.protocol import (
    AdsbVehicle,
    CommandAck,
    CommandInt,
    CommandLong,
    GlobalPositionInt,
    Heartbeat,
    MavlinkCodec,
    MissionCount,
    MissionCurrent,
    MissionItemInt,
    MissionRequestInt,
    MissionRequestList,
    MissionSetCurrent,
    ParamRequestRead,
    ParamValue,
    ardupilot,
)
from companion.protocol import constants as C
from companion.protocol.fuzzing import ADSB_FLAGS

ROOT = Path(__file__).resolve().parents[1]

ORIGIN = frames.Origin.from_degrees(47.3977, 8.5456, 400.0)
SPEED = 20.0
ALT = 100.0
THREAT = 0xAAAAAA


def geo(n, e, a):
    lat, lon, alt = frames.local_to_geodetic(n, e, a, ORIGIN)
    return math.degrees(float(lat)), math.degrees(float(lon)), float(alt)


class FakePlane:
    """Just enough of ArduPlane for the daemon: streams, mission, params, modes."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.codec = MavlinkCodec(1, 1)
        self.decoder = MavlinkCodec(1, 1)
        self.peer = None
        self.t0 = time.monotonic()
        self.mode = ardupilot.PLANE_MODES["AUTO"]
        self.next = {"hb": 0.0, "gpi": 0.0, "mc": 0.0}
        self.commands: list[tuple[float, object]] = []
        home = geo(0, 0, 0)
        wp = geo(100_000, 0, ALT)
        self.mission = [MissionItemInt(target_system=255, target_component=191, seq=0, frame=C.MAV_FRAME_GLOBAL, x=home[0], y=home[1], z=home[2]),
                        MissionItemInt(target_system=255, target_component=191, seq=1, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x=wp[0], y=wp[1], z=ALT)]

    def boot_s(self) -> float:
        return time.monotonic() - self.t0

    def north_m(self) -> float:
        return SPEED * self.boot_s()

    def send(self, record) -> None:
        if self.peer is not None:
            self.sock.sendto(self.codec.encode(record), self.peer)

    def send_bytes(self, data: bytes) -> None:
        if self.peer is not None:
            self.sock.sendto(data, self.peer)

    def streams(self) -> None:
        t = self.boot_s()
        if t >= self.next["hb"]:
            self.next["hb"] = t + 1.0
            self.send(Heartbeat(type=C.MAV_TYPE_FIXED_WING, autopilot=C.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                base_mode=C.MAV_MODE_FLAG_SAFETY_ARMED | C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode=self.mode, system_status=4))
        if t >= self.next["mc"]:
            self.next["mc"] = t + 1.0
            self.send(MissionCurrent(seq=1, total=1, mission_state=C.MISSION_STATE_ACTIVE, mission_mode=1))
        if t >= self.next["gpi"]:
            self.next["gpi"] = t + 0.1
            lat, lon, alt = geo(self.north_m(), 0.0, ALT)
            self.send(GlobalPositionInt(time_boot_ms=int(t * 1000), lat_deg=lat, lon_deg=lon, alt_m=alt, relative_alt_m=ALT, velocity_north_m_s=SPEED, velocity_east_m_s=0.0, velocity_down_m_s=0.0, heading_deg=0.0))

    def poll(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                return
            now = time.perf_counter()
            self.peer = addr
            for inbound in self.decoder.feed(data, datagram=True):
                self.handle(inbound.record, now)

    def handle(self, rec, now: float) -> None:
        if isinstance(rec, CommandLong):
            if rec.command == C.MAV_CMD_DO_SET_MODE:
                self.mode = int(rec.param2)
            self.send(CommandAck(command=rec.command, result=C.MAV_RESULT_ACCEPTED, progress=0, result_param2=0, target_system=1, target_component=191))
        elif isinstance(rec, CommandInt):
            self.commands.append((now, rec))
            self.send(CommandAck(command=rec.command, result=C.MAV_RESULT_ACCEPTED, progress=0, result_param2=0, target_system=1, target_component=191))
        elif isinstance(rec, MissionRequestList):
            self.send(MissionCount(target_system=255, target_component=191, count=len(self.mission)))
        elif isinstance(rec, MissionRequestInt) and 0 <= rec.seq < len(self.mission):
            self.send(self.mission[rec.seq])
        elif isinstance(rec, ParamRequestRead):
            self.send(ParamValue(param_id=rec.param_id, param_value=0.0, param_type=C.MAV_PARAM_TYPE_INT8, param_count=100, param_index=0))
        elif isinstance(rec, MissionSetCurrent):
            self.send(MissionCurrent(seq=rec.seq, total=1, mission_state=C.MISSION_STATE_ACTIVE, mission_mode=1))


def adsb(icao: int, n: float, e: float, a: float, vn: float, ve: float) -> AdsbVehicle:
    lat, lon, alt = geo(n, e, a)
    heading = math.degrees(math.atan2(ve, vn)) % 360.0
    return AdsbVehicle(icao_address=icao, lat_deg=lat, lon_deg=lon, altitude_type=C.ADSB_ALTITUDE_TYPE_GEOMETRIC, altitude_m=alt, heading_deg=heading, horizontal_velocity_m_s=math.hypot(vn, ve), vertical_velocity_m_s=0.0,
                       callsign="", emitter_type=C.ADSB_EMITTER_TYPE_LIGHT, tslc_s=0, flags=ADSB_FLAGS, squawk=1200)


def start_daemon(port: int, log_dir: Path) -> subprocess.Popen:
    prof = ["-m", "cProfile", "-o", "/tmp/d.prof"] if "BENCH_PROFILE" in os.environ else []
    return subprocess.Popen([sys.executable, *prof, "-m", "companion.cli", "run", "--config",
                             str(ROOT / "configs" / "vehicle_plane.toml"), "--connect", f"udpout:127.0.0.1:{port}",
                             "--log-dir", str(log_dir), "--quiet"], cwd=ROOT)


def stop_daemon(proc: subprocess.Popen, log_dir: Path) -> dict:
    proc.send_signal(signal.SIGTERM)
    proc.wait(20)
    summary = {}
    for path in sorted(log_dir.glob("daemon-*.jsonl")):
        for line in path.read_text().splitlines():
            record = json.loads(line)
            if record.get("event") == "summary":
                summary = record
    return summary


def wait_for_guided(plane: FakePlane, proc, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        plane.streams()
        plane.poll()
        n = plane.north_m()
        plane.send(adsb(THREAT, n + 1000.0, 30.0, ALT, -SPEED, 0.0))
        time.sleep(0.05)
        if plane.mode == ardupilot.PLANE_MODES["GUIDED"]:
            return
        if proc.poll() is not None:
            raise SystemExit("the daemon exited")
    raise SystemExit("the daemon never took the vehicle into GUIDED")


def latency(seconds: float, log_dir: Path) -> dict:
    plane = FakePlane()
    proc = start_daemon(plane.port, log_dir)
    rng = np.random.default_rng(1)
    try:
        while plane.peer is None:  # the daemon speaks first (udpout)
            plane.poll()
            time.sleep(0.01)
        wait_for_guided(plane, proc)
        bearings = rng.uniform(-math.pi, math.pi, 99)
        ranges = rng.uniform(1500.0, 1900.0, 99)
        # 100 intruders x 2 Hz: one report every 5 ms, the threat every 100th
        samples, pending = [], None
        start = time.monotonic()
        k = 0
        while time.monotonic() - start < seconds:
            plane.streams()
            plane.poll()
            for t, rec in plane.commands:
                if pending is not None and t >= pending and rec.command == C.MAV_CMD_GUIDED_CHANGE_HEADING:
                    samples.append(t - pending)
                    pending = None
            plane.commands.clear()
            due = start + k * 0.005
            if time.monotonic() < due:
                time.sleep(max(0.0, min(0.001, due - time.monotonic())))
                continue
            slot = k % 100
            n = plane.north_m()
            if slot == 0:
                rec = adsb(THREAT, n + 1000.0, 30.0, ALT, -SPEED, 0.0)
                data = plane.codec.encode(rec)
                pending = time.perf_counter()
                plane.send_bytes(data)
            else:
                b, r = bearings[slot - 1], ranges[slot - 1]
                plane.send(adsb(0x100000 + slot, n + r * math.cos(b), r * math.sin(b), ALT,
                                SPEED * math.cos(b), SPEED * math.sin(b)))
            k += 1
    finally:
        summary = stop_daemon(proc, log_dir)
    ms = np.array(samples) * 1e3
    return {"samples": len(ms), "p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max()), "adsb_sent": k, "daemon": summary.get("counters", {}),
            "turn_ms": summary.get("turn_ms")}


def ingest_once(rate: float, seconds: float, log_dir: Path) -> dict:
    """One daemon, ADSB_VEHICLE paced at ``rate`` for ``seconds``: what it counted against what was sent."""
    plane = FakePlane()
    proc = start_daemon(plane.port, log_dir)
    rng = np.random.default_rng(2)
    packets = []
    for i in range(10_000):
        b, r = rng.uniform(-math.pi, math.pi), rng.uniform(500.0, 5000.0)
        packets.append(plane.codec.encode(adsb(0x200000 + i, r * math.cos(b), r * math.sin(b),
                                               ALT + rng.uniform(-50, 50), 10.0, 0.0)))
    try:
        while plane.peer is None:
            plane.poll()
            time.sleep(0.01)
        t_ready = time.monotonic()
        while time.monotonic() - t_ready < 2.0:  # mission, params, streams
            plane.streams()
            plane.poll()
            time.sleep(0.005)
        n = int(rate * seconds)
        start = time.perf_counter()
        batch = max(1, int(rate / 2000))  # paced in 0.5 ms slices
        i = 0
        gap, last = 0.0, time.perf_counter()
        while i < n:
            due = start + i / rate
            now = time.perf_counter()
            if now < due:
                if due - now > 0.0004:
                    time.sleep(due - now - 0.0003)
                continue
            gap, last = max(gap, now - last), now
            for _ in range(min(batch, n - i)):
                plane.send_bytes(packets[i % len(packets)])
                i += 1
            if i % 2000 < batch:
                plane.streams()
                plane.poll()
        elapsed = time.perf_counter() - start
        pause = time.monotonic()
        while time.monotonic() - pause < 1.0:
            plane.streams()
            plane.poll()
            time.sleep(0.005)
    finally:
        summary = stop_daemon(proc, log_dir)
    received = summary.get("counters", {}).get("adsb", 0)
    return {"rate": rate, "sent": n, "send_rate": n / elapsed, "received": received,
            "malformed": summary.get("link", {}).get("malformed"), "tracks": summary.get("traffic", {}),
            "sender_max_gap_ms": 1e3 * gap, "daemon_max_turn_ms": summary.get("max_turn_ms")}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=30.0, help="latency phase duration (default 30)")
    p.add_argument("--rates", default="20000,25000", help="ingest rates, msg/s (default 20000,25000)")
    p.add_argument("--ingest-seconds", type=float, default=3.0)
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        lat = latency(args.seconds, Path(tmp) / "latency")
        print(f"latency, ADSB_VEHICLE in -> GUIDED_CHANGE_HEADING out, 100 intruders x 2 Hz "
              f"({lat['samples']} threat reports): p50 {lat['p50_ms']:.2f} ms, p99 {lat['p99_ms']:.2f} ms, "
              f"max {lat['max_ms']:.2f} ms  (targets: p50 <= 5, p99 <= 20)")
        print(f"  daemon turns that sent something: {lat['turn_ms']}")
        for k, rate in enumerate(float(r) for r in args.rates.split(",")):
            r = ingest_once(rate, args.ingest_seconds, Path(tmp) / f"ingest{k}")
            lost = r["sent"] - r["received"]
            print(f"ingest at {rate:.0f} msg/s (sender managed {r['send_rate']:.0f}) for {args.ingest_seconds:g} s: "
                  f"sent {r['sent']} ADSB_VEHICLE, daemon received {r['received']}, lost {lost} "
                  f"({100.0 * lost / max(r['sent'], 1):.3f} %), malformed {r['malformed']}  "
                  f"(target: >= 20,000 msg/s without loss); longest daemon turn {r['daemon_max_turn_ms']} ms, "
                  f"longest sender gap {r['sender_max_gap_ms']:.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Faults over the real loop: sim-bridge and `companion run` as processes on loopback (SitlRun), with the
link cut in the middle of an avoidance, and SIGTERM in the middle of one. Checked from the simulator's
side (the observer's heartbeats, the ground truth) and from the daemon's decision log and tlog."""

from __future__ import annotations

import json
import select
import signal
import socket
import threading
import time
from pathlib import Path

import pytest

from companion.sitl.bundled import SitlRun
from companion.protocol import constants as C
from tests.integration.test_daemon_sitl import decisions, sent_by_daemon, set_modes, sitl  # noqa: F401 - a fixture
GUIDED = C.PLANE_MODES["GUIDED"]


def vehicle_config(path: Path, link: str = "", guidance: str = "") -> Path:
    """paper_case1_crossing.toml's plane, zone and origin as a VEHICLE.toml, with extra keys."""
    path.write_text(f"""
[link]
{link}
[vehicle]
type = "plane"
speed_m_s = 20.0
max_turn_rate_deg_s = 15.0
[zone]
r1_m = 120.0
r2_m = 60.0
margin_m = 20.0
[resolver]
mode = "cone"
[origin]
lat_deg = 52.0705
lon_deg = 4.3007
[guidance]
{guidance}
""")
    return path


class CuttableLink:
    """A UDP relay between the daemon and the simulator that can be cut (both ways) and restored."""

    def __init__(self, sim_port: int):
        self.daemon_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.daemon_side.bind(("127.0.0.1", 0))
        self.sim_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sim_side.bind(("127.0.0.1", 0))
        self.port = self.daemon_side.getsockname()[1]
        self.sim = ("127.0.0.1", sim_port)
        self.daemon = None
        self.cut = False
        self.running = True
        self.thread = threading.Thread(target=self._relay, daemon=True)
        self.thread.start()

    def _relay(self):
        while self.running:
            ready, _, _ = select.select([self.daemon_side, self.sim_side], [], [], 0.05)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                    if sock is self.daemon_side:
                        self.daemon = addr
                        if not self.cut:
                            self.sim_side.sendto(data, self.sim)
                    elif self.daemon is not None and not self.cut:
                        self.daemon_side.sendto(data, self.daemon)
                except OSError:
                    pass

    def close(self):
        self.running = False
        self.thread.join(1.0)
        self.daemon_side.close()
        self.sim_side.close()


class RelayedRun(SitlRun):
    """SitlRun with the daemon's link through a CuttableLink."""

    relay: CuttableLink | None = None

    def start_daemon(self):
        self.relay = CuttableLink(self.daemon_port)
        self.daemon_port = self.relay.port
        super().start_daemon()

    def stop(self):
        super().stop()
        if self.relay is not None:
            self.relay.close()


@pytest.fixture
def runs(sitl):
    """Paper case 1 with the cone resolver, at x20 unless told otherwise."""
    return lambda cls=SitlRun, **kw: sitl("paper_case1_crossing.toml", cls, **{"speedup": 20.0, "resolver": "cone", **kw})


def test_link_cut_mid_avoidance_no_commands_while_silent_then_the_avoidance_is_finished(runs, tmp_path):
    config = vehicle_config(tmp_path / "vehicle.toml", link="heartbeat_timeout_s = 0.5")
    run = runs(RelayedRun, speedup=10.0, daemon_config=config)
    run.start()
    run.wait(lambda: run.observer.mode == GUIDED, 20.0, "GUIDED")
    run.pump(0.2)
    run.relay.cut = True  # 1.5 s of wall time: 15 s of flight with no heartbeat either way
    run.daemon.wait_line("[autopilot_silent]", 3.0)
    run.pump(1.5)
    run.relay.cut = False
    restored_wall = time.time()
    run.daemon.wait_line("[autopilot_back]", 3.0)
    assert run.run_to_end()
    run.stop()
    assert run.daemon.proc.returncode == 0
    summary, _, _ = run.summary(True)
    assert not summary["los"] and summary["reached"]
    assert summary["modes"] == ["AUTO", "GUIDED", "AUTO"] and set_modes(run) == ["GUIDED", "AUTO"]
    events = decisions(run)
    silent = next(e for e in events if e.get("event") == "autopilot_silent")
    back = next(e for e in events if e.get("event") == "autopilot_back")
    assert silent["phase"] == "AVOID"
    commands = [m for m in sent_by_daemon(run, ["COMMAND_INT", "COMMAND_LONG", "MISSION_SET_CURRENT"])
                if getattr(m, "command", None) != C.MAV_CMD_SET_MESSAGE_INTERVAL]
    assert silent["wall_s"] < restored_wall < back["wall_s"]
    assert [m for m in commands if silent["wall_s"] <= m._timestamp <= restored_wall] == []
    assert [m for m in commands if m._timestamp > back["wall_s"]]  # and commanding again once back


@pytest.mark.parametrize("on_exit, mode", [("hold", "LOITER"), ("mission", "AUTO")])
def test_sigterm_mid_avoidance_hands_the_vehicle_back_and_ends_the_log_cleanly(runs, tmp_path, on_exit, mode):
    config = vehicle_config(tmp_path / "vehicle.toml", guidance=f'on_exit = "{on_exit}"')
    run = runs(daemon_config=config)
    run.start()
    run.wait(lambda: run.observer.mode == GUIDED, 20.0, "GUIDED")
    run.pump(0.3)
    run.daemon.proc.send_signal(signal.SIGTERM)
    run.wait(lambda: not run.daemon.alive, 10.0, "the daemon to exit")
    assert run.daemon.proc.wait() == 0
    run.pump(0.3)
    assert C.mode_name("plane", run.observer.mode) == mode  # the simulator's own heartbeat
    lines = [line for p in run.files(".jsonl") for line in p.read_text().splitlines()]
    last = json.loads(lines[-1])  # complete: the last line parses
    assert last["event"] == "summary" and last["guided_entries"] == 1
    exit_record = next(json.loads(line) for line in lines if '"event":"exit"' in line)
    assert exit_record | {"wall_s": 0} == {"event": "exit", "signal": "SIGTERM", "on_exit": on_exit,
                                            "handed_back": mode, "confirmed": True, "wall_s": 0}
    assert set_modes(run) == ["GUIDED", mode]
    if on_exit == "mission":
        assert [m.seq for m in sent_by_daemon(run, ["MISSION_SET_CURRENT"])] == [1]
    texts = [m.text for m in sent_by_daemon(run, ["STATUSTEXT"])]
    assert any(t.startswith("DAA: exiting") for t in texts)
    run.daemon._thread.join(1.0)
    assert any("[exit] SIGTERM" in line for line in run.daemon.lines)

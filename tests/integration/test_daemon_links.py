"""`companion run` over each kind of link to sim-bridge: UDP in (the simulator sends to us), TCP client."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from companion.sitl.processes import Process

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def sim(out: str) -> Process:
    return Process("sim-bridge", [sys.executable, "-m", "sim_bridge.cli", str(CONFIGS / "sim_copter_crossing.toml"),
                                   "--out", out, "--speedup", "5", "--duration", "200"])


def daemon(connect: str, log_dir: Path) -> Process:
    return Process("daemon", [sys.executable, "-m", "companion.cli", "run", "--config",
                               str(CONFIGS / "vehicle_copter.toml"), "--connect", connect, "--log-dir", str(log_dir),
                               "--duration", "30"])


@pytest.mark.parametrize("kind", ["udpin", "tcp"])
def test_daemon_finds_the_autopilot_and_reads_its_mission(kind, tmp_path):
    procs = []
    try:
        if kind == "udpin":
            procs.append(daemon("udpin:127.0.0.1:0", tmp_path))  # it binds a port and says which
            line = procs[-1].wait_line("daemon 1/191", 30.0)
            port = int(re.search(r"local port (\d+)", line).group(1))
            procs.append(sim(f"udpout:127.0.0.1:{port}"))
        else:
            procs.append(sim("tcpin:127.0.0.1:0"))
            line = procs[-1].wait_line("links:", 30.0)
            port = int(re.search(r"tcpin:127\.0\.0\.1:(\d+)", line).group(1))
            procs.append(daemon(f"tcp:127.0.0.1:{port}", tmp_path))
        d = procs[0] if kind == "udpin" else procs[1]
        d.wait_line("[autopilot_found] system=1, component=1", 30.0)
        d.wait_line("[mission] count=3", 30.0)
    finally:
        codes = [p.stop() for p in procs]
    assert codes[0 if kind == "udpin" else 1] == 0, "\n".join(d.lines)  # SIGTERM: a clean exit
    assert list(tmp_path.glob("daemon-*.tlog")) and list(tmp_path.glob("daemon-*.jsonl"))

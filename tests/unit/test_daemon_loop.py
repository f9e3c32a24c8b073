"""The whole daemon loop (``Daemon.run``) in memory: sim_bridge's vehicle on the far end of a
``MemoryLink``, the loop's clock a test clock that moves only while the link waits. No sockets, no
real time: every wait of the loop is a step of the simulated vehicle."""

from __future__ import annotations

import json
from pathlib import Path

from companion.config.scenario import load_scenario, scenario_to_dict
from companion.daemon import run
from companion.daemon.config import config_from_dict
from companion.protocol import CommandLong, Inbound, ardupilot
from companion.protocol import constants as C
from companion.protocol.memory import daemon_link_pair
from sim_bridge.vehicle import SimOptions, SimVehicle

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


class SimAutopilot:
    """SimVehicle on the autopilot's end of the pair, stepped on the daemon's clock."""

    def __init__(self, scenario, clock):
        self.vehicle = SimVehicle(scenario, SimOptions())
        self.clock = clock
        self.t0 = clock()
        self.end, self.link = daemon_link_pair((1, 1), (1, 191), on_wait=self.step)
        self.started = False
        self.modes: list[int] = []
        self.until = None
        self.daemon = None

    @property
    def t(self) -> float:
        return self.clock() - self.t0

    def step(self, timeout_s: float) -> None:
        """The daemon waits ``timeout_s``: the vehicle flies meanwhile and answers what it was sent."""
        self.clock.advance(timeout_s)
        for inbound in self.end.receive():
            self._send(self.vehicle.handle(inbound, None, self.t))
        if not self.started and self.t >= 3.0:  # the ground station starts the mission
            self.started = True
            self._send(self.vehicle.handle(Inbound(255, 190, CommandLong(
                target_system=1, target_component=1, command=C.MAV_CMD_MISSION_START)), None, self.t))
        self._send(self.vehicle.advance(self.t, self.t))
        mode = self.vehicle.custom_mode
        if (not self.modes or self.modes[-1] != mode) and not self.vehicle.autopilot.mission_complete:
            self.modes.append(mode)
        if self.until is not None and self.daemon is not None and self.until(self):
            self.daemon.stop = True

    def _send(self, outbound) -> None:
        self.end.send(*(o.record for o in outbound))


def test_the_daemon_loop_avoids_paper_case1_over_a_memory_link(tmp_path, manual_clock):
    scenario = load_scenario(CONFIGS / "paper_case1_crossing.toml")
    config = config_from_dict(scenario_to_dict(scenario), "test").with_resolver("cone")
    autopilot = SimAutopilot(scenario, manual_clock)
    daemon = run.Daemon(config, autopilot.link, tmp_path, quiet=True, clock=manual_clock,
                        wall_clock=manual_clock.wall)
    autopilot.daemon = daemon
    autopilot.until = lambda a: a.vehicle.autopilot.mission_complete
    assert daemon.run(duration_s=400.0) == 0
    assert autopilot.vehicle.autopilot.mission_complete, "the mission did not finish in 400 s of simulated time"
    assert manual_clock() - autopilot.t0 < 400.0
    assert [ardupilot.mode_name("plane", m) for m in autopilot.modes] == ["AUTO", "GUIDED", "AUTO"]
    records = [json.loads(line) for path in tmp_path.glob("daemon-*.jsonl") for line in path.read_text().splitlines()]
    events = {r["event"] for r in records}
    assert {"autopilot_found", "mission", "decision", "counters", "exit", "summary"} <= events
    summary = records[-1]
    assert summary["event"] == "summary"
    assert (summary["conflicts"], summary["guided_entries"], summary["auto_returns"]) >= (1, 1, 1)
    assert summary["link"]["sent"] == autopilot.link.sent > 0 and summary["link"]["malformed"] == 0

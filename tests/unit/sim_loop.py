"""The closed loop in memory: the daemon's pure Session flying sim_bridge's SimVehicle through an
in-memory MAVLink link, one loop stepping both on a shared clock (no sockets)."""

from __future__ import annotations

import numpy as np

from companion.config.scenario import scenario_to_dict
from companion.core.simulate import Trace
from companion.daemon.config import config_from_dict
from companion.daemon.session import Session
from companion.protocol import CommandLong, Inbound, ardupilot
from companion.protocol import constants as C
from companion.protocol.memory import link_pair
from sim_bridge.vehicle import SimOptions, SimVehicle


class Loop:
    """SimVehicle <-> Session on one clock (speedup 1, wall = boot time)."""

    def __init__(self, scenario, resolver: str | None = None, step_s: float = 0.05):
        self.scenario = scenario
        config = config_from_dict(scenario_to_dict(scenario), "test")  # a scenario stands in for VEHICLE.toml
        if resolver:
            config = config.with_resolver(resolver)
        self.vehicle = SimVehicle(scenario, SimOptions())
        self.ap_end, self.daemon_end = link_pair((1, 1), (1, 191))
        self.session = Session(config.session, config.guidance, config.make_resolver(), config.origin)
        self.step_s = step_s
        self.t = 0.0
        self.modes: list[int] = []
        self.sent: list = []
        self.events: list[dict] = []
        self.rows: list = []

    def start(self):
        out = self.vehicle.handle(Inbound(255, 190, CommandLong(target_system=1, target_component=1, command=C.MAV_CMD_MISSION_START)), None, self.t)
        self._to_daemon([o.record for o in out])

    def _to_daemon(self, records):
        for r in records:
            self.ap_end.send(r)

    def _to_vehicle(self, records):
        for r in records:
            self.sent.append(r)
            self.daemon_end.send(r)

    def run(self, seconds: float, until=None):
        for _ in range(int(round(seconds / self.step_s))):
            self.t += self.step_s
            self._to_daemon([o.record for o in self.vehicle.advance(self.t, self.t)])
            replies = []
            for inbound in self.daemon_end.receive():
                replies += self.session.handle(inbound, self.t)
            replies += self.session.tick(self.t)
            replies += self.session.decide(self.t)
            self._to_vehicle(replies)
            for inbound in self.ap_end.receive():
                self._to_daemon([o.record for o in self.vehicle.handle(inbound, None, self.t)])
            mode = self.vehicle.custom_mode
            if (not self.modes or self.modes[-1] != mode) and not self.vehicle.autopilot.mission_complete:
                # (ArduPlane goes RTL after the last item: not ours to count)
                self.modes.append(mode)
            self.events += self.session.drain_events()
            self.rows += self.vehicle.trace_rows
            self.vehicle.trace_rows.clear()
            if until is not None and until(self):
                return True
        return False

    def reached(self) -> bool:
        return self.vehicle.autopilot.mission_complete

    def trace(self) -> Trace:
        rows = np.array(self.rows)
        n = len(self.scenario.intruders)
        return Trace(rows[:, 0], rows[:, 1:4], np.zeros(len(rows)), rows[:, 4:].reshape(len(rows), n, 3),
                     np.zeros(len(rows), bool), np.full((len(rows), 2), np.nan), self.reached(),
                     self.scenario.simulation.dt_s)

    def mode_names(self):
        return [ardupilot.mode_name(self.scenario.ownship.vehicle, m) for m in self.modes]

"""SimVehicle through an in-memory MAVLink link: a client joined to it by two codecs, on a boot clock and
a wall clock the test moves, and the scenarios it flies."""

from __future__ import annotations

from pathlib import Path

from companion.config.scenario import load_scenario
from companion.protocol import MavlinkCodec
from companion.protocol.commands import command_long
from sim_bridge.vehicle import SimOptions, SimVehicle

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
COPTER = CONFIGS / "sim_copter_crossing.toml"
PLANE = CONFIGS / "sim_plane_headon.toml"


class Link:
    """A client (255/190 unless told) joined to a SimVehicle through two codecs, in memory."""

    def __init__(self, vehicle: SimVehicle):
        self.vehicle = vehicle
        self.vehicle_codec = MavlinkCodec(1, 1)
        self.boot_s = 0.0
        self.wall_s = 1000.0

    def _deliver(self, outbound) -> list:
        client = MavlinkCodec()
        mine = [o for o in outbound if o.peer == "peer" or (o.peer is None and "peer" not in o.exclude)]
        data = b"".join(self.vehicle_codec.encode(o.record) for o in mine)
        return [i.record for i in client.feed(data)]

    def send(self, record, sysid: int = 255, compid: int = 190) -> list:
        """The vehicle's replies to ``record``."""
        inbound = MavlinkCodec(sysid, compid).encode(record)
        replies = []
        for item in self.vehicle_codec.feed(inbound):
            replies += self.vehicle.handle(item, "peer", self.wall_s)
        return self._deliver(replies)

    def command(self, command: int, *params: float) -> list:
        return self.send(command_long(command, *params))

    def run(self, seconds: float, wall_per_s: float = 1.0) -> list:
        """Advance the boot clock by ``seconds``; everything the vehicle sent meanwhile."""
        out = []
        end = self.boot_s + seconds
        while self.boot_s < end - 1e-9:
            self.boot_s = min(end, self.boot_s + 0.1)
            self.wall_s += 0.1 * wall_per_s
            out += self.vehicle.advance(self.boot_s, self.wall_s)
        return self._deliver(out)

    @staticmethod
    def latest(cls, records):
        return [r for r in records if isinstance(r, cls)][-1]


def make(path=COPTER, **options) -> Link:
    return Link(SimVehicle(load_scenario(path), SimOptions(epoch_unix_s=0.0, **options)))

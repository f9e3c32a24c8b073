"""``companion sitl SCENARIO.toml --ardupilot PATH``: a scenario flown beside a real ArduPilot SITL binary.

:class:`RealSitlRun` is ArduPilot's :class:`companion.sitl.flight.ScenarioFlight`: how its binary is started
and linked, and which parameters it sets. The set-up, the scenario clock, the traffic and the truth are
the harness's (:mod:`companion.sitl.harness`, :mod:`companion.sitl.flight`).

Processes and links (loopback only). The harness listens on ``127.0.0.1:<ephemeral>``
and starts the daemon (``companion run --connect tcpin:127.0.0.1:<ephemeral>``); then
it starts the SITL binary in a temporary working directory (its ``eeprom.bin`` and logs
go there) with ``--serial0 tcpclient:...`` (the harness: the "ground station", SERIAL0)
and ``--serial1 tcpclient:...`` (the daemon, SERIAL1, so ``SR1_*``/``MAV2_*`` are the
daemon's stream rates), SERIAL2 off. ArduPilot's own ``tcp:N`` ports would listen on
every interface, and a fixed 5760 collides with any other SITL on the machine; the
client form needs neither. The SITL exits by itself if its parent (this process) dies.
The parameters (:func:`companion.sitl.plans.parameter_plan`) are also written to a
defaults file given to the SITL, so that they hold from boot.
"""

from __future__ import annotations

from pathlib import Path

from companion.sitl.flight import ScenarioFlight
from companion.sitl.ground_station import GroundStation
from companion.sitl.plans import ParamChoice, defaults_text, parameter_plan
from companion.sitl.processes import Process, SitlError, free_instances, free_tcp_port

SITL_RCIN_PORT = 5501  # ArduPilot SITL's RC input (AP_RCProtocol_UDP), + 10 x instance


def _free_instance() -> int:
    """An ArduPilot SITL instance whose RC-in UDP port (5501 + 10 x instance, on every interface) is free."""
    instance = next(free_instances(lambda i: [SITL_RCIN_PORT + 10 * i], 32), None)
    if instance is None:
        raise SitlError(f"no free SITL instance: UDP ports {SITL_RCIN_PORT}..{SITL_RCIN_PORT + 310} are all taken")
    return instance


def find_defaults(binary: Path, vehicle: str) -> Path | None:
    """ArduPilot's autotest defaults for the vehicle, found from the binary's place in its source tree."""
    names = {"copter": ["default_params/copter.parm"], "plane": ["default_params/plane.parm", "models/plane.parm"]}
    for parent in binary.resolve().parents:
        for name in names[vehicle]:
            p = parent / "Tools" / "autotest" / name
            if p.is_file():
                return p
    return None


class RealSitlRun(ScenarioFlight):
    """One scenario beside one ArduPilot SITL binary and the daemon (see the module docstring)."""

    autopilot = "ardupilot"  # the daemon's --autopilot, and the mode names
    flag = "--ardupilot"
    label = "ardupilot-sitl"
    #: read with the plan's parameters: the system id, and the plane's airspeed-sensor settings
    extra_params = ("SYSID_THISMAV", "MAV_SYSID", "ARSPD_TYPE", "ARSPD_USE")

    def open_links(self) -> str:
        """The ground station's link; returns the daemon's --connect. ArduPilot: both are TCP servers of ours."""
        self.gcs = GroundStation(self.vehicle, self.autopilot)
        self._daemon_port = free_tcp_port()
        return f"tcpin:127.0.0.1:{self._daemon_port}"

    def start_sitl(self) -> None:
        daemon_port = self._daemon_port
        defaults = self.defaults if self.defaults is not None else [find_defaults(self.binary, self.vehicle)]
        if any(d is None for d in defaults):
            raise SitlError(f"no ArduPilot defaults file for a {self.vehicle} near {self.binary} "
                            f"(Tools/autotest/default_params/...); give --defaults PATH")
        ours = self.work_dir / "companion.parm"
        ours.write_text(defaults_text(parameter_plan(self.scenario, self.ardupilot_avoidance)))
        defaults = [*defaults, ours]
        o = self.scenario.origin
        argv = [str(self.binary.resolve()), "--model", "+" if self.vehicle == "copter" else "plane",
                "--speedup", f"{self.speedup:g}", "--defaults", ",".join(str(Path(d).resolve()) for d in defaults),
                f"-I{_free_instance()}", "--home", f"{o.lat_deg:.7f},{o.lon_deg:.7f},{o.alt_m:g},{self.plan.home_heading_deg:.1f}",
                "--serial0", f"tcpclient:127.0.0.1:{self.gcs.port}", "--serial1",
                f"tcpclient:127.0.0.1:{daemon_port}", "--serial2", "none", "-w"]
        sitl_dir = self.work_dir / "sitl"
        sitl_dir.mkdir()
        self.sitl_argv = argv
        self.sitl = Process("sitl", argv, self._env, sitl_dir)

    def parameter_plan(self) -> list[ParamChoice]:
        return parameter_plan(self.scenario, self.ardupilot_avoidance)

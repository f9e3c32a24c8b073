"""``companion sitl SCENARIO.toml --px4 PATH``: a copter scenario flown beside a real PX4 SITL binary (SIH physics,
no Gazebo) and the daemon's ``--autopilot px4`` path (MAVSDK).

:class:`Px4SitlRun` is PX4's :class:`companion.sitl.flight.ScenarioFlight`: how its binary is started and linked,
and which parameters it sets; the mission's numbering (no home item) and the modes are the autopilot model's
(:mod:`companion.protocol.autopilots`); the rest is the harness's, as beside ArduPilot (docs/real_sitl.md).
"""

from __future__ import annotations

from pathlib import Path

from companion.sitl.flight import ScenarioFlight
from companion.sitl.ground_station import UdpGroundStation
from companion.sitl.plans import ParamChoice, px4_parameter_plan
from companion.sitl.processes import Process, SitlError, free_instances

#: PX4 SITL's UDP ports for instance 0 (px4-rc.mavlink; instance N adds N): its GCS link listens on 18570 (we send
#: from 14550), its onboard/API link sends to 14540 (the daemon) from 14580; also its payload, gimbal and SIH
#: display links, all bound on every interface.
PX4_GCS_LISTEN_PORT = 18570
PX4_GCS_PORT = 14550
PX4_API_PORT = 14540
PX4_UDP_PORTS = (PX4_GCS_LISTEN_PORT, PX4_GCS_PORT, PX4_API_PORT, 14580, 14280, 13030, 19450)
PX4_INSTANCES = 10  # from 10 on PX4 sends every onboard link to 14549
#: PX4 SIH airframes by scenario vehicle: (PX4_SYS_AUTOSTART, PX4_SIM_MODEL)
PX4_AIRFRAMES = {"copter": (10040, "sihsim_quadx")}


class Px4SitlRun(ScenarioFlight):
    """One scenario beside a PX4 SITL binary (SIH physics, no Gazebo) and the daemon's ``--autopilot px4`` path.

    PX4 is started with ``PX4_SYS_AUTOSTART`` (SIH quadrotor) and ``PX4_HOME_*`` at the scenario's origin, in a
    fresh working directory (its ``parameters.bson``), ``-i`` a free instance: its GCS link listens on
    UDP 18570 + N (the harness is the ground station there, from 127.0.0.1:14550 + N), its onboard link sends to
    14540 + N (the daemon, MAVSDK ``udpin://127.0.0.1:14540+N``). Parameters are PARAM_SET after boot
    (:func:`px4_parameter_plan`, integers bytewise); the mission is numbered from 0 with no home item; the
    vehicle is put in MISSION and armed; the rest (the clock, ADS-B on the GCS link, truth, the end) is
    :class:`ScenarioFlight`'s, as for :class:`companion.sitl.real.RealSitlRun`."""

    autopilot = "px4"
    flag = "--px4"
    label = "px4-sitl"
    extra_params = ("MAV_SYS_ID",)

    def open_links(self) -> str:
        for instance in free_instances(lambda i: [p + i for p in PX4_UDP_PORTS], PX4_INSTANCES):
            try:
                # PX4 SITL's rcS sets MAV_SYS_ID to instance + 1
                self.gcs = UdpGroundStation(self.vehicle, self.autopilot, PX4_GCS_PORT + instance,
                                            PX4_GCS_LISTEN_PORT + instance, (instance + 1, 1))
            except OSError:
                continue  # taken since it was checked: another run
            self.instance = instance
            return f"udpin://127.0.0.1:{PX4_API_PORT + instance}"
        raise SitlError(f"no free PX4 instance 0..{PX4_INSTANCES - 1}: UDP ports "
                        f"{', '.join(f'{p}+N' for p in PX4_UDP_PORTS)} are taken for each")

    @property
    def romfs(self) -> Path:
        return px4_romfs(self.binary)

    def start_sitl(self) -> None:
        if self.vehicle not in PX4_AIRFRAMES:
            raise SitlError(f"--px4: the harness flies PX4's SIH {', '.join(PX4_AIRFRAMES)} only, and "
                            f"{self.scenario_path.name} flies a {self.vehicle}")
        if not self.romfs.is_dir():
            raise SitlError(f"--px4 {self.binary}: no ROMFS at {self.romfs} (the build's etc/)")
        autostart, model = PX4_AIRFRAMES[self.vehicle]
        o = self.scenario.origin
        env = {"PX4_SYS_AUTOSTART": str(autostart), "PX4_SIMULATOR": "sihsim", "PX4_SIM_MODEL": model,
               "PX4_HOME_LAT": f"{o.lat_deg:.7f}", "PX4_HOME_LON": f"{o.lon_deg:.7f}", "PX4_HOME_ALT": f"{o.alt_m:g}"}
        if self.speedup != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = f"{self.speedup:g}"
        sitl_dir = self.work_dir / "px4"
        sitl_dir.mkdir()
        argv = [str(self.binary.resolve()), "-d", "-w", str(sitl_dir), "-i", str(self.instance),
                str(self.romfs.resolve())]
        self.sitl_argv = [f"{k}={v}" for k, v in env.items()] + argv
        self.sitl = Process("px4", argv, {**self._env, **env}, sitl_dir)

    def parameter_plan(self) -> list[ParamChoice]:
        return px4_parameter_plan(self.scenario)


def px4_romfs(binary: Path) -> Path:
    """PX4 SITL's ROMFS, ``etc`` beside the build's ``bin/px4``."""
    return Path(binary).resolve().parent.parent / "etc"

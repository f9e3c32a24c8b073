"""A scenario flown beside a real SITL binary: what ArduPilot's run (:class:`companion.sitl.real.RealSitlRun`) and
PX4's (:class:`companion.sitl.real_px4.Px4SitlRun`) share. Each of those says how it starts its binary and links
(``open_links``, ``start_sitl``) and which parameters it sets (``parameter_plan``); the rest is here.

Theory of operation
-------------------
:class:`BinarySitlRun` plays the two parts a test pilot plays around a SITL: the ground
station and the world. It owns no autopilot logic; everything it learns comes from
MAVLink, everything it asks for goes through MAVLink, in the autopilot's encoding
(:mod:`companion.protocol.autopilots`). This module takes the vehicle up to armed in AUTO;
:mod:`companion.sitl.flight` flies the scenario and sums it up.

Set-up, in ArduPilot's order: heartbeats on the ground-station link; HEARTBEAT and
GLOBAL_POSITION_INT at 10 Hz and MISSION_CURRENT at 2 Hz by SET_MESSAGE_INTERVAL (on that
link only: the daemon's port keeps its defaults, the ADS-B stream rate included, which the
daemon must ask for itself); the parameters of the run's ``parameter_plan``
(:mod:`companion.sitl.plans`), each read back first, so a name the firmware does not have
(``WP_SPD`` on 4.6, ``WPNAV_SPEED`` on 4.7) is reported "absent" and its alternative used;
the mission (MISSION_COUNT, then one MISSION_ITEM_INT per MISSION_REQUEST(_INT), until
MISSION_ACK) built by :func:`companion.sitl.plans.build_mission`: home (where the autopilot
numbers it as item 0), NAV_TAKEOFF to the scenario start's altitude, a run-in (copter: a
point ``RUN_IN_COPTER_M`` behind the start on the first leg's line; plane: a turn point
beyond the take-off climb-out and a point ``RUN_IN_PLANE_M`` behind the start, the plane
taking off away from the leg so that it can turn round onto it), the start, the scenario's
waypoints. Then the daemon must report the new mission (``[mission] count=``), the vehicle
is put in AUTO and armed (retried until the pre-arm checks pass; a copter may arm and take
off in AUTO with ``AUTO_OPTIONS`` = 3).
"""

from __future__ import annotations

import math
import os
import re
import sys
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

from companion.config.scenario import Scenario, load_scenario
from companion.core import frames
from companion.protocol import MissionCount, ParamRequestRead, autopilots
from companion.protocol import constants as C
from companion.sitl.ground_station import GroundStation
from companion.sitl.plans import ParamChoice, ParamResult, build_mission
from companion.sitl.processes import Process, SitlError, python_module

#: the daemon's stdout when it holds a mission: "[mission] count=N" (first) or "[mission_changed] ... N item(s)"
_MISSION_RE = re.compile(r"\[mission(?:_changed)?\].*?(?:count=(\d+)|(\d+) item)")
POSITION_RATE_HZ = 10.0
BOOT_TIMEOUT_S = 60.0  # wall: the binary up and its first heartbeat
PARAM_TIMEOUT_S = 3.0
MISSION_TIMEOUT_S = 20.0
DAEMON_MISSION_TIMEOUT_S = 30.0
ARM_TIMEOUT_S = 180.0  # autopilot time: EKF and GPS settle (about 30 s), pre-arm checks pass
STOP_TIMEOUT_S = 10.0
#: sim-time allowance between arming and t = 0 beyond the run-in path flown at speed.
APPROACH_MARGIN_S = 240.0


@dataclass
class BinarySitlRun:
    """One scenario beside one SITL binary and the daemon (see the module docstring). What differs between
    ArduPilot and PX4 (the links, the start, the parameters) is a subclass's; the mission's numbering and the
    modes are the autopilot model's (:func:`companion.protocol.autopilots.autopilot`)."""

    autopilot: ClassVar[str]  # the daemon's --autopilot, and the mode names
    flag: ClassVar[str]  # the command-line flag that names the binary
    label: ClassVar[str]  # the summary's "autopilot"
    #: read with the plan's parameters (the system id, ...)
    extra_params: ClassVar[tuple[str, ...]]

    scenario_path: Path
    binary: Path
    speedup: float = 1.0
    resolver: str | None = None
    log_dir: Path | None = None
    defaults: list[Path] | None = None  # this and the next: RealSitlRun's (here, both runs take one argument list)
    ardupilot_avoidance: bool = False
    daemon_config: Path | None = None
    quiet: bool = True
    scenario: Scenario = field(init=False)

    def __post_init__(self):
        self.scenario_path = Path(self.scenario_path)
        self.binary = Path(self.binary)
        self.scenario = load_scenario(self.scenario_path)
        self.resolver = self.resolver or self.scenario.resolver.mode
        self._tmp = tempfile.TemporaryDirectory(prefix=f"companion-{self.autopilot}-")
        self.work_dir = Path(self._tmp.name)
        self.log_dir = Path(self.log_dir) if self.log_dir else self.work_dir / "logs"
        self.origin = frames.Origin.from_degrees(self.scenario.origin.lat_deg, self.scenario.origin.lon_deg,
                                                 self.scenario.origin.alt_m)
        self.vehicle = self.scenario.ownship.vehicle
        self.model = autopilots.autopilot(self.autopilot, self.vehicle)
        self.plan = build_mission(self.scenario, self.model.home_is_item_0)
        self.gcs: GroundStation | None = None
        self.sitl: Process | None = None
        self.daemon: Process | None = None
        self.param_results: list[ParamResult] = []
        self.sitl_argv: list[str] = []
        self.t0_boot_s: float | None = None
        self.end_boot_s: float | None = None
        self.reached = False
        self._next_adsb_t = 0.0
        self._daemon_started = math.inf
        self._env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.events: list[str] = []

    # --- processes ---------------------------------------------------------------------

    def _say(self, text: str) -> None:
        self.events.append(text)
        if not self.quiet:
            print(f"companion: sitl: {text}", file=sys.stderr, flush=True)

    def _wall(self, autopilot_s: float) -> float:
        """Wall seconds to allow for ``autopilot_s`` of autopilot time (the SITL may run slower than asked)."""
        return autopilot_s / self.speedup * 1.5 + 10.0

    def start_daemon(self, connect: str) -> None:
        self._daemon_started = time.time() - 1.0
        limit = self.scenario.time_limit_s() + APPROACH_MARGIN_S + ARM_TIMEOUT_S + self.plan.run_in_path_m
        argv = python_module("companion.cli") + [
            "run", "--config", str(self.daemon_config or self.scenario_path), "--connect", connect,
            "--log-dir", str(self.log_dir), "--resolver", self.resolver, "--autopilot", self.autopilot,
            "--duration", f"{self._wall(limit) + 60:g}"]
        self.daemon = Process("daemon", argv, self._env)
        self.daemon.wait_line(f"on {connect}", 30.0)

    def open_links(self) -> str:
        """Open the ground station's link (``self.gcs``); returns the daemon's --connect."""
        raise NotImplementedError

    def start_sitl(self) -> None:
        """Start the binary (``self.sitl``, ``self.sitl_argv``) linked to the ground station and the daemon."""
        raise NotImplementedError

    def start(self) -> None:
        self.start_daemon(self.open_links())
        self.start_sitl()
        self.gcs.accept(BOOT_TIMEOUT_S, lambda: self.sitl.alive)
        self.wait(lambda: self.gcs.heartbeat is not None, BOOT_TIMEOUT_S, "the SITL's first heartbeat")
        if self.gcs.heartbeat.type != C.MAV_TYPES[self.vehicle]:
            raise SitlError(f"{self.flag} {self.binary}: its heartbeat says MAV_TYPE {self.gcs.heartbeat.type}, "
                            f"not a {self.vehicle} ({C.MAV_TYPES[self.vehicle]}) as the scenario flies")
        deadline = time.monotonic() + 30.0
        while len(self.gcs.positions) < 2:
            if time.monotonic() > deadline:
                raise SitlError("timed out (30 s) waiting for GLOBAL_POSITION_INT from the SITL")
            for msg_id, rate in ((0, POSITION_RATE_HZ), (33, POSITION_RATE_HZ), (42, 2.0)):
                self.gcs.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate)
            self.pump(2.0)
        self.set_parameters()
        daemon_lines = len(self.daemon.lines)
        self.upload_mission()
        self.wait_daemon_mission(daemon_lines)
        self.arm_in_auto()

    def stop(self) -> None:
        for proc in (self.daemon, self.sitl):
            if proc is not None:
                proc.stop(STOP_TIMEOUT_S)
        if self.gcs is not None:
            self.gcs.close()

    def cleanup(self) -> None:
        self._tmp.cleanup()

    def pump(self, seconds: float = 0.0) -> None:
        end = time.monotonic() + seconds
        while True:
            self.gcs.poll()
            if self.sitl is not None and not self.sitl.alive:
                raise SitlError(f"the SITL exited (status {self.sitl.proc.returncode}); output: "
                                f"{' | '.join(self.sitl.lines[-5:])}")
            if time.monotonic() >= end:
                return
            time.sleep(0.005)

    def wait(self, predicate, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                raise SitlError(f"timed out ({timeout_s:g} s) waiting for {what}")
            self.pump(0.01)

    # --- set-up ------------------------------------------------------------------------

    def read_params(self, names: list[str]) -> dict[str, float]:
        """The values of those of ``names`` the firmware has (unknown names get no answer: absent)."""
        found: dict[str, float] = {}
        for _ in range(3):
            missing = [n for n in names if n not in found]
            if not missing:
                break
            for n in missing:
                self.gcs.params.pop(n, None)
                self.gcs.send(ParamRequestRead(target_system=self.gcs.autopilot_ids[0],
                                                   target_component=self.gcs.autopilot_ids[1], param_id=n, param_index=-1))
            deadline = time.monotonic() + PARAM_TIMEOUT_S / 3
            while time.monotonic() < deadline and any(n not in self.gcs.params for n in missing):
                self.pump(0.01)
            found.update({n: self.gcs.params[n] for n in missing if n in self.gcs.params})
        return found

    def set_param(self, name: str, value: float, integer: bool = False) -> None:
        for _ in range(5):
            self.gcs.params.pop(name, None)
            self.gcs.param_set(name, value, integer)
            deadline = time.monotonic() + PARAM_TIMEOUT_S / 3
            while time.monotonic() < deadline and name not in self.gcs.params:
                self.pump(0.01)
            got = self.gcs.params.get(name)
            if got is not None and abs(got - value) <= 1e-3 * max(1.0, abs(value)):
                return
        raise SitlError(f"the SITL did not take {name} = {value:g} (it answers {self.gcs.params.get(name)})")

    def parameter_plan(self) -> list[ParamChoice]:
        """What this run sets on the autopilot (:mod:`companion.sitl.plans`)."""
        raise NotImplementedError

    def set_parameters(self) -> None:
        plan = self.parameter_plan()
        known = self.read_params(sorted({n for p in plan for n in p.names} | set(self.extra_params)))
        for choice in plan:
            name = next((n for n in choice.names if n in known), None)
            if name is None:
                if choice.required:
                    raise SitlError(f"this firmware has none of {', '.join(choice.names)} ({choice.what})")
                self.param_results.append(ParamResult(choice.what, None, None, tried=choice.names))
                continue
            value = choice.values[choice.names.index(name)]
            if abs(known[name] - value) > 1e-3 * max(1.0, abs(value)):  # the defaults file did not hold: set it
                self.set_param(name, value, choice.integer)
            self.param_results.append(ParamResult(choice.what, name, value, known[name], choice.names))
        if self.vehicle == "plane" and known.get("ARSPD_TYPE", 1) == 0 and "ARSPD_USE" in known:
            self.set_param("ARSPD_USE", 0)  # no airspeed sensor: fly on the synthetic airspeed
            self.param_results.append(ParamResult("no airspeed sensor", "ARSPD_USE", 0, known["ARSPD_USE"]))
        sysid = next((known[n] for n in ("SYSID_THISMAV", "MAV_SYSID", "MAV_SYS_ID") if n in known), None)
        if sysid is not None and int(sysid) != self.gcs.autopilot_ids[0]:
            raise SitlError(f"the SITL's system id is {int(sysid)}, not {self.gcs.autopilot_ids[0]}")
        for r in self.param_results:
            self._say(f"param {r.name} = {r.value:g} (read back {r.before:g}; {r.what})"
                      if r.name else f"param {'/'.join(r.tried)}: absent ({r.what})")

    def upload_mission(self) -> None:
        items = self.plan.items
        gcs = self.gcs
        gcs.mission_ack = None
        gcs.mission_requests.clear()
        deadline = time.monotonic() + MISSION_TIMEOUT_S
        sent_count = -math.inf
        served = 0
        while gcs.mission_ack is None or gcs.mission_ack.type != 0:
            now = time.monotonic()
            if now > deadline:
                ack = gcs.mission_ack.type if gcs.mission_ack is not None else None
                raise SitlError(f"mission upload of {len(items)} items not acknowledged (MISSION_ACK {ack})")
            if gcs.mission_ack is not None and gcs.mission_ack.type != 0:
                raise SitlError(f"the SITL refused the mission: MISSION_ACK type {gcs.mission_ack.type}; "
                                f"{gcs.last_text() or ''}")
            if not gcs.mission_requests and now - sent_count > 1.0:
                gcs.send(MissionCount(target_system=gcs.autopilot_ids[0], target_component=gcs.autopilot_ids[1],
                                       count=len(items), mission_type=0))
                sent_count = now
            while served < len(gcs.mission_requests):
                seq = gcs.mission_requests[served]
                served += 1
                if 0 <= seq < len(items):
                    gcs.send(replace(items[seq], target_system=gcs.autopilot_ids[0]))
            self.pump(0.01)
        self._say(f"mission: {len(items)} items, start point item {self.plan.start_seq}, "
                  f"final waypoint item {self.plan.last_seq}")

    def wait_daemon_mission(self, since_line: int) -> None:
        """The daemon must hold the uploaded mission before the vehicle flies it."""
        deadline = time.monotonic() + DAEMON_MISSION_TIMEOUT_S
        while time.monotonic() < deadline:
            for line in self.daemon.lines[since_line:]:
                found = _MISSION_RE.search(line)
                if found:
                    count = int(found.group(1) or found.group(2))
                    if count >= len(self.scenario.ownship.waypoints) + 2:
                        self._say(f"daemon has the mission ({line.strip()})")
                        return
            if not self.daemon.alive:
                break
            self.pump(0.05)
        raise SitlError(f"the daemon did not report the uploaded mission within {DAEMON_MISSION_TIMEOUT_S:g} s; "
                        f"its output: {' | '.join(self.daemon.lines[-5:])}")

    def arm_in_auto(self) -> None:
        gcs = self.gcs
        auto = gcs.daa_modes["AUTO"]
        deadline = time.monotonic() + self._wall(ARM_TIMEOUT_S)
        next_try = 0.0
        while not (gcs.armed and gcs.mode == auto):
            now = time.monotonic()
            if now > deadline:
                raise SitlError(f"could not arm in AUTO within {ARM_TIMEOUT_S:g} s of autopilot time (mode "
                                f"{gcs.mode_name(gcs.mode)}, armed {gcs.armed}); last pre-arm message: "
                                f"{gcs.last_text('PreArm') or gcs.last_text('Arm') or '-'}")
            if now >= next_try:
                next_try = now + max(0.5, 2.0 / self.speedup)
                if gcs.mode != auto:
                    gcs.set_mode("AUTO")
                elif not gcs.armed:
                    gcs.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            self.pump(0.02)
        self._say(f"armed in {gcs.mode_name(auto)} at boot {gcs.boot_s:.1f} s")

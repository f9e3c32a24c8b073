"""The daemon's MAVLink session with one autopilot: records in, records out. Pure.

Theory of operation
-------------------
:class:`Session` is the whole daemon minus I/O, in the manner of h11: the shell feeds it
every decoded message (:meth:`Session.handle`) and calls :meth:`Session.tick` and
:meth:`Session.decide` with the wall clock; each returns the records to send to the
autopilot. It

* says who it is (HEARTBEAT as MAV_TYPE_ONBOARD_CONTROLLER, once a second of wall time);
* finds the autopilot from its heartbeat (the first system whose heartbeat names a real
  autopilot, or the configured system id), asks for the streams it needs with
  SET_MESSAGE_INTERVAL, reads AVD_ENABLE / AVD_F_ACTION / AVD_F_RCVRY and ADSB_TYPE and
  downloads the mission (MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT ...
  -> MISSION_ACK), each with retries;
* makes sure traffic reaches it: it asks what ADSB_VEHICLE interval the autopilot sends it
  (MAV_CMD_GET_MESSAGE_INTERVAL; ArduCopter's default on a telemetry port is 0), raises it to
  ``adsb_rate_hz`` when it is lower or off (a higher rate the user set is kept), asks again,
  and says loudly (``adsb_stream_off``) when the autopilot still sends none on this link; it
  says so too when ADS-B is disabled on the autopilot (``adsb_disabled``), and when no report
  has come for ``adsb_silence_s`` while armed (``adsb_silent``, once per silence);
* follows the mission as it changes: read again when MISSION_CURRENT's total changes and
  every ``mission_poll_s`` (an upload after start-up, a new one in flight, a cleared one; a
  changed mission is ``mission_changed``), and says every ``NO_MISSION_PERIOD_S`` while the
  vehicle is armed with no mission to protect (``no_mission``);
* notices the autopilot going silent (no heartbeat for ``heartbeat_timeout_s`` of wall
  time: commands stop) and coming back, and a reboot (``time_boot_ms`` going backwards:
  everything is asked for again and guidance starts over);
* keeps the traffic table (ADSB_VEHICLE from anyone, GLOBAL_POSITION_INT from systems
  other than the autopilot) and the ownship fix (the autopilot's GLOBAL_POSITION_INT);
* runs :class:`~companion.daemon.guidance.Guidance` whenever something new arrived.

The shell reports its own stalls (:meth:`Session.stalled`: a loop turn that came more than
0.75 s late): whatever was commanded before is judged again from scratch, as after a silence.

Clocks. Link health is wall time. Everything about flight (track ages, command rates,
guidance timeouts) is the autopilot's clock, ``time_boot_ms`` of its latest message
extrapolated by wall time for at most a second, so a SITL run at ``--speedup K`` sees the
same behaviour in simulated time. Messages that make no sense are counted in
:attr:`Session.counters` and dropped; nothing received raises.

Layout. The parts with state of their own are beside it: the requests repeated until answered in
:mod:`~companion.daemon.requests`, the mission download and the mission's conversion for guidance in
:mod:`~companion.daemon.mission`, the ADS-B feed checks in :mod:`~companion.daemon.adsb_feed`. What
stays here (some 570 lines, 50 of them this docstring) is one file because it is the one place that
routes each message to its part and keeps what they all share: the clocks, the link's health, the
autopilot's identity, the counters and the events; split further, a message's path from the link to
guidance would run through several files.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from dataclasses import dataclass

from companion.core import frames
from companion.daemon.adsb_feed import ADSB_VEHICLE_ID, AdsbFeed
from companion.daemon.guidance import Guidance, GuidanceConfig, OwnshipFix, Phase
from companion.daemon.mission import MissionDownload, mission_key, protects_a_mission, route_items
from companion.daemon.requests import Request, Requests
from companion.daemon.traffic import TrafficTable
from companion.protocol import (
    AdsbVehicle,
    CommandAck,
    CommandLong,
    GlobalPositionInt,
    Heartbeat,
    HomePosition,
    Inbound,
    MessageInterval,
    MissionAck,
    MissionCount,
    MissionCurrent,
    MissionItemInt,
    MissionItemReached,
    ParamRequestRead,
    ParamValue,
    StatusText,
    message_id,
)
from companion.protocol import constants as C
from companion.protocol.autopilots import autopilot

#: MAV_TYPEs that are not autopilots (GCS, onboard controller, gimbal, ADS-B, camera, ...).
NOT_AUTOPILOT_TYPES = frozenset({6, 18, 26, 27, 30, 31})
MAV_AUTOPILOT_INVALID = 8
#: How often (wall time) the vehicle being armed with no mission to protect is said again.
NO_MISSION_PERIOD_S = 30.0
#: Decisions are at least this far apart in autopilot time (10 Hz, the position rate), unless a report
#: of the threat being avoided arrives (decided at once): a flood of traffic cannot make the daemon
#: decide per message.
MIN_DECISION_INTERVAL_S = 0.1
DECISION_SLACK_S = 0.005


@dataclass(frozen=True, kw_only=True)
class SessionConfig:
    system_id: int = 1
    component_id: int = 191
    autopilot_system_id: int = 0  # 0: the first autopilot heard
    heartbeat_timeout_s: float = 3.0
    position_rate_hz: float = 10.0
    request_timeout_s: float = 1.5  # wall time before a request is repeated
    request_retries: int = 5
    onboard_avoidance: str = "warn"  # warn | refuse | ignore
    own_icao: int | None = None
    stale_s: float = 5.0
    max_tracks: int = 100
    cooperative_traffic: bool = True
    adsb_rate_hz: float = 25.0  # ADSB_VEHICLE at least this often: ArduPilot sends one aircraft of its list
    # (ADSB_LIST_MAX, 25 by default) per tick, each at most once a second
    adsb_silence_s: float = 60.0  # armed this long (autopilot time) without a report: said; 0 never
    mission_poll_s: float = 10.0  # the mission is read again this often (wall time)


class Session:
    """See the module docstring."""

    def __init__(self, config: SessionConfig, guidance_config: GuidanceConfig, resolver,
                 origin: frames.Origin | None = None):
        self.config = config
        self.guidance_config = guidance_config
        self.resolver = resolver
        self.fixed_origin = origin
        self.origin: frames.Origin | None = origin
        self.counters: Counter = Counter()
        self.events: list[dict] = []
        self.fatal: str | None = None
        self.target: tuple[int, int] | None = None
        self.vehicle = guidance_config.vehicle
        # ArduPilot counts home as mission item 0, PX4 does not; each has its own ADS-B avoidance to check.
        self.autopilot = autopilot(guidance_config.autopilot, guidance_config.vehicle)
        self.params: dict[str, float | None] = {}
        self.mission_items: list[MissionItemInt] | None = None
        self.home_alt_amsl_m: float | None = None
        self.guidance: Guidance | None = None
        self.traffic: TrafficTable | None = None
        #: Our ICAO address: the config's, else the autopilot's (:meth:`_own_address`); None: not known.
        self.own_icao = config.own_icao
        self.fix: OwnshipFix | None = None
        self.alive = False
        self.armed = False
        self._had_fix = False
        self._last_heartbeat_wall: float | None = None
        self._next_heartbeat_wall = 0.0
        self._boot_s: float | None = None
        self._boot_wall = 0.0
        # what we ask the autopilot for, repeated until answered
        self._streams = Requests()  # message id -> SET_MESSAGE_INTERVAL
        self._param_requests = Requests()  # parameter name -> PARAM_REQUEST_READ
        self._download: MissionDownload | None = None
        self._next_mission_poll_wall = math.inf
        self._next_no_mission_wall = 0.0
        self._adsb = AdsbFeed(rate_hz=config.adsb_rate_hz, silence_s=config.adsb_silence_s,
                              stream_setting=self.autopilot.adsb_stream_setting, streams=self._streams,
                              event=self._event, blind=self._blind)
        self._dirty = False
        self._triggers: set = set()
        self._last_decision_s = -math.inf
        self._last_total: int | None = None
        self._pending_out: list = []

    # --- clocks ------------------------------------------------------------------------

    def autopilot_time_s(self, wall_s: float) -> float | None:
        if self._boot_s is None:
            return None
        return self._boot_s + min(max(wall_s - self._boot_wall, 0.0), 1.0)

    def _stamp(self, time_boot_ms: int, wall_s: float) -> list:
        boot = time_boot_ms / 1000.0
        out: list = []
        if self._boot_s is not None and boot < self._boot_s - 1.0:
            out += self._rebooted(wall_s, boot)
        if self._boot_s is None or boot >= self._boot_s:
            self._boot_s, self._boot_wall = boot, wall_s
        return out

    # --- input -------------------------------------------------------------------------

    def handle(self, inbound: Inbound, wall_s: float) -> list:
        """React to one message; never raises on what it is sent."""
        try:
            return self._handle(inbound, wall_s)
        except Exception as exc:  # noqa: BLE001 - nothing a peer sends may stop the daemon; counted by kind
            self.counters["handler_errors"] += 1
            self.counters[f"handler_error:{type(exc).__name__}"] += 1
            return []

    def _handle(self, inbound: Inbound, wall_s: float) -> list:
        rec, sysid, compid = inbound.record, inbound.system_id, inbound.component_id
        self.counters["received"] += 1
        if (sysid, compid) == (self.config.system_id, self.config.component_id):
            self.counters["own_echo"] += 1
            return []
        if isinstance(rec, AdsbVehicle):
            self.counters["adsb"] += 1
            if self.traffic is not None and self._boot_s is not None:
                now = self.autopilot_time_s(wall_s)
                self._adsb.report(now)
                if self.traffic.ingest_adsb(rec, now):
                    self._dirty = True
                    self._triggers.add(("adsb", rec.icao_address))
            else:  # not a drop: nothing to judge it against yet
                self.counters["adsb_before_autopilot" if self.target is None else "adsb_before_fix"] += 1
            return []
        if isinstance(rec, Heartbeat):
            return self._heartbeat(rec, sysid, compid, wall_s)
        if self.target is None or sysid != self.target[0]:
            if isinstance(rec, GlobalPositionInt) and self.traffic is not None and self._boot_s is not None:
                if self.traffic.ingest_position(sysid, rec, self.autopilot_time_s(wall_s)):
                    self._dirty = True
            else:
                self.counters["not_from_autopilot"] += 1
            return []
        if compid != self.target[1] and not isinstance(rec, (CommandAck, StatusText)):
            self.counters["other_component"] += 1
            return []
        out: list = []
        if isinstance(rec, GlobalPositionInt):
            out += self._stamp(rec.time_boot_ms, wall_s)
            out += self._position(rec, wall_s)
        elif isinstance(rec, MissionCurrent):
            self._mission_current(rec, wall_s)
        elif isinstance(rec, MissionItemReached):
            if self.guidance is not None:
                self.guidance.on_item_reached(rec.seq)
        elif isinstance(rec, MessageInterval):
            self._adsb.message_interval(rec, wall_s)
        elif isinstance(rec, HomePosition):
            self.home_alt_amsl_m = rec.alt_m
            if self.origin is None:
                self._set_origin(frames.Origin.from_degrees(rec.lat_deg, rec.lon_deg, rec.alt_m))
        elif isinstance(rec, CommandAck):
            out += self._ack(rec, wall_s)
        elif isinstance(rec, ParamValue):
            self._param(rec)
        elif isinstance(rec, (MissionCount, MissionItemInt)):
            out += self._mission_transfer(rec, wall_s)
        elif isinstance(rec, MissionAck):
            pass
        elif hasattr(rec, "time_boot_ms"):
            out += self._stamp(rec.time_boot_ms, wall_s)
        return out

    def _heartbeat(self, rec: Heartbeat, sysid: int, compid: int, wall_s: float) -> list:
        if rec.type in NOT_AUTOPILOT_TYPES or rec.autopilot == MAV_AUTOPILOT_INVALID:
            return []
        if self.target is None:
            wanted = self.config.autopilot_system_id
            if wanted and sysid != wanted:
                return []
            self.target = (sysid, compid)
            self._event(wall_s, "autopilot_found", system=sysid, component=compid, mav_type=rec.type,
                        autopilot=rec.autopilot)
            if rec.type == C.MAV_TYPE_FIXED_WING and self.vehicle != "plane" or \
                    rec.type == C.MAV_TYPE_QUADROTOR and self.vehicle != "copter":
                self._event(wall_s, "vehicle_type_mismatch", configured=self.vehicle, mav_type=rec.type)
            self._start_requests(wall_s)
        if (sysid, compid) != self.target:
            return []
        out: list = []
        self._last_heartbeat_wall = wall_s
        self.armed = bool(rec.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED)
        if not self.alive:
            self.alive = True
            if self.counters["link_lost"]:
                # Nothing from before the silence is trusted: wait for a fresh fix and mission state
                # (whose timestamps also tell whether the autopilot rebooted meanwhile).
                self.fix = None
                if self.guidance is not None:
                    self.guidance.stale()
                self._event(wall_s, "autopilot_back")
                out.append(StatusText(severity=C.MAV_SEVERITY_NOTICE, text="DAA: autopilot back"))
        if self.guidance is not None:
            out += self.guidance.on_heartbeat(rec.custom_mode, self.armed, self.autopilot_time_s(wall_s) or 0.0)
        return out

    def _position(self, rec: GlobalPositionInt, wall_s: float) -> list:
        if rec.lat_deg == 0 and rec.lon_deg == 0 and not self._had_fix:
            self.counters["own_position_before_fix"] += 1  # what an autopilot sends before its first GPS fix
            return []
        if not (-90 <= rec.lat_deg <= 90 and -180 <= rec.lon_deg <= 180) or (rec.lat_deg == 0 and rec.lon_deg == 0):
            self.counters["bad_own_position"] += 1
            return []
        self._had_fix = True
        if self.origin is None:
            self._set_origin(frames.Origin.from_degrees(rec.lat_deg, rec.lon_deg, rec.alt_m - rec.relative_alt_m))
        if self.traffic is None:
            self._make_traffic()
        self.traffic.set_ownship(rec.lat_deg, rec.lon_deg)
        n, e, a = frames.geodetic_to_local(math.radians(rec.lat_deg), math.radians(rec.lon_deg), rec.alt_m,
                                           self.origin)
        heading = math.radians(rec.heading_deg) if rec.heading_deg is not None else \
            math.atan2(rec.velocity_east_m_s, rec.velocity_north_m_s)
        self.fix = OwnshipFix(t_s=rec.time_boot_ms / 1000.0, north_m=float(n), east_m=float(e), alt_m=float(a), velocity_north_m_s=rec.velocity_north_m_s,
                              velocity_east_m_s=rec.velocity_east_m_s, climb_m_s=-rec.velocity_down_m_s, heading_rad=heading)
        self._dirty = True
        return []

    def _mission_current(self, rec: MissionCurrent, wall_s: float) -> None:
        # total (MAVLink 2 extension): items without home; 0 = not supported, UINT16_MAX = no mission.
        # A mission upload shows as a change of total: read it again (once per change).
        changed = rec.total != self._last_total
        self._last_total = rec.total
        if changed and self.mission_items is not None and rec.total not in (0, 65535) \
                and rec.total != len(self.mission_items) - self.autopilot.first_item_seq and self._download is None:
            self._event(wall_s, "mission_total_changed", total=rec.total)
            self._begin_download(wall_s)
        if self.guidance is not None:
            self.guidance.on_mission_current(rec.seq, rec.mission_state)

    def _ack(self, rec: CommandAck, wall_s: float) -> list:
        if rec.target_system not in (0, self.config.system_id) or \
                rec.target_component not in (0, self.config.component_id):
            return []
        if rec.command == C.MAV_CMD_SET_MESSAGE_INTERVAL:
            # acks do not say which message: the oldest outstanding one is answered
            msg_id = self._streams.answer_oldest_sent()
            if msg_id is not None:
                if rec.result != C.MAV_RESULT_ACCEPTED:
                    self._event(wall_s, "stream_refused", message_id=msg_id, result=rec.result)
                if msg_id == ADSB_VEHICLE_ID:
                    self._adsb.check_interval(msg_id)  # what does it send now?
            return []
        if rec.command == C.MAV_CMD_GET_MESSAGE_INTERVAL:
            if rec.result != C.MAV_RESULT_ACCEPTED:
                self._adsb.interval_refused()
            return []
        if self.guidance is not None:
            return self.guidance.on_ack(rec.command, rec.result, self.autopilot_time_s(wall_s) or 0.0)
        return []

    def _param(self, rec: ParamValue) -> None:
        name = rec.param_id
        if name in self._param_requests:
            del self._param_requests[name]
        if self.params.get(name) == rec.param_value:
            return  # a repeated answer is not news; a changed value (ArduPilot broadcasts every PARAM_SET) is
        if name in self.autopilot.avoidance_params:
            self.params[name] = rec.param_value
            self._check_avoidance()
        elif name == "ADSB_LIST_RADIUS":
            self.params[name] = rec.param_value
            self._adsb.list_radius(rec.param_value, self.resolver.params.detection_range_m)
        elif name in self.autopilot.adsb_params:
            self.params[name] = rec.param_value
            self._adsb.receiver(name, rec.param_value)
        elif name == self.autopilot.address_param:
            self.params[name] = rec.param_value
            self._own_address(name, int(rec.param_value))

    def _own_address(self, name: str, address: int) -> None:
        """The address the autopilot's ADS-B out transmits: ours when the config names none (our own reports are
        then dropped, and another UAV running this daemon agrees its vertical sense with us by it); said when
        the config names another. 0 (generated at random) and -1 (the transponder's own) say nothing here."""
        if not 0 < address <= 0xFFFFFF:
            return
        configured = self.config.own_icao
        if configured is None:
            self.own_icao = address
            if self.traffic is not None:
                self.traffic.own_icao = address
            self._event(None, "own_icao", icao=f"{address:06X}", source=name)
        elif configured != address:
            text = (f"vehicle.icao {configured:06X} is not the autopilot's {name} {address:06X}: other aircraft "
                    f"hear {address:06X}, so our own reports are not dropped and another UAV's vertical sense is "
                    f"agreed with the wrong address; keeping {configured:06X} (set vehicle.icao to {address:06X})")
            self._event(None, "own_icao_mismatch", configured=f"{configured:06X}", autopilot=f"{address:06X}", text=text)
            self._pending_out.append(StatusText(severity=C.MAV_SEVERITY_WARNING, text=f"DAA: icao != {name}"))

    def _blind(self, kind: str, text: str, short: str) -> None:
        """Traffic will not reach us: said on stdout, in the decision log and to the ground station."""
        self.counters[kind] += 1
        self._event(None, kind, text=text)
        self._pending_out.append(StatusText(severity=C.MAV_SEVERITY_WARNING, text=short))

    def adsb_status(self) -> str:
        """For the periodic summary: "disabled", "stream_off", "silent", "ok", or "unknown" (nothing said yet)."""
        return self._adsb.status(self.params.get("ADSB_TYPE"), self.counters["adsb"])

    @property
    def adsb_interval_us(self) -> int | None:
        """The ADSB_VEHICLE interval the autopilot says it sends us (MESSAGE_INTERVAL); None: not said."""
        return self._adsb.interval_us

    # --- requests ----------------------------------------------------------------------

    def _start_requests(self, wall_s: float) -> None:
        sys, comp = self.target
        interval_us = int(1e6 / self.config.position_rate_hz)
        wanted = {message_id(GlobalPositionInt): interval_us, message_id(MissionCurrent): 1_000_000,
                  message_id(HomePosition): 5_000_000}
        self._streams.clear()  # (the ADS-B feed adds its rate request to this table)
        self._streams.update(
            (m, Request(make=lambda m=m, us=us: CommandLong(target_system=sys, target_component=comp,
                                                            command=C.MAV_CMD_SET_MESSAGE_INTERVAL, confirmation=0,
                                                            param1=float(m), param2=float(us))))
            for m, us in wanted.items())
        self._param_requests = Requests(
            (name, Request(make=lambda name=name: ParamRequestRead(target_system=sys, target_component=comp,
                                                                   param_id=name, param_index=-1)))
            for name in self.autopilot.checked_params)
        self._adsb.start(self.target)
        self.params = {}
        self._begin_download(wall_s)

    def _begin_download(self, wall_s: float) -> None:
        self._download = MissionDownload(target=self.target, started_wall=wall_s)
        self._next_mission_poll_wall = wall_s + self.config.mission_poll_s

    def _mission_transfer(self, rec, wall_s: float) -> list:
        if self._download is None:
            return []
        out, complete = self._download.receive(rec, wall_s)
        return self._mission_done(wall_s) if complete else out

    def _mission_done(self, wall_s: float) -> list:
        d, self._download = self._download, None
        items = d.complete()
        ack = [d.ack()]
        if self.mission_items is not None and mission_key(items) == mission_key(self.mission_items):
            return ack  # a poll that found the same mission
        first = self.mission_items is None
        flown = self.autopilot.first_item_seq  # ArduPilot rewrites its item 0, home, when it arms: not a new mission
        news = first or mission_key(items[flown:]) != mission_key(self.mission_items[flown:])
        self.mission_items = items
        if news:
            self._event(wall_s, "mission" if first else "mission_changed", count=len(items),
                        text=None if first else f"the mission on the vehicle changed: {len(items)} item(s), following it")
        self._install_mission()
        return ack

    def _install_mission(self) -> None:
        if self.guidance is None or self.mission_items is None or self.origin is None:
            return
        items, jumps = route_items(self.mission_items, self.origin, self.home_alt_amsl_m,
                                   self.autopilot.home_is_item_0)
        self.guidance.set_mission(items, jumps=jumps)

    def _check_avoidance(self) -> None:
        """The autopilot's own ADS-B avoidance, if it would take the vehicle from us: warn, refuse or ignore."""
        policy = self.config.onboard_avoidance
        if policy == "ignore":
            return
        found = self.autopilot.onboard_avoidance(self.params, set(self._param_requests))
        if found is None:
            return
        text, fix, short, fields = found.text, found.fix, found.short, found.fields
        if policy == "refuse":
            self.fatal = text + f"; refusing to run ({fix} or onboard_avoidance = \"warn\")"
        self._event(None, "onboard_avoidance", policy=policy, text=text, **fields)
        self._pending_out.append(StatusText(severity=C.MAV_SEVERITY_WARNING, text=short))

    def _set_origin(self, origin: frames.Origin) -> None:
        self.origin = origin
        self._event(None, "origin", lat_deg=math.degrees(origin.lat_rad), lon_deg=math.degrees(origin.lon_rad),
                    alt_m=origin.alt_m)

    def _make_traffic(self) -> None:
        c = self.config
        self.traffic = TrafficTable(self.origin, self.own_icao, c.stale_s, c.max_tracks, {self.target[0]},
                                    c.cooperative_traffic)
        self.guidance = Guidance(self.guidance_config, self.resolver, self.origin, *self.target)
        self._install_mission()

    def _rebooted(self, wall_s: float, boot_s: float) -> list:
        self.counters["autopilot_reboots"] += 1
        self._event(wall_s, "autopilot_rebooted", boot_s=boot_s)
        self._boot_s = None
        self._last_decision_s = -math.inf
        if self.traffic is not None:
            self.traffic.clear()
        if self.guidance is not None:
            self.guidance.reset(boot_s, "autopilot rebooted")
        self.mission_items = None
        if self.fixed_origin is None:
            self.origin = None
            self.traffic, self.guidance = None, None
        if self.target is not None:
            self._start_requests(wall_s)
        return [StatusText(severity=C.MAV_SEVERITY_NOTICE, text="DAA: autopilot rebooted, starting over")]

    # --- output ------------------------------------------------------------------------

    def tick(self, wall_s: float) -> list:
        """Heartbeat, request retries, link health. Call often (every loop turn)."""
        out, self._pending_out = self._pending_out, []
        if wall_s >= self._next_heartbeat_wall:
            self._next_heartbeat_wall = wall_s + 1.0
            status = C.MAV_STATE_ACTIVE if self.alive else C.MAV_STATE_STANDBY
            out.append(Heartbeat(type=C.MAV_TYPE_ONBOARD_CONTROLLER, autopilot=MAV_AUTOPILOT_INVALID, base_mode=0, custom_mode=0, system_status=status, mavlink_version=3))
        if self.target is None:
            return out
        if self.alive and self._last_heartbeat_wall is not None and \
                wall_s - self._last_heartbeat_wall > self.config.heartbeat_timeout_s:
            self.alive = False
            self.counters["link_lost"] += 1
            # STATUSTEXT cannot reach a silent autopilot: stdout and the decision log say it
            self._event(wall_s, "autopilot_silent", after_s=round(wall_s - self._last_heartbeat_wall, 2),
                        phase=self.phase.value if self.phase else None,
                        text="autopilot silent: no commands until its heartbeat, a fresh fix and mission state")
            if self.guidance is not None:
                self.guidance.link_lost(self.autopilot_time_s(wall_s) or 0.0)
        if not self.alive:
            return out
        out += self._watch(wall_s)
        timeout, retries = self.config.request_timeout_s, self.config.request_retries
        for table in (self._streams, self._param_requests, self._adsb.checks):
            records, gave_up = table.repeat(wall_s, timeout, retries)
            for key in gave_up:
                self._event(wall_s, "no_answer", request=str(key))
                if table is self._adsb.checks:
                    self._adsb.no_interval_answer()
            out += records
        if self._download is not None:
            records, failed = self._download.repeat(wall_s, timeout, retries)
            if failed:
                self._event(wall_s, "mission_download_failed")
                self._download = None
            out += records
        return out

    def _watch(self, wall_s: float) -> list:
        """The mission poll, and what must be said while the vehicle is armed: no mission, no ADS-B."""
        out: list = []
        if self._download is None and wall_s >= self._next_mission_poll_wall:
            self._begin_download(wall_s)
        if not self.armed:
            self._adsb.disarmed()
            return out
        read = self.mission_items is not None or self._download is None  # read, or the reading failed
        if read and not protects_a_mission(self.mission_items, self.autopilot.first_item_seq) and \
                wall_s >= self._next_no_mission_wall:
            self._next_no_mission_wall = wall_s + NO_MISSION_PERIOD_S
            self.counters["no_mission"] += 1
            self._event(wall_s, "no_mission", text="armed with no mission on the vehicle to protect: no avoidance "
                        "until one is uploaded (read again every %g s)" % self.config.mission_poll_s)
            out.append(StatusText(severity=C.MAV_SEVERITY_WARNING, text="DAA: armed, no mission: NOT protecting"))
        self._adsb.watch(self.autopilot_time_s(wall_s), self.adsb_status(), wall_s)
        return out

    def stalled(self, wall_s: float, gap_s: float) -> None:
        """The shell's loop did not turn for ``gap_s`` (the process was stopped, the machine overloaded): what
        was commanded may have timed out on the autopilot (PX4 leaves OFFBOARD after COM_OF_LOSS_T), so it
        is judged again from scratch on a fresh fix and mission state, as after a silence."""
        self.counters["stalls"] += 1
        self._event(wall_s, "daemon_stalled", gap_s=round(gap_s, 2), phase=self.phase.value if self.phase else None,
                    text=f"the daemon stalled for {gap_s:.1f} s: judging again from scratch")
        self.fix = None
        if self.guidance is not None:
            self.guidance.link_lost(self.autopilot_time_s(wall_s) or 0.0)
            self.guidance.stale()

    def decide(self, wall_s: float) -> list:
        """Run guidance if anything new arrived since the last decision."""
        if not self._dirty or not self.alive or self.guidance is None or self.fix is None:
            return []
        now = self.autopilot_time_s(wall_s)
        if now is None:
            return []
        threat = self.guidance.threat
        forced = threat is not None and threat in self._triggers
        # Paced by the autopilot's own stamps: the wall-extrapolated clock jitters by the loop's latency,
        # which made every other 10 Hz fix look too early (6 decisions/s instead of 10); the slack covers
        # time_boot_ms's rounding (a fix stamped 99 ms after the last must not wait for the next one).
        if not forced and self._boot_s - self._last_decision_s < MIN_DECISION_INTERVAL_S - DECISION_SLACK_S:
            return []  # stays dirty: decided at a later turn
        self._last_decision_s = self._boot_s
        self._dirty = False
        triggers, self._triggers = frozenset(self._triggers), set()
        fix = self.fix
        dt = max(0.0, min(now - fix.t_s, 1.0))
        projected = dataclasses.replace(fix, t_s=now, north_m=fix.north_m + fix.velocity_north_m_s * dt,
                                        east_m=fix.east_m + fix.velocity_east_m_s * dt, alt_m=fix.alt_m + fix.climb_m_s * dt)
        snapshot = self.traffic.snapshot(now)
        self.counters["decisions"] += 1
        return self.guidance.decide(projected, snapshot, triggers)

    def hand_back(self, wall_s: float) -> tuple[list, int | None]:
        """The daemon is stopping: the records that give the vehicle back (see Guidance.hand_back)."""
        if self.guidance is None or not self.alive:
            return [], None
        return self.guidance.hand_back(self.autopilot_time_s(wall_s) or 0.0)

    def drain_events(self) -> list[dict]:
        events, self.events = self.events, []
        if self.guidance is not None:
            events += self.guidance.events
            self.guidance.events = []
        return events

    @property
    def phase(self) -> Phase | None:
        return self.guidance.phase if self.guidance is not None else None

    def _event(self, wall_s, kind: str, **fields) -> None:
        self.events.append({"event": kind, **fields})

    def summary(self) -> dict:
        g = self.guidance
        return {"counters": dict(self.counters),
                "traffic": self.traffic.counters() if self.traffic is not None else None,
                "phase": g.phase.value if g else None,
                "conflicts": g.conflicts if g else 0, "guided_entries": g.guided_entries if g else 0,
                "auto_returns": g.auto_returns if g else 0}

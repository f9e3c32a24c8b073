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
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from dataclasses import dataclass, field

from companion.core import frames
from companion.daemon.guidance import NAV_WITH_POSITION, Guidance, GuidanceConfig, OwnshipFix, Phase, RouteItem
from companion.daemon.traffic import TrafficTable
from companion.protocol import (AdsbVehicle, CommandAck, CommandLong, GlobalPositionInt, Heartbeat, HomePosition,
                                Inbound, MessageInterval, MissionAck, MissionCount, MissionCurrent, MissionItemInt,
                                MissionItemReached, MissionRequestInt, MissionRequestList, ParamRequestRead,
                                ParamValue, StatusText, message_id)
from companion.protocol import constants as C

#: MAV_TYPEs that are not autopilots (GCS, onboard controller, gimbal, ADS-B, camera, ...).
NOT_AUTOPILOT_TYPES = frozenset({6, 18, 26, 27, 30, 31})
MAV_AUTOPILOT_INVALID = 8
GLOBAL_ALT_FRAMES = frozenset({C.MAV_FRAME_GLOBAL, C.MAV_FRAME_GLOBAL_INT})
RELATIVE_ALT_FRAMES = frozenset({C.MAV_FRAME_GLOBAL_RELATIVE_ALT, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                 C.MAV_FRAME_GLOBAL_TERRAIN_ALT, C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
AVOIDANCE_PARAMS = ("AVD_ENABLE", "AVD_F_ACTION", "AVD_F_RCVRY")
#: ArduPilot's ADS-B receiver (ADSB_TYPE 0: disabled, so the autopilot relays no ADSB_VEHICLE; named ADSB_ENABLE
#: before 4.1), and the radius it forwards traffic within (2000 m on a copter by default).
ADSB_PARAMS = ("ADSB_TYPE", "ADSB_LIST_RADIUS")
ADSB_VEHICLE_ID = message_id(AdsbVehicle)
#: How often (wall time) the vehicle being armed with no mission to protect is said again.
NO_MISSION_PERIOD_S = 30.0
#: PX4's own traffic avoidance (0 off, 1 warn, 2 Return, 3 Land, 4 Hold): from 2 on it takes the vehicle.
PX4_AVOIDANCE_PARAMS = ("NAV_TRAFF_AVOID",)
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
    ardupilot_avoidance: str = "warn"  # warn | refuse | ignore
    own_icao: int | None = None
    stale_s: float = 5.0
    max_tracks: int = 100
    cooperative_traffic: bool = True
    adsb_rate_hz: float = 25.0  # ADSB_VEHICLE at least this often: ArduPilot sends one aircraft of its list
    # (ADSB_LIST_MAX, 25 by default) per tick, each at most once a second
    adsb_silence_s: float = 60.0  # armed this long (autopilot time) without a report: said; 0 never
    mission_poll_s: float = 10.0  # the mission is read again this often (wall time)


@dataclass(kw_only=True)
class _Request:
    """A request waiting for its answer: repeated until answered or out of tries."""

    make: object  # () -> record
    sent_wall: float = -math.inf
    tries: int = 0


@dataclass(kw_only=True)
class _MissionDownload:
    count: int | None = None
    items: dict = field(default_factory=dict)
    started_wall: float = 0.0
    last_wall: float = -math.inf
    tries: int = 0

    def next_missing(self) -> int | None:
        """The lowest seq not received yet."""
        return next((s for s in range(self.count) if s not in self.items), None)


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
        self.px4 = guidance_config.autopilot == "px4"
        self.first_item_seq = 0 if self.px4 else 1  # the first item flown (ArduPilot's item 0 is home)
        self.params: dict[str, float | None] = {}
        self.mission_items: list[MissionItemInt] | None = None
        self.home_alt_amsl_m: float | None = None
        self.guidance: Guidance | None = None
        self.traffic: TrafficTable | None = None
        self.fix: OwnshipFix | None = None
        self.alive = False
        self.armed = False
        self.adsb_interval_us: int | None = None  # what the autopilot says it sends us (MESSAGE_INTERVAL)
        self._last_adsb_s: float | None = None  # autopilot time of the last ADS-B report, or of the watch's start
        self._adsb_silence_said = False
        self._had_fix = False
        self._next_mission_poll_wall = math.inf
        self._next_no_mission_wall = 0.0
        self._interval_checks: dict[int, _Request] = {}
        self._adsb_interval_set = False
        self._last_heartbeat_wall: float | None = None
        self._next_heartbeat_wall = 0.0
        self._boot_s: float | None = None
        self._boot_wall = 0.0
        self._streams: dict[int, _Request] = {}
        self._param_requests: dict[str, _Request] = {}
        self._download: _MissionDownload | None = None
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
                self._last_adsb_s, self._adsb_silence_said = now, False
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
            self._message_interval(rec, wall_s)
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
                and rec.total != len(self.mission_items) - self.first_item_seq and self._download is None:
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
            for msg_id, req in list(self._streams.items()):
                if req.tries:
                    del self._streams[msg_id]
                    if rec.result != C.MAV_RESULT_ACCEPTED:
                        self._event(wall_s, "stream_refused", message_id=msg_id, result=rec.result)
                    if msg_id == ADSB_VEHICLE_ID:
                        self._check_interval(msg_id)  # what does it send now?
                    break
            return []
        if rec.command == C.MAV_CMD_GET_MESSAGE_INTERVAL:
            if rec.result != C.MAV_RESULT_ACCEPTED and self._interval_checks.pop(ADSB_VEHICLE_ID, None):
                self._no_interval_answer()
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
        if name in AVOIDANCE_PARAMS + PX4_AVOIDANCE_PARAMS:
            self.params[name] = rec.param_value
            self._check_avoidance()
        elif name == "ADSB_LIST_RADIUS":
            self.params[name] = rec.param_value
            reach = self.resolver.params.detection_range_m
            if 0 < rec.param_value < reach:
                self._blind("adsb_radius_short", f"the autopilot forwards traffic within ADSB_LIST_RADIUS="
                            f"{rec.param_value:g} m only, less than the resolver's detection range of {reach:g} m: "
                            f"set ADSB_LIST_RADIUS >= {reach:g}", f"DAA: ADSB_LIST_RADIUS {rec.param_value:g}m < {reach:g}m")
        elif name in ADSB_PARAMS:
            self.params[name] = rec.param_value
            if rec.param_value < 1:
                self._blind("adsb_disabled", f"ADS-B is disabled on the autopilot ({name}={rec.param_value:g}): it "
                            f"relays no ADSB_VEHICLE; set {name} (1: MAVLink receiver) for traffic to reach us",
                            f"DAA: {name}=0, no ADS-B relayed to us")

    def _check_interval(self, msg_id: int) -> None:
        sys, comp = self.target
        self._interval_checks[msg_id] = _Request(
            make=lambda: CommandLong(target_system=sys, target_component=comp, command=C.MAV_CMD_GET_MESSAGE_INTERVAL, confirmation=0, param1=float(msg_id)))

    def _set_adsb_interval(self) -> None:
        sys, comp = self.target
        us = float(int(1e6 / self.config.adsb_rate_hz))
        self._adsb_interval_set = True
        self._streams[ADSB_VEHICLE_ID] = _Request(
            make=lambda: CommandLong(target_system=sys, target_component=comp, command=C.MAV_CMD_SET_MESSAGE_INTERVAL, confirmation=0, param1=float(ADSB_VEHICLE_ID), param2=us))

    def _no_interval_answer(self) -> None:
        """The autopilot cannot say what it sends (MAVSDK; old firmware): ask for the rate all the same."""
        if not self._adsb_interval_set:
            self._set_adsb_interval()

    def _message_interval(self, rec: MessageInterval, wall_s: float) -> None:
        """ADSB_VEHICLE's interval on this link: asked first, so that a rate the user set higher (ArduPilot sends
        one aircraft per tick) is kept; raised to ``adsb_rate_hz`` when lower or off; checked once more after."""
        if rec.message_id != ADSB_VEHICLE_ID or self._interval_checks.pop(rec.message_id, None) is None:
            return
        wanted_us = 1e6 / self.config.adsb_rate_hz
        if not self._adsb_interval_set and (rec.interval_us <= 0 or rec.interval_us > wanted_us):
            self._event(wall_s, "adsb_stream_raise", interval_us=rec.interval_us, wanted_us=int(wanted_us))
            self._set_adsb_interval()
            return
        self.adsb_interval_us = rec.interval_us
        self._event(wall_s, "adsb_stream", interval_us=rec.interval_us)
        if rec.interval_us <= 0:
            port = "MAVn_ADSB (n = SERIALn + 1; SRn_ADSB on 4.x stable)" if not self.px4 else "its ADSB_VEHICLE stream"
            self._blind("adsb_stream_off", f"the autopilot sends no ADSB_VEHICLE on this link (interval "
                        f"{rec.interval_us}) although asked: set {port} on the daemon's port",
                        "DAA: NO ADSB_VEHICLE on my link, blind")

    def _blind(self, kind: str, text: str, short: str) -> None:
        """Traffic will not reach us: said on stdout, in the decision log and to the ground station."""
        self.counters[kind] += 1
        self._event(None, kind, text=text)
        self._pending_out.append(StatusText(severity=C.MAV_SEVERITY_WARNING, text=short))

    def adsb_status(self) -> str:
        """For the periodic summary: "disabled", "stream_off", "silent", "ok", or "unknown" (nothing said yet)."""
        if self.params.get("ADSB_TYPE") is not None and self.params["ADSB_TYPE"] < 1:
            return "disabled"
        if self.adsb_interval_us is not None and self.adsb_interval_us <= 0:
            return "stream_off"
        if self._adsb_silence_said and self.adsb_interval_us is None:
            return "silent"
        return "ok" if self.counters["adsb"] else "unknown"

    # --- requests ----------------------------------------------------------------------

    def _start_requests(self, wall_s: float) -> None:
        sys, comp = self.target
        interval_us = int(1e6 / self.config.position_rate_hz)
        wanted = {message_id(GlobalPositionInt): interval_us, message_id(MissionCurrent): 1_000_000,
                  message_id(HomePosition): 5_000_000}
        self._streams = {
            m: _Request(make=lambda m=m, us=us: CommandLong(target_system=sys, target_component=comp, command=C.MAV_CMD_SET_MESSAGE_INTERVAL, confirmation=0, param1=float(m),
                                                       param2=float(us)))
            for m, us in wanted.items()}
        self._param_requests = {name: _Request(make=lambda name=name: ParamRequestRead(target_system=sys, target_component=comp, param_id=name, param_index=-1))
                                for name in (PX4_AVOIDANCE_PARAMS if self.px4 else AVOIDANCE_PARAMS + ADSB_PARAMS)}
        self._interval_checks = {}
        self._adsb_interval_set = False
        self._check_interval(ADSB_VEHICLE_ID)
        self.params = {}
        self.adsb_interval_us = None
        self._begin_download(wall_s)

    def _begin_download(self, wall_s: float) -> None:
        self._download = _MissionDownload(started_wall=wall_s)
        self._next_mission_poll_wall = wall_s + self.config.mission_poll_s

    def _mission_transfer(self, rec, wall_s: float) -> list:
        d = self._download
        if d is None:
            return []
        sys, comp = self.target
        if isinstance(rec, MissionCount):
            if rec.mission_type != C.MAV_MISSION_TYPE_MISSION:
                return []
            d.count, d.items, d.last_wall, d.tries = rec.count, {}, wall_s, 0
            if rec.count == 0:
                return self._mission_done(wall_s)
            return [MissionRequestInt(target_system=sys, target_component=comp, seq=0, mission_type=C.MAV_MISSION_TYPE_MISSION)]
        if d.count is None or rec.mission_type != C.MAV_MISSION_TYPE_MISSION or not 0 <= rec.seq < d.count:
            return []
        d.items[rec.seq] = rec
        d.last_wall, d.tries = wall_s, 0
        nxt = d.next_missing()
        if nxt is None:
            return self._mission_done(wall_s)
        return [MissionRequestInt(target_system=sys, target_component=comp, seq=nxt, mission_type=C.MAV_MISSION_TYPE_MISSION)]

    def _mission_done(self, wall_s: float) -> list:
        d, self._download = self._download, None
        sys, comp = self.target
        items = [d.items[s] for s in range(d.count or 0)]
        ack = [MissionAck(target_system=sys, target_component=comp, type=C.MAV_MISSION_ACCEPTED, mission_type=C.MAV_MISSION_TYPE_MISSION)]
        if self.mission_items is not None and _mission_key(items) == _mission_key(self.mission_items):
            return ack  # a poll that found the same mission
        first = self.mission_items is None
        flown = self.first_item_seq  # ArduPilot rewrites its item 0, home, when it arms: not a new mission
        news = first or _mission_key(items[flown:]) != _mission_key(self.mission_items[flown:])
        self.mission_items = items
        if news:
            self._event(wall_s, "mission" if first else "mission_changed", count=len(items),
                        text=None if first else f"the mission on the vehicle changed: {len(items)} item(s), following it")
        self._install_mission()
        return ack

    def _protects_a_mission(self) -> bool:
        """Whether the mission read holds a waypoint to fly (ArduPilot's item 0, home, is none)."""
        return any(it.seq >= self.first_item_seq and it.command in NAV_WITH_POSITION and not (it.x == 0 and it.y == 0)
                   for it in self.mission_items or ())

    def _install_mission(self) -> None:
        if self.guidance is None or self.mission_items is None or self.origin is None:
            return
        items = []
        # DO_JUMP param1: the seq to jump to, param2: how many times (-1: for ever, 0: never)
        jumps = {it.seq: int(it.param1) for it in self.mission_items
                 if it.command == C.MAV_CMD_DO_JUMP and int(it.param2) != 0}
        home_alt = self.home_alt_amsl_m
        if home_alt is None and not self.px4 and self.mission_items and \
                self.mission_items[0].frame in GLOBAL_ALT_FRAMES:
            home_alt = self.mission_items[0].z
        for it in self.mission_items:
            has_pos = (it.seq == 0 and not self.px4) or it.command in NAV_WITH_POSITION
            if not has_pos or it.frame not in GLOBAL_ALT_FRAMES | RELATIVE_ALT_FRAMES or (it.x == 0 and it.y == 0):
                continue
            if it.frame in GLOBAL_ALT_FRAMES:
                alt_amsl = it.z
            else:
                alt_amsl = it.z + (home_alt if home_alt is not None else self.origin.alt_m)
            n, e, a = frames.geodetic_to_local(math.radians(it.x), math.radians(it.y), alt_amsl, self.origin)
            items.append(RouteItem(seq=it.seq, north_m=float(n), east_m=float(e), alt_m=float(a)))
        self.guidance.set_mission(items, jumps=jumps)

    def _check_avoidance(self) -> None:
        """The autopilot's own ADS-B avoidance, if it would take the vehicle from us: warn, refuse or ignore."""
        policy = self.config.ardupilot_avoidance
        if policy == "ignore":
            return
        if self.px4:
            action = self.params.get("NAV_TRAFF_AVOID")
            if action is None or action < 2:
                return
            text = f"PX4's own traffic avoidance is on (NAV_TRAFF_AVOID={action:g}): its Return/Land/Hold overrides OFFBOARD"
            fix, short, fields = "set NAV_TRAFF_AVOID <= 1", "DAA: NAV_TRAFF_AVOID>=2 overrides us", {"action": action}
        else:
            enable, action = self.params.get("AVD_ENABLE"), self.params.get("AVD_F_ACTION")
            if enable is None or action is None or not (enable >= 1 and action >= 2):
                return
            if "AVD_F_RCVRY" not in self.params and "AVD_F_RCVRY" in self._param_requests:
                return  # said once, with what it does afterwards
            recovery = self.params.get("AVD_F_RCVRY")
            text = (f"ArduPilot's own avoidance is on (AVD_ENABLE={enable:g}, AVD_F_ACTION={action:g}): its "
                    f"AVOID_ADSB mode overrides GUIDED")
            if recovery == 1:
                text += ("; AVD_F_RCVRY=1 then gives GUIDED back, and the daemon hands the vehicle back to AUTO "
                         "at the leg's item")
            fix = "set AVD_F_ACTION <= 1"
            short = "DAA: AVD_F_ACTION>=2 overrides GUIDED" + (", RCVRY=1" if recovery == 1 else "")
            fields = {"enable": enable, "action": action, "recovery": recovery}
        if policy == "refuse":
            self.fatal = text + f"; refusing to run ({fix} or ardupilot_avoidance = \"warn\")"
        self._event(None, "ardupilot_avoidance", policy=policy, text=text, **fields)
        self._pending_out.append(StatusText(severity=C.MAV_SEVERITY_WARNING, text=short))

    def _set_origin(self, origin: frames.Origin) -> None:
        self.origin = origin
        self._event(None, "origin", lat_deg=math.degrees(origin.lat_rad), lon_deg=math.degrees(origin.lon_rad),
                    alt_m=origin.alt_m)

    def _make_traffic(self) -> None:
        c = self.config
        self.traffic = TrafficTable(self.origin, c.own_icao, c.stale_s, c.max_tracks, {self.target[0]},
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
        for table in (self._streams, self._param_requests, self._interval_checks):
            for key, req in list(table.items()):
                if wall_s - req.sent_wall >= timeout:
                    if req.tries >= retries:
                        del table[key]
                        self._event(wall_s, "no_answer", request=str(key))
                        if table is self._interval_checks:
                            self._no_interval_answer()
                        continue
                    req.tries += 1
                    req.sent_wall = wall_s
                    out.append(req.make())
        d = self._download
        if d is not None and wall_s - d.last_wall >= timeout:
            d.tries += 1
            d.last_wall = wall_s
            if d.tries > retries:
                self._event(wall_s, "mission_download_failed")
                self._download = None
            else:
                sys, comp = self.target
                if d.count is None:
                    out.append(MissionRequestList(target_system=sys, target_component=comp, mission_type=C.MAV_MISSION_TYPE_MISSION))
                else:
                    nxt = d.next_missing() or 0
                    out.append(MissionRequestInt(target_system=sys, target_component=comp, seq=nxt, mission_type=C.MAV_MISSION_TYPE_MISSION))
        return out

    def _watch(self, wall_s: float) -> list:
        """The mission poll, and what must be said while the vehicle is armed: no mission, no ADS-B."""
        out: list = []
        if self._download is None and wall_s >= self._next_mission_poll_wall:
            self._begin_download(wall_s)
        if not self.armed:
            self._last_adsb_s = None
            return out
        read = self.mission_items is not None or self._download is None  # read, or the reading failed
        if read and not self._protects_a_mission() and wall_s >= self._next_no_mission_wall:
            self._next_no_mission_wall = wall_s + NO_MISSION_PERIOD_S
            self.counters["no_mission"] += 1
            self._event(wall_s, "no_mission", text="armed with no mission on the vehicle to protect: no avoidance "
                        "until one is uploaded (read again every %g s)" % self.config.mission_poll_s)
            out.append(StatusText(severity=C.MAV_SEVERITY_WARNING, text="DAA: armed, no mission: NOT protecting"))
        now = self.autopilot_time_s(wall_s)
        if now is None or self.config.adsb_silence_s <= 0 or self.adsb_status() in ("disabled", "stream_off"):
            return out
        if self._last_adsb_s is None:
            self._last_adsb_s = now  # the watch starts when the vehicle is armed
        if not self._adsb_silence_said and now - self._last_adsb_s >= self.config.adsb_silence_s:
            self._adsb_silence_said = True
            silent_s = now - self._last_adsb_s
            if self.adsb_interval_us is not None:  # the autopilot said it streams: an empty sky, most likely
                self._event(wall_s, "adsb_quiet", silent_s=round(silent_s, 1), interval_us=self.adsb_interval_us)
            else:
                self._blind("adsb_silent", f"no ADS-B report for {silent_s:.0f} s while armed, and the autopilot "
                            f"cannot say what it streams: no traffic about, or none reaches this link",
                            f"DAA: no ADS-B for {silent_s:.0f}s, check the stream")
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


def _mission_key(items: list[MissionItemInt]) -> list[tuple]:
    """Mission items as comparable values: a NaN parameter (a yaw left to the autopilot, as QGroundControl
    writes it) equals itself, so an unchanged mission read again is not news."""
    return [tuple(None if isinstance(v, float) and math.isnan(v) else v for v in dataclasses.astuple(it))
            for it in items]

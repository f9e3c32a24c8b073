"""The simulated vehicle as a MAVLink system: records in, records out. No sockets, no clocks.

Theory of operation
-------------------
:class:`SimVehicle` is the whole simulator minus I/O. The shell feeds it the
records each client sent (:meth:`SimVehicle.handle`) and calls
:meth:`SimVehicle.advance` with the simulated time since boot and the wall
time; both return :class:`Outbound` records, addressed to one client (``peer``)
or to all of them (``peer=None``).

Time. The physics runs in fixed steps of ``step_s`` on the boot timeline, so
the trajectory depends only on the scenario, the seed and the commands
received, never on the wall clock or ``--speedup``. While the scenario is held
(its clock ``t_s`` stays 0) the boot clock runs on, the streams flow and the
vehicle hangs where it starts; MAV_CMD_MISSION_START or SIM_START = 1 starts
it. Every MAVLink timestamp is the boot clock. The mission protocol's
timeouts are wall time, since they are the peer's.

Streams. Each message has an interval (ArduPilot-like defaults, changed by
SET_MESSAGE_INTERVAL; 0 restores the default, -1 stops it); a due message is
sent at the first step at or after its time, with that step's state.

Frames. The autopilot works in the scenario's local level frame about the
scenario origin, which is also the EKF origin of LOCAL_POSITION_NED; home is
the start position on the ground. Lat/lon/AMSL go through
:mod:`companion.core.frames`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any, Callable

from companion.core import frames
from companion.core.vehicle import VehicleState, level_flight_state
from companion.protocol import (AdsbVehicle, Attitude, AutopilotVersion, CommandAck, CommandInt, CommandLong,
                                ExtendedSysState, GlobalPositionInt, GpsRawInt, Heartbeat, HomePosition, Inbound,
                                LocalPositionNed, MessageInterval, MissionAck, NavControllerOutput, PositionTargetGlobalInt, MissionClearAll, MissionCount,
                                MissionCurrent, MissionItem, MissionItemInt, MissionItemReached, MissionRequest,
                                MissionRequestInt, MissionRequestList, MissionSetCurrent, ParamRequestList,
                                ParamRequestRead, ParamSet, ParamValue, RequestDataStream, SetMode,
                                SetPositionTargetGlobalInt, SetPositionTargetLocalNed, StatusText, SysStatus,
                                SystemTime, Timesync, VfrHud, message_id, record_type_for_id)
from companion.protocol import constants as C
from companion.protocol.commands import POSITION_ONLY
from companion.config.scenario import Scenario
from sim_bridge.autopilot import Autopilot, Limits, NavItem, wrap_pi
from sim_bridge.flavour import Target, make_flavour
from sim_bridge.mission import MissionServer
from sim_bridge.traffic import RandomTraffic, RandomTrafficSpec, SensorModel, Traffic

SYSTEM_ID = 1
COMPONENT_ID = 1
#: Longest physics step (s); the scenario's dt_s is split into equal steps no longer than this.
MAX_STEP_S = 0.1
#: MAV_SYS_STATUS_SENSOR bits reported present, enabled and healthy: gyro, accel, mag, baro, GPS,
#: attitude/yaw/altitude/position control, motor outputs, AHRS.
SENSORS = 0x1 | 0x2 | 0x4 | 0x8 | 0x20 | 0x400 | 0x800 | 0x1000 | 0x4000 | 0x8000 | 0x200000
GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class Outbound:
    """A record to send: to ``peer``, or, when ``peer`` is None, to every client but those in ``exclude``."""

    record: Any
    peer: Any = None
    exclude: frozenset = frozenset()


@dataclass(frozen=True)
class SimOptions:
    start_now: bool = False
    start_grounded: bool = False
    adsb_rate_hz: float = 2.0
    sensor: SensorModel = SensorModel()
    seed: int = 0
    epoch_unix_s: float | None = None  # SYSTEM_TIME's clock at boot; None: the wall clock
    emitter_type: int = C.ADSB_EMITTER_TYPE_LIGHT
    squawk: int = 1200
    adsb_ownship: bool = False  # also report the ownship's own ADS-B Out (needs ownship.icao)
    autopilot: str = "ardupilot"  # the flavour: "ardupilot" or "px4" (sim_bridge.flavour)
    random_traffic: RandomTrafficSpec | None = None  # an endless random stream besides the scenario's
    loop_mission: bool = False  # end the scenario's mission with a DO_JUMP to its first waypoint, for ever


@dataclass
class _Stream:
    default_s: float
    interval_s: float
    due_s: float = 0.0


@dataclass
class Counters:
    ignored: int = 0  # messages for another system, or out of place


class SimVehicle:
    """One scenario as a MAVLink vehicle (system 1, component 1) with ADS-B traffic."""

    def __init__(self, scenario: Scenario, options: SimOptions = SimOptions()):
        self.scenario = scenario
        self.options = options
        own = scenario.ownship
        self.vehicle = own.vehicle
        self.origin = frames.Origin.from_degrees(scenario.origin.lat_deg, scenario.origin.lon_deg,
                                                 scenario.origin.alt_m)
        k = max(1, math.ceil(scenario.simulation.dt_s / MAX_STEP_S - 1e-9))
        self.trace_dt_s = scenario.simulation.dt_s
        self.steps_per_trace = k
        self.step_s = scenario.simulation.dt_s / k
        self.flavour = make_flavour(options.autopilot)
        self.params = self.flavour.params(own.vehicle, own.speed_m_s, own.max_accel_m_s2, options.adsb_rate_hz,
                                          int(own.icao, 16) if own.icao else 0)
        self.home = (own.north_m, own.east_m, 0.0)
        limits = self._limits()
        if options.start_grounded:
            state = VehicleState(own.north_m, own.east_m, 0.0, 0.0, 0.0, 0.0, self._initial_heading())
        else:
            state = level_flight_state(own.north_m, own.east_m, own.alt_m, self._initial_heading(), own.speed_m_s)
        self.autopilot = Autopilot(own.vehicle, own.model(), state, self.home, limits, own.max_accel_m_s2,
                                   armed=not options.start_grounded, landed=options.start_grounded)
        self.mission = MissionServer(self._home_item if self.flavour.seq_offset == 0 else None, self._accept_mission)
        self.mission.items = self._scenario_mission()
        self._accept_mission(self.mission.items)
        self.autopilot.mission_started = not options.start_grounded
        if options.random_traffic is not None:
            self.traffic = RandomTraffic(scenario.intruders, options.random_traffic, options.sensor, options.seed)
        else:
            self.traffic = Traffic(scenario.intruders, options.sensor, options.seed)
        self.started = options.start_now or options.start_grounded
        self.boot_s = 0.0
        self.flavour.configure(self)
        if self.started:
            self.params.set("SIM_START", 1)
        self.boot_s = 0.0
        self.t_s = 0.0
        self.step_index = 0  # scenario steps since the start
        self._next_step_boot_s = 0.0
        self._yaw_rate = 0.0
        self._position_of = None  # the state whose geodetic position _position last computed
        self._position_geo = None
        singles = {
            Heartbeat: self._heartbeat, SysStatus: self._sys_status, SystemTime: self._system_time,
            GpsRawInt: self._gps_raw, GlobalPositionInt: self._global_position, LocalPositionNed: self._local_position,
            Attitude: self._attitude, VfrHud: self._vfr_hud, HomePosition: self._home_position,
            ExtendedSysState: self._extended_sys_state, MissionCurrent: self._mission_current,
            NavControllerOutput: self._nav_controller_output,
        }
        #: What each stream sends when it is due, by message id (looked up at every physics step).
        self._stream_makers: dict[int, Callable[[], list]] = {
            message_id(cls): (lambda make=make: [make()]) for cls, make in singles.items()}
        self._stream_makers[message_id(PositionTargetGlobalInt)] = self._position_target
        self._stream_makers[message_id(AdsbVehicle)] = self._adsb
        self._epoch = options.epoch_unix_s if options.epoch_unix_s is not None else time.time()
        self._streams = self._default_streams()
        self._peer_streams: dict[Any, dict[int, _Stream]] = {}  # per-client SET_MESSAGE_INTERVAL
        self.trace_rows: list[tuple[float, ...]] = []
        self.counters = Counters()
        self._last_mission_current: tuple | None = None
        if self.started:
            self._record_trace()

    # --- set-up ------------------------------------------------------------------------

    def _limits(self) -> Limits:
        return self.flavour.limits(self)

    def _initial_heading(self) -> float:
        own = self.scenario.ownship
        w = own.waypoints[0]
        return math.atan2(w.east_m - own.east_m, w.north_m - own.north_m)

    def _default_streams(self) -> dict[int, _Stream]:
        adsb_s = 1.0 / self.params.value("SIM_ADSB_RATE") if self._adsb_streamed_by_default() else -1.0
        defaults = {
            Heartbeat: 1.0, SysStatus: 1.0, SystemTime: 1.0, GpsRawInt: 0.5, GlobalPositionInt: 0.25,
            LocalPositionNed: 0.25, Attitude: 0.1, VfrHud: 0.25, HomePosition: 5.0, ExtendedSysState: 1.0,
            MissionCurrent: 1.0, NavControllerOutput: 1.0, PositionTargetGlobalInt: 1.0, AdsbVehicle: adsb_s,
        }
        return {message_id(cls): _Stream(s, s, 0.0) for cls, s in defaults.items()}

    # --- frames ------------------------------------------------------------------------

    def to_geodetic(self, north_m: float, east_m: float, alt_m: float) -> tuple[float, float, float]:
        """Local level -> (lat_deg, lon_deg, alt_m AMSL)."""
        lat, lon, alt = frames.local_to_geodetic(north_m, east_m, alt_m, self.origin)
        return math.degrees(float(lat)), math.degrees(float(lon)), float(alt)

    def to_local(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
        n, e, a = frames.geodetic_to_local(math.radians(lat_deg), math.radians(lon_deg), alt_amsl_m, self.origin)
        return float(n), float(e), float(a)

    def _alt_local(self, frame: int, z: float) -> float | None:
        """A MAVLink altitude in ``frame`` as local altitude above the origin."""
        if frame in (C.MAV_FRAME_GLOBAL, C.MAV_FRAME_GLOBAL_INT):
            return z - self.origin.alt_m
        if frame in (C.MAV_FRAME_GLOBAL_RELATIVE_ALT, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                     C.MAV_FRAME_GLOBAL_TERRAIN_ALT, C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
            return z + self.home[2]  # flat terrain at home's height
        return None

    # --- mission -----------------------------------------------------------------------

    def _home_item(self) -> MissionItemInt:
        lat, lon, alt = self.to_geodetic(*self.home)
        return MissionItemInt(target_system=0, target_component=0, seq=0, frame=C.MAV_FRAME_GLOBAL, command=C.MAV_CMD_NAV_WAYPOINT, current=0, autocontinue=1, param1=0, param2=0, param3=0, param4=0, x=lat, y=lon, z=alt)

    def _scenario_mission(self) -> list[MissionItemInt]:
        items = [self._home_item()] if self.flavour.seq_offset == 0 else []
        wps = self.scenario.ownship.waypoints
        if self.options.start_grounded:
            items.append(MissionItemInt(seq=1, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                        command=C.MAV_CMD_NAV_TAKEOFF, z=wps[0].alt_m - self.home[2]))
        first = len(items)
        for w in wps:
            lat, lon, _ = self.to_geodetic(w.north_m, w.east_m, w.alt_m)
            items.append(MissionItemInt(seq=len(items), frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                        command=C.MAV_CMD_NAV_WAYPOINT, x=lat, y=lon, z=w.alt_m - self.home[2]))
        if self.options.loop_mission:
            items.append(MissionItemInt(seq=len(items), frame=C.MAV_FRAME_MISSION, command=C.MAV_CMD_DO_JUMP,
                                        param1=float(first), param2=-1.0))
        return items

    def _nav_item(self, item: MissionItemInt) -> NavItem:
        """A client's item as the autopilot's (numbered from home = 0, DO_JUMP targets too)."""
        offset = self.flavour.seq_offset
        if offset:
            item = replace(item, seq=item.seq + offset)
            if item.command == C.MAV_CMD_DO_JUMP:
                item = replace(item, param1=item.param1 + offset)
        if item.frame == C.MAV_FRAME_LOCAL_NED:
            return NavItem(item.seq, item.command, item.x, item.y, -item.z, True,
                           item.param1, item.param2, item.param3, item.param4)
        alt = self._alt_local(item.frame, item.z)
        has_position = item.frame != C.MAV_FRAME_MISSION and not (item.x == 0 and item.y == 0)
        n = e = 0.0
        if has_position:
            n, e, _ = self.to_local(item.x, item.y, 0.0)
        return NavItem(item.seq, item.command, n, e, alt if alt is not None else 0.0, has_position,
                       item.param1, item.param2, item.param3, item.param4)

    def _accept_mission(self, items: list[MissionItemInt]) -> int:
        nav = [self._nav_item(i) for i in items]
        if self.flavour.seq_offset:  # the autopilot's item 0 is home; this flavour's clients do not see it
            nav = [NavItem(0, C.MAV_CMD_NAV_WAYPOINT, *self.home)] + nav
        self.autopilot.set_mission(nav)
        return C.MAV_MISSION_ACCEPTED

    @property
    def has_mission(self) -> bool:
        """A mission with at least one item besides home."""
        return len(self.autopilot.mission) > 1

    def _wire_seq_ok(self, seq: int) -> bool:
        return 0 <= seq < len(self.mission.items)

    # --- input ---------------------------------------------------------------------------

    def handle(self, inbound: Inbound, peer, wall_s: float) -> list[Outbound]:
        """React to one message from ``peer``; never raises on what a client sends."""
        rec = inbound.record
        target_system = getattr(rec, "target_system", SYSTEM_ID)
        if target_system not in (0, SYSTEM_ID) or inbound.system_id == SYSTEM_ID and inbound.component_id == COMPONENT_ID:
            self.counters.ignored += 1
            return []
        try:
            out = self._dispatch(rec, inbound.system_id, inbound.component_id, peer, wall_s)
        except (ValueError, OverflowError, ZeroDivisionError, TypeError):
            self.counters.ignored += 1
            return []
        return [o if isinstance(o, Outbound) else Outbound(o[0], o[1]) for o in out]

    def _dispatch(self, rec, sysid: int, compid: int, peer, wall_s: float) -> list:
        if isinstance(rec, (CommandLong, CommandInt)):
            if rec.target_component not in (0, COMPONENT_ID):
                self.counters.ignored += 1
                return []
            return self._command(rec, sysid, compid, peer)
        if isinstance(rec, SetMode):
            ok = self.flavour.set_mode_message(self, rec.base_mode, rec.custom_mode)
            result = C.MAV_RESULT_ACCEPTED if ok else C.MAV_RESULT_DENIED
            return [Outbound(CommandAck(command=11, result=result, progress=0, result_param2=0, target_system=sysid, target_component=compid), peer)]
        if isinstance(rec, MissionCount):
            return self.mission.handle_count(rec, peer, sysid, compid, wall_s)
        if isinstance(rec, (MissionItemInt, MissionItem)):
            if rec.current == 2 and self.mission.upload is None:
                return self._guided_mission_item(rec, sysid, compid, peer)
            return self.mission.handle_item(rec, peer, sysid, compid, wall_s)
        if isinstance(rec, (MissionRequestInt, MissionRequest)):
            return self.mission.handle_request(rec, peer, sysid, compid)
        if isinstance(rec, MissionRequestList):
            return self.mission.handle_request_list(rec.mission_type, peer, sysid, compid)
        if isinstance(rec, MissionClearAll):
            return self.mission.handle_clear(rec.mission_type, peer, sysid, compid)
        if isinstance(rec, MissionSetCurrent):
            if self._wire_seq_ok(rec.seq) and self.autopilot.set_current(rec.seq + self.flavour.seq_offset):
                return [Outbound(self._mission_current(), peer)]
            return []
        if isinstance(rec, MissionAck):
            return []
        if isinstance(rec, SetPositionTargetGlobalInt):
            self._position_target_global(rec)
            return []
        if isinstance(rec, SetPositionTargetLocalNed):
            self._position_target_local(rec)
            return []
        if isinstance(rec, ParamRequestList):
            n = len(self.params)
            return [Outbound(self._param_value(i), peer) for i in range(n)]
        if isinstance(rec, ParamRequestRead):
            index = rec.param_index
            if index < 0:
                p = self.params.get(rec.param_id)
                if p is None:
                    return []
                index = self.params.index(p.name)
            if self.params.at(index) is None:
                return []
            return [Outbound(self._param_value(index), peer)]
        if isinstance(rec, ParamSet):
            return self._param_set(rec, peer)
        if isinstance(rec, Timesync):
            if rec.tc1 == 0:
                return [Outbound(Timesync(tc1=int(self.boot_s * 1e9), ts1=rec.ts1), peer)]
            return []
        if isinstance(rec, RequestDataStream):
            self._request_data_stream(rec, peer)
            return []
        if isinstance(rec, Heartbeat):
            return []
        self.counters.ignored += 1
        return []

    # --- commands ----------------------------------------------------------------------

    def _command(self, rec, sysid: int, compid: int, peer) -> list[Outbound]:
        if isinstance(rec, CommandLong):
            frame = C.MAV_FRAME_GLOBAL_RELATIVE_ALT
            p = (rec.param1, rec.param2, rec.param3, rec.param4, rec.param5, rec.param6, rec.param7)
        else:
            frame = rec.frame
            p = (rec.param1, rec.param2, rec.param3, rec.param4, rec.x, rec.y, rec.z)
        extra: list[Outbound] = []
        try:
            result = self._run_command(rec.command, p, frame, isinstance(rec, CommandInt), extra, peer)
        except (ValueError, OverflowError):
            result = C.MAV_RESULT_DENIED
        ack = Outbound(CommandAck(command=rec.command, result=result, progress=0, result_param2=0, target_system=sysid, target_component=compid), peer)
        return [ack] + extra

    def _run_command(self, cmd: int, p, frame: int, is_int: bool, extra: list, peer) -> int:
        ap = self.autopilot
        ok, denied = C.MAV_RESULT_ACCEPTED, C.MAV_RESULT_DENIED
        if cmd == C.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                ap.arm()
                return ok
            if p[0] == 0.0:
                if ap.flying and p[1] != 21196.0:
                    return denied  # disarm in flight only when forced
                ap.disarm()
                ap.landed = ap.landed or ap.state.alt_m <= self.home[2] + 0.5
                return ok
            return denied
        if cmd == C.MAV_CMD_NAV_TAKEOFF:
            return self.flavour.takeoff(self, p)
        if cmd == C.MAV_CMD_DO_SET_MODE:
            return self.flavour.do_set_mode(self, p)
        if cmd == C.MAV_CMD_DO_REPOSITION:
            return self._reposition(p, frame)
        if cmd == C.MAV_CMD_MISSION_START:
            if not self.has_mission:
                return C.MAV_RESULT_FAILED
            first = int(p[0]) if math.isfinite(p[0]) else 0
            if not 0 <= first < len(self.mission.items):
                return denied
            self.flavour.on_reposition(self)  # leaves offboard, if in it
            self.start()
            ap.start_mission()
            if first > 0:
                ap.set_current(first + self.flavour.seq_offset)
            return ok
        if cmd == C.MAV_CMD_CONDITION_YAW:
            if self.vehicle != "copter":
                return C.MAV_RESULT_UNSUPPORTED
            angle, rate, direction, relative = p[0], p[1], p[2], p[3]
            if not (0.0 <= angle <= 360.0) or relative not in (0.0, 1.0) or not math.isfinite(rate) or rate < 0:
                return denied
            if relative:
                target = ap.state.heading_rad + math.radians(angle) * (-1.0 if direction < 0 else 1.0)
            else:
                target = math.radians(angle)
            ap.condition_yaw(target, math.radians(rate) if rate > 0 else None)
            return ok
        if cmd == C.MAV_CMD_DO_CHANGE_SPEED:
            speed = p[1]
            if speed == -2.0:
                ap.change_speed(None)
                return ok
            if speed == -1.0 or int(p[0]) in (2, 3):
                return ok
            if not math.isfinite(speed) or not ap.limits.min_speed_m_s <= speed <= ap.limits.max_speed_m_s:
                return denied
            ap.change_speed(speed)
            return ok
        if cmd == C.MAV_CMD_GUIDED_CHANGE_HEADING:
            if self.vehicle != "plane":
                return C.MAV_RESULT_UNSUPPORTED
            if int(p[0]) not in (0, 1) or not (0.0 <= p[1] <= 360.0):
                return denied
            return ok if ap.change_heading(math.radians(p[1])) else C.MAV_RESULT_FAILED
        if cmd == C.MAV_CMD_GUIDED_CHANGE_ALTITUDE:
            alt = self._alt_local(frame if is_int else C.MAV_FRAME_GLOBAL_RELATIVE_ALT, p[6])
            if self.vehicle != "plane":
                return C.MAV_RESULT_UNSUPPORTED
            if alt is None or not math.isfinite(alt):
                return denied
            if not ap.mode_is("GUIDED"):
                return C.MAV_RESULT_FAILED
            ap.set_guided_position(None, None, alt, None, None, None)
            return ok
        if cmd == C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return ok if self.set_internal_mode(ap.modes["RTL"]) else C.MAV_RESULT_FAILED
        if cmd == C.MAV_CMD_NAV_LAND:
            if self.vehicle != "copter":
                return C.MAV_RESULT_UNSUPPORTED
            return ok if self.set_internal_mode(ap.modes["LAND"]) else C.MAV_RESULT_FAILED
        if cmd in (C.MAV_CMD_DO_SET_MISSION_CURRENT,):
            seq = int(p[0]) if math.isfinite(p[0]) else -1
            if not self._wire_seq_ok(seq) and not (seq == 0 and not self.mission.items):
                return denied
            if not ap.set_current(seq + self.flavour.seq_offset):
                return denied
            extra.append(Outbound(self._mission_current(), peer))
            return ok
        if cmd == C.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(int(p[0]), p[1], peer)
        if cmd == C.MAV_CMD_GET_MESSAGE_INTERVAL:
            stream = self._peer_streams.get(peer, {}).get(int(p[0])) or self._streams.get(int(p[0]))
            interval = -1 if stream is None or stream.interval_s < 0 else int(stream.interval_s * 1e6)
            extra.append(Outbound(MessageInterval(message_id=int(p[0]), interval_us=interval if stream else 0), peer))
            return ok
        if cmd == C.MAV_CMD_REQUEST_MESSAGE:
            records = self._request_message(int(p[0]) if math.isfinite(p[0]) else -1)
            if records is None:
                return C.MAV_RESULT_UNSUPPORTED if record_type_for_id(int(p[0])) or 0 <= p[0] < 2**24 else denied
            extra.extend(Outbound(r, peer) for r in records)
            return ok
        if cmd == C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            extra.append(Outbound(self._autopilot_version(), peer))
            return ok
        if cmd == C.MAV_CMD_GET_HOME_POSITION:
            extra.append(Outbound(self._home_position(), peer))
            return ok
        if cmd == C.MAV_CMD_DO_SET_HOME:
            if p[0] == 1.0:
                self.home = (ap.state.north_m, ap.state.east_m, ap.state.alt_m)
            else:
                alt = self._alt_local(frame if is_int else C.MAV_FRAME_GLOBAL, p[6])
                if not (-90 <= p[4] <= 90 and -180 <= p[5] <= 180) or alt is None:
                    return denied
                n, e, _ = self.to_local(p[4], p[5], 0.0)
                self.home = (n, e, alt)
            ap.home = self.home
            return ok
        return C.MAV_RESULT_UNSUPPORTED

    def set_internal_mode(self, custom_mode: int) -> bool:
        """Switch the autopilot to one of its (ArduPilot-numbered) modes; AUTO needs a mission."""
        ap = self.autopilot
        if custom_mode == ap.modes.get("AUTO") and not self.has_mission:
            return False
        was_auto = ap.mode_is("AUTO")
        if not ap.set_mode(custom_mode):
            return False
        if ap.mode_is("AUTO") and not was_auto:
            ap.mission_started = True
        return True

    def _reposition(self, p, frame: int) -> int:
        ap = self.autopilot
        lat, lon, z = p[4], p[5], p[6]
        if not ap.flying:
            return C.MAV_RESULT_FAILED
        refusal = self.flavour.reposition_refusal(self, int(p[1]) if math.isfinite(p[1]) else 0)
        if refusal is not None:
            return refusal
        s = ap.state
        if math.isnan(lat) or math.isnan(lon) or (lat == 0 and lon == 0):
            north, east = s.north_m, s.east_m
        else:
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                return C.MAV_RESULT_DENIED
            north, east, _ = self.to_local(lat, lon, 0.0)
        if math.hypot(north - self.home[0], east - self.home[1]) > 100_000:
            return C.MAV_RESULT_DENIED
        alt = s.alt_m if math.isnan(z) else self._alt_local(frame, z)
        if alt is None:
            return C.MAV_RESULT_DENIED
        if p[0] > 0 and math.isfinite(p[0]):
            ap.change_speed(min(max(p[0], ap.limits.min_speed_m_s), ap.limits.max_speed_m_s))
        self.flavour.on_reposition(self)
        radius = p[2] if math.isfinite(p[2]) and p[2] > 0 else None  # plane: loiter radius
        ap.reposition(north, east, alt, radius, clockwise=p[3] != 1.0)  # plane: param4 1 = counter-clockwise
        return C.MAV_RESULT_ACCEPTED

    def _guided_mission_item(self, rec, sysid, compid, peer) -> list[Outbound]:
        """MISSION_ITEM(_INT) with current = 2: ArduPilot's "fly to here" in GUIDED."""
        ap = self.autopilot
        alt = self._alt_local(rec.frame, rec.z)
        result = C.MAV_MISSION_ERROR
        if ap.mode_is("GUIDED") and ap.flying and alt is not None and -90 <= rec.x <= 90 and -180 <= rec.y <= 180:
            north, east, _ = self.to_local(rec.x, rec.y, 0.0)
            self.flavour.on_reposition(self)
            ap.reposition(north, east, alt)
            result = C.MAV_MISSION_ACCEPTED
        return [Outbound(MissionAck(target_system=sysid, target_component=compid, type=result, mission_type=0), peer)]

    # --- guided targets ------------------------------------------------------------------

    def _position_target_global(self, rec: SetPositionTargetGlobalInt) -> None:
        mask = rec.type_mask
        alt = None if mask & C.POSITION_TARGET_TYPEMASK_Z_IGNORE else self._alt_local(rec.coordinate_frame, rec.alt_m)
        if alt is None and not mask & C.POSITION_TARGET_TYPEMASK_Z_IGNORE:
            self.counters.ignored += 1
            return
        north = east = None
        if not mask & (C.POSITION_TARGET_TYPEMASK_X_IGNORE | C.POSITION_TARGET_TYPEMASK_Y_IGNORE):
            if not (-90 <= rec.lat_deg <= 90 and -180 <= rec.lon_deg <= 180):
                self.counters.ignored += 1
                return
            north, east, _ = self.to_local(rec.lat_deg, rec.lon_deg, 0.0)
        velocity = None
        if not mask & (C.POSITION_TARGET_TYPEMASK_VX_IGNORE | C.POSITION_TARGET_TYPEMASK_VY_IGNORE):
            vz = 0.0 if mask & C.POSITION_TARGET_TYPEMASK_VZ_IGNORE else rec.velocity_down_m_s
            velocity = (rec.velocity_north_m_s, rec.velocity_east_m_s, -vz)
        self._guided_target(north, east, alt, velocity, rec.yaw_rad, rec.yaw_rate_rad_s, mask)

    def _position_target_local(self, rec: SetPositionTargetLocalNed) -> None:
        ap = self.autopilot
        s = ap.state
        mask = rec.type_mask
        frame = rec.coordinate_frame
        pos_ignored = mask & (C.POSITION_TARGET_TYPEMASK_X_IGNORE | C.POSITION_TARGET_TYPEMASK_Y_IGNORE)
        z_ignored = mask & C.POSITION_TARGET_TYPEMASK_Z_IGNORE
        vel_ignored = mask & (C.POSITION_TARGET_TYPEMASK_VX_IGNORE | C.POSITION_TARGET_TYPEMASK_VY_IGNORE)
        dn, de, dd = rec.north_m, rec.east_m, rec.down_m
        vn, ve, vd = rec.velocity_north_m_s, rec.velocity_east_m_s, rec.velocity_down_m_s
        if frame in (C.MAV_FRAME_BODY_NED, C.MAV_FRAME_BODY_OFFSET_NED, C.MAV_FRAME_BODY_FRD):
            c, sn = math.cos(s.heading_rad), math.sin(s.heading_rad)
            dn, de = c * dn - sn * de, sn * dn + c * de
            vn, ve = c * vn - sn * ve, sn * vn + c * ve
        if frame == C.MAV_FRAME_LOCAL_NED:
            north, east, alt = dn, de, -dd
        elif frame in (C.MAV_FRAME_LOCAL_OFFSET_NED, C.MAV_FRAME_BODY_OFFSET_NED, C.MAV_FRAME_BODY_NED,
                       C.MAV_FRAME_BODY_FRD):
            north, east, alt = s.north_m + dn, s.east_m + de, s.alt_m - dd
        else:
            self.counters.ignored += 1
            return
        velocity = None if vel_ignored else (vn, ve, 0.0 if mask & C.POSITION_TARGET_TYPEMASK_VZ_IGNORE else -vd)
        self._guided_target(None if pos_ignored else north, None if pos_ignored else east,
                            None if z_ignored else alt, velocity, rec.yaw_rad, rec.yaw_rate_rad_s, mask)

    def _guided_target(self, north, east, alt, velocity, yaw_rad, yaw_rate, mask) -> None:
        values = [v for v in (north, east, alt, yaw_rad, yaw_rate) if v is not None] + list(velocity or ())
        if not all(math.isfinite(v) for v in values):
            self.counters.ignored += 1
            return
        yaw = None if mask & C.POSITION_TARGET_TYPEMASK_YAW_IGNORE else yaw_rad
        rate = None if mask & C.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else yaw_rate
        if velocity is not None:
            own = self.scenario.ownship
            speed = math.hypot(velocity[0], velocity[1])
            if speed > own.speed_m_s:  # the model would clip it anyway; keep the direction
                velocity = (velocity[0] * own.speed_m_s / speed, velocity[1] * own.speed_m_s / speed, velocity[2])
        if not self.flavour.setpoint(self, Target(north, east, alt, velocity, yaw, rate)):
            self.counters.ignored += 1

    def fly_guided_target(self, target: Target) -> bool:
        """Hand a target to the autopilot's GUIDED mode; False if it cannot take it now."""
        ap = self.autopilot
        if target.empty:
            # Nothing to fly to (e.g. acceleration only): a yaw, if any, and keep the present target.
            if target.yaw_rad is not None and ap.is_copter and ap.mode_is("GUIDED") and ap.flying:
                ap.condition_yaw(target.yaw_rad, None)
                return True
            return False
        return ap.set_guided_position(target.north_m, target.east_m, target.alt_m, target.velocity, target.yaw_rad,
                                      target.yaw_rate_rad_s)

    # --- parameters ----------------------------------------------------------------------

    def _param_value(self, index: int) -> ParamValue:
        p = self.params.at(index)
        return ParamValue(param_id=p.name, param_value=self.flavour.encode_param(p.value, p.type), param_type=p.type, param_count=len(self.params), param_index=index)

    def _param_set(self, rec: ParamSet, peer) -> list[Outbound]:
        p = self.params.get(rec.param_id)
        if p is None:
            return []
        value = self.flavour.decode_param(rec.param_value, p.type)
        if p.name == "SIM_START" and self.started:
            pass  # a started scenario cannot be held again
        elif value is not None and self.params.set(p.name, value):
            self._apply_param(p.name)
        return [Outbound(self._param_value(self.params.index(p.name)), None)]

    def _apply_param(self, name: str) -> None:
        if name == "SIM_START" and self.params.value(name) == 1:
            self.start()
        elif name in ("SIM_ADSB_RATE", "SIM_ADSB_STREAM"):
            default = self._streams[message_id(AdsbVehicle)]
            default.default_s = default.interval_s = (1.0 / self.params.value("SIM_ADSB_RATE")
                                                      if self._adsb_streamed_by_default() else -1.0)
            default.due_s = self.boot_s
        else:
            self.autopilot.limits = self._limits()

    # --- message intervals ---------------------------------------------------------------

    def _adsb_streamed_by_default(self) -> bool:
        param = self.params.get("SIM_ADSB_STREAM")
        return param is None or param.value == 1

    def _set_interval(self, msg_id: int, interval_us: float, peer=None) -> int:
        """Set a stream's interval for one client (``peer``), or the default for all (None)."""
        default = self._streams.get(msg_id)
        if default is None:
            return C.MAV_RESULT_DENIED if record_type_for_id(msg_id) is None else C.MAV_RESULT_UNSUPPORTED
        if not math.isfinite(interval_us) or interval_us < -1:
            return C.MAV_RESULT_DENIED
        if peer is None:
            stream = default
        elif interval_us == 0:  # back to the shared default
            self._peer_streams.get(peer, {}).pop(msg_id, None)
            return C.MAV_RESULT_ACCEPTED
        else:
            stream = self._peer_streams.setdefault(peer, {}).setdefault(msg_id, _Stream(default.default_s,
                                                                                       default.interval_s))
        if interval_us == 0:
            stream.interval_s = stream.default_s
        elif interval_us == -1:
            stream.interval_s = -1.0
        else:
            stream.interval_s = max(interval_us / 1e6, 0.01)
        if msg_id == message_id(AdsbVehicle) and stream.interval_s > 0:
            # no faster than the receiver (SIM_ADSB_RATE): ArduPilot too sends each aircraft of its list at most
            # once a second, however often ADSB_VEHICLE is asked for
            stream.interval_s = max(stream.interval_s, 1.0 / self.params.value("SIM_ADSB_RATE"))
        stream.due_s = self.boot_s
        return C.MAV_RESULT_ACCEPTED

    #: MAV_DATA_STREAM groups as ArduPilot fills them (of the messages simulated here).
    DATA_STREAMS = {
        2: (SysStatus, MissionCurrent, GpsRawInt, NavControllerOutput, PositionTargetGlobalInt),  # EXTENDED_STATUS
        6: (GlobalPositionInt, LocalPositionNed),  # POSITION
        10: (Attitude,),  # EXTRA1
        11: (VfrHud,),  # EXTRA2
        12: (SystemTime,),  # EXTRA3
    }

    def _request_data_stream(self, rec: RequestDataStream, peer) -> None:
        """The deprecated REQUEST_DATA_STREAM: a rate in Hz for a group (0 = all)."""
        groups = self.DATA_STREAMS.values() if rec.req_stream_id == 0 else [self.DATA_STREAMS.get(rec.req_stream_id, ())]
        stop = rec.start_stop == 0 or rec.req_message_rate == 0
        for group in groups:
            for cls in group:
                self._set_interval(message_id(cls), -1 if stop else 1e6 / rec.req_message_rate, peer)

    def _request_message(self, msg_id: int) -> list | None:
        if msg_id == message_id(AutopilotVersion):
            return [self._autopilot_version()]
        if msg_id in self._streams:
            return self._stream_records(msg_id)
        return None

    def _autopilot_version(self) -> AutopilotVersion:
        return AutopilotVersion(capabilities=self.flavour.capabilities, flight_sw_version=self.flavour.flight_sw_version, middleware_sw_version=0, os_sw_version=0, board_version=0, flight_custom_version=tuple(b"simbrdg\x00"), middleware_custom_version=(0,) * 8, os_custom_version=(0,) * 8,
                                vendor_id=0x1209, product_id=0x5741, uid=0x53494D0000000001)

    # --- time ----------------------------------------------------------------------------

    def start(self) -> None:
        """Release the hold: the scenario clock starts at the next step."""
        if not self.started:
            self.started = True
            self.params.set("SIM_START", 1)
            self._record_trace()
            self.flavour.on_start(self)

    def next_step_boot_s(self) -> float:
        return self._next_step_boot_s

    def advance(self, boot_s: float, wall_s: float, until_t_s: float | None = None) -> list[Outbound]:
        """Run every physics step due by ``boot_s`` (but none past scenario time ``until_t_s``)
        and send what is due meanwhile."""
        out: list[Outbound] = [Outbound(r, p) for r, p in self.mission.tick(wall_s)]
        while self._next_step_boot_s <= boot_s + 1e-9:
            if until_t_s is not None and self.t_s >= until_t_s - 1e-9:
                break
            self.boot_s = self._next_step_boot_s
            self.flavour.step(self)
            self._step()
            out.extend(self._events())  # what happened in the step comes before the state after it
            out.extend(self._due_streams())
            self._next_step_boot_s = self.boot_s + self.step_s
        return out

    def _step(self) -> None:
        if not self.started:
            return
        ap = self.autopilot
        before = ap.state.heading_rad
        ap.step(self.step_s)
        self._yaw_rate = wrap_pi(ap.state.heading_rad - before) / self.step_s
        self.step_index += 1
        self.t_s = self.step_index * self.step_s
        self.traffic.advance(self.t_s, ap.state)
        if self.step_index % self.steps_per_trace == 0:
            self._record_trace()

    def _record_trace(self) -> None:
        s = self.autopilot.state
        t = self.step_index // self.steps_per_trace * self.trace_dt_s
        truth = self.traffic.truth(t)
        self.trace_rows.append((round(t, 9), s.north_m, s.east_m, s.alt_m, *truth.reshape(-1).tolist()))

    def _events(self) -> list[Outbound]:
        out = []
        for kind, value in self.autopilot.events:
            if kind == "reached":
                seq = value - self.flavour.seq_offset
                if seq >= 0:
                    out.append(Outbound(MissionItemReached(seq=seq)))
                    out.append(Outbound(StatusText(severity=C.MAV_SEVERITY_INFO, text=f"Reached command #{seq}")))
            elif kind == "text":
                out.append(Outbound(StatusText(severity=C.MAV_SEVERITY_INFO, text=str(value))))
            elif kind == "warning":
                out.append(Outbound(StatusText(severity=C.MAV_SEVERITY_WARNING, text=str(value))))
        self.autopilot.events.clear()
        current = (self.autopilot.current_seq, self.autopilot.mission_complete, self.autopilot.mode)
        if current != self._last_mission_current:
            self._last_mission_current = current
            out.append(Outbound(self._mission_current()))
        return out

    def _due_streams(self) -> list[Outbound]:
        out = []
        made: dict[int, list] = {}  # one set of records per message and step, however many clients get it

        def records(msg_id):
            if msg_id not in made:
                made[msg_id] = self._stream_records(msg_id)
            return made[msg_id]

        def due(stream) -> bool:
            if stream.interval_s <= 0 or self.boot_s + 1e-9 < stream.due_s:
                return False
            stream.due_s += stream.interval_s
            if stream.due_s < self.boot_s:
                stream.due_s = self.boot_s + stream.interval_s
            return True

        for msg_id, stream in self._streams.items():
            if due(stream):
                exclude = frozenset(p for p, own in self._peer_streams.items() if msg_id in own)
                out.extend(Outbound(r, None, exclude) for r in records(msg_id))
        for peer, own in self._peer_streams.items():
            for msg_id, stream in own.items():
                if due(stream):
                    out.extend(Outbound(r, peer) for r in records(msg_id))
        return out

    # --- telemetry -----------------------------------------------------------------------

    @property
    def time_boot_ms(self) -> int:
        return int(round(self.boot_s * 1000.0))

    def _stream_records(self, msg_id: int) -> list:
        make = self._stream_makers.get(msg_id)
        return make() if make else []

    def _heartbeat(self) -> Heartbeat:
        ap = self.autopilot
        base, custom = self.flavour.heartbeat_modes(self)
        mav_type = C.MAV_TYPES[self.vehicle]
        status = C.MAV_STATE_ACTIVE if ap.flying else C.MAV_STATE_STANDBY
        return Heartbeat(type=mav_type, autopilot=self.flavour.mav_autopilot, base_mode=base, custom_mode=custom, system_status=status, mavlink_version=3)

    def _sys_status(self) -> SysStatus:
        health = SENSORS | self.flavour.sys_status_extra_health
        return SysStatus(onboard_control_sensors_present=SENSORS, onboard_control_sensors_enabled=SENSORS, onboard_control_sensors_health=health, load=150, voltage_battery_v=12.6, current_battery_a=1.5 if self.autopilot.flying else 0.2, battery_remaining_pct=95)

    def _system_time(self) -> SystemTime:
        return SystemTime(time_unix_usec=int((self._epoch + self.boot_s) * 1e6), time_boot_ms=self.time_boot_ms)

    def _position(self):
        s = self.autopilot.state
        if s is not self._position_of:  # one conversion per physics step, however many messages carry it
            self._position_of, self._position_geo = s, self.to_geodetic(s.north_m, s.east_m, s.alt_m)
        return (s, *self._position_geo)

    def _gps_raw(self) -> GpsRawInt:
        s, lat, lon, alt = self._position()
        return GpsRawInt(time_usec=int(self.boot_s * 1e6), fix_type=C.GPS_FIX_TYPE_3D_FIX, lat_deg=lat, lon_deg=lon, alt_m=alt, hdop=0.8, vdop=1.2,
                         ground_speed_m_s=s.ground_speed_m_s, course_deg=math.degrees(s.course_rad) % 360.0, satellites_visible=14)

    def _global_position(self) -> GlobalPositionInt:
        s, lat, lon, alt = self._position()
        return GlobalPositionInt(time_boot_ms=self.time_boot_ms, lat_deg=lat, lon_deg=lon, alt_m=alt, relative_alt_m=s.alt_m - self.home[2], velocity_north_m_s=s.velocity_north_m_s,
                                 velocity_east_m_s=s.velocity_east_m_s, velocity_down_m_s=-s.velocity_up_m_s, heading_deg=math.degrees(s.heading_rad) % 360.0)

    def _local_position(self) -> LocalPositionNed:
        s = self.autopilot.state
        return LocalPositionNed(time_boot_ms=self.time_boot_ms, north_m=s.north_m, east_m=s.east_m, down_m=-s.alt_m, velocity_north_m_s=s.velocity_north_m_s,
                                velocity_east_m_s=s.velocity_east_m_s, velocity_down_m_s=-s.velocity_up_m_s)

    def _attitude(self) -> Attitude:
        s = self.autopilot.state
        v = s.ground_speed_m_s
        course_rate = self._yaw_rate if self.vehicle == "plane" else 0.0
        roll = math.atan2(v * course_rate, GRAVITY_M_S2) if self.autopilot.flying else 0.0
        pitch = math.atan2(s.velocity_up_m_s, v) if v > 1.0 else 0.0
        return Attitude(time_boot_ms=self.time_boot_ms, roll_rad=roll, pitch_rad=pitch, yaw_rad=s.heading_rad, roll_rate_rad_s=0.0, pitch_rate_rad_s=0.0, yaw_rate_rad_s=self._yaw_rate)

    def _vfr_hud(self) -> VfrHud:
        s, _, _, alt = self._position()
        throttle = 45.0 if self.autopilot.flying else 0.0
        return VfrHud(airspeed_m_s=s.ground_speed_m_s, groundspeed_m_s=s.ground_speed_m_s, heading_deg=round(math.degrees(s.heading_rad)) % 360, throttle_pct=throttle,
                      alt_m=alt, climb_m_s=s.velocity_up_m_s)

    def _home_position(self) -> HomePosition:
        lat, lon, alt = self.to_geodetic(*self.home)
        return HomePosition(lat_deg=lat, lon_deg=lon, alt_m=alt, north_m=self.home[0], east_m=self.home[1], down_m=-self.home[2], q=(1.0, 0.0, 0.0, 0.0),
                            time_usec=int(self.boot_s * 1e6))

    def _nav_controller_output(self) -> NavControllerOutput:
        ap, s = self.autopilot, self.autopilot.state
        target = ap.nav_target if ap.flying else None
        course_deg = math.degrees(s.course_rad) % 360.0
        if target is None:
            return NavControllerOutput(nav_roll_deg=0.0, nav_pitch_deg=0.0, nav_bearing_deg=course_deg, target_bearing_deg=course_deg, wp_distance_m=0.0, alt_error_m=0.0, airspeed_error_m_s=0.0, crosstrack_error_m=0.0)
        dn, de = target[0] - s.north_m, target[1] - s.east_m
        bearing = math.degrees(math.atan2(de, dn)) % 360.0
        return NavControllerOutput(nav_roll_deg=0.0, nav_pitch_deg=0.0, nav_bearing_deg=course_deg, target_bearing_deg=bearing, wp_distance_m=math.hypot(dn, de), alt_error_m=target[2] - s.alt_m, airspeed_error_m_s=0.0, crosstrack_error_m=0.0)

    def _position_target(self) -> list[PositionTargetGlobalInt]:
        """What GUIDED is steering for, as ArduPilot reports it (nothing outside GUIDED)."""
        ap = self.autopilot
        if not ap.mode_is("GUIDED") or not ap.flying or ap.nav_target is None:
            return []
        lat, lon, alt = self.to_geodetic(*ap.nav_target)
        mask = POSITION_ONLY  # a position target
        return [PositionTargetGlobalInt(time_boot_ms=self.time_boot_ms, coordinate_frame=C.MAV_FRAME_GLOBAL_INT, type_mask=mask, lat_deg=lat, lon_deg=lon, alt_m=alt)]

    def _extended_sys_state(self) -> ExtendedSysState:
        ap = self.autopilot
        if ap.landed and ap.taking_off_to_m is None:
            landed = C.MAV_LANDED_STATE_ON_GROUND
        elif ap.taking_off_to_m is not None:
            landed = C.MAV_LANDED_STATE_TAKEOFF
        elif ap.is_copter and (ap.mode_is("LAND") or ap._descending_to_ground()):
            landed = C.MAV_LANDED_STATE_LANDING
        else:
            landed = C.MAV_LANDED_STATE_IN_AIR
        return ExtendedSysState(vtol_state=0, landed_state=landed)

    def _mission_current(self) -> MissionCurrent:
        ap = self.autopilot
        n = len(ap.mission)  # home included
        offset = self.flavour.seq_offset
        if n <= 1:
            return MissionCurrent(seq=0, total=65535 if offset == 0 else 0, mission_state=C.MISSION_STATE_NO_MISSION, mission_mode=int(ap.mode_is("AUTO")))
        if ap.mission_complete:
            state = C.MISSION_STATE_COMPLETE
        elif ap.mode_is("AUTO") and ap.mission_started and self.started:
            state = C.MISSION_STATE_ACTIVE
        elif ap.mission_started:
            state = C.MISSION_STATE_PAUSED
        else:
            state = C.MISSION_STATE_NOT_STARTED
        return MissionCurrent(seq=max(0, ap.current_seq - offset), total=n - 1, mission_state=state, mission_mode=int(ap.mode_is("AUTO")))

    def _adsb(self) -> list[AdsbVehicle]:
        receiver = self.params.get("ADSB_TYPE")
        if receiver is not None and receiver.value == 0:
            return []  # ADS-B disabled: the autopilot relays nothing
        out = []
        for r in self.traffic.reports(self.t_s):
            lat, lon, alt = self.to_geodetic(r.north_m, r.east_m, r.alt_m)
            flags = (C.ADSB_FLAGS_VALID_COORDS | C.ADSB_FLAGS_VALID_ALTITUDE | C.ADSB_FLAGS_VALID_VELOCITY
                     | C.ADSB_FLAGS_VALID_SQUAWK | C.ADSB_FLAGS_VERTICAL_VELOCITY_VALID)
            heading = None
            if r.ground_speed_m_s > 0.1:
                flags |= C.ADSB_FLAGS_VALID_HEADING
                heading = math.degrees(r.course_rad) % 360.0
            callsign = r.intruder.callsign or ""
            if callsign:
                flags |= C.ADSB_FLAGS_VALID_CALLSIGN
            out.append(AdsbVehicle(icao_address=int(r.intruder.icao, 16), lat_deg=lat, lon_deg=lon,
                                   altitude_type=C.ADSB_ALTITUDE_TYPE_GEOMETRIC, altitude_m=alt, heading_deg=heading,
                                   horizontal_velocity_m_s=r.ground_speed_m_s, vertical_velocity_m_s=r.velocity_up_m_s,
                                   callsign=callsign, emitter_type=self.options.emitter_type, tslc_s=round(r.tslc_s),
                                   flags=flags, squawk=self.options.squawk))
        own_icao = int(self.params.value("ADSB_ICAO_ID"))
        if self.options.adsb_ownship and own_icao:
            s, lat, lon, alt = self._position()
            flags = (C.ADSB_FLAGS_VALID_COORDS | C.ADSB_FLAGS_VALID_ALTITUDE | C.ADSB_FLAGS_VALID_VELOCITY
                     | C.ADSB_FLAGS_VALID_HEADING | C.ADSB_FLAGS_VERTICAL_VELOCITY_VALID | C.ADSB_FLAGS_VALID_SQUAWK)
            out.append(AdsbVehicle(icao_address=own_icao, lat_deg=lat, lon_deg=lon,
                                   altitude_type=C.ADSB_ALTITUDE_TYPE_GEOMETRIC, altitude_m=alt,
                                   heading_deg=math.degrees(s.course_rad) % 360.0,
                                   horizontal_velocity_m_s=s.ground_speed_m_s, vertical_velocity_m_s=s.velocity_up_m_s,
                                   emitter_type=C.ADSB_EMITTER_TYPE_UAV, flags=flags, squawk=self.options.squawk))
        return out

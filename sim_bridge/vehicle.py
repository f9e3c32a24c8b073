"""The simulated vehicle as a MAVLink system: records in, records out. No sockets, no clocks.

Theory of operation
-------------------
:class:`SimVehicle` is the whole simulator minus I/O. The shell feeds it the
records each client sent (:meth:`SimVehicle.handle`) and calls
:meth:`SimVehicle.advance` with the simulated time since boot and the wall
time; both return :class:`Outbound` records, addressed to one client (``peer``)
or to all of them (``peer=None``).

Its parts: the autopilot (:mod:`sim_bridge.autopilot`, neutral modes), the
flavour that shows it as ArduPilot or PX4 (:mod:`sim_bridge.flavours`, built
first from plain inputs, attached to the vehicle once it is complete), the
mission protocol (:mod:`sim_bridge.mission`), the commands
(:mod:`sim_bridge.commands`, a MAV_CMD -> handler table), the streams
(:mod:`sim_bridge.telemetry`) and the traffic (:mod:`sim_bridge.traffic`).
Each received message goes to its handler by record type
(:attr:`SimVehicle._handlers`).

Time. The physics runs in fixed steps of ``step_s`` on the boot timeline, so
the trajectory depends only on the scenario, the seed and the commands
received, never on the wall clock or ``--speedup``. While the scenario is held
(its clock ``t_s`` stays 0) the boot clock runs on, the streams flow and the
vehicle hangs where it starts; MAV_CMD_MISSION_START or SIM_START = 1 starts
it. Every MAVLink timestamp is the boot clock. The mission protocol's
timeouts are wall time, since they are the peer's.

Frames. The autopilot works in the scenario's local level frame about the
scenario origin, which is also the EKF origin of LOCAL_POSITION_NED; home is
the start position on the ground. Lat/lon/AMSL go through
:mod:`companion.core.frames`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

from companion.config.scenario import Scenario
from companion.core import frames
from companion.core.sensing import SensorParams
from companion.core.vehicle import VehicleState, level_flight_state
from companion.protocol import (
    CommandAck,
    CommandInt,
    CommandLong,
    Heartbeat,
    Inbound,
    MissionAck,
    MissionClearAll,
    MissionCount,
    MissionItem,
    MissionItemInt,
    MissionRequest,
    MissionRequestInt,
    MissionRequestList,
    MissionSetCurrent,
    ParamRequestList,
    ParamRequestRead,
    ParamSet,
    ParamValue,
    RequestDataStream,
    SetMode,
    SetPositionTargetGlobalInt,
    SetPositionTargetLocalNed,
    Timesync,
)
from companion.protocol import constants as C
from sim_bridge.autopilot import Autopilot, NavItem, wrap_pi
from sim_bridge.commands import Call, Commands
from sim_bridge.flavours import Setup, make_flavour
from sim_bridge.mission import MissionServer
from sim_bridge.telemetry import Outbound, Telemetry
from sim_bridge.traffic import PERFECT, RandomTrafficSource, RandomTrafficSpec, TrafficSource

SYSTEM_ID = 1
COMPONENT_ID = 1
#: Longest physics step (s); the scenario's dt_s is split into equal steps no longer than this.
MAX_STEP_S = 0.1


@dataclass(frozen=True)
class SimOptions:
    start_now: bool = False
    start_grounded: bool = False
    adsb_rate_hz: float = 2.0
    sensor: SensorParams = PERFECT  # the receiver's noise, latency and losses (its rate is adsb_rate_hz)
    seed: int = 0  # with the scenario's id, the sensor's stream (companion.core.sensing.encounter_generator)
    epoch_unix_s: float | None = None  # SYSTEM_TIME's clock at boot; None: the wall clock
    emitter_type: int = C.ADSB_EMITTER_TYPE_LIGHT
    squawk: int = 1200
    adsb_ownship: bool = False  # also report the ownship's own ADS-B Out (needs ownship.icao)
    autopilot: str = "ardupilot"  # the flavour: "ardupilot" or "px4" (sim_bridge.flavours)
    random_traffic: RandomTrafficSpec | None = None  # an endless random stream besides the scenario's
    loop_mission: bool = False  # end the scenario's mission with a DO_JUMP to its first waypoint, for ever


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
        self.max_speed_m_s = own.speed_m_s
        self.origin = frames.Origin.from_degrees(scenario.origin.lat_deg, scenario.origin.lon_deg,
                                                 scenario.origin.alt_m)
        k = max(1, math.ceil(scenario.simulation.dt_s / MAX_STEP_S - 1e-9))
        self.trace_dt_s = scenario.simulation.dt_s
        self.steps_per_trace = k
        self.step_s = scenario.simulation.dt_s / k
        self.started = options.start_now or options.start_grounded
        # 1. the flavour's configuration, from plain inputs
        self.flavour = make_flavour(options.autopilot, Setup(
            vehicle=own.vehicle, speed_m_s=own.speed_m_s, max_accel_m_s2=own.max_accel_m_s2,
            adsb_rate_hz=options.adsb_rate_hz, own_icao=int(own.icao, 16) if own.icao else 0,
            start_grounded=options.start_grounded, held=not self.started))
        self.params = self.flavour.params
        # 2. the vehicle, built from it
        self.home = (own.north_m, own.east_m, 0.0)
        if options.start_grounded:
            state = VehicleState(own.north_m, own.east_m, 0.0, 0.0, 0.0, 0.0, self._initial_heading())
        else:
            state = level_flight_state(own.north_m, own.east_m, own.alt_m, self._initial_heading(), own.speed_m_s)
        self.autopilot = Autopilot(own.vehicle, own.model(), state, self.home, self.flavour.limits(),
                                   own.max_accel_m_s2, armed=not options.start_grounded,
                                   landed=options.start_grounded, mode=self.flavour.initial_mode,
                                   rules=self.flavour.rules)
        self.mission = MissionServer(self._home_item if self.flavour.home_is_item_0 else None, self._accept_mission)
        self.mission.items = self._scenario_mission()
        self._accept_mission(self.mission.items)
        self.autopilot.mission_started = not options.start_grounded
        if options.random_traffic is not None:
            self.traffic = RandomTrafficSource(scenario.intruders, options.random_traffic, options.sensor, options.seed,
                                               scenario.id)
        else:
            self.traffic = TrafficSource(scenario.intruders, options.sensor, options.seed, scenario.id)
        if self.started:
            self.params.set("SIM_START", 1)
        self.boot_s = 0.0
        self.t_s = 0.0
        self.step_index = 0  # scenario steps since the start
        self._next_step_boot_s = 0.0
        self.yaw_rate_rad_s = 0.0
        self.telemetry = Telemetry(self, options.epoch_unix_s if options.epoch_unix_s is not None else time.time())
        self.commands = Commands(self)
        self.trace_rows: list[tuple[float, ...]] = []
        self.counters = Counters()
        #: Each received record's handler, by record type: handler(rec, sysid, compid, peer, wall_s) -> [Outbound].
        self._handlers = {
            CommandLong: self._command, CommandInt: self._command, SetMode: self._set_mode,
            MissionCount: lambda r, s, c, p, w: self.mission.handle_count(r, p, s, c, w),
            MissionItemInt: self._mission_item, MissionItem: self._mission_item,
            MissionRequestInt: lambda r, s, c, p, w: self.mission.handle_request(r, p, s, c),
            MissionRequest: lambda r, s, c, p, w: self.mission.handle_request(r, p, s, c),
            MissionRequestList: lambda r, s, c, p, w: self.mission.handle_request_list(r.mission_type, p, s, c),
            MissionClearAll: lambda r, s, c, p, w: self.mission.handle_clear(r.mission_type, p, s, c),
            MissionSetCurrent: self._mission_set_current, MissionAck: lambda *_: [],
            SetPositionTargetGlobalInt: lambda r, *_: self.commands.position_target_global(r) or [],
            SetPositionTargetLocalNed: lambda r, *_: self.commands.position_target_local(r) or [],
            ParamRequestList: self._param_request_list, ParamRequestRead: self._param_request_read,
            ParamSet: lambda r, s, c, p, w: self._param_set(r, p), Timesync: self._timesync,
            RequestDataStream: lambda r, s, c, p, w: self.telemetry.request_data_stream(r, p) or [],
            Heartbeat: lambda *_: [],
        }
        # 3. the vehicle is complete: the flavour may act on it
        self.flavour.attach(self)
        if self.started:
            self._record_trace()

    # --- set-up ------------------------------------------------------------------------

    def _initial_heading(self) -> float:
        own = self.scenario.ownship
        w = own.waypoints[0]
        return math.atan2(w.east_m - own.east_m, w.north_m - own.north_m)

    # --- frames ------------------------------------------------------------------------

    def to_geodetic(self, north_m: float, east_m: float, alt_m: float) -> tuple[float, float, float]:
        """Local level -> (lat_deg, lon_deg, alt_m AMSL)."""
        lat, lon, alt = frames.local_to_geodetic(north_m, east_m, alt_m, self.origin)
        return math.degrees(float(lat)), math.degrees(float(lon)), float(alt)

    def to_local(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
        n, e, a = frames.geodetic_to_local(math.radians(lat_deg), math.radians(lon_deg), alt_amsl_m, self.origin)
        return float(n), float(e), float(a)

    def alt_local(self, frame: int, z: float) -> float | None:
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
        items = [self._home_item()] if self.flavour.home_is_item_0 else []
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
        alt = self.alt_local(item.frame, item.z)
        has_position = item.frame != C.MAV_FRAME_MISSION and not (item.x == 0 and item.y == 0)
        n = e = 0.0
        if has_position:
            n, e, _ = self.to_local(item.x, item.y, 0.0)
        return NavItem(item.seq, item.command, n, e, alt if alt is not None else 0.0, has_position,
                       item.param1, item.param2, item.param3, item.param4)

    def _accept_mission(self, items: list[MissionItemInt]) -> int:
        nav = [self._nav_item(i) for i in items]
        if not self.flavour.home_is_item_0:  # the autopilot's item 0 is home; this flavour's clients do not see it
            nav = [NavItem(0, C.MAV_CMD_NAV_WAYPOINT, *self.home)] + nav
        self.autopilot.set_mission(nav)
        return C.MAV_MISSION_ACCEPTED

    @property
    def has_mission(self) -> bool:
        """A mission with at least one item besides home."""
        return self.autopilot.has_mission

    def wire_seq_ok(self, seq: int) -> bool:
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
        handler = self._handlers.get(type(rec))
        if handler is None:
            self.counters.ignored += 1
            return []
        return handler(rec, sysid, compid, peer, wall_s)

    def _command(self, rec, sysid: int, compid: int, peer, wall_s: float) -> list[Outbound]:
        if rec.target_component not in (0, COMPONENT_ID):
            self.counters.ignored += 1
            return []
        call = Call.of(rec, peer)
        result = self.commands.run(call)
        ack = Outbound(CommandAck(command=rec.command, result=result, progress=0, result_param2=0, target_system=sysid, target_component=compid), peer)
        return [ack] + [Outbound(r, peer) for r in call.replies]

    def _set_mode(self, rec: SetMode, sysid: int, compid: int, peer, wall_s: float) -> list[Outbound]:
        ok = self.flavour.set_mode_message(rec.base_mode, rec.custom_mode)
        result = C.MAV_RESULT_ACCEPTED if ok else C.MAV_RESULT_DENIED
        return [Outbound(CommandAck(command=11, result=result, progress=0, result_param2=0, target_system=sysid, target_component=compid), peer)]

    def _mission_item(self, rec, sysid: int, compid: int, peer, wall_s: float) -> list:
        if rec.current == 2 and self.mission.upload is None:
            return [Outbound(self.commands.guided_mission_item(rec, sysid, compid), peer)]
        return self.mission.handle_item(rec, peer, sysid, compid, wall_s)

    def _mission_set_current(self, rec: MissionSetCurrent, sysid: int, compid: int, peer, wall_s: float) -> list:
        if self.wire_seq_ok(rec.seq) and self.autopilot.set_current(rec.seq + self.flavour.seq_offset):
            return [Outbound(self.telemetry.mission_current(), peer)]
        return []

    def _timesync(self, rec: Timesync, sysid: int, compid: int, peer, wall_s: float) -> list:
        if rec.tc1 == 0:
            return [Outbound(Timesync(tc1=int(self.boot_s * 1e9), ts1=rec.ts1), peer)]
        return []

    # --- what the commands need of the vehicle -------------------------------------------

    def set_home(self, home: tuple[float, float, float]) -> None:
        self.home = home
        self.autopilot.home = home

    def ignored(self) -> None:
        self.counters.ignored += 1

    @property
    def custom_mode(self) -> int:
        """The custom mode the vehicle shows (HEARTBEAT.custom_mode)."""
        return self.flavour.custom_mode()

    # --- parameters ----------------------------------------------------------------------

    def _param_request_list(self, rec, sysid: int, compid: int, peer, wall_s: float) -> list[Outbound]:
        return [Outbound(self._param_value(i), peer) for i in range(len(self.params))]

    def _param_request_read(self, rec: ParamRequestRead, sysid: int, compid: int, peer, wall_s: float) -> list:
        index = rec.param_index
        if index < 0:
            p = self.params.get(rec.param_id)
            if p is None:
                return []
            index = self.params.index(p.name)
        if self.params.at(index) is None:
            return []
        return [Outbound(self._param_value(index), peer)]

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
            self.telemetry.adsb_rate_changed()
        else:
            self.autopilot.limits = self.flavour.limits()

    # --- time ----------------------------------------------------------------------------

    def start(self) -> None:
        """Release the hold: the scenario clock starts at the next step."""
        if not self.started:
            self.started = True
            self.params.set("SIM_START", 1)
            self._record_trace()
            self.flavour.on_start()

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
            self.flavour.step()
            self._step()
            out.extend(self.telemetry.events())  # what happened in the step comes before the state after it
            out.extend(self.telemetry.due())
            self._next_step_boot_s = self.boot_s + self.step_s
        return out

    def _step(self) -> None:
        if not self.started:
            return
        ap = self.autopilot
        before = ap.state.heading_rad
        ap.step(self.step_s)
        self.yaw_rate_rad_s = wrap_pi(ap.state.heading_rad - before) / self.step_s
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

    @property
    def time_boot_ms(self) -> int:
        return self.telemetry.time_boot_ms


__all__ = ["SimVehicle", "SimOptions", "Outbound", "Counters", "SYSTEM_ID", "COMPONENT_ID"]

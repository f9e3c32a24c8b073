"""The vehicle's telemetry: the streamed messages, their rates, and the reports of what happened. No I/O.

Theory of operation
-------------------
:class:`Telemetry` builds every message the vehicle sends unasked (HEARTBEAT,
SYS_STATUS, GLOBAL_POSITION_INT, ADSB_VEHICLE, ...) from the state of its
:class:`TelemetrySource` (the :class:`sim_bridge.vehicle.SimVehicle`) and sends
each when it is due. Each message has an interval (ArduPilot-like defaults,
changed by SET_MESSAGE_INTERVAL for the client that asks only, as ArduPilot
keeps rates per link; 0 restores the default, -1 stops it); a due message is
sent at the first physics step at or after its time, with that step's state,
once per step however many clients get it. :meth:`Telemetry.events` turns what
the autopilot reports (items reached, texts) into MISSION_ITEM_REACHED and
STATUSTEXT, and sends MISSION_CURRENT when the mission's state changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Protocol

from companion.protocol import (
    AdsbVehicle,
    Attitude,
    AutopilotVersion,
    ExtendedSysState,
    GlobalPositionInt,
    GpsRawInt,
    Heartbeat,
    HomePosition,
    LocalPositionNed,
    MessageInterval,
    MissionCurrent,
    MissionItemReached,
    NavControllerOutput,
    PositionTargetGlobalInt,
    RequestDataStream,
    StatusText,
    SysStatus,
    SystemTime,
    VfrHud,
    message_id,
    record_type_for_id,
)
from companion.protocol import constants as C
from companion.protocol.commands import POSITION_ONLY
from sim_bridge.autopilot import Autopilot, Mode
from sim_bridge.flavours import Flavour
from sim_bridge.params import ParamTable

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


@dataclass
class _Stream:
    default_s: float
    interval_s: float
    due_s: float = 0.0


class TelemetrySource(Protocol):
    """What the telemetry reads of the vehicle."""

    autopilot: Autopilot
    flavour: Flavour
    params: ParamTable
    traffic: Any  # sim_bridge.traffic: reports(t_s)
    options: Any  # SimOptions: emitter_type, squawk, adsb_ownship
    vehicle: str
    home: tuple[float, float, float]
    boot_s: float
    t_s: float
    started: bool
    yaw_rate_rad_s: float

    def to_geodetic(self, north_m: float, east_m: float, alt_m: float) -> tuple[float, float, float]: ...


class Telemetry:
    """The streams of one vehicle, and the one-off reports clients ask for."""

    #: Default intervals (s, simulated time); ADSB_VEHICLE's is SIM_ADSB_RATE's.
    DEFAULT_INTERVALS_S = {
        Heartbeat: 1.0, SysStatus: 1.0, SystemTime: 1.0, GpsRawInt: 0.5, GlobalPositionInt: 0.25,
        LocalPositionNed: 0.25, Attitude: 0.1, VfrHud: 0.25, HomePosition: 5.0, ExtendedSysState: 1.0,
        MissionCurrent: 1.0, NavControllerOutput: 1.0, PositionTargetGlobalInt: 1.0,
    }

    def __init__(self, sim: TelemetrySource, epoch_unix_s: float):
        self.sim = sim
        self._epoch = epoch_unix_s  # SYSTEM_TIME's clock at boot
        self._position_of = None  # the state whose geodetic position _position last computed
        self._position_geo = None
        singles = {
            Heartbeat: self._heartbeat, SysStatus: self._sys_status, SystemTime: self._system_time,
            GpsRawInt: self._gps_raw, GlobalPositionInt: self._global_position, LocalPositionNed: self._local_position,
            Attitude: self._attitude, VfrHud: self._vfr_hud, HomePosition: self.home_position,
            ExtendedSysState: self._extended_sys_state, MissionCurrent: self.mission_current,
            NavControllerOutput: self._nav_controller_output,
        }
        #: What each stream sends when it is due, by message id (looked up at every physics step).
        self._stream_makers: dict[int, Callable[[], list]] = {
            message_id(cls): (lambda make=make: [make()]) for cls, make in singles.items()}
        self._stream_makers[message_id(PositionTargetGlobalInt)] = self._position_target
        self._stream_makers[message_id(AdsbVehicle)] = self._adsb
        self._streams = self._default_streams()
        self._peer_streams: dict[Any, dict[int, _Stream]] = {}  # per-client SET_MESSAGE_INTERVAL
        self._last_mission_current: tuple | None = None

    def _default_streams(self) -> dict[int, _Stream]:
        adsb_s = 1.0 / self.sim.params.value("SIM_ADSB_RATE") if self._adsb_streamed_by_default() else -1.0
        defaults = {**self.DEFAULT_INTERVALS_S, AdsbVehicle: adsb_s}
        return {message_id(cls): _Stream(s, s, 0.0) for cls, s in defaults.items()}

    # --- rates ---------------------------------------------------------------------------

    def _adsb_streamed_by_default(self) -> bool:
        param = self.sim.params.get("SIM_ADSB_STREAM")
        return param is None or param.value == 1

    def set_interval(self, msg_id: int, interval_us: float, peer=None) -> int:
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
            stream.interval_s = max(stream.interval_s, 1.0 / self.sim.params.value("SIM_ADSB_RATE"))
        stream.due_s = self.sim.boot_s
        return C.MAV_RESULT_ACCEPTED

    def adsb_rate_changed(self) -> None:
        """SIM_ADSB_RATE or SIM_ADSB_STREAM changed: the default ADSB_VEHICLE stream follows."""
        default = self._streams[message_id(AdsbVehicle)]
        default.default_s = default.interval_s = (1.0 / self.sim.params.value("SIM_ADSB_RATE")
                                                  if self._adsb_streamed_by_default() else -1.0)
        default.due_s = self.sim.boot_s

    def message_interval(self, msg_id: int, peer) -> MessageInterval:
        """MESSAGE_INTERVAL: the interval ``peer`` gets ``msg_id`` at (-1 off, 0 not streamed)."""
        stream = self._peer_streams.get(peer, {}).get(msg_id) or self._streams.get(msg_id)
        interval = -1 if stream is None or stream.interval_s < 0 else int(stream.interval_s * 1e6)
        return MessageInterval(message_id=msg_id, interval_us=interval if stream else 0)

    #: MAV_DATA_STREAM groups as ArduPilot fills them (of the messages simulated here).
    DATA_STREAMS = {
        2: (SysStatus, MissionCurrent, GpsRawInt, NavControllerOutput, PositionTargetGlobalInt),  # EXTENDED_STATUS
        6: (GlobalPositionInt, LocalPositionNed),  # POSITION
        10: (Attitude,),  # EXTRA1
        11: (VfrHud,),  # EXTRA2
        12: (SystemTime,),  # EXTRA3
    }

    def request_data_stream(self, rec: RequestDataStream, peer) -> None:
        """The deprecated REQUEST_DATA_STREAM: a rate in Hz for a group (0 = all)."""
        groups = self.DATA_STREAMS.values() if rec.req_stream_id == 0 else [self.DATA_STREAMS.get(rec.req_stream_id, ())]
        stop = rec.start_stop == 0 or rec.req_message_rate == 0
        for group in groups:
            for cls in group:
                self.set_interval(message_id(cls), -1 if stop else 1e6 / rec.req_message_rate, peer)

    def request_message(self, msg_id: int) -> list | None:
        if msg_id == message_id(AutopilotVersion):
            return [self.autopilot_version()]
        if msg_id in self._streams:
            return self.records(msg_id)
        return None

    def autopilot_version(self) -> AutopilotVersion:
        return AutopilotVersion(capabilities=self.sim.flavour.capabilities, flight_sw_version=self.sim.flavour.flight_sw_version, middleware_sw_version=0, os_sw_version=0, board_version=0, flight_custom_version=tuple(b"simbrdg\x00"), middleware_custom_version=(0,) * 8, os_custom_version=(0,) * 8,
                                vendor_id=0x1209, product_id=0x5741, uid=0x53494D0000000001)

    # --- what is due ---------------------------------------------------------------------

    def events(self) -> list[Outbound]:
        """What the autopilot reported since the last step, then MISSION_CURRENT if the mission's state changed."""
        out = []
        for kind, value in self.sim.autopilot.events:
            if kind == "reached":
                seq = value - self.sim.flavour.seq_offset
                if seq >= 0:
                    out.append(Outbound(MissionItemReached(seq=seq)))
                    out.append(Outbound(StatusText(severity=C.MAV_SEVERITY_INFO, text=f"Reached command #{seq}")))
            elif kind == "text":
                out.append(Outbound(StatusText(severity=C.MAV_SEVERITY_INFO, text=str(value))))
            elif kind == "warning":
                out.append(Outbound(StatusText(severity=C.MAV_SEVERITY_WARNING, text=str(value))))
        self.sim.autopilot.events.clear()
        current = (self.sim.autopilot.current_seq, self.sim.autopilot.mission_complete,
                   self.sim.autopilot.mode, self.sim.autopilot.mode_variant)
        if current != self._last_mission_current:
            self._last_mission_current = current
            out.append(Outbound(self.mission_current()))
        return out

    def due(self) -> list[Outbound]:
        """The streamed messages due at the present step."""
        out = []
        made: dict[int, list] = {}  # one set of records per message and step, however many clients get it

        def records(msg_id):
            if msg_id not in made:
                made[msg_id] = self.records(msg_id)
            return made[msg_id]

        def due(stream) -> bool:
            if stream.interval_s <= 0 or self.sim.boot_s + 1e-9 < stream.due_s:
                return False
            stream.due_s += stream.interval_s
            if stream.due_s < self.sim.boot_s:
                stream.due_s = self.sim.boot_s + stream.interval_s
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

    # --- the messages --------------------------------------------------------------------

    @property
    def time_boot_ms(self) -> int:
        return int(round(self.sim.boot_s * 1000.0))

    def records(self, msg_id: int) -> list:
        make = self._stream_makers.get(msg_id)
        return make() if make else []

    def _heartbeat(self) -> Heartbeat:
        ap = self.sim.autopilot
        base, custom = self.sim.flavour.heartbeat_modes()
        mav_type = C.MAV_TYPES[self.sim.vehicle]
        status = C.MAV_STATE_ACTIVE if ap.flying else C.MAV_STATE_STANDBY
        return Heartbeat(type=mav_type, autopilot=self.sim.flavour.mav_autopilot, base_mode=base, custom_mode=custom, system_status=status, mavlink_version=3)

    def _sys_status(self) -> SysStatus:
        health = SENSORS | self.sim.flavour.sys_status_extra_health
        return SysStatus(onboard_control_sensors_present=SENSORS, onboard_control_sensors_enabled=SENSORS, onboard_control_sensors_health=health, load=150, voltage_battery_v=12.6, current_battery_a=1.5 if self.sim.autopilot.flying else 0.2, battery_remaining_pct=95)

    def _system_time(self) -> SystemTime:
        return SystemTime(time_unix_usec=int((self._epoch + self.sim.boot_s) * 1e6), time_boot_ms=self.time_boot_ms)

    def _position(self):
        s = self.sim.autopilot.state
        if s is not self._position_of:  # one conversion per physics step, however many messages carry it
            self._position_of, self._position_geo = s, self.sim.to_geodetic(s.north_m, s.east_m, s.alt_m)
        return (s, *self._position_geo)

    def _gps_raw(self) -> GpsRawInt:
        s, lat, lon, alt = self._position()
        return GpsRawInt(time_usec=int(self.sim.boot_s * 1e6), fix_type=C.GPS_FIX_TYPE_3D_FIX, lat_deg=lat, lon_deg=lon, alt_m=alt, hdop=0.8, vdop=1.2,
                         ground_speed_m_s=s.ground_speed_m_s, course_deg=math.degrees(s.course_rad) % 360.0, satellites_visible=14)

    def _global_position(self) -> GlobalPositionInt:
        s, lat, lon, alt = self._position()
        return GlobalPositionInt(time_boot_ms=self.time_boot_ms, lat_deg=lat, lon_deg=lon, alt_m=alt, relative_alt_m=s.alt_m - self.sim.home[2], velocity_north_m_s=s.velocity_north_m_s,
                                 velocity_east_m_s=s.velocity_east_m_s, velocity_down_m_s=-s.velocity_up_m_s, heading_deg=math.degrees(s.heading_rad) % 360.0)

    def _local_position(self) -> LocalPositionNed:
        s = self.sim.autopilot.state
        return LocalPositionNed(time_boot_ms=self.time_boot_ms, north_m=s.north_m, east_m=s.east_m, down_m=-s.alt_m, velocity_north_m_s=s.velocity_north_m_s,
                                velocity_east_m_s=s.velocity_east_m_s, velocity_down_m_s=-s.velocity_up_m_s)

    def _attitude(self) -> Attitude:
        s = self.sim.autopilot.state
        v = s.ground_speed_m_s
        course_rate = self.sim.yaw_rate_rad_s if self.sim.vehicle == "plane" else 0.0
        roll = math.atan2(v * course_rate, GRAVITY_M_S2) if self.sim.autopilot.flying else 0.0
        pitch = math.atan2(s.velocity_up_m_s, v) if v > 1.0 else 0.0
        return Attitude(time_boot_ms=self.time_boot_ms, roll_rad=roll, pitch_rad=pitch, yaw_rad=s.heading_rad, roll_rate_rad_s=0.0, pitch_rate_rad_s=0.0, yaw_rate_rad_s=self.sim.yaw_rate_rad_s)

    def _vfr_hud(self) -> VfrHud:
        s, _, _, alt = self._position()
        throttle = 45.0 if self.sim.autopilot.flying else 0.0
        return VfrHud(airspeed_m_s=s.ground_speed_m_s, groundspeed_m_s=s.ground_speed_m_s, heading_deg=round(math.degrees(s.heading_rad)) % 360, throttle_pct=throttle,
                      alt_m=alt, climb_m_s=s.velocity_up_m_s)

    def home_position(self) -> HomePosition:
        lat, lon, alt = self.sim.to_geodetic(*self.sim.home)
        return HomePosition(lat_deg=lat, lon_deg=lon, alt_m=alt, north_m=self.sim.home[0], east_m=self.sim.home[1], down_m=-self.sim.home[2], q=(1.0, 0.0, 0.0, 0.0),
                            time_usec=int(self.sim.boot_s * 1e6))

    def _nav_controller_output(self) -> NavControllerOutput:
        ap, s = self.sim.autopilot, self.sim.autopilot.state
        target = ap.nav_target if ap.flying else None
        course_deg = math.degrees(s.course_rad) % 360.0
        if target is None:
            return NavControllerOutput(nav_roll_deg=0.0, nav_pitch_deg=0.0, nav_bearing_deg=course_deg, target_bearing_deg=course_deg, wp_distance_m=0.0, alt_error_m=0.0, airspeed_error_m_s=0.0, crosstrack_error_m=0.0)
        dn, de = target[0] - s.north_m, target[1] - s.east_m
        bearing = math.degrees(math.atan2(de, dn)) % 360.0
        return NavControllerOutput(nav_roll_deg=0.0, nav_pitch_deg=0.0, nav_bearing_deg=course_deg, target_bearing_deg=bearing, wp_distance_m=math.hypot(dn, de), alt_error_m=target[2] - s.alt_m, airspeed_error_m_s=0.0, crosstrack_error_m=0.0)

    def _position_target(self) -> list[PositionTargetGlobalInt]:
        """What GUIDED is steering for, as ArduPilot reports it (nothing outside GUIDED)."""
        ap = self.sim.autopilot
        if ap.mode is not Mode.GUIDED or not ap.flying or ap.nav_target is None:
            return []
        lat, lon, alt = self.sim.to_geodetic(*ap.nav_target)
        mask = POSITION_ONLY  # a position target
        return [PositionTargetGlobalInt(time_boot_ms=self.time_boot_ms, coordinate_frame=C.MAV_FRAME_GLOBAL_INT, type_mask=mask, lat_deg=lat, lon_deg=lon, alt_m=alt)]

    def _extended_sys_state(self) -> ExtendedSysState:
        ap = self.sim.autopilot
        if ap.landed and ap.taking_off_to_m is None:
            landed = C.MAV_LANDED_STATE_ON_GROUND
        elif ap.taking_off_to_m is not None:
            landed = C.MAV_LANDED_STATE_TAKEOFF
        elif ap.is_copter and (ap.mode is Mode.LAND or ap._descending_to_ground()):
            landed = C.MAV_LANDED_STATE_LANDING
        else:
            landed = C.MAV_LANDED_STATE_IN_AIR
        return ExtendedSysState(vtol_state=0, landed_state=landed)

    def mission_current(self) -> MissionCurrent:
        ap = self.sim.autopilot
        n = len(ap.mission)  # home included
        offset = self.sim.flavour.seq_offset
        if n <= 1:
            return MissionCurrent(seq=0, total=65535 if self.sim.flavour.home_is_item_0 else 0,
                                  mission_state=C.MISSION_STATE_NO_MISSION, mission_mode=int(ap.mode is Mode.MISSION))
        if ap.mission_complete:
            state = C.MISSION_STATE_COMPLETE
        elif ap.mode is Mode.MISSION and ap.mission_started and self.sim.started:
            state = C.MISSION_STATE_ACTIVE
        elif ap.mission_started:
            state = C.MISSION_STATE_PAUSED
        else:
            state = C.MISSION_STATE_NOT_STARTED
        return MissionCurrent(seq=max(0, ap.current_seq - offset), total=n - 1, mission_state=state,
                              mission_mode=int(ap.mode is Mode.MISSION))

    def _adsb(self) -> list[AdsbVehicle]:
        receiver = self.sim.params.get("ADSB_TYPE")
        if receiver is not None and receiver.value == 0:
            return []  # ADS-B disabled: the autopilot relays nothing
        out = []
        for r in self.sim.traffic.reports(self.sim.t_s):
            lat, lon, alt = self.sim.to_geodetic(r.north_m, r.east_m, r.alt_m)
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
                                   callsign=callsign, emitter_type=self.sim.options.emitter_type, tslc_s=round(r.tslc_s),
                                   flags=flags, squawk=self.sim.options.squawk))
        own_icao = int(self.sim.params.value("ADSB_ICAO_ID"))
        if self.sim.options.adsb_ownship and own_icao:
            s, lat, lon, alt = self._position()
            flags = (C.ADSB_FLAGS_VALID_COORDS | C.ADSB_FLAGS_VALID_ALTITUDE | C.ADSB_FLAGS_VALID_VELOCITY
                     | C.ADSB_FLAGS_VALID_HEADING | C.ADSB_FLAGS_VERTICAL_VELOCITY_VALID | C.ADSB_FLAGS_VALID_SQUAWK)
            out.append(AdsbVehicle(icao_address=own_icao, lat_deg=lat, lon_deg=lon,
                                   altitude_type=C.ADSB_ALTITUDE_TYPE_GEOMETRIC, altitude_m=alt,
                                   heading_deg=math.degrees(s.course_rad) % 360.0,
                                   horizontal_velocity_m_s=s.ground_speed_m_s, vertical_velocity_m_s=s.velocity_up_m_s,
                                   emitter_type=C.ADSB_EMITTER_TYPE_UAV, flags=flags, squawk=self.sim.options.squawk))
        return out


__all__ = ["Telemetry", "TelemetrySource", "Outbound", "SENSORS"]

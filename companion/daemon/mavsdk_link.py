"""The daemon's link to a PX4 through MAVSDK: the same records in and out as :class:`~companion.daemon.link.Link`.

Theory of operation
-------------------
``companion run --autopilot px4`` swaps the pymavlink link for :class:`MavsdkLink`; the
session, the traffic table, guidance and the resolver are the same objects either way.
MAVSDK (the ``mavsdk`` package, its native binding, ``mavsdk.asyncio``) runs its own event
loop on a thread of ours; the daemon's loop stays single-threaded and talks to it through
two queues:

* **in**: MAVSDK's telemetry, transponder and mission_raw streams become the records a
  MAVLink link would decode (:mod:`companion.protocol.mavsdk_records`): a HEARTBEAT per
  flight-mode update (MAVSDK reports one per heartbeat, so silence is still silence),
  ATTITUDE (the autopilot's clock), GLOBAL_POSITION_INT, HOME_POSITION, MISSION_CURRENT,
  ADSB_VEHICLE; a mission download answers MISSION_REQUEST_LIST with MISSION_COUNT and the
  items; every command's outcome comes back as a COMMAND_ACK.
* **out**: the records the session sends are carried out in order by one worker coroutine:
  a velocity setpoint is sent as it is (SET_POSITION_TARGET_GLOBAL_INT through
  ``mavlink_direct``), DO_SET_MODE OFFBOARD as a COMMAND_LONG through ``mavlink_direct``
  (its COMMAND_ACK answered), DO_SET_MODE MISSION ``mission_raw.start_mission()`` (after
  MISSION_SET_CURRENT's ``set_current_mission_item``: the mission resumes at that item), HOLD /
  RTL / LAND the action plugin's, SET_MESSAGE_INTERVAL the telemetry and transponder rates,
  PARAM_REQUEST_READ ``param.get_param_int``, STATUSTEXT ``server_utility``, COLLISION
  ``mavlink_direct`` (no plugin has it). What MAVSDK does for itself (heartbeats, mission item
  requests and acks) is dropped and counted. Setpoints in a batch go before the batch's mode
  change, since PX4 enters OFFBOARD only with a setpoint already streaming.

Setpoints are the daemon's own (4 Hz of autopilot time while it steers), never MAVSDK's offboard
plugin's: that plugin goes on streaming the last setpoint at 20 Hz on its own thread, and beside a
real PX4 it outlived the daemon's steering. A daemon that stood down, or stalled, then left PX4
flying a stale course in OFFBOARD (PX4 returns to OFFBOARD by itself when setpoints come back
after its offboard-loss failsafe). Now setpoints stop exactly when the daemon stops steering, and
PX4's own COM_OF_LOSS_T failsafe is the backstop.

No tlog: MAVSDK does not hand out raw packets (the decision log is written as usual).
"""

from __future__ import annotations

import asyncio
import json
import threading
from collections import Counter, deque

from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkMessage
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync, MissionRawError
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.server_utility import ServerUtilityAsync, StatusTextType
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.asyncio.plugins.transponder import TransponderAsync

from companion.protocol import (
    AdsbVehicle,
    Collision,
    CommandAck,
    CommandInt,
    CommandLong,
    GlobalPositionInt,
    Heartbeat,
    HomePosition,
    Inbound,
    MissionAck,
    MissionCount,
    MissionRequestInt,
    MissionRequestList,
    MissionSetCurrent,
    ParamRequestRead,
    ParamValue,
    SetPositionTargetGlobalInt,
    StatusText,
    message_id,
    px4,
    raw_fields,
)
from companion.protocol import constants as C
from companion.protocol import mavsdk_records as R
from companion.protocol.endpoints import ConnectionStringError, parse_connection

_SEVERITY_TO_TYPE = {0: "EMERGENCY", 1: "ALERT", 2: "CRITICAL", 3: "ERROR", 4: "WARNING", 5: "NOTICE", 6: "INFO",
                     7: "DEBUG"}
_SCHEMES = {"udpin": "udpin", "udpout": "udpout", "tcp": "tcpout", "tcpin": "tcpin"}


def mavsdk_url(connect: str) -> str:
    """A MAVSDK connection URL; pymavlink-style strings (udpin:HOST:PORT, DEVICE,BAUD ...) are translated."""
    if "://" in connect:
        scheme = connect.split("://", 1)[0]
        if scheme not in ("udpin", "udpout", "udp", "tcpin", "tcpout", "tcp", "serial", "serial_flowcontrol"):
            raise ConnectionStringError(f"{connect!r}: unknown MAVSDK scheme {scheme!r}")
        return connect
    e = parse_connection(connect)
    if e.scheme == "serial":
        return f"serial://{e.device}:{e.baud}"
    return f"{_SCHEMES[e.scheme]}://{e.host}:{e.port}"


class MavsdkLink:
    """See the module docstring. ``vehicle`` ("plane"/"copter") is the MAV_TYPE its HEARTBEAT records carry."""

    def __init__(self, connect: str, vehicle: str, system_id: int = 1, component_id: int = 191):
        self.endpoint = mavsdk_url(connect)
        self.vehicle = vehicle
        self.system_id, self.component_id = system_id, component_id
        self.local_port = None
        self.target_system: int | None = None
        self.sent = 0
        self.send_errors = 0
        self.counters: Counter = Counter()
        self._inbox: deque[Inbound] = deque()
        self._arrived = threading.Event()
        self._closing = False
        self._loop = asyncio.new_event_loop()
        self._outbox: asyncio.Queue | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavsdk", daemon=True)
        self._thread.start()
        self._ready.wait(5.0)

    # --- the daemon's side (its thread) ------------------------------------------------

    def set_target(self, system_id: int) -> None:
        self.target_system = system_id

    def wait(self, timeout_s: float) -> bool:
        arrived = self._arrived.wait(timeout_s)
        self._arrived.clear()
        return arrived

    def receive(self, wall_s: float | None = None) -> list[Inbound]:
        out = []
        while self._inbox:
            out.append(self._inbox.popleft())
        return out

    def send(self, records, wall_s: float | None = None) -> None:
        if self._outbox is None or self._closing:
            return
        batch = sorted(records, key=lambda r: not isinstance(r, SetPositionTargetGlobalInt))
        self._loop.call_soon_threadsafe(self._outbox.put_nowait, batch)

    @property
    def decode_stats(self) -> dict:
        return {"received": self.counters["received"], "malformed": 0, "unknown": 0,
                "mavsdk": dict(self.counters)}

    def close(self, drain_s: float = 3.0) -> None:
        """Carry out what was sent (a hand-back at exit, say) for at most ``drain_s``, then disconnect."""
        self._closing = True
        if self._loop.is_running():
            asyncio.run_coroutine_threadsafe(self._drain_and_stop(drain_s), self._loop)
        self._thread.join(drain_s + 5.0)

    # --- MAVSDK's side (the link's thread) ---------------------------------------------

    async def _drain_and_stop(self, drain_s: float) -> None:
        if self._sysid is not None:
            try:
                await asyncio.wait_for(self._outbox.join(), drain_s)
            except asyncio.TimeoutError:
                self.counters["unsent_at_close"] += self._outbox.qsize()
        self._stop.set()

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._main())
        finally:
            self._loop.close()

    def _put(self, record, system_id: int | None = None, component_id: int = 1) -> None:
        sysid = system_id if system_id is not None else (self._sysid or 1)
        self._inbox.append(Inbound(sysid, component_id, record))
        self.counters["received"] += 1
        self._arrived.set()

    def _ack(self, command: int, result: int) -> None:
        self._put(CommandAck(command=command, result=result, progress=0, result_param2=0, target_system=self.system_id, target_component=self.component_id))

    async def _main(self) -> None:
        self._stop = asyncio.Event()
        self._outbox = asyncio.Queue()
        self._sysid: int | None = None
        self._ready.set()
        mavsdk = Mavsdk(Configuration.create_manual(self.system_id, self.component_id, True))
        try:
            await mavsdk.add_any_connection(self.endpoint)
            system = None
            while system is None and not self._stop.is_set():
                system = await mavsdk.first_autopilot(timeout_s=1.0)
            if system is None:
                return
            self._sysid = await system.get_system_id()
            self._plugins(system)
            tasks = [asyncio.ensure_future(c) for c in (
                self._flight_mode(), self._armed(), self._attitude(), self._position(), self._velocity(),
                self._heading(), self._home(), self._progress(), self._traffic(), self._worker())]
            await self._stop.wait()
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
        finally:
            mavsdk.destroy()

    def _plugins(self, system) -> None:
        self.telemetry, self.transponder = TelemetryAsync(system), TransponderAsync(system)
        self.mission, self.action = MissionRawAsync(system), ActionAsync(system)
        self.utility, self.direct = ServerUtilityAsync(system), MavlinkDirectAsync(system)
        self.param = ParamAsync(system)
        self._mode_name = "UNKNOWN"
        self._is_armed = False
        self._time_boot_ms: int | None = None
        self._velocity_ned = None
        self._heading_deg: float | None = None
        self._downloading = False
        self._progress_now: tuple[int, int] | None = None

    # streams in -----------------------------------------------------------------------

    async def _stream(self, subscription, handle) -> None:
        """Follow one MAVSDK stream for good: a stream that ends or fails is subscribed again."""
        while True:
            try:
                async for item in subscription():
                    handle(item)
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # noqa: BLE001 - a stream's failure is counted, never the link's end
                self.counters[f"stream_error:{type(exc).__name__}"] += 1
            await asyncio.sleep(0.5)

    async def _flight_mode(self) -> None:
        def on_mode(mode) -> None:
            changed = mode.name != self._mode_name
            self._mode_name = mode.name
            self._put(R.heartbeat(mode.name, self._is_armed, self.vehicle))
            if changed and self._progress_now is not None:  # MAVSDK reports progress only when it changes
                self._put(R.mission_current(*self._progress_now, mode.name == "MISSION"))
        await self._stream(self.telemetry.subscribe_flight_mode, on_mode)

    async def _armed(self) -> None:
        def on_armed(armed) -> None:
            self._is_armed = bool(armed)
        await self._stream(self.telemetry.subscribe_armed, on_armed)

    async def _attitude(self) -> None:
        def on_attitude(euler) -> None:
            record = R.attitude(euler)
            self._time_boot_ms = record.time_boot_ms
            self._put(record)
        await self._stream(self.telemetry.subscribe_attitude_euler, on_attitude)

    async def _position(self) -> None:
        def on_position(position) -> None:
            if self._time_boot_ms is None:  # no clock yet: the session needs the autopilot's time
                self.counters["position_before_clock"] += 1
                return
            self._put(R.global_position(self._time_boot_ms, position, self._velocity_ned, self._heading_deg))
        await self._stream(self.telemetry.subscribe_position, on_position)

    async def _velocity(self) -> None:
        def on_velocity(v) -> None:
            self._velocity_ned = v
        await self._stream(self.telemetry.subscribe_velocity_ned, on_velocity)

    async def _heading(self) -> None:
        def on_heading(h) -> None:
            self._heading_deg = h.heading_deg
        await self._stream(self.telemetry.subscribe_heading, on_heading)

    async def _home(self) -> None:
        await self._stream(self.telemetry.subscribe_home, lambda home: self._put(R.home_position(home)))

    async def _progress(self) -> None:
        def on_progress(p) -> None:
            self._progress_now = (p.current, p.total)
            self._put(R.mission_current(p.current, p.total, self._mode_name == "MISSION"))
        await self._stream(self.mission.subscribe_mission_progress, on_progress)

    async def _traffic(self) -> None:
        def on_vehicle(v) -> None:
            self.counters["adsb"] += 1
            self._put(R.adsb_vehicle(v))
        await self._stream(self.transponder.subscribe_transponder, on_vehicle)

    # records out ----------------------------------------------------------------------

    async def _worker(self) -> None:
        while True:
            batch = await self._outbox.get()
            for record in batch:
                try:
                    await self._carry_out(record)
                    self.sent += 1
                except asyncio.CancelledError:
                    raise
                except Exception as exc:  # noqa: BLE001 - MAVSDK's errors become acks or counts, never a crash
                    self.send_errors += 1
                    self.counters[f"send_error:{type(exc).__name__}"] += 1
            self._outbox.task_done()

    async def _carry_out(self, record) -> None:
        if isinstance(record, SetPositionTargetGlobalInt):
            await self._setpoint(record)
        elif isinstance(record, CommandLong) and record.command == C.MAV_CMD_DO_SET_MODE:
            await self._set_mode(record)
        elif isinstance(record, CommandLong) and record.command == C.MAV_CMD_SET_MESSAGE_INTERVAL:
            await self._set_rate(record)
        elif isinstance(record, MissionSetCurrent):
            await self.mission.set_current_mission_item(record.seq)
        elif isinstance(record, MissionRequestList):
            if not self._downloading:
                asyncio.ensure_future(self._download())
        elif isinstance(record, StatusText):
            await self.utility.send_status_text(StatusTextType[_SEVERITY_TO_TYPE.get(record.severity, "INFO")],
                                                record.text)
        elif isinstance(record, Collision):
            await self._collision(record)
        elif isinstance(record, ParamRequestRead):
            await self._read_param(record.param_id)
        elif isinstance(record, (Heartbeat, MissionRequestInt, MissionAck)):
            self.counters[f"done_by_mavsdk:{type(record).__name__}"] += 1  # MAVSDK does these itself
        else:
            self.counters[f"unsupported:{type(record).__name__}"] += 1
            if isinstance(record, (CommandLong, CommandInt)):
                self._ack(record.command, C.MAV_RESULT_UNSUPPORTED)

    def _direct(self, record) -> MavlinkMessage:
        name, fields = raw_fields(record)
        return MavlinkMessage(name, self.system_id, self.component_id, fields.get("target_system", 0),
                              fields.get("target_component", 0), json.dumps(fields))

    async def _setpoint(self, sp: SetPositionTargetGlobalInt) -> None:
        await self.direct.send_message(self._direct(sp))

    async def _set_mode(self, cmd: CommandLong) -> None:
        name = px4.mode_name(int(cmd.param2), int(cmd.param3))
        if name == "OFFBOARD":  # as it is: PX4 checks that our setpoints are coming
            ack = await self.direct.send_command(self._direct(cmd))
            result = json.loads(ack.fields_json or "{}").get("result") if ack is not None else None
            if result is None:
                self.counters["mode_refused:OFFBOARD:TIMEOUT"] += 1  # guidance asks again after its mode timeout
            else:
                self._ack(cmd.command, int(result))
            return
        calls = {"MISSION": self.mission.start_mission, "HOLD": self.action.hold,
                 "RTL": self.action.return_to_launch, "LAND": self.action.land}
        if name not in calls:
            self._ack(cmd.command, C.MAV_RESULT_UNSUPPORTED)
            return
        try:
            await calls[name]()
        except (MissionRawError, ActionError) as exc:
            reason = getattr(exc.result, "name", str(exc.result))
            self.counters[f"mode_refused:{name}:{reason}"] += 1
            if reason != "TIMEOUT":  # no answer: guidance repeats the request after its mode timeout
                self._ack(cmd.command, C.MAV_RESULT_DENIED)
            return
        self._ack(cmd.command, C.MAV_RESULT_ACCEPTED)

    async def _set_rate(self, cmd: CommandLong) -> None:
        msg, interval_us = int(cmd.param1), cmd.param2
        hz = 1e6 / interval_us if interval_us > 0 else 0.0
        # GLOBAL_POSITION_INT also carries the velocity and heading; ATTITUDE is the clock that stamps them.
        setters = {message_id(GlobalPositionInt): (self.telemetry.set_rate_position, self.telemetry.set_rate_velocity_ned,
                                                   self.telemetry.set_rate_attitude_euler),
                   message_id(HomePosition): (self.telemetry.set_rate_home,),
                   message_id(AdsbVehicle): (self.transponder.set_rate_transponder,)}
        try:
            for setter in setters.get(msg, ()):
                await setter(hz)
        except Exception:  # noqa: BLE001 - refused rates are reported as the session expects
            self._ack(cmd.command, C.MAV_RESULT_FAILED)
            return
        self._ack(cmd.command, C.MAV_RESULT_ACCEPTED)

    async def _read_param(self, name: str) -> None:
        """An integer parameter (PX4's avoidance settings are), answered as PARAM_VALUE; none if it is not there
        (the session asks again, then gives up, as with a MAVLink link)."""
        value = await self.param.get_param_int(name)
        self._put(ParamValue(param_id=name, param_value=float(value), param_type=C.MAV_PARAM_TYPE_INT32))

    async def _download(self) -> None:
        self._downloading = True
        try:
            items = await self.mission.download_mission()
        except Exception as exc:  # noqa: BLE001 - the session asks again
            self.counters[f"mission_download_failed:{type(exc).__name__}"] += 1
            return
        finally:
            self._downloading = False
        self._put(MissionCount(target_system=0, target_component=0, count=len(items), mission_type=C.MAV_MISSION_TYPE_MISSION))
        for item in items:
            self._put(R.mission_item(item))

    async def _collision(self, c: Collision) -> None:
        fields = {"src": c.src, "id": c.id, "action": c.action, "threat_level": c.threat_level,
                  "time_to_minimum_delta": c.time_to_minimum_delta_s,
                  "altitude_minimum_delta": c.altitude_minimum_delta_m,
                  "horizontal_minimum_delta": c.horizontal_minimum_delta_m}
        await self.direct.send_message(MavlinkMessage("COLLISION", self.system_id, self.component_id, 0, 0,
                                                      json.dumps(fields)))

"""What a client asks the vehicle to do: MAV_CMDs, DO_REPOSITION, guided targets. No I/O.

Theory of operation
-------------------
:class:`Commands` answers COMMAND_LONG and COMMAND_INT through one table,
MAV_CMD -> handler (:attr:`Commands.handlers`). A handler takes the command
as a :class:`Call` (param1..param7, with COMMAND_INT's x/y/z as 5..7, the
frame, the client), returns the MAV_RESULT of the COMMAND_ACK and appends to
``call.replies`` what else goes back to that client (MISSION_CURRENT,
MESSAGE_INTERVAL, ...); a command not in the table is UNSUPPORTED. What
differs between autopilot families (DO_SET_MODE, NAV_TAKEOFF, the rules of
DO_REPOSITION and of setpoints) goes to the vehicle's flavour.

The SET_POSITION_TARGET_* messages are validated here into a
:class:`~sim_bridge.flavours.Target` in the local frame, which the flavour
flies (GUIDED on ArduPilot, OFFBOARD on PX4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

from companion.protocol import (
    CommandInt,
    CommandLong,
    MissionAck,
    SetPositionTargetGlobalInt,
    SetPositionTargetLocalNed,
    record_type_for_id,
)
from companion.protocol import constants as C
from sim_bridge.autopilot import Autopilot, Mode
from sim_bridge.flavours import Flavour, Target
from sim_bridge.mission import MissionServer
from sim_bridge.telemetry import Telemetry


@dataclass
class Call:
    """One COMMAND_LONG / COMMAND_INT: param1..param7 (COMMAND_INT: x, y, z as 5..7)."""

    command: int
    p: tuple[float, ...]
    frame: int
    is_int: bool
    peer: Any
    replies: list = field(default_factory=list)  # records for the client besides the COMMAND_ACK

    @classmethod
    def of(cls, rec: CommandLong | CommandInt, peer) -> "Call":
        if isinstance(rec, CommandLong):
            return cls(rec.command, (rec.param1, rec.param2, rec.param3, rec.param4, rec.param5, rec.param6,
                                     rec.param7), C.MAV_FRAME_GLOBAL_RELATIVE_ALT, False, peer)
        return cls(rec.command, (rec.param1, rec.param2, rec.param3, rec.param4, rec.x, rec.y, rec.z), rec.frame,
                   True, peer)


class CommandHost(Protocol):
    """What the commands act on: the vehicle."""

    autopilot: Autopilot
    flavour: Flavour
    mission: MissionServer
    telemetry: Telemetry
    vehicle: str
    home: tuple[float, float, float]
    max_speed_m_s: float  # the scenario's speed, which a velocity target is clipped to

    def to_local(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]: ...

    def alt_local(self, frame: int, z: float) -> float | None: ...

    def wire_seq_ok(self, seq: int) -> bool: ...

    def set_home(self, home: tuple[float, float, float]) -> None: ...

    def start(self) -> None: ...

    def ignored(self) -> None:
        """Count a message dropped as out of place."""
        ...


class Commands:
    """The vehicle's MAV_CMD handlers and guided-target input."""

    def __init__(self, sim: CommandHost):
        self.sim = sim
        #: MAV_CMD -> handler(call) -> MAV_RESULT.
        self.handlers: dict[int, Callable[[Call], int]] = {
            C.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            C.MAV_CMD_NAV_TAKEOFF: lambda c: self.sim.flavour.takeoff(c.p),
            C.MAV_CMD_DO_SET_MODE: lambda c: self.sim.flavour.do_set_mode(c.p),
            C.MAV_CMD_DO_REPOSITION: self.reposition,
            C.MAV_CMD_MISSION_START: self.mission_start,
            C.MAV_CMD_CONDITION_YAW: self.condition_yaw,
            C.MAV_CMD_DO_CHANGE_SPEED: self.change_speed,
            C.MAV_CMD_GUIDED_CHANGE_HEADING: self.change_heading,
            C.MAV_CMD_GUIDED_CHANGE_ALTITUDE: self.change_altitude,
            C.MAV_CMD_NAV_RETURN_TO_LAUNCH: self.return_to_launch,
            C.MAV_CMD_NAV_LAND: self.land,
            C.MAV_CMD_DO_SET_MISSION_CURRENT: self.set_mission_current,
            C.MAV_CMD_SET_MESSAGE_INTERVAL: lambda c: self.sim.telemetry.set_interval(int(c.p[0]), c.p[1], c.peer),
            C.MAV_CMD_GET_MESSAGE_INTERVAL: self.get_message_interval,
            C.MAV_CMD_REQUEST_MESSAGE: self.request_message,
            C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self.autopilot_capabilities,
            C.MAV_CMD_GET_HOME_POSITION: self.get_home_position,
            C.MAV_CMD_DO_SET_HOME: self.set_home,
        }

    def run(self, call: Call) -> int:
        """The MAV_RESULT of one command (a bad number in it: DENIED)."""
        handler = self.handlers.get(call.command)
        if handler is None:
            return C.MAV_RESULT_UNSUPPORTED
        try:
            return handler(call)
        except (ValueError, OverflowError):
            return C.MAV_RESULT_DENIED

    # --- the handlers ------------------------------------------------------------------

    def arm_disarm(self, c: Call) -> int:
        ap, p = self.sim.autopilot, c.p
        if p[0] == 1.0:
            ap.arm()
            return C.MAV_RESULT_ACCEPTED
        if p[0] == 0.0:
            if ap.flying and p[1] != 21196.0:
                return C.MAV_RESULT_DENIED  # disarm in flight only when forced
            ap.disarm()
            ap.landed = ap.landed or ap.state.alt_m <= self.sim.home[2] + 0.5
            return C.MAV_RESULT_ACCEPTED
        return C.MAV_RESULT_DENIED

    def mission_start(self, c: Call) -> int:
        sim, ap = self.sim, self.sim.autopilot
        if not ap.has_mission:
            return C.MAV_RESULT_FAILED
        first = int(c.p[0]) if math.isfinite(c.p[0]) else 0
        if not 0 <= first < len(sim.mission.items):
            return C.MAV_RESULT_DENIED
        sim.flavour.on_reposition()  # leaves offboard, if in it
        sim.start()
        ap.start_mission()
        if first > 0:
            ap.set_current(first + sim.flavour.seq_offset)
        return C.MAV_RESULT_ACCEPTED

    def condition_yaw(self, c: Call) -> int:
        ap = self.sim.autopilot
        if self.sim.vehicle != "copter":
            return C.MAV_RESULT_UNSUPPORTED
        angle, rate, direction, relative = c.p[0], c.p[1], c.p[2], c.p[3]
        if not (0.0 <= angle <= 360.0) or relative not in (0.0, 1.0) or not math.isfinite(rate) or rate < 0:
            return C.MAV_RESULT_DENIED
        if relative:
            target = ap.state.heading_rad + math.radians(angle) * (-1.0 if direction < 0 else 1.0)
        else:
            target = math.radians(angle)
        ap.condition_yaw(target, math.radians(rate) if rate > 0 else None)
        return C.MAV_RESULT_ACCEPTED

    def change_speed(self, c: Call) -> int:
        ap = self.sim.autopilot
        speed = c.p[1]
        if speed == -2.0:
            ap.change_speed(None)
            return C.MAV_RESULT_ACCEPTED
        if speed == -1.0 or int(c.p[0]) in (2, 3):
            return C.MAV_RESULT_ACCEPTED
        if not math.isfinite(speed) or not ap.limits.min_speed_m_s <= speed <= ap.limits.max_speed_m_s:
            return C.MAV_RESULT_DENIED
        ap.change_speed(speed)
        return C.MAV_RESULT_ACCEPTED

    def change_heading(self, c: Call) -> int:
        if self.sim.vehicle != "plane":
            return C.MAV_RESULT_UNSUPPORTED
        if int(c.p[0]) not in (0, 1) or not (0.0 <= c.p[1] <= 360.0):
            return C.MAV_RESULT_DENIED
        return C.MAV_RESULT_ACCEPTED if self.sim.autopilot.change_heading(math.radians(c.p[1])) else C.MAV_RESULT_FAILED

    def change_altitude(self, c: Call) -> int:
        ap = self.sim.autopilot
        alt = self.sim.alt_local(c.frame if c.is_int else C.MAV_FRAME_GLOBAL_RELATIVE_ALT, c.p[6])
        if self.sim.vehicle != "plane":
            return C.MAV_RESULT_UNSUPPORTED
        if alt is None or not math.isfinite(alt):
            return C.MAV_RESULT_DENIED
        if ap.mode is not Mode.GUIDED:
            return C.MAV_RESULT_FAILED
        ap.set_guided_position(None, None, alt, None, None, None)
        return C.MAV_RESULT_ACCEPTED

    def return_to_launch(self, c: Call) -> int:
        return C.MAV_RESULT_ACCEPTED if self.sim.autopilot.request_mode(Mode.RTL) else C.MAV_RESULT_FAILED

    def land(self, c: Call) -> int:
        if self.sim.vehicle != "copter":
            return C.MAV_RESULT_UNSUPPORTED
        return C.MAV_RESULT_ACCEPTED if self.sim.autopilot.request_mode(Mode.LAND) else C.MAV_RESULT_FAILED

    def set_mission_current(self, c: Call) -> int:
        sim = self.sim
        seq = int(c.p[0]) if math.isfinite(c.p[0]) else -1
        if not sim.wire_seq_ok(seq) and not (seq == 0 and not sim.mission.items):
            return C.MAV_RESULT_DENIED
        if not sim.autopilot.set_current(seq + sim.flavour.seq_offset):
            return C.MAV_RESULT_DENIED
        c.replies.append(sim.telemetry.mission_current())
        return C.MAV_RESULT_ACCEPTED

    def get_message_interval(self, c: Call) -> int:
        c.replies.append(self.sim.telemetry.message_interval(int(c.p[0]), c.peer))
        return C.MAV_RESULT_ACCEPTED

    def request_message(self, c: Call) -> int:
        p = c.p
        records = self.sim.telemetry.request_message(int(p[0]) if math.isfinite(p[0]) else -1)
        if records is None:
            return C.MAV_RESULT_UNSUPPORTED if record_type_for_id(int(p[0])) or 0 <= p[0] < 2**24 else C.MAV_RESULT_DENIED
        c.replies.extend(records)
        return C.MAV_RESULT_ACCEPTED

    def autopilot_capabilities(self, c: Call) -> int:
        c.replies.append(self.sim.telemetry.autopilot_version())
        return C.MAV_RESULT_ACCEPTED

    def get_home_position(self, c: Call) -> int:
        c.replies.append(self.sim.telemetry.home_position())
        return C.MAV_RESULT_ACCEPTED

    def set_home(self, c: Call) -> int:
        sim, p, s = self.sim, c.p, self.sim.autopilot.state
        if p[0] == 1.0:
            sim.set_home((s.north_m, s.east_m, s.alt_m))
            return C.MAV_RESULT_ACCEPTED
        alt = sim.alt_local(c.frame if c.is_int else C.MAV_FRAME_GLOBAL, p[6])
        if not (-90 <= p[4] <= 90 and -180 <= p[5] <= 180) or alt is None:
            return C.MAV_RESULT_DENIED
        n, e, _ = sim.to_local(p[4], p[5], 0.0)
        sim.set_home((n, e, alt))
        return C.MAV_RESULT_ACCEPTED

    def reposition(self, c: Call) -> int:
        sim, ap, p = self.sim, self.sim.autopilot, c.p
        lat, lon, z = p[4], p[5], p[6]
        if not ap.flying:
            return C.MAV_RESULT_FAILED
        refusal = sim.flavour.reposition_refusal(int(p[1]) if math.isfinite(p[1]) else 0)
        if refusal is not None:
            return refusal
        s = ap.state
        if math.isnan(lat) or math.isnan(lon) or (lat == 0 and lon == 0):
            north, east = s.north_m, s.east_m
        else:
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                return C.MAV_RESULT_DENIED
            north, east, _ = sim.to_local(lat, lon, 0.0)
        if math.hypot(north - sim.home[0], east - sim.home[1]) > 100_000:
            return C.MAV_RESULT_DENIED
        alt = s.alt_m if math.isnan(z) else sim.alt_local(c.frame, z)
        if alt is None:
            return C.MAV_RESULT_DENIED
        if p[0] > 0 and math.isfinite(p[0]):
            ap.change_speed(min(max(p[0], ap.limits.min_speed_m_s), ap.limits.max_speed_m_s))
        sim.flavour.on_reposition()
        radius = p[2] if math.isfinite(p[2]) and p[2] > 0 else None  # plane: loiter radius
        ap.reposition(north, east, alt, radius, clockwise=p[3] != 1.0)  # plane: param4 1 = counter-clockwise
        return C.MAV_RESULT_ACCEPTED

    # --- guided input ------------------------------------------------------------------

    def guided_mission_item(self, rec, sysid: int, compid: int) -> MissionAck:
        """MISSION_ITEM(_INT) with current = 2: ArduPilot's "fly to here" in GUIDED."""
        sim, ap = self.sim, self.sim.autopilot
        alt = sim.alt_local(rec.frame, rec.z)
        result = C.MAV_MISSION_ERROR
        if ap.mode is Mode.GUIDED and ap.flying and alt is not None and -90 <= rec.x <= 90 and -180 <= rec.y <= 180:
            north, east, _ = sim.to_local(rec.x, rec.y, 0.0)
            sim.flavour.on_reposition()
            ap.reposition(north, east, alt)
            result = C.MAV_MISSION_ACCEPTED
        return MissionAck(target_system=sysid, target_component=compid, type=result, mission_type=0)

    def position_target_global(self, rec: SetPositionTargetGlobalInt) -> None:
        mask = rec.type_mask
        alt = None if mask & C.POSITION_TARGET_TYPEMASK_Z_IGNORE else self.sim.alt_local(rec.coordinate_frame, rec.alt_m)
        if alt is None and not mask & C.POSITION_TARGET_TYPEMASK_Z_IGNORE:
            self.sim.ignored()
            return
        north = east = None
        if not mask & (C.POSITION_TARGET_TYPEMASK_X_IGNORE | C.POSITION_TARGET_TYPEMASK_Y_IGNORE):
            if not (-90 <= rec.lat_deg <= 90 and -180 <= rec.lon_deg <= 180):
                self.sim.ignored()
                return
            north, east, _ = self.sim.to_local(rec.lat_deg, rec.lon_deg, 0.0)
        velocity = None
        if not mask & (C.POSITION_TARGET_TYPEMASK_VX_IGNORE | C.POSITION_TARGET_TYPEMASK_VY_IGNORE):
            vz = 0.0 if mask & C.POSITION_TARGET_TYPEMASK_VZ_IGNORE else rec.velocity_down_m_s
            velocity = (rec.velocity_north_m_s, rec.velocity_east_m_s, -vz)
        self._guided_target(north, east, alt, velocity, rec.yaw_rad, rec.yaw_rate_rad_s, mask)

    def position_target_local(self, rec: SetPositionTargetLocalNed) -> None:
        s = self.sim.autopilot.state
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
            self.sim.ignored()
            return
        velocity = None if vel_ignored else (vn, ve, 0.0 if mask & C.POSITION_TARGET_TYPEMASK_VZ_IGNORE else -vd)
        self._guided_target(None if pos_ignored else north, None if pos_ignored else east,
                            None if z_ignored else alt, velocity, rec.yaw_rad, rec.yaw_rate_rad_s, mask)

    def _guided_target(self, north, east, alt, velocity, yaw_rad, yaw_rate, mask) -> None:
        values = [v for v in (north, east, alt, yaw_rad, yaw_rate) if v is not None] + list(velocity or ())
        if not all(math.isfinite(v) for v in values):
            self.sim.ignored()
            return
        yaw = None if mask & C.POSITION_TARGET_TYPEMASK_YAW_IGNORE else yaw_rad
        rate = None if mask & C.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else yaw_rate
        if velocity is not None:
            top = self.sim.max_speed_m_s
            speed = math.hypot(velocity[0], velocity[1])
            if speed > top:  # the model would clip it anyway; keep the direction
                velocity = (velocity[0] * top / speed, velocity[1] * top / speed, velocity[2])
        if not self.sim.flavour.setpoint(Target(north, east, alt, velocity, yaw, rate)):
            self.sim.ignored()


__all__ = ["Commands", "Call", "CommandHost"]

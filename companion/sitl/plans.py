"""What a run beside a real SITL binary gives the autopilot, built from the scenario alone: the parameters it sets
(:func:`parameter_plan`, :func:`px4_parameter_plan`) and ArduPilot's defaults file of them (:func:`defaults_text`),
the mission it uploads (:func:`build_mission`) and the ADS-B reports of the intruders (:func:`adsb_report`).
Pure: no links, no processes (docs/real_sitl.md says why each item and value is what it is)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.config.scenario import Scenario
from companion.core import frames
from companion.protocol import AdsbVehicle, MissionItemInt
from companion.protocol import constants as C
from companion.sitl.processes import SitlError

AUTOPILOT_IDS = (1, 1)  # the autopilot's (system, component) the harness addresses
RUN_IN_COPTER_M = 200.0
RUN_IN_PLANE_M = 800.0
PLANE_TURN_OFFSET_M = 200.0
PLANE_TAKEOFF_PITCH_DEG = 15.0


@dataclass(frozen=True)
class ParamChoice:
    """One setting: the first of ``names`` the firmware has gets ``values[i]`` (same index)."""

    what: str
    names: tuple[str, ...]
    values: tuple[float, ...]
    required: bool = True
    integer: bool = False  # an integer parameter (PX4 takes and sends those bytewise)


@dataclass
class ParamResult:
    what: str
    name: str | None  # None: none of the names exists on this firmware
    value: float | None
    before: float | None = None
    tried: tuple[str, ...] = ()


def parameter_plan(scenario: Scenario, ardupilot_avoidance: bool = False) -> list[ParamChoice]:
    """The parameters a run sets, by purpose, with the alternative names older or newer firmware uses."""
    own = scenario.ownship
    plan = [
        ParamChoice("ADS-B in over MAVLink", ("ADSB_TYPE", "ADSB_ENABLE"), (1, 1)),
        ParamChoice("ArduPilot's own avoidance", ("AVD_ENABLE",), (1 if ardupilot_avoidance else 0,),
                    required=False),
    ]
    if own.vehicle == "copter":
        cm = own.speed_m_s * 100.0
        plan += [
            ParamChoice("waypoint speed", ("WPNAV_SPEED", "WP_SPD"), (cm, own.speed_m_s)),
            ParamChoice("waypoint acceleration", ("WPNAV_ACCEL", "WP_ACC"),
                        (own.max_accel_m_s2 * 100.0, own.max_accel_m_s2), required=False),
            ParamChoice("arm and take off in AUTO", ("AUTO_OPTIONS",), (3,)),
        ]
    else:
        plan += [ParamChoice("cruise airspeed", ("AIRSPEED_CRUISE", "TRIM_ARSPD_CM"),
                             (own.speed_m_s, own.speed_m_s * 100.0))]
    return plan


def defaults_text(plan: list[ParamChoice]) -> str:
    """The plan as an ArduPilot defaults file: every alternative name with its value (the firmware ignores the
    names it does not have), so the values hold from boot, before the daemon first reads them."""
    lines = ["# written by companion sitl --ardupilot (companion/sitl/real.py)"]
    lines += [f"{name} {value:g}" for choice in plan for name, value in zip(choice.names, choice.values)]
    return "\n".join(lines) + "\n"


def px4_parameter_plan(scenario: Scenario) -> list[ParamChoice]:
    """What a run beside PX4 sets (on the GCS link, after boot: PX4 SITL has no defaults file). The maximum
    speed first: PX4 keeps MPC_XY_CRUISE at or below MPC_XY_VEL_MAX. COM_OF_LOSS_T is left as PX4 SITL's
    start script makes it (1 s times the speed factor: one second of wall time)."""
    own = scenario.ownship
    return [
        ParamChoice("PX4's own traffic avoidance", ("NAV_TRAFF_AVOID",), (0,), integer=True),
        ParamChoice("offboard-loss failsafe: Hold (docs/px4.md)", ("COM_OBL_RC_ACT",), (5,), integer=True),
        ParamChoice("maximum horizontal speed", ("MPC_XY_VEL_MAX",), (own.speed_m_s,)),
        ParamChoice("waypoint speed", ("MPC_XY_CRUISE",), (own.speed_m_s,)),
        ParamChoice("horizontal acceleration", ("MPC_ACC_HOR",), (own.max_accel_m_s2,), required=False),
    ]


@dataclass(frozen=True)
class MissionPlan:
    items: tuple[MissionItemInt, ...]
    run_in_seq: int  # the last item before the start
    start_seq: int
    last_seq: int
    home_heading_deg: float
    run_in_path_m: float


def leg_unit(scenario: Scenario) -> np.ndarray:
    own = scenario.ownship
    first = own.waypoints[0]
    d = np.array([first.north_m - own.north_m, first.east_m - own.east_m])
    n = float(np.hypot(*d))
    if n < 1e-6:
        raise SitlError("the scenario's first waypoint is its start point: no first-leg direction for the run-in")
    return d / n


def build_mission(scenario: Scenario, home_item: bool = True) -> MissionPlan:
    """The mission uploaded: seq 0 is home as ArduPilot numbers it; with ``home_item`` False, PX4's numbering
    (no home item: seq 0 is the take-off, which is at home, and yaw is NaN, "the vehicle's own", in every item)."""
    own = scenario.ownship
    origin = frames.Origin.from_degrees(scenario.origin.lat_deg, scenario.origin.lon_deg, scenario.origin.alt_m)
    u = leg_unit(scenario)
    left = np.array([-u[1], u[0]])
    start = np.array([own.north_m, own.east_m])
    leg_deg = math.degrees(math.atan2(u[1], u[0])) % 360.0
    points: list[tuple[int, float, float, float, float]] = []  # (command, north, east, alt, param1)
    if own.vehicle == "copter":
        run_in = [start - u * RUN_IN_COPTER_M]
        home_heading = leg_deg
        path = float(np.hypot(*run_in[0])) + RUN_IN_COPTER_M
    else:
        # The plane takes off away from the leg (home heading reversed), climbs out, turns round a point
        # offset to one side, lines up on a point behind the start and flies the last RUN_IN_PLANE_M on the leg.
        turn = start - u * (2.0 * RUN_IN_PLANE_M) + left * PLANE_TURN_OFFSET_M
        run_in = [turn, start - u * RUN_IN_PLANE_M]
        home_heading = (leg_deg + 180.0) % 360.0
        path = float(np.hypot(*turn)) + float(np.hypot(*(run_in[1] - turn))) + RUN_IN_PLANE_M
    points.append((C.MAV_CMD_NAV_TAKEOFF, math.nan, math.nan, own.alt_m,
                   PLANE_TAKEOFF_PITCH_DEG if own.vehicle == "plane" else 0.0))
    points += [(C.MAV_CMD_NAV_WAYPOINT, p[0], p[1], own.alt_m, 0.0) for p in run_in]
    points.append((C.MAV_CMD_NAV_WAYPOINT, own.north_m, own.east_m, own.alt_m, 0.0))
    points += [(C.MAV_CMD_NAV_WAYPOINT, w.north_m, w.east_m, w.alt_m, 0.0) for w in own.waypoints]
    items = [MissionItemInt(target_system=AUTOPILOT_IDS[0], target_component=AUTOPILOT_IDS[1], seq=0,
                            frame=C.MAV_FRAME_GLOBAL_INT, command=C.MAV_CMD_NAV_WAYPOINT, current=0, autocontinue=1,
                            x=scenario.origin.lat_deg, y=scenario.origin.lon_deg, z=scenario.origin.alt_m)][:int(home_item)]
    yaw = 0.0 if home_item else math.nan
    for command, north, east, alt, p1 in points:
        if math.isnan(north) and home_item:
            lat_deg = lon_deg = 0.0  # NAV_TAKEOFF: where the vehicle is
        elif math.isnan(north):
            lat_deg, lon_deg = scenario.origin.lat_deg, scenario.origin.lon_deg  # PX4: take off at home
        else:
            lat, lon, _ = frames.local_to_geodetic(north, east, alt, origin)
            lat_deg, lon_deg = float(np.degrees(lat)), float(np.degrees(lon))
        items.append(MissionItemInt(target_system=AUTOPILOT_IDS[0], target_component=AUTOPILOT_IDS[1], seq=len(items),
                                    frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=command, current=0,
                                    autocontinue=1, param1=p1, param4=yaw, x=lat_deg, y=lon_deg, z=alt))
    start_seq = int(home_item) + 1 + len(run_in)
    return MissionPlan(tuple(items), start_seq - 1, start_seq, len(items) - 1, home_heading, path)


def adsb_report(scenario: Scenario, index: int, t_s: float, origin: frames.Origin) -> AdsbVehicle:
    """What a receiver would report of intruder ``index`` at scenario time ``t_s``."""
    intr = scenario.intruders[index]
    north, east, alt = intr.position_at(t_s)
    ahead, behind = np.array(intr.position_at(t_s + 0.5)), np.array(intr.position_at(t_s - 0.5))
    vn, ve, vu = ahead - behind  # over one second
    lat, lon, amsl = frames.local_to_geodetic(north, east, alt, origin)
    flags = (C.ADSB_FLAGS_VALID_COORDS | C.ADSB_FLAGS_VALID_ALTITUDE | C.ADSB_FLAGS_VALID_HEADING
             | C.ADSB_FLAGS_VALID_VELOCITY | C.ADSB_FLAGS_VERTICAL_VELOCITY_VALID)
    if intr.callsign:
        flags |= C.ADSB_FLAGS_VALID_CALLSIGN
    return AdsbVehicle(icao_address=int(intr.icao, 16), lat_deg=float(np.degrees(lat)), lon_deg=float(np.degrees(lon)),
                       altitude_type=C.ADSB_ALTITUDE_TYPE_GEOMETRIC, altitude_m=float(amsl), heading_deg=math.degrees(math.atan2(ve, vn)) % 360.0,
                       horizontal_velocity_m_s=float(math.hypot(vn, ve)), vertical_velocity_m_s=float(vu), callsign=intr.callsign or "", emitter_type=C.ADSB_EMITTER_TYPE_LIGHT, tslc_s=0.0,
                       flags=flags, squawk=1200)

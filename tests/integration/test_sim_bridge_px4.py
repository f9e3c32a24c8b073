"""sim-bridge --autopilot px4 driven by MAVSDK 4 (the native binding) over loopback UDP.

Each test starts its own simulator (``--speedup`` keeps it to seconds of wall
time) and one or two MAVSDK ground stations listening on free ports.
"""

from __future__ import annotations

import asyncio
import math
import time
from pathlib import Path

import pytest

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
COPTER = CONFIGS / "sim_copter_crossing.toml"
PLANE = CONFIGS / "sim_plane_headon.toml"

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionPlan  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

from tests.integration.mavsdk_helpers import M_PER_DEG_LAT, ORIGIN, first, mission_item, mission_progress_to_end, run  # noqa: E402


async def ground_station(port: int):
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await m.add_any_connection(f"udpin://127.0.0.1:{port}")
    return m


class Px4Session:
    """A PX4-flavoured simulator and ``stations`` MAVSDK ground stations, each on its own link."""

    def __init__(self, start_sim, pick_port, *sim_args: str, stations: int = 1, scenario=COPTER):
        self.start_sim = start_sim
        self.scenario = scenario
        self.ports = [pick_port() for _ in range(stations)]
        outs = [a for p in self.ports for a in ("--out", f"udpout:127.0.0.1:{p}")]
        self.sim_args = ("--autopilot", "px4", *outs, *sim_args)

    async def __aenter__(self):
        self.stations = [await ground_station(p) for p in self.ports]
        self.sim = self.start_sim(self.scenario, *self.sim_args)
        self.systems = []
        for m in self.stations:
            system = await m.first_autopilot(timeout_s=10.0)
            assert system is not None, "MAVSDK found no autopilot"
            self.systems.append(system)
        self.system = self.systems[0]
        return self

    async def __aexit__(self, *exc):
        self.sim.stop()
        for m in self.stations:
            if m is not None:
                m.destroy()


@pytest.fixture
def px4_session(sim_process, mavsdk_udp_port):
    """``px4_session(*sim_args, stations=1, scenario=COPTER)``: a :class:`Px4Session` (an async context manager)."""
    return lambda *sim_args, **kw: Px4Session(sim_process, mavsdk_udp_port, *sim_args, **kw)


def test_px4_held_shows_hold_reads_px4_params_and_start_mission_flies(px4_session):
    async def body():
        async with px4_session("--speedup", "10") as s:
            telemetry, params, mission = TelemetryAsync(s.system), ParamAsync(s.system), MissionAsync(s.system)
            action = ActionAsync(s.system)
            assert (await first(telemetry.subscribe_flight_mode())).name == "HOLD"
            assert await telemetry.armed()
            health = await first(telemetry.subscribe_health(), lambda h: h.is_armable)
            assert health.is_gyrometer_calibration_ok and health.is_global_position_ok
            # The parameters MAVSDK's Action plugin reads and writes on a PX4.
            assert await action.get_takeoff_altitude() == pytest.approx(2.5)
            assert await action.get_return_to_launch_altitude() == pytest.approx(60.0)
            await action.set_takeoff_altitude(8.0)
            assert await action.get_takeoff_altitude() == pytest.approx(8.0)
            assert await params.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)
            assert await params.get_param_int("COM_OBL_RC_ACT") == 0  # bytewise int32, as PX4 sends it
            assert await params.get_param_int("CAL_GYRO0_ID") != 0
            await params.set_param_int("COM_OBL_RC_ACT", 5)
            assert await params.get_param_int("COM_OBL_RC_ACT") == 5
            p0 = await first(telemetry.subscribe_position())
            await mission.start_mission()  # against PX4: DO_SET_MODE AUTO.MISSION, which releases the hold
            assert (await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "MISSION")).name
            await first(telemetry.subscribe_position(), lambda p: p.latitude_deg > p0.latitude_deg + 2e-4)
    run(body())


def test_px4_offboard_follows_velocity_and_yaw_and_is_left_when_the_stream_stops(px4_session):
    speedup = 5.0

    async def body():
        async with px4_session("--speedup", str(speedup), "--start-now", stations=2) as s:
            controller, observer = s.systems
            offboard = OffboardAsync(controller)
            telemetry = TelemetryAsync(observer)
            assert (await first(telemetry.subscribe_flight_mode())).name == "MISSION"
            await offboard.set_velocity_ned(VelocityNedYaw(0.0, 5.0, 0.0, 90.0))
            await offboard.start()  # MAVSDK streams the setpoint at 20 Hz (wall) from here on
            await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "OFFBOARD", 5)
            v = await first(telemetry.subscribe_velocity_ned(),
                            lambda v: abs(v.east_m_s - 5.0) < 0.2 and abs(v.north_m_s) < 0.2, 10)
            assert abs(v.down_m_s) < 0.3
            heading = await first(telemetry.subscribe_heading(), lambda h: abs(h.heading_deg - 90.0) < 2.0, 10)
            assert heading is not None
            # Streaming keeps it in offboard (several COM_OF_LOSS_T of simulated time).
            await asyncio.sleep(4.0 / speedup)
            assert (await first(telemetry.subscribe_flight_mode())).name == "OFFBOARD"
            # The companion goes away: the stream stops, and the failsafe takes the vehicle to Hold.
            offboard.destroy()
            s.stations[0].destroy()
            s.stations[0] = None
            stopped = time.monotonic()
            await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "HOLD", 5)
            lost_after_s = (time.monotonic() - stopped) * speedup  # simulated seconds
            assert lost_after_s < 1.0 + 1.5  # COM_OF_LOSS_T, plus a heartbeat period and some slack
            still = await first(telemetry.subscribe_velocity_ned(),
                                lambda v: math.hypot(v.north_m_s, v.east_m_s) < 0.3, 10)
            assert still is not None  # Hold brakes the copter to a stop
    run(body(), 45)


def test_px4_mission_upload_start_and_progress_flies_item_0_too(px4_session):
    async def body():
        async with px4_session("--speedup", "20") as s:
            mission, telemetry = MissionAsync(s.system), TelemetryAsync(s.system)
            d = 80.0 / M_PER_DEG_LAT
            plan = MissionPlan([mission_item(ORIGIN[0] + d, ORIGIN[1], 40.0),
                                mission_item(ORIGIN[0] + d, ORIGIN[1] + 0.0012, 45.0),
                                mission_item(ORIGIN[0], ORIGIN[1] + 0.0012, 50.0)])
            await mission.upload_mission(plan)
            downloaded = await mission.download_mission()  # no home item on PX4: the plan comes back as sent
            assert len(downloaded.mission_items) == 3
            assert downloaded.mission_items[0].latitude_deg == pytest.approx(ORIGIN[0] + d, abs=1e-6)
            await mission.start_mission()
            progress = await mission_progress_to_end(mission, 25)
            assert progress[-1] == (3, 3)
            currents = [c for c, _ in progress]
            assert currents == sorted(currents) and {1, 2} <= set(currents)
            assert await mission.is_mission_finished()
            assert (await first(telemetry.subscribe_flight_mode())).name == "MISSION"  # PX4 loiters in MISSION
            end = await first(telemetry.subscribe_position())
            assert abs(end.longitude_deg - (ORIGIN[1] + 0.0012)) < 1e-4
            assert abs(end.latitude_deg - ORIGIN[0]) < 1e-4
    run(body(), 45)


RESUME_LEG_DEG = 150.0 / M_PER_DEG_LAT  # the resume tests' leg, in degrees of latitude


async def start_resume_mission(mission) -> None:
    """Upload and start the three-leg mission of the resume tests; return once on the way to item 1."""
    d = RESUME_LEG_DEG
    plan = MissionPlan([mission_item(ORIGIN[0] + d, ORIGIN[1], 50.0),
                        mission_item(ORIGIN[0] + d, ORIGIN[1] + 0.002, 50.0),
                        mission_item(ORIGIN[0] + 2 * d, ORIGIN[1] + 0.002, 50.0)])
    await mission.upload_mission(plan)
    await mission.start_mission()
    await first(mission.subscribe_mission_progress(), lambda p: p.current == 1, 15)


def test_px4_hold_then_back_to_mission_resumes_at_the_current_item(px4_session):
    async def body():
        async with px4_session("--speedup", "20") as s:
            mission, telemetry, action = MissionAsync(s.system), TelemetryAsync(s.system), ActionAsync(s.system)
            await start_resume_mission(mission)
            await asyncio.sleep(0.2)  # on the way to item 1
            await action.hold()
            assert (await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "HOLD", 5)).name
            await first(telemetry.subscribe_velocity_ned(), lambda v: math.hypot(v.north_m_s, v.east_m_s) < 0.3, 10)
            held = await first(telemetry.subscribe_position())
            await asyncio.sleep(0.5)  # 10 s simulated: it stays put and the current item stays 1
            here = await first(telemetry.subscribe_position())
            assert abs(here.longitude_deg - held.longitude_deg) < 2e-5
            assert ORIGIN[1] + 1e-4 < here.longitude_deg < ORIGIN[1] + 0.0019  # stopped between items 0 and 1
            await mission.start_mission()  # back to MISSION: resumes at item 1, not item 0
            assert (await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "MISSION", 5)).name
            # On towards item 1 (east), not back to item 0 (west).
            await first(telemetry.subscribe_position(), lambda p: p.longitude_deg > here.longitude_deg + 2e-4, 5)
            progress = []

            async def follow():
                async for p in mission.subscribe_mission_progress():
                    progress.append(p.current)
                    if p.current == p.total == 3:
                        return
            await asyncio.wait_for(follow(), 25)
            assert 0 not in progress
            end = await first(telemetry.subscribe_position())
            assert abs(end.latitude_deg - (ORIGIN[0] + 2 * RESUME_LEG_DEG)) < 1e-4
    run(body(), 45)


def test_px4_plane_offboard_velocity_is_a_course_and_offboard_stop_holds(px4_session):
    async def body():
        async with px4_session("--speedup", "8", "--start-now", scenario=PLANE) as s:
            offboard, telemetry = OffboardAsync(s.system), TelemetryAsync(s.system)
            await offboard.set_velocity_ned(VelocityNedYaw(0.0, -22.0, 0.0, 270.0))  # west
            await offboard.start()
            await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "OFFBOARD", 5)
            v = await first(telemetry.subscribe_velocity_ned(),
                            lambda v: v.east_m_s < -21.0 and abs(v.north_m_s) < 1.0, 15)
            assert abs(v.down_m_s) < 0.5
            await offboard.stop()  # MAVSDK switches a PX4 to Hold
            assert (await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "HOLD", 5)).name
            assert not await offboard.is_active()
    run(body(), 40)


def test_px4_grounded_arm_takeoff_goto_and_land(px4_session):
    async def body():
        async with px4_session("--speedup", "10", "--start-grounded") as s:
            action, telemetry = ActionAsync(s.system), TelemetryAsync(s.system)
            assert (await first(telemetry.subscribe_flight_mode())).name == "HOLD"
            assert not await telemetry.armed()
            await action.arm()
            await action.set_takeoff_altitude(15.0)  # MIS_TAKEOFF_ALT: PX4's takeoff has no altitude of its own
            await action.takeoff()
            await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "TAKEOFF", 5)
            up = await first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 14.0, 15)
            await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "HOLD", 5)  # after the takeoff
            assert abs(up.latitude_deg - ORIGIN[0]) < 1e-5
            await action.goto_location(ORIGIN[0] + 0.001, ORIGIN[1], up.absolute_altitude_m, 0.0)  # Hold + reposition
            await first(telemetry.subscribe_position(), lambda p: p.latitude_deg > ORIGIN[0] + 0.00095, 20)
            assert (await first(telemetry.subscribe_flight_mode())).name == "HOLD"
            await action.land()
            await first(telemetry.subscribe_armed(), lambda armed: not armed, 30)
            down = await first(telemetry.subscribe_position())
            assert down.relative_altitude_m < 0.5
    run(body(), 60)


def test_px4_resume_at_a_chosen_item_with_set_current_mission_item(px4_session):
    async def body():
        async with px4_session("--speedup", "20") as s:
            mission, telemetry, action = MissionAsync(s.system), TelemetryAsync(s.system), ActionAsync(s.system)
            await start_resume_mission(mission)
            await action.hold()
            # MAVSDK maps plan index 2 to its MAVLink seq (its DO_CHANGE_SPEED items sit in between).
            await mission.set_current_mission_item(2)
            assert (await first(telemetry.subscribe_flight_mode())).name == "HOLD"
            await mission.start_mission()
            progress = []

            async def follow():
                async for p in mission.subscribe_mission_progress():
                    progress.append(p.current)
                    if p.current == 3:
                        return
            await asyncio.wait_for(follow(), 25)
            assert progress[0] == 2  # item 1 skipped
            end = await first(telemetry.subscribe_position())
            assert abs(end.latitude_deg - (ORIGIN[0] + 2 * RESUME_LEG_DEG)) < 1e-4
    run(body(), 45)

"""sim-bridge driven by MAVSDK 4 (the native binding) over loopback UDP.

MAVSDK listens (``udpin://``) and the simulator sends to it (``udpout:``), as a
ground station and an autopilot are usually wired.
"""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import pytest

COPTER = Path(__file__).resolve().parents[2] / "configs" / "sim_copter_crossing.toml"
TRACKED = Path(__file__).resolve().parents[2] / "configs" / "track_turning_intruder.toml"

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionPlan  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.asyncio.plugins.transponder import TransponderAsync  # noqa: E402

from tests.integration.mavsdk_helpers import M_PER_DEG_LAT, ORIGIN, first, mission_item, mission_progress_to_end, run  # noqa: E402


class Session:
    """A simulator process (started by ``start_sim``, the sim_process fixture) and a MAVSDK ground station
    listening on a port from ``pick_port`` for it."""

    def __init__(self, start_sim, pick_port, *sim_args: str, scenario: Path = COPTER):
        self.start_sim = start_sim
        self.scenario = scenario
        self.port = pick_port()
        self.sim_args = ("--out", f"udpout:127.0.0.1:{self.port}", *sim_args)

    async def __aenter__(self):
        self.mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        await self.mavsdk.add_any_connection(f"udpin://127.0.0.1:{self.port}")
        self.sim = self.start_sim(self.scenario, *self.sim_args)
        self.system = await self.mavsdk.first_autopilot(timeout_s=10.0)
        assert self.system is not None, "MAVSDK found no autopilot"
        return self

    async def __aexit__(self, *exc):
        self.sim.stop()
        self.mavsdk.destroy()


@pytest.fixture
def session(sim_process, mavsdk_udp_port):
    """``session(*sim_args)``: a :class:`Session` (an async context manager)."""
    return lambda *sim_args, **kw: Session(sim_process, mavsdk_udp_port, *sim_args, **kw)


def test_mavsdk_streams_position_and_sees_every_intruder(session):
    async def body():
        async with session("--speedup", "10", "--start-now") as s:
            assert await s.system.has_autopilot()
            telemetry, transponder = TelemetryAsync(s.system), TransponderAsync(s.system)
            pos = await first(telemetry.subscribe_position())
            assert pos.latitude_deg == pytest.approx(ORIGIN[0], abs=0.01)
            assert pos.relative_altitude_m == pytest.approx(50.0, abs=5.0)
            later = await first(telemetry.subscribe_position(), lambda p: p.latitude_deg > pos.latitude_deg + 1e-4)
            assert later.longitude_deg == pytest.approx(ORIGIN[1], abs=1e-5)  # flying north
            seen = {}
            async def collect():
                async for adsb in transponder.subscribe_transponder():
                    seen[adsb.icao_address] = adsb
                    if len(seen) == 2:
                        return
            await asyncio.wait_for(collect(), 10)
            assert set(seen) == {0xA1B2C3, 0x00BEEF}
            assert seen[0xA1B2C3].callsign == "INTR1"
            assert seen[0xA1B2C3].horizontal_velocity_m_s == pytest.approx(20.0, abs=0.01)
            assert seen[0xA1B2C3].heading_deg == pytest.approx(90.0, abs=0.01)
            assert seen[0x00BEEF].vertical_velocity_m_s == pytest.approx(-1.0, abs=0.01)
            assert (await telemetry.flight_mode()).name == "MISSION"
            assert await telemetry.armed()
    run(body())


def test_mavsdk_transponder_follows_a_tracked_intruder(session):
    """configs/track_turning_intruder.toml: an intruder on a track of timed points. What MAVSDK's
    transponder plugin receives lies on the track's polyline, with a segment's course, and turns."""
    from companion.config.scenario import load_scenario
    from companion.core import frames

    scenario = load_scenario(TRACKED)
    origin = scenario.origin.to_radians()
    points = [(p.north_m, p.east_m) for p in scenario.intruders[0].track]
    courses = [math.degrees(math.atan2(b[1] - a[1], b[0] - a[0])) % 360.0 for a, b in zip(points, points[1:])]

    def off_track_m(n, e):
        best = math.inf
        for (n0, e0), (n1, e1) in zip(points, points[1:]):
            dn, de = n1 - n0, e1 - e0
            u = max(0.0, min(1.0, ((n - n0) * dn + (e - e0) * de) / (dn * dn + de * de)))
            best = min(best, math.hypot(n - n0 - u * dn, e - e0 - u * de))
        return best

    async def body():
        async with session("--speedup", "10", "--start-now", "--adsb-rate", "5", scenario=TRACKED) as s:
            reports = []

            async def collect():
                async for adsb in TransponderAsync(s.system).subscribe_transponder():
                    reports.append(adsb)
                    if len(reports) == 120:  # 24 s of scenario time at 5 Hz
                        return
            await asyncio.wait_for(collect(), 15)
            headings = set()
            for r in reports:
                assert r.icao_address == 0xB2C3D4
                n, e, _ = (float(x) for x in frames.geodetic_to_local(math.radians(r.latitude_deg),
                                                                       math.radians(r.longitude_deg),
                                                                       r.absolute_altitude_m, origin))
                assert off_track_m(n, e) < 1.0
                nearest = min(courses, key=lambda c: abs((r.heading_deg - c + 180.0) % 360.0 - 180.0))
                assert abs((r.heading_deg - nearest + 180.0) % 360.0 - 180.0) < 0.5
                headings.add(round(nearest))
            assert len(headings) >= 2  # it turned
    run(body())


def test_mavsdk_arms_takes_off_and_flies_goto_location(session):
    async def body():
        async with session("--speedup", "20", "--start-grounded") as s:
            telemetry, action = TelemetryAsync(s.system), ActionAsync(s.system)
            assert not await telemetry.armed()
            assert not await first(telemetry.subscribe_in_air())
            await action.arm()
            await first(telemetry.subscribe_armed(), lambda armed: armed)
            await action.set_takeoff_altitude(20.0)
            await action.takeoff()
            up = await first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 19.0, 15)
            assert abs(up.latitude_deg - ORIGIN[0]) < 1e-5  # straight up
            assert await first(telemetry.subscribe_in_air())
            target = (ORIGIN[0] + 150.0 / M_PER_DEG_LAT, ORIGIN[1])
            await action.goto_location(target[0], target[1], 30.0, 0.0)  # AMSL; the origin is at 0 m
            there = await first(telemetry.subscribe_position(),
                                lambda p: abs(p.latitude_deg - target[0]) * M_PER_DEG_LAT < 3.0
                                and abs(p.absolute_altitude_m - 30.0) < 1.0, 20)
            assert abs(there.longitude_deg - target[1]) < 1e-5
            velocity = await first(telemetry.subscribe_velocity_ned())
            assert math.hypot(velocity.north_m_s, velocity.east_m_s) <= 10.0 + 1e-6
            # Home again: RTL flies back, lands and disarms.
            await action.return_to_launch()
            assert (await first(telemetry.subscribe_flight_mode(), lambda m: m.name == "RETURN_TO_LAUNCH")).name
            await first(telemetry.subscribe_armed(), lambda armed: not armed, 30)
            home = await first(telemetry.subscribe_position())
            assert abs(home.latitude_deg - ORIGIN[0]) * M_PER_DEG_LAT < 3.0 and home.relative_altitude_m < 0.5
            assert not await first(telemetry.subscribe_in_air())
    run(body(), 60)


def test_mavsdk_uploads_a_mission_starts_it_and_follows_progress(session):
    async def body():
        async with session("--speedup", "20") as s:
            mission, telemetry = MissionAsync(s.system), TelemetryAsync(s.system)
            # Held at t = 0: the vehicle does not move until the mission starts.
            p0 = await first(telemetry.subscribe_position())
            await asyncio.sleep(0.3)
            p1 = await first(telemetry.subscribe_position())
            assert (p0.latitude_deg, p0.longitude_deg) == (p1.latitude_deg, p1.longitude_deg)
            d = 80.0 / M_PER_DEG_LAT
            plan = MissionPlan([mission_item(ORIGIN[0] + d, ORIGIN[1], 40.0),
                                mission_item(ORIGIN[0] + d, ORIGIN[1] + 0.0012, 45.0),
                                mission_item(ORIGIN[0], ORIGIN[1] + 0.0012, 50.0)])
            await mission.upload_mission(plan)
            await mission.start_mission()
            progress = await mission_progress_to_end(mission, 25)
            assert progress[-1] == (3, 3)
            currents = [c for c, _ in progress]
            assert currents == sorted(currents) and len(set(currents)) >= 2
            assert await mission.is_mission_finished()
            end = await first(telemetry.subscribe_position())
            # ArduPilot keeps item 0 as home, so the last waypoint is where the flight ends.
            assert abs(end.longitude_deg - (ORIGIN[1] + 0.0012)) < 1e-4
            assert abs(end.latitude_deg - ORIGIN[0]) < 1e-4
    run(body(), 45)


def test_mavsdk_param_plugin_reads_and_starts_the_scenario(session):
    async def body():
        async with session("--speedup", "10") as s:
            params, telemetry = ParamAsync(s.system), TelemetryAsync(s.system)
            assert await params.get_param_int("SIM_START") == 0
            assert await params.get_param_float("WPNAV_SPEED") == pytest.approx(1000.0)
            p0 = await first(telemetry.subscribe_position())
            await params.set_param_int("SIM_START", 1)
            await first(telemetry.subscribe_position(), lambda p: p.latitude_deg > p0.latitude_deg + 2e-4)
    run(body())


def test_mavsdk_can_also_dial_out_to_a_listening_simulator(sim_process):
    async def body():
        with sim_process(COPTER, "--out", "udpin:127.0.0.1:0", "--speedup", "10", "--start-now") as sim:
            async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as m:
                await m.add_any_connection(f"udpout://127.0.0.1:{sim.ports[0]}")
                system = await m.first_autopilot(timeout_s=10.0)
                assert system is not None
                pos = await first(TelemetryAsync(system).subscribe_position())
                assert pos.relative_altitude_m == pytest.approx(50.0, abs=1.0)
    run(body())

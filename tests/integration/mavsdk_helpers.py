"""What the MAVSDK tests share: running a coroutine with a deadline, waiting for the first
matching item of a telemetry stream, following mission progress to its end, a mission item,
and the scenarios' origin."""

from __future__ import annotations

import asyncio
import math

from mavsdk.asyncio.plugins.mission import MissionItem

ORIGIN = (52.0705, 4.3007)
M_PER_DEG_LAT = 111_250.0


def run(coro, timeout_s: float = 30.0):
    return asyncio.run(asyncio.wait_for(coro, timeout_s))


async def first(gen, cond=lambda x: True, timeout_s: float = 10.0):
    async def scan():
        async for item in gen:
            if cond(item):
                return item
    return await asyncio.wait_for(scan(), timeout_s)


def mission_item(lat, lon, alt, speed=10.0):
    # MAVSDK's MissionItem (not the MAVLink record of that name)
    return MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=alt, speed_m_s=speed,
                       is_fly_through=True, gimbal_pitch_deg=math.nan, gimbal_yaw_deg=math.nan,
                       camera_action=MissionItem.CameraAction.NONE, loiter_time_s=math.nan,
                       camera_photo_interval_s=1.0, acceptance_radius_m=2.0, yaw_deg=math.nan,
                       camera_photo_distance_m=math.nan, vehicle_action=MissionItem.VehicleAction.NONE)


async def mission_progress_to_end(mission, timeout_s: float = 25.0) -> list[tuple[int, int]]:
    """Every (current, total) the mission plugin reports until current reaches total."""
    progress = []

    async def follow():
        async for p in mission.subscribe_mission_progress():
            progress.append((p.current, p.total))
            if p.total and p.current == p.total:
                return
    await asyncio.wait_for(follow(), timeout_s)
    return progress

"""The simulator's endless random traffic (--random-traffic) and the looping mission (--loop-mission)."""

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from companion.config.scenario import load_scenario
from companion.protocol import constants as C
from sim_bridge.traffic import RandomTrafficSource, RandomTrafficSpec
from sim_bridge.vehicle import SimOptions, SimVehicle

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def fly(traffic, seconds, dt=0.5):
    """An ownship flying east at 20 m/s; returns (t, truth) each step and the closest approach per ICAO."""
    closest: dict[str, float] = {}
    rows = []
    before = [None] * traffic.width
    for k in range(int(seconds / dt)):
        t = (k + 1) * dt
        own = SimpleNamespace(north_m=0.0, east_m=20.0 * t, alt_m=100.0, velocity_north_m_s=0.0, velocity_east_m_s=20.0)
        traffic.advance(t, own)
        for i in traffic.current():
            if i is not None:
                n, e, a = i.position_at(t)
                d = math.hypot(n - own.north_m, e - own.east_m) if abs(a - own.alt_m) < 100 else math.inf
                closest[i.icao] = min(closest.get(i.icao, math.inf), d)
        rows.append((t, traffic.truth(t).copy()))
        now = [i.icao if i is not None else None for i in traffic.current()]
        # a slot is seen empty between two intruders (the ground truth's NaN row tells them apart)
        assert all(a is None or b is None or a == b for a, b in zip(before, now))
        before = now
    return rows, closest


def test_an_endless_stream_appears_crosses_and_leaves_with_some_real_conflicts():
    traffic = RandomTrafficSource([], RandomTrafficSpec(6), seed=3)
    rows, closest = fly(traffic, 3600.0)
    active = [np.isfinite(truth[:, 0]).sum() for _, truth in rows]
    assert max(active) <= 6 and np.mean(active[len(active) // 10:]) > 3  # slots keep filling
    assert traffic.spawned > 100 and len(closest) == traffic.spawned  # each a new ICAO address
    near = sum(d < 60.0 for d in closest.values())
    assert 0.15 * traffic.spawned < near < 0.5 * traffic.spawned  # about conflict_share of them, the rest miss
    far = [d for d in closest.values() if d > 300.0]
    assert len(far) > 0.4 * traffic.spawned
    assert all(truth.shape == (6, 3) for _, truth in rows)


def test_the_same_seed_and_flight_give_the_same_traffic_another_seed_other():
    a = fly(RandomTrafficSource([], RandomTrafficSpec(4), seed=11), 600.0)[0]
    b = fly(RandomTrafficSource([], RandomTrafficSpec(4), seed=11), 600.0)[0]
    c = fly(RandomTrafficSource([], RandomTrafficSpec(4), seed=12), 600.0)[0]
    np.testing.assert_array_equal(np.array([t for _, t in a]), np.array([t for _, t in b]))
    assert not np.array_equal(np.nan_to_num(np.array([t for _, t in a])), np.nan_to_num(np.array([t for _, t in c])))


def test_reports_are_only_for_intruders_present():
    traffic = RandomTrafficSource([], RandomTrafficSpec(3), seed=1)
    fly(traffic, 120.0)
    present = {i.icao for i in traffic.current() if i is not None}
    assert {r.intruder.icao for r in traffic.reports(120.0)} == present


def test_the_loop_mission_jumps_back_to_the_first_waypoint_for_ever():
    scenario = load_scenario(CONFIGS / "sitl_clear.toml")
    vehicle = SimVehicle(scenario, SimOptions(start_now=True, loop_mission=True))
    items = vehicle.mission.items
    assert items[-1].command == C.MAV_CMD_DO_JUMP and items[-1].param1 == 1 and items[-1].param2 == -1
    seqs = []
    for k in range(int(600 / 0.1)):  # 10 min: the 2-leg route (1.4 km) flown several times
        vehicle.advance(k * 0.1, 0.0)
        if not seqs or seqs[-1] != vehicle.autopilot.current_seq:
            seqs.append(vehicle.autopilot.current_seq)
    assert seqs[:5] == [1, 2, 1, 2, 1] and not vehicle.autopilot.mission_complete

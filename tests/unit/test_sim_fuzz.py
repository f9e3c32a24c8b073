"""Whatever a client sends, SimVehicle answers or ignores it and keeps flying."""

import dataclasses
import math
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.config.scenario import load_scenario
from companion.protocol import RECORD_TYPES, MavlinkCodec
from sim_bridge.vehicle import SimOptions, SimVehicle

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
SCENARIOS = {v: load_scenario(CONFIGS / f"sim_{v}.toml") for v in ("copter_crossing", "plane_headon")}
INTERESTING_COMMANDS = [16, 20, 21, 22, 115, 176, 178, 179, 192, 224, 300, 400, 410, 510, 511, 512, 520, 43000,
                        43002]
FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                   st.sampled_from([0.0, 1.0, -1.0, -2.0, 21196.0, 90.0, 360.0, 1e6, -1e6]))


def value_for(field):
    kind = field.type if isinstance(field.type, str) else getattr(field.type, "__name__", str(field.type))
    if field.name == "command":
        return st.one_of(st.sampled_from(INTERESTING_COMMANDS), st.integers(0, 65535))
    if field.name in ("target_system", "target_component"):
        return st.sampled_from([0, 1, 1, 1, 2, 255])
    if "str" in kind:
        return st.text(alphabet="ABCDEFGHIJKLMNOPQRSTUVWXYZ_0123456789", max_size=16)
    if "tuple" in kind:
        return st.just(field.default)
    if "int" in kind and "float" not in kind:
        return st.integers(-10, 70000)
    return FLOATS


def records():
    strategies = []
    for cls in RECORD_TYPES.values():
        fields = dataclasses.fields(cls)
        strategies.append(st.builds(cls, **{f.name: value_for(f) for f in fields}))
    return st.one_of(strategies)


def wire(record):
    """Pack and parse as the codec would, so the values are what a real packet can carry."""
    try:
        data = MavlinkCodec(255, 190).encode(record)
    except (mavlink.MAVError, OverflowError, ValueError, TypeError):
        return None
    got = MavlinkCodec(1, 1).feed(data)
    return got[0] if got else None


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(SCENARIOS)), st.booleans(), st.lists(records(), min_size=1, max_size=12))
def test_random_messages_never_break_the_vehicle(name, grounded, sent):
    vehicle = SimVehicle(SCENARIOS[name], SimOptions(start_now=True, start_grounded=grounded, epoch_unix_s=0.0))
    boot = wall = 0.0
    for record in sent:
        inbound = wire(record)
        if inbound is None:
            continue
        out = vehicle.handle(inbound, "peer", wall)
        assert all(o.peer in (None, "peer") for o in out)
        boot += 0.3
        wall += 0.3
        out = vehicle.advance(boot, wall)
        for o in out:  # everything the vehicle sends must be encodable
            MavlinkCodec(1, 1).encode(o.record)
    vehicle.advance(boot + 5.0, wall + 5.0)
    s = vehicle.autopilot.state
    assert all(math.isfinite(v) for v in (s.north_m, s.east_m, s.alt_m, s.velocity_north_m_s, s.heading_rad))
    # Whatever was commanded, the ground truth stayed within the vehicle's limits.
    own = SCENARIOS[name].ownship
    dt = SCENARIOS[name].simulation.dt_s
    rows = vehicle.trace_rows
    for a, b in zip(rows, rows[1:]):
        assert math.hypot(b[1] - a[1], b[2] - a[2]) / dt <= own.speed_m_s + 1e-6
        assert abs(b[3] - a[3]) / dt <= own.max_climb_rate_m_s + 1e-6

"""Command builders and the in-memory link pair."""

import math

import pytest

from companion.protocol import CommandInt, SetPositionTargetGlobalInt, commands
from companion.protocol import constants as C
from companion.protocol.memory import link_pair


def test_altitude_target_ignores_everything_but_z():
    target = commands.altitude_target(150.0)
    mask = target.type_mask
    assert not mask & C.POSITION_TARGET_TYPEMASK_Z_IGNORE
    for bit in (1, 2, 8, 16, 32, 64, 128, 256, 1024, 2048):
        assert mask & bit


def test_builders_survive_the_wire():
    vehicle, gcs = link_pair()
    sent = [commands.reposition(52.1, 4.3, 60.0), commands.change_heading(-90.0), commands.altitude_target(80.0),
            commands.position_target(52.0, 4.0, 30.0), commands.velocity_target(1.0, -2.0, 0.5)]
    gcs.send(*sent)
    got = [i.record for i in vehicle.receive()]
    assert [type(r) for r in got] == [type(r) for r in sent]
    assert got[1].param2 == 270.0
    assert isinstance(got[0], CommandInt) and got[0].x == pytest.approx(52.1) and math.isnan(got[0].param4)
    assert isinstance(got[2], SetPositionTargetGlobalInt) and got[2].alt_m == 80.0
    assert got[4].velocity_east_m_s == -2.0
    assert all(i.system_id == 255 for i in vehicle.receive()) and vehicle.receive() == []


def test_memory_link_counts_garbage():
    vehicle, gcs = link_pair()
    gcs.send_bytes(b"garbage that is not MAVLink")
    assert vehicle.receive() == []
    assert vehicle.codec.stats.malformed >= 1

"""The daemon's pure session and guidance flying sim_bridge's vehicle through an in-memory link (no sockets).

The simulated autopilot (``SimVehicle``) and the daemon's ``Session`` exchange real MAVLink bytes
through ``companion.protocol.memory``; one loop steps both on a shared clock.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from companion.config.scenario import load_scenario
from companion.core.metrics import outcome
from companion.daemon.guidance import Phase
from companion.protocol import CommandLong, Inbound, ardupilot
from companion.protocol import constants as C
from tests.unit.sim_loop import Loop

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_paper_case1_avoided_through_the_loop_with_one_guided_entry():
    loop = Loop(load_scenario(CONFIGS / "paper_case1_crossing.toml"), resolver="cone")
    loop.run(3.0)
    assert loop.session.mission_items is not None and len(loop.session.mission_items) == 2
    loop.start()
    assert loop.run(400.0, until=lambda lp: lp.reached())
    result = outcome(loop.scenario, loop.trace(), "cone")
    assert not result.los and not result.nmac
    assert loop.mode_names() == ["AUTO", "GUIDED", "AUTO"]
    assert loop.session.guidance.guided_entries == 1 and loop.session.guidance.auto_returns == 1
    assert loop.session.phase == Phase.MONITOR
    kinds = {type(r).__name__ for r in loop.sent}
    assert {"CommandInt", "StatusText", "Collision", "MissionSetCurrent"} <= kinds
    headings = [r for r in loop.sent if type(r).__name__ == "CommandInt" and r.command == C.MAV_CMD_GUIDED_CHANGE_HEADING]
    assert headings and all(r.param3 > 1.0 for r in headings)  # a real turn-rate, not ArduPlane's 0.05 floor


def test_clear_scenario_never_leaves_auto():
    scenario = load_scenario(CONFIGS / "paper_case1_crossing.toml")
    far = dataclasses.replace(scenario.intruders[0], east_m=5000.0, velocity_north_m_s=0.0, velocity_east_m_s=10.0)
    scenario = dataclasses.replace(scenario, intruders=(far,))
    loop = Loop(scenario, resolver="cone")
    loop.run(3.0)
    loop.start()
    assert loop.run(400.0, until=lambda lp: lp.reached())
    assert loop.mode_names() == ["AUTO"]
    assert loop.session.guidance.conflicts == 0


def test_pilot_mode_change_during_avoidance_stands_down():
    loop = Loop(load_scenario(CONFIGS / "paper_case1_crossing.toml"), resolver="cone")
    loop.run(3.0)
    loop.start()
    assert loop.run(200.0, until=lambda lp: lp.session.phase == Phase.AVOID and lp.vehicle.autopilot.mode_is("GUIDED"))
    loop.vehicle.handle(Inbound(255, 190, CommandLong(target_system=1, target_component=1, command=C.MAV_CMD_DO_SET_MODE, confirmation=0, param1=1, param2=ardupilot.PLANE_MODES["LOITER"])),
                        None, loop.t)
    loop.run(5.0)
    assert loop.session.phase == Phase.STOOD_DOWN
    n = len(loop.sent)
    loop.run(10.0)
    assert not [r for r in loop.sent[n:] if type(r).__name__ in ("CommandInt", "CommandLong")
                and r.command != C.MAV_CMD_SET_MESSAGE_INTERVAL]
    assert loop.vehicle.autopilot.mode_is("LOITER")
    assert any(type(r).__name__ == "StatusText" and "standing down" in r.text for r in loop.sent)


def test_copter_two_intruders_avoided_with_velocity_targets():
    loop = Loop(load_scenario(CONFIGS / "sim_copter_crossing.toml"), resolver="cone")
    loop.run(3.0)
    loop.start()
    assert loop.run(400.0, until=lambda lp: lp.reached())
    result = outcome(loop.scenario, loop.trace(), "cone")
    assert not result.los
    names = loop.mode_names()
    assert names[0] == "AUTO" and names[-1] == "AUTO"
    assert names.count("GUIDED") == loop.session.guidance.guided_entries


def test_plane_avoids_with_do_reposition_too():
    loop = Loop(load_scenario(CONFIGS / "paper_case1_crossing.toml"), resolver="cone")
    loop.session.guidance_config = dataclasses.replace(loop.session.guidance_config, plane_command="reposition")
    loop.run(3.0)
    loop.start()
    assert loop.run(400.0, until=lambda lp: lp.reached())
    assert not outcome(loop.scenario, loop.trace(), "cone").los
    assert loop.mode_names() == ["AUTO", "GUIDED", "AUTO"]
    assert any(type(r).__name__ == "CommandInt" and r.command == C.MAV_CMD_DO_REPOSITION for r in loop.sent)
    assert not any(type(r).__name__ == "CommandInt" and r.command == C.MAV_CMD_GUIDED_CHANGE_HEADING
                   for r in loop.sent)

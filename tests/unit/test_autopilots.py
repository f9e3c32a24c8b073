"""The model of the autopilot families (companion.protocol.autopilots): the one place that knows how
ArduPilot and PX4 differ."""

import pytest

from companion.protocol import ardupilot, px4
from companion.protocol import constants as C
from companion.protocol.autopilots import AUTOPILOTS, ROLES, ArduPilot, Px4, autopilot, family


def test_roles_are_each_autopilots_own_modes():
    copter, plane, px4_copter = autopilot("ardupilot", "copter"), autopilot("ardupilot", "plane"), autopilot("px4", "copter")
    assert {r: copter.role_label(r) for r in ROLES} == {
        "GUIDED": "GUIDED", "AUTO": "AUTO", "HOLD": "BRAKE", "LOITER": "LOITER", "AVOID": "AVOID_ADSB"}
    assert plane.modes["HOLD"] == ardupilot.PLANE_MODES["LOITER"] and plane.modes["GUIDED"] == 15
    assert {r: px4_copter.role_label(r) for r in ROLES} == {
        "GUIDED": "OFFBOARD", "AUTO": "MISSION", "HOLD": "HOLD", "LOITER": "HOLD", "AVOID": "AVOID"}
    assert px4_copter.modes["AVOID"] is None


@pytest.mark.parametrize("name", AUTOPILOTS)
@pytest.mark.parametrize("vehicle", ["copter", "plane"])
def test_mode_names_and_numbers_round_trip(name, vehicle):
    model = autopilot(name, vehicle)
    for role, number in model.modes.items():
        if number is not None:
            assert model.mode_number(model.mode_name(number)) == number, role
    assert model.mode_label(None) == "None" and model.mode_label(999) == "999"
    with pytest.raises(KeyError):
        model.mode_number("NO_SUCH_MODE")


def test_set_mode_carries_the_custom_mode_in_each_encoding():
    cmd = autopilot("ardupilot", "copter").set_mode_command(ardupilot.COPTER_MODES["GUIDED"], 1, 1)
    assert (cmd.command, cmd.param1, cmd.param2, cmd.param3) == (C.MAV_CMD_DO_SET_MODE, 1.0, 4.0, 0.0)
    assert (cmd.target_system, cmd.target_component) == (1, 1)
    mission = px4.custom_mode(px4.MAIN_MODE_AUTO, px4.SUB_MODE_AUTO_MISSION)
    cmd = autopilot("px4", "plane").set_mode_command(mission, 1, 1)
    assert (cmd.param2, cmd.param3) == (px4.MAIN_MODE_AUTO, px4.SUB_MODE_AUTO_MISSION)


def test_what_steers_and_how_the_mission_is_numbered():
    assert autopilot("ardupilot", "copter").velocity_steers and not autopilot("ardupilot", "plane").velocity_steers
    assert autopilot("px4", "plane").velocity_steers  # offboard: a velocity is a course for a plane too
    assert ArduPilot.first_item_seq == 1 and autopilot("ardupilot", "plane").home_is_item_0
    assert Px4.first_item_seq == 0 and not autopilot("px4", "copter").home_is_item_0
    assert Px4.setpoint_loss_failsafe and not ArduPilot.setpoint_loss_failsafe
    assert Px4.through_mavsdk and not ArduPilot.through_mavsdk


def test_integer_parameters_travel_cast_or_bytewise():
    ap, p4 = autopilot("ardupilot", "copter"), autopilot("px4", "copter")
    assert ap.encode_param(2, integer=True) == (2.0, C.MAV_PARAM_TYPE_REAL32)
    value, kind = p4.encode_param(2, integer=True)
    assert kind == C.MAV_PARAM_TYPE_INT32 and value != 2.0 and p4.decode_param(value, kind) == 2
    assert p4.decode_param(1.5, C.MAV_PARAM_TYPE_REAL32) == 1.5
    assert ap.decode_param(3.0, C.MAV_PARAM_TYPE_INT32) == 3.0


def test_onboard_avoidance_that_takes_the_vehicle():
    ap = autopilot("ardupilot", "copter")
    assert ap.checked_params == ("AVD_ENABLE", "AVD_F_ACTION", "AVD_F_RCVRY", "ADSB_TYPE", "ADSB_LIST_RADIUS",
                                 "ADSB_ICAO_ID")
    assert ap.onboard_avoidance({"AVD_ENABLE": 1, "AVD_F_ACTION": 1}, set()) is None  # report only
    assert ap.onboard_avoidance({"AVD_ENABLE": 1, "AVD_F_ACTION": 4}, {"AVD_F_RCVRY"}) is None  # wait for RCVRY
    found = ap.onboard_avoidance({"AVD_ENABLE": 1, "AVD_F_ACTION": 4, "AVD_F_RCVRY": 1}, set())
    assert "AVD_F_RCVRY=1" in found.text and found.fix == "set AVD_F_ACTION <= 1" and len(found.short) <= 50
    assert found.fields == {"enable": 1, "action": 4, "recovery": 1}
    p4 = autopilot("px4", "copter")
    assert p4.checked_params == ("NAV_TRAFF_AVOID",)
    assert p4.onboard_avoidance({"NAV_TRAFF_AVOID": 1}, set()) is None
    assert p4.onboard_avoidance({"NAV_TRAFF_AVOID": 2}, set()).fields == {"action": 2}
    assert len(p4.onboard_avoidance({"NAV_TRAFF_AVOID": 4}, set()).short) <= 50


def test_unknown_names_are_named():
    with pytest.raises(ValueError, match="autopilot: 'inav'"):
        family("inav")
    with pytest.raises(ValueError, match="vehicle: 'rover'"):
        autopilot("px4", "rover")

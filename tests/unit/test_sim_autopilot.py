"""The simulated autopilot's modes, stepped directly (no MAVLink)."""

import math

import pytest

from companion.core.vehicle import CopterModel, PlaneModel, VehicleState, level_flight_state
from companion.protocol import constants as C
from sim_bridge.autopilot import Autopilot, Limits, Mode, NavItem

PLANE_LIMITS = Limits(20.0, 90.0, 80.0, 100.0, 50.0, 14.0, 20.0)
COPTER_LIMITS = Limits(8.0, 2.0, 0.0, 15.0, 10.0, 0.1, 10.0)


def plane(state=None, **kw):
    model = PlaneModel(20.0, math.radians(15.0), 4.0)
    return Autopilot("plane", model, state or level_flight_state(0, 0, 100, 0.0, 20.0), (0, 0, 0), PLANE_LIMITS, 2.0,
                     **kw)


def copter(state=None, **kw):
    model = CopterModel(10.0, 3.0, 3.0)
    return Autopilot("copter", model, state or level_flight_state(0, 0, 30, 0.0, 0.0), (0, 0, 0), COPTER_LIMITS,
                     3.0, **kw)


def run(ap, seconds, dt=0.1):
    for _ in range(int(round(seconds / dt))):
        ap.step(dt)


def wp(seq, n, e, alt, command=C.MAV_CMD_NAV_WAYPOINT):
    return NavItem(seq, command, n, e, alt)


def test_plane_flies_its_mission_in_order_and_then_returns_home():
    ap = plane()
    ap.set_mission([wp(0, 0, 0, 0), wp(1, 2000, 0, 100), wp(2, 2000, 1500, 150)])
    run(ap, 400)
    assert [seq for kind, seq in ap.events if kind == "reached"] == [1, 2]
    assert ap.mission_complete and ap.mode is Mode.RTL
    radii = []
    for _ in range(100):
        run(ap, 1.0)
        radii.append(math.hypot(ap.state.north_m, ap.state.east_m))
    assert max(radii) < 200 and ap.state.alt_m == pytest.approx(PLANE_LIMITS.rtl_alt_m, abs=0.5)


def test_plane_loiter_circles_where_it_was_entered():
    ap = plane()
    ap.set_mode(Mode.LOITER)
    run(ap, 200)
    radius = 1.3 * 20.0 / math.radians(15.0)  # the loiter radius is at least 1.3 turn radii
    distances = []
    for _ in range(60):
        run(ap, 1.0)
        distances.append(math.hypot(ap.state.north_m, ap.state.east_m))
    assert min(distances) > 0.8 * radius and max(distances) < 1.2 * radius


def test_plane_takeoff_climbs_out_then_loiters():
    ap = plane(VehicleState(0, 0, 0, 0, 0, 0, 0.5), armed=True, landed=True)
    assert ap.takeoff(40.0)
    assert ap.mode is Mode.TAKEOFF
    run(ap, 30)
    assert ap.state.alt_m > 39 and ap.mode is Mode.LOITER


def test_disarmed_vehicle_does_not_move():
    ap = copter(VehicleState(5, 5, 0, 0, 0, 0, 0), armed=False, landed=True)
    ap.set_mission([wp(0, 0, 0, 0), wp(1, 100, 0, 20)])
    run(ap, 10)
    assert (ap.state.north_m, ap.state.east_m, ap.state.alt_m) == (5, 5, 0)


def test_copter_land_mode_descends_and_disarms():
    ap = copter()
    ap.set_mode(Mode.LAND)
    run(ap, 60)
    assert ap.landed and not ap.armed and ap.state.alt_m == 0.0


def test_copter_auto_takeoff_item_from_the_ground():
    ap = copter(VehicleState(0, 0, 0, 0, 0, 0, 0), armed=True, landed=True)
    ap.set_mission([wp(0, 0, 0, 0), NavItem(1, C.MAV_CMD_NAV_TAKEOFF, 0, 0, 20, False), wp(2, 50, 0, 20)])
    assert ap.start_mission()
    run(ap, 40)
    assert [seq for _, seq in ap.events] == [1, 2]
    assert (ap.state.north_m, ap.state.alt_m) == pytest.approx((50, 20), abs=0.5)


def test_do_change_speed_in_a_mission_sets_the_cruise_speed():
    ap = copter()
    ap.set_mission([wp(0, 0, 0, 0), NavItem(1, C.MAV_CMD_DO_CHANGE_SPEED, has_position=False, param2=4.0),
                    wp(2, 400, 0, 30)])
    run(ap, 20)
    assert ap.state.ground_speed_m_s == pytest.approx(4.0)


def test_set_mode_rejects_what_is_not_a_mode_or_not_flown_by_the_vehicle():
    ap = copter()
    assert not ap.set_mode(8) and not ap.set_mode("AUTO")
    assert not ap.set_mode(Mode.TAKEOFF)  # a copter takes off in GUIDED
    assert ap.set_mode(Mode.BRAKE) and ap.mode is Mode.BRAKE


def test_a_mode_the_autopilot_enters_by_itself_drops_the_flavours_variant():
    ap = plane()
    ap.set_mission([wp(0, 0, 0, 0), wp(1, 1000, 0, 100)])
    assert ap.set_mode(Mode.MISSION, variant="mine") and ap.mode_variant == "mine"
    run(ap, 80)
    assert ap.mode is Mode.RTL and ap.mode_variant is None


def test_copter_brake_holds_where_braking_ends():
    ap = copter(level_flight_state(0, 0, 30, 0.0, 8.0))
    assert ap.set_mode(Mode.BRAKE)
    run(ap, 20)
    assert ap.state.ground_speed_m_s < 0.05 and ap.state.north_m > 1.0


def test_loiter_turns_item_completes():
    ap = plane()
    ap.set_mission([wp(0, 0, 0, 0), NavItem(1, C.MAV_CMD_NAV_LOITER_TURNS, 500, 0, 100, True, 1.0, 0, 100.0),
                    wp(2, 3000, 0, 100)])
    run(ap, 120)
    assert (1 in [seq for _, seq in ap.events])


def test_plane_switches_to_rtl_at_the_end_of_its_mission():
    ap = plane()
    ap.set_mission([wp(0, 0, 0, 0), wp(1, 1000, 0, 100)])
    run(ap, 80)
    assert ap.mission_complete and ap.mode is Mode.RTL
    assert ("text", "Mission complete, changing mode to RTL") in ap.events
    ap.set_mode(Mode.MISSION)  # a finished mission starts again
    assert ap.current_seq == 1 and not ap.mission_complete


def test_copter_holds_at_a_waypoint_for_its_hold_time():
    ap = copter()
    ap.set_mission([wp(0, 0, 0, 0), NavItem(1, C.MAV_CMD_NAV_WAYPOINT, 20, 0, 30, True, 5.0), wp(2, 40, 0, 30)])
    at_wp1 = 0.0
    for _ in range(300):
        ap.step(0.1)
        if abs(ap.state.north_m - 20) < 2.0:
            at_wp1 += 0.1
    assert 5.0 <= at_wp1 < 7.0
    assert [seq for kind, seq in ap.events if kind == "reached"] == [1, 2]


def test_do_jump_repeats_a_leg():
    ap = copter()
    jump = NavItem(3, C.MAV_CMD_DO_JUMP, has_position=False, param1=1, param2=2)
    ap.set_mission([wp(0, 0, 0, 0), wp(1, 30, 0, 30), wp(2, 0, 0, 30), jump, wp(4, 0, 30, 30)])
    run(ap, 150)
    reached = [seq for kind, seq in ap.events if kind == "reached"]
    assert reached == [1, 2, 1, 2, 1, 2, 3, 4]
    assert ap.mission_complete


@pytest.mark.parametrize("jump_to", [1, 2])
def test_a_jump_loop_without_nav_items_ends_the_mission(jump_to):
    ap = copter()
    ap.set_mission([wp(0, 0, 0, 0), NavItem(1, C.MAV_CMD_DO_JUMP, has_position=False, param1=jump_to, param2=-1),
                    NavItem(2, C.MAV_CMD_DO_JUMP, has_position=False, param1=1, param2=-1)])
    run(ap, 2)
    assert ap.mission_complete

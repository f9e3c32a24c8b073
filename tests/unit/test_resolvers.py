"""Resolvers on hand-made geometries: the paper's rules, the default's promises, and the batch contract."""

import dataclasses
import math

import numpy as np
import pytest

from companion.core import detection
from companion.core.resolvers import (
    ConeResolver,
    NoneResolver,
    OwnshipKinematics,
    PaperResolver,
    ResolverParams,
    RouteTarget,
    Traffic,
    agreed_vertical_senses,
    make_resolver,
)
from companion.core.resolvers.cone import ConeState
from companion.core.resolvers.paper import PaperResolver as Paper


def own_at(north=0.0, east=0.0, heading=0.0, speed=20.0, turn_deg=15.0):
    return OwnshipKinematics(np.array([north, east]), 100.0, speed * np.array([math.cos(heading), math.sin(heading)]),
                             0.0, heading, speed, math.radians(turn_deg))


def traffic(*intruders):
    """Intruders as (north, east, v_north, v_east)."""
    a = np.array(intruders, dtype=float).reshape(-1, 4)
    return Traffic(a[:, :2], np.full(len(a), 100.0), a[:, 2:], np.zeros(len(a)))


NORTH = RouteTarget(0.0, np.array([3000.0, 0.0]))


def test_no_traffic_flies_the_route():
    for name in ("cone", "paper", "none"):
        r = make_resolver(name, ResolverParams())
        d, _ = r.decide(own_at(), Traffic(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(0)), NORTH)
        assert d.heading_rad == 0.0 and not d.avoiding


def test_unknown_resolver_and_unknown_keywords_rejected():
    with pytest.raises(ValueError, match="unknown resolver 'magic'"):
        make_resolver("magic", ResolverParams())
    with pytest.raises(TypeError):
        ConeResolver(ResolverParams(), colour="red")


# --- paper -------------------------------------------------------------------------

def test_paper_picks_the_contact_point_moving_away_from_the_intruder():
    # Fig. 3: an intruder ahead flying west across our path. Eqs. 6-8 take the contact point whose
    # direction has the most negative projection on V_I (west): the one to the east, on our right.
    r = PaperResolver(ResolverParams(unsafe_check=False))
    d, _ = r.decide(own_at(), traffic((800.0, 100.0, 0.0, -15.0)), NORTH)
    assert d.avoiding and d.aim_ne_m is not None
    assert d.heading_rad > 0  # turns right, towards the east contact point
    # Mirror: intruder flying east, the west contact point wins.
    d, _ = r.decide(own_at(), traffic((800.0, -100.0, 0.0, 15.0)), NORTH)
    assert d.heading_rad < 0


def test_paper_active_only_inside_detection_range_and_vertically_close():
    r = PaperResolver(ResolverParams(unsafe_check=False, detection_range_m=1000.0))
    far = traffic((1500.0, 0.0, -10.0, 0.0))
    assert not r.decide(own_at(), far, NORTH)[0].avoiding
    near = traffic((900.0, 0.0, -10.0, 0.0))
    assert r.decide(own_at(), near, NORTH)[0].avoiding
    high = Traffic(near.position_ne_m, np.array([250.0]), near.velocity_ne_m_s, np.zeros(1))
    assert not r.decide(own_at(), high, NORTH)[0].avoiding


def test_paper_takes_the_nearest_intruder():
    r = PaperResolver(ResolverParams(unsafe_check=False))
    d, _ = r.decide(own_at(), traffic((1500.0, 0.0, -10.0, 0.0), (700.0, 50.0, 0.0, -10.0)), NORTH)
    assert d.threat_index == 1


def test_unsafe_check_lets_a_clear_path_be_flown():
    # Fig. 7: intruder close, off to the left, flying away: the path north is not blocked.
    with_check = PaperResolver(ResolverParams(unsafe_check=True))
    without = PaperResolver(ResolverParams(unsafe_check=False))
    t = traffic((300.0, -350.0, 0.0, -10.0))
    assert not with_check.decide(own_at(), t, NORTH)[0].avoiding
    assert without.decide(own_at(), t, NORTH)[0].avoiding


@pytest.mark.parametrize("los_deg", [179.0, -179.0, 180.0, 90.0, 0.0, -45.0])
def test_unsafe_check_wraps_around_180_degrees(los_deg):
    # The intruder sits on the line to the waypoint, whatever the bearing: the path is blocked,
    # also where the bearings straddle +-180 deg and a plain min/max test would say it is free.
    los = math.radians(los_deg)
    direction = np.array([math.cos(los), math.sin(los)])
    from companion.core.geometry import ellipse_zones
    zones = ellipse_zones((800.0 * direction)[None], np.array([[5.0, 5.0]]), 120.0, 60.0, 20.0)
    assert Paper._path_blocked(zones, np.zeros((1, 2)), np.array([los]))[0]
    assert not Paper._path_blocked(zones, np.zeros((1, 2)), np.array([los + math.radians(40)]))[0]


# --- cone --------------------------------------------------------------------------

def test_cone_turns_right_head_on_and_clears_the_zone():
    r = ConeResolver(ResolverParams())
    d, state = r.decide(own_at(), traffic((1500.0, 0.0, -20.0, 0.0)), NORTH)
    assert d.avoiding and d.heading_rad > 0 and state.side[0] == 1
    # The commanded heading is free of the zone for the whole lookahead.
    entry = _entry_times(r, own_at(), d.heading_rad, (1500.0, 0.0, -20.0, 0.0))
    assert entry.min() >= r.params.lookahead_s


def _batch_own(own):
    return OwnshipKinematics.one(*(getattr(own, f) for f in OwnshipKinematics.__dataclass_fields__))


def _batch_traffic(*intruders):
    t = traffic(*intruders)
    return Traffic.one(t.position_ne_m, t.alt_m, t.velocity_ne_m_s, t.climb_m_s, np.ones(len(t.alt_m), bool))


def _entry_times(r, own, heading, *intruders):
    """(1, N, 1) entry times of one ownship turning onto ``heading``, as ``r`` tests it (zones not inflated)."""
    zones = detection.intruder_zones(_batch_traffic(*intruders), r.params)
    return detection.entry_times(_batch_own(own), zones, np.array([[heading]]), r.options["arc_pieces"])


def test_cone_leaves_a_route_alone_when_the_intruder_passes_clear():
    r = ConeResolver(ResolverParams())
    d, _ = r.decide(own_at(), traffic((1000.0, 900.0, 0.0, 10.0)), NORTH)  # ahead-right, flying away east
    assert not d.avoiding and d.heading_rad == 0.0


@pytest.mark.parametrize("turn_deg_s, avoids", [(-10.0, True), (10.0, False), (0.0, False), (-2.0, False)])
def test_cone_with_orbit_zones_keeps_clear_of_the_circle_a_turning_intruder_flies(turn_deg_s, avoids):
    """An intruder 350 m right of the route flies north ahead of us: its zone along its course is clear.
    Turning left at 10 deg/s it flies a 172 m circle centred 178 m right of the route: widened by the
    zone (140 m) the circle blocks the route. Turning right (the circle further away), slowly or not
    at all, it does not; with orbit zones turned off the turn is not weighed."""
    intruder = traffic((800.0, 350.0, 30.0, 0.0))
    turning = dataclasses.replace(intruder, turn_rate_rad_s=np.array([math.radians(turn_deg_s)]))
    orbiting = ConeResolver(ResolverParams())  # the defaults: 4 deg/s, 250 m
    d, _ = orbiting.decide(own_at(), turning, NORTH)
    assert d.avoiding == avoids
    assert not ConeResolver(ResolverParams(), orbit_min_turn_deg_s=0.0).decide(own_at(), turning, NORTH)[0].avoiding
    assert not orbiting.decide(own_at(), intruder, NORTH)[0].avoiding  # no turn rate known: straight


@pytest.mark.parametrize("turn_deg_s, avoids", [(-3.0, True), (3.0, False), (0.0, False)])
def test_cone_with_turn_prediction_sees_where_a_turning_intruder_is_going(turn_deg_s, avoids):
    """An intruder 1200 m right of the route flies north beside us at 50 m/s: straight on it stays clear.
    Turning left at 3 deg/s (a 955 m circle) it comes round across the route ahead of us: with the
    turn predicted (pieces of its turn, each while it flies it) the route is blocked; turning the
    other way, or not at all, it is not; without turn prediction (the default) it is not weighed."""
    intruder = traffic((-255.0, 1200.0, 50.0, 0.0))
    turning = dataclasses.replace(intruder, turn_rate_rad_s=np.array([math.radians(turn_deg_s)]))
    predicting = ConeResolver(ResolverParams(), turn_min_deg_s=1.0)
    assert predicting.decide(own_at(), turning, NORTH)[0].avoiding == avoids
    assert not ConeResolver(ResolverParams()).decide(own_at(), turning, NORTH)[0].avoiding


def _at_route_alt(own, route_alt_m=100.0):
    return dataclasses.replace(own, route_alt_m=np.array(route_alt_m))


@pytest.mark.parametrize("intruder_alt_m, route_alt_m, expected_alt_m", [
    (100.0, 100.0, 30.0),  # level: up is capped at the 120 m ceiling (20 m), down reaches the floor (70 m)
    (90.0, 100.0, 120.0),  # below us: up (never through its altitude), to the ceiling
    (40.0, 100.0, 120.0),  # far below: up, 80 m from it at the ceiling
    (130.0, 100.0, 30.0),  # above us: down to the floor
    (100.0, 160.0, 160.0),  # below a route above the ceiling: that is not climbed from, and down is through it
])
def test_cone_vertical_resolution_goes_away_from_a_late_intruder_within_floor_and_ceiling(
        intruder_alt_m, route_alt_m, expected_alt_m):
    """A head-on 400 m ahead (the route enters its zone in ~6 s: too late for turning alone): away from it
    vertically, to vertical_separation + 20 m from it, the side that separates more within 30-120 m."""
    own = _at_route_alt(dataclasses.replace(own_at(), alt_m=np.array(route_alt_m)), route_alt_m)
    intruder = dataclasses.replace(traffic((400.0, 0.0, -30.0, 0.0)), alt_m=np.array([intruder_alt_m]))
    r = ConeResolver(ResolverParams(), vertical=True, vertical_within_s=20.0)
    d, state = r.decide(own, intruder, NORTH)
    assert d.avoiding
    if expected_alt_m == route_alt_m:
        assert d.alt_m is None  # no vertical resolution
        return
    assert d.alt_m == pytest.approx(expected_alt_m)
    # Kept for the conflict, though the intruder climbs.
    climbing = dataclasses.replace(intruder, alt_m=np.array([intruder_alt_m + 10.0]))
    d2, _ = r.decide(own, climbing, NORTH, state)
    assert d2.avoiding and d2.alt_m == d.alt_m


def test_agreed_vertical_senses_lower_address_descends_against_uavs_only():
    senses = agreed_vertical_senses(0xABC123, np.array([0xABC000, 0xABC999, 0xABC000, -1, 0xABC123]),
                                    np.array([True, True, False, True, True]))
    # a lower UAV: we climb; a higher one: we descend; manned, unknown, or our own address: nothing agreed
    assert senses.tolist() == [1, -1, 0, 0, 0]
    assert agreed_vertical_senses(None, np.array([0xABC000]), np.array([True])).tolist() == [0]
    # two aircraft each taking the other's address get opposite senses
    assert agreed_vertical_senses(0xABC000, 0xABC123, True) == -agreed_vertical_senses(0xABC123, 0xABC000, True)


@pytest.mark.parametrize("route_alt_m, intruder_alt_m, sense, expected_alt_m", [
    (100.0, 100.0, 0, 30.0),  # not agreed: level, down to the floor separates more (as above)
    (100.0, 100.0, -1, 30.0),  # agreed down
    (100.0, 100.0, 1, 120.0),  # agreed up: to the ceiling, though down separates more
    (120.0, 120.0, 1, None),  # agreed up at the ceiling: none (the other descends); not down with it
    (120.0, 120.0, -1, 30.0),
    (100.0, 97.0, -1, 30.0),  # within 5 m: level, agreed down through its altitude
    (100.0, 120.0, 1, 30.0),  # above us by 20 m: not level, away from it whatever was agreed
])
def test_cone_vertical_resolution_takes_the_agreed_sense_when_level_with_another_uav(
        route_alt_m, intruder_alt_m, sense, expected_alt_m):
    own = _at_route_alt(dataclasses.replace(own_at(), alt_m=np.array(route_alt_m)), route_alt_m)
    intruder = dataclasses.replace(traffic((400.0, 0.0, -30.0, 0.0)), alt_m=np.array([intruder_alt_m]),
                                   vertical_sense=np.array([sense]))
    d, _ = ConeResolver(ResolverParams(), vertical=True, vertical_within_s=20.0).decide(own, intruder, NORTH)
    assert d.avoiding
    assert d.alt_m == (None if expected_alt_m is None else pytest.approx(expected_alt_m))


@pytest.mark.parametrize("route_alt_m, held_alt_m, intruder_alt_m, climb_m_s, sense, expected_alt_m", [
    (100.0, 30.0, 98.0, -3.0, 1, 120.0),  # going down with it, agreed up: reversed, up
    (100.0, 30.0, 98.0, -3.0, -1, 30.0),  # going down with it, agreed down: kept (it is the other's to reverse)
    (100.0, 30.0, 98.0, -1.0, 1, 30.0),  # it descends slower than 1.5 m/s: kept
    (100.0, 30.0, 150.0, -3.0, 1, 30.0),  # it descends from 50 m above us, behind us in our sense: kept
    (100.0, 30.0, 98.0, -3.0, 0, 30.0),  # nothing agreed (manned traffic): kept
    (120.0, 30.0, 118.0, -3.0, 1, 120.0),  # at the ceiling, agreed up: back to the route's altitude, held
])
def test_cone_vertical_resolution_reverses_once_when_another_uav_goes_the_same_way_against_the_agreed_sense(
        route_alt_m, held_alt_m, intruder_alt_m, climb_m_s, sense, expected_alt_m):
    own = _at_route_alt(dataclasses.replace(own_at(), alt_m=np.array(route_alt_m)), route_alt_m)
    intruder = dataclasses.replace(traffic((400.0, 0.0, -30.0, 0.0)), alt_m=np.array([intruder_alt_m]),
                                   climb_m_s=np.array([climb_m_s]), vertical_sense=np.array([sense]))
    held = ConeState(np.array([True]), np.array([1]), np.array([0.0]), np.array([held_alt_m]))
    r = ConeResolver(ResolverParams(), vertical=True, vertical_within_s=20.0)
    d, state = r.decide(own, intruder, NORTH, held)
    assert d.avoiding and d.alt_m == pytest.approx(expected_alt_m)
    if expected_alt_m != held_alt_m:  # once: the reversed target is kept, whatever it does next
        climbing = dataclasses.replace(intruder, climb_m_s=np.array([3.0]))
        assert r.decide(own, climbing, NORTH, state)[0].alt_m == pytest.approx(expected_alt_m)


def test_cone_boxed_in_from_inside_a_zone_takes_the_way_out_not_the_first_heading_of_the_fan():
    """Inside a zone (report noise or the zone's inflation put the ownship there), every heading may enter
    at once: the latest first entry then says nothing, and the fan's first column was taken (a half turn).
    The way out is taken instead: of the headings that leave every zone the ownship is inside, the one that
    enters the others latest, then the one that leaves fastest."""
    r = ConeResolver(ResolverParams())
    own = OwnshipKinematics.one(np.zeros(2), 120.0, np.array([20.0, 0.0]), 0.0, 0.0, 20.0, math.radians(15.0))
    # 60 m west of an intruder flying north at 5 m/s: inside its zone (a = 140 m along, b = 80 m across)
    intruders = Traffic.one(np.array([[0.0, 60.0], [0.0, -900.0]]), np.array([120.0, 120.0]),
                            np.array([[5.0, 0.0], [0.0, 0.0]]), np.zeros(2), np.ones(2, bool))
    params = ResolverParams()
    zones = detection.intruder_zones(intruders, params)
    headings = np.radians([[0.0, 90.0, 180.0, 225.0, 270.0, 315.0]])  # N, E, S, SW, W, NW
    threat = np.array([[True, True]])
    entry = np.zeros((1, 2, 6))
    entry[0, 1] = [np.inf, np.inf, np.inf, 30.0, 20.0, 40.0]  # the other zone, 900 m west: met going west
    k = r._escape(own, zones, threat, headings, entry, entry.min(axis=1), params)
    # N and S (along it: not out) and E (deeper) stay inside; of SW, W and NW, NW meets the other zone latest
    assert k.tolist() == [5]
    entry[0, 1] = np.inf  # nothing else about: W, straight out, leaves fastest
    assert r._escape(own, zones, threat, headings, entry, entry.min(axis=1), params).tolist() == [4]
    # not inside any zone: the latest first entry, as before
    far = detection.intruder_zones(dataclasses.replace(intruders, position_ne_m=np.array([[[0.0, 600.0],
                                                                                             [0.0, -900.0]]])), params)
    entry[0, 0] = [5.0, 9.0, 1.0, 2.0, 3.0, 4.0]
    assert r._escape(own, far, threat, headings, entry, entry.min(axis=1), params).tolist() == [1]


def test_cone_vertical_resolution_is_for_late_conflicts_only_and_not_without_it():
    own = _at_route_alt(own_at())
    far = traffic((1900.0, 0.0, -30.0, 0.0))  # head-on 1.9 km out: the route enters its zone in ~35 s
    d, _ = ConeResolver(ResolverParams(), vertical=True, vertical_within_s=20.0).decide(own, far, NORTH)
    assert d.avoiding and d.alt_m is None
    late = traffic((400.0, 0.0, -30.0, 0.0))
    assert ConeResolver(ResolverParams(), vertical=False).decide(own, late, NORTH)[0].alt_m is None  # vertical off
    assert ConeResolver(ResolverParams(), vertical=True).decide(own_at(), late, NORTH)[0].alt_m is None  # no route alt


def test_cone_vertical_resolution_comes_when_a_conflict_seen_early_leaves_no_heading_free():
    # Zones of 320 m. A conflict seen 1.95 km out has no vertical resolution; 500 m out, the same conflict boxed in
    # (a faster intruder's zone reached on every heading within the look-ahead) gets one, and keeps it.
    own = _at_route_alt(own_at())
    r = ConeResolver(ResolverParams(r1_m=300.0, r2_m=300.0), vertical=True, vertical_within_s=20.0)
    d, state = r.decide(own, traffic((1950.0, 0.0, -30.0, 0.0)), NORTH)
    assert d.avoiding and d.alt_m is None
    late = traffic((500.0, 0.0, -30.0, 0.0))
    d2, state2 = r.decide(own, late, NORTH, state)
    assert d2.avoiding and d2.alt_m == pytest.approx(30.0)  # level with it: down to the floor
    d3, _ = r.decide(own, dataclasses.replace(late, alt_m=np.array([60.0])), NORTH, state2)
    assert d3.alt_m == d2.alt_m
    # Not boxed in (zones of 140 m, a heading free): the conflict seen early keeps to headings.
    small = ConeResolver(ResolverParams(), vertical=True, vertical_within_s=20.0)
    _, early = small.decide(own, traffic((1900.0, 0.0, -30.0, 0.0)), NORTH)
    assert small.decide(own, traffic((400.0, 0.0, -30.0, 0.0)), NORTH, early)[0].alt_m is None


def test_cone_ignores_vertically_separated_traffic():
    r = ConeResolver(ResolverParams())
    t = traffic((1500.0, 0.0, -20.0, 0.0))
    high = Traffic(t.position_ne_m, np.array([300.0]), t.velocity_ne_m_s, np.zeros(1))
    assert not r.decide(own_at(), high, NORTH)[0].avoiding
    descending = Traffic(t.position_ne_m, np.array([300.0]), t.velocity_ne_m_s, np.array([-5.0]))
    assert r.decide(own_at(), descending, NORTH)[0].avoiding


def test_cone_resolves_two_intruders_at_once():
    r = ConeResolver(ResolverParams())
    # One head-on, one coming from the right: the heading must be free of both.
    t = traffic((1500.0, 0.0, -20.0, 0.0), (800.0, 900.0, 0.0, -15.0))
    d, _ = r.decide(own_at(), t, NORTH)
    assert d.avoiding
    entry = _entry_times(r, own_at(), d.heading_rad, (1500.0, 0.0, -20.0, 0.0), (800.0, 900.0, 0.0, -15.0))
    assert entry.min() >= r.params.lookahead_s


def test_cone_keeps_its_side():
    r = ConeResolver(ResolverParams())
    # Chosen side is kept even when the other side would become slightly cheaper.
    d, state = r.decide(own_at(), traffic((1500.0, 0.0, -20.0, 0.0)), NORTH)
    side = state.side[0]
    d2, state2 = r.decide(own_at(), traffic((1500.0, 30.0, -20.0, 0.0)), NORTH, state)
    assert state2.side[0] == side and np.sign(d2.heading_rad) == side


def test_decide_is_deterministic_and_batch_equals_single():
    rng = np.random.default_rng(3)
    r = ConeResolver(ResolverParams())
    rows = []
    for _ in range(6):
        own = own_at(*rng.uniform(-100, 100, 2), heading=rng.uniform(-3, 3))
        t = traffic(*[(*rng.uniform(-1500, 1500, 2), *rng.uniform(-20, 20, 2)) for _ in range(3)])
        route = RouteTarget(float(rng.uniform(-3, 3)), np.array([3000.0, 0.0]))
        rows.append((own, t, route))
    singles = [r.decide(*row)[0] for row in rows]
    assert singles == [r.decide(*row)[0] for row in rows]
    fields = list(OwnshipKinematics.__dataclass_fields__)
    own_b = OwnshipKinematics(*(None if getattr(rows[0][0], f) is None else
                                np.stack([np.asarray(getattr(o, f)) for o, _, _ in rows]) for f in fields))
    traffic_b = Traffic(np.stack([t.position_ne_m for _, t, _ in rows]), np.stack([t.alt_m for _, t, _ in rows]),
                        np.stack([t.velocity_ne_m_s for _, t, _ in rows]), np.stack([t.climb_m_s for _, t, _ in rows]),
                        np.ones((len(rows), 3), bool))
    route_b = RouteTarget(np.array([q.desired_heading_rad for _, _, q in rows]),
                          np.stack([q.waypoint_ne_m for _, _, q in rows]))
    batch, _ = r.decide_batch(own_b, traffic_b, route_b, r.initial_state(len(rows)))
    for i, single in enumerate(singles):
        assert batch.heading_rad[i] == pytest.approx(single.heading_rad)
        assert bool(batch.avoiding[i]) == single.avoiding


@pytest.mark.parametrize("name", ["cone", "paper", "none"])
def test_without_margin_keeps_the_class_the_settings_and_the_design_constants(name):
    params = ResolverParams(r1_m=150.0, margin_m=35.0, lookahead_s=60.0, unsafe_check=False)
    options = {"heading_step_deg": 10.0, "exit_inflation": 0.2, "arc_pieces": 2} if name == "cone" else {}
    r = make_resolver(name, params, **options)
    tight = r.without_margin()
    assert type(tight) is type(r) and tight is not r
    assert tight.params == dataclasses.replace(params, margin_m=0.0)
    assert tight.options == r.options and r.params.margin_m == 35.0  # the original is untouched
    # It decides as the same resolver built afresh with no margin would.
    fresh = make_resolver(name, dataclasses.replace(params, margin_m=0.0), **options)
    t = traffic((1500.0, 0.0, -20.0, 0.0), (800.0, 900.0, 0.0, -15.0))
    assert tight.decide(own_at(), t, NORTH)[0] == fresh.decide(own_at(), t, NORTH)[0]


def test_without_margin_of_cone_flies_the_smaller_zones():
    # An intruder passing 150 m abeam: inside the margin of a 60 + 100 m zone, clear of the bare 60 m one.
    r = ConeResolver(ResolverParams(margin_m=100.0), heading_step_deg=3.0)
    t = traffic((1500.0, 150.0, -20.0, 0.0))
    assert r.decide(own_at(), t, NORTH)[0].avoiding
    tight = r.without_margin()
    assert not tight.decide(own_at(), t, NORTH)[0].avoiding
    assert tight.options["heading_step_deg"] == 3.0


def test_none_resolver_ignores_everything():
    d, _ = NoneResolver().decide(own_at(), traffic((100.0, 0.0, -20.0, 0.0)), NORTH)
    assert d.heading_rad == 0.0 and not d.avoiding


def test_cone_zones_hold_only_while_a_climbing_intruder_is_within_their_height():
    # Head-on, 2000 m out, closing at 50 m/s: the meeting is 40 s away.
    def head_on(alt_m, climb_m_s):
        return Traffic(np.array([[2000.0, 0.0]]), np.array([alt_m]), np.array([[-30.0, 0.0]]), np.array([climb_m_s]))

    cone = make_resolver("cone", ResolverParams())
    # 400 m below, climbing at 5 m/s: 200 m below at the meeting, through our level only 40 s after it.
    late, _ = cone.decide(own_at(), head_on(-300.0, 5.0), NORTH)
    assert not late.avoiding
    # 300 m below, climbing at 7.5 m/s: level with us at the meeting.
    meets, _ = cone.decide(own_at(), head_on(-200.0, 7.5), NORTH)
    assert meets.avoiding and meets.heading_rad != 0.0
    # Level, 110 m below: within the zones' height (vertical separation and margin), not a loss of separation.
    assert cone.decide(own_at(), head_on(-10.0, 0.0), NORTH)[0].avoiding
    assert not cone.decide(own_at(), head_on(-30.0, 0.0), NORTH)[0].avoiding
    # The paper's 2D zones gate on the current altitude alone.
    assert not make_resolver("paper", ResolverParams()).decide(own_at(), head_on(-200.0, 7.5), NORTH)[0].avoiding


def test_cone_ellipsoid_zones_are_smaller_off_the_intruders_level():
    # r3_m gives the paper's ellipsoid. A head-on 80 m below passing 75 m abeam is inside the cylinder's
    # zone (r2 + margin = 80 m across) but outside the ellipsoid of r3 = 150 m, whose cross-section
    # 80 m off its centre is 0.85 of it (68 m across); 60 m abeam is inside both.
    def abeam(east_m):
        return Traffic(np.array([[1900.0, east_m]]), np.array([20.0]), np.array([[-30.0, 0.0]]), np.zeros(1))

    # Zones of a fixed size: the shapes alone compared.
    cylinder = make_resolver("cone", ResolverParams(), growth_of_speed=0.0)
    ellipsoid = make_resolver("cone", ResolverParams(r3_m=150.0), growth_of_speed=0.0)
    assert cylinder.decide(own_at(), abeam(75.0), NORTH)[0].avoiding
    assert not ellipsoid.decide(own_at(), abeam(75.0), NORTH)[0].avoiding
    assert ellipsoid.decide(own_at(), abeam(60.0), NORTH)[0].avoiding


def test_whole_numbers_are_taken_as_metres_and_seconds_too():
    # The compiled loops take float64 only; integer arrays (a hand-written script's) are converted, not refused.
    as_ints = OwnshipKinematics(np.zeros(2, int), 100, np.array([20, 0]), 0, 0, 20, math.radians(15.0))
    intruder = Traffic(np.array([[1200, 0]]), np.array([100]), np.array([[-20, 0]]), np.array([0]))
    for name in ("cone", "paper"):
        r = make_resolver(name, ResolverParams(r1_m=120, r2_m=60, margin_m=20, lookahead_s=90))
        got, _ = r.decide(as_ints, intruder, RouteTarget(0, np.array([3000, 0])))
        want, _ = r.decide(own_at(), traffic((1200.0, 0.0, -20.0, 0.0)), NORTH)
        assert got == want and got.avoiding


def test_cone_holds_its_conflict_while_an_intruder_still_closes_on_it():
    # Avoiding a head-on intruder; then the route is free, but the intruder still closes on the ownship
    # and passes 200 m east of it in 5 s (closest approach within 3 x (r1 + margin)): the conflict holds.
    r = ConeResolver(ResolverParams())
    _, state = r.decide(own_at(), traffic((1500.0, 0.0, -20.0, 0.0)), NORTH)
    assert state.avoiding[0]
    passing = traffic((300.0, 200.0, -40.0, 0.0))
    d, held = r.decide(own_at(), passing, NORTH, state)
    assert d.avoiding and held.avoiding[0]
    assert not ConeResolver(ResolverParams(), hold_miss=0.0).decide(own_at(), passing, NORTH, state)[0].avoiding
    # Once it is past (diverging), or would pass wide (600 m), the conflict ends.
    assert not r.decide(own_at(), traffic((-100.0, 200.0, -40.0, 0.0)), NORTH, held)[0].avoiding
    assert not r.decide(own_at(), traffic((300.0, 600.0, -40.0, 0.0)), NORTH, held)[0].avoiding
    # Never when it was not avoiding: monitoring is unchanged.
    assert not r.decide(own_at(), passing, NORTH)[0].avoiding


def test_cone_holds_for_no_circling_intruder():
    r = ConeResolver(ResolverParams())
    _, state = r.decide(own_at(), traffic((1500.0, 0.0, -20.0, 0.0)), NORTH)
    t = traffic((300.0, 200.0, -10.0, 0.0))
    # Circling anticlockwise about a point 257 m east: its circle (widened by the zone) leaves the route free.
    circling = dataclasses.replace(t, turn_rate_rad_s=np.array([math.radians(-10.0)]))
    assert r.decide(own_at(), t, NORTH, state)[0].avoiding
    assert not r.decide(own_at(), circling, NORTH, state)[0].avoiding


def test_cone_turns_right_in_a_near_tie_when_the_intruder_comes_from_the_left():
    # Crossing at 90 deg, both at the crossing point at t = 40 s: passing behind (left, -15 deg) is a
    # little cheaper than passing ahead (right, +20 deg); the right turn is preferred by up to right_bias_deg.
    from_left = traffic((800.0, -800.0, 0.0, 20.0))
    d, state = ConeResolver(ResolverParams()).decide(own_at(), from_left, NORTH)
    assert d.avoiding and d.heading_rad > 0 and state.side[0] == 1
    d, state = ConeResolver(ResolverParams(), right_bias_deg=0.0).decide(own_at(), from_left, NORTH)
    assert d.avoiding and d.heading_rad < 0 and state.side[0] == -1
    # Its mirror image from the right: passing behind it is the right turn anyway.
    d, _ = ConeResolver(ResolverParams()).decide(own_at(), traffic((800.0, 800.0, 0.0, -20.0)), NORTH)
    assert d.avoiding and 0 < d.heading_rad < math.radians(20.0)
    # Not when the left is cheaper by more: from the left, a wider turn right is not taken.
    d, _ = ConeResolver(ResolverParams(), right_bias_deg=2.0).decide(own_at(), from_left, NORTH)
    assert d.heading_rad < 0

"""Intruder tracks: the interpolation, the schema's checks, the closed loop, the evaluator and sim-bridge."""

import json

import numpy as np
import pytest

from companion import cli
from companion.config.scenario import (
    Intruder,
    TrackPoint,
    iter_encounters,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from companion.config.schema import ConfigError
from companion.config.traces import read_trace
from companion.core.sensing import SensorParams
from companion.core.simulate import simulate, simulate_batch
from companion.core.tracks import Tracks, pad_tracks, track_state, track_states
from sim_bridge.traffic import TrafficSource

# north at 10 m/s for 10 s, then east at 5 m/s and climbing 1 m/s for 20 s
ROWS = [(0.0, 100.0, 0.0, 120.0), (10.0, 200.0, 0.0, 120.0), (30.0, 200.0, 100.0, 140.0)]
TRACK = [{"t_s": t, "north_m": n, "east_m": e, "alt_m": a} for t, n, e, a in ROWS]
OWNSHIP = {"alt_m": 120.0, "speed_m_s": 20.0, "waypoints": [{"north_m": 3000.0, "east_m": 0.0, "alt_m": 120.0}]}


def tracked(track=None, **extra):
    return {"ownship": OWNSHIP, "intruders": [{"icao": "A1B2C3", "track": TRACK if track is None else track, **extra}]}


def intruder(rows=ROWS) -> Intruder:
    return Intruder(icao="ABC123", track=tuple(TrackPoint(t_s=t, north_m=n, east_m=e, alt_m=a) for t, n, e, a in rows))


# --- interpolation --------------------------------------------------------------------------

@pytest.mark.parametrize("t, position, velocity", [
    (0.0, (100.0, 0.0, 120.0), (10.0, 0.0, 0.0)),  # at the first point
    (4.0, (140.0, 0.0, 120.0), (10.0, 0.0, 0.0)),  # between points
    (10.0, (200.0, 0.0, 120.0), (0.0, 5.0, 1.0)),  # at an inner point: the segment starting there
    (20.0, (200.0, 50.0, 130.0), (0.0, 5.0, 1.0)),
    (30.0, (200.0, 100.0, 140.0), (0.0, 5.0, 1.0)),  # at the last point
    (50.0, (200.0, 200.0, 160.0), (0.0, 5.0, 1.0)),  # after it: on at the last segment's velocity
    (-5.0, (100.0, 0.0, 120.0), (10.0, 0.0, 0.0)),  # before 0: at the first point
])
def test_position_and_velocity_along_the_track(t, position, velocity):
    i = intruder()
    assert i.position_at(t) == pytest.approx(position)
    assert i.velocity_at(t) == pytest.approx(velocity)


def test_points_are_exact():
    i = intruder()
    for t, n, e, a in ROWS:
        assert i.position_at(t) == (n, e, a)


def test_record_fields_hold_the_start_and_first_velocity():
    i = intruder()
    assert (i.north_m, i.east_m, i.alt_m) == (100.0, 0.0, 120.0)
    assert (i.velocity_north_m_s, i.velocity_east_m_s, i.velocity_up_m_s) == pytest.approx((10.0, 0.0, 0.0))
    constant = Intruder(icao="1", north_m=1.0, east_m=2.0, alt_m=3.0, velocity_north_m_s=1.0, velocity_east_m_s=0.0,
                        velocity_up_m_s=-1.0)
    assert constant.position_at(2.0) == (3.0, 2.0, 1.0) and constant.velocity_at(2.0) == (1.0, 0.0, -1.0)


def test_bad_track_in_code_is_a_value_error():
    with pytest.raises(ValueError, match="at least 2 points"):
        intruder(ROWS[:1])
    with pytest.raises(ValueError, match=r"track\[2\]\.t_s"):
        intruder([ROWS[0], ROWS[1], (10.0, 0.0, 0.0, 0.0)])


def test_batch_interpolation_equals_the_scalar_one_on_random_tracks():
    rng = np.random.default_rng(5)
    tracks = []
    for _ in range(12):
        k = int(rng.integers(2, 9))
        times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5, 30.0, k - 1))])
        tracks.append(np.column_stack([times, rng.uniform(-3000.0, 3000.0, (k, 3))]).tolist())
    times, points, mask = pad_tracks(tracks)
    assert mask.all() and times.shape[1] == max(len(t) for t in tracks)
    ts = rng.uniform(-10.0, 300.0, 40)
    batch_p, batch_v = track_state(times[None], points[None], ts[:, None])  # (40, 12, 3)
    for j, rows in enumerate(tracks):
        arr = np.asarray(rows)
        rec = intruder([tuple(r) for r in rows])
        for k, t in enumerate(ts):
            p, v = track_state(arr[:, 0], arr[:, 1:], t)  # unpadded
            np.testing.assert_allclose(batch_p[k, j], p, rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(batch_v[k, j], v, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(rec.position_at(float(t)), p, rtol=1e-12, atol=1e-9)
            # independent check: numpy's own piecewise-linear interpolation inside the track
            if 0.0 <= t <= arr[-1, 0]:
                expected = [np.interp(t, arr[:, 0], arr[:, c]) for c in (1, 2, 3)]
                np.testing.assert_allclose(p, expected, rtol=1e-9, atol=1e-6)



def test_tracks_asked_step_after_step_are_track_state_bit_for_bit():
    """The loop's Tracks (points passed counted on from the last time asked) and track_states (a run's times
    at once, by binary search) give track_state's very numbers, times moving on by steps shorter and longer
    than the segments, on a point, and going back."""
    rng = np.random.default_rng(8)
    tracks = []
    for _ in range(9):
        k = int(rng.integers(2, 12))
        times = np.concatenate([[0.0], np.cumsum(rng.choice([0.5, 1.0, 2.5, 7.0], k - 1))])
        tracks.append(np.column_stack([times, rng.uniform(-3000.0, 3000.0, (k, 3))]).tolist())
    times, points, _ = pad_tracks(tracks)
    times, points = times.reshape(3, 3, -1), points.reshape(3, 3, -1, 3)
    along = Tracks(times, points)
    asked = list(np.arange(0.0, 60.0, 0.5)) + [3.0, 2.5, 100.0, 0.0, 12.25, 12.25, 200.0]
    for t in asked:
        for got, expected in zip(along.state(float(t)), track_state(times, points, t)):
            assert np.array_equal(got, expected), t
    flat_times, flat_points = times.reshape(9, -1), points.reshape(9, -1, 3)
    ts = np.array(asked + [-1.0])
    for got, expected in zip(track_states(flat_times, flat_points, ts), track_state(flat_times, flat_points, ts[:, None])):
        assert np.array_equal(got, expected)


# --- the schema -----------------------------------------------------------------------------

def test_track_read_and_the_constant_velocity_keys_ignored():
    s = scenario_from_dict(tracked(north_m=5.0, east_m=5.0, alt_m=5.0, velocity_north_m_s=99.0,
                                   velocity_east_m_s=99.0, velocity_up_m_s=9.0), "x.toml")
    i = s.intruders[0]
    assert i.track == tuple(TrackPoint(t_s=t, north_m=n, east_m=e, alt_m=a) for t, n, e, a in ROWS)
    assert i.position_at(20.0) == pytest.approx((200.0, 50.0, 130.0))
    assert i == scenario_from_dict(tracked(), "x.toml").intruders[0]


def point(k, **change):
    return [dict(p, **change) if n == k else p for n, p in enumerate(TRACK)]


@pytest.mark.parametrize("track, key, reason", [
    (TRACK[:1], "intruders[0].track", "must hold at least 2 points, got 1"),
    ([], "intruders[0].track", "must hold at least 2 points, got 0"),
    (point(0, t_s=1.0), "intruders[0].track[0].t_s", "must be 0 (a track starts at t = 0), got 1.0"),
    (point(2, t_s=10.0), "intruders[0].track[2].t_s", "must be greater than the previous point's t_s = 10"),
    (point(2, t_s=5.0), "intruders[0].track[2].t_s", "strictly increasing), got 5.0"),
    ([p for p in TRACK[:2]] + [{k: v for k, v in TRACK[2].items() if k != "alt_m"}], "intruders[0].track[2].alt_m",
     "missing"),
    (point(1, east_m="far"), "intruders[0].track[1].east_m", "must be a finite number, got 'far'"),
    (point(1, north_m=float("nan")), "intruders[0].track[1].north_m", "must be a finite number"),
    (point(1, heading_deg=3.0), "intruders[0].track[1].heading_deg", "unknown key"),
    ([TRACK[0], [10.0, 200.0, 0.0, 120.0]], "intruders[0].track[1]", "must be a table, got [10.0"),
    ("north", "intruders[0].track", "must be a array, got 'north'"),
])
def test_bad_tracks_name_the_file_the_key_the_value_and_the_reason(track, key, reason):
    with pytest.raises(ConfigError) as info:
        scenario_from_dict(tracked(track), "mission.toml")
    message = str(info.value)
    assert message.startswith(f"mission.toml: {key}: ") and reason in message and "\n" not in message


def test_without_a_track_the_position_is_still_required():
    data = tracked()
    del data["intruders"][0]["track"]
    with pytest.raises(ConfigError, match=r"intruders\[0\]\.north_m: missing"):
        scenario_from_dict(data, "x.toml")


TOML = """
[ownship]
alt_m = 120.0
speed_m_s = 20.0
waypoints = [ { north_m = 3000.0, east_m = 0.0, alt_m = 120.0 } ]

[[intruders]]
icao = "A1B2C3"
track = [
    { t_s = 0, north_m = 100.0, east_m = 0.0, alt_m = 120.0 },
    { t_s = 10, north_m = 200.0, east_m = 0.0, alt_m = 120.0 },
    { t_s = 30, north_m = 200.0, east_m = 100.0, alt_m = 140.0 },
]
"""


def test_toml_input(tmp_path):
    path = tmp_path / "tracked.toml"
    path.write_text(TOML)
    assert load_scenario(path).intruders[0] == Intruder(icao="A1B2C3", track=intruder().track)
    path.write_text(TOML.replace("t_s = 10,", "t_s = 0,"))
    with pytest.raises(ConfigError, match=r"tracked\.toml: intruders\[0\]\.track\[1\]\.t_s: must be greater .*got 0\.0"):
        load_scenario(path)


def test_json_lines_input_and_round_trip(tmp_path):
    path = tmp_path / "set.jsonl"
    path.write_text(json.dumps({**tracked(), "id": "turn-1"}) + "\n")
    (s,) = iter_encounters(path)
    assert s.intruders[0].track == intruder().track
    data = scenario_to_dict(s)
    assert data["intruders"][0]["track"] == TRACK and "velocity_north_m_s" not in data["intruders"][0]
    assert scenario_from_dict(json.loads(json.dumps(data)), "x") == s
    bad = tracked(point(1, t_s="ten"))
    path.write_text(json.dumps({**bad, "id": "turn-1"}) + "\n")
    with pytest.raises(ConfigError, match=r"set\.jsonl:1: intruders\[0\]\.track\[1\]\.t_s: must be a finite number, got 'ten'"):
        list(iter_encounters(path))


def test_the_example_config_turns_across_the_route():
    s = load_scenario("configs/track_turning_intruder.toml")
    (i,) = s.intruders
    assert i.track is not None and len(i.track) >= 3
    assert i.position_at(0.0)[1] > 0.0 > i.position_at(i.track[-1].t_s)[1]  # from east of the route to west of it
    trace = simulate(s, "cone")
    assert trace.reached and trace.avoiding.any()
    np.testing.assert_allclose(trace.intruder_nea_m[:, 0], [i.position_at(t) for t in trace.t_s], atol=1e-9)


# --- the closed loop, the evaluator, sim-bridge ----------------------------------------------

def test_trace_columns_are_the_tracks_true_positions(tmp_path):
    path = tmp_path / "tracked.toml"
    path.write_text(TOML)
    assert cli.main(["simulate", str(path), "--resolver", "cone", "--trace", str(tmp_path / "traces")]) == 0
    (csv,) = (tmp_path / "traces").glob("*.csv")
    header, rows = read_trace(csv)
    cols = [header.index(c) for c in ("int0_north_m", "int0_east_m", "int0_alt_m")]
    i = load_scenario(path).intruders[0]
    expected = np.array([i.position_at(t) for t in rows[:, 0]])
    np.testing.assert_allclose(rows[:, cols], expected, atol=1e-3)
    assert rows[-1, 0] > 30.0  # the trace runs past the last point


def test_batch_of_tracked_and_constant_velocity_intruders_flies_each_as_alone():
    cv = {"icao": "00BEEF", "north_m": 2000.0, "east_m": 800.0, "alt_m": 120.0, "velocity_north_m_s": -5.0,
          "velocity_east_m_s": -10.0}
    mixed = scenario_from_dict({"ownship": OWNSHIP, "intruders": [cv, {"icao": "A1B2C3", "track": TRACK}]}, "m")
    plain = scenario_from_dict({"ownship": OWNSHIP, "intruders": [cv]}, "p")
    together = simulate_batch([mixed, plain], "cone")
    for s, trace in zip([mixed, plain], together):
        alone = simulate(s, "cone")
        np.testing.assert_array_equal(trace.own_nea_m, alone.own_nea_m)
        np.testing.assert_array_equal(trace.intruder_nea_m, alone.intruder_nea_m)
    trace = together[0]
    np.testing.assert_allclose(trace.intruder_nea_m[:, 1], [mixed.intruders[1].position_at(t) for t in trace.t_s],
                               atol=1e-9)
    np.testing.assert_array_equal(trace.intruder_nea_m[:, 0], trace.t_s[:, None] * [-5.0, -10.0, 0.0] + [2000.0, 800.0, 120.0])


def test_evaluate_accepts_tracked_encounters(tmp_path):
    path = tmp_path / "set.jsonl"
    path.write_text(json.dumps({**tracked(), "id": "turn-1"}) + "\n")
    out = tmp_path / "eval.json"
    assert cli.main(["evaluate", str(path), "--resolver", "none,cone", "--quiet", "--workers", "1",
                     "--json", str(out), "--trace", str(tmp_path / "traces")]) == 0
    result = json.loads(out.read_text())
    assert result["cone"]["encounters"][0]["id"] == "turn-1"
    header, rows = read_trace(next((tmp_path / "traces").rglob("turn-1.csv")))
    i = iter_encounters(path).__next__().intruders[0]
    np.testing.assert_allclose(rows[:, 4:7], [i.position_at(t) for t in rows[:, 0]], atol=1e-3)


def test_sim_bridge_reports_follow_the_track():
    source = TrafficSource([intruder()])
    for t in (0.0, 5.0, 10.0, 25.0, 40.0):
        (report,) = source.reports(t)
        position, velocity = intruder().position_at(t), intruder().velocity_at(t)
        assert (report.north_m, report.east_m, report.alt_m) == pytest.approx(position)
        assert (report.velocity_north_m_s, report.velocity_east_m_s, report.velocity_up_m_s) == pytest.approx(velocity)
        np.testing.assert_allclose(source.truth(t)[0], position)
    late = TrafficSource([intruder()], SensorParams(latency_s=2.0)).reports(12.0)[0]
    assert (late.north_m, late.east_m) == pytest.approx((200.0, 0.0)) and late.velocity_east_m_s == pytest.approx(5.0)
    early = TrafficSource([intruder()], SensorParams(latency_s=2.0)).reports(11.0)[0]
    assert early.velocity_north_m_s == pytest.approx(10.0) and early.course_rad == pytest.approx(0.0)


def test_loss_of_separation_is_judged_with_the_segment_the_intruder_flies():
    # The intruder turns east at t = 10 s; from then on its zone lies east-west. An ownship held
    # 100 m east of it (inside r1 = 120 m along, outside r2 = 60 m across) is inside that zone,
    # but would be outside one still oriented north by the first segment.
    from companion.config.scenario import scenario_from_dict
    from companion.core.metrics import outcome
    from companion.core.simulate import Trace

    s = scenario_from_dict(tracked(track=[{"t_s": 0.0, "north_m": 0.0, "east_m": 0.0, "alt_m": 120.0},
                                          {"t_s": 10.0, "north_m": 100.0, "east_m": 0.0, "alt_m": 120.0},
                                          {"t_s": 40.0, "north_m": 100.0, "east_m": 300.0, "alt_m": 120.0}]), "x")
    t = np.arange(0.0, 30.0, 1.0)
    intr = np.array([s.intruders[0].position_at(float(ti)) for ti in t])[:, None, :]  # (T, 1, 3)
    own = intr[:, 0, :] + np.array([0.0, 100.0, 0.0])
    own[t < 15.0, 1] += 1000.0  # far away until well after the turn
    trace = Trace(t_s=t, own_nea_m=own, own_heading_rad=np.zeros_like(t), intruder_nea_m=intr,
                  avoiding=np.zeros(len(t), bool), aim_ne_m=np.full((len(t), 2), np.nan), reached=False, dt_s=1.0)
    assert outcome(s, trace, "none").los
    trace_before_turn = Trace(t_s=t[:10], own_nea_m=own[:10] - [0.0, 1000.0, 0.0], own_heading_rad=np.zeros(10),
                              intruder_nea_m=intr[:10], avoiding=np.zeros(10, bool),
                              aim_ne_m=np.full((10, 2), np.nan), reached=False, dt_s=1.0)
    assert not outcome(s, trace_before_turn, "none").los  # 100 m across a northbound zone: outside

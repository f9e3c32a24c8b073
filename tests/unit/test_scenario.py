"""The scenario schema: what it accepts, and one clear line for everything it does not."""

import json

import pytest

from companion import cli
from companion.config.scenario import iter_encounters, load_scenario, scenario_from_dict, scenario_to_dict
from companion.config.schema import ConfigError

MINIMAL = {
    "ownship": {"alt_m": 120.0, "speed_m_s": 20.0, "waypoints": [{"north_m": 3000.0, "east_m": 0.0, "alt_m": 120.0}]},
    "intruders": [{"icao": "A1B2C3", "north_m": 1000.0, "east_m": 600.0, "alt_m": 120.0,
                   "velocity_north_m_s": -6.0, "velocity_east_m_s": -12.0}],
}


def with_change(path, value):
    data = json.loads(json.dumps(MINIMAL))
    *parents, last = path
    node = data
    for key in parents:
        node = node.setdefault(key, {}) if isinstance(key, str) else node[key]
    if value is KeyError:
        del node[last]
    else:
        node[last] = value
    return data


def test_defaults_fill_in():
    s = scenario_from_dict(MINIMAL, "x.toml")
    assert s.ownship.vehicle == "plane" and s.ownship.max_turn_rate_deg_s == 15.0
    assert s.resolver.mode == "cone" and s.resolver.vertical_separation_m == 100.0
    assert (s.zone.r1_m, s.zone.r2_m, s.zone.margin_m) == (120.0, 60.0, 20.0)
    assert s.intruders[0].velocity_up_m_s == 0.0
    assert s.route_length_m() == pytest.approx(3000.0)


@pytest.mark.parametrize("path, value, key, reason", [
    (("zonx",), {}, "zonx", "unknown key"),
    (("ownship", "speed_kts"), 3.0, "ownship.speed_kts", "unknown key"),
    (("ownship", "speed_m_s"), KeyError, "ownship.speed_m_s", "missing"),
    (("ownship", "speed_m_s"), -3.0, "ownship.speed_m_s", "must be > 0, got -3.0"),
    (("ownship", "speed_m_s"), "fast", "ownship.speed_m_s", "must be a finite number, got 'fast'"),
    (("ownship", "speed_m_s"), True, "ownship.speed_m_s", "must be a finite number"),
    (("ownship", "vehicle"), "blimp", "ownship.vehicle", "must be one of 'plane', 'copter'"),
    (("ownship", "waypoints"), [], "ownship.waypoints", "at least one waypoint"),
    (("ownship", "waypoints", 0, "alt_m"), KeyError, "ownship.waypoints[0].alt_m", "missing"),
    (("intruders", 0, "icao"), "XYZ", "intruders[0].icao", "hex digits"),
    (("intruders", 0, "icao"), "000000", "intruders[0].icao", "must not be 0"),
    (("intruders", 0, "velocity_east_m_s"), float("nan"), "intruders[0].velocity_east_m_s", "finite"),
    (("zone", "r2_m"), 500.0, "zone.r2_m", "must not exceed r1_m = 120"),
    (("zone", "margin_m"), -1.0, "zone.margin_m", "must be >= 0"),
    (("resolver", "mode"), "magic", "resolver.mode", "must be one of 'cone', 'paper', 'none'"),
    (("simulation", "dt_s"), 2.0, "simulation.dt_s", "<= 1 s"),
    (("origin", "lat_deg"), 95.0, "origin.lat_deg", "within [-90, 90]"),
])
def test_bad_values_name_the_key_and_the_reason(path, value, key, reason):
    data = with_change(path, value)
    if path[0] == "origin":
        data["origin"].setdefault("lon_deg", 4.0)
    with pytest.raises(ConfigError, match=None) as info:
        scenario_from_dict(data, "mission.toml")
    message = str(info.value)
    assert message.startswith(f"mission.toml: {key}: ")
    assert reason in message
    assert "\n" not in message


def test_duplicate_icao_rejected():
    data = json.loads(json.dumps(MINIMAL))
    data["intruders"].append(dict(data["intruders"][0]))
    with pytest.raises(ConfigError, match=r"intruders\[1\]\.icao: duplicate ICAO"):
        scenario_from_dict(data, "x.toml")


def test_toml_file_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[ownship\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: <toml>: "):
        load_scenario(bad)
    with pytest.raises(ConfigError, match=r"missing\.toml: <file>: "):
        load_scenario(tmp_path / "missing.toml")


def test_encounter_set_errors(tmp_path):
    path = tmp_path / "set.jsonl"
    good = json.dumps({**MINIMAL, "id": "crossing-1"})
    path.write_text(good + "\n" + json.dumps(MINIMAL) + "\n")
    with pytest.raises(ConfigError, match=r"set\.jsonl:2: id: missing"):
        list(iter_encounters(path))
    path.write_text(good + "\n" + good + "\n")
    with pytest.raises(ConfigError, match=r"set\.jsonl:2: id: duplicate id 'crossing-1'"):
        list(iter_encounters(path))
    path.write_text(good + "\n{not json\n")
    with pytest.raises(ConfigError, match=r"set\.jsonl:2: <json>: "):
        list(iter_encounters(path))


def test_round_trip_through_dict():
    s = scenario_from_dict({**MINIMAL, "id": "headon-7"}, "x")
    again = scenario_from_dict(json.loads(json.dumps(scenario_to_dict(s))), "x")
    assert again == s and again.category == "headon"


def test_cli_reports_one_line_without_traceback(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[ownship]\nalt_m = 100.0\nspeed_m_s = -1.0\nwaypoints = [{north_m = 1.0, east_m = 0.0, alt_m = 1.0}]\n')
    assert cli.main(["simulate", str(bad)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == [f"companion: {bad}: ownship.speed_m_s: must be > 0, got -1.0"]


def test_round_trip_of_a_tracked_intruder():
    track = [{"t_s": 0.0, "north_m": 1000.0, "east_m": 600.0, "alt_m": 120.0},
             {"t_s": 30.0, "north_m": 1000.0, "east_m": 0.0, "alt_m": 120.0}]
    data = {**MINIMAL, "id": "turn-2", "intruders": [{"icao": "A1B2C3", "callsign": "T", "track": track}]}
    s = scenario_from_dict(data, "x")
    written = scenario_to_dict(s)
    assert written["intruders"] == [{"icao": "A1B2C3", "callsign": "T", "track": track}]
    assert scenario_from_dict(json.loads(json.dumps(written)), "x") == s

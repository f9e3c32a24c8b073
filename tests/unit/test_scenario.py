"""The scenario schema: what it accepts, and one clear line for everything it does not."""

import json
import re

import pytest

from companion import cli
from companion.config.scenario import (
    iter_encounters,
    load_scenario,
    read_sensor_option,
    scenario_from_dict,
    scenario_to_dict,
)
from companion.config.schema import ConfigError
from companion.core.sensing import PRESETS, SensorParams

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
    (("zone", "r3_m"), 0.0, "zone.r3_m", "must be > 0, got 0.0"),
    (("zone", "r3_m"), float("inf"), "zone.r3_m", "must be a finite number, got inf"),
    (("resolver", "mode"), "magic", "resolver.mode", "must be one of 'cone', 'paper', 'none'"),
    (("simulation", "dt_s"), 2.0, "simulation.dt_s", "<= 1 s"),
    (("origin", "lat_deg"), 95.0, "origin.lat_deg", "within [-90, 90]"),
    (("sensor", "rate_hz"), 0.0, "sensor.rate_hz", "must be > 0 and <= 50 Hz, got 0.0"),
    (("sensor", "rate_hz"), 60, "sensor.rate_hz", "<= 50 Hz, got 60"),
    (("sensor", "latency_s"), -1.0, "sensor.latency_s", "must be >= 0, got -1.0"),
    (("sensor", "position_sigma_m"), "big", "sensor.position_sigma_m", "must be a finite number, got 'big'"),
    (("sensor", "velocity_sigma_m_s"), -0.5, "sensor.velocity_sigma_m_s", "must be >= 0, got -0.5"),
    (("sensor", "dropout"), 1.0, "sensor.dropout", "must be within [0, 1), got 1.0"),
    (("sensor", "seed"), 1.5, "sensor.seed", "must be an integer within [0, 4294967295], got 1.5"),
    (("sensor", "seed"), -1, "sensor.seed", "must be an integer within [0, 4294967295], got -1"),
    (("sensor", "nacp"), 12, "sensor.nacp", "must be an integer within [0, 11], got 12"),
    (("sensor", "nacv"), 2.5, "sensor.nacv", "must be an integer within [0, 4], got 2.5"),
    (("sensor", "noise_m"), 1.0, "sensor.noise_m", "unknown key (known: rate_hz, latency_s"),
    (("sensor",), "adsb", "sensor", "must be a table, got 'adsb'"),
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


def test_the_vertical_semi_axis_is_the_cylinders_unless_given():
    import math

    from companion.config.scenario import resolver_params
    plain = scenario_from_dict(MINIMAL, "x")
    assert plain.zone.r3_m is None and resolver_params(plain.zone, plain.resolver).r3_m == math.inf
    assert "r3_m" not in scenario_to_dict(plain)["zone"]  # sets without one are written as before
    ellipsoid = scenario_from_dict(with_change(("zone", "r3_m"), 194.0), "x")
    assert resolver_params(ellipsoid.zone, ellipsoid.resolver).r3_m == 194.0
    assert scenario_from_dict(json.loads(json.dumps(scenario_to_dict(ellipsoid))), "x") == ellipsoid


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


SENSOR_TOML = """[sensor]
rate_hz = 1
latency_s = 1.5
position_sigma_m = 15
dropout = 0.1
seed = 42
nacv = 1
"""


def test_sensor_table_read_with_defaults():
    assert scenario_from_dict(MINIMAL, "x").sensor is None  # none: perfect sensing, the truth
    s = scenario_from_dict({**MINIMAL, "sensor": {}}, "x")
    assert s.sensor == SensorParams()
    s = scenario_from_dict({**MINIMAL, "sensor": {"rate_hz": 1, "latency_s": 1.5, "position_sigma_m": 15,
                                                  "dropout": 0.1, "seed": 42, "nacv": 1}}, "x")
    assert s.sensor == SensorParams(rate_hz=1.0, latency_s=1.5, position_sigma_m=15.0, dropout=0.1, seed=42, nacv=1)
    assert type(s.sensor.seed) is int and type(s.sensor.nacv) is int and s.sensor.nacp is None
    assert (s.sensor.reported_nacp, s.sensor.reported_nacv) == (8, 1)


def test_sensor_table_in_a_toml_scenario(tmp_path):
    path = tmp_path / "mission.toml"
    path.write_text('[ownship]\nalt_m = 100.0\nspeed_m_s = 20.0\n'
                    'waypoints = [{north_m = 1000.0, east_m = 0.0, alt_m = 100.0}]\n' + SENSOR_TOML)
    assert load_scenario(path).sensor == SensorParams(rate_hz=1.0, latency_s=1.5, position_sigma_m=15.0,
                                                      dropout=0.1, seed=42, nacv=1)
    path.write_text(path.read_text().replace("dropout = 0.1", "dropout = 2"))
    with pytest.raises(ConfigError, match=r"mission\.toml: sensor\.dropout: must be within \[0, 1\), got 2$"):
        load_scenario(path)


def test_sensor_round_trip_and_sets_without_one_unchanged():
    plain = scenario_from_dict({**MINIMAL, "id": "headon-1"}, "x")
    assert "sensor" not in scenario_to_dict(plain)  # existing sets are written as before
    sensed = scenario_from_dict({**MINIMAL, "id": "headon-2", "sensor": {"position_sigma_m": 5.0, "seed": 3}}, "x")
    written = json.loads(json.dumps(scenario_to_dict(sensed)))
    assert written["sensor"] == {"rate_hz": 2.0, "latency_s": 0.0, "position_sigma_m": 5.0, "velocity_sigma_m_s": 0.0,
                                 "dropout": 0.0, "seed": 3}
    assert scenario_from_dict(written, "x") == sensed


def test_sensor_in_an_encounter_set(tmp_path):
    path = tmp_path / "set.jsonl"
    path.write_text(json.dumps({**MINIMAL, "id": "a-1", "sensor": {"dropout": 0.2}}) + "\n"
                    + json.dumps({**MINIMAL, "id": "a-2", "sensor": {"dropout": 0.2, "rate": 1}}) + "\n")
    with pytest.raises(ConfigError, match=r"set\.jsonl:2: sensor\.rate: unknown key"):
        list(iter_encounters(path))


def test_read_sensor_option_presets_and_files(tmp_path):
    for name, preset in PRESETS.items():
        assert read_sensor_option(name) == preset
    path = tmp_path / "receiver.toml"
    path.write_text(SENSOR_TOML)
    assert read_sensor_option(str(path)).seed == 42
    path.write_text(SENSOR_TOML.replace("rate_hz = 1", "rate_hz = 0"))
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: sensor\.rate_hz: must be > 0 and <= 50 Hz, got 0$"):
        read_sensor_option(str(path))
    path.write_text("[zone]\nr1_m = 100.0\n")
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: sensor: missing"):
        read_sensor_option(str(path))
    with pytest.raises(ConfigError, match=r"missing\.toml: <file>: "):
        read_sensor_option(str(tmp_path / "missing.toml"))
    with pytest.raises(ConfigError, match=r"^adsb_good: <sensor>: neither a sensor preset \(perfect, adsb, adsb_poor\)"):
        read_sensor_option("adsb_good")


def test_cli_bad_sensor_is_one_line_and_exit_2(tmp_path, capsys):
    good = tmp_path / "ok.toml"
    good.write_text('[ownship]\nalt_m = 100.0\nspeed_m_s = 20.0\n'
                    'waypoints = [{north_m = 1000.0, east_m = 0.0, alt_m = 100.0}]\n')
    assert cli.main(["simulate", str(good), "--sensor", "noisy"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == ["companion: noisy: <sensor>: neither a sensor preset (perfect, adsb, adsb_poor) nor a TOML file"]
    encounters = tmp_path / "set.jsonl"
    encounters.write_text(json.dumps({**MINIMAL, "id": "a-1"}) + "\n")
    bad = tmp_path / "bad.toml"
    bad.write_text("[sensor]\nlatency_s = -2\n")
    assert cli.main(["evaluate", str(encounters), "--quiet", "--sensor", str(bad)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == [f"companion: {bad}: sensor.latency_s: must be >= 0, got -2"]


def test_cli_sensor_replaces_every_encounters_sensor(tmp_path):
    from companion.cli import _with_sensor

    scenarios = [scenario_from_dict({**MINIMAL, "id": f"a-{k}", "sensor": {"seed": k}}, "x") for k in range(3)]
    assert _with_sensor(scenarios, None) is scenarios
    replaced = _with_sensor(scenarios, "adsb_poor")
    assert [s.sensor for s in replaced] == [PRESETS["adsb_poor"]] * 3
    assert [s.id for s in replaced] == ["a-0", "a-1", "a-2"] and replaced[0].intruders == scenarios[0].intruders

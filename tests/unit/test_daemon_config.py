"""VEHICLE.toml: the example configs load; bad keys and values stop with one line naming file, key, value, reason."""

from pathlib import Path

import pytest

from companion.config.schema import ConfigError
from companion.daemon.config import config_from_dict, load_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.mark.parametrize("name, vehicle", [("vehicle_plane.toml", "plane"), ("vehicle_copter.toml", "copter")])
def test_example_configs_load(name, vehicle):
    config = load_config(CONFIGS / name)
    assert config.guidance.vehicle == vehicle
    assert config.session.component_id == 191 and config.connect
    assert config.make_resolver().name == "cone"


def test_copter_turn_rate_is_accel_over_speed():
    config = config_from_dict({"vehicle": {"type": "copter", "speed_m_s": 10.0, "max_accel_m_s2": 2.0}}, "v.toml")
    assert config.guidance.turn_rate_rad_s == pytest.approx(0.2)


def test_scenario_can_stand_in_for_a_vehicle_config():
    config = load_config(CONFIGS / "paper_case1_crossing.toml")
    assert config.guidance.vehicle == "plane" and config.resolver_name == "paper"
    assert config.origin is not None and config.resolver_params.r1_m == 120.0


@pytest.mark.parametrize("data, key, words", [
    ({"vehicle": {"speed_m_s": 20.0}, "link": {"baud": 57600}}, "link.baud", "unknown key"),
    ({"vehicle": {"speed_m_s": -1.0}}, "vehicle.speed_m_s", "must be > 0, got -1.0"),
    ({"vehicle": {"speed_m_s": "fast"}}, "vehicle.speed_m_s", "must be a finite number, got 'fast'"),
    ({"vehicle": {}}, "vehicle.speed_m_s", "missing"),
    ({"vehicle": {"speed_m_s": 20.0, "type": "boat"}}, "vehicle.type", "must be one of"),
    ({"vehicle": {"speed_m_s": 20.0}, "guidance": {"command_period_s": 1.0}}, "guidance.command_period_s", ">= 2 Hz"),
    ({"vehicle": {"speed_m_s": 20.0}, "link": {"component_id": 300}}, "link.component_id", "within [1, 255]"),
    ({"vehicle": {"speed_m_s": 20.0}, "zone": {"r1_m": 50.0, "r2_m": 60.0}}, "zone.r2_m", "must not exceed r1_m"),
    ({"vehicle": {"speed_m_s": 20.0}, "guidance": {"onboard_avoidance": "maybe"}}, "guidance.onboard_avoidance",
     "must be one of"),
    ({"vehicle": {"speed_kt": 40.0}}, "vehicle.speed_kt", "unknown key (known: type, speed_m_s"),  # a wrong unit
    ({"vehicle": {"speed_m_s": "20 m/s"}}, "vehicle.speed_m_s", "must be a finite number, got '20 m/s'"),
    ({"vehicle": {"speed_m_s": float("nan")}}, "vehicle.speed_m_s", "must be a finite number, got nan"),
    ({"vehicle": {"speed_m_s": 20.0}, "guidance": {"clear_hold_s": True}}, "guidance.clear_hold_s",
     "must be a finite number, got True"),
    ({"vehicle": {"speed_m_s": 20.0}, "traffic": {"max_tracks": 0}}, "traffic.max_tracks", "integer >= 1"),
    ({"vehicle": {"speed_m_s": 20.0}, "link": {"autopilot": "inav"}}, "link.autopilot", "must be one of"),
    ({"vehicle": {"speed_m_s": 20.0}, "radio": {}}, "radio", "unknown key"),
    ({"vehicle": {"speed_m_s": 20.0}, "guidance": {"on_exit": "rtl"}}, "guidance.on_exit", "must be one of"),
    ({"vehicle": {"speed_m_s": 20.0}, "guidance": {"onboard_avoidance": "warn", "ardupilot_avoidance": "refuse"}},
     "guidance.ardupilot_avoidance", "the old name of guidance.onboard_avoidance"),
])
def test_bad_config_stops_with_one_line(data, key, words):
    with pytest.raises(ConfigError, match=r"^v\.toml: ") as err:
        config_from_dict(data, "v.toml")
    message = str(err.value)
    assert "\n" not in message and err.value.key == key and words in message


def test_unreadable_file(tmp_path):
    bad = tmp_path / "v.toml"
    bad.write_text("[vehicle\nspeed_m_s = 1")
    with pytest.raises(ConfigError, match="<toml>"):
        load_config(bad)


def test_companion_run_with_a_bad_config_exits_2_with_one_line(tmp_path, capsys):
    from companion import cli  # in-process: the config is refused before any link is opened

    bad = tmp_path / "v.toml"
    bad.write_text("[vehicle]\ntype = 'plane'\nspeed_m_s = -5\n")
    status = cli.main(["run", "--config", str(bad), "--connect", "udpin:127.0.0.1:0"])
    out, err = capsys.readouterr()
    assert status == 2 and out == ""
    assert err.strip().splitlines() == [f"companion: {bad}: vehicle.speed_m_s: must be > 0, got -5"]


def test_on_exit_defaults_to_hold_and_is_read():
    assert config_from_dict({"vehicle": {"speed_m_s": 20.0}}, "v.toml").guidance.on_exit == "hold"
    config = config_from_dict({"vehicle": {"speed_m_s": 20.0}, "guidance": {"on_exit": "mission"}}, "v.toml")
    assert config.guidance.on_exit == "mission"


def test_the_old_name_of_onboard_avoidance_is_still_read():
    old = config_from_dict({"vehicle": {"speed_m_s": 20.0}, "guidance": {"ardupilot_avoidance": "refuse"}}, "v.toml")
    new = config_from_dict({"vehicle": {"speed_m_s": 20.0}, "guidance": {"onboard_avoidance": "refuse"}}, "v.toml")
    assert old.session.onboard_avoidance == new.session.onboard_avoidance == "refuse"

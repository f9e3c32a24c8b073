"""Encounter sets from recorded ADS-B: readers, windows, placement, the CLI."""

import gzip
import json
import math
import struct

import numpy as np
import pytest

from companion.cli import main
from companion.config.scenario import load_encounters
from companion.config.schema import ConfigError
from companion.core import frames
from companion.evaluation import recorded
from companion.evaluation.encounters import ZONE, random_route
from companion.evaluation.recorded import Report, place, read_recording, windows
from companion.protocol import AdsbVehicle, Heartbeat, MavlinkCodec

LAT0, LON0 = 52.0, 4.3


def _turning_climb(icao="abc123", n=300, dt=1.0, t0=1_700_000_000.0, climb=2.0):
    """A 60 m/s aircraft flying a 2 deg/s turn for 100 s between straight legs, climbing then level."""
    origin = frames.Origin.from_degrees(LAT0, LON0, 1000.0)
    heading, north, east, alt, rows = 0.3, 0.0, 0.0, 1000.0, []
    for k in range(n):
        t = k * dt
        rows.append((t0 + t, north, east, alt))
        if 60 <= t < 160:
            heading += math.radians(2.0) * dt
        north += 60 * math.cos(heading) * dt
        east += 60 * math.sin(heading) * dt
        alt += (climb if t < 120 else 0.0) * dt
    out = []
    for t, n_, e_, a in rows:
        lat, lon, h = frames.local_to_geodetic(n_, e_, a - 1000.0, origin)
        out.append({"time": t, "icao24": icao, "lat": float(np.degrees(lat)), "lon": float(np.degrees(lon)),
                    "baroaltitude": float(h), "velocity": 60.0, "heading": 10.0, "vertrate": 0.0})
    return out


def _write_csv(path, rows, header=("time", "icao24", "lat", "lon", "baroaltitude", "velocity", "heading", "vertrate")):
    lines = [",".join(header)] + [",".join(str(r.get(h, "")) for h in header) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_tlog_written_with_the_codec_is_read_back(tmp_path):
    codec = MavlinkCodec(system_id=1, component_id=1)
    records = [
        (100.0, Heartbeat(type=1)),
        (101.0, AdsbVehicle(icao_address=0xABC123, lat_deg=52.1, lon_deg=4.2, altitude_m=500.0, flags=3, tslc_s=1)),
        (102.0, AdsbVehicle(icao_address=0xABC123, lat_deg=0.0, lon_deg=0.0, altitude_m=0.0, flags=0)),
        (103.0, AdsbVehicle(icao_address=0x00BEEF, lat_deg=-33.5, lon_deg=151.0, altitude_m=1234.5, flags=3)),
    ]
    data = b"".join(struct.pack(">Q", int(t * 1e6)) + codec.encode(r) for t, r in records)
    path = tmp_path / "flight.tlog"
    path.write_bytes(data)
    rec = read_recording(path)
    assert rec.skipped == 1
    assert [(r.icao, r.t_s) for r in rec.reports] == [("ABC123", 100.0), ("00BEEF", 103.0)]
    assert rec.reports[0].lat_deg == pytest.approx(52.1, abs=1e-6)
    assert rec.reports[1].alt_m == pytest.approx(1234.5, abs=1e-3)

    path.write_bytes(data + struct.pack(">Q", 5) + b"\x00\x01")
    with pytest.raises(ConfigError, match=r"flight.tlog: record 5 \(byte \d+\): no MAVLink frame"):
        read_recording(path)


def test_opensky_csv_and_both_json_forms(tmp_path):
    rows = _turning_climb(n=5)
    rows[2]["lat"] = ""  # no position: skipped and counted
    csv_rec = read_recording(_write_csv(tmp_path / "sv.csv", rows))
    assert csv_rec.skipped == 1 and len(csv_rec.reports) == 4 and csv_rec.reports[0].icao == "ABC123"

    objects = [dict(r, lat=None if r["lat"] == "" else r["lat"]) for r in rows]
    (tmp_path / "rows.json").write_text(json.dumps(objects))
    json_rec = read_recording(tmp_path / "rows.json")
    assert json_rec.reports == csv_rec.reports and json_rec.skipped == 1

    # REST: [icao24, callsign, origin_country, time_position, last_contact, lon, lat, baro_altitude,
    #        on_ground, velocity, true_track, vertical_rate, sensors, geo_altitude, squawk, spi, position_source]
    def state(r):
        lat = None if r["lat"] == "" else r["lat"]
        return [r["icao24"], "TEST1 ", "NL", r["time"], r["time"], r["lon"], lat, r["baroaltitude"], False, 60.0,
                10.0, 0.0, None, r["baroaltitude"] + 30, "7000", False, 0]
    snapshots = [{"time": int(r["time"]), "states": [state(r)]} for r in rows]
    (tmp_path / "rest.json").write_text(json.dumps(snapshots[0]))
    one = read_recording(tmp_path / "rest.json")
    assert one.reports == csv_rec.reports[:1]
    (tmp_path / "polls.json").write_text(json.dumps(snapshots))
    polls = read_recording(tmp_path / "polls.json")
    assert polls.reports == csv_rec.reports and polls.skipped == 1


def test_the_traffic_librarys_sample_flights_gzipped(tmp_path):
    """Rows as the `traffic` library ships its sample flights: ms timestamps, feet, knots."""
    rows = _turning_climb(n=5)
    samples = [{"icao24": r["icao24"], "latitude": r["lat"], "longitude": r["lon"], "track": 10,
                "altitude": r["baroaltitude"] / recorded.FOOT_M, "groundspeed": 117, "timestamp": r["time"] * 1000,
                "vertical_rate": 0, "callsign": "D-6567"} for r in rows]
    with gzip.open(tmp_path / "glider.json.gz", "wt") as f:
        json.dump(samples, f)
    got = read_recording(tmp_path / "glider.json.gz")
    want = read_recording(_write_csv(tmp_path / "sv.csv", rows))
    assert len(got.reports) == 5
    for a, b in zip(got.reports, want.reports):
        assert a.icao == b.icao and a.t_s == pytest.approx(b.t_s) and a.alt_m == pytest.approx(b.alt_m)
    (tmp_path / "broken.json.gz").write_bytes(b"not gzip")
    with pytest.raises(ConfigError, match="broken.json.gz.*gzip"):
        read_recording(tmp_path / "broken.json.gz")


def test_bad_input_names_file_row_and_field(tmp_path):
    rows = _turning_climb(n=4)
    rows[2]["lon"] = "east"
    with pytest.raises(ConfigError, match=r"bad.csv: line 4: lon: must be a number, got 'east'"):
        read_recording(_write_csv(tmp_path / "bad.csv", rows))
    rows[2]["lon"] = 4.3
    rows[1]["icao24"] = "xyz"
    with pytest.raises(ConfigError, match=r"bad.csv: line 3: icao24: must be an ICAO address"):
        read_recording(_write_csv(tmp_path / "bad.csv", rows))
    with pytest.raises(ConfigError, match=r"nolat.csv: line 1: the header has no 'lat' column"):
        read_recording(_write_csv(tmp_path / "nolat.csv", rows, header=("time", "icao24", "lon", "altitude")))
    (tmp_path / "bad.json").write_text(json.dumps({"time": 1, "states": [["abc123", None, "NL", 1, 1, 4.3, 95.0,
                                                                           100.0, False, 1, 1, 0, None, 100.0]]}))
    with pytest.raises(ConfigError, match=r"bad.json: \[0\].states\[0\]: lat: must be in \[-90, 90\]"):
        read_recording(tmp_path / "bad.json")
    with pytest.raises(ConfigError, match="unknown kind of recording"):
        read_recording(tmp_path / "x.txt")


def _reports(times, icao="ABC123"):
    return [Report(t, icao, LAT0 + 1e-5 * t, LON0, 500.0) for t in times]


def test_windows_split_at_gaps_and_by_length():
    times = list(range(0, 100)) + list(range(130, 400)) + [130.0]  # a 30 s gap, and a duplicate
    stale = [Report(t + 0.5, "ABC123", LAT0 + 1e-5 * t, LON0, 500.0) for t in range(0, 100, 7)]  # positions again
    cut = windows(_reports(times) + stale + _reports(range(0, 50), "00BEEF"), window_s=120, max_gap_s=10, min_s=30)
    mine = [w for w in cut if w.icao == "ABC123"]
    assert [(w.start_t_s, w.duration_s) for w in mine] == [(0, 99), (130, 120), (251, 120)]  # 372..399: short
    assert [w.index for w in mine] == [0, 1, 2] and len(mine[0].rows) == 100
    assert all(np.all(np.diff(w.rows[:, 0]) > 0) and w.rows[0, 0] == 0 for w in cut)
    assert np.allclose(mine[0].rows[0, 1:], 0.0)
    assert [w.icao for w in cut].count("00BEEF") == 1
    assert mine[1].rows[1, 1] == pytest.approx(1e-5 * math.radians(1) * 6.364e6, rel=0.01)  # ~1.1 m north a second


@pytest.mark.parametrize("climb, scale", [(2.0, 1.0), (5.0, (300.0 - 15.0) / 600.0)])
def test_placement_puts_the_intruder_at_the_miss_and_keeps_its_turns_and_climbs(climb, scale):
    flown = _turning_climb(climb=climb)
    window = windows([Report(r["time"], "ABC123", r["lat"], r["lon"], r["baroaltitude"]) for r in flown],
                     window_s=240, max_gap_s=10)[0]
    scales = []
    for seed in range(20):
        encounter, p = place(window, np.random.default_rng(seed), "recorded-ABC123-0")
        # The same draws give the same route.
        own, at, _ = random_route(np.random.default_rng(seed))
        assert own == encounter["ownship"]
        scenario = _scenario(encounter)
        intruder = scenario.intruders[0]
        where, _ = at(p.t_c_s)
        n, e, a = intruder.position_at(p.t_c_s)
        assert math.hypot(n - where[0], e - where[1]) == pytest.approx(p.miss_m, abs=0.05)
        assert math.atan2(e - where[1], n - where[0]) == pytest.approx(p.bearing_rad, abs=1e-3) or p.miss_m < 1
        assert a - own["alt_m"] == pytest.approx(p.vertical_miss_m, abs=0.02)
        assert 0 <= p.miss_m <= 2 * ZONE["r1_m"] and abs(p.vertical_miss_m) <= 100
        rows = np.array(intruder.track_rows())
        assert np.all(rows[:, 3] >= recorded.BAND_M[0] - 0.01) and np.all(rows[:, 3] <= recorded.BAND_M[1] + 0.01)
        # Relative geometry unchanged: the recorded points, shifted in time, rotated and translated.
        shift = p.tau_c_s - p.t_c_s
        rec = window.rows[window.rows[:, 0] > shift + 1e-6]
        mine = rows[1:]
        assert np.allclose(mine[:, 0], rec[:, 0] - shift, atol=1e-6)
        c, s = math.cos(p.rotation_rad), math.sin(p.rotation_rad)
        d_rec = np.diff(rec[:, 1:3], axis=0)
        d_rec = np.column_stack([c * d_rec[:, 0] - s * d_rec[:, 1], s * d_rec[:, 0] + c * d_rec[:, 1]])
        assert np.allclose(np.diff(mine[:, 1:3], axis=0), d_rec, atol=0.02)
        assert p.altitude_scale <= scale + 1e-9  # 600 m of climb is more than the band
        scales.append(p.altitude_scale)
        assert np.allclose(np.diff(mine[:, 3]), np.diff(rec[:, 3]) * p.altitude_scale, atol=0.02)
        course = np.unwrap(np.arctan2(np.diff(mine[:, 2]), np.diff(mine[:, 1])))
        assert course.max() - course.min() == pytest.approx(math.radians(200), abs=math.radians(3)) or shift > 60
    assert max(scales) == pytest.approx(scale)


def _scenario(encounter):
    from companion.config.scenario import scenario_from_dict

    return scenario_from_dict(json.loads(json.dumps(encounter)), "<test>")


def test_cli_writes_a_set_that_loads_and_flies(tmp_path, capsys):
    rows = _turning_climb("abc123") + _turning_climb("00beef", t0=1_700_000_050.0)
    src = _write_csv(tmp_path / "sv.csv", rows)
    out = tmp_path / "set.jsonl"
    assert main(["encounters", "from-adsb", str(src), "-o", str(out), "--seed", "3", "--window-s", "120",
                 "--per-window", "2"]) == 0
    said = capsys.readouterr().out
    assert "600 reports of 2 aircraft" in said and "wrote 8 encounters" in said
    scenarios = load_encounters(out)
    assert len(scenarios) == 8 and {s.category for s in scenarios} == {"recorded"}
    assert scenarios[0].id == "recorded-00BEEF-0-0" and scenarios[0].intruders[0].track is not None
    again = tmp_path / "again.jsonl"
    main(["encounters", "from-adsb", str(src), "-o", str(again), "--seed", "3", "--window-s", "120", "--per-window", "2"])
    assert again.read_text() == out.read_text()
    assert main(["evaluate", str(out), "--resolver", "none,cone", "--workers", "1", "--quiet"]) == 0
    assert "recorded" in capsys.readouterr().out
    assert main(["encounters", "from-adsb", str(tmp_path / "missing.csv"), "-o", str(out), "--seed", "1"]) == 2
    assert "missing.csv: <file>:" in capsys.readouterr().err

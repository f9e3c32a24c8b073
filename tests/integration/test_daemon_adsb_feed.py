"""The traffic feed beside an ArduPilot whose ADSB_VEHICLE stream rate on the daemon's port is 0 (ArduCopter
master's default for MAVn_ADSB), and beside one with ADS-B disabled: the daemon asks for the stream itself,
and says loudly when traffic cannot reach it (beside real ArduCopter it tracked 0 aircraft through a real
conflict and said only "DAA: rx 5666 drop 64 trk 0")."""

from __future__ import annotations

from companion.protocol import ParamSet
from companion.protocol import constants as C
from companion.sitl.bundled import SitlRun


class ArduPilotWithParams(SitlRun):
    """A simulated ArduPilot whose parameters a ground station set before the daemon started."""

    params: dict[str, float] = {}

    def start_daemon(self):
        for _ in range(3):
            for name, value in self.params.items():
                self.observer.send(ParamSet(target_system=1, target_component=1, param_id=name, param_value=value, param_type=C.MAV_PARAM_TYPE_INT8))
            self.pump(0.1)
        super().start_daemon()


class StreamOffByDefault(ArduPilotWithParams):
    params = {"SIM_ADSB_STREAM": 0.0}


class AdsbDisabled(ArduPilotWithParams):
    params = {"ADSB_TYPE": 0.0}


def test_an_adsb_stream_off_by_default_is_asked_for_and_the_conflict_avoided(sitl, decisions):
    # x5: faster, the ground station's MISSION_START can land after the daemon's first GUIDED (a race of the
    # harness, made likelier by the parameters set before the daemon starts, and by its start-up loading the
    # compiled loops, 0.5 s of wall time: at x10 it then lost every time; at x40 it did before)
    run = sitl("paper_case1_crossing.toml", cls=StreamOffByDefault, resolver="cone", speedup=5.0)
    run.start()
    assert run.run_to_end()
    run.stop()
    summary, _, _ = run.summary(True)
    assert not summary["los"] and summary["reached"], summary
    events = decisions(run)
    assert [e["interval_us"] for e in events if e.get("event") == "adsb_stream_raise"] == [-1]  # off: raised
    assert [e["interval_us"] for e in events if e.get("event") == "adsb_stream"] == [500_000]  # the receiver's 2 Hz
    assert not [e for e in events if e.get("event") in ("adsb_stream_off", "adsb_silent")]
    tracked = [e["tracks"] for e in events if e.get("event") == "decision"]
    assert max(tracked) >= 1


def test_adsb_disabled_on_the_autopilot_is_said_on_stdout_and_to_the_ground_station(sitl, sent_by_daemon):
    run = sitl("paper_case1_crossing.toml", cls=AdsbDisabled, resolver="cone")
    run.start()
    line = run.daemon.wait_line("[adsb_disabled]", 20.0)
    run.stop()
    assert "ADSB_TYPE=0" in line
    said = [m.text for m in sent_by_daemon(run, ["STATUSTEXT"])]
    assert any("ADSB_TYPE=0" in t for t in said), said

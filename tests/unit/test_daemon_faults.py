"""Faults on a simulated clock: the daemon's Session flying sim_bridge's vehicle in memory (the Loop of
test_guidance_loop), with the autopilot going silent or rebooting and the ADS-B traffic dropping out
mid-avoidance."""

from __future__ import annotations

from pathlib import Path

from companion.config.scenario import load_scenario
from companion.core.metrics import outcome
from companion.daemon.guidance import Phase
from companion.protocol import AdsbVehicle
from sim_bridge.vehicle import SimOptions, SimVehicle
from tests.unit.sim_loop import Loop

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
COMMANDS = ("CommandInt", "CommandLong", "SetPositionTargetGlobalInt", "MissionSetCurrent")


class FaultyLoop(Loop):
    """The loop with a switch that loses what the autopilot sends: everything, or ADS-B only."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.lose = None  # None, "all" or "adsb"
        self.lost = 0

    def _to_daemon(self, records):
        kept = [r for r in records if not (self.lose == "all" or self.lose == "adsb" and isinstance(r, AdsbVehicle))]
        self.lost += len(records) - len(kept)
        super()._to_daemon(kept)


def case1():
    loop = FaultyLoop(load_scenario(CONFIGS / "paper_case1_crossing.toml"), resolver="cone")
    loop.run(3.0)
    loop.start()
    assert loop.run(200.0, until=lambda lp: lp.session.phase == Phase.AVOID and lp.vehicle.autopilot.mode_is("GUIDED"))
    loop.run(2.0)
    return loop


def sent_since(loop, n):
    return [r for r in loop.sent[n:] if type(r).__name__ in COMMANDS
            and getattr(r, "command", None) not in (510, 511)]  # GET/SET_MESSAGE_INTERVAL: asking for streams is fine


def test_autopilot_silent_mid_avoidance_no_commands_then_rejudged_on_a_fresh_fix_and_mission_state():
    loop = case1()
    loop.lose = "all"
    loop.run(3.2)  # heartbeat_timeout_s = 3 s
    assert not loop.session.alive
    n = len(loop.sent)
    loop.run(10.0)
    assert sent_since(loop, n) == []  # nothing commanded while silent
    silent = [e for e in loop.events if e["event"] == "autopilot_silent"]
    assert silent and silent[0]["phase"] == "AVOID" and "no commands" in silent[0]["text"]
    loop.lose = None
    n, events = len(loop.sent), len(loop.events)

    def first_command_after_fix_and_mission(lp):
        return bool(sent_since(lp, n))

    assert loop.run(5.0, until=first_command_after_fix_and_mission)
    back = [e["event"] for e in loop.events[events:]]
    assert "autopilot_back" in back
    assert loop.session.fix is not None and loop.session.guidance.current_seq is not None
    assert loop.run(400.0, until=lambda lp: lp.reached())
    assert not outcome(loop.scenario, loop.trace(), "cone").los
    assert loop.mode_names() == ["AUTO", "GUIDED", "AUTO"]  # the same avoidance, finished: one entry, one return
    assert loop.session.guidance.guided_entries == 1


def test_adsb_dropping_out_for_3_s_mid_avoidance_is_ridden_out_on_the_dead_reckoned_track():
    loop = case1()
    loop.lose = "adsb"
    loop.run(3.0)  # < stale_s: the track is projected along its velocity
    assert loop.lost and loop.session.phase == Phase.AVOID
    assert loop.session.traffic.snapshot(loop.session.autopilot_time_s(loop.t)).labels == ("A1B2C3",)
    loop.lose = None
    assert loop.run(400.0, until=lambda lp: lp.reached())
    assert not outcome(loop.scenario, loop.trace(), "cone").los
    assert loop.mode_names() == ["AUTO", "GUIDED", "AUTO"]


def test_adsb_dropping_out_beyond_stale_s_forgets_the_track_and_takes_it_again_when_it_is_back():
    loop = case1()
    loop.lose = "adsb"
    assert loop.run(10.0, until=lambda lp: lp.session.phase == Phase.REJOIN)  # forgotten after stale_s: "clear"
    assert loop.session.traffic.snapshot(loop.session.autopilot_time_s(loop.t)).labels == ()
    loop.lose = None
    assert loop.run(400.0, until=lambda lp: lp.reached())
    assert not outcome(loop.scenario, loop.trace(), "cone").los
    assert loop.mode_names() == ["AUTO", "GUIDED", "AUTO", "GUIDED", "AUTO"]  # the price: a second entry


def test_adsb_dropping_out_beyond_stale_s_near_the_closest_approach_returns_early_without_a_loss():
    loop = case1()
    loop.run(30.0)
    loop.lose = "adsb"
    loop.run(8.0)
    loop.lose = None
    assert loop.run(400.0, until=lambda lp: lp.reached())
    result = outcome(loop.scenario, loop.trace(), "cone")
    assert not result.los and result.min_separation_m > 90.0  # 111 m without the dropout, 93.5 m with it


class Rebooted:
    """A new SimVehicle whose boot clock starts now (time_boot_ms goes back to 0)."""

    def __init__(self, vehicle, boot_offset_s: float):
        self.inner, self.offset = vehicle, boot_offset_s

    def advance(self, boot_s, wall_s, until_t_s=None):
        return self.inner.advance(boot_s - self.offset, wall_s, until_t_s)

    def __getattr__(self, name):
        return getattr(self.inner, name)


def test_autopilot_rebooting_mid_avoidance_starts_over_and_the_new_flight_is_avoided_too():
    loop = case1()
    loop.lose = "all"  # the autopilot goes down ...
    loop.run(4.0)
    loop.vehicle = Rebooted(SimVehicle(loop.scenario, SimOptions()), loop.t)  # ... and boots again, held at t = 0
    loop.lose = None
    n = len(loop.sent)
    assert loop.run(10.0, until=lambda lp: sum(e["event"] == "mission" for e in lp.events) >= 2)
    kinds = [e["event"] for e in loop.events]
    assert {"autopilot_silent", "autopilot_back", "autopilot_rebooted"} <= set(kinds)
    assert loop.session.phase == Phase.MONITOR
    assert sent_since(loop, n) == []  # nothing steers the new flight before it has a mission and is flown
    loop.modes, loop.rows = [], []
    loop.start()
    assert loop.run(400.0, until=lambda lp: lp.reached())
    assert not outcome(loop.scenario, loop.trace(), "cone").los
    assert loop.mode_names() == ["AUTO", "GUIDED", "AUTO"]

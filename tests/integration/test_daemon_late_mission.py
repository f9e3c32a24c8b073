"""A mission uploaded after the daemon started, as on a real vehicle whose companion boots first: beside real
PX4 the daemon read `count=0`, made no decision for the whole flight, said nothing, and the vehicle flew into
a loss of separation at 21.5 m. Here a ground station of ours takes the scenario's mission off the simulated
autopilot before the daemon starts and uploads it again afterwards, on both paths."""

from __future__ import annotations

import dataclasses
import time

import pytest

from companion.protocol import (
    MissionAck,
    MissionClearAll,
    MissionCount,
    MissionItemInt,
    MissionRequestInt,
    MissionRequestList,
)
from companion.protocol import constants as C
from companion.sitl.bundled import SitlError, SitlRun


class LateMission(SitlRun):
    """The ground station downloads the mission, clears it, lets the daemon start on an empty vehicle, then
    uploads the mission again and starts it."""

    def start(self, timeout_s: float = 30.0) -> None:
        self.start_sim()
        self.inbox: list = []
        handle = self.observer._handle
        self.observer._handle = lambda inbound: (self.inbox.append(inbound.record), handle(inbound))
        self.wait(lambda: self.observer.mode is not None, timeout_s, "a heartbeat from the simulator")
        items = self._download(timeout_s)
        self.observer.send(MissionClearAll(target_system=1, target_component=1, mission_type=C.MAV_MISSION_TYPE_MISSION))
        self.pump(0.3)
        self.start_daemon()
        self.daemon.wait_line("[mission] count=", timeout_s)  # what it found: nothing to fly
        self.daemon.wait_line("[no_mission]", timeout_s)  # ... and says so, the vehicle being armed
        self._upload(items, timeout_s)
        self.daemon.wait_line("[mission_changed]", timeout_s)  # read again within mission_poll_s
        self.pump(1.0)  # the pilot starts it a moment after the upload
        self.start_mission(timeout_s)

    def _records(self, cls):
        return [r for r in self.inbox if isinstance(r, cls)]

    def _download(self, timeout_s: float) -> list[MissionItemInt]:
        self.observer.send(MissionRequestList(target_system=1, target_component=1, mission_type=C.MAV_MISSION_TYPE_MISSION))
        self.wait(lambda: self._records(MissionCount), timeout_s, "MISSION_COUNT")
        count = self._records(MissionCount)[-1].count
        items: dict[int, MissionItemInt] = {}
        deadline = time.monotonic() + timeout_s
        while len(items) < count:
            if time.monotonic() > deadline:
                raise SitlError("the mission download did not finish")
            seq = min(set(range(count)) - set(items))
            self.observer.send(MissionRequestInt(target_system=1, target_component=1, seq=seq, mission_type=C.MAV_MISSION_TYPE_MISSION))
            self.pump(0.05)
            items.update({r.seq: r for r in self._records(MissionItemInt)})
        self.observer.send(MissionAck(target_system=1, target_component=1, type=C.MAV_MISSION_ACCEPTED, mission_type=C.MAV_MISSION_TYPE_MISSION))
        return [items[s] for s in range(count)]

    def _upload(self, items: list[MissionItemInt], timeout_s: float) -> None:
        self.inbox.clear()
        self.observer.send(MissionCount(target_system=1, target_component=1, count=len(items), mission_type=C.MAV_MISSION_TYPE_MISSION))
        deadline = time.monotonic() + timeout_s
        answered: set[int] = set()
        while not self._records(MissionAck):
            if time.monotonic() > deadline:
                raise SitlError("the mission upload was not acknowledged")
            self.pump(0.02)
            for request in self._records(MissionRequestInt):
                if request.seq not in answered:
                    answered.add(request.seq)
                    self.observer.send(dataclasses.replace(items[request.seq], target_system=1, target_component=1))
        assert self._records(MissionAck)[-1].type == C.MAV_MISSION_ACCEPTED


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_mission_uploaded_after_the_daemon_started_is_protected(sitl, autopilot, decisions):
    if autopilot == "px4":
        pytest.importorskip("mavsdk.asyncio")
    run = sitl("paper_case1_crossing.toml", cls=LateMission, resolver="cone", speedup=10.0, autopilot=autopilot)
    run.start()
    assert run.run_to_end()
    run.stop()
    summary, _, _ = run.summary(True)
    assert not summary["los"] and not summary["nmac"] and summary["reached"]
    assert len(summary["modes"]) == 3  # AUTO, GUIDED, AUTO (MISSION, OFFBOARD, MISSION): one entry, one return
    events = decisions(run)
    assert [e["count"] for e in events if e.get("event") == "mission_changed"][-1] >= 1
    assert any(e.get("event") == "no_mission" for e in events)

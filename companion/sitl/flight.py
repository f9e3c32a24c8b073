"""The scenario flown beside a real SITL binary, once :class:`companion.sitl.harness.BinarySitlRun` has the
vehicle armed in AUTO: the scenario clock, the traffic, the end, and the summary from the autopilot's own reports.

Scenario clock: t = 0 is the first GLOBAL_POSITION_INT, once the run-in has been
reached, at which the vehicle is past the start point along the first leg (linearly
interpolated between two fixes), or, if the autopilot moves on first, the MISSION_CURRENT
or MISSION_ITEM_REACHED that says it has. Times are the autopilot's ``time_boot_ms``, so
``--speedup`` changes nothing but the wall clock. From t = 0 each intruder is sent to
the autopilot on the ground-station link as ADSB_VEHICLE once a second of autopilot time
(:func:`companion.sitl.plans.adsb_report`: position from the scenario's constant velocity,
geometric AMSL altitude, valid coordinates, altitude, heading, velocity and callsign), as
a receiver on the autopilot would deliver it; with ``ADSB_TYPE`` set, ArduPilot keeps its
own list and forwards it on each port at that port's ADS-B stream rate (it does not route
ADSB_VEHICLE between ports).

Truth (:mod:`companion.sitl.truth`): the autopilot's own GLOBAL_POSITION_INT (10 Hz) in
the scenario's local frame (:func:`companion.core.frames.geodetic_to_local` about
``[origin]``, which is home) and the intruders' scenario positions at the same times,
resampled onto a uniform ``TRACE_DT_S`` grid from t = 0 into a
:class:`companion.core.simulate.Trace` scored by :func:`companion.core.metrics.outcome`;
``avoiding`` is the time in GUIDED, and the mode changes (HEARTBEAT ``custom_mode``) are
counted from t = 0. The run ends when the last scenario waypoint is reached
(MISSION_ITEM_REACHED of its item, or MISSION_CURRENT past it) or at the scenario's time
limit; the daemon and the SITL then get SIGTERM, in a ``finally``. Every wait is bounded in
wall time, scaled by the speed-up where the autopilot's clock is what is awaited.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from companion.config.traces import write_trace
from companion.core.metrics import outcome
from companion.core.simulate import Trace
from companion.protocol import constants as C
from companion.sitl import truth
from companion.sitl.harness import APPROACH_MARGIN_S, BinarySitlRun
from companion.sitl.plans import adsb_report, leg_unit
from companion.sitl.processes import SitlError
from companion.sitl.truth import RealSitlResult

ADSB_PERIOD_S = 1.0  # autopilot time between two reports of one intruder (a 1090ES receiver's rate)


class ScenarioFlight(BinarySitlRun):
    """A :class:`BinarySitlRun` that flies its scenario (:meth:`run_to_end`) and sums it up (:meth:`summary`)."""

    def _local(self, lat_deg, lon_deg, alt_m) -> np.ndarray:
        return truth.to_local(lat_deg, lon_deg, alt_m, self.origin)

    def _on_position(self) -> None:
        gcs = self.gcs
        if self.t0_boot_s is None:
            self._check_start()
        if self.t0_boot_s is None:
            return
        t = gcs.boot_s - self.t0_boot_s
        if t >= self._next_adsb_t:
            self._next_adsb_t = math.floor(t / ADSB_PERIOD_S) * ADSB_PERIOD_S + ADSB_PERIOD_S
            for i in range(len(self.scenario.intruders)):
                gcs.send(adsb_report(self.scenario, i, t, self.origin), gcs.adsb_codec)
                gcs.sent_adsb += 1

    def _check_start(self) -> None:
        gcs, plan = self.gcs, self.plan
        current = self._current_seq()
        if plan.run_in_seq not in gcs.reached and current < plan.start_seq:
            return
        passed = current > plan.start_seq or any(s > plan.start_seq for s in gcs.reached)
        own = self.scenario.ownship
        u = leg_unit(self.scenario)
        (b1, *p1), (b0, *p0) = gcs.positions[-1], gcs.positions[-2] if len(gcs.positions) > 1 else gcs.positions[-1]
        a1 = float(np.dot(self._local(*p1)[:2] - (own.north_m, own.east_m), u))
        a0 = float(np.dot(self._local(*p0)[:2] - (own.north_m, own.east_m), u))
        if a1 >= 0.0 and current >= plan.start_seq:
            frac = (0.0 - a0) / (a1 - a0) if a1 > a0 and a0 < 0.0 else 1.0
            self.t0_boot_s = b0 + frac * (b1 - b0)
            self._say(f"t = 0 at boot {self.t0_boot_s:.2f} s: past the start point on the first leg")
        elif passed:
            self.t0_boot_s = gcs.boot_s
            self._say(f"t = 0 at boot {self.t0_boot_s:.2f} s: the autopilot moved past the start item "
                      f"(along-track {a1:.1f} m)")

    def _current_seq(self) -> int:
        """The item being flown: MISSION_CURRENT's, or the one after the last MISSION_ITEM_REACHED if later."""
        current = self.gcs.mission_current.seq if self.gcs.mission_current is not None else 0
        return max([current] + [seq + 1 for seq in self.gcs.reached])

    def run_to_end(self, during=None) -> bool:
        """Fly from the start to the last waypoint or the time limit; True if it was reached. ``during(run)``, if
        given, is called after each pump from t = 0 (a test's fault injection); True from it ends the run there."""
        gcs, plan = self.gcs, self.plan
        gcs.position_hook = self._on_position
        approach_s = plan.run_in_path_m / self.scenario.ownship.speed_m_s * 2.0 + APPROACH_MARGIN_S
        deadline = time.monotonic() + self._wall(approach_s)
        while self.t0_boot_s is None:
            if time.monotonic() > deadline:
                raise SitlError(f"the vehicle did not reach the scenario start (item {plan.start_seq}) within "
                                f"{approach_s:.0f} s of autopilot time (mode {gcs.mode_name(gcs.mode)}, item "
                                f"{self._current_seq()}; "
                                f"{gcs.last_text() or ''})")
            self.pump(0.01)
        limit = self.scenario.time_limit_s()
        deadline = time.monotonic() + self._wall(limit)
        while time.monotonic() < deadline:
            self.pump(0.01)
            if during is not None and during(self):
                self.end_boot_s = gcs.boot_s
                return False
            current = self._current_seq()
            if plan.last_seq in gcs.reached or (current > plan.last_seq) or (
                    gcs.mission_current is not None and gcs.mission_current.mission_state == C.MISSION_STATE_COMPLETE):
                self.reached = True
                self.end_boot_s = gcs.reached.get(plan.last_seq, gcs.boot_s)
                self.pump(min(2.0, 2.0 / self.speedup))
                return True
            if gcs.boot_s - self.t0_boot_s > limit:
                break
        self.end_boot_s = min(gcs.boot_s, self.t0_boot_s + limit)
        return False

    # --- results -----------------------------------------------------------------------

    def files(self, suffix: str) -> list[Path]:
        return sorted(p for p in self.log_dir.glob(f"daemon-*{suffix}") if p.stat().st_mtime >= self._daemon_started)

    def decision_records(self) -> list[dict]:
        return truth.read_decision_records(self.files(".jsonl"))

    def daemon_report(self) -> dict:
        """What the daemon's decision log says it saw and did."""
        return truth.daemon_report(self.decision_records())

    def _modes_flown(self) -> list[tuple[float, int]]:
        """The mode at t = 0 and every change after it, up to the end."""
        return truth.modes_flown(self.gcs.modes, self.t0_boot_s, self.end_boot_s)

    def guided_intervals(self) -> list[tuple[float, float]]:
        return truth.guided_intervals(self._modes_flown(), self.gcs.daa_modes["GUIDED"], self.t0_boot_s,
                                      self.end_boot_s)

    def trace(self) -> Trace:
        return truth.resampled_trace(self.gcs.positions, self.origin, self.scenario.intruders, self.t0_boot_s,
                                     self.end_boot_s, self.guided_intervals(), self.reached)

    def summary(self, trace_dir: Path | None = None) -> RealSitlResult:
        if self.t0_boot_s is None or self.end_boot_s is None:
            raise SitlError("the run never reached the scenario start: no summary")
        trace = self.trace()
        result = outcome(self.scenario, trace, self.resolver)
        flown = self._modes_flown()
        sequence = [self.gcs.mode_name(m) for _, m in flown]
        guided, auto = (self.gcs.mode_name(self.gcs.daa_modes[m]) for m in ("GUIDED", "AUTO"))
        trace_path = None
        if trace_dir is not None:
            trace_path = write_trace(Path(trace_dir) / f"{self.scenario_path.stem}.csv", trace.t_s, trace.own_nea_m,
                                     trace.intruder_nea_m)
        summary = {
            "scenario": self.scenario.id, "resolver": self.resolver, "autopilot": f"{self.label} {self.vehicle}",
            "speedup": self.speedup,
            "min_separation_m": None if result.min_separation_m is None else round(result.min_separation_m, 1),
            "los": result.los, "nmac": result.nmac, "reached": result.reached,
            "extra_path": round(result.extra_path, 4), "avoidance_s": round(result.avoidance_s, 1),
            "alt_deviation_m": round(result.alt_deviation_m, 1),
            "mode_changes": max(len(flown) - 1, 0), "modes": sequence, "final_mode": sequence[-1] if sequence else None,
            "duration_s": round(result.duration_s, 1),
            "guided_entries_seen": sequence.count(guided),
            "auto_returns_seen": sum(1 for a, b in zip(sequence, sequence[1:]) if a == guided and b == auto),
            "adsb_sent": self.gcs.sent_adsb, "daemon": self.daemon_report(),
            "t0_boot_s": round(self.t0_boot_s, 2), "guided_s": [[round(a, 1), round(b, 1)] for a, b in
                                                                self.guided_intervals()],
            "params": {r.name or "/".join(r.tried): r.value for r in self.param_results},
            "binary": str(self.binary), "sitl_command": " ".join(self.sitl_argv),
            "tlog": [str(p) for p in self.files(".tlog")], "decisions": [str(p) for p in self.files(".jsonl")],
            "trace": str(trace_path) if trace_path else None,
        }
        return RealSitlResult(summary, trace, result)

"""Scripted traffic and the ADS-B receiver's sensor model. No I/O.

Theory of operation
-------------------
Every scenario intruder flies its constant-velocity track
(:meth:`companion.scenario.Intruder.position_at`); :class:`Traffic` gives the
true state of all of them at a scenario time (the ground truth) and, through
:class:`SensorModel`, what an ADS-B receiver reports: the state ``latency_s``
old, with Gaussian position/velocity noise, and each report dropped with
probability ``dropout``. All randomness comes from one ``numpy`` generator
seeded from ``--seed`` and is drawn in a fixed order (report by report,
intruder by intruder), so the same seed and the same report times give the
same reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.scenario import Intruder


@dataclass(frozen=True)
class SensorModel:
    """ADS-B receiver imperfections; the defaults are a perfect receiver."""

    position_sigma_m: float = 0.0  # per horizontal axis and in altitude
    velocity_sigma_m_s: float = 0.0  # per axis
    dropout: float = 0.0  # probability that a report is lost
    latency_s: float = 0.0  # age of the state a report carries

    def __post_init__(self):
        if self.position_sigma_m < 0 or self.velocity_sigma_m_s < 0 or self.latency_s < 0:
            raise ValueError("sensor noise and latency must be >= 0")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError("dropout must be within [0, 1)")


@dataclass(frozen=True)
class TrafficReport:
    """One intruder as the receiver reports it, in the local frame (alt up above the origin)."""

    index: int
    intruder: Intruder
    north_m: float
    east_m: float
    alt_m: float
    velocity_north_m_s: float
    velocity_east_m_s: float
    velocity_up_m_s: float
    tslc_s: float  # time since the receiver last heard this aircraft (its latency)

    @property
    def ground_speed_m_s(self) -> float:
        return math.hypot(self.velocity_north_m_s, self.velocity_east_m_s)

    @property
    def course_rad(self) -> float:
        return math.atan2(self.velocity_east_m_s, self.velocity_north_m_s)


class Traffic:
    """The intruders of a scenario: ground truth and sensed reports."""

    def __init__(self, intruders, sensor: SensorModel = SensorModel(), seed: int = 0):
        self.intruders = tuple(intruders)
        self.sensor = sensor
        self._rng = np.random.default_rng(seed)

    def truth(self, t_s: float) -> np.ndarray:
        """True positions ``[N, 3]`` (north, east, alt) at scenario time ``t_s``."""
        return np.array([i.position_at(t_s) for i in self.intruders]).reshape(len(self.intruders), 3)

    def reports(self, t_s: float) -> list[TrafficReport]:
        """What the receiver hands over at ``t_s``: one report per intruder not dropped."""
        sensor = self.sensor
        out = []
        for k, intruder in enumerate(self.intruders):
            noise = self._rng.standard_normal(6)  # always drawn: the stream does not depend on dropouts
            lost = self._rng.random() < sensor.dropout
            if lost:
                continue
            age = sensor.latency_s
            n, e, a = intruder.position_at(max(0.0, t_s - age))
            p, v = sensor.position_sigma_m, sensor.velocity_sigma_m_s
            out.append(TrafficReport(
                k, intruder, n + p * noise[0], e + p * noise[1], a + p * noise[2],
                intruder.velocity_north_m_s + v * noise[3], intruder.velocity_east_m_s + v * noise[4],
                intruder.velocity_up_m_s + v * noise[5], age))
        return out

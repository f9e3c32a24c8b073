"""Scripted traffic and the ADS-B receiver's reports of it. No I/O.

Theory of operation
-------------------
Every scenario intruder flies its constant velocity or its ``track``
(:meth:`companion.config.scenario.Intruder.position_at` and ``velocity_at``: straight between
the track's points at each segment's velocity); :class:`TrafficSource` gives the
true state of all of them at a scenario time (the ground truth) and, through the core's sensor
model (:mod:`companion.core.sensing`, the one the fast-time evaluator uses), what an ADS-B
receiver reports: the state ``latency_s`` old, with Gaussian position/velocity noise, and each
report lost with probability ``dropout``. The randomness comes from
:func:`~companion.core.sensing.encounter_generator` (the seed and the scenario's id): each
:meth:`TrafficSource.reports` call takes one :func:`~companion.core.sensing.draw` for every
column (lost or not, empty slots too), so the same seed, scenario and report times give the
same reports, and the same noise as the evaluator's for the same report count.

Random traffic (:class:`RandomTrafficSource`, ``--random-traffic N``) adds N slots to the scripted
intruders for an endless stream: each slot holds one intruder at a time, which appears, crosses
and, once past its closest approach and farther than ``radius_m``, leaves; after a pause the slot
takes a new intruder with a new ICAO address. A share of them (``conflict_share``) is aimed at
where the ownship will be if it holds its velocity, the rest pass hundreds of metres away or
above/below. Each intruder is drawn from its own generator (seeded from the seed) with a fixed
number of draws, and placed relative to the ownship at its appearance: the same seed and the same
flight give the same traffic. An empty slot's ground truth is NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.config.scenario import Intruder
from companion.core.sensing import PRESETS, SensorParams, draw, encounter_generator, sense

#: A perfect receiver (the sensing defaults: 2 Hz, no noise, no latency, nothing lost).
PERFECT = PRESETS["perfect"]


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


class TrafficSource:
    """The intruders of a scenario: ground truth and sensed reports (the simulator's source of traffic; the
    core's resolvers take a batch :class:`companion.core.resolvers.Traffic`)."""

    def __init__(self, intruders, sensor: SensorParams = PERFECT, seed: int = 0, encounter_id: str = ""):
        self.intruders = tuple(intruders)
        self.sensor = sensor
        self._rng = encounter_generator(seed, encounter_id)

    @property
    def width(self) -> int:
        """How many intruder columns the ground truth has."""
        return len(self.intruders)

    def current(self) -> list:
        """The intruder of each column now (None: an empty slot)."""
        return list(self.intruders)

    def advance(self, t_s: float, own) -> None:
        """Called after each physics step with the ownship's state; scripted traffic needs nothing."""

    def truth(self, t_s: float) -> np.ndarray:
        """True positions ``[N, 3]`` (north, east, alt) at scenario time ``t_s``; NaN for an empty slot."""
        return np.array([i.position_at(t_s) if i is not None else (math.nan,) * 3
                         for i in self.current()]).reshape(self.width, 3)

    def reports(self, t_s: float) -> list[TrafficReport]:
        """What the receiver hands over at ``t_s``: one report per intruder not lost."""
        sensor = self.sensor
        current = self.current()
        draws = draw(self._rng, len(current))  # every column, lost or not: the stream does not depend on losses
        age = sensor.latency_s
        states = [i.state_at(max(0.0, t_s - age)) if i is not None else ((math.nan,) * 3,) * 2 for i in current]
        position = np.array([p for p, _ in states], dtype=float).reshape(len(current), 3)
        velocity = np.array([v for _, v in states], dtype=float).reshape(len(current), 3)
        pos, vel, lost = sense(sensor, position, velocity, draws)
        out = []
        for k, intruder in enumerate(current):
            if intruder is None or lost[k]:
                continue
            (n, e, a), (vn, ve, vu) = pos[k].tolist(), vel[k].tolist()
            out.append(TrafficReport(k, intruder, n, e, a, vn, ve, vu, age))
        return out


@dataclass(frozen=True)
class RandomTrafficSpec:
    """The endless random stream (see the module docstring)."""

    count: int  # intruders at a time
    conflict_share: float = 0.3  # aimed at the ownship's projected position
    radius_m: float = 3000.0  # an intruder past its closest approach leaves beyond this
    speed_m_s: tuple[float, float] = (15.0, 60.0)
    lead_s: tuple[float, float] = (45.0, 90.0)  # from appearing to the closest approach
    miss_m: tuple[float, float] = (400.0, 2000.0)  # horizontal miss distance of the others
    conflict_miss_m: float = 40.0
    conflict_alt_m: float = 20.0  # conflicts: within this of the ownship's altitude
    alt_spread_m: float = 250.0  # the others: within this
    pause_s: tuple[float, float] = (2.0, 30.0)  # an empty slot waits this long (> a trace step: seen empty)
    min_start_m: float = 1000.0  # nearer than this at the start (a slow overtake): come head-on instead

    def __post_init__(self):
        if self.count < 1 or not 0.0 <= self.conflict_share <= 1.0:
            raise ValueError("random traffic needs count >= 1 and 0 <= conflict_share <= 1")


@dataclass
class _Slot:
    intruder: Intruder | None = None
    born_s: float = 0.0
    lead_s: float = 0.0
    next_s: float = 0.0  # when an empty slot fills
    pause_s: float = 0.0


class RandomTrafficSource(TrafficSource):
    """Scripted intruders plus ``spec.count`` slots of endless random traffic."""

    ICAO_BASE = 0xE00000

    def __init__(self, intruders, spec: RandomTrafficSpec, sensor: SensorParams = PERFECT, seed: int = 0,
                 encounter_id: str = ""):
        super().__init__(intruders, sensor, seed, encounter_id)
        self.spec = spec
        self._seed = seed
        self.spawned = 0
        self.conflicts = 0
        first = np.random.default_rng([seed, 0]).uniform(*spec.pause_s, spec.count)
        self.slots = [_Slot(next_s=float(t)) for t in first]

    @property
    def width(self) -> int:
        return len(self.intruders) + len(self.slots)

    def current(self) -> list:
        return [*self.intruders, *(s.intruder for s in self.slots)]

    def advance(self, t_s: float, own) -> None:
        spec = self.spec
        for slot in self.slots:
            i = slot.intruder
            if i is not None:
                n, e, _ = i.position_at(t_s)
                age = t_s - slot.born_s
                far = math.hypot(n - own.north_m, e - own.east_m) > spec.radius_m
                if age > slot.lead_s and far or age > 2.0 * slot.lead_s + 120.0:
                    slot.intruder, slot.next_s = None, t_s + slot.pause_s
            elif t_s >= slot.next_s:
                self._spawn(slot, t_s, own)

    def _spawn(self, slot: _Slot, t_s: float, own) -> None:
        spec = self.spec
        u = np.random.default_rng([self._seed, 1, self.spawned]).random(8)  # a fixed number of draws
        conflict = u[0] < spec.conflict_share
        speed = spec.speed_m_s[0] + u[1] * (spec.speed_m_s[1] - spec.speed_m_s[0])
        heading = 2.0 * math.pi * u[2]
        lead = spec.lead_s[0] + u[3] * (spec.lead_s[1] - spec.lead_s[0])
        if conflict:
            miss, alt = spec.conflict_miss_m * u[4], spec.conflict_alt_m * (2.0 * u[6] - 1.0)
        else:
            miss = spec.miss_m[0] + u[4] * (spec.miss_m[1] - spec.miss_m[0])
            alt = spec.alt_spread_m * (2.0 * u[6] - 1.0)
        side = 1.0 if u[5] < 0.5 else -1.0
        # where the ownship will be at the closest approach, moved sideways by the miss distance
        cpa_n = own.north_m + own.velocity_north_m_s * lead - side * miss * math.sin(heading)
        cpa_e = own.east_m + own.velocity_east_m_s * lead + side * miss * math.cos(heading)
        for _ in range(2):
            vn, ve = speed * math.cos(heading), speed * math.sin(heading)
            n0, e0 = cpa_n - vn * lead, cpa_e - ve * lead
            if math.hypot(n0 - own.north_m, e0 - own.east_m) >= spec.min_start_m:
                break
            heading += math.pi
        icao = f"{(self.ICAO_BASE + self.spawned) & 0xFFFFFF:06X}"
        # Intruder positions are at scenario time 0: back from where it appears now
        slot.intruder = Intruder(icao=icao, north_m=n0 - vn * t_s, east_m=e0 - ve * t_s, alt_m=own.alt_m + alt, velocity_north_m_s=vn, velocity_east_m_s=ve, velocity_up_m_s=0.0,
                                 callsign=f"RND{self.spawned % 100000}")
        slot.born_s, slot.lead_s = t_s, lead
        slot.pause_s = spec.pause_s[0] + u[7] * (spec.pause_s[1] - spec.pause_s[0])
        self.spawned += 1
        self.conflicts += int(conflict)

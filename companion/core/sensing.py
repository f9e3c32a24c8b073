"""The ADS-B receiver's sensor model: what a report says of an intruder's true state. Pure numpy.

Theory of operation
-------------------
A receiver hears each intruder ``rate_hz`` times a second. A report carries the state
``latency_s`` old, with Gaussian noise of ``position_sigma_m`` per axis (north, east and
altitude) and ``velocity_sigma_m_s`` per axis (north, east, up), and is lost with probability
``dropout``. Its NACp and NACv (the ADS-B navigation accuracy categories) are derived from the
sigmas (the 95 % horizontal error bounds of DO-260B) unless given.

Every report of every intruder takes :data:`DRAWS` standard normal draws, lost or not, so the
stream of random numbers does not depend on which reports were lost: six for the noise and one
that decides the loss (lost when it falls below the normal quantile of ``dropout``). The
simulator (``sim_bridge``) and the fast-time evaluator both draw from
:func:`encounter_generator` (the sensor's seed and the encounter's id) report by report, so the
same scenario and seed give the same reports in both, whatever else is in the batch.
"""

from __future__ import annotations

import math
import statistics
import zlib
from dataclasses import dataclass

import numpy as np

#: Standard normal draws per report: 3 position, 3 velocity, 1 for the loss.
DRAWS = 7
#: The 95 % radius of a circular Gaussian over its per-axis sigma: sqrt(2 ln 20).
_R95_PER_SIGMA = math.sqrt(2.0 * math.log(20.0))
#: NACp by its horizontal estimated position uncertainty bound (EPU, 95 %, m): NACp 11 is < 3 m, ... 1 < 10 NM.
_NACP_EPU_M = ((11, 3.0), (10, 10.0), (9, 30.0), (8, 92.6), (7, 185.2), (6, 555.6), (5, 926.0),
               (4, 1852.0), (3, 3704.0), (2, 7408.0), (1, 18520.0))
#: NACv by its horizontal velocity error bound (95 %, m/s).
_NACV_BOUND_M_S = ((4, 0.3), (3, 1.0), (2, 3.0), (1, 10.0))


def nacp_for_sigma(position_sigma_m: float) -> int:
    """The NACp of a receiver whose horizontal position noise is ``position_sigma_m`` per axis (0: unknown)."""
    epu = _R95_PER_SIGMA * position_sigma_m
    return next((nacp for nacp, bound in _NACP_EPU_M if epu < bound), 0)


def nacv_for_sigma(velocity_sigma_m_s: float) -> int:
    """The NACv of a receiver whose horizontal velocity noise is ``velocity_sigma_m_s`` per axis (0: unknown)."""
    bound = _R95_PER_SIGMA * velocity_sigma_m_s
    return next((nacv for nacv, limit in _NACV_BOUND_M_S if bound < limit), 0)


@dataclass(frozen=True, kw_only=True)
class SensorParams:
    """An ADS-B receiver's imperfections; the defaults are a perfect receiver at 2 Hz."""

    rate_hz: float = 2.0
    latency_s: float = 0.0  # age of the state a report carries (its tslc)
    position_sigma_m: float = 0.0  # per axis: north, east and altitude
    velocity_sigma_m_s: float = 0.0  # per axis: north, east and up
    dropout: float = 0.0  # probability that a report is lost
    seed: int = 0
    nacp: int | None = None  # None: from position_sigma_m
    nacv: int | None = None  # None: from velocity_sigma_m_s

    def __post_init__(self):
        if not (math.isfinite(self.rate_hz) and 0.0 < self.rate_hz <= 50.0):
            raise ValueError(f"rate_hz must be within (0, 50] Hz, not {self.rate_hz!r}")
        for name in ("latency_s", "position_sigma_m", "velocity_sigma_m_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be >= 0, not {value!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be within [0, 1), not {self.dropout!r}")
        if self.nacp is not None and not 0 <= self.nacp <= 11:
            raise ValueError(f"nacp must be within 0..11, not {self.nacp!r}")
        if self.nacv is not None and not 0 <= self.nacv <= 4:
            raise ValueError(f"nacv must be within 0..4, not {self.nacv!r}")

    @property
    def reported_nacp(self) -> int:
        return self.nacp if self.nacp is not None else nacp_for_sigma(self.position_sigma_m)

    @property
    def reported_nacv(self) -> int:
        return self.nacv if self.nacv is not None else nacv_for_sigma(self.velocity_sigma_m_s)

    @property
    def loss_threshold(self) -> float:
        """A report is lost when its loss draw is below this (the normal quantile of ``dropout``)."""
        return -math.inf if self.dropout == 0.0 else statistics.NormalDist().inv_cdf(self.dropout)


#: Named sensors for ``evaluate --sensor NAME``. ``adsb`` is the ADS-B-like world of the measurements
#: that opened this work (1 Hz, 1 s old, 15 m and 1 m/s, 10 % lost); ``adsb_poor`` a receiver at the
#: edge of its range.
PRESETS = {
    "perfect": SensorParams(),
    "adsb": SensorParams(rate_hz=1.0, latency_s=1.0, position_sigma_m=15.0, velocity_sigma_m_s=1.0, dropout=0.1),
    "adsb_poor": SensorParams(rate_hz=1.0, latency_s=2.0, position_sigma_m=50.0, velocity_sigma_m_s=3.0,
                              dropout=0.3),
}


def encounter_generator(seed: int, encounter_id: str) -> np.random.Generator:
    """The report noise of one encounter: the same seed and id give the same stream anywhere."""
    return np.random.default_rng([seed & 0xFFFFFFFF, zlib.crc32(encounter_id.encode())])


def draw(rng: np.random.Generator, intruders: int) -> np.ndarray:
    """One report's draws for each of ``intruders``: ``(intruders, DRAWS)``."""
    return rng.standard_normal((intruders, DRAWS))


def draws(rng: np.random.Generator, intruders: int, reports: int) -> np.ndarray:
    """The draws of ``reports`` successive reports, ``(reports, intruders, DRAWS)``: the same numbers as
    ``reports`` calls of :func:`draw` (a generator's normals come one after another, however many a call
    takes), for a loop that takes them a block at a time."""
    return rng.standard_normal((reports, intruders, DRAWS))


def sense(params: SensorParams, position: np.ndarray, velocity: np.ndarray,
          draws: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reported positions and velocities (``(..., 3)``, from the true ones ``latency_s`` old) and
    which reports are lost (``(...)`` bool), from ``draws`` ``(..., DRAWS)``."""
    reported_position = position + params.position_sigma_m * draws[..., 0:3]
    reported_velocity = velocity + params.velocity_sigma_m_s * draws[..., 3:6]
    return reported_position, reported_velocity, draws[..., 6] < params.loss_threshold

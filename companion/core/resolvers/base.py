"""What every resolver takes and gives: kinematic snapshots in, a heading decision out.

A resolver is a pure object: ``decide(own, traffic, route, state)`` returns a
:class:`Decision` and the next state; the same inputs give the same outputs.
State (which side we are passing on, whether we are avoiding) is passed in and
returned rather than kept, so a caller can snapshot, replay or batch it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class OwnshipKinematics:
    """The ownship at the decision time, in the local NED frame (altitude up)."""

    position_ne_m: np.ndarray  # (2,)
    alt_m: float
    velocity_ne_m_s: np.ndarray  # (2,)
    climb_m_s: float
    heading_rad: float
    speed_m_s: float  # the speed the resolved course will be flown at
    turn_rate_rad_s: float  # the vehicle's turn-rate limit at that speed


@dataclass(frozen=True)
class Traffic:
    """N intruders projected to the decision time, as arrays over intruders."""

    position_ne_m: np.ndarray  # (N, 2)
    alt_m: np.ndarray  # (N,)
    velocity_ne_m_s: np.ndarray  # (N, 2)
    climb_m_s: np.ndarray  # (N,)

    def __len__(self) -> int:
        return self.position_ne_m.shape[0]

    def subset(self, index: np.ndarray) -> "Traffic":
        return Traffic(self.position_ne_m[index], self.alt_m[index], self.velocity_ne_m_s[index], self.climb_m_s[index])

    @classmethod
    def empty(cls) -> "Traffic":
        return cls(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(0))


@dataclass(frozen=True)
class RouteTarget:
    """What the route asks for: the heading that follows it and the waypoint it leads to."""

    desired_heading_rad: float
    waypoint_ne_m: np.ndarray  # (2,)


@dataclass(frozen=True)
class Decision:
    """The commanded heading; ``avoiding`` says whether it departs from the route's."""

    heading_rad: float
    avoiding: bool
    threat_index: int = -1  # the intruder (index into Traffic) that shaped it, -1 for none
    aim_ne_m: tuple[float, float] | None = None  # a contact point aimed at, for plots


@dataclass(frozen=True)
class ResolverParams:
    """Resolver settings in SI units (the config's keys, without its degrees)."""

    r1_m: float = 120.0
    r2_m: float = 60.0
    margin_m: float = 20.0
    detection_range_m: float = 2000.0
    lookahead_s: float = 60.0
    vertical_separation_m: float = 100.0
    unsafe_check: bool = True


class Resolver(Protocol):
    name: str

    def initial_state(self) -> Any: ...

    def decide(self, own: OwnshipKinematics, traffic: Traffic, route: RouteTarget,
               state: Any) -> tuple[Decision, Any]: ...


def in_detection_range(own: OwnshipKinematics, traffic: Traffic, params: ResolverParams) -> np.ndarray:
    """Intruders the sensors see and that are not vertically clear right now, (N,) bool."""
    rel = traffic.position_ne_m - own.position_ne_m
    horizontal = (rel * rel).sum(-1) <= params.detection_range_m**2
    return horizontal & (np.abs(traffic.alt_m - own.alt_m) <= params.vertical_separation_m)


class NoneResolver:
    """Flies the route and ignores traffic: the baseline."""

    name = "none"

    def __init__(self, params: ResolverParams | None = None):
        self.params = params or ResolverParams()

    def initial_state(self) -> None:
        return None

    def decide(self, own, traffic, route, state):
        return Decision(route.desired_heading_rad, False), state

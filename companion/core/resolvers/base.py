"""What every resolver takes and gives: kinematic snapshots in, heading decisions out.

Theory of operation
-------------------
Resolvers are batch-native: every array carries a leading axis over E
ownships (encounters flown in lockstep by the evaluator), and traffic a second
axis over N intruder slots with a ``valid`` mask (encounters with fewer
intruders leave slots empty). :meth:`BatchResolver.decide` wraps one ownship
(arrays without the leading axis) as a batch of one, which is what the daemon
calls.

A resolver is pure: ``decide_batch(own, traffic, route, state)`` returns
decisions and the next state; the same inputs give the same outputs. State
(the side we pass on, whether we are avoiding) is passed in and returned
rather than kept, so a caller can snapshot, replay or batch it.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar, Self

import numpy as np


class Batch:
    """Row selection over the leading axis, for any dataclass of arrays."""

    __dataclass_fields__: ClassVar[dict[str, Any]]  # every Batch is a dataclass

    def _values(self) -> list:
        return [getattr(self, name) for name in self.__dataclass_fields__]

    @property
    def size(self) -> int:
        return len(getattr(self, next(iter(self.__dataclass_fields__))))

    def take(self, rows: np.ndarray) -> Self:
        """The batch of ``rows`` (a sorted index array); itself when that is every row, as for one ownship."""
        if len(rows) == self.size and rows[-1] == len(rows) - 1:
            return self
        return type(self)(*(None if v is None else np.asarray(v)[rows] for v in self._values()))

    def put(self, rows: np.ndarray, other: Self) -> Self:
        """A copy with ``rows`` replaced by ``other``'s rows (``other`` itself when that is every row)."""
        if len(rows) == self.size and rows[-1] == len(rows) - 1:
            return other
        values = []
        for mine, theirs in zip(self._values(), other._values()):
            mine = np.array(mine, copy=True)
            mine[rows] = theirs
            values.append(mine)
        return type(self)(*values)

    @classmethod
    def one(cls, *values):
        """A batch of one from unbatched values (None stays None)."""
        return cls(*(None if v is None else np.asarray(v)[None, ...] for v in values))


@dataclass(frozen=True)
class OwnshipKinematics(Batch):
    """Ownships at the decision time, local NED frame, altitude up. Shapes (E,) or (E, 2)."""

    position_ne_m: np.ndarray  # (E, 2)
    alt_m: np.ndarray  # (E,)
    velocity_ne_m_s: np.ndarray  # (E, 2)
    climb_m_s: np.ndarray  # (E,)
    heading_rad: np.ndarray  # (E,)
    speed_m_s: np.ndarray  # (E,) the speed the resolved course will be flown at
    turn_rate_rad_s: np.ndarray  # (E,) the vehicle's turn-rate limit at that speed
    #: (E,) the altitude the route flies at here (a vertical resolution leaves it and comes back); None:
    #: the ownship's own altitude, and no vertical resolution.
    route_alt_m: np.ndarray | None = None


@dataclass(frozen=True)
class Traffic(Batch):
    """Intruders projected to the decision time: (E, N) slots, ``valid`` marks the filled ones."""

    position_ne_m: np.ndarray  # (E, N, 2)
    alt_m: np.ndarray  # (E, N)
    velocity_ne_m_s: np.ndarray  # (E, N, 2)
    climb_m_s: np.ndarray  # (E, N)
    valid: np.ndarray | None = None  # (E, N) bool; None (one ownship only): all real
    #: (E, N) rad/s, clockwise positive: how fast each intruder's course turns (the tracker's
    #: estimate); None: not known, taken as straight.
    turn_rate_rad_s: np.ndarray | None = None
    #: (E, N) int: the way to leave an intruder level with the ownship, +1 up, -1 down, agreed with it
    #: without a word (:func:`agreed_vertical_senses`: another UAV, which may run this resolver too);
    #: 0 or None: not agreed, the resolver's own choice.
    vertical_sense: np.ndarray | None = None

    @property
    def slots(self) -> int:
        return self.alt_m.shape[1]

    def columns(self, cols) -> Traffic:
        """Keep intruder slots ``cols`` (an index array over axis 1) in every row."""
        if len(cols) == self.slots:
            return self
        def of(v):
            return None if v is None else v[:, cols]
        return Traffic(self.position_ne_m[:, cols], self.alt_m[:, cols], self.velocity_ne_m_s[:, cols],
                       self.climb_m_s[:, cols], of(self.valid), of(self.turn_rate_rad_s), of(self.vertical_sense))


def agreed_vertical_senses(own_address, addresses, uav) -> np.ndarray:
    """The vertical sense to take against each intruder when level with it (:attr:`Traffic.vertical_sense`):
    against another UAV with an address, the aircraft with the lower address descends and the other climbs.

    Two aircraft running this resolver, level with each other, would otherwise make the same choice (both
    up, or both down from a common ceiling) and keep their altitudes apart by nothing; each knows both
    addresses (its own from its configuration, the other's from its ADS-B), so the rule gives them
    opposite senses with no message between them, as TCAS's address order breaks its ties. Against
    manned traffic (which will not take the other sense) the resolver keeps its own choice.
    ``own_address``: an int, or None (not known: nothing agreed); ``addresses`` and ``uav`` broadcast
    against each other (``addresses`` < 0: not known).
    """
    addresses = np.asarray(addresses)
    if own_address is None:
        return np.zeros(np.broadcast(addresses, np.asarray(uav)).shape, np.int8)
    agreed = np.asarray(uav, bool) & (addresses >= 0) & (addresses != own_address)
    return np.where(agreed, np.where(own_address < addresses, -1, 1), 0).astype(np.int8)


@dataclass(frozen=True)
class RouteTarget(Batch):
    """What the route asks for: the heading that follows it, the waypoint it leads to and
    the course of the leg after that waypoint (NaN when it is the last)."""

    desired_heading_rad: np.ndarray  # (E,)
    waypoint_ne_m: np.ndarray  # (E, 2)
    next_heading_rad: np.ndarray | None = None  # (E,); None (one ownship only): no next leg


@dataclass(frozen=True)
class Decisions(Batch):
    """Commanded headings; ``avoiding`` says whether each departs from the route's."""

    heading_rad: np.ndarray  # (E,)
    avoiding: np.ndarray  # (E,) bool
    threat_index: np.ndarray  # (E,) the intruder slot that shaped it, -1 for none
    aim_ne_m: np.ndarray  # (E, 2) a contact point aimed at (for plots), NaN for none
    alt_m: np.ndarray  # (E,) the altitude to fly at, NaN for the route's

    @classmethod
    def follow_route(cls, route: RouteTarget) -> Decisions:
        e = route.desired_heading_rad.shape[0]
        return cls(np.array(route.desired_heading_rad, dtype=float), np.zeros(e, bool), np.full(e, -1),
                   np.full((e, 2), np.nan), np.full(e, np.nan))


@dataclass(frozen=True)
class Decision:
    """One ownship's decision."""

    heading_rad: float
    avoiding: bool
    threat_index: int = -1
    aim_ne_m: tuple[float, float] | None = None
    alt_m: float | None = None  # None: the route's altitude


@dataclass(frozen=True)
class ResolverParams:
    """Resolver settings in SI units (the config's keys, without its degrees).

    Each field is one value for every ownship row, or (:meth:`stack`) an ``(E,)`` array with a
    value per row, so that encounters with different zones and look-aheads fly in one batch;
    :meth:`take` follows the rows, :meth:`column` broadcasts a field over intruder slots."""

    r1_m: Any = 120.0
    r2_m: Any = 60.0
    margin_m: Any = 20.0
    detection_range_m: Any = 2000.0
    lookahead_s: Any = 90.0
    vertical_separation_m: Any = 100.0
    #: The zones' vertical semi-axis (m): the cone's zones are ellipsoids of semi-axes (r1 + margin,
    #: r2 + margin, r3) about their intruders, cut at ``vertical_separation_m + margin_m`` above and below;
    #: ``inf`` (the default, measured in docs/resolver.md): the ellipse's cylinder, the volume a loss
    #: of separation is counted in, with the margin. The paper mode's zones are its 2D ellipses.
    r3_m: Any = math.inf
    unsafe_check: Any = True
    #: The floor and ceiling of vertical resolutions (m, local altitude): ground clearance, and the
    #: ceiling drones fly under. A route above the ceiling (or below the floor) is never climbed from
    #: (descended from) further.
    min_alt_m: Any = 30.0
    max_alt_m: Any = 120.0

    @classmethod
    def stack(cls, rows) -> ResolverParams:
        """One row per ownship: the fields of ``rows`` (a sequence of ResolverParams) as ``(E,)`` arrays."""
        return cls(**{f.name: np.array([getattr(r, f.name) for r in rows]) for f in dataclasses.fields(cls)})

    def take(self, rows) -> ResolverParams:
        """The settings of ``rows`` (an index array): per-row fields indexed, shared ones kept."""
        return ResolverParams(**{f.name: _rows(getattr(self, f.name), rows) for f in dataclasses.fields(self)})

    def column(self, name: str):
        """A field ready to broadcast against ``(E, N, ...)`` arrays: ``(E, 1)`` per row, else the value."""
        value = getattr(self, name)
        return value[:, None] if isinstance(value, np.ndarray) else value


def _rows(value, rows):
    return value[rows] if isinstance(value, np.ndarray) else value


@dataclass(frozen=True)
class NoState(Batch):
    """The state of a resolver that keeps none (one dummy column so rows can be taken)."""

    rows: np.ndarray

    @classmethod
    def initial(cls, e: int) -> NoState:
        return cls(np.zeros(e, bool))


class BatchResolver:
    """Shared front: the one-ownship call the daemon makes, on top of ``decide_batch``."""

    name = "?"
    #: How the route follower steers to the next waypoint for this resolver: "leg" (back onto the
    #: leg, cross-track) or "direct" (straight at the waypoint, as the paper does).
    route_mode = "leg"
    state_type: Any = NoState  # a Batch dataclass with a classmethod initial(e)
    #: How fast its zones grow with prediction time, m/s per m/s of their intruder's speed (what a
    #: prefilter of the traffic must allow for).
    growth_of_speed = 0.0

    def __init__(self, params: ResolverParams | None = None):
        self.params = params or ResolverParams()
        #: The design constants given to the constructor (its keyword arguments besides ``params``),
        #: as they were given: what a tuning study reports. A subclass with constants sets it in its
        #: ``__init__``.
        self.options: dict[str, Any] = {}

    def with_params(self, params: ResolverParams) -> BatchResolver:
        """The same resolver (same class, same design constants and what was built from them) with other
        ``params``: a shallow copy, cheap enough for every step of a batch whose rows come and go."""
        clone = copy.copy(self)
        clone.params = params
        return clone

    def without_margin(self) -> BatchResolver:
        """The same resolver with the protected zones themselves: no margin and no vertical semi-axis
        (the volume a loss of separation is counted in), every other setting and design constant kept
        (the daemon's test of a real conflict)."""
        return self.with_params(dataclasses.replace(self.params, margin_m=0.0, r3_m=math.inf))

    def initial_state(self, e: int = 1):
        return self.state_type.initial(e)

    def decide_batch(self, own: OwnshipKinematics, traffic: Traffic, route: RouteTarget, state):
        raise NotImplementedError

    def decide(self, own: OwnshipKinematics, traffic: Traffic, route: RouteTarget, state=None):
        """One ownship: ``own``/``route`` fields without the batch axis, ``traffic`` (N, ...).

        ``traffic.valid`` may be omitted (None): all N intruders are real."""
        own_b = OwnshipKinematics.one(*own._values())
        valid = traffic.valid if traffic.valid is not None else np.ones(np.shape(traffic.alt_m), bool)
        traffic_b = Traffic.one(traffic.position_ne_m, traffic.alt_m, traffic.velocity_ne_m_s, traffic.climb_m_s,
                                valid)
        if traffic.turn_rate_rad_s is not None:
            traffic_b = dataclasses.replace(traffic_b, turn_rate_rad_s=np.asarray(traffic.turn_rate_rad_s)[None])
        if traffic.vertical_sense is not None:
            traffic_b = dataclasses.replace(traffic_b, vertical_sense=np.asarray(traffic.vertical_sense)[None])
        next_heading = route.next_heading_rad if route.next_heading_rad is not None else np.nan
        route_b = RouteTarget.one(route.desired_heading_rad, route.waypoint_ne_m, next_heading)
        d, state = self.decide_batch(own_b, traffic_b, route_b, state if state is not None else self.initial_state(1))
        aim = None if np.isnan(d.aim_ne_m[0]).any() else (float(d.aim_ne_m[0, 0]), float(d.aim_ne_m[0, 1]))
        alt = None if np.isnan(d.alt_m[0]) else float(d.alt_m[0])
        return Decision(float(d.heading_rad[0]), bool(d.avoiding[0]), int(d.threat_index[0]), aim, alt), state


class NoneResolver(BatchResolver):
    """Flies the route and ignores traffic: the baseline."""

    name = "none"

    def decide_batch(self, own, traffic, route, state):
        return Decisions.follow_route(route), state

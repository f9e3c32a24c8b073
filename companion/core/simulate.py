"""Fast-time closed loop: scenarios flown by vehicle models under a resolver.

Theory of operation
-------------------
Time starts at 0 with each ownship at its start position, level at cruise
speed, headed for its first waypoint; intruders fly their constant velocity,
or along their track (:mod:`companion.core.tracks`: padded arrays over
encounters and intruders, interpolated in one call per step; the resolver
sees each intruder's position and its segment's velocity).
Each step the route follower gives the route's heading, the resolver turns it
into a decision from the traffic at that instant, and the vehicle model flies
the setpoint for one step. An encounter stops when its ownship is within
``REACHED_M`` of the final waypoint or at its time limit.

Equipped intruders (``equipped = true``) are flown like ownships: each is an
extra row of the batch (an "agent" row after the E ownship rows), with its own
vehicle model, a route that is the straight line along its initial velocity,
far ahead, and an altitude setpoint that keeps its climb rate. Every row sees
the same instant's true states: an ownship row sees its intruders (equipped
ones where their rows are), an agent row sees its encounter's ownship (one
extra traffic slot) and the other intruders, not itself. Encounters without
equipped intruders are batched apart and flown by exactly the arithmetic they
always were.

Sensing. Without a ``sensor`` the resolver sees every intruder's true state at every step.
With one (:mod:`companion.core.sensing`) it sees what the daemon would: each intruder is
reported ``rate_hz`` times a second (report ``j`` at ``j / rate_hz``, delivered at the first
step at or after it) with the state ``latency_s`` old, noise and losses drawn from the
encounter's own generator (:func:`companion.core.sensing.encounter_generator`: the sensor's
seed and the encounter's id, as sim_bridge draws them), into the daemon's own tracker
(:class:`companion.core.tracking.TrackBank`, a row per encounter, a slot per intruder: the
same order, jump, smoothing and expiry rules), and the resolver takes the tracks dead-reckoned
to the step. The trace then holds the reports and the believed tracks beside the truth. An
equipped intruder's own row sees the truth.

Encounters that share a resolver, sensor and time step are flown in lockstep (their zones,
detection ranges and look-aheads being per-row arrays when they differ)
as one batch (arrays over encounters), which is what makes the evaluation
fast; the outcome of each is the same as flying it alone. The resolver takes the active rows about
:data:`RESOLVE_SLOTS` rows x intruder slots at a time: fewer calls cost less Python, but its arrays
over rows, slots, path segments and headings outgrow the caches in much larger ones. Deterministic: no
clocks, no randomness, no I/O. Over 400 lines: the one lockstep loop carries ownships, equipped
intruders and the sensed world together, so that every encounter is flown by the same arithmetic.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import cast

import numpy as np

from companion.core import sensing
from companion.core.geometry import bearing, wrap_angle
from companion.core.resolvers import (
    OwnshipKinematics,
    ResolverParams,
    RouteTarget,
    Traffic,
    agreed_vertical_senses,
    make_resolver,
)
from companion.core.route import Routes, pad_to_longest
from companion.core.tracking import DEFAULT_STALE_S, VELOCITY, TrackBank
from companion.core.tracks import Tracks, pad_tracks
from companion.core.vehicle import (
    ALTITUDE_GAIN_1_S,
    Setpoint,
    VehicleLimits,
    VehicleState,
    level_flight_state,
    step_arrays,
)

REACHED_M = 30.0
#: Rows times intruder slots per resolver call (see the loop): a batch of 2048 one-intruder encounters
#: in four calls (straight encounters: 185 encounters per CPU second at 1024, 370 at 8192, 260 at 16384
#: in batches of 2048-4096, with evaluate's allocator settings).
RESOLVE_SLOTS = 8192
#: Without a sensor, a tracked intruder's turn rate is its course change over the last this many
#: seconds (what a tracker sees: no look into its future).
TURN_WINDOW_S = 4.0


@dataclass(frozen=True)
class Trace:
    """One run, a row per time step from t = 0."""

    t_s: np.ndarray  # (T,)
    own_nea_m: np.ndarray  # (T, 3) north, east, altitude
    own_heading_rad: np.ndarray  # (T,)
    intruder_nea_m: np.ndarray  # (T, N, 3)
    avoiding: np.ndarray  # (T,) bool: the decision taken at that row departs from the route
    aim_ne_m: np.ndarray  # (T, 2) contact point aimed at, NaN when none
    reached: bool
    dt_s: float
    #: (T, N) bool: an equipped intruder's decision departs from its route; None when none is equipped.
    intruder_avoiding: np.ndarray | None = None
    #: With a sensor: (T, N, 3) the last report heard at each step (NaN: none), its velocity (north,
    #: east, up), and the track the resolver believed at each step (NaN: no track); None without one.
    reported_nea_m: np.ndarray | None = None
    reported_velocity_m_s: np.ndarray | None = None
    believed_nea_m: np.ndarray | None = None


def simulate(scenario, resolver_name: str | None = None) -> Trace:
    """Fly one scenario (a :class:`companion.config.scenario.Scenario`) with the named resolver."""
    return simulate_batch([scenario], resolver_name)[0]


def simulate_batch(scenarios, resolver_name: str | None = None, route_lookahead_m: float = 400.0,
                   heard: bool = True, **resolver_options) -> list[Trace]:
    """Fly scenarios in lockstep; groups of the same resolver, time step and sensor share one batch
    (zone sizes, margins, detection range and look-ahead may differ: they are per-row arrays).

    ``heard=False`` leaves what was reported and believed out of the traces of sensed encounters
    (their ``reported_*`` and ``believed_nea_m`` are None): outcomes do not need them, and writing
    three arrays a step of every intruder costs fast time a sixth of its run.

    ``route_lookahead_m`` and ``resolver_options`` (the resolver's design constants)
    are for tuning studies; the defaults are the measured choices of docs/resolver.md."""
    groups: dict[tuple, list[int]] = {}
    for i, s in enumerate(scenarios):
        name = resolver_name or s.resolver.mode
        equipped = any(intr.equipped for intr in s.intruders)
        sensor = None if s.sensor is None else dataclasses.replace(s.sensor, seed=0)  # a stream per encounter
        groups.setdefault((name, s.simulation.dt_s, equipped, sensor), []).append(i)
    traces: list[Trace | None] = [None] * len(scenarios)
    for (name, dt, _, _), members in groups.items():
        resolver = make_resolver(name, scenarios[members[0]].resolver_params(), **resolver_options)
        for i, trace in zip(members, _fly(resolver, dt, [scenarios[i] for i in members], route_lookahead_m, heard)):
            traces[i] = trace
    return cast("list[Trace]", traces)  # every slot filled: each scenario is in one group


def _where_state(mask, new: VehicleState, old: VehicleState) -> VehicleState:
    return VehicleState(*(np.where(mask, getattr(new, f), getattr(old, f)) for f in VehicleState.__slots__))


def _intruder_states(p0, v, tracks: tuple[Tracks, np.ndarray] | None, t: float):
    """Positions and velocities ``(E, N, 3)`` of the intruders at time ``t``: constant-velocity ones
    as ever, tracked ones (``tracks``: their tracks and which are tracked) along their tracks
    (position and segment velocity)."""
    if tracks is None:
        return p0 + v * t, v
    along_tracks, tracked = tracks
    along, velocity = along_tracks.state(t)
    return np.where(tracked[..., None], along, p0 + v * t), np.where(tracked[..., None], velocity, v)


def _agent_traffic(pos, vel, state: VehicleState, owner, slot, valid) -> Traffic:
    """The traffic of every row (ownships, then agents) when some intruders are equipped: the
    intruders' positions ``pos`` and velocities ``vel`` (E, N, 3) with the equipped ones replaced by
    their rows' true states, plus one slot for the encounter's ownship (seen by its agents only)."""
    e = pos.shape[0]
    true = np.stack([np.asarray(state.north_m), np.asarray(state.east_m), np.asarray(state.alt_m)], axis=-1)
    true_v = np.stack([np.asarray(state.velocity_north_m_s), np.asarray(state.velocity_east_m_s),
                       np.asarray(state.velocity_up_m_s)], axis=-1)
    pos, vel = pos.copy(), vel.copy()
    pos[owner, slot], vel[owner, slot] = true[e:], true_v[e:]
    rows_of = np.concatenate([np.arange(e), owner])
    all_pos = np.concatenate([pos[rows_of], true[rows_of][:, None]], axis=1)  # (R, N + 1, 3)
    all_vel = np.concatenate([vel[rows_of], true_v[rows_of][:, None]], axis=1)
    all_valid = np.concatenate([valid[rows_of], np.zeros((len(rows_of), 1), bool)], axis=1)
    agents = np.arange(e, len(rows_of))
    all_valid[agents, slot] = False  # not itself
    all_valid[agents, -1] = True  # its ownship
    return Traffic(all_pos[..., :2], all_pos[..., 2], all_vel[..., :2], all_vel[..., 2], all_valid)


def _vertical_senses(scenarios, agents, n: int) -> np.ndarray | None:
    """The agreed vertical senses (:func:`~companion.core.resolvers.agreed_vertical_senses`) of every row's
    traffic slots, as :func:`_agent_traffic` lays them out (an agent row's last slot: its ownship); None when
    nothing is agreed. In fast time an intruder is a UAV that may run this resolver when it is equipped; the
    ownship, to its agents, always is (one address each: the ownship's ``icao``, or none)."""
    if not agents:
        return None

    def address(icao):
        return -1 if icao is None else int(icao, 16)

    # Each encounter's intruder slots (addresses, which are UAVs), padded to n, and its ownship's address.
    slots = [([address(x.icao) for x in s.intruders] + [-1] * (n - len(s.intruders)),
              [x.equipped for x in s.intruders] + [False] * (n - len(s.intruders)), s.ownship.icao) for s in scenarios]
    rows = [agreed_vertical_senses(None if own is None else address(own), addresses + [-1], uav + [False])
            for addresses, uav, own in slots]  # an ownship row's last slot: nothing (its own)
    rows += [agreed_vertical_senses(address(intr.icao), slots[i][0] + [address(slots[i][2])], slots[i][1] + [True])
             for i, _, intr in agents]
    senses = np.array(rows)
    return senses if senses.any() else None


def _ownships_see(traffic: Traffic, believed: Traffic) -> Traffic:
    """``traffic`` of every row with the ownship rows' intruders replaced by their believed tracks."""
    e, n = believed.alt_m.shape
    arrays = {}
    for name in ("position_ne_m", "alt_m", "velocity_ne_m_s", "climb_m_s", "valid", "turn_rate_rad_s"):
        mine = getattr(traffic, name)
        a = np.zeros(traffic.alt_m.shape) if mine is None else np.array(mine)  # the agents' own: not known
        a[:e, :n] = getattr(believed, name)
        arrays[name] = a
    return Traffic(**arrays)


class _Receiver:
    """What the ownships of a batch hear of their intruders: reports into the daemon's tracker."""

    #: Reports drawn ahead at a time: one generator call per encounter per block instead of per report.
    BLOCK = 32

    def __init__(self, scenarios, n: int, steps: int, record: bool):
        self.sensor = scenarios[0].sensor  # one group: the same sensor but for its seed
        self.generators = [sensing.encounter_generator(s.sensor.seed, s.id) for s in scenarios]
        self.widths = [len(s.intruders) for s in scenarios]
        self._draws = np.zeros((self.BLOCK, len(scenarios), n, sensing.DRAWS))
        self._drawn = self.BLOCK  # reports of the block taken
        self.bank = TrackBank(len(scenarios), n, DEFAULT_STALE_S)
        # A row per step, written as the loop reaches it (most batches end well before their longest time
        # limit: the rest is never touched, so never paged in); none when not ``record``.
        self.record = record
        shape = (steps, len(scenarios), n, 3) if record else (0, len(scenarios), n, 3)
        self.reported, self.reported_velocity, self.believed = (np.empty(shape) for _ in range(3))
        self._next = 0  # the next report's index: report j is at j / rate_hz

    def due(self, k: int, t: float) -> list[float]:
        """The times of the reports heard at step ``k`` (time ``t``) and not yet taken; none recorded yet."""
        if self.record:
            self.reported[k] = np.nan
            self.reported_velocity[k] = np.nan
        period = 1.0 / self.sensor.rate_hz
        times = []
        while self._next * period <= t + 1e-9:
            times.append(self._next * period)
            self._next += 1
        return times

    def hear(self, k: int, t_report: float, position, velocity, listening) -> None:
        """One report of every intruder (true states ``latency_s`` old, ``(E, N, 3)``) where ``listening``."""
        if self._drawn == self.BLOCK:
            for i, (generator, width) in enumerate(zip(self.generators, self.widths)):
                # Every encounter, listening or not: its stream is its own, report after report.
                self._draws[:, i, :width] = sensing.draws(generator, width, self.BLOCK)
            self._drawn = 0
        draws = self._draws[self._drawn]
        self._drawn += 1
        reported_position, reported_velocity, lost = sensing.sense(self.sensor, position, velocity, draws)
        rows, slots = np.nonzero(listening & ~lost)
        heard_position, heard_velocity = reported_position[rows, slots], reported_velocity[rows, slots]
        self.bank.update(rows, slots, heard_position, heard_velocity, np.full(len(rows), VELOCITY),
                         np.full(len(rows), t_report - self.sensor.latency_s), ~self.bank.live[rows, slots],
                         self.sensor.reported_nacp, self.sensor.reported_nacv)
        if self.record:
            self.reported[k, rows, slots] = heard_position
            self.reported_velocity[k, rows, slots] = heard_velocity

    def tracks(self, k: int, t: float, valid) -> Traffic:
        """The tracks of every ownship row dead-reckoned to ``t`` (after expiry), as the resolver takes them."""
        self.bank.expire(t)
        position, velocity, _, live = self.bank.project(t)
        if self.record:
            self.believed[k] = np.where(live[..., None], position, np.nan)
        return Traffic(position[..., :2], position[..., 2], velocity[..., :2], velocity[..., 2], live & valid,
                       np.where(live, self.bank.turn_rate_rad_s, 0.0))


def _fly(resolver, dt: float, scenarios, route_lookahead_m: float, heard: bool = True) -> list[Trace]:
    e = len(scenarios)
    owns = [s.ownship for s in scenarios]
    # Equipped intruders: agent rows e, e + 1, ... of the batch; owner/slot: their encounter and slot.
    agents = [(i, j, intr) for i, s in enumerate(scenarios) for j, intr in enumerate(s.intruders) if intr.equipped]
    q = len(agents)
    owner = np.array([i for i, _, _ in agents], int)
    slot = np.array([j for _, j, _ in agents], int)
    models = [o.evaluation_model() for o in owns] + [intr.evaluation_model(owns[i]) for i, _, intr in agents]
    limits = VehicleLimits.stack([m.limits() for m in models])
    speed = np.asarray(limits.speed_m_s).astype(float)
    turn_rate = limits.turn_rate_limit_rad_s().astype(float)
    turn_radius = speed / turn_rate
    limit_steps = np.array([math.ceil(s.time_limit_s() / dt) + 1 for s in scenarios])
    steps = int(limit_steps.max())
    starts = [(o.north_m, o.east_m) for o in owns]
    waypoint_lists = [[(w.north_m, w.east_m) for w in o.waypoints] for o in owns]
    for a, (i, _, intr) in enumerate(agents):
        # Its route: the line along its initial velocity, further than it can fly in the time limit.
        ahead = 2.0 * speed[e + a] * limit_steps[i] * dt + 10_000.0
        track = math.atan2(intr.velocity_east_m_s, intr.velocity_north_m_s)
        starts.append((intr.north_m, intr.east_m))
        waypoint_lists.append([(intr.north_m + ahead * math.cos(track), intr.east_m + ahead * math.sin(track))])
    routes = Routes.from_lists(starts, waypoint_lists, mode=resolver.route_mode, lookahead_m=route_lookahead_m)
    wp_alt = pad_to_longest([[w.alt_m for w in o.waypoints] for o in owns] + [[intr.alt_m] for _, _, intr in agents])
    final = np.array([[o.waypoints[-1].north_m, o.waypoints[-1].east_m, o.waypoints[-1].alt_m] for o in owns])
    # An agent keeps its climb rate: the altitude hold chases a setpoint 1 / gain seconds ahead of the ramp.
    agent_alt0 = np.array([intr.alt_m for _, _, intr in agents], float)
    agent_climb = np.array([intr.velocity_up_m_s for _, _, intr in agents], float)

    n = max(1, max(len(s.intruders) for s in scenarios))
    p0 = np.zeros((e, n, 3))
    v = np.zeros((e, n, 3))
    valid = np.zeros((e, n), bool)
    for i, s in enumerate(scenarios):
        for j, intr in enumerate(s.intruders):
            p0[i, j] = (intr.north_m, intr.east_m, intr.alt_m)
            v[i, j] = (intr.velocity_north_m_s, intr.velocity_east_m_s, intr.velocity_up_m_s)
            valid[i, j] = True
    vel_ne, climb = v[..., :2], v[..., 2]
    senses = _vertical_senses(scenarios, agents, n)
    # Tracked intruders: their (E, N) tracks and which are tracked; None when there are none, which keeps
    # the constant-velocity arithmetic exactly as it was. They are asked at three times that each move on
    # step after step (now, TURN_WINDOW_S ago, a report's), each through its own Tracks (see there).
    track_rows = [s.intruders[j].track_rows() if j < len(s.intruders) else None for s in scenarios for j in range(n)]
    tracks = earlier = heard_at = None
    if any(r is not None for r in track_rows):
        tt, tp, tm = pad_tracks(track_rows)
        times, points, tracked = tt.reshape(e, n, -1), tp.reshape(e, n, -1, 3), tm.reshape(e, n)
        tracks, earlier, heard_at = ((Tracks(times, points), tracked) for _ in range(3))

    r = e + q  # rows: the ownships, then the agents
    first = routes.waypoints_ne_m[:, 0]
    start = routes.start_ne_m
    state = level_flight_state(start[:, 0], start[:, 1],
                               np.array([o.alt_m for o in owns] + list(agent_alt0), dtype=float),
                               np.arctan2(first[:, 1] - start[:, 1], first[:, 0] - start[:, 0]), speed)
    if q:
        state = VehicleState(state.north_m, state.east_m, state.alt_m, state.velocity_north_m_s,
                             state.velocity_east_m_s, np.concatenate([np.zeros(e), agent_climb]), state.heading_rad)
    # The settings of every row (an agent flies its encounter's): one value when all rows share them,
    # else per-row arrays that follow the active rows.
    row_params = [s.resolver_params() for s in scenarios] + [scenarios[i].resolver_params() for i, _, _ in agents]
    shared = all(p == row_params[0] for p in row_params)
    if not shared:
        resolver = resolver.with_params(ResolverParams.stack(row_params))
    elif resolver.params != row_params[0]:
        resolver = resolver.with_params(row_params[0])
    resolver_state = resolver.initial_state(r)
    own = np.zeros((steps, r, 3))
    heading = np.zeros((steps, r))
    avoiding = np.zeros((steps, r), bool)
    aim = np.empty((steps, r, 2))  # a row per step, NaN when the loop reaches it (see _Receiver)
    index = np.zeros(r, int)
    active = np.ones(r, bool)
    reached = np.zeros(e, bool)
    rows_used = np.zeros(e, int)
    rows_all = np.arange(r)
    receiver = None if scenarios[0].sensor is None else _Receiver(scenarios, n, steps, heard)
    # With sensing, an equipped intruder is reported from where its row was when the report's state was true.
    own_velocity = np.zeros((steps, r, 3)) if receiver is not None and q else None
    # Tracked intruders' true positions, step by step (the trace's: found once, as the loop goes).
    truth = np.zeros((steps, e, n, 3)) if tracks is not None else None
    for k in range(steps):
        t = k * dt
        own[k, :, 0], own[k, :, 1], own[k, :, 2] = state.north_m, state.east_m, state.alt_m
        if q or tracks is not None:
            intr_pos, intr_vel = _intruder_states(p0, v, tracks, t)
            if truth is not None:
                truth[k] = intr_pos
        if own_velocity is not None:
            own_velocity[k] = np.stack([state.velocity_north_m_s, state.velocity_east_m_s, state.velocity_up_m_s], -1)
        heading[k] = state.heading_rad
        aim[k] = np.nan
        rows_used[active[:e]] = k + 1
        pos = np.stack([state.north_m, state.east_m], axis=-1)
        arrived = active[:e] & (np.linalg.norm(own[k, :e] - final, axis=1) <= REACHED_M)
        reached |= arrived
        active[:e] &= ~arrived & (k < limit_steps - 1)
        active[e:] = active[owner]  # an agent flies while its encounter does
        believed = None  # heard and tracked before the loop may end: the trace's last row has its tracks
        if receiver is not None:
            for t_report in receiver.due(k, t):
                then_s = max(0.0, t_report - receiver.sensor.latency_s)
                seen_pos, seen_vel = _intruder_states(p0, v, heard_at, then_s)
                if own_velocity is not None:
                    then = min(k, math.floor(then_s / dt + 1e-9))
                    seen_pos, seen_vel = seen_pos.copy(), seen_vel.copy()
                    seen_pos[owner, slot], seen_vel[owner, slot] = own[then, e:], own_velocity[then, e:]
                receiver.hear(k, t_report, seen_pos, seen_vel, valid & active[:e, None])
            believed = receiver.tracks(k, t, valid)
        if not active.any():
            break
        act = np.flatnonzero(active)
        index = np.where(active, routes.advance(pos, index, turn_radius), index)
        # The batch state holds (E,) arrays (np.asarray only tells the type checker so; it copies nothing).
        heading_now, alt_now, climb_now = (np.asarray(x) for x in (state.heading_rad, state.alt_m,
                                                                     state.velocity_up_m_s))
        desired = routes.heading(pos, heading_now, index, turn_radius)
        # The altitude each row's route flies at (an agent's: its climb held), left by vertical resolutions.
        alt_setpoint = wp_alt[rows_all, index]
        if q:
            alt_setpoint[e:] = agent_alt0 + agent_climb * (t + 1.0 / ALTITUDE_GAIN_1_S)
        # Built whole, then the active rows taken: no copies while every row flies (take returns it whole).
        kin = OwnshipKinematics(pos, alt_now, np.stack([state.velocity_north_m_s, state.velocity_east_m_s], axis=-1),
                                climb_now, heading_now, speed, turn_rate, alt_setpoint.copy()).take(act)
        if q:
            traffic = _agent_traffic(intr_pos, intr_vel, state, owner, slot, valid)
            if believed is not None:
                traffic = _ownships_see(traffic, believed)
            traffic = traffic.take(act)
        elif believed is not None:
            traffic = believed.take(act)
        elif tracks is None:
            traffic = Traffic(p0[act, :, :2] + vel_ne[act] * t, p0[act, :, 2] + climb[act] * t, vel_ne[act],
                              climb[act], valid[act])
        else:  # every row (the tracks are asked whole, not copied row by row), then the active ones
            _, earlier_vel = _intruder_states(p0, v, earlier, max(0.0, t - TURN_WINDOW_S))
            turn = wrap_angle(bearing(intr_vel[..., :2]) - bearing(earlier_vel[..., :2])) / TURN_WINDOW_S
            traffic = Traffic(intr_pos[..., :2], intr_pos[..., 2], intr_vel[..., :2], intr_vel[..., 2], valid,
                              turn).take(act)
        if senses is not None:
            traffic = dataclasses.replace(traffic, vertical_sense=senses[act])
        route = RouteTarget(desired, routes.waypoints_ne_m[rows_all, index], routes.next_heading(index)).take(act)
        course = np.array(desired)
        # Fewer rows per call when they have many intruder slots (RESOLVE_SLOTS: the module docstring).
        chunk = max(1, RESOLVE_SLOTS // traffic.slots)
        for c in range(0, len(act), chunk):
            part = np.arange(c, min(c + chunk, len(act)))
            rows = act[part]
            deciding = resolver if shared else resolver.with_params(resolver.params.take(rows))
            decision, new_state = deciding.decide_batch(kin.take(part), traffic.take(part), route.take(part),
                                                        resolver_state.take(rows))
            resolver_state = resolver_state.put(rows, new_state)
            avoiding[k, rows] = decision.avoiding
            aim[k, rows] = decision.aim_ne_m
            course[rows] = decision.heading_rad
            alt_setpoint[rows] = np.where(np.isnan(decision.alt_m), alt_setpoint[rows], decision.alt_m)
        new = step_arrays(state, Setpoint(course, speed, alt_setpoint), limits, dt)
        state = new if act.size == r else _where_state(active, new, state)

    traces = []
    t_all = np.arange(steps) * dt
    for i, s in enumerate(scenarios):
        rows = rows_used[i]
        m = len(s.intruders)
        t_s = t_all[:rows]
        if truth is not None:
            intr = truth[:rows, i, :m].copy()
        else:
            intr = p0[i, None, :m] + t_s[:, None, None] * v[i, None, :m]
        intruder_avoiding = None
        mine = np.flatnonzero(owner == i)
        if mine.size:  # equipped intruders: their true (manoeuvring) positions, from their rows
            intr[:, slot[mine]] = own[:rows, e + mine]
            intruder_avoiding = np.zeros((rows, m), bool)
            intruder_avoiding[:, slot[mine]] = avoiding[:rows, e + mine]
        sensed: tuple[np.ndarray | None, ...] = (None,) * 3
        if receiver is not None and heard:
            sensed = tuple(a[:rows, i, :m].copy() for a in (receiver.reported, receiver.reported_velocity,
                                                           receiver.believed))
        traces.append(Trace(t_s, own[:rows, i].copy(), heading[:rows, i].copy(), intr, avoiding[:rows, i].copy(),
                            aim[:rows, i].copy(), bool(reached[i]), dt, intruder_avoiding, *sensed))
    return traces

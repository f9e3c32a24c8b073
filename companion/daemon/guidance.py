"""Guidance: the MONITOR -> AVOID -> REJOIN -> MONITOR state machine around a resolver. Pure.

Theory of operation
-------------------
:class:`Guidance` is told what the autopilot reports (its mode from HEARTBEAT, the
mission and the current item, command acks) and, at every decision, the ownship fix and
the traffic projected to that time; it returns the records to send. Time is the
autopilot's clock in seconds, passed in; there are no sockets and no clocks here.

Route. The route judged is the leg the autopilot flies, and the rest of the mission after it; the leg
moves on as the vehicle passes its waypoint (:mod:`companion.daemon.guidance_route`).

Phases.

* **MONITOR** (vehicle in AUTO, flying the mission): every decision runs the resolver on
  the route heading. When it says ``avoiding`` (the route heading is unsafe) the vehicle
  is switched to GUIDED (one DO_SET_MODE) and the resolved heading is commanded at once.
* **AVOID**: the resolved heading is commanded at least every ``command_period_s`` (4 Hz
  by default), sooner when it changes by more than ``heading_deadband_deg`` or a new
  report of the threat arrives, never more often than ``min_command_interval_s``.
  Copter: SET_POSITION_TARGET_GLOBAL_INT with a NED velocity along the heading at
  cruise speed, a climb towards the leg's altitude and the yaw (ArduCopter stops after
  3 s without a new one). Plane: MAV_CMD_GUIDED_CHANGE_HEADING (43002, course over
  ground, with the centripetal acceleration the turn-rate limit allows) as COMMAND_INT;
  if the autopilot answers UNSUPPORTED, MAV_CMD_DO_REPOSITION to a point
  ``reposition_distance_m`` ahead along the heading instead (ArduPlane ignores the
  horizontal part of SET_POSITION_TARGET_GLOBAL_INT). When the resolver has said
  "clear" for ``clear_hold_s`` without a break, REJOIN.
* **REJOIN**: MISSION_SET_CURRENT to the item of the leg being flown, then DO_SET_MODE
  AUTO (once); when the heartbeat shows AUTO, MONITOR again. For ``reentry_guard_s`` after the
  return, and on while the resolver keeps seeing a conflict, the vehicle is taken again only when
  the route is blocked by the zone *without its margin*, for ``reentry_confirm_s``: the margin is
  what noisy reports wander across, and a wander must not cost another GUIDED entry (flapping);
  the protected zone itself is still defended. A conflict after that is acted on at once.
* **STOOD_DOWN**: someone else changed the mode while we were avoiding (a pilot, RTL,
  a failsafe, ArduPilot's own AVOID_ADSB), or the autopilot refused GUIDED/AUTO
  ``mode_retries`` times. We send nothing but reports until the vehicle is in AUTO and the
  resolver has been clear for ``clear_hold_s``; then MONITOR again. A stand-down that
  leaves the vehicle in our GUIDED (a refused AUTO or heading) first asks for HOLD, so
  that nothing is left flying a target nobody updates (PX4: a setpoint stream).

Hand-overs we were party to. Two stand-downs are not the end of our part:

* ArduPilot's own avoidance (AVOID_ADSB) took the vehicle from our GUIDED; with
  AVD_F_RCVRY = 1 it later puts it back into the mode it took it from, GUIDED, where
  nobody steers it (a copter hovered there with the mission abandoned). When GUIDED comes
  back straight from AVOID_ADSB, we take the vehicle up again.
* The autopilot's failsafe took the vehicle while we were silent (PX4 holds when
  setpoints stop for COM_OF_LOSS_T: a stalled daemon, a cut link). If it is still in
  that mode (HOLD) when we are back, we take it up again.

Taking it up again, at the next decision on a fresh fix: GUIDED given back by ArduPilot's
avoidance goes back to AUTO at the leg's item, and the conflict is left to ArduPilot (STOOD_DOWN
once AUTO is back, MONITOR when clear for ``clear_hold_s``): steering again, or taking GUIDED
again from AUTO, fights it (beside ArduCopter that flipped GUIDED <-> AVOID_ADSB three to five
times in one conflict); after our silence the situation
is judged from scratch: a conflict is avoided (GUIDED is asked for only if the vehicle is not
in it; no new GUIDED entry is counted when it is), no conflict hands the vehicle back to AUTO
at the leg's item. Any other mode (a pilot's choice) ends our part, as above.

PX4 (``autopilot = "px4"``). GUIDED is OFFBOARD and AUTO is MISSION (DO_SET_MODE with the main
mode in param2 and the sub mode in param3); every vehicle is steered with the copter's velocity
and yaw setpoint (PX4 flies a fixed-wing's velocity setpoint as a course and a climb rate), and
mission item 0 is the first item to fly rather than home. The link streams the setpoint, since
PX4 leaves OFFBOARD when setpoints stop for longer than COM_OF_LOSS_T.

Refusals. A mode change answered DENIED, TEMPORARILY_REJECTED or FAILED is sent again after
:data:`RETRY_BACKOFF_S`, doubling each time (0.5, 1, 2 s); one neither answered nor seen in the
heartbeat after ``mode_timeout_s`` is sent again too; the ``mode_retries``-th failure stands down.
A plane's heading command (GUIDED_CHANGE_HEADING or DO_REPOSITION) refused in GUIDED pauses the
commands for the same backoff, and ``mode_retries`` refusals in a row stand down. A heading
command without an ack is not a refusal: the next one follows within ``command_period_s`` anyway.

Silence and exit. While the autopilot is silent, or the daemon itself stalled, nothing is decided
(the session does not call :meth:`Guidance.decide`); when it is back, :meth:`Guidance.stale` forgets
the mission state and the resolver's memory, so an avoidance in progress is judged again from
scratch on a fresh fix. :meth:`Guidance.hand_back` gives a vehicle we hold in GUIDED back as
``on_exit`` says: "hold" (default) a mode that keeps position and altitude with no pilot input
(ArduCopter BRAKE, ArduPlane LOITER, PX4 Hold), "loiter" ArduPilot's LOITER (a copter's follows
the throttle stick: without RC it descends), "mission" AUTO at the leg's item, "none" nothing.

So one conflict costs exactly one entry into GUIDED and one return to AUTO. Each phase
change is reported with a STATUSTEXT; a threat being acted on with COLLISION (247) at
``collision_period_s`` and once more with threat level NONE when it is over. Every
decision and event is appended to :attr:`Guidance.events` for the decision log.

Layout. What is not the state machine lives beside it: the route and the records it is judged on in
:mod:`~companion.daemon.guidance_route`, the records sent in :mod:`~companion.daemon.guidance_commands`,
the bookkeeping of the mode asked for (:class:`~companion.daemon.pending.PendingMode`), the refusals
and their back-off (:class:`~companion.daemon.pending.Refusals`), the hand-overs and the re-entry guard
as small values in :mod:`~companion.daemon.pending`. The state machine itself stays in this one file
(some 690 lines, 100 of them this docstring, most of the rest the transitions): every handler
(heartbeat, ack, decision, silence, exit) reads and moves the same phase, pending mode and hand-over,
and a transition split from the others would be read out of order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from companion.core import frames
from companion.core.geometry import wrap_angle
from companion.core.resolvers import BatchResolver, OwnshipKinematics, RouteTarget
from companion.daemon import guidance_commands as commands
from companion.daemon.guidance_route import Leg, OwnshipFix, RouteItem, build_leg, route_target
from companion.daemon.pending import RETRY_BACKOFF_S, Handover, PendingMode, ReentryGuard, Refusals
from companion.daemon.traffic import TrafficSnapshot, track_label, within_reach
from companion.protocol import CommandLong, MissionSetCurrent, StatusText
from companion.protocol import constants as C
from companion.protocol.autopilots import autopilot

__all__ = ["HANDOVER_AUTOPILOT_AVOIDANCE", "HANDOVER_OUR_SILENCE", "MAX_RESOLVER_TRACKS", "ON_EXIT", "RETRY_BACKOFF_S",
           "SETPOINT_LAPSE_S", "Guidance", "GuidanceConfig", "Leg", "OwnshipFix", "Phase", "RouteItem"]

#: The resolver weighs at most this many tracks (the nearest of those within reach): its cost grows
#: with the count, and a decision must stay within a few milliseconds whatever the sky holds.
MAX_RESOLVER_TRACKS = 32
REFUSED = frozenset({C.MAV_RESULT_DENIED, C.MAV_RESULT_TEMPORARILY_REJECTED, C.MAV_RESULT_FAILED})
HEADING_COMMANDS = frozenset({C.MAV_CMD_GUIDED_CHANGE_HEADING, C.MAV_CMD_DO_REPOSITION})
ON_EXIT = ("hold", "mission", "loiter", "none")
#: Why we stood down, when it was a hand-over we were party to (see "Hand-overs" in the module docstring):
#: the autopilot's own avoidance took the vehicle from GUIDED, or the autopilot's failsafe took it while we
#: were silent (the link, or the daemon itself stalled).
HANDOVER_AUTOPILOT_AVOIDANCE = "autopilot_avoidance"
HANDOVER_OUR_SILENCE = "our_silence"
#: PX4: our setpoints had stopped for this long (autopilot time) when Hold came: PX4's offboard-loss failsafe
#: (COM_OF_LOSS_T, 1 s by default), not a pilot's choice. Commands go at 4 Hz while we steer.
SETPOINT_LAPSE_S = 0.5


class Phase(str, Enum):
    MONITOR = "MONITOR"
    AVOID = "AVOID"
    REJOIN = "REJOIN"
    STOOD_DOWN = "STOOD_DOWN"


@dataclass(frozen=True, kw_only=True)
class GuidanceConfig:
    vehicle: str  # "plane" or "copter"
    speed_m_s: float
    turn_rate_rad_s: float  # the turn-rate limit at that speed
    max_climb_rate_m_s: float = 3.0
    command_period_s: float = 0.25
    min_command_interval_s: float = 0.05
    heading_deadband_deg: float = 2.0
    clear_hold_s: float = 2.0
    reentry_guard_s: float = 15.0
    reentry_confirm_s: float = 2.0
    mode_timeout_s: float = 2.0
    mode_retries: int = 3
    collision_period_s: float = 1.0
    plane_command: str = "change_heading"  # or "reposition"
    reposition_distance_m: float | None = None  # None: 30 s of flight, at least 400 m
    route_lookahead_m: float = 400.0
    autopilot: str = "ardupilot"  # or "px4"
    on_exit: str = "hold"  # one of ON_EXIT (see hand_back)

    @property
    def turn_radius_m(self) -> float:
        return self.speed_m_s / self.turn_rate_rad_s


class Guidance:
    """See the module docstring. ``origin`` is the local frame's origin (for lat/lon commands)."""

    def __init__(self, config: GuidanceConfig, resolver, origin: frames.Origin, target_system: int = 1,
                 target_component: int = 1):
        self.config = config
        self.resolver = resolver
        self.resolver_state = resolver.initial_state()
        self.origin = origin
        self.target_system, self.target_component = target_system, target_component
        self.autopilot = autopilot(config.autopilot, config.vehicle)
        self.modes = self.autopilot.modes
        # what the autopilot says
        self.phase = Phase.MONITOR
        self.mode: int | None = None
        self.armed = False
        self.mission: list[RouteItem] = []
        self.jumps: dict[int, int] = {}
        self.current_seq: int | None = None
        self.mission_active = False
        self.last_fix: OwnshipFix | None = None
        self._last_snapshot: TrafficSnapshot | None = None
        # the route judged
        self.leg: Leg | None = None
        self._leg_from_vehicle = False  # the next leg starts where the vehicle is (see guidance_route)
        # the record
        self.events: list[dict] = []
        self.guided_entries = 0
        self.auto_returns = 0
        # the conflict acted on
        self._threat: tuple | None = None
        self._threat_label = ""
        self._clear_since_s: float | None = None  # the resolver has said "clear" since
        self._last_collision_s = -math.inf
        # what we asked for, and what was refused
        self._pending = PendingMode()
        self._guided_seen = False  # the GUIDED we asked for (AVOID) is in the heartbeat
        self._refusals = Refusals()  # a plane's heading commands
        # the commands that steer
        self.plane_command = config.plane_command
        self._last_command_s = -math.inf
        self._last_command_heading: float | None = None
        # the leg (seq) and altitude ArduPlane has been given: sent again when either changes
        self._altitude_sent_for: tuple[int | None, float] | None = None
        self._resolution_alt_m: float | None = None  # the vertical resolution being flown, None: the route's
        # after a return to AUTO, and after a hand-over
        tight = resolver.without_margin() if isinstance(resolver, BatchResolver) else resolver
        self._guard = ReentryGuard(resolver=tight)
        self._handover = Handover()

    # --- what the autopilot says ---------------------------------------------------------

    def set_mission(self, items: list[RouteItem], jumps: dict[int, int] | None = None) -> None:
        """The mission's items with positions (item 0, home, included), in seq order, and its DO_JUMPs
        (the DO_JUMP item's seq -> the seq it jumps to; only those that jump at least once)."""
        self.mission = sorted(items, key=lambda i: i.seq)
        self.jumps = dict(jumps or {})
        self.leg = None

    def on_mission_current(self, seq: int, mission_state: int = 0) -> None:
        """MISSION_CURRENT: the item flown and (MAVLink 2 extension; 0 when not sent) the mission state."""
        self.mission_active = mission_state in (C.MISSION_STATE_ACTIVE, C.MISSION_STATE_UNKNOWN)
        if seq != self.current_seq:
            # Back to an earlier item (a DO_JUMP, or someone set it): the navigator flies there from where the
            # vehicle is, not from the item before it.
            backwards = self.current_seq is not None and seq < self.current_seq
            self.current_seq = seq
            if self.phase == Phase.MONITOR:
                self._leg_from_vehicle = backwards
                self.leg = None  # rebuilt at the next decision, from the previous item (or the vehicle)

    def on_item_reached(self, seq: int) -> None:
        """MISSION_ITEM_REACHED: the navigator has passed ``seq``; the leg moves on before MISSION_CURRENT says so."""
        leg = self.leg
        if leg is not None and leg.seq == seq and int(leg.index[0]) < int(leg.routes.count[0]) - 1:
            leg.index = leg.index + 1

    def on_heartbeat(self, custom_mode: int, armed: bool, now_s: float) -> list:
        previous = self.mode
        self.mode, self.armed = custom_mode, armed
        guided, auto = self.modes["GUIDED"], self.modes["AUTO"]
        out: list = []
        if self.phase == Phase.AVOID:
            if custom_mode == guided:
                if not self._guided_seen:
                    self._guided_seen = True
                    self._pending.settle()
                    self._event(now_s, "guided_confirmed")
            elif custom_mode in (auto, self._pending.entered_from) and not self._guided_seen:
                pass  # our switch is on its way (heartbeats queued behind it may still show where it comes from)
            else:
                if self.autopilot.setpoint_loss_failsafe and self._guided_seen and \
                        now_s - self._last_command_s > SETPOINT_LAPSE_S:
                    # our setpoints had lapsed: whatever stopped us, it noticed
                    self._handover.silent_in_control = True
                out += self._stand_down(now_s, f"mode changed to {self._mode_name(custom_mode)}",
                                        handover=self._handover_kind(custom_mode))
        elif self.phase == Phase.STOOD_DOWN and self._handover.kind is not None and custom_mode != previous:
            if self._handover.kind == HANDOVER_AUTOPILOT_AVOIDANCE and custom_mode == guided \
                    and previous == self.modes["AVOID"]:
                self._handover.take_up = True
                self._event(now_s, "take_up", after=self._handover.kind,
                            text="the autopilot's avoidance put the vehicle back in GUIDED: taking it up again")
            else:
                self._handover.kind, self._handover.take_up = None, False  # a mode someone chose: theirs
        elif self.phase == Phase.REJOIN:
            if custom_mode == auto:
                self._pending.settle()
                self.auto_returns += 1
                self._guard.returned(now_s)
                if self._handover.deferring:  # the autopilot's avoidance keeps this conflict: watched again once clear
                    self._handover.deferring, self._clear_since_s = False, None
                    out += self._set_phase(Phase.STOOD_DOWN, now_s, f"DAA: {self._mode_name(auto)}, "
                                           f"{self._mode_name(self.modes['AVOID'])} keeps this conflict")
                else:
                    out += self._set_phase(Phase.MONITOR, now_s, f"DAA: clear, mission resumed at item {self.current_seq}")
            elif custom_mode == self._pending.entered_from and self._pending.outstanding:
                pass  # our switch is on its way (from a Hold we took up again: PX4's, after our silence)
            elif custom_mode != guided:
                self._handover.deferring = False
                out += self._stand_down(now_s, f"mode changed to {self._mode_name(custom_mode)}",
                                        handover=self._handover_kind(custom_mode))
        return out

    def on_ack(self, command: int, result: int, now_s: float) -> list:
        out: list = []
        if command == C.MAV_CMD_GUIDED_CHANGE_HEADING and result == C.MAV_RESULT_UNSUPPORTED:
            if self.plane_command != "reposition":
                self.plane_command = "reposition"
                self._event(now_s, "fallback_reposition", result=result)
                out.append(self._text("DAA: no GUIDED_CHANGE_HEADING, using DO_REPOSITION", C.MAV_SEVERITY_WARNING))
                self._last_command_s = -math.inf
        elif command in HEADING_COMMANDS and self.phase == Phase.AVOID:
            out += self._heading_ack(result, now_s)
        elif command == C.MAV_CMD_DO_SET_MODE and result != C.MAV_RESULT_ACCEPTED:
            self._event(now_s, "mode_refused", result=result, phase=self.phase.value, attempt=self._pending.tries)
            # a duplicate or late ack is not another refusal; one that counts is sent again after the back-off
            if result in REFUSED and self._pending.refuse(now_s) and self._pending.tries >= self.config.mode_retries:
                wanted = self.modes["GUIDED"] if self.phase == Phase.AVOID else self.modes["AUTO"]
                out += self._stand_down(now_s, f"{self._mode_name(wanted)} refused ({_result_name(result)})")
        return out

    def _heading_ack(self, result: int, now_s: float) -> list:
        refusals = self._refusals
        if result == C.MAV_RESULT_ACCEPTED:
            refusals.accepted()
            return []
        # Commands sent before GUIDED landed are refused by design (ArduPlane: FAILED outside GUIDED),
        # and the acks of commands already in flight repeat the refusal just counted.
        if result not in REFUSED or not refusals.refuse():
            return []
        self._event(now_s, "command_refused", result=result, attempt=refusals.count)
        if refusals.count >= self.config.mode_retries:
            return self._stand_down(now_s, f"heading refused ({_result_name(result)})")
        refusals.back_off(now_s)
        self._last_command_s = -math.inf  # the first command after the pause goes at once
        return []

    def link_lost(self, now_s: float) -> list:
        """The autopilot went silent, or the daemon stalled: nothing is commanded until it is back (then
        :meth:`stale`)."""
        self._event(now_s, "link_lost", phase=self.phase.value)
        if self.phase in (Phase.AVOID, Phase.REJOIN):
            self._handover.silent_in_control = True
        return []

    def _handover_kind(self, custom_mode: int) -> str | None:
        """Whether a mode that took the vehicle from us is a hand-over we were party to (HANDOVER_*)."""
        if custom_mode is not None and custom_mode == self.modes["AVOID"]:
            return HANDOVER_AUTOPILOT_AVOIDANCE
        if self.autopilot.setpoint_loss_failsafe and self._handover.silent_in_control and \
                custom_mode == self.modes["HOLD"]:
            return HANDOVER_OUR_SILENCE
        return None

    def stale(self) -> None:
        """The link was silent: the mission state must be heard again before anything is started, and
        an avoidance in progress is judged again from scratch (what the resolver remembered, the
        clear-hold timer and the last command are from before the silence)."""
        self.current_seq = None
        self.mission_active = False
        self.mode = None  # the mode too: a failsafe may have changed it meanwhile
        self.leg = None
        self.resolver_state = self.resolver.initial_state()
        self._guard.forget()
        self._clear_since_s = None
        self._last_command_s = -math.inf
        self._last_command_heading = None
        self._pending.resend_now()  # the mode change may have been lost with the link: again at once

    def hand_back(self, now_s: float) -> tuple[list, int | None]:
        """The daemon is stopping: if we hold the vehicle (AVOID, REJOIN, or about to take it up again), give it
        back as ``on_exit`` says: "mission" (MISSION_SET_CURRENT to the leg flown, then AUTO), "hold" (a mode
        that keeps position and altitude without a pilot: nothing watches the conflict any more, and the
        mission may lead straight back into it), "loiter" or "none".
        Returns the records and the mode asked for (None: nothing to hand back)."""
        policy = self.config.on_exit
        if self.phase not in (Phase.AVOID, Phase.REJOIN) and not self._handover.take_up:
            self._event(now_s, "hand_back", phase=self.phase.value, on_exit=policy, mode=None)
            return [], None
        threat, mode, seq = self._threat, None, self._leg_seq()
        if policy == "mission":
            mode = self.modes["AUTO"]
            text = f"DAA: exiting, {self._mode_name(mode)}" + (f" at item {seq}" if seq is not None else "")
        elif policy in ("hold", "loiter"):
            mode = self.modes["HOLD" if policy == "hold" else "LOITER"]
            text = f"DAA: exiting, {self._mode_name(mode)}"
        else:
            text = f"DAA: exiting, vehicle left in {self._mode_name(self.modes['GUIDED'])}"
        self._event(now_s, "hand_back", phase=self.phase.value, on_exit=policy,
                    mode=None if mode is None else self._mode_name(mode))
        # STOOD_DOWN: the mode change we ask for is not someone else's to react to
        out = self._set_phase(Phase.STOOD_DOWN, now_s, text, C.MAV_SEVERITY_WARNING)
        if policy == "mission" and seq is not None:  # unknown just after a silence: AUTO keeps its own item
            out.append(MissionSetCurrent(target_system=self.target_system, target_component=self.target_component, seq=seq))
        if mode is not None:
            out.append(self._set_mode(mode))
        if threat is not None and self._last_snapshot is not None:
            out += self._collision(now_s, self._last_snapshot, threat, force=True, over=True)
        self._threat = None
        self._pending.settle()
        self._handover.kind, self._handover.take_up = None, False
        return out, mode

    def reset(self, now_s: float, reason: str) -> None:
        """Forget the autopilot (it rebooted): back to MONITOR, mission unknown."""
        self.phase = Phase.MONITOR
        self.mode = None
        self.mission, self.current_seq, self.leg = [], None, None
        self.mission_active = False
        self.resolver_state = self.resolver.initial_state()
        self._threat = None
        self._pending.settle()
        self._handover.clear()
        self._event(now_s, "reset", reason=reason)

    # --- decisions ---------------------------------------------------------------------

    @property
    def conflicts(self) -> int:
        """Conflicts acted on: each costs exactly one entry into GUIDED."""
        return self.guided_entries

    @property
    def threat(self) -> tuple | None:
        """The track being avoided (AVOID only)."""
        return self._threat if self.phase == Phase.AVOID else None

    def ready(self) -> bool:
        return bool(self.mission) and self.current_seq is not None and self.mode is not None

    def decide(self, fix: OwnshipFix, snapshot: TrafficSnapshot, triggers=frozenset()) -> list:
        """One decision at ``fix.t_s``; ``triggers`` are the tracks whose new reports prompted it."""
        now = fix.t_s
        self.last_fix = fix
        self._last_snapshot = snapshot
        if not self.ready():
            return []
        route = self._route_target(fix)
        if route is None:
            return []
        cfg = self.config
        route_alt = self._target_alt_m(fix)
        own = OwnshipKinematics(fix.position_ne_m, fix.alt_m,
                                np.array([fix.velocity_north_m_s, fix.velocity_east_m_s]), fix.climb_m_s,
                                fix.course_rad, cfg.speed_m_s, cfg.turn_rate_rad_s, route_alt)
        snapshot = within_reach(snapshot, fix.position_ne_m, fix.alt_m, cfg.speed_m_s, self.resolver.params,
                                MAX_RESOLVER_TRACKS, route_alt, fix.climb_m_s, self.resolver.growth_of_speed)
        self._last_snapshot = snapshot
        decision, self.resolver_state = self.resolver.decide(own, snapshot.traffic, route, self.resolver_state)
        threat = snapshot.keys[decision.threat_index] if 0 <= decision.threat_index < len(snapshot.keys) else None
        out: list = []
        auto = self.modes["AUTO"]

        if (self.phase not in (Phase.AVOID, Phase.REJOIN) and not self._handover.take_up) or \
                self.mode == self.modes["GUIDED"]:
            self._handover.silent_in_control = False  # steering again (the mode is fresh: stale() forgot it)
        if self.phase == Phase.MONITOR:
            # The guard lasts reentry_guard_s after a return to AUTO, and on for as long as the
            # resolver keeps seeing (what it takes for) the same conflict.
            guard = self._guard
            if guard.active and not decision.avoiding and now - guard.auto_since_s >= cfg.reentry_guard_s:
                guard.active = False
            recent = guard.active
            conflict = decision.avoiding
            if recent and conflict:
                # Just after a return to AUTO the route must be blocked by the protected zone itself
                # (no margin), for reentry_confirm_s, before we take the vehicle again: the margin is
                # what noisy reports wander across, and one wander must not cost another GUIDED entry.
                tight, guard.state = guard.resolver.decide(own, snapshot.traffic, route, guard.state)
                conflict = tight.avoiding
            if conflict and self.mode == auto and self.armed and self.mission_active:
                if guard.confirm_since_s is None:
                    guard.confirm_since_s = now
                if not recent or now - guard.confirm_since_s >= cfg.reentry_confirm_s:
                    out += self._enter_avoid(now, decision, threat, snapshot)
            else:
                guard.confirm_since_s = None
        elif self.phase == Phase.AVOID:
            out += self._avoid(now, decision, threat, triggers, snapshot)
        elif self.phase == Phase.REJOIN:
            # AUTO is on its way: a conflict now is judged in MONITOR once it has landed (with the
            # re-entry guard), never by switching back mid-way, which would be a flap of its own.
            if self._pending.due(now):
                out += self._retry_mode(now, auto)
        elif self.phase == Phase.STOOD_DOWN and self._handover.take_up:
            out += self._take_up_again(now, decision, threat, snapshot)
        elif self.phase == Phase.STOOD_DOWN:
            # Whoever took over keeps that conflict: we watch again once the vehicle is in AUTO and
            # the resolver has been clear for clear_hold_s, so a handed-back AUTO is not snatched away.
            if self.mode == auto and not decision.avoiding:
                if self._clear_since_s is None:
                    self._clear_since_s = now
                if now - self._clear_since_s >= cfg.clear_hold_s:
                    self.leg = None
                    out += self._set_phase(Phase.MONITOR, now, f"DAA: {self._mode_name(auto)} and clear, monitoring again")
            else:
                self._clear_since_s = None

        self._event(now, "decision", heading_deg=round(math.degrees(decision.heading_rad) % 360.0, 2),
                    route_deg=round(math.degrees(float(route.desired_heading_rad)) % 360.0, 2),
                    avoiding=decision.avoiding, threat=self._label(threat), seq=self._leg_seq(),
                    resolution_alt_m=None if decision.alt_m is None else round(decision.alt_m, 1),
                    tracks=len(snapshot.keys), north_m=round(fix.north_m, 1), east_m=round(fix.east_m, 1),
                    alt_m=round(fix.alt_m, 1))
        return out

    def _enter_avoid(self, now, decision, threat, snapshot, request_mode: bool = True) -> list:
        """Into AVOID: GUIDED asked for (one more GUIDED entry), unless the vehicle is in it already."""
        if request_mode:
            self.guided_entries += 1
        self._pending.entered_from = self.mode
        self._guided_seen = not request_mode
        self._clear_since_s = None
        self._refusals.reset()
        self._threat, self._threat_label = threat, self._label(threat)
        out = self._set_phase(Phase.AVOID, now, f"DAA: avoiding {self._threat_label}, hdg "
                                                f"{math.degrees(decision.heading_rad) % 360:.0f}")
        if request_mode:
            out.append(self._request_mode(now, self.modes["GUIDED"], 1))
        else:
            self._pending.settle()
        out += self._collision(now, snapshot, threat, force=True)
        out += self._command(now, decision.heading_rad, force=True, alt_m=decision.alt_m)
        return out

    def _avoid(self, now, decision, threat, triggers, snapshot) -> list:
        cfg = self.config
        out: list = []
        if not self._guided_seen and self._pending.due(now):
            out += self._retry_mode(now, self.modes["GUIDED"])
            if self.phase != Phase.AVOID:
                return out
        if decision.avoiding:
            self._clear_since_s = None
            if threat is not None and threat != self._threat:
                self._threat, self._threat_label = threat, self._label(threat)
                self._event(now, "threat_changed", threat=self._threat_label)
                out += self._collision(now, snapshot, threat, force=True)
            else:
                out += self._collision(now, snapshot, self._threat)
        else:
            if self._clear_since_s is None:
                self._clear_since_s = now
            if now - self._clear_since_s >= cfg.clear_hold_s:
                return out + self._rejoin(now, snapshot)
        force = self._threat is not None and self._threat in triggers
        out += self._command(now, decision.heading_rad, force=force, alt_m=decision.alt_m)
        return out

    def _rejoin(self, now, snapshot) -> list:
        seq = self._leg_seq()
        out = self._set_phase(Phase.REJOIN, now, f"DAA: clear of {self._threat_label}, "
                                                f"{self._mode_name(self.modes['AUTO'])} at item {seq}")
        out += self._collision(now, snapshot, self._threat, force=True, over=True)
        if self.leg is not None:
            self.current_seq = seq
        out.append(MissionSetCurrent(target_system=self.target_system, target_component=self.target_component, seq=seq))
        self._pending.entered_from = self.mode
        out.append(self._request_mode(now, self.modes["AUTO"], 1))
        self._leg_from_vehicle = True
        self.leg = None  # AUTO flies from here to the item: rebuild the leg from the fix
        self._threat = None
        return out

    def _retry_mode(self, now, mode) -> list:
        tries = self._pending.tries
        if tries >= self.config.mode_retries:
            return self._stand_down(now, f"autopilot did not take {self._mode_name(mode)}")
        self._event(now, "mode_retry", mode=self._mode_name(mode), attempt=tries + 1)
        return [self._request_mode(now, mode, tries + 1)]

    def _request_mode(self, now, mode, attempt: int) -> CommandLong:
        """The mode change, outstanding from now on: sent again after ``mode_timeout_s`` unless answered."""
        self._pending.send(mode, now, attempt, self.config.mode_timeout_s)
        return self._set_mode(mode)

    def _stand_down(self, now, why: str, handover: str | None = None) -> list:
        self._pending.settle()
        self._clear_since_s = None
        self._handover.kind, self._handover.take_up = handover, handover == HANDOVER_OUR_SILENCE
        text = f"DAA: {why}, standing down"
        if handover == HANDOVER_OUR_SILENCE:
            text = f"DAA: {self._mode_name(self.mode)} after our silence, taking it up again"
        out = self._set_phase(Phase.STOOD_DOWN, now, text, C.MAV_SEVERITY_WARNING)
        if self.mode == self.modes["GUIDED"] and handover is None:
            # still in our GUIDED (a refused AUTO or heading): not left flying a target nobody updates
            self._event(now, "hold_on_stand_down", mode=self._mode_name(self.modes["HOLD"]))
            out.append(self._set_mode(self.modes["HOLD"]))
        if self._threat is not None and self._last_snapshot is not None:
            out += self._collision(now, self._last_snapshot, self._threat, force=True, over=True)
        self._threat = None
        return out

    def _take_up_again(self, now, decision, threat, snapshot) -> list:
        """After a hand-over we were party to. From ArduPilot's avoidance: back to AUTO at the leg's item, and the
        conflict left to it (STOOD_DOWN once AUTO is back, MONITOR when clear): steering again, or taking
        GUIDED again from AUTO, fights it (beside ArduCopter with AVD_F_ACTION = 4 that flipped GUIDED <->
        AVOID_ADSB three to five times in one conflict). After our silence: judged from scratch, avoid or back
        to AUTO."""
        handover = self._handover.kind
        self._handover.take_up, self._handover.kind = False, None
        self._handover.silent_in_control = False
        in_guided = self.mode == self.modes["GUIDED"]
        if decision.avoiding and handover != HANDOVER_AUTOPILOT_AVOIDANCE:
            return self._enter_avoid(now, decision, threat, snapshot, request_mode=not in_guided)
        self._threat = None
        self._handover.deferring = handover == HANDOVER_AUTOPILOT_AVOIDANCE
        self._threat_label = self._mode_name(self.modes["AVOID"]) if self._handover.deferring else "our silence"
        return self._rejoin(now, snapshot)

    # --- commands ----------------------------------------------------------------------

    def _command(self, now: float, heading_rad: float, force: bool = False, alt_m: float | None = None) -> list:
        """The heading to steer, at ``alt_m`` (a vertical resolution) or the route's altitude (None)."""
        cfg = self.config
        force = force or alt_m != self._resolution_alt_m  # a vertical resolution starts or ends: said at once
        since = now - self._last_command_s
        if since < cfg.min_command_interval_s and not force:  # forced: new threat information (its report rate)
            return []
        if self._refusals.holds(now):  # the autopilot refused the last one: backing off
            return []
        changed = (self._last_command_heading is None
                   or abs(float(wrap_angle(heading_rad - self._last_command_heading)))
                   > math.radians(cfg.heading_deadband_deg))
        if not (force or changed or since >= cfg.command_period_s):
            return []
        self._last_command_s = now
        self._last_command_heading = heading_rad
        self._resolution_alt_m = alt_m
        self._refusals.sent(counts=self._guided_seen)
        fix, sys, comp = self.last_fix, self.target_system, self.target_component
        target_alt = self._target_alt_m(fix) if alt_m is None else alt_m
        if self.autopilot.velocity_steers:  # else a heading command (ArduPlane)
            climb = commands.climb_rate(target_alt, fix.alt_m, cfg.max_climb_rate_m_s)
            return [commands.velocity_target(now, heading_rad, cfg.speed_m_s, climb, sys, comp)]
        if self.plane_command == "reposition":
            d = cfg.reposition_distance_m or max(400.0, 30.0 * cfg.speed_m_s)
            lat, lon, alt = self._geodetic(fix.north_m + d * math.cos(heading_rad),
                                           fix.east_m + d * math.sin(heading_rad), target_alt)
            return [commands.reposition(lat, lon, alt, sys, comp)]
        accel = cfg.speed_m_s * cfg.turn_rate_rad_s  # the centripetal acceleration of the limiting turn
        out = [commands.change_heading(heading_rad, accel, sys, comp)]
        seq = self._leg_seq()
        if self._altitude_sent_for != (seq, target_alt):
            self._altitude_sent_for = (seq, target_alt)
            _, _, alt = self._geodetic(fix.north_m, fix.east_m, target_alt)
            out.append(commands.altitude_target(now, alt, sys, comp))  # the altitude is what ArduPlane takes from it
        return out

    def _set_mode(self, custom_mode: int) -> CommandLong:
        self._event(None, "set_mode", mode=self._mode_name(custom_mode))
        return self.autopilot.set_mode_command(custom_mode, self.target_system, self.target_component)

    def _collision(self, now, snapshot: TrafficSnapshot, key, force=False, over=False) -> list:
        if key is None or (not force and now - self._last_collision_s < self.config.collision_period_s):
            return []
        self._last_collision_s = now
        return [commands.collision(key, snapshot, self.last_fix, over=over)]

    # --- route -------------------------------------------------------------------------

    def _route_target(self, fix: OwnshipFix) -> RouteTarget | None:
        """What the resolver judges (see guidance_route); None: no mission left to fly."""
        if self.leg is None:
            # as the fast-time evaluator does: each resolver says how its route is followed
            self.leg = build_leg(self.mission, self.jumps, self.current_seq, fix,
                                 first_item_seq=self.autopilot.first_item_seq, from_vehicle=self._leg_from_vehicle,
                                 route_mode=getattr(self.resolver, "route_mode", "leg"),
                                 lookahead_m=self.config.route_lookahead_m)
            if self.leg is None:
                return None
        return route_target(self.leg, fix, self.config.turn_radius_m, on_route=self.phase == Phase.MONITOR)

    def _leg_seq(self) -> int | None:
        return self.leg.seq if self.leg is not None else self.current_seq

    def _target_alt_m(self, fix: OwnshipFix) -> float:
        if self.leg is None:
            return fix.alt_m
        return self.leg.alts_m[int(self.leg.index[0])]

    # --- helpers -----------------------------------------------------------------------

    def _geodetic(self, north_m, east_m, alt_m) -> tuple[float, float, float]:
        lat, lon, alt = frames.local_to_geodetic(north_m, east_m, alt_m, self.origin)
        return math.degrees(float(lat)), math.degrees(float(lon)), float(alt)

    def _set_phase(self, phase: Phase, now, text: str, severity: int = C.MAV_SEVERITY_NOTICE) -> list:
        self._event(now, "phase", phase=phase.value, previous=self.phase.value, text=text)
        self.phase = phase
        return [self._text(text, severity)]

    def _text(self, text: str, severity: int) -> StatusText:
        return StatusText(severity=severity, text=text[:50])

    def _mode_name(self, custom_mode) -> str:
        return self.autopilot.mode_label(custom_mode)

    @staticmethod
    def _label(key) -> str:
        return "" if key is None else track_label(key)

    def _event(self, now, kind: str, **fields) -> None:
        self.events.append({"t_s": None if now is None else round(now, 3), "event": kind, **fields})

def _result_name(result: int) -> str:
    # short: the STATUSTEXT that carries it holds 50 characters
    return {C.MAV_RESULT_DENIED: "denied", C.MAV_RESULT_TEMPORARILY_REJECTED: "rejected",
            C.MAV_RESULT_FAILED: "failed"}.get(result, str(result))


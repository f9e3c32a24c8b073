"""Guidance's bookkeeping, as small values: what it asked the autopilot for, what was refused, and
what it must remember across a hand-back. Pure; no decisions here.

* :class:`PendingMode`: the mode change asked for (GUIDED to avoid, AUTO to rejoin) until the heartbeat
  shows it: when it was sent, when it goes again, how many tries it has cost, and the mode the vehicle
  was in when GUIDED was asked for.
* :class:`Refusals`: a plane's heading commands (GUIDED_CHANGE_HEADING, DO_REPOSITION) refused in a row,
  and the pause they impose before the next one.
* :class:`Handover`: a hand-over we were party to (the autopilot's own avoidance, or its failsafe after
  our silence) and whether to take the vehicle up again.
* :class:`ReentryGuard`: the re-entry guard after a return to AUTO, with its own resolver (the zone
  without its margin).

Refusals back off the same way (:func:`backoff_s`): :data:`RETRY_BACKOFF_S` after the first, doubling
each time (0.5, 1, 2 s). What a refusal leads to (a retry, a stand-down) is
:class:`~companion.daemon.guidance.Guidance`'s to say; the module docstring there has the whole story.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: The first wait before a refused command is sent again; it doubles with each refusal.
RETRY_BACKOFF_S = 0.5


def backoff_s(attempt: int) -> float:
    """The wait after the ``attempt``-th refusal: 0.5, 1, 2, ... s."""
    return RETRY_BACKOFF_S * 2.0 ** (attempt - 1)


@dataclass(kw_only=True)
class PendingMode:
    """A mode change asked of the autopilot: outstanding from :meth:`send` until :meth:`settle` (seen in the
    heartbeat, or given up), sent again at ``retry_s``: ``timeout_s`` after it went unless answered, or
    :func:`backoff_s` after a refusal. ``tries`` (the attempts of the latest request, 1 for the first send)
    outlives the request, for the record of a late refusal. ``entered_from`` is the mode the vehicle was in
    when we went in to avoid, or asked for the mission back (its heartbeats may still show it while our
    switch is on its way)."""

    mode: int | None = None
    sent_s: float | None = None  # None: nothing outstanding
    retry_s: float = math.inf
    tries: int = 0
    refused: bool = False  # the outstanding request has been refused (a duplicate or late ack is not another)
    entered_from: int | None = None

    @property
    def outstanding(self) -> bool:
        return self.sent_s is not None

    def send(self, mode: int, now_s: float, attempt: int, timeout_s: float) -> None:
        """``mode`` asked for at ``now_s``, the ``attempt``-th time: sent again after ``timeout_s`` unless answered."""
        self.mode, self.tries = mode, attempt
        self.sent_s, self.retry_s, self.refused = now_s, now_s + timeout_s, False

    def settle(self) -> None:
        """Nothing outstanding any more: the mode has landed, or someone else's has, or we gave up."""
        self.sent_s = None

    def due(self, now_s: float) -> bool:
        """Outstanding, and time to send it again."""
        return self.sent_s is not None and now_s >= self.retry_s

    def refuse(self, now_s: float) -> bool:
        """A refusal of the outstanding request: True if it counts (the first for this request), and then it
        is sent again after the back-off for its tries, should the caller not give up."""
        if self.sent_s is None or self.refused:
            return False
        self.refused = True
        self.retry_s = now_s + backoff_s(self.tries)
        return True

    def resend_now(self) -> None:
        """The request may have been lost (a silent link): if outstanding, it goes again at once."""
        if self.sent_s is not None:
            self.retry_s = -math.inf


@dataclass(kw_only=True)
class Refusals:
    """Commands of one kind refused in a row, and the pause they impose (``hold_until_s``). A refusal counts
    only if one was sent since the last one counted (:meth:`sent`): the acks of commands already in flight
    repeat the refusal just counted. An acceptance ends the row."""

    count: int = 0
    hold_until_s: float = -math.inf  # none is sent before this
    sent_since: bool = False  # one has been sent (that the autopilot could accept) since the last refusal

    def reset(self) -> None:
        self.count, self.hold_until_s, self.sent_since = 0, -math.inf, False

    def holds(self, now_s: float) -> bool:
        """Backing off: nothing to send yet."""
        return now_s < self.hold_until_s

    def sent(self, counts: bool) -> None:
        """One was sent; ``counts``: the autopilot could have taken it (we are in GUIDED)."""
        self.sent_since = self.sent_since or counts

    def accepted(self) -> None:
        self.count = 0

    def refuse(self) -> bool:
        """A refusal: True if it counts (then ``count`` is one more)."""
        if not self.sent_since:
            return False
        self.sent_since = False
        self.count += 1
        return True

    def back_off(self, now_s: float) -> None:
        """No more until the back-off for ``count`` refusals has passed."""
        self.hold_until_s = now_s + backoff_s(self.count)


@dataclass(kw_only=True)
class Handover:
    """A hand-over we were party to (guidance's "Hand-overs"): ``kind`` (a ``HANDOVER_*`` while stood down
    after one), ``take_up`` (take the vehicle up again at the next decision), ``silent_in_control`` (the
    link or the daemon went silent while we held the vehicle) and ``deferring`` (handing back to AUTO a
    conflict the autopilot's own avoidance has taken)."""

    kind: str | None = None
    take_up: bool = False
    silent_in_control: bool = False
    deferring: bool = False

    def clear(self) -> None:
        self.kind, self.take_up, self.silent_in_control, self.deferring = None, False, False, False


@dataclass(kw_only=True)
class ReentryGuard:
    """The re-entry guard: ``active`` from a return to AUTO (at ``auto_since_s``) for as long as guidance
    keeps it; meanwhile a conflict is judged by ``resolver`` (the same resolver, its zone without the
    margin; ``state`` its memory) and must last from ``confirm_since_s`` for the confirmation time."""

    resolver: object
    state: object = None
    active: bool = False
    auto_since_s: float = -math.inf
    confirm_since_s: float | None = None

    def __post_init__(self) -> None:
        if self.state is None:
            self.state = self.resolver.initial_state()

    def returned(self, now_s: float) -> None:
        """The vehicle is back in AUTO at ``now_s``: the guard is up."""
        self.auto_since_s, self.confirm_since_s, self.active = now_s, None, True

    def forget(self) -> None:
        """After a silence: the resolver's memory and the confirmation timer are from before it."""
        self.state = self.resolver.initial_state()
        self.confirm_since_s = None

"""Guidance's bookkeeping values alone: PendingMode, Refusals, Handover, ReentryGuard, and the back-off."""

from __future__ import annotations

import math

import pytest

from companion.daemon.pending import RETRY_BACKOFF_S, Handover, PendingMode, ReentryGuard, Refusals, backoff_s


def test_backoff_doubles_from_the_first_wait():
    assert [backoff_s(n) for n in (1, 2, 3, 4)] == [RETRY_BACKOFF_S, 2 * RETRY_BACKOFF_S, 4 * RETRY_BACKOFF_S,
                                                    8 * RETRY_BACKOFF_S]
    assert backoff_s(1) == 0.5


def test_a_pending_mode_is_due_after_its_timeout_and_not_once_settled():
    p = PendingMode()
    assert not p.outstanding and not p.due(1e9)
    p.send(4, 10.0, 1, timeout_s=2.0)
    assert p.outstanding and p.mode == 4 and p.tries == 1
    assert not p.due(11.9) and p.due(12.0)
    p.settle()
    assert not p.outstanding and not p.due(100.0)
    assert p.tries == 1  # the record of the last request outlives it


def test_a_refusal_counts_once_per_request_and_backs_off_by_its_tries():
    p = PendingMode()
    assert not p.refuse(0.0)  # nothing outstanding: a stray ack
    p.send(4, 10.0, 2, timeout_s=2.0)
    assert p.refuse(10.1)
    assert p.retry_s == pytest.approx(10.1 + backoff_s(2))
    assert not p.refuse(10.2)  # a duplicate or late ack of the same request
    assert p.retry_s == pytest.approx(10.1 + backoff_s(2))
    p.send(4, 11.1, 3, timeout_s=2.0)  # the next try may be refused again
    assert not p.refused and p.refuse(11.2)


def test_a_pending_mode_lost_in_a_silence_goes_again_at_once():
    p = PendingMode()
    p.resend_now()
    assert p.retry_s == math.inf  # nothing outstanding: nothing to send
    p.send(4, 10.0, 1, timeout_s=2.0)
    p.resend_now()
    assert p.due(10.0)


def test_refusals_count_only_after_a_command_that_could_be_taken_and_pause_the_next():
    r = Refusals()
    r.sent(counts=False)  # sent before GUIDED landed: refused by design
    assert not r.refuse() and r.count == 0
    r.sent(counts=True)
    assert r.refuse() and r.count == 1
    assert not r.refuse()  # the ack of one already in flight
    r.back_off(5.0)
    assert r.holds(5.0 + backoff_s(1) - 1e-6) and not r.holds(5.0 + backoff_s(1))
    r.sent(counts=True)
    assert r.refuse() and r.count == 2
    r.accepted()
    assert r.count == 0
    r.reset()
    assert (r.count, r.hold_until_s, r.sent_since) == (0, -math.inf, False)


def test_a_handover_clears_to_none():
    h = Handover(kind="our_silence", take_up=True, silent_in_control=True, deferring=True)
    h.clear()
    assert h == Handover()


class CountingResolver:
    def __init__(self):
        self.made = 0

    def initial_state(self, e=1):
        self.made += 1
        return ("state", self.made)


def test_the_reentry_guard_starts_with_its_resolvers_state_and_forgets_it_after_a_silence():
    resolver = CountingResolver()
    g = ReentryGuard(resolver=resolver)
    assert g.state == ("state", 1) and not g.active
    g.confirm_since_s = 3.0
    g.returned(7.0)
    assert g.active and g.auto_since_s == 7.0 and g.confirm_since_s is None
    g.confirm_since_s = 8.0
    g.forget()
    assert g.state == ("state", 2) and g.confirm_since_s is None and g.active  # the guard itself stays up

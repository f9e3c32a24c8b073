"""Requests repeated until answered, alone."""

from __future__ import annotations

from companion.daemon.requests import Request, Requests


def table():
    sent = []
    t = Requests()
    for key in ("a", "b"):
        t[key] = Request(make=lambda key=key: sent.append(key) or key)
    return t, sent


def test_each_request_goes_at_once_then_after_each_timeout_in_table_order():
    t, sent = table()
    assert t.repeat(0.0, 1.5, 3) == (["a", "b"], [])
    assert t.repeat(1.0, 1.5, 3) == ([], [])
    assert t.repeat(1.5, 1.5, 3) == (["a", "b"], [])
    assert t["a"].tries == 2 and t["a"].sent_wall == 1.5


def test_a_request_out_of_tries_is_given_up_and_removed():
    t, _ = table()
    for wall in (0.0, 2.0):
        t.repeat(wall, 1.5, 2)
    del t["b"]  # answered
    assert t.repeat(4.0, 1.5, 2) == ([], ["a"])
    assert not t


def test_an_answer_that_does_not_say_which_is_for_the_oldest_sent():
    t, _ = table()
    assert t.answer_oldest_sent() is None  # none sent yet
    t.repeat(0.0, 1.5, 3)
    assert t.answer_oldest_sent() == "a"
    assert list(t) == ["b"]

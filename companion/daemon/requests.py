"""Requests to the autopilot that are repeated until answered: stream intervals, parameters, interval checks.

A :class:`Request` knows how to make its record again; a :class:`Requests` table holds those waiting for an
answer, keyed by what answers them (a message id, a parameter name), and :meth:`Requests.repeat` sends
each again once ``timeout_s`` of wall time has passed without one, until it is out of tries. Pure: the
session removes a request when its answer comes, and says what a request given up means.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable
from dataclasses import dataclass


@dataclass(kw_only=True)
class Request:
    """A request waiting for its answer: repeated until answered or out of tries. ``tries`` counts its
    sends (0: not sent yet; the first goes at the next :meth:`Requests.repeat`)."""

    make: Callable[[], object]  # () -> record
    sent_wall: float = -math.inf
    tries: int = 0


class Requests(dict[Hashable, Request]):
    """Requests waiting for their answers, in the order they were made: key -> :class:`Request`."""

    def repeat(self, wall_s: float, timeout_s: float, retries: int) -> tuple[list, list]:
        """The records of the requests due again at ``wall_s`` (in table order), and the keys of those given
        up (out of ``retries``: removed from the table)."""
        out, gave_up = [], []
        for key, req in list(self.items()):
            if wall_s - req.sent_wall >= timeout_s:
                if req.tries >= retries:
                    del self[key]
                    gave_up.append(key)
                    continue
                req.tries += 1
                req.sent_wall = wall_s
                out.append(req.make())
        return out, gave_up

    def answer_oldest_sent(self) -> Hashable | None:
        """An answer that does not say which request it is for (COMMAND_ACK of SET_MESSAGE_INTERVAL): the
        oldest request that has been sent is answered and removed. Its key, or None."""
        for key, req in list(self.items()):
            if req.tries:
                del self[key]
                return key
        return None

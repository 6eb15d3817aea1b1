"""Retransmission timing of the robust protocols: exponential backoff with a cap and a per-contact budget.

One `Retry` per thing that waits for an acknowledgement (a DSF link's unacknowledged deltas, a region
offer). Time is the mission time the host passes in; nothing here reads a clock.

Schedule: the first retransmission `rto` after the send, then intervals doubling up to `rto_max`,
at most `budget` retransmissions per contact; then the item is *parked* (no timer, no traffic)
until `refresh` - the peer re-entered the neighbour set or a message from it arrived - grants a
fresh budget (a running timer keeps its schedule). So one contact costs at most `budget`
retransmissions, spread over at most `Backoff.bound_s()` = rto * (2^j - 1) + (budget - j) * rto_max
seconds, j the number of doublings before the cap; and the retransmissions towards one peer are at
most `budget` x (contacts with it + messages received from it).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Backoff:
    """The schedule's constants (from `SearchParams.rto_s`, `.rto_max_s`, `.retry_budget`)."""

    rto: float
    rto_max: float
    budget: int

    def __post_init__(self) -> None:
        if not 0 < self.rto <= self.rto_max:
            raise ValueError(f"need 0 < rto <= rto_max, got rto={self.rto}, rto_max={self.rto_max}")
        if self.budget < 1:
            raise ValueError(f"retry budget must be >= 1, got {self.budget}")
        total, interval = 0.0, self.rto
        for _ in range(self.budget):
            total += interval
            interval = min(2.0 * interval, self.rto_max)
        object.__setattr__(self, "_bound_s", total)  # asked for every pose beacon heard: summed once

    def bound_s(self) -> float:
        """The longest one contact keeps retransmitting (the docstring's formula)."""
        return self._bound_s  # type: ignore[attr-defined,no-any-return]


class Retry:
    """The timer of one item awaiting acknowledgement. `deadline` is None when idle or parked."""

    __slots__ = ("backoff", "deadline", "interval", "tries_left")

    def __init__(self, backoff: Backoff) -> None:
        self.backoff = backoff
        self.deadline: float | None = None
        self.interval = backoff.rto
        self.tries_left = backoff.budget

    def arm(self, now: float) -> None:
        """Something was (re)sent and awaits its acknowledgement: keep or start the timer."""
        if self.deadline is None and self.tries_left > 0:
            self.deadline = now + self.interval

    def due(self, now: float) -> bool:
        return self.deadline is not None and self.deadline <= now

    def fire(self, now: float, reachable: bool) -> bool:
        """The deadline passed: True if the caller should retransmit now (then the next deadline
        is set), False if the item parks (peer out of reach or budget spent)."""
        if not reachable or self.tries_left <= 0:
            self.deadline = None
            return False
        self.tries_left -= 1
        self.interval = min(2.0 * self.interval, self.backoff.rto_max)
        self.deadline = now + self.interval if self.tries_left > 0 else None
        return True

    def done(self) -> None:
        """Everything acknowledged: idle, and the next send starts from `rto` again."""
        self.deadline = None
        self.interval = self.backoff.rto

    def refresh(self, now: float, pending: bool) -> None:
        """A new contact: a full budget; a parked item with something pending retransmits at once
        (a running timer keeps its schedule, so a chatty peer does not speed retransmissions up)."""
        self.tries_left = self.backoff.budget
        if pending and self.deadline is None:
            self.interval = self.backoff.rto
            self.deadline = now

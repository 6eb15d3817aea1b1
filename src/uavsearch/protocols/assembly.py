"""Team assembly without a coordinator: when a team starts, and on which time origin.

Sans-IO: an `Assembly` takes the hellos an agent heard (each peer's proposed origin, and the origin
it started on once it has) and the time of day, and says on which origin this UAV starts, or None
while it must wait. Times are seconds of the time of day, the one clock the hosts of a mission
share (kept by NTP or the like; the monitor's `start` relies on the same).

The rules, in order:

1. **A start time written in the mission file** (`fixed`) is the origin, whatever was heard.
2. **A running mission is joined**: once any peer says it started, the origin is the earliest
   origin heard. A UAV that comes late, or back from a crash, starts its clock at the mission's
   time instead of at zero.
3. **The whole team heard**: when this UAV has the proposal of every member, the origin is the
   latest proposal (each proposes when it is ready plus a margin, so every member is ready by
   then). Hellos relay every proposal their sender knows, so a proposal crosses a team whose
   members are out of one another's radio range as long as the team is connected. Every UAV that
   heard the whole team computes the same origin, whatever the order or the repeats of the
   hellos; a UAV that missed a proposal joins by rule 2 as soon as it hears a peer that started.
4. **A quorum by the deadline**: after `deadline`, `quorum` members heard (this UAV counted) are
   enough; the origin is the latest proposal heard, and not earlier than now. The members it did
   not hear join by rule 2. Hearing is not agreement: two parts of a team cut apart at the
   deadline can each have heard a quorum (the default is a majority) and start on two origins,
   apart by at most the time between their decisions. A UAV that never hears a quorum waits until
   it hears a member that started (or gives up after the agent's start time-out).

The decision is sticky: once made it never changes.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field


@dataclass
class Assembly:
    """One UAV's view of the assembly of its team of `team` members (see the module docstring)."""

    team: int
    me: int
    proposal: float  # this UAV's proposed origin (time of day)
    deadline: float  # time of day after which a quorum is enough
    quorum: int
    fixed: float | None = None  # a start time written in the mission file
    proposals: dict[int, float] = field(default_factory=dict)
    origins: dict[int, float] = field(default_factory=dict)  # peers that started, on which origin
    origin: float | None = None  # the decision (sticky)
    refused: int = 0  # hellos that named no member of the team or a value that is no time

    def __post_init__(self) -> None:
        if not 1 <= self.quorum <= self.team:
            raise ValueError(f"quorum {self.quorum}: must be 1..{self.team} (the team size)")
        if not 0 <= self.me < self.team:
            raise ValueError(f"uav {self.me}: the team has UAVs 0..{self.team - 1}")
        self.proposals[self.me] = self.proposal

    def hear(self, src: int, proposals: Iterable[tuple[int, float]], origin: float | None) -> None:
        """A hello from `src`: the proposals it knows (relayed ones too), and the origin it started
        on (None before its start). One that names no member or a time that is not finite is
        refused whole."""
        heard = list(proposals)
        times = [p for _, p in heard] + ([] if origin is None else [origin])
        members = [src, *(u for u, _ in heard)]
        bad = src == self.me or not all(0 <= u < self.team for u in members)
        if bad or not all(map(math.isfinite, times)):
            self.refused += 1
            return
        for uav, proposal in heard:
            if uav != self.me:  # this UAV's own proposal is the one it made
                self.proposals[uav] = proposal
        if origin is not None:
            self.origins[src] = origin

    def propose(self, proposal: float, deadline: float) -> None:
        """This UAV's proposal and deadline made anew: it was not ready when it made them (it waited
        for its monitor to listen). Only before the decision, which is sticky."""
        if self.origin is not None:
            raise ValueError(f"the origin {self.origin} is decided: a new proposal cannot change it")
        self.proposal = self.proposals[self.me] = proposal
        self.deadline = deadline

    def decide(self, now: float) -> float | None:
        """The origin this UAV starts on, or None while it waits (sticky once decided)."""
        if self.origin is None:
            self.origin = self._rule(now)
        return self.origin

    def _rule(self, now: float) -> float | None:
        if self.fixed is not None:
            return self.fixed
        if self.origins:
            return min(self.origins.values())
        if len(self.proposals) == self.team:
            return max(self.proposals.values())
        if now >= self.deadline and len(self.proposals) >= self.quorum:
            return max(now, *self.proposals.values())
        return None

    @property
    def heard(self) -> list[int]:
        """The members whose proposal this UAV has (itself included), in order."""
        return sorted(self.proposals)


def default_quorum(team: int) -> int:
    """A majority of the team (the default quorum)."""
    return team // 2 + 1

"""The narrow port through which a protocol sees and changes its brain (`uavsearch.brain.Brain`
implements it), and the interface every composed protocol has.

A protocol is chosen once, when the brain is built (the paper's or the robust implementation), and
the brain talks to every protocol the same way (`Composed`): messages of its `kinds` go to
`handle(msg, now)`; after every step the host arms a timer at the earliest `next_deadline()` and
calls `on_timer(now)` then; a robust protocol's journalled state is `state()` (marked `dirty` when
it changed) and `load(state, now)` carries a restarted UAV on from it. Protocols never read a clock
or do I/O: `now` is the mission time the host gave.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar, Protocol

import numpy as np

from uavsearch.model.params import SearchParams
from uavsearch.protocols.messages import BrainMessage, Cell, Record
from uavsearch.protocols.notices import BrainStats, Notice


class Port(Protocol):
    """What a protocol may see and do of its brain."""

    uav: int
    team_size: int
    params: SearchParams
    stats: BrainStats
    position: tuple[float, float]
    reachable: set[int]  # robust: the peers heard at all, within d_com or not
    inspected: np.ndarray  # D_k (writable: received positives and returned records mark cells)
    belief: np.ndarray

    @property
    def neighbours(self) -> Mapping[int, tuple[float, float]]:
        """N_k: the UAVs within d_com, with their positions."""
        ...

    @property
    def records_by_cell(self) -> Mapping[Cell, list[Record]]:
        """I_k by cell (the records a grant returns, (48))."""
        ...

    @property
    def now(self) -> float:
        """The latest mission time the host gave."""
        ...

    @property
    def suspended(self) -> bool:
        """Robust succession: this UAV may have been declared dead; it neither yields nor adopts."""
        ...

    @property
    def adoption_lock(self) -> str | None:
        """Why this UAV may gain no cell now ("succession_lock": a takeover round is open;
        "suspended"), or None."""
        ...

    @property
    def sensing_cell(self) -> Cell | None:
        """The cell under the sensor now (committed, never yielded), or None."""
        ...

    def fuse(self, rec: Record) -> bool:
        """Fuse a record into the belief (False: it was held already)."""
        ...

    def notify(self, notice: Notice) -> None:
        """Tell the host what happened (returned with the step's messages)."""
        ...

    def reject(self, reason: str, msg: BrainMessage | None) -> None:
        """Refuse an input: counted in `stats.rejected[reason]` and notified."""
        ...


class Composed:
    """The interface of a composed protocol, with the defaults of a protocol without timers or
    journal (the paper's)."""

    kinds: ClassVar[tuple[type[BrainMessage], ...]] = ()

    @property
    def retransmissions(self) -> int:
        """Messages sent again so far (robust)."""
        return 0

    def take_dirty(self) -> bool:
        """Whether the journalled state changed since the last call (robust)."""
        return False

    def handle(self, msg: BrainMessage, now: float) -> list[BrainMessage]:
        raise NotImplementedError

    def next_deadline(self) -> float | None:
        return None

    def on_timer(self, now: float) -> list[BrainMessage]:
        return []

    def contact(self, peer: int, entered: bool, now: float) -> None:
        """A peer entered the neighbour set (`entered`), or the host heard from it."""

    def state(self) -> dict[str, Any]:
        return {}

    def load(self, state: Mapping[str, Any], now: float) -> None:
        """Carry on from `state()` of an earlier incarnation."""

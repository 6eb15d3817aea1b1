"""What a brain's call did, beside the messages it returns: `Step(messages, notices)`.

Notices tell the host what changed, so it need not diff the brain's state: a region changed hands
(`RegionChanged`), records were fused (`RecordsFused`), an input was refused (`Rejected`), a grant
wait ended (`GrantTimedOut`), the journalled protocol state changed (`ProtocolState`, robust), a
suspended UAV may search again (`Resumed`), the team decided to stop (`TeamStop`, local
termination). `BrainStats` counts what the brain did.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from uavsearch.protocols.messages import BrainMessage, Cell, Record


@dataclass(frozen=True)
class RegionChanged:
    """Cells changed hand-off state at this UAV ((50); robust: `uavsearch.protocols.handoff`).

    cause: "yield" (left R_k for `peer`), "adopt" (entered R_k from `peer`), "release" (an offered
    cell is confirmed `peer`'s; R_k unchanged), "reclaim" (an offered cell is back in R_k);
    robust succession (`uavsearch.protocols.succession`): "takeover" (cells of the UAVs `dead`
    entered R_k; `peer` is the first of them), "void" (this UAV, declared dead, gave its region up)."""

    cause: Literal["yield", "adopt", "release", "reclaim", "takeover", "void"]
    peer: int
    nonce: int
    tid: int | None
    cells: tuple[Cell, ...]
    dead: tuple[tuple[int, int], ...] = ()  # takeover: the round's (uav, life) pairs; void: ours


@dataclass(frozen=True)
class RecordsFused:
    """Records of `peer` fused into the belief for the first time (Algorithm 1)."""

    peer: int
    records: tuple[Record, ...]


@dataclass(frozen=True)
class Rejected:
    """An input refused (and counted in `BrainStats.rejected[reason]`)."""

    reason: str
    peer: int | None
    kind: str | None


@dataclass(frozen=True)
class GrantTimedOut:
    """Robust: the grant wait of round `nonce` towards `peer` ended; later offers are rejected."""

    peer: int
    nonce: int


@dataclass(frozen=True)
class ProtocolState:
    """Robust: what a crash journal must keep changed (`Brain.protocol_state()`: the cell states and
    epochs, the hand-off's ids and decisions, the succession), to be written before the messages
    of the same step are sent."""

    state: dict[str, Any]


@dataclass(frozen=True)
class Resumed:
    """Robust succession: a suspended UAV may search again (`life` is its life from now on)."""

    life: int
    voided: bool  # it had been declared dead and gave its region up


@dataclass(frozen=True)
class TeamStop:
    """Local termination (`uavsearch.protocols.coverage`): this UAV holds its first stop decision,
    made here (`by` is this UAV: its estimate crossed `coverage_stop`) or learnt from a peer."""

    by: int
    at: float  # the mission time the decision was made
    estimate: float  # this UAV's coverage estimate when it made or learnt it


Notice = RegionChanged | RecordsFused | Rejected | GrantTimedOut | Resumed | ProtocolState | TeamStop


@dataclass(frozen=True)
class Step:
    """The result of one call: messages to send, and what happened."""

    messages: tuple[BrainMessage, ...] = ()
    notices: tuple[Notice, ...] = ()


@dataclass
class BrainStats:
    """What one brain did (the agent's periodic telemetry carries it)."""

    sensed: int = 0
    positives: int = 0
    fused_remote: int = 0
    requests_sent: int = 0
    cells_yielded: int = 0
    cells_adopted: int = 0
    region_changes: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    cells_reclaimed: int = 0  # robust: offered cells that came back
    retransmissions: int = 0  # robust: DSF deltas and offers sent again
    grant_timeouts: int = 0  # robust: (peer, nonce) rounds closed unanswered
    takeovers: int = 0  # robust: succession rounds completed here
    cells_taken_over: int = 0  # robust: cells of dead UAVs adopted here
    cells_voided: int = 0  # robust: cells given up because this UAV had been declared dead
    stale_death_notices: int = 0  # robust: deaths of an earlier life heard, taken as deaths of this one

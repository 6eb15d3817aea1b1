"""Which protocols a brain runs, chosen once from its method and `SearchParams.protocol`, and the
message table that reaches them.

| method has | paper protocol | robust protocol |
|---|---|---|
| `dsf` | `PaperFlooding` (Algorithm 2) | `RobustFlooding` (acknowledged) |
| `adapt` | `PaperNegotiation` ((47)-(50)) | `RobustNegotiation` (acknowledged hand-off) |
| `regions` | - | `TakeoverProtocol` (succession of a UAV gone for good) |
| any, with `termination="local"` | `Termination` (coverage gossip, stop decision) | the same |

A method without one of these composes nothing in its place; a message of a kind no composed
protocol (nor the planner) takes is refused with the reason `refusal` names.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from uavsearch.methods.spec import MethodSpec, Planner
from uavsearch.protocols.coverage import Termination, box_fits
from uavsearch.protocols.flooding import PaperFlooding, RobustFlooding
from uavsearch.protocols.messages import (
    EVERYONE,
    BrainMessage,
    CoverageGossip,
    DsfMessage,
    EstateShare,
    Record,
    RegionAck,
    RegionGrant,
    RegionRequest,
    ResyncReply,
)
from uavsearch.protocols.negotiation import PaperNegotiation, RobustNegotiation
from uavsearch.protocols.port import Composed, Port
from uavsearch.protocols.region import Regions
from uavsearch.protocols.retry import Backoff
from uavsearch.protocols.takeover import SUCCESSION_KINDS, TakeoverProtocol, view_problem

Handler = Callable[[BrainMessage], list[BrainMessage]]


class BrainPort(Port, Protocol):
    """The port of a brain, with the regions its region protocols share."""

    regions: Regions


@dataclass
class Protocols:
    """The protocols one brain composed (None where its method has none), in the order their
    timers run: flooding, negotiation, succession."""

    port: BrainPort
    backoff: Backoff
    flooding: PaperFlooding | RobustFlooding | None
    negotiation: PaperNegotiation | RobustNegotiation | None
    takeover: TakeoverProtocol | None
    termination: Termination | None = None

    def __post_init__(self) -> None:
        every = (self.flooding, self.negotiation, self.takeover, self.termination)
        # fixed at composition (nothing replaces a protocol), and asked after every brain step
        self._composed: tuple[Composed, ...] = tuple(c for c in every if c is not None)

    @property
    def composed(self) -> list[Composed]:
        return list(self._composed)

    def handlers(self, planner: Planner) -> dict[type, Handler]:
        """The message table: kind -> handler (the succession kinds pass through its gate first)."""
        out: dict[type, Handler] = {}
        for c in self.composed:
            for kind in c.kinds:
                out[kind] = self._bind(c)
        for kind in planner.kinds:
            out[kind] = planner.handle
        return out

    def _bind(self, c: Composed) -> Handler:
        def handle(msg: BrainMessage) -> list[BrainMessage]:
            return c.handle(msg, self.port.now)

        return handle

    def refusal(self, msg: BrainMessage) -> str:
        """Why a message no handler takes is refused."""
        if isinstance(msg, DsfMessage):
            return "dsf_disabled"
        if isinstance(msg, (RegionRequest, RegionGrant, RegionAck)) and self.negotiation is None:
            return "adaptation_disabled"
        if isinstance(msg, CoverageGossip):
            return "termination_not_local"
        if isinstance(msg, SUCCESSION_KINDS):
            return (
                "succession_needs_robust"
                if self.port.params.protocol == "paper"
                else "succession_needs_regions"
            )
        return "unknown_kind"

    def problem(self, msg: BrainMessage) -> str | None:
        """Why a message is refused before it can change anything, or None: it must be addressed to
        this UAV by another UAV of the mission, every record it carries must come from a UAV of the
        mission, and every cell it names must lie on the grid (a peer's bad cell must not reach a
        kernel)."""
        port = self.port
        team = port.team_size
        if msg.dst != (EVERYONE if msg.broadcast else port.uav):
            return "wrong_destination"
        if msg.src == port.uav or msg.src >= team:
            return "unknown_sender"
        records: tuple[Record, ...] = ()
        cells: list[tuple[int, int]] = []
        if isinstance(msg, DsfMessage):
            records = msg.records
        elif isinstance(msg, RegionRequest):
            cells = list(msg.cells)
        elif isinstance(msg, RegionGrant):
            records, cells = msg.records, list(msg.yielded)
        if isinstance(msg, (EstateShare, ResyncReply)):
            bad = view_problem(msg, port.params.grid_size, team)
            if bad is not None:
                return bad
        if isinstance(msg, CoverageGossip):
            bad = gossip_problem(msg, port.params.grid_size, team)
            if bad is not None:
                return bad
        if any(r.origin >= team for r in records):
            return "unknown_origin"
        m, n = port.params.grid_size
        if not all(0 <= i < m and 0 <= j < n for i, j in (*cells, *(r.cell for r in records))):
            return "cell_outside_grid"
        return None

    # -- the composed interface, over every protocol --------------------------------------------
    def contact(self, peer: int, entered: bool, now: float) -> None:
        for c in self._composed:
            c.contact(peer, entered, now)

    def next_deadline(self) -> float | None:
        best = None  # `min` of the deadlines that are set (the first of equal ones, as `min` keeps)
        for c in self._composed:
            t = c.next_deadline()
            if t is not None and (best is None or t < best):
                best = t
        return best

    def on_timer(self, now: float) -> list[BrainMessage]:
        out: list[BrainMessage] = []
        for c in self._composed:
            out.extend(c.on_timer(now))
        return out

    def retransmissions(self) -> int:
        return sum(c.retransmissions for c in self._composed)

    def take_dirty(self) -> bool:
        return any([c.take_dirty() for c in self._composed])  # a list: every flag is cleared

    def rebind(self) -> None:
        """The regions got a new ledger (a restart): the protocols that hold it start afresh."""
        if isinstance(self.negotiation, RobustNegotiation):
            self.negotiation.rebind()
        if self.takeover is not None:
            self.takeover.rebind()

    def state(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if isinstance(self.negotiation, RobustNegotiation):
            out.update(self.negotiation.state())
        if self.takeover is not None:
            out["succession"] = self.takeover.state()
        return out

    def load(self, state: Mapping[str, Any], now: float) -> None:
        if isinstance(self.negotiation, RobustNegotiation) and "handoff" in state:
            self.negotiation.load(state, now)
        if self.takeover is not None and "succession" in state:
            self.takeover.load(state["succession"], now)


def compose(brain: BrainPort, method: MethodSpec) -> Protocols:
    """The protocols of `brain` (the port) for `method` under `brain.params.protocol`."""
    p = brain.params
    robust = p.protocol == "robust"
    backoff = Backoff(p.rto_s, p.rto_max_s, p.retry_budget)
    regions = brain.regions
    flooding: PaperFlooding | RobustFlooding | None = None
    if method.dsf:
        flooding = RobustFlooding(brain, backoff) if robust else PaperFlooding(brain)
    negotiation: PaperNegotiation | RobustNegotiation | None = None
    if method.adapt:
        negotiation = (
            RobustNegotiation(brain, regions, backoff) if robust else PaperNegotiation(brain, regions)
        )
    takeover = None
    if robust and method.regions:
        robust_negotiation = negotiation if isinstance(negotiation, RobustNegotiation) else None
        takeover = TakeoverProtocol(brain, regions, robust_negotiation, backoff)
    termination = Termination(brain, p.gossip_s) if p.termination == "local" else None
    return Protocols(brain, backoff, flooding, negotiation, takeover, termination)


def gossip_problem(msg: CoverageGossip, grid: tuple[int, int], team_size: int) -> str | None:
    """Why a coverage gossip cannot be taken at all (its UAVs, digest or cells do not fit)."""
    boxes = ([] if msg.batch is None else [msg.batch[2]]) + [f[2] for f in msg.full]
    origins = [f[0] for f in msg.full] + list(msg.want) + ([] if msg.stop is None else [msg.stop[1]])
    if any(o >= team_size for o in origins) or (msg.digest is not None and len(msg.digest) != team_size):
        return "bad_coverage_gossip"
    if not all(box_fits(b, grid) for b in boxes):
        return "bad_coverage_gossip"
    return None

"""The per-UAV brain (Algorithm 3): sensor outcomes, messages and arrivals in; sensing, messages and
flights out. No I/O, no clock, no randomness: both the lockstep simulator and the agent runtime
host it unchanged. Time enters only as an argument (`now`, mission seconds) given by the host.

Inputs: `set_neighbours`, `observe`, `arrived`, and messages. Outputs: `next_sense` (Sense or None
when the detection phase is over), `plan` (FlyTo or Loiter), and messages.

Two ways to drive the protocols, selected by nothing but the host's choice:
- the `Step` API, in the aioquic manner: `handle(msg, now)`, `flush(now)` (DSF session start, (28)),
  `request_regions(now)` ((35)-(41)), `answer_requests(requests, now)` ((45)-(48), a batch),
  `on_timer(now)` - each returns a `Step(messages, events)` - and `next_timer()` (the earliest
  deadline, or None) and `awaiting_grants()`. Events (`RegionChanged`, `RecordsFused`, `Rejected`,
  `GrantTimedOut`) tell the host what happened, so it need not diff `stats`.
- the original calls `on_message`, `dsf_flush`, `region_requests`, `on_region_requests`,
  `on_region_grant`, with their original results (messages only; events are dropped; time is the
  last `now` the brain was given).

`SearchParams.protocol` selects the protocols: "paper" (Algorithm 2 and the grants (47)-(50),
bit-identical to the original brain, no timers) or "robust" (`uavsearch.protocols.robust_dsf`,
`uavsearch.protocols.handoff`: acknowledged, retransmitted, safe under loss; it needs `on_timer`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Literal

import numpy as np

from uavsearch.methods import MethodSpec
from uavsearch.model import kernels
from uavsearch.model.belief import (
    conditional_tables,
    detection_probability,
    field_of_view,
    update_window,
    voronoi_owner,
)
from uavsearch.model.params import SearchParams
from uavsearch.model.planning import select_waypoint
from uavsearch.protocols.dsf import DsfNode
from uavsearch.protocols.handoff import Handoff
from uavsearch.protocols.messages import (
    BrainMessage,
    Cell,
    DsfAck,
    DsfMessage,
    EstateShare,
    Record,
    RegionAck,
    RegionGrant,
    RegionRequest,
    Resync,
    ResyncReply,
)
from uavsearch.protocols.region import (
    Action,
    CellLedger,
    Input,
    Ownership,
    adaptation_trigger,
    high_value_set,
    request_set,
    resolve_requests,
)
from uavsearch.protocols.retry import Backoff
from uavsearch.protocols.robust_dsf import ReliableDsfNode
from uavsearch.protocols.succession import Round, Succession, key_of, pack_mask, unpack_mask, unresolved


@dataclass(frozen=True)
class MissionSpec:
    """What every UAV knows at the start: parameters, the visible prior, all start poses.

    Ground truth (targets, the generating hotspot) is not here; only the sensor and the
    evaluation layer hold it.
    """

    params: SearchParams
    prior: np.ndarray
    starts: tuple[tuple[float, float], ...]
    headings: tuple[float, ...]
    seed: int = 0  # the scene's seed: the root of any seeded stream a method draws (random-waypoint)

    def __post_init__(self) -> None:
        if self.prior.shape != tuple(self.params.grid_size):
            raise ValueError(f"prior shape {self.prior.shape} != grid_size {self.params.grid_size}")
        if len(self.starts) != len(self.headings):
            raise ValueError("starts and headings differ in length")

    @cached_property
    def initial_owner(self) -> np.ndarray:
        return voronoi_owner(self.starts, self.params.grid_size)


@dataclass(frozen=True)
class Sense:
    cell: Cell
    attempt: int  # 0: first inspection, 1: the confirmation repeat


@dataclass(frozen=True)
class FlyTo:
    target: tuple[float, float]
    heading: float
    distance: float


@dataclass(frozen=True)
class Loiter:
    reason: str


# -- events: what a call did, beside the messages it returns -----------------------------------------
@dataclass(frozen=True)
class RegionChanged:
    """Cells changed hand-off state at this UAV ((50); robust: `uavsearch.protocols.handoff`).

    cause: "yield" (left R_k for `peer`), "adopt" (entered R_k from `peer`), "release" (an offered
    cell is confirmed `peer`'s; R_k unchanged), "reclaim" (an offered cell is back in R_k);
    robust succession (`uavsearch.protocols.succession`): "takeover" (cells of the UAVs `dead` entered R_k;
    `peer` is the first of them), "void" (this UAV, declared dead, gave its region up)."""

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
    """An input refused (and counted in `stats.rejected[reason]`)."""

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


Event = RegionChanged | RecordsFused | Rejected | GrantTimedOut | Resumed | ProtocolState


@dataclass(frozen=True)
class Step:
    """The result of one call: messages to send, and what happened."""

    messages: tuple[BrainMessage, ...] = ()
    events: tuple[Event, ...] = ()


@dataclass
class BrainStats:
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


class Brain:
    def __init__(self, uav: int, spec: MissionSpec, method: MethodSpec) -> None:
        if not 0 <= uav < len(spec.starts):
            raise ValueError(f"uav {uav} is not one of the {len(spec.starts)} UAVs of the mission")
        self.uav = uav
        self.spec = spec
        self.team_size = len(spec.starts)
        self.params = p = spec.params
        self.method = method
        self.belief = np.array(spec.prior, dtype=float, order="C", copy=True)
        self.position: tuple[float, float] = (
            float(spec.starts[uav][0]),
            float(spec.starts[uav][1]),
        )
        self.heading = float(spec.headings[uav])
        self.owner_view = np.array(spec.initial_owner, copy=True)  # who this UAV believes owns what
        self.ledger = CellLedger(self.owner_view == uav)  # the cell states; R_k is derived from them
        self.inspected = np.zeros(p.grid_size, dtype=bool)  # D_k
        self.records: dict[tuple[int, int], Record] = {}  # I_k, every record fused into belief
        self.records_by_cell: dict[Cell, list[Record]] = {}
        self.robust = p.protocol == "robust"
        backoff = Backoff(p.rto_s, p.rto_max_s, p.retry_budget)
        self._backoff = backoff
        self._renewed_at: dict[int, float] = {}  # robust: when `heard` last renewed a peer's budgets
        self.dsf: DsfNode | ReliableDsfNode = (
            ReliableDsfNode(uav, backoff, p.d_com) if self.robust else DsfNode(uav, p.n_r)
        )
        self.handoff = Handoff(uav, self.ledger, backoff, p.grant_timeout_s)
        self.succession = Succession(uav, self.team_size, self.ledger, backoff)
        self.neighbours: dict[int, tuple[float, float]] = {}
        self.reachable: set[int] = set()  # robust: peers heard at all (see set_neighbours)
        self.stats = BrainStats()
        self._l1, self._l0 = conditional_tables(p)
        self._seq = 0
        self._sensing: Sense | None = None  # committed sensing action awaiting its outcome
        self._confirm: list[Cell] = []
        self._confirmed: set[Cell] = set()
        self._nonce = 0
        self._open_requests: dict[tuple[int, int], tuple[Cell, ...]] = {}  # paper: (owner, nonce) -> asked
        self._now = 0.0  # the latest mission time a host gave
        self._events: list[Event] = []
        self._begin_detection()

    @property
    def region(self) -> np.ndarray:
        """R_k: a read-only boolean view of the cells this UAV owns (MINE in `ledger`)."""
        return self.ledger.region

    @property
    def suspended(self) -> bool:
        """Robust succession: this UAV may have been declared dead and waits for its peers' word."""
        return self.succession.suspended

    @property
    def gone(self) -> frozenset[int]:
        """The peers this UAV's host judged gone for good (`declare_dead`) and not seen since."""
        return frozenset(self.succession.gone)

    def next_deadline(self) -> float | None:
        """The earliest mission time at which `on_timer` has work, or None."""
        return self.next_timer()

    # -- neighbourhood -------------------------------------------------------------------------
    def set_neighbours(
        self,
        neighbours: Mapping[int, tuple[float, float]],
        now: float | None = None,
        reachable: Iterable[int] | None = None,
    ) -> None:
        """N_k(t) (10): the UAVs currently within d_com, with their positions. Robust: a peer that
        enters the set starts a contact (fresh retry budgets, a DSF sync at the next timer).

        `reachable` (robust): the peers the host can currently hear from at all (beacons heard),
        within d_com or not; default: the neighbours. Who is offered new records and cells stays
        the paper's d_com neighbourhood; what was already sent to a peer and awaits its
        acknowledgement is retransmitted while the peer is reachable, so a delivery or a hand-off
        begun in range completes when the link still carries it after the peers drifted apart. A
        peer that becomes reachable again renews the retry budgets towards it."""
        if now is not None:
            self._tick(now)
        entered = set(neighbours) - set(self.neighbours) - {self.uav}
        self.neighbours = {k: v for k, v in neighbours.items() if k != self.uav}
        heard = set(self.neighbours) if reachable is None else set(reachable) | set(self.neighbours)
        heard.discard(self.uav)
        returned = heard - self.reachable
        self.reachable = heard
        if self.robust:
            for peer in sorted(entered):
                self._contact(peer, entered=True)
            for peer in sorted(returned - entered):
                self._contact(peer, entered=False)

    def heard(self, peer: int, now: float) -> None:
        """Robust: the host heard `peer` (a pose beacon). Once per `Backoff.bound_s()` mission
        seconds this renews the retry budgets towards it, so an item whose budget ran out while the
        peer stayed in contact is tried again: retransmissions stay bounded per such window (at
        most `retry_budget` per item), and never stop for good while the link works at all, which
        liveness under any loss rate below 1 needs."""
        self._tick(now)
        if not self.robust or peer == self.uav:
            return
        last = self._renewed_at.get(peer)
        if last is None or self._now - last >= self._backoff.bound_s():
            self._renewed_at[peer] = self._now
            self._contact(peer, entered=False)

    def _contact(self, peer: int, entered: bool) -> None:
        assert isinstance(self.dsf, ReliableDsfNode)
        if entered:
            self.dsf.contact(peer, self._now)
        else:
            self.dsf.heard_from(peer, self._now)
        self.handoff.heard_from(peer, self._now)
        rnd = self.succession.round
        if rnd is not None and rnd.retry is not None and peer in rnd.missing():
            rnd.retry.refresh(self._now, pending=True)

    def _tick(self, now: float) -> None:
        if not math.isfinite(now):
            raise ValueError(f"now must be a finite mission time, got {now}")
        self._now = max(self._now, float(now))

    def _step(self, messages: Sequence[BrainMessage]) -> Step:
        if self.robust and (self.succession.dirty or self.handoff.dirty):
            self.succession.dirty = self.handoff.dirty = False
            self._events.append(ProtocolState(self.protocol_state()))
        events, self._events = tuple(self._events), []
        return Step(tuple(messages), events)

    # -- detection phase (section 5.1) -----------------------------------------------------------
    def _begin_detection(self) -> None:
        fi, fj, fd = field_of_view(self.position, self.heading, self.params)
        self._fov_i, self._fov_j = fi, fj
        self._fov_pd = np.asarray(detection_probability(fd, self.params), dtype=float)

    def next_sense(self) -> Sense | None:
        """The next cell of C_k = F_k cap R_k minus D_k in non-increasing p P_D (Theorem 2), the
        pending confirmation repeat first; None when the detection phase is over.

        The returned action is committed: until `observe` reports its outcome the same action is
        returned again, and the cell is never yielded to a requester (an asynchronous runtime may
        answer requests while the sensor is busy)."""
        if self._sensing is not None:
            return self._sensing
        if self.succession.suspended:  # it may have been declared dead: its region is not yet its own
            return None
        if self._confirm:
            self._sensing = Sense(self._confirm.pop(0), attempt=1)
            return self._sensing
        fi, fj = self._fov_i, self._fov_j
        cand = self._sense_mask(fi, fj)
        if not cand.any():
            return None
        score = np.where(cand, self.belief[fi, fj] * self._fov_pd, -1.0)
        k = int(np.argmax(score))
        self._sensing = Sense((int(fi[k]), int(fj[k])), attempt=0)
        return self._sensing

    def observe(self, cell: Cell, z: int) -> Record:
        """Fuse the outcome of sensing `cell` from the current pose (Algorithm 1); returns the record."""
        if self._sensing is not None and self._sensing.cell == cell:
            self._sensing = None
        d = math.hypot(cell[0] - self.position[0], cell[1] - self.position[1])
        rec = Record(
            origin=self.uav,
            seq=self._seq,
            cell=cell,
            z=1 if z else 0,
            pd=float(detection_probability(d, self.params)),
            pf=self.params.p_fa,
        )
        self._seq += 1
        self._fuse(rec)
        self.inspected[cell] = True
        self.stats.sensed += 1
        if rec.z == 1:
            self.stats.positives += 1
            if self.method.dsf:
                self.dsf.add_local(rec)
            if cell not in self._confirmed and self.belief[cell] >= self.params.eps_c:
                self._confirmed.add(cell)  # one repeat, never more
                self._confirm.append(cell)
        return rec

    def _fuse(self, rec: Record) -> bool:
        if rec.id in self.records:
            return False
        self.records[rec.id] = rec
        self.records_by_cell.setdefault(rec.cell, []).append(rec)
        lo = self.params.clip
        i0, i1, j0, j1 = update_window(rec.cell, self.params)
        kernels.belief_update_kernel(
            self.belief,
            rec.cell[0],
            rec.cell[1],
            rec.z,
            rec.pd,
            rec.pf,
            self._l1,
            self._l0,
            lo,
            1.0 - lo,
            i0,
            i1,
            j0,
            j1,
        )
        return True

    # -- the Step API --------------------------------------------------------------------------
    def handle(self, msg: BrainMessage, now: float) -> Step:
        """One received message at mission time `now`: the messages to send in response, and events."""
        self._tick(now)
        return self._step(self._dispatch(msg))

    def flush(self, now: float) -> Step:
        """Algorithm 2 session start when chi_dsf (28) holds (see `dsf_flush`)."""
        self._tick(now)
        return self._step(self._dsf_flush() + self._share())

    def request_regions(self, now: float) -> Step:
        """(35)-(41) at mission time `now` (see `region_requests`)."""
        self._tick(now)
        return self._step(self._region_requests())

    def answer_requests(self, requests: Sequence[RegionRequest], now: float) -> Step:
        """The owner's answer to a batch of requests (45)-(48) (see `on_region_requests`)."""
        self._tick(now)
        return self._step(self._answer_requests(requests))

    def next_timer(self) -> float | None:
        """The earliest mission time at which `on_timer` has work, or None (always None for paper)."""
        if not self.robust:
            return None
        assert isinstance(self.dsf, ReliableDsfNode)
        times = [
            t
            for t in (self.dsf.next_timer(), self.handoff.next_timer(), self._succession_timer())
            if t is not None
        ]
        return min(times, default=None)

    def on_timer(self, now: float) -> Step:
        """Robust: DSF contact syncs and retransmissions, offer retransmissions, grant waits that end."""
        self._tick(now)
        if not self.robust:
            return self._step(())
        assert isinstance(self.dsf, ReliableDsfNode)
        before = self.dsf.retransmissions + self.handoff.retransmissions
        out: list[BrainMessage] = []
        if self.method.dsf:
            out.extend(self.dsf.on_timer(self.reachable, self._now))
        offers, expired = self.handoff.on_timer(self._now, self.reachable)
        out.extend(offers)
        out.extend(self._succession_on_timer())
        for peer, nonce in expired:
            self.stats.grant_timeouts += 1
            self._events.append(GrantTimedOut(peer, nonce))
        self.stats.retransmissions += self.dsf.retransmissions + self.handoff.retransmissions - before
        return self._step(out)

    def awaiting_grants(self) -> bool:
        """Whether some request round still waits for a grant. Paper rounds never close by themselves
        (a lost grant leaves them open), so a paper host bounds its wait; robust ones close at
        `grant_timeout_s` (`next_timer` says when)."""
        return self.handoff.awaiting() if self.robust else bool(self._open_requests)

    # -- the original API (today's signatures and results) ---------------------------------------
    def dsf_flush(self) -> list[BrainMessage]:
        """Algorithm 2 session start when chi_dsf (28) holds: innovations to every neighbour (and a
        method's own per-cycle messages, see `_share`)."""
        out: list[BrainMessage] = [*self._dsf_flush(), *self._share()]
        self._events.clear()
        return out

    def on_message(self, msg: BrainMessage) -> list[BrainMessage]:
        """Dispatch one received message; returns the messages to send in response."""
        out = self._dispatch(msg)
        self._events.clear()
        return out

    def region_requests(self, now: float | None = None) -> list[RegionRequest]:
        """(35)-(41): when chi_adp holds, the request set and q_k to every current neighbour."""
        if now is not None:
            self._tick(now)
        out = self._region_requests()
        self._events.clear()
        return out

    def on_region_requests(self, requests: Sequence[RegionRequest]) -> list[RegionGrant]:
        """Owner side: the tie-break (46), yields (47) and returned records (48); yields leave R_l
        at once (50), before the grant is sent (robust: they become offers, see
        `uavsearch.protocols.handoff`)."""
        out = self._answer_requests(requests)
        self._events.clear()
        return out

    def on_region_grant(self, grant: RegionGrant) -> None:
        """Requester side: adopt yielded cells (50), fuse returned records (49). A robust offer's
        RegionAck is lost on this path: robust hosts call `handle`."""
        self._on_grant(grant)
        self._events.clear()

    # -- what the other methods replace (uavsearch.methods.baselines, .hollinger, .hou) ------------------
    def _sense_mask(self, fi: np.ndarray, fj: np.ndarray) -> np.ndarray:
        """Which cells of the current FoV (index arrays) may be sensed now: C_k = F_k cap R_k minus
        D_k (section 5.1)."""
        return self.region[fi, fj] & ~self.inspected[fi, fj]

    def _unsearched(self) -> np.ndarray:
        """U_k, the cells the waypoint selection considers: R_k minus D_k."""
        return self.region & ~self.inspected

    def _share(self) -> list[BrainMessage]:
        """A method's own messages of this cycle, sent with the DSF session start (none here)."""
        return []

    def _method_message(self, msg: BrainMessage) -> list[BrainMessage] | None:
        """A method's own message kinds: the replies, or None when `msg` is not one of them."""
        return None

    # -- communication (section 4) --------------------------------------------------------------
    def _dsf_flush(self) -> list[DsfMessage]:
        if not self.method.dsf:
            return []
        if isinstance(self.dsf, ReliableDsfNode):
            return self.dsf.flush(self.neighbours, self._now)
        return self.dsf.flush(self.neighbours)

    def _dispatch(self, msg: BrainMessage) -> list[BrainMessage]:
        problem = self._message_problem(msg)
        if problem is not None:
            self._reject(problem, msg)
            return []
        if self.robust:
            self._contact(msg.src, entered=False)  # any message from a peer renews its budgets
            succession = self._succession_message(msg)
            if succession is not None:
                return succession
        elif isinstance(msg, (EstateShare, Resync, ResyncReply)):
            self._reject("succession_needs_robust", msg)
            return []
        mine = self._method_message(msg)
        if mine is not None:
            return mine
        if isinstance(msg, DsfMessage):
            return list(self.on_dsf(msg))
        if isinstance(msg, RegionRequest):
            return list(self._answer_requests([msg]))
        if isinstance(msg, RegionGrant):
            return self._on_grant(msg)
        if isinstance(msg, DsfAck) and isinstance(self.dsf, ReliableDsfNode) and self.method.dsf:
            return list(self.dsf.receive_ack(msg, self._now))
        if isinstance(msg, RegionAck) and self.robust:
            self._on_region_ack(msg)
            return []
        self._reject("unknown_kind", msg)
        return []

    def _message_problem(self, msg: BrainMessage) -> str | None:
        """Why a message is refused before it can change anything, or None: it must be addressed to
        this UAV by another UAV of the mission, every record it carries must come from a UAV of the
        mission, and every cell it names must lie on the grid (a peer's bad cell must not reach a
        kernel)."""
        team = self.team_size
        if msg.dst != self.uav:
            return "wrong_destination"
        if msg.src == self.uav or msg.src >= team:
            return "unknown_sender"
        records: tuple[Record, ...] = ()
        cells: list[Cell] = []
        if isinstance(msg, DsfMessage):
            records = msg.records
        elif isinstance(msg, RegionRequest):
            cells = list(msg.cells)
        elif isinstance(msg, RegionGrant):
            records, cells = msg.records, list(msg.yielded)
        if isinstance(msg, EstateShare) and self._bad_estate(msg):
            return "bad_estate_share"
        if any(r.origin >= team for r in records):
            return "unknown_origin"
        m, n = self.params.grid_size
        if not all(0 <= i < m and 0 <= j < n for i, j in (*cells, *(r.cell for r in records))):
            return "cell_outside_grid"
        return None

    def on_dsf(self, msg: DsfMessage) -> list[BrainMessage]:
        if not self.method.dsf:
            self._reject("dsf_disabled", msg)
            return []
        out: list[BrainMessage] = []
        if isinstance(self.dsf, ReliableDsfNode):
            new, replies = self.dsf.receive(msg, self.neighbours, self._now)
            out.extend(replies)
        else:
            new, forwards = self.dsf.receive(msg, self.neighbours)
            out.extend(forwards)
        fused = []
        for rec in new:
            if self._fuse(rec):
                self.stats.fused_remote += 1
                fused.append(rec)
            self.inspected[rec.cell] = True  # a received positive record marks its cell inspected
        if fused:
            self._events.append(RecordsFused(msg.src, tuple(fused)))
        return out

    # -- region negotiation (section 5.2.2) -------------------------------------------------------
    def _region_requests(self) -> list[RegionRequest]:
        if not self.method.adapt or not self.neighbours or self.succession.suspended:
            return []
        high = high_value_set(self.belief, self.inspected, self.region, self.params)
        req = request_set(
            self.belief,
            self.inspected,
            self.region,
            self.position,
            self.owner_view,
            self.neighbours.keys(),
            self.params,
        )
        if not adaptation_trigger(self.belief, high, req, bool(self.neighbours), self.params):
            return []
        ci, cj = np.nonzero(req)
        cells = tuple((int(i), int(j)) for i, j in zip(ci, cj, strict=True))
        self._nonce += 1
        self.handoff.dirty = True  # a restarted UAV must not reuse a nonce its peers answered
        peers = sorted(self.neighbours)
        if self.robust:
            self.handoff.open_round(peers, self._nonce, cells, self._now)
        else:
            for nb in peers:
                self._open_requests[(nb, self._nonce)] = cells
        out = [
            RegionRequest(src=self.uav, dst=nb, position=self.position, cells=cells, nonce=self._nonce)
            for nb in peers
        ]
        self.stats.requests_sent += len(out)
        return out

    def _answer_requests(self, requests: Sequence[RegionRequest]) -> list[RegionGrant]:
        if not self.method.adapt:
            self._reject("adaptation_disabled", requests[0] if requests else None)
            return []
        if self.succession.suspended:  # what it holds may not be its own: it yields nothing
            self._reject("suspended", requests[0] if requests else None)
            return []
        if self.robust:
            requests, dropped = self.handoff.fresh_requests(requests)
            for _ in range(dropped):
                self._reject("stale_request", None)
        busy = self.inspected
        if self._sensing is not None:  # the cell under the sensor is not given away
            busy = self.inspected.copy()
            busy[self._sensing.cell] = True
        grants = resolve_requests(self.uav, requests, self.region, busy, self.records_by_cell)
        out = []
        for g in grants:
            if self.robust:
                g = self.handoff.offer(g, self._now)  # MINE -> OFFERED, awaiting the RegionAck
            else:
                self.ledger.apply(g.yielded, Input.YIELD)  # MINE -> NOT_MINE at once (50)
            for c in g.yielded:
                self.owner_view[c] = g.dst
            if g.yielded:
                self._events.append(RegionChanged("yield", g.dst, g.nonce, g.tid, g.yielded))
            self.stats.cells_yielded += len(g.yielded)
            out.append(g)
        if any(g.yielded for g in out):
            self.stats.region_changes += 1
        return out

    def _on_grant(self, grant: RegionGrant) -> list[BrainMessage]:
        """Requester side: adopt yielded cells (50), fuse returned records (49)."""
        if grant.tid is not None:
            if not self.robust:
                self._reject("offer_in_paper_protocol", grant)
                return []
            return [self._on_offer(grant)]
        if self.robust and grant.yielded:
            self._reject("unacknowledgeable_grant", grant)  # a paper grant would orphan on loss
            return []
        if self.robust:
            asked = self.handoff.close(grant.src, grant.nonce)
        else:
            paper_asked = self._open_requests.get((grant.src, grant.nonce))
            asked = None if paper_asked is None else frozenset(paper_asked)
        if asked is None:
            self._reject("unsolicited_grant", grant)
            return []
        # a grant that yields a cell this UAV did not ask for, or already owns, is refused whole and
        # leaves the round open for the owner's real answer
        if any(c not in asked for c in grant.yielded):
            self._reject("unrequested_cell", grant)
            return []
        if not self.ledger.can(grant.yielded, Input.ADOPT):
            self._reject("granted_owned_cell", grant)
            return []
        self._open_requests.pop((grant.src, grant.nonce), None)
        self.ledger.apply(grant.yielded, Input.ADOPT)
        self._adopted(grant, asked)
        return []

    def _on_offer(self, offer: RegionGrant) -> RegionAck:
        """Robust requester side (`uavsearch.protocols.handoff` step 3): every copy gets the same answer."""
        assert offer.tid is not None
        succ = self.succession
        if succ.locked or succ.suspended:  # no cell may be gained now (see uavsearch.protocols.succession)
            d = self.handoff.refuse(offer, "succession_lock" if succ.locked else "suspended")
        else:
            d = self.handoff.decide(offer)  # adopts on acceptance
        if d.fresh and not d.accepted:
            self._reject(d.reason or "rejected_offer", offer)
        elif d.fresh:
            self._adopted(offer, d.asked)
        return RegionAck(src=self.uav, dst=offer.src, tid=offer.tid, accepted=d.accepted)

    def _adopted(self, grant: RegionGrant, asked: frozenset[Cell]) -> None:
        """After the cells entered R_k: owner map, returned records (49), and what was not granted."""
        for c in grant.yielded:
            self.owner_view[c] = self.uav
        returned = set()
        fused = []
        for rec in grant.records:
            if self._fuse(rec):
                fused.append(rec)
            self.inspected[rec.cell] = True
            returned.add(rec.cell)
        if fused:
            self.stats.fused_remote += len(fused)
            self._events.append(RecordsFused(grant.src, tuple(fused)))
        for c in sorted(asked.difference(grant.yielded, returned)):
            if self.owner_view[c] == grant.src:
                self.owner_view[c] = -1  # not (or no longer) the asked neighbour's: stop asking it
        if grant.yielded:
            self.stats.cells_adopted += len(grant.yielded)
            self.stats.region_changes += 1
            self._events.append(RegionChanged("adopt", grant.src, grant.nonce, grant.tid, grant.yielded))

    def _on_region_ack(self, ack: RegionAck) -> None:
        """Robust owner side (`uavsearch.protocols.handoff` step 4): release or reclaim the offered cells."""
        settled = self.handoff.on_ack(ack)
        if settled is None:
            self._reject("stale_ack", ack)
            return
        if settled.action is Action.RECLAIM:
            for c in settled.cells:
                self.owner_view[c] = self.uav
            self.stats.cells_reclaimed += len(settled.cells)
            self.stats.region_changes += 1
        if settled.action is not None:
            t = settled.transfer
            cause: Literal["release", "reclaim"] = (
                "reclaim" if settled.action is Action.RECLAIM else "release"
            )
            self._events.append(RegionChanged(cause, t.peer, t.offer.nonce, t.tid, settled.cells))

    # -- succession of a UAV gone for good (robust, `uavsearch.protocols.succession`) -----------------------
    def declare_dead(self, peer: int, now: float) -> Step:
        """The host judged `peer` gone for good: a takeover round starts (robust only; a peer already
        declared dead, this UAV or an unknown index change nothing)."""
        self._tick(now)
        succ = self.succession
        if not self.robust or peer == self.uav or not 0 <= peer < self.team_size or peer in succ.gone:
            return self._step(())
        succ.gone.add(peer)
        if peer not in succ.dead:
            succ.add_death(peer, succ.lives[peer])
        return self._step(self._begin_round())

    def peer_back(self, peer: int, now: float) -> Step:
        """The host sees a peer it had judged gone for good again (its liveliness token is back):
        a suspended UAV asks it too (robust only)."""
        self._tick(now)
        succ = self.succession
        if not self.robust or peer not in succ.gone:
            return self._step(())
        succ.gone.discard(peer)
        if not succ.suspended:
            return self._step(())
        succ.asked.add(peer)
        if succ.resync_retry is not None:
            succ.resync_retry.refresh(self._now, pending=False)
            succ.resync_retry.arm(self._now)
        return self._step([succ.question(peer)])

    def suspend(self, now: float, peers: Iterable[int]) -> Step:
        """The host suspects this UAV was declared dead (it was restarted from its journal, or frozen
        past its session lease): stop searching, yielding and adopting, and ask `peers` (robust
        only). `Resumed` among the events says when it may search again."""
        self._tick(now)
        if not self.robust:
            return self._step(())
        succ = self.succession
        out: list[BrainMessage] = list(succ.begin_resync(set(peers), self._now))
        if succ.gone and succ.phase in ("ask", "renew"):  # it cannot ask everyone: it cannot prove it lived
            out.extend(self._told_dead(succ.life))
        return self._step(out + self._advance_resync())  # nobody to ask: it resumes at once

    def _succession_message(self, msg: BrainMessage) -> list[BrainMessage] | None:
        """Robust: succession messages, and messages from a UAV declared dead; None for the rest."""
        succ = self.succession
        if isinstance(msg, EstateShare):
            return self._on_estate(msg)
        if isinstance(msg, Resync):
            return self._on_resync(msg)
        if isinstance(msg, ResyncReply):
            return self._on_resync_reply(msg)
        if msg.src in succ.dead and not isinstance(msg, (DsfMessage, DsfAck)):
            self._reject("declared_dead", msg)  # its region is void; records are still facts
            return [succ.dead_notice(msg.src)]
        return None

    def _bad_estate(self, msg: EstateShare) -> bool:
        m, n = self.params.grid_size
        return (
            len(msg.held) != (m * n + 7) // 8
            or len(msg.lives) != self.team_size
            or any(u >= self.team_size for u, _ in msg.dead)
        )

    def _begin_round(self) -> list[BrainMessage]:
        """The view changed: reclaim what was offered to the dead, then lock, snapshot and send the
        share of the round of the new view (steps 1-2); nothing if that round exists already."""
        succ = self.succession
        out: list[BrainMessage] = []
        for peer in sorted(succ.gone):
            if succ.suspended and peer in succ.asked and succ.phase in ("ask", "renew"):
                # it cannot hear every peer any more, so it cannot prove it was not declared dead:
                # it declares itself dead (the team takes its cells) and rejoins empty
                out.extend(self._told_dead(succ.life))
            succ.drop_peer(peer)
        for peer in sorted(succ.dead):
            for settled in self.handoff.abandon(peer):
                if settled.action is Action.RECLAIM:
                    for c in settled.cells:
                        self.owner_view[c] = self.uav
                    self.stats.cells_reclaimed += len(settled.cells)
                    t = settled.transfer
                    self._events.append(RegionChanged("reclaim", t.peer, t.offer.nonce, t.tid, settled.cells))
        out.extend(self._advance_resync())  # the peer it still waited for may be gone
        if succ.voided:  # dead in every view but its own: no survivor needs its share until it rejoins
            succ.abandon()
            return out
        rnd = succ.snapshot(self.position, self._now)
        if rnd is None:
            return out
        out.extend(succ.broadcast(rnd))
        if not rnd.missing():
            self._complete_round(rnd)
        return out

    def _complete_round(self, rnd: Round) -> None:
        """Step 3: adopt this UAV's part of the estate."""
        tk = self.succession.complete(rnd, self.params.grid_size)
        assigned = tk.assignment >= 0
        self.owner_view[assigned] = tk.assignment[assigned]
        self.stats.takeovers += 1
        cells = tk.cells
        if cells and self.succession.voided:  # declared dead itself: it owns nothing of that life
            self._reject("takeover_while_voided", None)
            cells = ()
        elif cells:
            self.ledger.apply(cells, Input.TAKE)
            for c in cells:
                self.ledger.epoch[c] = tk.epoch
            self.stats.cells_taken_over += len(cells)
            self.stats.region_changes += 1
        dead = tuple(sorted(unresolved(tk.key).items()))
        if cells or dead:
            self._events.append(RegionChanged("takeover", dead[0][0] if dead else -1, 0, None, cells, dead))

    def _on_estate(self, msg: EstateShare) -> list[BrainMessage]:
        succ = self.succession
        key = key_of(msg)
        own = unresolved(key).get(self.uav)
        if own is not None and own >= succ.life:  # a peer holds this UAV dead
            return self._told_dead(own)
        out: list[BrainMessage] = []
        rnd = succ.round if succ.round is not None and succ.round.key == key else succ.past.get(key)
        if rnd is None:
            succ.join(msg)
            out.extend(self._begin_round())  # the round of our (perhaps merged) view, if not begun
            rnd = succ.round if succ.round is not None and succ.round.key == key else None
            if rnd is None:  # its view is behind ours (or was merged into a new one): ours tells it
                mine = succ.round if succ.round is not None else succ.past.get(succ.view())
                if mine is not None and not any(isinstance(m, EstateShare) and m.dst == msg.src for m in out):
                    out.append(succ.share_for(mine, msg.src))
                return out
        if msg.src in rnd.survivors:
            rnd.shares.setdefault(msg.src, msg)  # a snapshot never changes: the first copy is it
        if self.uav not in msg.have and not any(isinstance(m, EstateShare) and m.dst == msg.src for m in out):
            out.append(succ.share_for(rnd, msg.src))
        if rnd is succ.round and not rnd.missing():
            self._complete_round(rnd)
        return out

    def _on_resync(self, msg: Resync) -> list[BrainMessage]:
        """A returning UAV asks (survivor side); every change of the view starts its round."""
        succ = self.succession
        before = succ.view()
        reply, action = succ.answer_resync(msg)
        out: list[BrainMessage] = []
        if action == "join":  # it knows it was declared dead in a life we did not: take part
            succ.add_death(msg.src, reply.life)
        if succ.view() != before:
            out.extend(self._begin_round())
            if action == "join":
                reply = succ.dead_notice(msg.src)
        out.append(reply)
        return out

    def _on_resync_reply(self, msg: ResyncReply) -> list[BrainMessage]:
        """A peer's answer, or its unasked news that this UAV was declared dead (returning side)."""
        succ = self.succession
        out: list[BrainMessage] = []
        if msg.status != "alive":
            out.extend(self._told_dead(msg.life))
        if not succ.suspended or msg.src not in succ.asked:
            return out
        if msg.status == "alive" and succ.phase == "ask":
            succ.lives[self.uav] = max(succ.life, msg.life)  # a restarted UAV learns its life
        succ.replies[msg.src] = msg
        return out + self._advance_resync()

    def _advance_resync(self) -> list[BrainMessage]:
        succ = self.succession
        out: list[BrainMessage] = []
        while succ.suspended:
            step = succ.advance()
            if step is None:
                break
            if step == "resume":
                life, voided = succ.resume()
                self._events.append(Resumed(life, voided))
                out.extend(self._begin_round())  # its new life is a new view
                break
            out.extend(succ.questions())
        return out

    def _told_dead(self, life: int) -> list[BrainMessage]:
        """A peer holds this UAV dead in `life` (or it cannot prove otherwise: it declared a peer
        dead while it asked): suspend (if not yet) and give the region up."""
        succ = self.succession
        if life < succ.life:
            self._reject("stale_death_notice", None)
            return []
        out: list[BrainMessage] = []
        if not succ.suspended:
            out.extend(succ.begin_resync(range(self.team_size), self._now))
        if succ.known_dead is None or life > succ.known_dead:
            succ.declared_dead_in(life)
            self._void(life)
            succ.abandon()
            out = [m for m in out if not isinstance(m, Resync)] + succ.questions()
        return out

    def _void(self, life: int) -> None:
        cells = self.handoff.void()
        mine = self.owner_view == self.uav
        self.owner_view[mine] = -1
        self.stats.cells_voided += len(cells)
        if cells:
            self.stats.region_changes += 1
        self._events.append(RegionChanged("void", self.uav, 0, None, cells, ((self.uav, life),)))

    def _succession_timer(self) -> float | None:
        succ = self.succession
        times = []
        if succ.round is not None:
            if succ.round.retry is not None and succ.round.retry.deadline is not None:
                times.append(succ.round.retry.deadline)
        if succ.suspended and succ.resync_retry is not None and succ.resync_retry.deadline is not None:
            times.append(succ.resync_retry.deadline)
        return min(times, default=None)

    def _succession_on_timer(self) -> list[BrainMessage]:
        """Shares to the survivors still missing, questions asked again."""
        succ = self.succession
        out: list[BrainMessage] = []
        rnd = succ.round
        if rnd is not None and rnd.retry is not None and rnd.retry.due(self._now):
            if rnd.retry.fire(self._now, True):
                out.extend(succ.share_for(rnd, p) for p in rnd.missing())
        rt = succ.resync_retry
        if succ.suspended and rt is not None and rt.due(self._now):
            if rt.tries_left <= 1:  # a returning UAV never stops asking (at rto_max at most)
                rt.tries_left = rt.backoff.budget
            if rt.fire(self._now, True):
                out.extend(succ.questions())
        self.stats.retransmissions += len(out)
        return out

    # -- motion planning (section 5.2.3) ------------------------------------------------------------
    def plan(self) -> FlyTo | Loiter:
        """(52)-(63): the detection-gain waypoint over U_k (H_k first), flown in a straight line."""
        if self.succession.suspended:
            return Loiter("resynchronising: this UAV may have been declared dead")
        active = self._unsearched()  # U_k
        high = active & (self.belief >= self.params.eps_d)  # H_k
        choice = select_waypoint(self.belief, active, high, self.position, self.params)
        if choice is None:
            return Loiter("responsibility region exhausted")
        target = (float(choice.cell[0]), float(choice.cell[1]))
        dist = math.hypot(target[0] - self.position[0], target[1] - self.position[1])
        return FlyTo(target=target, heading=choice.heading, distance=dist)

    def restore(
        self,
        records: Sequence[Record],
        region: np.ndarray | None,
        position: tuple[float, float] | None,
        heading: float,
        protocol: dict[str, Any] | None = None,
    ) -> None:
        """A restarted UAV carries on from its journal: every record it had fused is fused again (its
        own mark their cells inspected and advance its sequence; positives are held for DSF again,
        so neighbours that lack one get it), `region` (the cells it owned, None: the initial) becomes
        R_k, and the detection phase starts at `position`. Cells it no longer owns have an unknown
        owner until a neighbour says otherwise. `protocol` (robust): the `protocol_state()` it last
        journalled; its cell states replace `region`, and it carries on with the same transfer ids,
        decisions, lives and takeover round."""
        for rec in records:
            self._fuse(rec)
            if rec.origin == self.uav or rec.z == 1:
                self.inspected[rec.cell] = True
            if rec.origin == self.uav:
                self._seq = max(self._seq, rec.seq + 1)
                self.stats.sensed += 1
            if rec.z == 1 and self.method.dsf:
                self.dsf.add_local(rec)
        if region is not None:
            mask = np.asarray(region, dtype=bool)
            if mask.shape != self.inspected.shape:
                raise ValueError(f"restored region shape {mask.shape} != grid {self.inspected.shape}")
            self.owner_view[(self.owner_view == self.uav) & ~mask] = -1
            self.owner_view[mask] = self.uav
            self.ledger = CellLedger(mask)
            self.handoff = Handoff(self.uav, self.ledger, self._backoff, self.params.grant_timeout_s)
            self.succession = Succession(self.uav, self.team_size, self.ledger, self._backoff)
        if protocol is not None and self.robust:
            self._load_protocol(protocol)
        if position is not None:
            self.arrived(position, heading)

    def protocol_state(self) -> dict[str, Any]:
        """Robust: everything of the hand-off and the succession a restarted UAV must carry on with."""
        states = self.ledger.state_array()
        ei, ej = np.nonzero(self.ledger.epoch)
        return {
            "mine": pack_mask(states == Ownership.MINE).hex(),
            "offered": pack_mask(states == Ownership.OFFERED).hex(),
            "epochs": [[int(i), int(j), int(self.ledger.epoch[i, j])] for i, j in zip(ei, ej, strict=True)],
            "nonce": self._nonce,
            "handoff": self.handoff.state(),
            "succession": self.succession.state(),
        }

    def _load_protocol(self, state: dict[str, Any]) -> None:
        shape = self.params.grid_size
        mine = unpack_mask(bytes.fromhex(state["mine"]), shape)
        offered = unpack_mask(bytes.fromhex(state["offered"]), shape)
        states = np.where(mine, Ownership.MINE, np.where(offered, Ownership.OFFERED, Ownership.NOT_MINE))
        epoch = np.zeros(shape, dtype=np.int64)
        for i, j, e in state["epochs"]:
            epoch[int(i), int(j)] = int(e)
        self.ledger = CellLedger.from_states(states, epoch)
        self.owner_view[(self.owner_view == self.uav) & ~mine] = -1
        self.owner_view[mine] = self.uav
        self.handoff = Handoff(self.uav, self.ledger, self._backoff, self.params.grant_timeout_s)
        self.handoff.load(state["handoff"], self._now)
        self.succession = Succession(self.uav, self.team_size, self.ledger, self._backoff)
        self.succession.load(state["succession"])
        self._nonce = max(self._nonce, int(state["nonce"]))

    def arrived(self, position: tuple[float, float], heading: float) -> None:
        """The UAV reached a waypoint: a new stationary detection phase begins there."""
        self.position = (float(position[0]), float(position[1]))
        self.heading = float(heading)
        self._begin_detection()

    def _reject(self, reason: str, msg: BrainMessage | None) -> None:
        self.stats.rejected[reason] = self.stats.rejected.get(reason, 0) + 1
        self._events.append(
            Rejected(reason, None if msg is None else msg.src, None if msg is None else msg.kind)
        )


class UnregionedBrain(Brain):
    """The brain of a method without responsibility regions at sensing time (the five methods of
    `uavsearch.methods.baselines`, `uavsearch.methods.hollinger` and `uavsearch.methods.hou`): it
    senses every visible cell it has not inspected itself (F_k minus D_k), and the base waypoint
    selection considers the whole grid. The initial Voronoi region stays as it was (never
    renegotiated): a Lawnmower sweeps it."""

    def _sense_mask(self, fi: np.ndarray, fj: np.ndarray) -> np.ndarray:
        return ~self.inspected[fi, fj]

    def _unsearched(self) -> np.ndarray:
        return ~self.inspected

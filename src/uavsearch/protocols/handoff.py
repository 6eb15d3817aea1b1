"""Safe responsibility-region hand-off under loss, duplication, reordering, delay and partitions.

The `protocol="robust"` replacement of the paper's one-shot grant (47)-(50). The owner still
resolves requests with the paper's tie-break (45)-(46), yields (47) and returned records (48)
(`uavsearch.protocols.region.resolve_requests`); what changes is how a yielded cell changes hands. Every
cell move goes through `uavsearch.protocols.region.TRANSITIONS`, applied by the UAV's `CellLedger`.

Protocol (owner l, requester k, cell c; states MINE / OFFERED / NOT_MINE at each UAV):
1. k sends `RegionRequest(nonce)` to its neighbours and opens the round: the nonce is open until
   `grant_timeout` after the send (`open_round`); the host learns from `Brain.awaiting_grants` and
   `next_deadline` how long to wait. Requests are not retransmitted: a lost one only costs a round.
2. l answers each request once (a request whose nonce is not above the last answered from k is a
   duplicate or stale and is dropped). Cells it yields go MINE -offer-> OFFERED: no longer searched,
   yielded again or counted as owned. Their epochs become epoch+1, and l sends an offer: the grant
   with a fresh transfer id `tid`, the new epochs and the returned records. A grant that yields
   nothing carries no tid and needs no answer (it is the paper's grant).
3. k decides each tid once and remembers the decision; every copy of that offer gets the same
   `RegionAck(tid, accepted)`. It accepts only if the offer answers a round that is still open and
   that it never answered before, names only cells it asked for, and each cell is NOT_MINE (or
   OFFERED by k itself earlier, which k's peer can only offer back after adopting) with an epoch
   above the one k knows; then the cells go -adopt-> MINE. Otherwise (round closed by its timeout,
   never sent, stale) it rejects.
4. l: ack accepted -> OFFERED -accepted-> NOT_MINE (release); rejected -> OFFERED -rejected-> MINE
   (reclaim). Duplicate or stale acks change nothing.
5. l retransmits a pending offer (`uavsearch.protocols.retry`: rto, doubling to rto_max, at most `budget`
   times per contact) while k is a neighbour; the budget is refreshed when k re-enters the
   neighbour set or any message from k arrives.

Safety (no cell has two owners). Call the right to own c its token: at any time exactly one of
(a) one UAV has c MINE, (b) an owner has c OFFERED under a tid whose requester has not accepted,
(c) the requester accepted (MINE there) and the owner still has c OFFERED. Only the holder of a
MINE cell can offer it, and only once per request (step 2), so each tid names the token once; k
accepts a tid at most once (decisions are remembered), and l reclaims only on a rejection, which k
sends only for a tid it did not accept. In (c) the owner's OFFERED is not ownership. Duplicates are
answered from memory, reordering cannot make a stale offer win (epochs rise along the token's
path, and a closed round never reopens), delay only moves a decision to "rejected", and a
partition only parks retransmissions. Hence at most one MINE per cell, at all times.

Liveness (no cell left without an owner once the network is connected long enough). A cell has no
owner only in (b): OFFERED at l with k undecided, or decided "rejected" with the ack not yet at l.
While k stays reachable from l, l retransmits; each try round-trips with probability (1 - p)^2
under loss p < 1; k's round closes after grant_timeout, so every decision is final; the first ack
that arrives settles the cell (released: k owns it; reclaimed: l owns it). A contact whose
`budget` tries all fail (probability (1 - (1 - p)^2)^budget: 2e-5 for p = 0.3 and the default
budget 16) parks the offer until the next contact, a message from k, or - while k's beacons keep
arriving - the next renewal window (`Brain.heard`, once per `Backoff.bound_s()`), each of which
brings a fresh budget; so the offer is settled with probability 1 over a long enough contact.

Retry bounds: at most `budget` retransmissions of each pending offer per contact, each a copy of
the same offer, over `Backoff.bound_s()` mission seconds; one ack per offer copy received.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Sequence
from dataclasses import dataclass

from uavsearch.protocols.messages import Cell, RegionAck, RegionGrant, RegionRequest
from uavsearch.protocols.region import Action, CellLedger, Input
from uavsearch.protocols.retry import Backoff, Retry

Offered = tuple[int, int, tuple[Cell, ...]]  # an offer awaiting its ack: (peer, tid, cells OFFERED)


@dataclass
class Transfer:
    """Owner side: one offer awaiting its RegionAck."""

    tid: int
    peer: int
    offer: RegionGrant
    cells: set[Cell]  # still OFFERED under this tid
    retry: Retry


@dataclass(frozen=True)
class Decision:
    """Requester side: the answer to one offer copy."""

    accepted: bool
    fresh: bool  # False: a copy of an offer decided before (answered the same, nothing changes)
    reason: str | None = None  # why it was rejected
    asked: frozenset[Cell] = frozenset()  # the round's requested cells (fresh decisions only)


@dataclass(frozen=True)
class Settled:
    """Owner side: an acknowledged offer; `cells` are those that were still OFFERED under it."""

    transfer: Transfer
    action: Action | None
    cells: tuple[Cell, ...]


class Handoff:
    """One UAV's robust hand-off state, both roles (see the module docstring)."""

    def __init__(self, uav: int, ledger: CellLedger, backoff: Backoff, grant_timeout: float) -> None:
        if grant_timeout <= 0:
            raise ValueError(f"grant_timeout must be > 0, got {grant_timeout}")
        self.uav = uav
        self.ledger = ledger
        self.backoff = backoff
        self.grant_timeout = grant_timeout
        self.transfers: dict[int, Transfer] = {}
        self._next_tid = 0
        self._offered_in: dict[Cell, int] = {}  # OFFERED cell -> its tid
        self._last_nonce: dict[int, int] = {}  # requester -> highest request nonce answered
        self.open: dict[
            tuple[int, int], tuple[frozenset[Cell], float]
        ] = {}  # (owner, nonce) -> asked, deadline
        self.decided: dict[tuple[int, int], bool] = {}  # (owner, tid) -> accepted
        self.retransmissions = 0
        self.dirty = False  # changed since the host last journalled `state()`

    # -- what a crash journal keeps ----------------------------------------------------------------
    def state(self) -> dict[str, object]:
        """What a restarted UAV needs: its transfer ids, the offers awaiting an ack (their cells are
        OFFERED in the ledger), the requests answered, and every decision on an offer (a copy that
        arrives after the restart must get the same answer, or the owner would reclaim a cell this
        UAV adopted). Open rounds are not kept: after a restart a late offer is refused, and the
        owner takes its cells back."""
        return {
            "next_tid": self._next_tid,
            "last_nonce": sorted([k, n] for k, n in self._last_nonce.items()),
            "decided": sorted([o, t, a] for (o, t), a in self.decided.items()),
            "transfers": [
                [t.tid, t.peer, t.offer.to_wire(), sorted([list(c) for c in t.cells])]
                for t in self.transfers.values()
            ],
        }

    def load(self, state: dict[str, object], now: float) -> None:
        """Carry on from `state()` (the ledger, with its OFFERED cells, is restored by the caller)."""
        self._next_tid = int(state["next_tid"])  # type: ignore[call-overload]
        self._last_nonce = {int(k): int(n) for k, n in state["last_nonce"]}  # type: ignore[attr-defined]
        self.decided = {(int(o), int(t)): bool(a) for o, t, a in state["decided"]}  # type: ignore[attr-defined]
        for tid, peer, wire, cells in state["transfers"]:  # type: ignore[attr-defined]
            offer = RegionGrant.from_wire(self.uav, int(peer), wire)
            retry = Retry(self.backoff)
            retry.arm(now)
            t = Transfer(int(tid), int(peer), offer, {(int(c[0]), int(c[1])) for c in cells}, retry)
            self.transfers[t.tid] = t
            for c in t.cells:
                self._offered_in[c] = t.tid

    # -- owner side ----------------------------------------------------------------------------
    def fresh_requests(self, requests: Sequence[RegionRequest]) -> tuple[list[RegionRequest], int]:
        """The requests not answered before (step 2), the latest per requester; returns (fresh,
        number dropped). Two rounds of one requester in one batch would both win the same cells."""
        latest: dict[int, RegionRequest] = {}
        for req in requests:
            best = latest.get(req.src)
            if req.nonce > self._last_nonce.get(req.src, -1) and (best is None or req.nonce > best.nonce):
                latest[req.src] = req
        chosen = {id(r) for r in latest.values()}
        fresh = []
        for r in requests:
            if id(r) in chosen:
                chosen.discard(id(r))  # the same object twice is still one request
                fresh.append(r)
        for req in fresh:
            self._last_nonce[req.src] = req.nonce
            self.dirty = True
        return fresh, len(requests) - len(fresh)

    def offer(self, grant: RegionGrant, now: float) -> RegionGrant:
        """Turn a resolved grant (47)-(48) into an offer: its cells MINE -> OFFERED, new epochs, a tid."""
        if not grant.yielded:
            return grant
        tid = self._next_tid
        self._next_tid += 1
        epochs = tuple(int(self.ledger.epoch[c]) + 1 for c in grant.yielded)
        self.ledger.apply(grant.yielded, Input.OFFER)
        for c, e in zip(grant.yielded, epochs, strict=True):
            self.ledger.epoch[c] = e
            self._offered_in[c] = tid
        offer = grant.model_copy(update={"tid": tid, "epochs": epochs})
        self.dirty = True
        retry = Retry(self.backoff)
        retry.arm(now)
        self.transfers[tid] = Transfer(tid, grant.dst, offer, set(grant.yielded), retry)
        return offer

    def on_ack(self, ack: RegionAck) -> Settled | None:
        """Step 4; None for a duplicate or stale ack."""
        t = self.transfers.get(ack.tid)
        if t is None or t.peer != ack.src:
            return None
        del self.transfers[ack.tid]
        self.dirty = True
        cells = tuple(sorted(t.cells))
        for c in cells:
            del self._offered_in[c]
        action = self.ledger.apply(cells, Input.ACCEPTED if ack.accepted else Input.REJECTED)
        return Settled(t, action, cells)

    # -- requester side ------------------------------------------------------------------------
    def open_round(self, peers: Iterable[int], nonce: int, cells: Iterable[Cell], now: float) -> None:
        asked = frozenset(cells)
        for peer in peers:
            self.open[(peer, nonce)] = (asked, now + self.grant_timeout)

    def close(self, owner: int, nonce: int) -> frozenset[Cell] | None:
        """Answer to a round arrived (a grant without cells): the asked cells, None if not open."""
        entry = self.open.pop((owner, nonce), None)
        return None if entry is None else entry[0]

    def decide(self, offer: RegionGrant) -> Decision:
        """Step 3: accept (and adopt) or reject an offer; copies get the remembered answer."""
        assert offer.tid is not None and offer.epochs is not None
        key = (offer.src, offer.tid)
        if key in self.decided:
            return Decision(self.decided[key], fresh=False)
        entry = self.open.pop((offer.src, offer.nonce), None)
        asked = frozenset() if entry is None else entry[0]
        reason = self._refusal(offer, entry is not None, asked)
        self.decided[key] = reason is None
        self.dirty = True
        if reason is not None:
            return Decision(False, fresh=True, reason=reason, asked=asked)
        for c, e in zip(offer.yielded, offer.epochs, strict=True):
            self.ledger.epoch[c] = e
            old = self._offered_in.pop(c, None)
            if old is not None:  # offered back by the peer that adopted it: that offer was accepted
                self._forget_cell(old, c)
        self.ledger.apply(offer.yielded, Input.ADOPT)
        return Decision(True, fresh=True, asked=asked)

    def _refusal(self, offer: RegionGrant, was_open: bool, asked: frozenset[Cell]) -> str | None:
        assert offer.epochs is not None
        if not was_open:
            return "closed_nonce"  # timed out, answered already, or never sent
        if not asked.issuperset(offer.yielded):
            return "unrequested_cell"
        if not self.ledger.can(offer.yielded, Input.ADOPT):
            return "already_mine"
        if any(e <= self.ledger.epoch[c] for c, e in zip(offer.yielded, offer.epochs, strict=True)):
            return "stale_epoch"
        return None

    def _forget_cell(self, tid: int, cell: Cell) -> None:
        t = self.transfers[tid]
        t.cells.discard(cell)
        if not t.cells:
            del self.transfers[tid]

    def awaiting(self) -> bool:
        return bool(self.open)

    def refuse(self, offer: RegionGrant, reason: str) -> Decision:
        """Reject an offer without looking at it (this UAV may not adopt now: it is locked for a
        takeover, or suspended); the decision is remembered like any other, so no later copy of the
        offer can be accepted after the owner reclaimed it."""
        assert offer.tid is not None
        key = (offer.src, offer.tid)
        if key in self.decided:
            return Decision(self.decided[key], fresh=False)
        self.open.pop((offer.src, offer.nonce), None)
        self.decided[key] = False
        self.dirty = True
        return Decision(False, fresh=True, reason=reason)

    # -- succession (`uavsearch.protocols.succession`) -----------------------------------------------------
    def abandon(self, peer: int) -> list[Settled]:
        """`peer` was declared dead: rounds awaiting its grants close, and what was offered to it is
        let go (OFFERED -settle-> NOT_MINE), never reclaimed: it may have accepted a cell and passed
        it on before it died, so the takeover round, whose snapshots count an offer to the dead as
        holding nothing, gives the cell to whoever holds it or to the estate's assignee (reclaiming
        it could make a second owner; keeping it offered could be reclaimed later, when the dead
        UAV, re-admitted, rejects a copy)."""
        for key in [k for k in self.open if k[0] == peer]:
            del self.open[key]
        return self.settle_offers(t for t, tr in self.transfers.items() if tr.peer == peer)

    def settle_offers(self, tids: Iterable[int]) -> list[Settled]:
        """The offers `tids` (those still pending) end without an ack: their cells go NOT_MINE."""
        out = []
        for tid in sorted(set(tids)):
            t = self.transfers.get(tid)
            if t is not None:
                out.extend(self.settle(sorted(t.cells)))
        return out

    def pending(self) -> tuple[Offered, ...]:
        """The offers awaiting an ack, as a takeover snapshot names them: (peer, tid, cells)."""
        return tuple((t.peer, t.tid, tuple(sorted(t.cells))) for _, t in sorted(self.transfers.items()))

    def accepted(self) -> tuple[tuple[int, int], ...]:
        """Every offer this UAV accepted, as (owner, tid): a takeover round learns from it which
        cells an owner still has OFFERED are no longer that owner's to reclaim."""
        return tuple(sorted(key for key, ok in self.decided.items() if ok))

    def settle(self, cells: Iterable[Cell]) -> list[Settled]:
        """Those of `cells` this UAV still has OFFERED leave their offers (OFFERED -settle->
        NOT_MINE): a takeover round, or a death, decides their owner."""
        by_tid: dict[int, list[Cell]] = {}
        for c in cells:
            tid = self._offered_in.pop(c, None)
            if tid is not None:
                by_tid.setdefault(tid, []).append(c)
        out = []
        for tid, moved in sorted(by_tid.items()):
            t = self.transfers[tid]
            t.cells.difference_update(moved)
            if not t.cells:
                del self.transfers[tid]
            out.append(Settled(t, self.ledger.apply(sorted(moved), Input.SETTLE), tuple(sorted(moved))))
            self.dirty = True
        return out

    def forget(self) -> None:
        """This UAV was declared dead and gave its cells up (`Regions.void`): its offers and open
        rounds are forgotten."""
        self.transfers.clear()
        self._offered_in.clear()
        self.open.clear()
        self.dirty = True

    # -- contacts and timers -------------------------------------------------------------------
    def heard_from(self, peer: int, now: float) -> None:
        """A contact began with `peer` or a message from it arrived: fresh budgets for its offers."""
        for t in self.transfers.values():
            if t.peer == peer:
                t.retry.refresh(now, pending=True)

    def next_deadline(self) -> float | None:
        best = None  # `min` of the retransmissions set and the open rounds' ends (first of equals)
        for tr in self.transfers.values():
            t = tr.retry.deadline
            if t is not None and (best is None or t < best):
                best = t
        for _, t in self.open.values():
            if best is None or t < best:
                best = t
        return best

    def on_timer(
        self, now: float, neighbours: Collection[int]
    ) -> tuple[list[RegionGrant], list[tuple[int, int]]]:
        """Due retransmissions (step 5) and the rounds whose grant wait ended: (offers, (owner, nonce))."""
        resend = []
        for tid in sorted(self.transfers):
            t = self.transfers[tid]
            if t.retry.due(now) and t.retry.fire(now, t.peer in neighbours):
                self.retransmissions += 1
                resend.append(t.offer)
        expired = sorted(key for key, (_, deadline) in self.open.items() if deadline <= now)
        for key in expired:
            del self.open[key]
        return resend, expired

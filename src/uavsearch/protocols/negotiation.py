"""Responsibility-region negotiation (section 5.2.2) as a brain composes it: the paper's one-shot
grants (`PaperNegotiation`, (47)-(50)) or the acknowledged hand-off (`RobustNegotiation`,
`uavsearch.protocols.handoff`), behind one interface (`uavsearch.protocols.port.Composed`).

Both compute the request set and the triggers (35)-(41) and answer a batch of requests with the
tie-break (45)-(46), yields (47) and returned records (48) (`uavsearch.protocols.region`); they
differ in how a yielded cell changes hands: the paper's owner drops it at once and the requester
adopts it from the grant (between the two the cell has no owner, never two: Theorem 3, but a lost
grant orphans it); the robust owner offers it and settles the offer on the requester's
acknowledgement (no cell ever has two owners, and none is left without one once the link works).
Every cell moves through the transition table of `uavsearch.protocols.region`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, ClassVar, Literal

import numpy as np

from uavsearch.protocols.handoff import Handoff, Offered, Settled
from uavsearch.protocols.messages import BrainMessage, Cell, RegionAck, RegionGrant, RegionRequest
from uavsearch.protocols.notices import GrantTimedOut, RecordsFused, RegionChanged
from uavsearch.protocols.port import Composed, Port
from uavsearch.protocols.region import (
    Action,
    Input,
    Regions,
    adaptation_trigger,
    high_value_set,
    request_set,
    resolve_requests,
)
from uavsearch.protocols.retry import Backoff


class _Negotiation(Composed):
    """What both protocols share: the request set and the owner's answer (see the module docstring)."""

    kinds: ClassVar[tuple[type[BrainMessage], ...]] = (RegionRequest, RegionGrant)

    def __init__(self, port: Port, regions: Regions) -> None:
        self.port = port
        self.regions = regions
        self.nonce = 0  # the requester's negotiation counter, echoed by the grants

    # -- requester side --------------------------------------------------------------------------
    def request(self, now: float) -> list[RegionRequest]:
        """(35)-(41): when chi_adp holds, the request set and q_k to every current neighbour."""
        p = self.port
        if not p.neighbours or p.suspended:
            return []
        region, params = self.regions.region, p.params
        high = high_value_set(p.belief, p.inspected, region, params)
        req = request_set(
            p.belief, p.inspected, region, p.position, self.regions.owner, p.neighbours.keys(), params
        )
        if not adaptation_trigger(p.belief, high, req, bool(p.neighbours), params):
            return []
        ci, cj = np.nonzero(req)
        cells = tuple((int(i), int(j)) for i, j in zip(ci, cj, strict=True))
        self.nonce += 1
        peers = sorted(p.neighbours)
        self._open(peers, cells, now)
        out = [
            RegionRequest(src=p.uav, dst=nb, position=p.position, cells=cells, nonce=self.nonce)
            for nb in peers
        ]
        p.stats.requests_sent += len(out)
        return out

    def _open(self, peers: list[int], cells: tuple[Cell, ...], now: float) -> None:
        raise NotImplementedError

    def awaiting(self) -> bool:
        """Whether some request round still waits for a grant."""
        raise NotImplementedError

    def _adopt_grant(self, grant: RegionGrant, asked: frozenset[Cell]) -> bool:
        """A grant that yields a cell this UAV did not ask for, or already owns, is refused whole
        and leaves the round open for the owner's real answer; otherwise its cells enter R_k (50)."""
        if any(c not in asked for c in grant.yielded):
            self.port.reject("unrequested_cell", grant)
            return False
        if not self.regions.ledger.can(grant.yielded, Input.ADOPT):
            self.port.reject("granted_owned_cell", grant)
            return False
        self.regions.ledger.apply(grant.yielded, Input.ADOPT)
        self._adopted(grant, asked)
        return True

    def _adopted(self, grant: RegionGrant, asked: frozenset[Cell]) -> None:
        """After the cells entered R_k: owner map, returned records (49), and what was not granted."""
        p, owner = self.port, self.regions.owner
        self.regions.assign(grant.yielded, p.uav)
        returned = set()
        fused = []
        for rec in grant.records:
            if p.fuse(rec):
                fused.append(rec)
            p.inspected[rec.cell] = True
            returned.add(rec.cell)
        if fused:
            p.stats.fused_remote += len(fused)
            p.notify(RecordsFused(grant.src, tuple(fused)))
        for c in sorted(asked.difference(grant.yielded, returned)):
            if owner[c] == grant.src:
                owner[c] = -1  # not (or no longer) the asked neighbour's: stop asking it
        if grant.yielded:
            p.stats.cells_adopted += len(grant.yielded)
            p.stats.region_changes += 1
            p.notify(RegionChanged("adopt", grant.src, grant.nonce, grant.tid, grant.yielded))

    # -- owner side ------------------------------------------------------------------------------
    def answer(self, requests: Sequence[RegionRequest], now: float) -> list[RegionGrant]:
        """The owner's answer to a batch of requests: the tie-break (46), yields (47) and returned
        records (48); a yielded cell leaves R_l before the grant is sent (robust: as an offer)."""
        p = self.port
        lock = p.adoption_lock
        if lock is not None:
            # suspended: what it holds may not be its own; locked for a takeover round: its share
            # says what it held when it locked, and a cell it gave away now could reach a UAV that
            # dies before the round ends without the round knowing (review of swarm seed 2216)
            p.reject(lock, requests[0] if requests else None)
            return []
        requests = self._fresh(requests)
        busy = p.inspected
        if p.sensing_cell is not None:  # the cell under the sensor is not given away
            busy = p.inspected.copy()
            busy[p.sensing_cell] = True
        out = []
        for g in resolve_requests(p.uav, requests, self.regions.region, busy, p.records_by_cell):
            if not (g.yielded or g.records or self._sends_empty()):
                continue
            g = self._give(g, now)
            self.regions.assign(g.yielded, g.dst)
            if g.yielded:
                p.notify(RegionChanged("yield", g.dst, g.nonce, g.tid, g.yielded))
            p.stats.cells_yielded += len(g.yielded)
            out.append(g)
        if any(g.yielded for g in out):
            p.stats.region_changes += 1
        return out

    def _fresh(self, requests: Sequence[RegionRequest]) -> Sequence[RegionRequest]:
        return requests

    def _sends_empty(self) -> bool:
        """Whether a grant that yields and returns nothing is sent (the robust rounds close on it)."""
        return True

    def _give(self, grant: RegionGrant, now: float) -> RegionGrant:
        raise NotImplementedError

    def handle(self, msg: BrainMessage, now: float) -> list[BrainMessage]:
        if isinstance(msg, RegionRequest):
            return list(self.answer([msg], now))
        assert isinstance(msg, RegionGrant)
        return self._on_grant(msg, now)

    def _on_grant(self, grant: RegionGrant, now: float) -> list[BrainMessage]:
        raise NotImplementedError


class PaperNegotiation(_Negotiation):
    """The paper's exchange: request -> grant -> adoption (47)-(50), nothing acknowledged. A round
    stays open until its grant arrives (a lost grant leaves it open: the host bounds its wait)."""

    def __init__(self, port: Port, regions: Regions) -> None:
        super().__init__(port, regions)
        self.open_rounds: dict[tuple[int, int], tuple[Cell, ...]] = {}  # (owner, nonce) -> asked cells

    def _open(self, peers: list[int], cells: tuple[Cell, ...], now: float) -> None:
        for nb in peers:
            self.open_rounds[(nb, self.nonce)] = cells

    def awaiting(self) -> bool:
        return bool(self.open_rounds)

    def _sends_empty(self) -> bool:
        """params.empty_grant="omit": an owner with nothing to yield or return stays silent."""
        return self.port.params.empty_grant == "send"

    def _give(self, grant: RegionGrant, now: float) -> RegionGrant:
        self.regions.ledger.apply(grant.yielded, Input.YIELD)  # MINE -> NOT_MINE at once (50)
        return grant

    def _on_grant(self, grant: RegionGrant, now: float) -> list[BrainMessage]:
        if grant.tid is not None:
            self.port.reject("offer_in_paper_protocol", grant)
            return []
        asked = self.open_rounds.get((grant.src, grant.nonce))
        if asked is None:
            self.port.reject("unsolicited_grant", grant)
            return []
        if self._adopt_grant(grant, frozenset(asked)):
            self.open_rounds.pop((grant.src, grant.nonce), None)
        return []


class RobustNegotiation(_Negotiation):
    """The acknowledged hand-off (`uavsearch.protocols.handoff`: its docstring has the protocol and
    its safety argument)."""

    kinds = (RegionRequest, RegionGrant, RegionAck)

    def __init__(self, port: Port, regions: Regions, backoff: Backoff) -> None:
        super().__init__(port, regions)
        self.backoff = backoff
        self.handoff = Handoff(port.uav, regions.ledger, backoff, port.params.grant_timeout_s)

    def _open(self, peers: list[int], cells: tuple[Cell, ...], now: float) -> None:
        self.handoff.dirty = True  # a restarted UAV must not reuse a nonce its peers answered
        self.handoff.open_round(peers, self.nonce, cells, now)

    def awaiting(self) -> bool:
        return self.handoff.awaiting()

    def _fresh(self, requests: Sequence[RegionRequest]) -> Sequence[RegionRequest]:
        fresh, dropped = self.handoff.fresh_requests(requests)
        for _ in range(dropped):
            self.port.reject("stale_request", None)
        return fresh

    def _give(self, grant: RegionGrant, now: float) -> RegionGrant:
        return self.handoff.offer(grant, now)  # MINE -> OFFERED, awaiting the RegionAck

    def handle(self, msg: BrainMessage, now: float) -> list[BrainMessage]:
        if isinstance(msg, RegionAck):
            self._on_ack(msg)
            return []
        return super().handle(msg, now)

    def _on_grant(self, grant: RegionGrant, now: float) -> list[BrainMessage]:
        if grant.tid is not None:
            return [self._on_offer(grant)]
        if grant.yielded:
            self.port.reject("unacknowledgeable_grant", grant)  # a paper grant would orphan on loss
            return []
        asked = self.handoff.close(grant.src, grant.nonce)
        if asked is None:
            self.port.reject("unsolicited_grant", grant)
            return []
        self._adopt_grant(grant, asked)
        return []

    def _on_offer(self, offer: RegionGrant) -> RegionAck:
        """Requester side (`uavsearch.protocols.handoff` step 3): every copy gets the same answer."""
        assert offer.tid is not None
        lock = self.port.adoption_lock
        d = self.handoff.refuse(offer, lock) if lock is not None else self.handoff.decide(offer)
        if d.fresh and not d.accepted:
            self.port.reject(d.reason or "rejected_offer", offer)
        elif d.fresh:
            self._adopted(offer, d.asked)
        return RegionAck(src=self.port.uav, dst=offer.src, tid=offer.tid, accepted=d.accepted)

    def _on_ack(self, ack: RegionAck) -> None:
        """Owner side (`uavsearch.protocols.handoff` step 4): release or reclaim the offered cells."""
        settled = self.handoff.on_ack(ack)
        if settled is None:
            self.port.reject("stale_ack", ack)
            return
        if settled.action is Action.RECLAIM:
            self._reclaimed(settled)
            self.port.stats.region_changes += 1
        elif settled.action is not None:
            t = settled.transfer
            self.port.notify(RegionChanged("release", t.peer, t.offer.nonce, t.tid, settled.cells))

    def _reclaimed(self, settled: Settled) -> None:
        self.regions.assign(settled.cells, self.port.uav)
        self.port.stats.cells_reclaimed += len(settled.cells)
        t = settled.transfer
        cause: Literal["reclaim"] = "reclaim"
        self.port.notify(RegionChanged(cause, t.peer, t.offer.nonce, t.tid, settled.cells))

    # -- succession (`uavsearch.protocols.takeover`) -----------------------------------------------
    def abandon(self, peer: int) -> None:
        """`peer` was declared dead: rounds awaiting it close, and what was offered to it is let go
        (the takeover round gives it)."""
        self._released(self.handoff.abandon(peer))

    def snapshot_offers(self) -> tuple[tuple[Offered, ...], tuple[tuple[int, int], ...]]:
        """What a takeover snapshot names besides the MINE cells: (pending offers, accepted offers)."""
        return self.handoff.pending(), self.handoff.accepted()

    def settle(self, tids: Iterable[int], cells: Iterable[Cell]) -> None:
        """A takeover round completed: the offers `tids` (their receivers had accepted them) and the
        estate `cells` still OFFERED here are released."""
        self._released(self.handoff.settle_offers(tids))
        self._released(self.handoff.settle(cells))

    def _released(self, settled: Iterable[Settled]) -> None:
        for s in settled:
            t = s.transfer
            self.port.notify(RegionChanged("release", t.peer, t.offer.nonce, t.tid, s.cells))

    def void(self) -> tuple[Cell, ...]:
        """This UAV was declared dead: it gives up every cell it holds and forgets its offers."""
        cells = self.regions.void()
        self.handoff.forget()
        return cells

    # -- the composed interface ------------------------------------------------------------------
    def contact(self, peer: int, entered: bool, now: float) -> None:
        self.handoff.heard_from(peer, now)

    def next_deadline(self) -> float | None:
        return self.handoff.next_deadline()

    @property
    def retransmissions(self) -> int:
        return self.handoff.retransmissions

    def on_timer(self, now: float) -> list[BrainMessage]:
        offers, expired = self.handoff.on_timer(now, self.port.reachable)
        for peer, nonce in expired:
            self.port.stats.grant_timeouts += 1
            self.port.notify(GrantTimedOut(peer, nonce))
        return list(offers)

    def take_dirty(self) -> bool:
        dirty, self.handoff.dirty = self.handoff.dirty, False
        return dirty

    def state(self) -> dict[str, Any]:
        return {"nonce": self.nonce, "handoff": self.handoff.state()}

    def rebind(self) -> None:
        """The regions got a new ledger (a restart): the hand-off starts afresh on it."""
        self.handoff = Handoff(
            self.port.uav, self.regions.ledger, self.backoff, self.port.params.grant_timeout_s
        )

    def load(self, state: Mapping[str, Any], now: float) -> None:
        self.rebind()
        self.handoff.load(state["handoff"], now)
        self.nonce = max(self.nonce, int(state["nonce"]))

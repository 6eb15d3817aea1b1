"""Robust Distributed Selective Flooding: Algorithm 2's positive-record flood made reliable under loss.

`ReliableDsfNode` is the `protocol="robust"` twin of `uavsearch.protocols.dsf.DsfNode`, with the same E_k
(`records`) and the same session start (`flush`, trigger (28)). Time is the mission time the host
passes in; nothing here reads a clock.

Protocol, per directed link k -> l (l a current neighbour of k):
- k keeps `known[l]`, the records l is known to hold: received or advertised by l, acknowledged by
  l, or of origin l. Nothing known held by l, or already in flight to l, is sent to l again.
- A `DsfMessage` carries a per-link id `mid`, records pushed in full (`records`), and ids of records
  advertised for pulling (`ids`). l answers every copy it receives (a duplicate too: the first
  answer may have been lost) with `DsfAck(mids, want)`, `want` the advertised ids it lacks; k then
  pushes those. Acknowledged records and advertised ids not wanted join `known[l]`.
- What k sends: at a session start (`flush`) each neighbour's missing records in one message - its
  own records pushed, second-hand ones advertised (a neighbour that was away has most of them from
  others); a record newly learnt from a peer j is forwarded at once to every other neighbour that
  may lack it (a flood with no hop budget), advertised to the neighbours within d_com of j (which
  most likely got it from j already), pushed to the others. A record crosses a directed link in
  full once unless a copy or its acknowledgement is lost.
- Retransmission (`uavsearch.protocols.retry`): the unacknowledged pushes and advertisements towards l,
  coalesced into one message under a new mid, `rto` after the send, then at doubling intervals
  capped at `rto_max`; only while l is a neighbour; at most `budget` retransmissions per contact,
  then parked until l re-enters the neighbour set or any message from l arrives (a fresh budget).
- Contact: when l enters the neighbour set, k advertises (at the next `flush` or `on_timer`)
  every record not known held by l, so records learnt while l was away reach it too - what
  Algorithm 2's innovation-only sessions lack.

Guarantee: every positive record reaches every UAV connected to a holder long enough. While a link
is up each (re)transmission and its answer get through with probability (1 - p)^2 under a loss
rate p < 1, a lost pull is repeated by the advertisement's retransmission, each contact or message
from l renews the budget, and receivers forward at once. Traffic per contact and link: the missing
records once in full (plus their ids once when advertised), at most `budget` coalesced
retransmissions, and one ack per message received.

Why this and not digest/version-vector anti-entropy: record ids are (origin, seq) with seq counting
all of an origin's observations, so positive records are sparse in seq and a version vector does not
summarise them, and a digest exchanged on every contact costs whatever the peer holds; ids are ~4
bytes against ~25 for a record, so advertising only where the peer probably holds the record
already, and pushing elsewhere, keeps ideal-delivery traffic near Algorithm 2's. Acks are not
piggybacked on data: a link's flow is mostly one-way (forwards never go back to their sender), so
an ack would wait for data that seldom comes and the retransmission timer would fire first.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable, Mapping

from uavsearch.protocols.messages import DsfAck, DsfMessage, Record, RecordId
from uavsearch.protocols.retry import Backoff, Retry

Position = tuple[float, float]


class _Link:
    """k's state towards one peer l."""

    __slots__ = ("inflight", "known", "next_mid", "offered", "retry", "sync_at", "unacked")

    def __init__(self, backoff: Backoff) -> None:
        self.known: set[RecordId] = set()  # l holds these
        self.unacked: dict[RecordId, Record] = {}  # pushed to l, not yet acknowledged
        self.offered: set[RecordId] = set()  # advertised to l, its answer not yet here
        self.inflight: dict[
            int, tuple[tuple[RecordId, ...], tuple[RecordId, ...]]
        ] = {}  # mid -> (pushed, ids)
        self.next_mid = 0
        self.retry = Retry(backoff)
        self.sync_at: float | None = None  # a contact began: advertise everything l may lack

    def pending(self) -> bool:
        return bool(self.unacked or self.offered)


class ReliableDsfNode:
    """E_k with per-neighbour acknowledged deltas (see the module docstring).

    `d_com` (the communication radius) lets a forward advertise instead of push to the neighbours
    that are most likely neighbours of the sender too; None pushes every forward."""

    def __init__(self, uav: int, backoff: Backoff, d_com: float | None = None) -> None:
        self.uav = uav
        self.backoff = backoff
        self.d_com = d_com
        self.records: dict[RecordId, Record] = {}  # E_k
        self.links: dict[int, _Link] = {}
        self.refused_negative = 0
        self.retransmissions = 0

    def _link(self, peer: int) -> _Link:
        link = self.links.get(peer)
        if link is None:
            link = self.links[peer] = _Link(self.backoff)
        return link

    def _missing(self, peer: int, records: Iterable[Record]) -> list[Record]:
        """The records `peer` may lack and that are not in flight to it."""
        link = self._link(peer)
        skip = (link.known, link.unacked, link.offered)
        return [r for r in records if r.origin != peer and all(r.id not in s for s in skip)]

    def _send(self, peer: int, push: list[Record], ids: list[RecordId], now: float) -> DsfMessage | None:
        if not push and not ids:
            return None
        link = self._link(peer)
        mid = link.next_mid
        link.next_mid += 1
        link.inflight[mid] = (tuple(r.id for r in push), tuple(ids))
        for r in push:
            link.unacked[r.id] = r
        link.offered.update(ids)
        link.retry.arm(now)
        return DsfMessage(src=self.uav, dst=peer, mid=mid, records=tuple(push), ids=tuple(ids))

    # -- local side ----------------------------------------------------------------------------
    def add_local(self, record: Record) -> None:
        """A positive record of this UAV's own detector: enters E_k, offered at the next session."""
        if record.z != 1:
            raise ValueError("DSF floods positive records only (z = 1)")
        self.records.setdefault(record.id, record)

    def triggered(self, neighbours: Iterable[int]) -> bool:
        """(28): chi_dsf = chi_nbr AND chi_det, chi_det read as "a neighbour may lack a record"."""
        return any(self._missing(nb, self.records.values()) for nb in neighbours)

    def flush(self, neighbours: Iterable[int], now: float) -> list[DsfMessage]:
        """Session start: each neighbour gets, in one message, what it may lack - this UAV's own
        records pushed, second-hand ones advertised (and, after a contact, what was in flight)."""
        out = []
        for nb in sorted(set(neighbours)):
            msg = self._sync(nb, now)
            if msg is not None:
                out.append(msg)
        return out

    def _sync(self, peer: int, now: float) -> DsfMessage | None:
        link = self._link(peer)
        missing = self._missing(peer, self.records.values())
        push = [r for r in missing if r.origin == self.uav]
        ids = [r.id for r in missing if r.origin != self.uav]
        if link.sync_at is not None:  # a new contact: what was in flight goes again, in this message
            link.sync_at = None
            push = [*link.unacked.values(), *push]
            ids = [*sorted(link.offered), *ids]
        return self._send(peer, push, ids, now)

    # -- network side --------------------------------------------------------------------------
    def receive(
        self, msg: DsfMessage, neighbours: Mapping[int, Position], now: float
    ) -> tuple[list[Record], list[DsfMessage | DsfAck]]:
        """Merge a DSF message; returns (newly learnt records, the ack and the forwards to send)."""
        src = msg.src
        link = self._link(src)
        new: list[Record] = []
        for rec in msg.records:
            if rec.z != 1:  # negative records stay local (section 4): never merged or forwarded
                self.refused_negative += 1
                continue
            self._holds(link, rec.id)
            if rec.id not in self.records:
                self.records[rec.id] = rec
                new.append(rec)
        want = []
        for rid in msg.ids:
            self._holds(link, rid)
            if rid not in self.records:
                want.append(rid)
        self._settle(link)
        self.heard_from(src, now)
        out: list[DsfMessage | DsfAck] = []
        if msg.mid is not None:
            out.append(DsfAck(src=self.uav, dst=src, mids=(msg.mid,), want=tuple(want)))
        out.extend(self._forward(src, new, neighbours, now))
        return new, out

    def _forward(
        self, src: int, new: list[Record], neighbours: Mapping[int, Position], now: float
    ) -> list[DsfMessage]:
        out = []
        here = neighbours.get(src)
        for nb in sorted(set(neighbours) - {src}):
            missing = self._missing(nb, new)
            if self.d_com is not None and here is not None and math.dist(here, neighbours[nb]) <= self.d_com:
                msg = self._send(nb, [], [r.id for r in missing], now)  # nb most likely heard src
            else:
                msg = self._send(nb, missing, [], now)
            if msg is not None:
                out.append(msg)
        return out

    def receive_ack(self, ack: DsfAck, now: float) -> list[DsfMessage]:
        """The peer holds what the acknowledged messages carried, except the ids it wants: push those."""
        link = self._link(ack.src)
        want = set(ack.want)
        for mid in ack.mids:
            pushed, ids = link.inflight.pop(mid, ((), ()))
            for rid in pushed:
                self._holds(link, rid)
            for rid in ids:
                link.offered.discard(rid)
                if rid not in want:
                    link.known.add(rid)
        pull = [self.records[r] for r in sorted(want) if r in self.records and r not in link.known]
        pull = [r for r in pull if r.id not in link.unacked]
        self._settle(link)
        self.heard_from(ack.src, now)
        msg = self._send(ack.src, pull, [], now)
        return [] if msg is None else [msg]

    @staticmethod
    def _holds(link: _Link, rid: RecordId) -> None:
        link.known.add(rid)
        link.unacked.pop(rid, None)
        link.offered.discard(rid)

    @staticmethod
    def _settle(link: _Link) -> None:
        if link.pending():
            waiting = link.unacked.keys() | link.offered
            link.inflight = {m: v for m, v in link.inflight.items() if not waiting.isdisjoint(v[0] + v[1])}
        else:
            link.inflight.clear()
            link.retry.done()

    # -- contacts and timers -------------------------------------------------------------------
    def contact(self, peer: int, now: float) -> None:
        """`peer` entered the neighbour set: a fresh budget, and a sync at the next flush or timer."""
        link = self._link(peer)
        link.sync_at = now  # the sync resends what is in flight, so no separate retransmission
        link.retry.refresh(now, pending=False)

    def heard_from(self, peer: int, now: float) -> None:
        """Any message from `peer` renews the retry budget towards it."""
        link = self._link(peer)
        link.retry.refresh(now, pending=link.pending())

    def next_deadline(self) -> float | None:
        best = None  # `min` of the links' syncs and retransmissions that are set (first of equals)
        for link in self.links.values():
            t = link.sync_at
            if t is not None and (best is None or t < best):
                best = t
            t = link.retry.deadline
            if t is not None and (best is None or t < best):
                best = t
        return best

    def on_timer(self, neighbours: Collection[int], now: float) -> list[DsfMessage]:
        """Contact syncs and due retransmissions, one coalesced message per peer."""
        out = []
        for peer in sorted(self.links):
            link = self.links[peer]
            reachable = peer in neighbours
            if link.sync_at is not None and link.sync_at <= now:
                msg = self._sync(peer, now) if reachable else None
                link.sync_at = None
                if msg is not None:
                    out.append(msg)
                    continue
            if link.retry.due(now) and link.retry.fire(now, reachable and link.pending()):
                self.retransmissions += 1
                msg = self._send(peer, list(link.unacked.values()), sorted(link.offered), now)
                if msg is not None:
                    out.append(msg)
        return out

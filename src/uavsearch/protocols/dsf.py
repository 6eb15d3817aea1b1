"""Distributed Selective Flooding (Algorithm 2) as a sans-IO protocol object.

One `DsfNode` per UAV holds the positive-event set E_k, the per-neighbour sent/received histories
and the innovations not yet offered. A session starts (trigger (28): a neighbour and an innovation)
with `flush`, which sends the innovations as hop-1 messages; `receive` merges a message and, while
the hop budget N_r lasts, returns the forwards of the newly received records (hop + 1). Records that
arrive on the last hop stay innovations and are offered at the node's next session. Delivered in
synchronous waves (the lockstep simulator) this is exactly the paper's N_r rounds; delivered as
they arrive (the agent runtime, `uavsearch.agents.agent`) it is a hop-by-hop flood with N_r as the hop
budget.
"""

from __future__ import annotations

from collections.abc import Iterable

from uavsearch.protocols.messages import DsfMessage, Record

RecordId = tuple[int, int]


INNOVATION_RULES = ("offered_once", "own_only", "since_session", "per_neighbour")


class DsfNode:
    """`innovation` (SearchParams.dsf_innovation) says what a session offers: offered_once (the
    default): own new positives and last-hop arrivals, each once; own_only: own new positives only,
    last-hop arrivals are merged and never offered; since_session: (26)'s E_k(t) minus E_k(t_{s-1}),
    own new positives and every record received (any hop) since this node's last session start;
    per_neighbour: to each current neighbour every
    held record neither sent to nor received from it, so a peer met later is offered the past."""

    def __init__(self, uav: int, hop_budget: int, innovation: str = "offered_once") -> None:
        if hop_budget < 1:
            raise ValueError(f"hop_budget (N_r) must be >= 1, got {hop_budget}")
        if innovation not in INNOVATION_RULES:
            raise ValueError(f"innovation {innovation!r}: choose one of {', '.join(INNOVATION_RULES)}")
        self.uav = uav
        self.hop_budget = hop_budget
        self.innovation = innovation
        self.records: dict[RecordId, Record] = {}  # E_k
        self.sent_to: dict[int, set[RecordId]] = {}
        self.received_from: dict[int, set[RecordId]] = {}
        self.innovations: dict[RecordId, Record] = {}  # Delta E_k: held but not yet offered
        self.refused_negative = 0

    # -- local side ----------------------------------------------------------------------------
    def add_local(self, record: Record) -> None:
        """A positive record of this UAV's own detector: enters E_k and the innovations."""
        if record.z != 1:
            raise ValueError("DSF floods positive records only (z = 1)")
        if record.id not in self.records:
            self.records[record.id] = record
            self.innovations[record.id] = record

    def triggered(self, neighbours: Iterable[int]) -> bool:
        """(28): chi_dsf = chi_nbr AND chi_det."""
        if self.innovation == "per_neighbour":
            return any(self._unsent(nb) for nb in neighbours)
        return bool(self.innovations) and any(True for _ in neighbours)

    def _unsent(self, nb: int) -> bool:
        known = self.sent_to.get(nb, set()) | self.received_from.get(nb, set())
        return any(rid not in known for rid in self.records)

    def flush(self, neighbours: Iterable[int]) -> list[DsfMessage]:
        """Start a session: offer every innovation to every neighbour (hop 1)."""
        nbrs = sorted(set(neighbours))
        if self.innovation == "per_neighbour":
            self.innovations.clear()
            return self._send(list(self.records.values()), nbrs, hop=1) if nbrs else []
        if not self.innovations or not nbrs:
            return []
        offer = list(self.innovations.values())
        self.innovations.clear()
        return self._send(offer, nbrs, hop=1)

    # -- network side --------------------------------------------------------------------------
    def receive(self, msg: DsfMessage, neighbours: Iterable[int]) -> tuple[list[Record], list[DsfMessage]]:
        """Merge a DSF message; returns (newly learnt records, forwards to send)."""
        src = msg.src
        hist = self.received_from.setdefault(src, set())
        new: list[Record] = []
        for rec in msg.records:
            if rec.z != 1:  # negative records stay local (section 4): never merged or forwarded
                self.refused_negative += 1
                continue
            hist.add(rec.id)
            if rec.id not in self.records:
                self.records[rec.id] = rec
                new.append(rec)
        if not new:
            return new, []
        if self.innovation == "since_session":
            for rec in new:  # received since the last session start: offered at the next one
                self.innovations[rec.id] = rec
        if msg.hop < self.hop_budget:
            nbrs = sorted(set(neighbours))
            return new, self._send(new, nbrs, hop=msg.hop + 1)
        if self.innovation == "offered_once":
            for rec in new:  # last hop of this session: offer at the next one
                self.innovations[rec.id] = rec
        return new, []

    def _send(self, offer: list[Record], nbrs: list[int], hop: int) -> list[DsfMessage]:
        out = []
        for nb in nbrs:
            sent = self.sent_to.setdefault(nb, set())
            recv = self.received_from.get(nb, set())
            subset = tuple(r for r in offer if r.id not in sent and r.id not in recv)
            if subset:
                sent.update(r.id for r in subset)
                out.append(DsfMessage(src=self.uav, dst=nb, hop=hop, records=subset))
        return out


def coalesce_round(messages: Iterable[DsfMessage]) -> list[DsfMessage]:
    """Merge the DSF messages of one synchronous round that share (src, dst, hop) into one, as
    Algorithm 2 sends one subset S_kl(r) per neighbour and round. Robust messages (with a `mid`,
    already one per neighbour and call) pass unchanged, after the merged ones."""
    merged: dict[tuple[int, int, int], list[Record]] = {}
    order: list[tuple[int, int, int]] = []
    robust: list[DsfMessage] = []
    for m in messages:
        if m.mid is not None:
            robust.append(m)
            continue
        key = (m.src, m.dst, m.hop)
        if key not in merged:
            merged[key] = []
            order.append(key)
        merged[key].extend(m.records)
    out = [DsfMessage(src=s, dst=d, hop=h, records=tuple(merged[(s, d, h)])) for s, d, h in order]
    return out + robust

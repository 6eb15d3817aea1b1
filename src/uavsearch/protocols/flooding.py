"""Distributed Selective Flooding as a brain composes it: the paper's Algorithm 2
(`uavsearch.protocols.dsf.DsfNode`) or the acknowledged flood (`uavsearch.protocols.robust_dsf`),
behind one interface (`uavsearch.protocols.port.Composed`).

Both hold E_k (`records`), take this UAV's positive records (`add_local`), start a session at the
trigger (28) (`flush`), and fuse what they newly learn from a peer into the belief through the
brain's port; a received positive record also marks its cell inspected (section 4).
"""

from __future__ import annotations

from collections.abc import Mapping

from uavsearch.protocols.dsf import DsfNode
from uavsearch.protocols.messages import BrainMessage, DsfAck, DsfMessage, Record, RecordId
from uavsearch.protocols.notices import RecordsFused
from uavsearch.protocols.port import Composed, Port
from uavsearch.protocols.retry import Backoff
from uavsearch.protocols.robust_dsf import ReliableDsfNode


class _Flooding(Composed):
    def __init__(self, port: Port) -> None:
        self.port = port

    @property
    def records(self) -> Mapping[RecordId, Record]:
        """E_k: every positive record this UAV holds (its own and its peers')."""
        raise NotImplementedError

    def add_local(self, rec: Record) -> None:
        raise NotImplementedError

    def flush(self, now: float) -> list[BrainMessage]:
        raise NotImplementedError

    def _learnt(self, peer: int, new: list[Record]) -> None:
        port = self.port
        fused = []
        for rec in new:
            if port.fuse(rec):
                port.stats.fused_remote += 1
                fused.append(rec)
            port.inspected[rec.cell] = True  # a received positive record marks its cell inspected
        if fused:
            port.notify(RecordsFused(peer, tuple(fused)))


class PaperFlooding(_Flooding):
    """Algorithm 2 with the hop budget N_r (`DsfNode`): no acknowledgements, no timers."""

    kinds = (DsfMessage,)

    def __init__(self, port: Port) -> None:
        super().__init__(port)
        self.node = DsfNode(port.uav, port.params.n_r, port.params.dsf_innovation)

    @property
    def records(self) -> Mapping[RecordId, Record]:
        return self.node.records

    def add_local(self, rec: Record) -> None:
        self.node.add_local(rec)

    def flush(self, now: float) -> list[BrainMessage]:
        return list(self.node.flush(self.port.neighbours))

    def handle(self, msg: BrainMessage, now: float) -> list[BrainMessage]:
        assert isinstance(msg, DsfMessage)
        new, forwards = self.node.receive(msg, self.port.neighbours)
        self._learnt(msg.src, new)
        return list(forwards)


class RobustFlooding(_Flooding):
    """The acknowledged, retransmitted flood (`ReliableDsfNode`); see its module for the protocol."""

    kinds = (DsfMessage, DsfAck)

    def __init__(self, port: Port, backoff: Backoff) -> None:
        super().__init__(port)
        self.node = ReliableDsfNode(port.uav, backoff, port.params.d_com)

    @property
    def records(self) -> Mapping[RecordId, Record]:
        return self.node.records

    @property
    def retransmissions(self) -> int:
        return self.node.retransmissions

    def add_local(self, rec: Record) -> None:
        self.node.add_local(rec)

    def flush(self, now: float) -> list[BrainMessage]:
        return list(self.node.flush(self.port.neighbours, now))

    def handle(self, msg: BrainMessage, now: float) -> list[BrainMessage]:
        if isinstance(msg, DsfAck):
            return list(self.node.receive_ack(msg, now))
        assert isinstance(msg, DsfMessage)
        new, replies = self.node.receive(msg, self.port.neighbours, now)
        self._learnt(msg.src, new)
        return list(replies)

    def contact(self, peer: int, entered: bool, now: float) -> None:
        if entered:
            self.node.contact(peer, now)
        else:
            self.node.heard_from(peer, now)

    def next_deadline(self) -> float | None:
        return self.node.next_deadline()

    def on_timer(self, now: float) -> list[BrainMessage]:
        return list(self.node.on_timer(self.port.reachable, now))

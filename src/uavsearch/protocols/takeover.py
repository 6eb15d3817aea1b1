"""The succession of a UAV gone for good, and of a UAV that comes back, as a brain composes it
(robust protocol, methods with responsibility regions): `TakeoverProtocol` drives the state machine
of `uavsearch.protocols.succession` (its docstring has the protocol and its safety argument) with
the brain's regions and, where the method negotiates regions, its hand-off.

The brain talks to it through `gate` (every message goes here first: the succession kinds are
handled, and messages from a UAV declared dead are refused), `declare_dead`, `peer_back` and
`suspend` (the host's judgements), and the composed interface (timers, journal).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

import numpy as np

from uavsearch.protocols.messages import BrainMessage, DsfAck, DsfMessage, EstateShare, Resync, ResyncReply
from uavsearch.protocols.negotiation import RobustNegotiation
from uavsearch.protocols.notices import RegionChanged, Resumed
from uavsearch.protocols.port import Composed, Port
from uavsearch.protocols.region import Input, Regions
from uavsearch.protocols.retry import Backoff
from uavsearch.protocols.succession import Effect, Phase, Round, Succession, key_of, unresolved

SUCCESSION_KINDS = (EstateShare, Resync, ResyncReply)


def view_problem(msg: EstateShare | ResyncReply, grid: tuple[int, int], team_size: int) -> str | None:
    """Why an estate share or a resync reply cannot be taken at all (its mask or its view does not
    fit the mission)."""
    if isinstance(msg, EstateShare):
        m, n = grid
        if len(msg.held) != (m * n + 7) // 8 or len(msg.lives) != team_size:
            return "bad_estate_share"
        offers_fit = all(
            peer < team_size and all(i < m and j < n for i, j in cells) for peer, _, cells in msg.offers
        )
        if not offers_fit or any(owner >= team_size for owner, _ in msg.accepted):
            return "bad_estate_share"
    elif msg.lives and len(msg.lives) != team_size:
        return "bad_resync_reply"
    if any(u >= team_size for u, _ in msg.dead):
        return "bad_estate_share" if isinstance(msg, EstateShare) else "bad_resync_reply"
    return None


class TakeoverProtocol(Composed):
    """One UAV's part in takeover rounds and its own resynchronisation (see the module docstring)."""

    def __init__(
        self, port: Port, regions: Regions, negotiation: RobustNegotiation | None, backoff: Backoff
    ) -> None:
        self.port = port
        self.regions = regions
        self.negotiation = negotiation
        self.backoff = backoff
        self.machine = Succession(port.uav, port.team_size, regions.ledger, backoff)
        self._retransmissions = 0

    # -- what the brain and its host read -----------------------------------------------------------
    @property
    def suspended(self) -> bool:
        return self.machine.suspended

    @property
    def locked(self) -> bool:
        return self.machine.locked

    @property
    def gone(self) -> frozenset[int]:
        return frozenset(self.machine.gone)

    @property
    def dead(self) -> dict[int, int]:
        return self.machine.dead

    @property
    def lives(self) -> tuple[int, ...]:
        return self.machine.lives

    def rebind(self) -> None:
        """The regions got a new ledger (a restart): the machine starts afresh on it."""
        self.machine = Succession(self.port.uav, self.port.team_size, self.regions.ledger, self.backoff)

    # -- messages ----------------------------------------------------------------------------------
    def gate(self, msg: BrainMessage) -> list[BrainMessage] | None:
        """The succession kinds, and messages from a UAV declared dead; None for the rest."""
        if isinstance(msg, EstateShare):
            return self._on_estate(msg)
        if isinstance(msg, Resync):
            return self._on_resync(msg)
        if isinstance(msg, ResyncReply):
            return self._on_resync_reply(msg)
        if msg.src in self.machine.dead and not isinstance(msg, (DsfMessage, DsfAck)):
            self.port.reject("declared_dead", msg)  # its region is void; records are still facts
            return [self.machine.dead_notice(msg.src)]
        return None

    def _on_estate(self, msg: EstateShare) -> list[BrainMessage]:
        succ = self.machine
        key = key_of(msg)
        own = unresolved(key).get(succ.uav)
        if own is not None:  # a peer holds this UAV dead (in an earlier life too: `_told_dead`)
            return self._told_dead(own)
        rnd = succ.round if succ.round is not None and succ.round.key == key else succ.past.get(key)
        if rnd is None:
            return self._estate_of_another_view(msg)
        out: list[BrainMessage] = []
        self._take_share(rnd, msg, out)
        return out

    def _estate_of_another_view(self, msg: EstateShare) -> list[BrainMessage]:
        """A share of a round this UAV has not begun: merge the views, begin the round of ours, and
        answer with our share (of that round, or of ours when its view is behind)."""
        succ = self.machine
        key = key_of(msg)
        succ.join(msg)
        out = self._begin_round()
        rnd = succ.round if succ.round is not None and succ.round.key == key else None
        if rnd is not None:
            self._take_share(rnd, msg, out)
            return out
        mine = succ.round if succ.round is not None else succ.past.get(succ.view())
        if mine is not None and not _shares_to(out, msg.src):
            out.append(succ.share_for(mine, msg.src))
        return out

    def _take_share(self, rnd: Round, msg: EstateShare, out: list[BrainMessage]) -> None:
        if msg.src in rnd.survivors:
            rnd.shares.setdefault(msg.src, msg)  # a snapshot never changes: the first copy is it
        if self.port.uav not in msg.have and not _shares_to(out, msg.src):
            out.append(self.machine.share_for(rnd, msg.src))
        if rnd is self.machine.round and not rnd.missing():
            self._complete_round(rnd)

    def _on_resync(self, msg: Resync) -> list[BrainMessage]:
        """A returning UAV asks (survivor side); every change of the view starts its round."""
        succ = self.machine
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
        """A peer's answer, or its unasked news that this UAV was declared dead (returning side).
        Its view is merged first: a UAV that resumes must know whom the peers that let it hold
        dead, or re-admitted (swarm seed 11: a UAV re-admitted by a peer it still held dead took
        that peer's cells in a round of one)."""
        out: list[BrainMessage] = []
        merged = self.machine.join(msg)
        if msg.status != "alive":
            out.extend(self._told_dead(msg.life))
        if self.machine.on_reply(msg):
            out.extend(self._advance())
        if merged:
            out.extend(self._begin_round())  # every change of the view starts its round
        return out

    # -- the survivor side --------------------------------------------------------------------------
    def _begin_round(self) -> list[BrainMessage]:
        """The view changed: close the rounds that await the dead, then lock, snapshot and send the
        share of the round of the new view; nothing if that round exists already."""
        succ = self.machine
        out: list[BrainMessage] = []
        for peer in sorted(succ.gone):
            if succ.suspended and peer in succ.asked and succ.phase in (Phase.ASK, Phase.RENEW):
                # it cannot hear every peer any more, so it cannot prove it was not declared dead:
                # it declares itself dead (the team takes its cells) and rejoins empty
                out.extend(self._told_dead(succ.life))
            succ.drop_peer(peer)
        if self.negotiation is not None:
            for peer in sorted(succ.dead):
                self.negotiation.abandon(peer)
        out.extend(self._advance())  # the peer it still waited for may be gone
        if succ.voided:  # dead in every view but its own: no survivor needs its share until it rejoins
            succ.abandon()
            return out
        offers, accepted = self.negotiation.snapshot_offers() if self.negotiation is not None else ((), ())
        rnd = succ.snapshot(self.port.position, self.port.now, offers, accepted)
        if rnd is None:
            return out
        out.extend(succ.broadcast(rnd))
        if not rnd.missing():
            self._complete_round(rnd)
        return out

    def _complete_round(self, rnd: Round) -> None:
        """Every share is in: adopt this UAV's part of the estate."""
        port, ledger = self.port, self.regions.ledger
        tk = self.machine.complete(rnd, port.params.grid_size)
        assigned = tk.assignment >= 0
        if self.negotiation is not None:  # offers that held nothing end: the round gives their cells
            ii, jj = np.nonzero(assigned)
            self.negotiation.settle(tk.spent, zip(ii.tolist(), jj.tolist(), strict=True))
        self.regions.owner[assigned] = tk.assignment[assigned]
        port.stats.takeovers += 1
        cells = tk.cells
        if cells and self.machine.voided:  # declared dead itself: it owns nothing of that life
            port.reject("takeover_while_voided", None)
            cells = ()
        elif cells:
            ledger.apply(cells, Input.TAKE)
            for c in cells:
                ledger.epoch[c] = tk.epoch
            port.stats.cells_taken_over += len(cells)
            port.stats.region_changes += 1
        dead = tuple(sorted(unresolved(tk.key).items()))
        if cells or dead:
            port.notify(RegionChanged("takeover", dead[0][0] if dead else -1, 0, None, cells, dead))

    # -- the returning side ---------------------------------------------------------------------------
    def _told_dead(self, life: int) -> list[BrainMessage]:
        """A peer holds this UAV dead in `life` (or it cannot prove otherwise): suspend (if not yet)
        and give the region up; with nobody left to ask, it rejoins at once.

        A death in an earlier life than this UAV's, one it was re-admitted from, is its death now:
        the peer never heard of the re-admission (it was down then, or it judged this UAV gone from
        an out-of-date life, swarm seed 21981), so every round of its view counts this UAV's cells
        as the estate, and the cells it holds now are taken there. It voids, and asks about its
        current life (the peer joins that death, `Succession.answer_resync`). A notice that was only
        late costs a void and a rejoin, never a cell owned twice. (Dropping such notices from the
        peers that had re-admitted it was unsafe: such a peer may since have learnt of an earlier
        death nobody resolved, and then both owned its cells for good; an independent review.)"""
        succ = self.machine
        if life < succ.life:
            self.port.stats.stale_death_notices += 1
            life = succ.life
        if succ.told_dead(life, self.port.now) is None:
            return []
        self._void(life)
        succ.abandon()
        # every peer it could ask may be gone (judged so before the notice came): nobody's answer is
        # then awaited, and it rejoins now instead of waiting for ever (found by the same review)
        return list(succ.questions()) + self._advance()

    def _void(self, life: int) -> None:
        cells = self.negotiation.void() if self.negotiation is not None else self.regions.void()
        stats = self.port.stats
        stats.cells_voided += len(cells)
        if cells:
            stats.region_changes += 1
        uav = self.port.uav
        self.port.notify(RegionChanged("void", uav, 0, None, cells, ((uav, life),)))

    def _advance(self) -> list[BrainMessage]:
        out: list[BrainMessage] = []
        while self.machine.suspended:
            effect = self.machine.advance()
            if effect is None:
                break
            if effect in (Effect.RESUME, Effect.RESUME_EMPTY):
                self.port.notify(Resumed(self.machine.life, effect is Effect.RESUME_EMPTY))
                out.extend(self._begin_round())  # its new life is a new view
                break
            out.extend(self.machine.questions())
        return out

    # -- the host's judgements ----------------------------------------------------------------------
    def declare_dead(self, peer: int) -> list[BrainMessage]:
        """The host judged `peer` gone for good: a takeover round starts (nothing if it knew)."""
        return self._begin_round() if self.machine.judge_gone(peer) else []

    def heard_dead(self, peer: int) -> list[BrainMessage]:
        """The host heard `peer` (a pose beacon), which this UAV holds dead: tell it so (the dead
        notice its own messages would get, `gate`). A UAV declared dead while it lived, by a peer
        that lost sight of it (a freeze of that peer past its lease, a partition of the liveliness
        plane), acts on its old region until it hears it; the survivors that hold it dead exchange
        shares only among themselves, so without this nobody that still hears it may tell it
        (a Zenoh mission, agent 1 frozen 15 s: it declared agent 0 dead on waking, the others took
        agent 0's cells, and agent 0 searched on with 394 cells owned twice). The host asks at most
        once per retry window per peer (`Brain.heard`)."""
        if peer not in self.machine.dead or self.machine.voided:
            return []
        return [self.machine.dead_notice(peer)]

    def peer_back(self, peer: int, now: float) -> list[BrainMessage]:
        q = self.machine.peer_back(peer, now)
        return [] if q is None else [q]

    def suspend(self, peers: Collection[int], now: float) -> list[BrainMessage]:
        """The host suspects this UAV was declared dead: ask `peers` what changed."""
        succ = self.machine
        out: list[BrainMessage] = list(succ.suspect(set(peers), now))
        if succ.gone and succ.phase in (
            Phase.ASK,
            Phase.RENEW,
        ):  # it cannot ask everyone: it cannot prove it lived
            out.extend(self._told_dead(succ.life))
        return out + self._advance()  # nobody to ask: it resumes at once

    # -- the composed interface ---------------------------------------------------------------------
    def contact(self, peer: int, entered: bool, now: float) -> None:
        rnd = self.machine.round
        if rnd is not None and rnd.retry is not None and peer in rnd.missing():
            rnd.retry.refresh(now, pending=True)

    def next_deadline(self) -> float | None:
        succ = self.machine
        times = []
        if succ.round is not None and succ.round.retry is not None and succ.round.retry.deadline is not None:
            times.append(succ.round.retry.deadline)
        if succ.suspended and succ.resync_retry is not None and succ.resync_retry.deadline is not None:
            times.append(succ.resync_retry.deadline)
        return min(times, default=None)

    def on_timer(self, now: float) -> list[BrainMessage]:
        """Shares to the survivors still missing, questions asked again."""
        succ = self.machine
        out: list[BrainMessage] = []
        rnd = succ.round
        if rnd is not None and rnd.retry is not None and rnd.retry.due(now):
            if rnd.retry.fire(now, True):
                out.extend(succ.share_for(rnd, p) for p in rnd.missing())
        rt = succ.resync_retry
        if succ.suspended and rt is not None and rt.due(now):
            if rt.tries_left <= 1:  # a returning UAV never stops asking (at rto_max at most)
                rt.tries_left = rt.backoff.budget
            if rt.fire(now, True):
                out.extend(succ.questions())
        self._retransmissions += len(out)
        return out

    @property
    def retransmissions(self) -> int:
        return self._retransmissions

    def take_dirty(self) -> bool:
        dirty, self.machine.dirty = self.machine.dirty, False
        return dirty

    def state(self) -> dict[str, Any]:
        return self.machine.state()

    def load(self, state: Mapping[str, Any], now: float) -> None:
        self.rebind()
        self.machine.load(state)


def _shares_to(out: list[BrainMessage], peer: int) -> bool:
    return any(isinstance(m, EstateShare) and m.dst == peer for m in out)

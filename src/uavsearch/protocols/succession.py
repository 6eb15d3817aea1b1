"""Robust protocol: the cells of a UAV that is gone for good, and a UAV that comes back.

The host (the agent) decides *when* a peer is gone for good (its liveliness token vanished and
neither the token nor a message came back within `takeover_after_s`) and calls `Brain.declare_dead`;
it calls `Brain.peer_back` when such a peer's token reappears; and it decides when this UAV itself
may have been declared dead (it was restarted from its journal, or its clock jumped: it was frozen,
perhaps past its session lease) and calls `Brain.suspend`. This module is the protocol's state
machine, sans-IO like the rest of the core; `uavsearch.protocols.takeover` composes it into a brain.
Its state is journalled (`Succession.state`) at every change, before the messages of that step
leave, so a restarted UAV carries on in the same lives and round: every journalled field holds an
immutable value and is only ever assigned, and assigning one marks the state dirty
(`Succession.__setattr__`), so no change can escape the journal.

Lives and views. Each UAV has a life, the number of times its life ended before (0 at the start).
A UAV's view is every UAV's life, every death (uav, life) it has heard of, and the deaths resolved
by a re-admission; a UAV is dead in a view while one of its deaths there is unresolved. Views only
grow (lives rise, deaths and re-admissions are never forgotten) and merge on contact (`join`), so
they converge. A dead UAV is re-admitted only after it gave that life's region up, and comes back
in life + 1; a UAV that renews a life nobody held dead also moves to life + 1, and a renewal fails
at any peer that holds that life dead (so a takeover, once begun anywhere, is never undone).

Takeover round (survivor side). Every change of the view starts the round of the new view (its
key; a key gets one snapshot, ever); its survivors are the UAVs the view does not hold dead:
1. *lock*: take a snapshot of the cells this UAV holds (MINE), of its offers awaiting an ack
   (their cells OFFERED: to whom, under which tid) and of every offer it ever accepted, and refuse
   to adopt any other cell (offers are rejected, `succession_lock`) until the round ends;
2. send the snapshot (`EstateShare`: view, held mask, position, highest epoch known) to every
   survivor, again every `rto` to those whose share is missing, and answer a share that lacks ours
   with ours; a share of another view is merged into ours, and ours is sent back;
3. with every survivor's share: a cell is held if a survivor has it MINE, or OFFERED to a survivor
   whose share does not list that offer as accepted (a locked receiver refuses it, so the offerer
   will reclaim it); the estate is every other cell (the dead's cells, cells offered to the dead,
   cells a survivor accepted and passed on to the dead, and any cell left without an owner before:
   a round also sweeps orphans). Each estate cell goes to the survivor nearest to it (positions of
   the shares; ties to the lower index), which adopts its part with an epoch above every epoch any
   survivor knows; a survivor lets go (-settle->) of its offers that held nothing in the round
   and of any estate cell it still has OFFERED, before it takes its part; unlock.
   A locked UAV yields nothing either (requests are refused, `succession_lock`): a cell it gave
   away after its snapshot could reach a UAV that dies before the round ends, unseen by the round.
   An offer to a UAV declared dead is let go at once (`Handoff.abandon`), never reclaimed.
A round superseded by a new view is abandoned (never completed later). A round has no time-out:
re-locking with a new snapshot under the same key after unlocking would be unsafe (a peer may
complete with the old one), so a survivor stays locked until every share is in or the view
changes (a survivor that never answers is, in the end, declared dead itself).

Safety (no cell with two acting owners). Every survivor locks before it sends its share, and
completes only with every share, so just before the first completion all survivors are locked at
once; a locked UAV cannot gain a cell, so at that instant no survivor holds a cell that is not in
some snapshot (a cell moving between two survivors is OFFERED at the giver, and either its
receiver had accepted it before it locked, and then adopted it - the cell is in its snapshot, or
it passed it on along offers the same rule follows - or it had not, and then it refuses it while
locked and the giver reclaims it: the giver's offer counts as held). Estate cells were held by no
survivor at that instant and can be gained afterwards only by their one assignee: every survivor
computes the same estate and the same assignment from the same shares, and an offerer cannot
reclaim an estate cell (it settles the offer instead; an offer to a UAV declared dead is let go,
never reclaimed, since that UAV may have accepted it and passed the cell on; and since a locked
UAV gives nothing away, its snapshot stays exact until it completes). The dead UAV's own claim
on them ends with its life: when it comes back it must void its region before it owns anything
again, and a UAV that knows it is dead takes no part in rounds and adopts nothing until it is
re-admitted. A cell whose takeover never completes stays unowned: never doubly owned.

Resync (returning side). A suspended UAV senses nothing, plans nothing and yields nothing. While it
asks or renews (ask, renew) it still completes the takeover rounds it takes part in and adopts its
part of their estates: it holds its region of this life until told otherwise. Once it knows it is
dead (wait_done, rejoin: voided) it adopts nothing. It asks every peer not judged gone (`Resync`),
in the phases of `Phase`, moved only by
`TRANSITIONS` ((phase, signal) -> (effect, next phase); a pair that is not there is refused on
purpose, `REFUSED`):
- ask: all "alive": renew (below). Any "dead"/"done" (it was declared dead in life L): it voids its
  region at once (every cell NOT_MINE) and goes to wait_done;
- renew: it asks with `renew=L`; each peer that does not hold it dead moves it to life L + 1 (a
  takeover of life L still in flight is refused there from now on) and answers "alive"; all "alive":
  it resumes in life L + 1 with its region. A peer that learnt of its death meanwhile answers
  "dead": void, wait_done;
- wait_done: it asks naming L (a peer that had not heard of the death joins the takeover) until
  every peer answers "done" (every round about life L is complete there, so no snapshot can still
  miss a cell it might gain once re-admitted);
- rejoin: it asks with `voided=L`; each peer re-admits it in life L + 1 and answers "alive"; it
  resumes with an empty region that it refills by ordinary requests.
A suspended UAV that judges a peer gone before it has been renewed cannot prove that nobody holds
it dead, so it declares itself dead (voids) and goes to wait_done. A UAV that receives "dead"
unasked (it was cut off without noticing) suspends and voids at once; until that message arrives it
may still search its old region: the window a partition of the liveliness plane itself leaves open
(two halves that each judge the other gone own the same cells until they hear from each other).

Judged gone, then re-admitted. The host judges a peer gone once (`judge_gone`); its question sent
just before it died may arrive later and re-admit or renew it, here or at a peer whose view is then
merged. A peer the view no longer holds dead leaves `gone` (its question counted as its word), so
the host judges it again and declares it dead in its new life: the takeover timeout after the
question where it arrived, at the host's next look where the view was merged. Kept in `gone`, it
would never be judged again yet be a survivor of every later round, whose share never comes: no
round would complete again (swarm seed 12592: UAV 1 asked to rejoin just before it was killed, the
survivors re-admitted it when the question came, and the takeover of UAV 3, killed later, waited
for UAV 1 for ever, 556 cells without an owner). One that lives after all keeps being heard and is
not judged again (unless the host cannot hear it: then it voids and rejoins until it can).

Out-of-date lives. A peer that was down while a UAV was re-admitted may later judge it gone in the
life it last knew, an earlier one than the UAV's (swarm seed 21981). It holds the UAV dead all the
same: the UAV is no survivor in any round of its view, so its cells now are that round's estate.
So a UAV told it died in an earlier life takes it as its death now (it voids and asks about its own
life; a notice that was only late costs a void and a rejoin, never a cell owned twice). A peer
that holds a UAV dead in an earlier life than the one it asks about joins that later death: its
"done" then names the life the UAV waits about, and the re-admission resolves both.
"""

from __future__ import annotations

import enum
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal

import numpy as np

from uavsearch.protocols.handoff import Offered
from uavsearch.protocols.messages import EstateShare, Resync, ResyncReply
from uavsearch.protocols.region import CellLedger, Ownership, ProtocolError, pack_mask, unpack_mask
from uavsearch.protocols.retry import Backoff, Retry

# a round's key: every UAV's life, the (uav, life) pairs ever declared dead and those re-admitted
Key = tuple[tuple[int, ...], frozenset[tuple[int, int]], frozenset[tuple[int, int]]]


def key_of(share: EstateShare) -> Key:
    return (tuple(share.lives), frozenset(share.dead), frozenset(share.readmitted))


def unresolved(key: Key) -> dict[int, int]:
    """The UAVs a view holds dead: uav -> the life it died in and has not given up yet."""
    out: dict[int, int] = {}
    for u, life in sorted(key[1] - key[2]):
        out[u] = max(out.get(u, life), life)
    return out


class Phase(enum.Enum):
    """Where a UAV stands on the returning side (the journal's "phase"; RUNNING is not suspended)."""

    RUNNING = None  # searching: not suspended
    ASK = "ask"  # asked every peer whether it was declared dead
    RENEW = "renew"  # every peer said alive: renewing its life (life + 1)
    WAIT_DONE = "wait_done"  # declared dead in `known_dead`: region voided, waiting for the takeovers
    REJOIN = "rejoin"  # every takeover of that life is done: asking to be re-admitted

    @property
    def voided(self) -> bool:
        """Whether the UAV gave its region up (it was declared dead in `known_dead`)."""
        return self in (Phase.WAIT_DONE, Phase.REJOIN)


class Signal(enum.Enum):
    """What moves the returning side (the columns of `TRANSITIONS`)."""

    SUSPECT = "suspect"  # the host suspects this UAV was declared dead (restart, freeze): ask
    ANSWERED = "answered"  # every asked peer answered what the phase waits for
    TOLD_DEAD = "told_dead"  # a peer holds it dead in a life it had not known of (or it cannot prove
    # otherwise: it judged a peer gone before it was renewed)


class Effect(enum.Enum):
    """What the brain does on a transition."""

    ASK = "ask"  # send the phase's questions to the peers not yet satisfied
    VOID = "void"  # give the region up (every cell NOT_MINE), leave any round, then ask
    RESUME = "resume"  # search again in a renewed life, with its region
    RESUME_EMPTY = "resume_empty"  # search again re-admitted, with an empty region


_SUSPENDED = (Phase.ASK, Phase.RENEW, Phase.WAIT_DONE, Phase.REJOIN)

# (phase, signal) -> (effect, next phase), the h11/h2 way; `REFUSED` pairs raise ProtocolError.
TRANSITIONS: dict[tuple[Phase, Signal], tuple[Effect, Phase]] = {
    (Phase.RUNNING, Signal.SUSPECT): (Effect.ASK, Phase.ASK),
    **{(ph, Signal.SUSPECT): (Effect.ASK, ph) for ph in _SUSPENDED},  # asked again, same phase
    (Phase.ASK, Signal.ANSWERED): (Effect.ASK, Phase.RENEW),
    (Phase.RENEW, Signal.ANSWERED): (Effect.RESUME, Phase.RUNNING),
    (Phase.WAIT_DONE, Signal.ANSWERED): (Effect.ASK, Phase.REJOIN),
    (Phase.REJOIN, Signal.ANSWERED): (Effect.RESUME_EMPTY, Phase.RUNNING),
    **{(ph, Signal.TOLD_DEAD): (Effect.VOID, Phase.WAIT_DONE) for ph in (Phase.RUNNING, *_SUSPENDED)},
}
REFUSED: dict[tuple[Phase, Signal], str] = {
    (Phase.RUNNING, Signal.ANSWERED): "a UAV that is not suspended waits for no answers",
}


def transition(phase: Phase, signal: Signal) -> tuple[Effect, Phase]:
    """One row of `TRANSITIONS`, or ProtocolError for a pair refused on purpose."""
    row = TRANSITIONS.get((phase, signal))
    if row is None:
        why = REFUSED.get((phase, signal), "no such transition")
        raise ProtocolError(f"succession: {signal.value!r} in phase {phase.name.lower()!r}: {why}")
    return row


def spent_offers(rnd: Round, uav: int) -> tuple[int, ...]:
    """The tids of `uav`'s snapshot offers that hold nothing in the round: their receiver is not a
    survivor, or its share lists the offer as accepted. The offerer lets them go when the round
    completes (their cells are the receiver's, whoever it passed them to, or the estate's)."""
    accepted = {k: set(sh.accepted) for k, sh in rnd.shares.items()}
    return tuple(
        tid
        for peer, tid, _ in rnd.shares[uav].offers
        if peer not in rnd.survivors or (uav, tid) in accepted.get(peer, ())
    )


def held_cells(rnd: Round, shape: tuple[int, int]) -> np.ndarray:
    """The cells some survivor held when it locked: MINE there, or OFFERED to a survivor that had
    not accepted the offer (it refuses it while locked, so the offerer reclaims it). An offer to a
    UAV declared dead, or one its receiver accepted, holds nothing: the receiver, or whoever it
    passed the cell to, says where the cell is (swarm seed 2216: a cell accepted, passed on to a
    UAV that then died, and still OFFERED at its first owner, was counted as held and orphaned)."""
    held = np.zeros(shape, dtype=bool)
    for sh in rnd.shares.values():
        held |= unpack_mask(sh.held, shape)
    accepted = {k: set(sh.accepted) for k, sh in rnd.shares.items()}
    for giver, sh in rnd.shares.items():
        for peer, tid, cells in sh.offers:
            if peer in rnd.survivors and (giver, tid) not in accepted.get(peer, ()) and cells:
                ii, jj = zip(*cells, strict=True)
                held[list(ii), list(jj)] = True
    return held


def assign_estate(estate: np.ndarray, positions: dict[int, tuple[float, float]]) -> np.ndarray:
    """Each estate cell's new owner: the survivor nearest to it (ties to the lower index); -1 off
    the estate. The same inputs give the same result at every survivor."""
    owners = np.full(estate.shape, -1, dtype=np.int64)
    if not positions or not estate.any():
        return owners
    ii, jj = np.nonzero(estate)
    ids = sorted(positions)
    d2 = np.stack(
        [(ii - positions[k][0]) ** 2 + (jj - positions[k][1]) ** 2 for k in ids]
    )  # argmin keeps the first (lowest index) of equal distances
    owners[ii, jj] = np.asarray(ids)[np.argmin(d2, axis=0)]
    return owners


@dataclass
class Round:
    """One takeover round at one survivor."""

    key: Key
    survivors: frozenset[int]
    mine: EstateShare  # this UAV's share (dst is a placeholder: copies are addressed per peer)
    shares: dict[int, EstateShare] = field(default_factory=dict)
    started: float = 0.0
    retry: Retry | None = None

    def missing(self) -> list[int]:
        return sorted(self.survivors - set(self.shares))


@dataclass(frozen=True)
class Takeover:
    """A completed round: the cells this UAV adopted and the epoch they got."""

    key: Key
    cells: tuple[tuple[int, int], ...]
    epoch: int
    assignment: np.ndarray  # the whole estate's new owners (-1 elsewhere)
    spent: tuple[int, ...] = ()  # this UAV's offers that held nothing in the round (`spent_offers`)


class Succession:
    """One UAV's succession state, both roles (see the module docstring)."""

    # assigning one of these marks the state dirty; each holds an immutable value
    JOURNALLED = frozenset(
        {"lives", "deaths", "readmitted", "round", "past", "completed", "phase", "known_dead"}
    )

    def __init__(self, uav: int, team_size: int, ledger: CellLedger, backoff: Backoff) -> None:
        self.dirty = False  # changed since the host last journalled `state()`
        self.uav = uav
        self.team_size = team_size
        self.ledger = ledger
        self.backoff = backoff
        self.lives: tuple[int, ...] = (0,) * team_size  # every UAV's current life as known here
        self.deaths: frozenset[tuple[int, int]] = frozenset()  # (uav, life) ever declared dead
        self.readmitted: frozenset[tuple[int, int]] = frozenset()  # deaths whose UAV gave that life up
        self.round: Round | None = None  # in progress: adoption locked
        self.past: Mapping[Key, Round] = MappingProxyType({})  # completed or abandoned rounds
        self.completed: frozenset[Key] = frozenset()
        self.phase = Phase.RUNNING
        self.known_dead: int | None = None  # the life this UAV learnt it was declared dead in
        # not journalled: who the host judged gone (until it speaks), and the resync's answers
        self.gone: set[int] = set()
        self.asked: set[int] = set()  # peers whose answer is awaited
        self.replies: dict[int, ResyncReply] = {}
        self.resync_retry: Retry | None = None
        self.dirty = False

    def __setattr__(self, name: str, value: Any) -> None:
        if name in Succession.JOURNALLED:
            object.__setattr__(self, "dirty", True)
        object.__setattr__(self, name, value)

    @property
    def suspended(self) -> bool:
        return self.phase is not Phase.RUNNING

    @property
    def voided(self) -> bool:
        """Declared dead in `known_dead`: its region is given up until it is re-admitted."""
        return self.phase.voided

    @property
    def locked(self) -> bool:
        return self.round is not None

    @property
    def dead(self) -> dict[int, int]:
        """Who this UAV holds dead now: uav -> the life it died in and has not given up."""
        return unresolved(self.view())

    def add_death(self, uav: int, life: int) -> None:
        if (uav, life) not in self.deaths:
            self.deaths = self.deaths | {(uav, life)}

    def _set_life(self, uav: int, life: int) -> None:
        if self.lives[uav] != life:
            self.lives = (*self.lives[:uav], life, *self.lives[uav + 1 :])

    def _retire(self, rnd: Round) -> None:
        self.past = MappingProxyType({**self.past, rnd.key: rnd})

    # -- what a crash journal keeps ----------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """What a restarted UAV needs to carry on safely: lives, who is dead, the round it is locked
        in with the snapshot it sent (a new snapshot under a key it already answered could contradict
        the one its peers hold), and the rounds it finished (with its share, to answer late peers)."""

        def share(r: Round) -> list[Any]:
            m = r.mine
            return [
                list(m.lives),
                [list(p) for p in m.dead],
                [list(p) for p in m.readmitted],
                m.held.hex(),
                list(m.position),
                m.epoch_hi,
                r.started,
                [[p, t, [list(c) for c in cells]] for p, t, cells in m.offers],
                [list(p) for p in m.accepted],
            ]

        return {
            "lives": list(self.lives),
            "deaths": sorted(list(p) for p in self.deaths),
            "readmitted": sorted(list(p) for p in self.readmitted),
            "round": None if self.round is None else share(self.round),
            "past": [share(r) for r in self.past.values()],
            "completed": [share(self.past[k]) for k in self.completed if k in self.past],
            "resync": {"suspended": self.suspended, "phase": self.phase.value, "known_dead": self.known_dead,
                       "voided": self.voided},
        }  # fmt: skip

    def load(self, state: Mapping[str, Any]) -> None:
        """Carry on from `state()` of an earlier incarnation (the round stays locked with its snapshot)."""
        self.lives = tuple(int(x) for x in state["lives"])
        self.deaths = frozenset((int(u), int(life)) for u, life in state["deaths"])
        self.readmitted = frozenset((int(u), int(life)) for u, life in state["readmitted"])
        self.round = None if state["round"] is None else self._round_of(state["round"])
        done = [self._round_of(v) for v in state["completed"]]
        past = {r.key: r for r in map(self._round_of, state["past"])}
        past.update((r.key, r) for r in done)
        self.past = MappingProxyType(past)
        self.completed = frozenset(r.key for r in done)
        rs = state.get("resync") or {}
        if rs.get("suspended"):  # it was asking when it died: it goes on from that phase
            self.phase = Phase(rs.get("phase") or "ask")
            self.known_dead = rs.get("known_dead") if self.phase.voided else None
            self.asked = set(range(self.team_size)) - {self.uav}

    def _round_of(self, v: list[Any]) -> Round:
        mine = EstateShare(
            src=self.uav,
            dst=self.uav,
            lives=tuple(int(x) for x in v[0]),
            dead=tuple(sorted((int(u), int(life)) for u, life in v[1])),
            readmitted=tuple(sorted((int(u), int(life)) for u, life in v[2])),
            held=bytes.fromhex(v[3]),
            position=(float(v[4][0]), float(v[4][1])),
            epoch_hi=int(v[5]),
            offers=tuple(
                (int(p), int(t), tuple((int(c[0]), int(c[1])) for c in cells)) for p, t, cells in v[7]
            )
            if len(v) > 7
            else (),
            accepted=tuple((int(o), int(t)) for o, t in v[8]) if len(v) > 8 else (),
        )
        key = key_of(mine)
        survivors = frozenset(range(self.team_size)) - set(unresolved(key))
        rnd = Round(key, survivors, mine, {self.uav: mine}, started=float(v[6]), retry=Retry(self.backoff))
        assert rnd.retry is not None
        rnd.retry.refresh(float(v[6]), pending=True)
        return rnd

    # -- survivor side ---------------------------------------------------------------------------
    def view(self) -> Key:
        """This UAV's view: the key of the round it must be in."""
        return (self.lives, self.deaths, self.readmitted)

    def judge_gone(self, peer: int) -> bool:
        """The host judged `peer` gone for good: True if that is news (a death enters the view)."""
        if peer == self.uav or not 0 <= peer < self.team_size or peer in self.gone:
            return False
        self.gone.add(peer)
        if peer not in self.dead:
            self.add_death(peer, self.lives[peer])
        return True

    def snapshot(
        self,
        position: tuple[float, float],
        now: float,
        offers: tuple[Offered, ...] = (),
        accepted: tuple[tuple[int, int], ...] = (),
    ) -> Round | None:
        """Lock and start the round of the current view with what this UAV holds now (its MINE
        cells; its offers awaiting an ack and the offers it accepted, from its hand-off); None when
        that round exists already (a key is never given a second snapshot)."""
        key = self.view()
        if (self.round is not None and self.round.key == key) or key in self.past:
            return None
        held = self.ledger.state_array() == Ownership.MINE
        mine = EstateShare(
            src=self.uav,
            dst=self.uav,
            lives=key[0],
            dead=tuple(sorted(key[1])),
            readmitted=tuple(sorted(key[2])),
            held=pack_mask(held),
            position=position,
            epoch_hi=int(self.ledger.epoch.max(initial=0)),
            offers=offers,
            accepted=accepted,
        )
        survivors = frozenset(range(self.team_size)) - set(unresolved(key))
        rnd = Round(key, survivors, mine, {self.uav: mine}, started=now, retry=Retry(self.backoff))
        assert rnd.retry is not None
        rnd.retry.arm(now)
        if self.round is not None:
            self._retire(self.round)  # superseded: abandoned, never completed
        self.round = rnd
        return rnd

    def abandon(self) -> None:
        """Leave the round in progress without completing it (this UAV is dead in its peers' views:
        it holds nothing, and gains nothing, until it is re-admitted)."""
        if self.round is not None:
            self._retire(self.round)
            self.round = None

    def share_for(self, rnd: Round, peer: int) -> EstateShare:
        return rnd.mine.model_copy(update={"dst": peer, "have": tuple(sorted(rnd.shares))})

    def broadcast(self, rnd: Round) -> list[EstateShare]:
        return [self.share_for(rnd, p) for p in sorted(rnd.survivors - {self.uav})]

    def join(self, share: EstateShare | ResyncReply) -> bool:
        """Merge a peer's view (its share's or its resync reply's) into this one (lives: the higher;
        deaths and re-admissions: the union; a death is never forgotten, only resolved by the dead
        UAV giving that life up); True if this view changed. Views only grow, so every UAV's view
        converges, and each change starts a round."""
        if len(share.lives) != self.team_size:
            return False  # a reply without a view (or of another team) merges nothing
        lives = [max(a, b) for a, b in zip(self.lives, share.lives, strict=True)]
        lives[self.uav] = self.lives[self.uav]  # its own life only it changes
        readmitted = self.readmitted | set(share.readmitted)
        # its own deaths enter its view only once resolved (an unresolved one is a death notice)
        deaths = self.deaths | {p for p in share.dead if p[0] != self.uav or p in readmitted}
        changed = tuple(lives) != self.lives or deaths != self.deaths or readmitted != self.readmitted
        if changed:
            self.lives, self.deaths, self.readmitted = tuple(lives), deaths, readmitted
            self.gone -= {p for p in self.gone if p not in self.dead}  # judged again (module doc)
        return changed

    def complete(self, rnd: Round, shape: tuple[int, int]) -> Takeover:
        """Every share is here: the estate, its division, and this UAV's part (not yet adopted)."""
        held = held_cells(rnd, shape)
        positions = {k: sh.position for k, sh in rnd.shares.items()}
        owners = assign_estate(~held, positions)
        ci, cj = np.nonzero(owners == self.uav)
        epoch = max(sh.epoch_hi for sh in rnd.shares.values()) + 1
        self.round = None
        self._retire(rnd)
        self.completed = self.completed | {rnd.key}
        cells = tuple((int(i), int(j)) for i, j in zip(ci, cj, strict=True))
        return Takeover(rnd.key, cells, epoch, owners, spent_offers(rnd, self.uav))

    def pending_about(self, uav: int, life: int) -> bool:
        """Whether a round about (uav, life) is still under way here."""
        return self.round is not None and unresolved(self.round.key).get(uav) == life

    def answer_resync(self, msg: Resync) -> tuple[ResyncReply, str | None]:
        """A returning UAV's question: (the reply, what the brain must do: "join" a takeover of
        the asker, or "readmitted" it; None)."""
        peer = msg.src
        dead_life = self.dead.get(peer)
        if dead_life is not None and msg.known_dead is not None and msg.known_dead > dead_life:
            # it knows it was declared dead in a later life than the one this UAV holds dead: this
            # view missed its re-admission from that earlier life (this UAV was down, or declared it
            # dead itself from an out-of-date life, swarm seed 21981). Both deaths are the same
            # takeover here (it is no survivor in any round of this view): the later one joins the
            # view, so that the notice names the life it waits about, and its re-admission from
            # that life resolves both
            self._set_life(peer, max(self.lives[peer], msg.known_dead))
            self.add_death(peer, msg.known_dead)
            return self.dead_notice(peer), "join"
        if dead_life is not None:
            if msg.voided is not None and msg.voided >= dead_life:
                self.readmitted = self.readmitted | {
                    (u, life) for u, life in self.deaths if u == peer and life <= msg.voided
                }
                self._set_life(peer, max(self.lives[peer], msg.voided + 1))
                self.gone.discard(peer)  # if judged gone, judged again: its question is its word
                return self._reply(peer, "alive", self.lives[peer]), "readmitted"
            return self.dead_notice(peer), None  # a renewal of a life someone holds dead fails here
        life = self.lives[peer]
        bump = max(x for x in (msg.voided, msg.renew, -1) if x is not None)
        if bump >= life:  # it gave its life up, or renews it: that life can no longer be declared dead
            self._set_life(peer, bump + 1)
            return self._reply(peer, "alive", bump + 1), None
        if msg.known_dead is not None and msg.known_dead == life:
            return self._reply(peer, "dead", life), "join"
        return self._reply(peer, "alive", life), None

    def dead_notice(self, peer: int) -> ResyncReply:
        """Told to a UAV declared dead here: "dead" while a takeover of it runs here, then "done"."""
        life = self.dead[peer]
        status: Literal["dead", "done"] = "dead" if self.pending_about(peer, life) else "done"
        return self._reply(peer, status, life)

    def _reply(self, peer: int, status: Literal["alive", "dead", "done"], life: int) -> ResyncReply:
        """A resync reply to `peer`, with this UAV's view."""
        return ResyncReply(
            src=self.uav,
            dst=peer,
            status=status,
            life=life,
            lives=self.lives,
            dead=tuple(sorted(self.deaths)),
            readmitted=tuple(sorted(self.readmitted)),
        )

    # -- returning side (the phases of `TRANSITIONS`) --------------------------------------------
    @property
    def life(self) -> int:
        return self.lives[self.uav]

    def _fire(self, signal: Signal) -> Effect:
        effect, self.phase = transition(self.phase, signal)
        return effect

    def suspect(self, peers: Collection[int], now: float) -> list[Resync]:
        """SUSPECT: suspend (if not yet: ask `peers`, every UAV not judged gone) and ask again."""
        if not self.suspended:
            self._begin(peers)
        self._fire(Signal.SUSPECT)
        self._arm(now)
        return self.questions()

    def _begin(self, peers: Collection[int]) -> None:
        self.replies = {}
        self.asked = {p for p in peers if p != self.uav and p not in self.gone}

    def _arm(self, now: float) -> None:
        self.resync_retry = Retry(self.backoff)
        self.resync_retry.arm(now)

    def told_dead(self, life: int, now: float) -> Effect | None:
        """A peer holds this UAV dead in `life` (or it cannot prove otherwise): TOLD_DEAD, unless it
        knew that already (None); a notice about an earlier life than its own is a ValueError."""
        if life < self.life:
            raise ValueError(f"death notice for life {life} < this UAV's life {self.life}")
        if self.known_dead is not None and life <= self.known_dead:
            return None
        if not self.suspended:  # it learns it unasked: it asks everyone from now on
            self._begin(range(self.team_size))
            self._arm(now)
        self.known_dead = life
        return self._fire(Signal.TOLD_DEAD)

    def on_reply(self, msg: ResyncReply) -> bool:
        """Keep a peer's answer; False if no answer from it is awaited. An "alive" answer to the
        first question tells a restarted UAV its life."""
        if not self.suspended or msg.src not in self.asked:
            return False
        if msg.status == "alive" and self.phase is Phase.ASK:
            self._set_life(self.uav, max(self.life, msg.life))
        self.replies[msg.src] = msg
        return True

    def peer_back(self, peer: int, now: float) -> Resync | None:
        """A peer judged gone is seen again: a suspended UAV asks it too."""
        if peer not in self.gone:
            return None
        self.gone.discard(peer)
        if not self.suspended:
            return None
        self.asked.add(peer)
        if self.resync_retry is not None:
            self.resync_retry.refresh(now, pending=False)
            self.resync_retry.arm(now)
        return self.question(peer)

    def question(self, peer: int) -> Resync:
        ph = self.phase
        return Resync(
            src=self.uav,
            dst=peer,
            renew=self.life if ph is Phase.RENEW else None,
            known_dead=self.known_dead if ph is Phase.WAIT_DONE else None,
            voided=self.known_dead if ph is Phase.REJOIN else None,
        )

    def questions(self) -> list[Resync]:
        return [self.question(p) for p in sorted(self.asked - self.satisfied())]

    def _ok(self, r: ResyncReply) -> bool:
        """Whether an answer is the one the current phase waits for."""
        ph, dead = self.phase, self.known_dead
        if ph is Phase.ASK:
            return r.status == "alive"
        if ph is Phase.RENEW:
            return r.status == "alive" and r.life > self.life
        assert dead is not None
        if ph is Phase.WAIT_DONE:
            return (r.status == "done" and r.life == dead) or (r.status == "alive" and r.life > dead)
        return ph is Phase.REJOIN and r.status == "alive" and r.life > dead

    def satisfied(self) -> set[int]:
        return {p for p, r in self.replies.items() if p in self.asked and self._ok(r)}

    def advance(self) -> Effect | None:
        """ANSWERED when every asked peer answered what this phase waits for (its effect); None
        while answers are missing. On a resume, the UAV leaves the suspension in its new life
        (re-admitted in known_dead + 1, or renewed in life + 1)."""
        if not self.suspended or self.satisfied() != self.asked:
            return None
        voided = self.phase.voided
        effect = self._fire(Signal.ANSWERED)
        if effect is Effect.RESUME_EMPTY and self.known_dead is not None:
            # its own view carries that death, resolved: a peer that still holds it dead (one that
            # was down while it was re-admitted, or none was left to re-admit it) learns it is
            # back from this UAV's shares and replies (swarm seed 11)
            own = {(self.uav, self.known_dead)}
            self.deaths, self.readmitted = self.deaths | own, self.readmitted | own
        if effect in (Effect.RESUME, Effect.RESUME_EMPTY):
            assert not voided or self.known_dead is not None
            self._set_life(self.uav, (self.known_dead or 0) + 1 if voided else self.life + 1)
            self.known_dead = None
            self.resync_retry = None
            self.asked = set()
            self.replies = {}
        return effect

    def drop_peer(self, peer: int) -> None:
        """A peer declared dead is no longer asked."""
        self.asked.discard(peer)
        self.replies.pop(peer, None)

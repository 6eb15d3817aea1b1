"""The succession of a UAV gone for good (`uavsearch.protocols.succession`) over the fake network of
`test_protocol_stateful`: UAVs are killed, frozen and woken, restarted from what a journal keeps, and
declared dead by any survivor at any time, while messages are reordered, dropped and duplicated.

Invariant after every step: no cell has two owners among the UAVs that act (alive and not
suspended); a suspended UAV does nothing with its cells until it knows whether they are still its.
After every frozen UAV wakes, every killed one is declared dead by every survivor and the network
quiesces: no cell without a live owner.
"""

from __future__ import annotations

import ast
import inspect
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from uavsearch.brain import Brain, RegionChanged, Resumed
from uavsearch.methods import get_method
from uavsearch.protocols import succession as succession_module
from uavsearch.protocols.handoff import Handoff
from uavsearch.protocols.messages import (
    BrainMessage,
    EstateShare,
    RegionAck,
    RegionGrant,
    RegionRequest,
    Resync,
    ResyncReply,
)
from uavsearch.protocols.region import CellLedger, Input, Ownership, ProtocolError
from uavsearch.protocols.retry import Backoff
from uavsearch.protocols.succession import (
    REFUSED,
    TRANSITIONS,
    Effect,
    Phase,
    Signal,
    Succession,
    Takeover,
    transition,
)

from .test_protocol_stateful import QUIESCE_STEPS, FakeNetwork, Team, make_team


class ChaosNetwork(FakeNetwork):
    """A fake network whose UAVs can be killed (gone: nothing reaches them, they do nothing) or
    frozen (nothing reaches them until they wake)."""

    def __init__(self, brains: list[Brain]) -> None:
        self.killed: set[int] = set()
        self.frozen: set[int] = set()
        super().__init__(brains)

    def down(self) -> set[int]:
        return self.killed | self.frozen

    def regroup(self, groups: list[int]) -> None:
        self.groups = groups
        for b in self.brains:
            if b.uav in self.down():
                continue
            b.set_neighbours(
                {
                    o.uav: o.position
                    for o in self.brains
                    if o is not b and groups[o.uav] == groups[b.uav] and o.uav not in self.down()
                },
                now=self.now,
            )

    def deliver(self, msg: BrainMessage) -> None:
        if msg.dst in self.down():
            return  # a dead or frozen process receives nothing
        super().deliver(msg)

    def running(self) -> list[Brain]:
        return [b for b in self.brains if b.uav not in self.down()]


def acting_owners(brains: list[Brain], net: ChaosNetwork) -> np.ndarray:
    acting = [b for b in brains if b.uav not in net.down() and not b.succession.suspended]
    return sum((b.region.astype(int) for b in acting), np.zeros(brains[0].region.shape, dtype=int))


class SuccessionTeam(Team):
    """The robust team of `test_protocol_stateful` with crashes, freezes, restarts and takeovers."""

    @initialize(seed=st.integers(0, 30), n=st.integers(3, 4))
    def setup(self, seed: int, n: int) -> None:
        self.brains = make_team("robust", seed, n)
        self.net = ChaosNetwork(self.brains)
        self.held = [set(b.records) for b in self.brains]
        self.k = n

    # a down UAV does nothing (what it sent before may still be in flight)
    @rule(uav=st.integers(0, 3), zs=st.lists(st.integers(0, 1), min_size=1, max_size=6))
    def sense(self, uav: int, zs: list[int]) -> None:
        if uav % self.k not in self.net.down():
            super().sense(uav, zs)

    @rule(uav=st.integers(0, 3))
    def deplete(self, uav: int) -> None:
        if uav % self.k not in self.net.down():
            super().deplete(uav)

    @rule(uav=st.integers(0, 3))
    def request(self, uav: int) -> None:
        if uav % self.k not in self.net.down():
            super().request(uav)

    @rule(uav=st.integers(0, 3))
    def flush(self, uav: int) -> None:
        if uav % self.k not in self.net.down():
            super().flush(uav)

    @precondition(lambda self: len(self.net.down()) < self.k - 2)
    @rule(uav=st.integers(0, 3), freeze=st.booleans())
    def crash(self, uav: int, freeze: bool) -> None:
        u = uav % self.k
        (self.net.frozen if freeze else self.net.killed).add(u)
        self.net.regroup(self.net.groups)

    @rule(observer=st.integers(0, 3), uav=st.integers(0, 3))
    def declare(self, observer: int, uav: int) -> None:
        """A survivor judges a down peer gone for good (a frozen one may still come back)."""
        o, u = observer % self.k, uav % self.k
        if o not in self.net.down() and u in self.net.down():
            self.net.inflight += self.brains[o].declare_dead(u, self.net.now).messages

    @rule(uav=st.integers(0, 3), restart=st.booleans())
    def wake(self, uav: int, restart: bool) -> None:
        """A frozen UAV wakes (or is restarted from its journal) and asks what changed."""
        u = uav % self.k
        if u not in self.net.frozen:
            return
        self.net.frozen.discard(u)
        if restart:
            old = self.brains[u]
            b = Brain(u, old.spec, get_method("proposed"))
            state = old.protocol_state()  # as journalled at its last change
            b.restore(list(old.records.values()), old.region.copy(), old.position, old.heading, state)
            self.brains[u] = b
            self.net.brains[u] = b
            self.held[u] = set(b.records)
        self.net.regroup(self.net.groups)
        for k in range(self.k):  # its token is back: who had judged it gone sees it again
            if k != u and k not in self.net.down():
                self.net.inflight += self.brains[k].peer_back(u, self.net.now).messages
        peers = [k for k in range(self.k) if k != u]  # every other UAV, as the agent asks
        self.net.inflight += self.brains[u].suspend(self.net.now, peers).messages

    @invariant()
    def safe(self) -> None:
        assert acting_owners(self.brains, self.net).max() <= 1  # no cell with two acting owners
        for k, b in enumerate(self.brains):
            assert np.all((b.belief >= 0.0) & (b.belief <= 1.0))
            assert self.held[k] <= b.records.keys()
            self.held[k] = set(b.records)

    def teardown(self) -> None:
        if not hasattr(self, "net"):
            return
        for u in sorted(self.net.frozen):
            self.wake(u, restart=False)
        for o in range(self.k):
            for u in sorted(self.net.killed):
                if o not in self.net.down():
                    self.net.inflight += self.brains[o].declare_dead(u, self.net.now).messages
        self.net.quiesce()
        self.safe()
        live = [b for b in self.brains if b.uav not in self.net.killed]
        assert not any(b.succession.suspended for b in live)
        count = sum((b.region.astype(int) for b in live), np.zeros(live[0].region.shape, dtype=int))
        assert int((count == 0).sum()) == 0, f"{int((count == 0).sum())} cells without a live owner"
        assert count.max() == 1


TestSuccessionTeam = SuccessionTeam.TestCase
# 60 examples in `make test`; UAVSEARCH_SUCCESSION_EXAMPLES=3000 for the long run after a change
TestSuccessionTeam.settings = settings(
    max_examples=int(os.environ.get("UAVSEARCH_SUCCESSION_EXAMPLES", "60")),
    stateful_step_count=50,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)


# -- fixed scenarios ---------------------------------------------------------------------------------
def team_after_kill(victim: int = 1) -> SuccessionTeam:
    m = SuccessionTeam()
    m.setup(seed=3, n=4)
    m.crash(victim, freeze=False)
    for o in range(4):
        m.declare(o, victim)
    m.net.quiesce()
    m.safe()
    return m


def test_survivors_divide_a_dead_uavs_region_between_them() -> None:
    before = make_team("robust", 3, 4)[1].region.sum()
    m = team_after_kill(1)
    live = [b for b in m.brains if b.uav != 1]
    count = sum(b.region.astype(int) for b in live)
    assert int((count == 0).sum()) == 0 and count.max() == 1
    taken = sum(b.stats.cells_taken_over for b in live)
    assert taken == before  # exactly the dead UAV's cells, nothing else moved through the estate
    assert sum(b.stats.cells_taken_over > 0 for b in live) >= 2  # divided, not handed to one
    assert all(b.stats.takeovers == 1 for b in live)


def test_one_declaration_is_enough_the_others_learn_from_its_share() -> None:
    m = SuccessionTeam()
    m.setup(seed=3, n=4)
    m.crash(2, freeze=False)
    m.declare(0, 2)  # only UAV 0 judged it gone
    m.net.quiesce()
    live = [b for b in m.brains if b.uav != 2]
    assert all(b.succession.dead == {2: 0} for b in live)
    count = sum(b.region.astype(int) for b in live)
    assert int((count == 0).sum()) == 0 and count.max() == 1


def test_a_locked_survivor_refuses_offers_and_the_owner_gets_its_cells_back() -> None:
    m = SuccessionTeam()
    m.setup(seed=3, n=4)
    m.deplete(0)
    m.request(0)
    requests = list(m.net.inflight)
    m.net.inflight.clear()
    m.crash(3, freeze=False)
    m.net.inflight += m.brains[0].declare_dead(3, m.net.now).messages  # 0 locks before the offers come
    shares = list(m.net.inflight)
    m.net.inflight = []
    for r in requests:
        if r.dst != 3:
            m.net.deliver(r)
    offers = [x for x in m.net.inflight if isinstance(x, RegionGrant) and x.yielded]
    assert offers, "the owners offered cells"
    for o in offers:
        ack = m.brains[0].handle(o, m.net.now).messages
        assert ack and not ack[0].accepted  # type: ignore[union-attr]
    assert m.brains[0].stats.rejected.get("succession_lock", 0) == len(offers)
    m.net.inflight = [x for x in m.net.inflight if x not in offers] + shares
    m.net.quiesce()
    m.safe()
    assert sum(b.stats.cells_reclaimed for b in m.brains) > 0


def test_a_woken_uav_declared_dead_voids_its_region_then_rejoins_empty() -> None:
    m = SuccessionTeam()
    m.setup(seed=3, n=4)
    region_before = m.brains[1].region.copy()
    m.crash(1, freeze=True)
    for o in (0, 2, 3):
        m.declare(o, 1)
    m.net.quiesce()  # the takeover completes while UAV 1 sleeps
    assert (sum(m.brains[k].region.astype(int) for k in (0, 2, 3)) == 1).all()
    m.wake(1, restart=False)
    woken = m.brains[1]
    assert woken.succession.suspended and woken.next_sense() is None
    events: list[object] = []
    for _ in range(QUIESCE_STEPS):
        if not m.net.inflight:
            break
        msg = m.net.inflight.pop(0)
        if msg.dst == 1:
            st_ = woken.handle(msg, m.net.now)
            events += st_.notices
            m.net.inflight += st_.messages
        else:
            m.net.deliver(msg)
        m.safe()
    voids = [e for e in events if isinstance(e, RegionChanged) and e.cause == "void"]
    assert voids and set(voids[0].cells) == {tuple(map(int, c)) for c in np.argwhere(region_before)}
    assert [e for e in events if isinstance(e, Resumed)] == [Resumed(life=1, voided=True)]
    assert not woken.succession.suspended and woken.region.sum() == 0
    assert all(m.brains[k].succession.dead == {} and m.brains[k].succession.lives[1] == 1 for k in (0, 2, 3))


def test_a_woken_uav_nobody_declared_dead_keeps_its_region() -> None:
    m = SuccessionTeam()
    m.setup(seed=3, n=4)
    region_before = m.brains[2].region.copy()
    m.crash(2, freeze=True)
    m.wake(2, restart=True)  # restarted from its journal before anyone judged it gone
    m.net.quiesce()
    b = m.brains[2]
    assert not b.succession.suspended and (b.region == region_before).all()
    # its life was renewed (a takeover of life 0 still in flight is refused everywhere from now on)
    assert b.succession.lives[2] == 1 and b.stats.cells_voided == 0
    assert all(m.brains[k].succession.lives[2] == 1 for k in (0, 1, 3))


def test_a_dead_uav_that_still_speaks_is_told_and_gives_up() -> None:
    m = team_after_kill(1)
    ghost = m.brains[1]  # cut off without noticing, it still asks for cells
    ghost.belief[ghost.region] = 0.01
    ghost.set_neighbours({0: m.brains[0].position}, now=m.net.now)
    reqs = ghost.request_regions(m.net.now).messages
    assert reqs
    answer = m.brains[0].handle(reqs[0], m.net.now)
    assert m.brains[0].stats.rejected.get("declared_dead") == 1
    notice = [x for x in answer.messages if isinstance(x, ResyncReply)]
    assert notice and notice[0].status == "done" and notice[0].life == 0
    ghost.handle(notice[0], m.net.now)
    assert ghost.succession.suspended and ghost.region.sum() == 0
    assert int((ghost.ledger.state_array() == Ownership.OFFERED).sum()) == 0


# -- scenarios an independent review found against an earlier version (each failed there) ------------
def pump(m: SuccessionTeam, pred, limit: int = 2000) -> None:  # type: ignore[no-untyped-def]
    """Deliver the in-flight messages that match `pred`, oldest first; the others stay in flight."""
    for _ in range(limit):
        idx = next((i for i, x in enumerate(m.net.inflight) if pred(x)), None)
        if idx is None:
            return
        m.net.deliver(m.net.inflight.pop(idx))
        m.safe()


def drop(m: SuccessionTeam, pred) -> None:  # type: ignore[no-untyped-def]
    m.net.inflight = [x for x in m.net.inflight if not pred(x)]


def quiet(m: SuccessionTeam) -> None:
    """Deliver everything and run the timers until nothing is left; safe after every step."""
    m.net.quiesce(check=m.safe)


def test_a_restarted_requester_keeps_its_decision_on_an_offer_it_accepted() -> None:
    m = SuccessionTeam()
    m.setup(seed=3, n=4)
    m.deplete(0)
    m.request(0)
    pump(m, lambda x: isinstance(x, RegionRequest))
    offer = next(x for x in m.net.inflight if isinstance(x, RegionGrant) and x.yielded)
    m.net.inflight.remove(offer)
    m.net.deliver(offer)  # accepted: the cells are UAV 0's
    drop(m, lambda x: True)  # the ack (and everything else) is lost
    m.crash(0, freeze=True)
    m.wake(0, restart=True)  # from its journal; the owner retransmits the offer
    quiet(m)
    assert m.brains[0].stats.rejected.get("suspended", 0) == 0  # the copy got the remembered answer


def test_a_death_learnt_and_then_renewed_elsewhere_leaves_the_offer_to_the_round() -> None:
    d, g, h = 0, 1, 2
    m = SuccessionTeam()
    m.setup(seed=3, n=3)
    m.deplete(d)
    m.request(d)
    pump(m, lambda x: isinstance(x, RegionRequest) and x.dst == g)
    drop(m, lambda x: isinstance(x, RegionRequest))
    offer = next(x for x in m.net.inflight if isinstance(x, RegionGrant) and x.src == g and x.yielded)
    m.net.inflight.remove(offer)
    m.net.deliver(offer)
    drop(m, lambda x: True)  # the ack is lost
    m.crash(d, freeze=True)
    m.wake(d, restart=False)
    pump(m, lambda x: (isinstance(x, Resync) and x.renew is None) or isinstance(x, ResyncReply))
    pump(m, lambda x: isinstance(x, Resync) and x.dst == h)  # h renews d's life
    keep = [x for x in m.net.inflight if isinstance(x, EstateShare) and x.src == h and x.dst == g]
    drop(m, lambda x: True)
    m.net.inflight += keep
    m.crash(d, freeze=True)
    m.declare(g, d)  # d had accepted g's offer: g may not reclaim it; it lets it go, the round gives it
    assert m.brains[g].stats.cells_reclaimed == 0
    states = m.brains[g].ledger.state_array()
    assert all(states[c] == Ownership.NOT_MINE for c in offer.yielded)
    drop(m, lambda x: isinstance(x, EstateShare) and x.src == g)
    pump(m, lambda x: x in keep)  # h's renewal reaches g: the death stays until d gives its life up
    assert m.brains[g].succession.dead == {d: 0}
    m.wake(d, restart=False)
    quiet(m)


def test_a_completed_takeover_is_never_undone_by_a_late_renewal() -> None:
    d, g, h, p = 0, 1, 2, 3
    m = SuccessionTeam()
    m.setup(seed=3, n=4)
    m.crash(d, freeze=True)
    m.wake(d, restart=False)
    pump(m, lambda x: (isinstance(x, Resync) and x.renew is None) or isinstance(x, ResyncReply))
    pump(m, lambda x: isinstance(x, Resync) and x.dst == p)  # p renews d's life; its share is lost
    pump(m, lambda x: isinstance(x, ResyncReply) and x.dst == d)
    drop(m, lambda x: True)
    m.crash(d, freeze=True)
    m.crash(p, freeze=True)
    for o in (g, h):
        for u in (d, p):
            m.declare(o, u)
    quiet(m)  # g and h took d's and p's cells
    m.wake(p, restart=False)  # p's old share (d in life 1) arrives at g and h
    m.net.now += 30
    m.net.timers()
    pump(m, lambda x: isinstance(x, EstateShare) and x.src == p)
    m.wake(d, restart=False)
    quiet(m)
    assert m.brains[d].stats.cells_voided > 0  # d had to give up what g and h had taken


def test_a_returning_uav_never_stops_asking() -> None:
    m = SuccessionTeam()
    m.setup(seed=3, n=3)
    m.crash(0, freeze=True)
    m.wake(0, restart=False)
    b = m.brains[0]
    for _ in range(40):  # every question lost for longer than one retry budget
        drop(m, lambda x: x.src == 0 and isinstance(x, Resync))
        t = b.next_deadline()
        assert t is not None, "the suspended UAV stopped asking"
        m.net.now = max(m.net.now, t)
        m.net.timers()
    quiet(m)
    assert not b.succession.suspended


# -- the returning side as one closed table ------------------------------------------------------------
def test_every_phase_and_signal_is_in_the_table_or_refused_on_purpose() -> None:
    for phase in Phase:
        for signal in Signal:
            pair = (phase, signal)
            assert (pair in TRANSITIONS) != (pair in REFUSED), pair
    for pair in REFUSED:
        with pytest.raises(ProtocolError, match=pair[1].value):
            transition(*pair)
    assert {effect for effect, _ in TRANSITIONS.values()} == set(Effect)  # every effect can happen
    assert {nxt for _, nxt in TRANSITIONS.values()} == set(Phase)  # and every phase can be reached


def test_the_phase_changes_only_through_the_table() -> None:
    """`phase` is assigned only where the table is applied (`_fire`), at construction and when a
    journal is loaded: no other code path moves the returning side."""
    tree = ast.parse(inspect.getsource(succession_module))
    assigners = set()
    for fn in ast.walk(tree):
        if isinstance(fn, ast.FunctionDef):
            for node in ast.walk(fn):
                targets = node.targets if isinstance(node, ast.Assign) else []
                targets += [node.target] if isinstance(node, (ast.AugAssign, ast.AnnAssign)) else []
                for t in targets:
                    for leaf in ast.walk(t):
                        if isinstance(leaf, ast.Attribute) and leaf.attr == "phase":
                            assigners.add(fn.name)
    assert assigners == {"__init__", "_fire", "load"}


def _machine(k: int = 0, team: int = 4) -> Succession:
    ledger = CellLedger(np.eye(6, dtype=bool))
    return Succession(k, team, ledger, Backoff(0.5, 4.0, 3))


class JournalledSuccession(RuleBasedStateMachine):
    """Any sequence of inputs to one succession machine: whenever its journalled state changes, it is
    marked dirty (the host journals it before the step's messages leave), so a restart never
    carries on from a state older than what its peers heard."""

    def __init__(self) -> None:
        super().__init__()
        self.m = _machine()
        self.last = self.m.state()
        self.now = 0.0

    @rule(peers=st.sets(st.integers(0, 3)))
    def suspect(self, peers: set[int]) -> None:
        self.m.suspect(peers, self.now)

    @rule(life=st.integers(0, 3))
    def told_dead(self, life: int) -> None:
        if life >= self.m.life:
            self.m.told_dead(life, self.now)

    @rule(src=st.integers(1, 3), status=st.sampled_from(["alive", "dead", "done"]), life=st.integers(0, 4))
    def reply(self, src: int, status: str, life: int) -> None:
        self.m.on_reply(ResyncReply(src=src, dst=0, status=status, life=life))  # type: ignore[arg-type]
        self.m.advance()

    @rule(peer=st.integers(0, 4))
    def judge_gone(self, peer: int) -> None:
        self.m.judge_gone(peer)

    @rule(peer=st.integers(1, 3))
    def peer_back(self, peer: int) -> None:
        self.m.peer_back(peer, self.now)

    @rule(complete=st.booleans())
    def round(self, complete: bool) -> None:
        rnd = self.m.snapshot((1.0, 2.0), self.now)
        if rnd is not None and complete:
            self.m.complete(rnd, (6, 6))
        elif rnd is not None:
            self.m.abandon()

    @rule(src=st.integers(1, 3), renew=st.none() | st.integers(0, 3), voided=st.none() | st.integers(0, 3),
          known=st.none() | st.integers(0, 3))  # fmt: skip
    def asked(self, src: int, renew: int | None, voided: int | None, known: int | None) -> None:
        self.m.answer_resync(Resync(src=src, dst=0, renew=renew, voided=voided, known_dead=known))

    @rule(lives=st.lists(st.integers(0, 3), min_size=4, max_size=4), dead=st.sets(st.tuples(st.integers(0, 3),
          st.integers(0, 3)), max_size=3))  # fmt: skip
    def join(self, lives: list[int], dead: set[tuple[int, int]]) -> None:
        share = EstateShare(
            src=1, dst=0, lives=tuple(lives), dead=tuple(sorted(dead)), held=b"\x00" * 5, position=(0.0, 0.0)
        )
        self.m.join(share)

    @rule()
    def tick(self) -> None:
        self.now += 1.0

    @invariant()
    def every_change_is_marked(self) -> None:
        now = self.m.state()
        if now != self.last:
            assert self.m.dirty, (self.last, now)
        self.m.dirty = False
        self.last = now


TestJournalledSuccession = JournalledSuccession.TestCase
TestJournalledSuccession.settings = settings(max_examples=150, stateful_step_count=40, deadline=None)


def test_the_dirty_check_can_fail() -> None:
    """A journalled field changed behind the machine's back (in place, which its immutable values
    forbid, or with the flag cleared) is a change the invariant reports."""
    m = JournalledSuccession()
    object.__setattr__(m.m, "lives", (0, 1, 0, 0))  # bypasses the marking
    with pytest.raises(AssertionError):
        m.every_change_is_marked()
    with pytest.raises((TypeError, AttributeError)):
        m.m.lives[1] = 2  # type: ignore[index]


# -- swarm seed 2216: a cell accepted, passed on to a UAV that died, still OFFERED at its first owner --
def _hand_over(giver: Handoff, taker: Handoff, cell: tuple[int, int], nonce: int) -> RegionGrant:
    """`giver` offers `cell` to `taker`, which accepts it; the ack is not delivered."""
    taker.open_round([giver.uav], nonce, [cell], 0.0)
    offer = giver.offer(
        RegionGrant(src=giver.uav, dst=taker.uav, yielded=(cell,), records=(), nonce=nonce), 0.0
    )
    assert taker.decide(offer).accepted
    return offer


def _round_of_survivors(
    machines: dict[int, Succession], handoffs: dict[int, Handoff], dead: int
) -> dict[int, Takeover]:
    """Every survivor judges `dead` gone, snapshots and receives every share; the completed rounds."""
    rounds = {}
    for k, m in machines.items():
        m.judge_gone(dead)
        rounds[k] = m.snapshot((float(k), 0.0), 1.0, handoffs[k].pending(), handoffs[k].accepted())
    for rnd in rounds.values():
        for j, other in rounds.items():
            rnd.shares.setdefault(j, other.mine)
    return {k: machines[k].complete(rounds[k], (6, 6)) for k in machines}


def test_a_cell_passed_on_to_the_dead_while_its_first_offer_is_unacknowledged_is_in_the_estate() -> None:
    g, k, d, c = 0, 1, 2, (4, 4)
    ledgers = {u: CellLedger(np.zeros((6, 6), dtype=bool)) for u in (g, k, d)}
    ledgers[g].apply([c], Input.TAKE)  # g owns c
    backoff = Backoff(0.5, 4.0, 3)
    hand = {u: Handoff(u, ledgers[u], backoff, grant_timeout=5.0) for u in (g, k, d)}
    first = _hand_over(hand[g], hand[k], c, nonce=1)  # k accepts; its ack is lost
    second = _hand_over(hand[k], hand[d], c, nonce=1)  # k passes c on to d
    assert hand[k].on_ack(RegionAck(src=d, dst=k, tid=second.tid, accepted=True)) is not None
    assert ledgers[g].state(c) is Ownership.OFFERED and ledgers[d].state(c) is Ownership.MINE
    machines = {u: Succession(u, 3, ledgers[u], backoff) for u in (g, k)}
    done = _round_of_survivors(machines, hand, dead=d)
    owner = int(done[g].assignment[c])
    assert owner in (g, k) and all(int(t.assignment[c]) == owner for t in done.values())  # d's cell
    for u in (g, k):  # what `TakeoverProtocol` does on completion
        hand[u].settle([c])
        if u == owner:
            ledgers[u].apply([c], Input.TAKE)
    late = hand[g].on_ack(RegionAck(src=k, dst=g, tid=first.tid, accepted=True))
    assert late is None  # the offer was settled by the round: k's late "accepted" changes nothing
    owners = [u for u in (g, k) if ledgers[u].state(c) is Ownership.MINE]
    assert owners == [owner]


def test_an_unaccepted_offer_to_a_survivor_is_held_and_one_to_the_dead_is_not() -> None:
    g, k, d = 0, 1, 2
    ledgers = {u: CellLedger(np.zeros((6, 6), dtype=bool)) for u in (g, k, d)}
    ledgers[g].apply([(1, 1), (2, 2)], Input.TAKE)
    backoff = Backoff(0.5, 4.0, 3)
    hand = {u: Handoff(u, ledgers[u], backoff, grant_timeout=5.0) for u in (g, k, d)}
    for peer, cell in ((k, (1, 1)), (d, (2, 2))):  # offers that nobody has answered yet
        hand[peer].open_round([g], 1, [cell], 0.0)
        hand[g].offer(RegionGrant(src=g, dst=peer, yielded=(cell,), records=(), nonce=1), 0.0)
    hand[g].abandon(d)  # d is declared dead: its offer is let go, not reclaimed (d may have accepted it)
    assert ledgers[g].state((2, 2)) is Ownership.NOT_MINE and not hand[g].pending()[1:]
    machines = {u: Succession(u, 3, ledgers[u], backoff) for u in (g, k)}
    done = _round_of_survivors(machines, hand, dead=d)
    assert int(done[g].assignment[1, 1]) == -1  # k is locked and will refuse: g reclaims it later
    assert int(done[g].assignment[2, 2]) in (g, k)  # offered to the dead: the round gives it


def test_a_survivor_locked_for_a_round_yields_nothing() -> None:
    """Review of seed 2216's fix (scenario A): a locked survivor that still gave cells away left its
    snapshot (MINE) stale; a cell it gave to a peer that passed it on to a UAV about to be declared
    dead ended with no owner. A locked UAV now refuses requests."""
    g, k, d = 0, 1, 2
    m = SuccessionTeam()
    m.setup(seed=3, n=3)
    m.crash(d, freeze=False)
    m.declare(g, d)  # g locks
    drop(m, lambda x: True)
    assert m.brains[g].succession.locked
    m.deplete(k)
    m.request(k)
    asks = [x for x in m.net.inflight if isinstance(x, RegionRequest) and x.dst == g]
    assert asks
    drop(m, lambda x: True)
    answer = m.brains[g].handle(asks[0], m.net.now)
    assert not [x for x in answer.messages if isinstance(x, RegionGrant) and x.yielded]
    assert m.brains[g].stats.rejected.get("succession_lock", 0) >= 1
    m.declare(k, d)
    quiet(m)


def test_an_offer_to_the_dead_is_let_go_so_a_later_rejection_cannot_reclaim_it() -> None:
    """Review of seed 2216's fix (scenario B): an offer to a UAV declared dead, kept OFFERED through a
    round its offerer never completed, was reclaimed when the dead UAV, re-admitted, rejected a copy:
    the estate's assignee owned the cells too."""
    a, p, d, e = 0, 1, 2, 3
    m = SuccessionTeam()
    m.setup(seed=3, n=4)
    m.deplete(d)
    m.request(d)
    pump(m, lambda x: isinstance(x, RegionRequest) and x.dst == a)  # a offers cells to d
    offer = next(x for x in m.net.inflight if isinstance(x, RegionGrant) and x.src == a and x.yielded)
    drop(m, lambda x: True)  # the offer is lost
    m.crash(d, freeze=True)
    m.brains[p].arrived(tuple(map(float, sorted(offer.yielded)[0])), 0.0)  # p is the nearest survivor
    for o in (a, p, e):
        m.declare(o, d)
    pump(m, lambda x: isinstance(x, EstateShare) and not (x.src == p and x.dst == a))
    drop(m, lambda x: isinstance(x, EstateShare) and x.src == p and x.dst == a)  # a never completes
    assert any(m.brains[p].region[c] for c in offer.yielded)
    assert all(m.brains[a].ledger.state(c) is Ownership.NOT_MINE for c in offer.yielded)
    m.crash(e, freeze=False)
    for o in (a, p):
        m.declare(o, e)
    pump(m, lambda x: isinstance(x, EstateShare))
    m.wake(d, restart=False)
    m.declare(d, e)
    quiet(m)  # safe after every step: no cell with two acting owners
    assert m.brains[a].stats.cells_reclaimed == 0


def test_a_uav_declared_dead_while_alive_is_told_by_the_peers_that_hear_it() -> None:
    """UAV 1 lost sight of UAV 0 (a freeze of 1 past its lease, a partition of the liveliness plane)
    and declares it dead although 0 lives: the survivors take 0's cells and exchange their shares
    among themselves, so nothing tells 0, which searches on in its old region (seen over Zenoh: 394
    cells owned twice). A survivor that hears 0's beacons tells it (`Brain.heard`): 0 voids its
    region and rejoins empty, and every cell has one acting owner again."""
    m = SuccessionTeam()
    m.setup(seed=3, n=4)
    m.net.inflight += m.brains[1].declare_dead(0, m.net.now).messages
    m.net.quiesce()
    assert acting_owners(m.brains, m.net).max() == 2  # the window: 0 does not know
    assert all(b.succession.dead == {0: 0} for b in m.brains[1:])
    m.net.inflight += m.brains[2].heard(0, m.net.now).messages  # one beacon of 0, heard by 2
    assert m.brains[2].heard(0, m.net.now).messages == ()  # at most once per retry window
    m.net.quiesce()
    m.safe()
    count = sum(b.region.astype(int) for b in m.brains)
    assert int((count == 0).sum()) == 0 and count.max() == 1
    assert not any(b.succession.suspended for b in m.brains)


def _peer_misses_a_readmission(m: SuccessionTeam) -> None:
    """Swarm seed 21981, in the core: UAV 1 freezes with its view of the start; UAV 0 dies in life 0,
    gives that life up and is re-admitted by UAV 2 in life 1, while 1 sleeps; then 2 dies for good
    and 0 takes its cells. 0 goes out of reach, and 1 comes back from its old journal, hears
    nobody, and judges 2 and 0 gone, 0 from the life it last knew (0): a death that the rest of the
    team resolved long ago. Alone, it takes every cell in a round of one. Left: UAV 0 (life 1)
    out of reach with every cell, UAV 1 (life 1) with every cell too."""
    m.setup(seed=3, n=3)
    m.crash(1, freeze=True)  # its state now is what its journal will give back
    m.crash(0, freeze=True)
    m.declare(2, 1)
    m.declare(2, 0)
    quiet(m)  # 2 takes every cell
    m.wake(0, restart=True)
    m.declare(0, 1)  # 1 never answers: 0 stops asking it
    quiet(m)  # 0: told dead, void, re-admitted by 2 in life 1
    assert m.brains[0].succession.lives[0] == 1 and not m.brains[0].succession.suspended
    m.net.killed.add(2)  # 2 dies for good
    m.declare(0, 2)
    quiet(m)  # 0 takes its cells in life 1
    assert m.brains[0].region.all()
    m.net.frozen.add(0)  # 0 goes out of reach while 1 comes back
    m.wake(1, restart=True)  # from its journal of the start: it knows 0 in life 0
    m.declare(1, 2)
    m.declare(1, 0)
    quiet(m)
    one = m.brains[1].succession
    assert one.dead == {0: 0, 2: 0} and not one.suspended  # 0 dead in a life it left long ago
    assert m.brains[1].region.all()  # a round of one: every cell


def test_a_returning_uav_rejoins_through_a_peer_that_missed_its_readmission() -> None:
    """UAV 0 wakes (a freeze, as in the seed): it cannot prove it lived, voids, and asks about its
    life 1. UAV 1 holds it dead in life 0, a life whose re-admission it never heard of, and
    answered "done" about life 0 for ever: 0 waited for news of life 1 and stayed suspended (the
    seed's `suspended`). Now 1 joins the later death too, and 0 rejoins empty in life 2."""
    m = SuccessionTeam()
    _peer_misses_a_readmission(m)
    m.net.frozen.discard(0)
    m.net.regroup(m.net.groups)
    m.net.inflight += m.brains[0].peer_back(1, m.net.now).messages  # it sees 1's token again
    m.net.inflight += m.brains[0].suspend(m.net.now, [1, 2]).messages
    quiet(m)
    zero = m.brains[0].succession
    assert not zero.suspended and zero.lives[0] == 2 and m.brains[0].region.sum() == 0
    assert m.brains[1].succession.dead == {2: 0} and m.brains[1].succession.lives[0] == 2
    assert acting_owners(m.brains, m.net).max() == 1


def test_a_uav_told_it_died_in_an_earlier_life_gives_up_the_cells_of_this_one() -> None:
    """UAV 0 did not freeze but was only out of reach (a partition of the liveliness plane): it
    searches on in life 1 with every cell, which UAV 1 took in its round of one (the window every
    such partition leaves). When 1 hears it again, it tells 0 it is dead in life 0: a death of
    an earlier life, once ignored as stale, so that both owned every cell for good. Now 0 takes it
    as its death now (every round of 1's view counts 0's cells as the estate), voids and rejoins."""
    m = SuccessionTeam()
    _peer_misses_a_readmission(m)
    m.net.frozen.discard(0)  # back in reach, without ever having noticed anything
    m.net.regroup(m.net.groups)
    assert acting_owners(m.brains, m.net).min() == 2  # the partition's window
    m.net.inflight += m.brains[1].heard(0, m.net.now).messages  # 1 hears one beacon of 0
    quiet(m)
    zero = m.brains[0].succession
    assert zero.lives[0] == 2 and not zero.suspended and m.brains[0].stats.stale_death_notices >= 1
    count = acting_owners(m.brains, m.net)
    assert count.max() == 1 and count.min() == 1  # every cell has one acting owner again


def _quiet_except(m: SuccessionTeam, cut, steps: int = 3000) -> bool:  # type: ignore[no-untyped-def]
    """Deliver and run timers, losing every message `cut` matches; True once quiet."""
    for _ in range(steps):
        drop(m, cut)
        if m.net.inflight:
            m.net.deliver(m.net.inflight.pop(0))
            continue
        times = [t for b in m.net.running() if (t := b.next_deadline()) is not None]
        if not times:
            return True
        m.net.now = max(m.net.now, min(times))
        m.net.timers()
    return False


def test_a_vouching_peer_can_learn_an_old_death_nobody_resolved() -> None:
    """(An independent review, against a rule since removed.) X's life jumps 0 -> 2 (told dead in
    life 1, a life P and U renewed but X never reached), so nobody ever declared or resolved
    (X, 0). T, frozen since with X in life 0, comes back from its journal unable to see X (the
    liveliness split of seed 21981), judges X gone in life 0 and passes that death to P, which had
    re-admitted X. P and T take X's cells; T leaves. A rule that dropped notices about an earlier
    life from the peers that had re-admitted the UAV ("only late") dropped P's for ever: X's round
    never completed and X and P owned X's cells for good. Every such notice voids now."""
    X, P, T, U = 0, 1, 2, 3
    m = SuccessionTeam()
    m.setup(seed=3, n=4)
    m.crash(X, freeze=True)
    m.wake(X, restart=False)
    pump(m, lambda x: (isinstance(x, Resync) and x.renew is None) or isinstance(x, ResyncReply))
    m.crash(T, freeze=True)  # T's journal keeps X in life 0
    pump(m, lambda x: isinstance(x, Resync) and x.dst in (P, U))  # P, U renew X: lives[X] = 1
    drop(m, lambda x: True)
    m.crash(X, freeze=True)  # X freezes again before T answers
    for o in (P, U):
        m.declare(o, X)  # X dead in life 1
        m.declare(o, T)
    quiet(m)
    m.wake(X, restart=False)  # told dead in life 1: void, re-admitted in life 2 by P and U
    m.declare(X, T)
    quiet(m)
    assert m.brains[X].succession.lives[X] == 2
    m.crash(U, freeze=False)  # U dies: X and P divide its cells
    m.declare(X, U)
    m.declare(P, U)
    quiet(m)
    assert m.brains[X].region.sum() > 0
    # T restarted from its journal, and cannot see X
    m.net.frozen.discard(T)
    old = m.brains[T]
    b = Brain(T, old.spec, get_method("proposed"))
    b.restore(list(old.records.values()), old.region.copy(), old.position, old.heading, old.protocol_state())
    m.brains[T] = m.net.brains[T] = b
    m.held[T] = set(b.records)
    m.net.regroup(m.net.groups)
    split = lambda x: {x.src, x.dst} == {X, T}  # noqa: E731
    m.net.inflight += m.brains[P].peer_back(T, m.net.now).messages
    m.net.inflight += m.brains[T].suspend(m.net.now, [X, P, U]).messages
    drop(m, split)
    m.net.inflight += m.brains[T].declare_dead(X, m.net.now).messages  # in life 0
    m.net.inflight += m.brains[T].declare_dead(U, m.net.now).messages
    assert _quiet_except(m, split)
    assert m.brains[P].succession.dead.get(X) == 0  # a vouching peer holds X dead in an earlier life
    m.net.killed.add(T)  # T leaves the mission
    m.net.regroup(m.net.groups)
    m.declare(P, T)
    for _ in range(3):  # P hears X's beacons and tells it, again and again
        m.net.now += 100
        m.net.inflight += m.brains[P].heard(X, m.net.now).messages
        _quiet_except(m, split)
    assert m.brains[X].stats.rejected.get("stale_death_notice", 0) == 0, "P's notices dropped as late"
    assert acting_owners(m.brains, m.net).max() == 1, "X and P both own X's cells"


def test_a_uav_told_dead_with_nobody_left_to_ask_rejoins_at_once() -> None:
    """(An independent review.) X judged every peer gone; a share of P's that holds X dead arrives
    late: X suspended and voided with nobody to ask, and never resumed (`_told_dead` from
    `_on_estate` did not advance, while `suspend` resumes at once). Now it rejoins at once."""
    X, P, Q = 0, 1, 2
    m = SuccessionTeam()
    m.setup(seed=3, n=3)
    m.crash(X, freeze=True)
    m.declare(P, X)
    m.declare(Q, X)
    quiet(m)
    m.net.frozen.discard(X)  # back in reach without noticing (as in the seed-21981 test)
    m.net.regroup(m.net.groups)
    m.crash(Q, freeze=False)
    m.net.inflight += m.brains[X].declare_dead(Q, m.net.now).messages  # X: round with P
    for _ in range(5):  # X's share reaches P (no safety check: the partition's window)
        i = next((i for i, x in enumerate(m.net.inflight) if isinstance(x, EstateShare) and x.src == X), None)
        if i is not None:
            m.net.deliver(m.net.inflight.pop(i))
    late = [x for x in m.net.inflight if isinstance(x, EstateShare) and x.src == P and x.dst == X]
    assert late
    drop(m, lambda x: True)
    m.net.killed.add(P)
    m.net.regroup(m.net.groups)
    m.net.inflight += m.brains[X].declare_dead(P, m.net.now).messages
    assert _quiet_except(m, lambda x: False)
    m.net.inflight += late  # P's answer, delayed
    q = _quiet_except(m, lambda x: False, steps=500)
    assert q, "never quiet"
    assert not m.brains[X].succession.suspended, "suspended for ever with nobody to ask"


def _late_rejoin(m: SuccessionTeam, only_to: int | None) -> None:
    """Swarm seed 12592, in the core, up to the re-admission: UAV 1 dies in life 0 and the team takes
    its cells; it wakes, voids, asks to rejoin, and is killed for good while those questions are
    on their way; the survivors judge it gone (dead in life 0 already: nothing new). Then the
    questions arrive (only the one to `only_to`, when given; the others learn it by merging its
    view) and re-admit it in life 1."""
    m.setup(seed=3, n=4)
    m.crash(1, freeze=True)
    for o in (0, 2, 3):
        m.declare(o, 1)
    quiet(m)  # the takeover of life 0
    m.wake(1, restart=False)

    def rejoin(x: BrainMessage) -> bool:
        return isinstance(x, Resync) and x.src == 1 and x.voided is not None

    pump(m, lambda x: not rejoin(x))  # void, wait for "done"; the rejoin questions stay in flight
    assert any(rejoin(x) for x in m.net.inflight) and m.brains[1].succession.suspended
    m.crash(1, freeze=False)  # killed for good
    for o in (0, 2, 3):
        m.declare(o, 1)  # judged gone: already dead in life 0
    if only_to is not None:
        drop(m, lambda x: rejoin(x) and x.dst != only_to)
    pump(m, lambda x: True)  # the late questions, and the shares of the views they changed


@pytest.mark.parametrize("only_to", [None, 0])
def test_a_peer_judged_gone_then_readmitted_by_its_late_question_is_judged_again(only_to: int | None) -> None:
    """(`_late_rejoin`.) The re-admitted UAV 1 must leave `gone`, wherever the question arrived and
    wherever the view was merged, so that each host judges it again and it dies in life 1. Kept
    there, it was alive in every view and a survivor of every later round: the takeover of UAV 3,
    killed next, waited for its share for ever (556 cells without an owner, UAV 3 suspended)."""
    m = SuccessionTeam()
    _late_rejoin(m, only_to)
    for o in (0, 2, 3):
        succ = m.brains[o].succession
        assert succ.lives[1] == 1 and 1 not in succ.dead and 1 not in succ.gone, (o, succ.gone)
        m.declare(o, 1)  # the host judges it again (its token missing, silent): dead in life 1
        assert succ.dead == {1: 1}
    quiet(m)
    m.crash(3, freeze=False)
    for o in (0, 2):
        m.declare(o, 3)
    quiet(m)
    live = [m.brains[0], m.brains[2]]
    assert not any(b.succession.suspended for b in live)
    count = sum(b.region.astype(int) for b in live)
    assert int((count == 0).sum()) == 0 and count.max() == 1

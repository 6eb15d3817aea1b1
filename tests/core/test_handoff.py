"""The cell transition table (every legal row, every illegal pair) and the robust hand-off
(`uavsearch.protocols.handoff`) under duplicated, reordered, late and lost offers and acks: two protocol
objects over a hand-driven link, no network."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tests.helpers import answered, requested
from uavsearch.brain import Brain, GrantTimedOut, RegionChanged, Step
from uavsearch.methods import get_method
from uavsearch.model.params import SearchParams
from uavsearch.protocols.handoff import Handoff
from uavsearch.protocols.messages import BRAIN_MESSAGE_KINDS, RegionAck, RegionGrant, RegionRequest
from uavsearch.protocols.region import TRANSITIONS, Action, CellLedger, Input, Ownership, ProtocolError, rule
from uavsearch.protocols.retry import Backoff
from uavsearch.sim.scenes import generate_scene

BACKOFF = Backoff(rto=1.0, rto_max=4.0, budget=3)


def ledger_in(state: Ownership) -> CellLedger:
    """A 1x2 ledger whose cell (0, 0) reached `state` through legal transitions."""
    led = CellLedger(np.array([[state is not Ownership.NOT_MINE, False]]))
    if state is Ownership.OFFERED:
        led.apply([(0, 0)], Input.OFFER)
    assert led.state((0, 0)) is state
    return led


LEGAL = sorted(TRANSITIONS, key=lambda row: (int(row[0]), row[1].value))


@pytest.mark.parametrize(("state", "event"), LEGAL)
def test_every_legal_transition_moves_the_cell_and_r_k(state: Ownership, event: Input) -> None:
    led = ledger_in(state)
    action, nxt = TRANSITIONS[(state, event)]
    assert led.apply([(0, 0)], event) is action
    assert led.state((0, 0)) is nxt
    assert bool(led.region[0, 0]) == (nxt is Ownership.MINE)  # R_k is derived from the states
    assert led.state((0, 1)) is Ownership.NOT_MINE  # other cells untouched


ILLEGAL = [(s, e) for s, e in itertools.product(Ownership, Input) if (s, e) not in TRANSITIONS]


@pytest.mark.parametrize(("state", "event"), ILLEGAL)
def test_every_illegal_pair_raises_and_changes_nothing(state: Ownership, event: Input) -> None:
    led = ledger_in(state)
    led2 = CellLedger(np.array([[True, True]]))
    with pytest.raises(ProtocolError):
        rule(state, event)
    with pytest.raises(ProtocolError):
        led.apply([(0, 0)], event)
    assert led.state((0, 0)) is state
    if state is Ownership.MINE and event is not Input.OFFER:  # a batch is all or nothing
        led2.apply([(0, 1)], Input.OFFER)
        with pytest.raises(ProtocolError):
            led2.apply([(0, 0), (0, 1)], Input.YIELD)  # (0, 0) could, (0, 1) cannot
        assert led2.state((0, 0)) is Ownership.MINE


def test_paper_rows_are_the_original_two_and_region_is_read_only() -> None:
    assert rule(Ownership.MINE, "yield") == (Action.YIELD, Ownership.NOT_MINE)
    assert rule(Ownership.NOT_MINE, "adopt") == (Action.ADOPT, Ownership.MINE)
    with pytest.raises(ProtocolError, match="no transition"):
        rule(Ownership.MINE, "no-such-input")
    led = CellLedger(np.ones((2, 2), dtype=bool))
    with pytest.raises(ValueError):
        led.region[0, 0] = False  # only the table writes R_k
    with pytest.raises(ProtocolError, match="twice"):
        led.apply([(0, 0), (0, 0)], Input.YIELD)


# -- two Handoff objects over a hand-driven link ------------------------------------------------------
def pair() -> tuple[Handoff, Handoff]:
    """Owner 0 owns the left half of a 2x4 grid, requester 1 the right half."""
    mine = np.zeros((2, 4), dtype=bool)
    mine[:, :2] = True
    return Handoff(0, CellLedger(mine), BACKOFF, 5.0), Handoff(1, CellLedger(~mine), BACKOFF, 5.0)


def offer(owner: Handoff, cells: tuple[tuple[int, int], ...], nonce: int, now: float = 0.0) -> RegionGrant:
    g = RegionGrant(src=owner.uav, dst=1 - owner.uav, yielded=cells, records=(), nonce=nonce)
    return owner.offer(g, now)


def owners(*hs: Handoff) -> np.ndarray:
    return np.sum([h.ledger.region.astype(int) for h in hs], axis=0)


def test_offer_ack_release_and_duplicates_get_the_same_answer() -> None:
    o, r = pair()
    r.open_round([0], 1, [(0, 1), (1, 1)], now=0.0)
    off = offer(o, ((0, 1), (1, 1)), nonce=1)
    assert off.tid == 0 and off.epochs == (1, 1)
    assert o.ledger.state((0, 1)) is Ownership.OFFERED and owners(o, r).max() <= 1
    assert int((owners(o, r) == 0).sum()) == 2  # offered: owned by nobody, searched by nobody
    d = r.decide(off)
    assert d.accepted and d.fresh and r.ledger.state((0, 1)) is Ownership.MINE
    again = r.decide(off)  # a duplicate offer: the same answer, nothing moves
    assert again.accepted and not again.fresh
    ack = RegionAck(src=1, dst=0, tid=off.tid, accepted=True)
    settled = o.on_ack(ack)
    assert settled is not None and settled.action is Action.RELEASE and settled.cells == ((0, 1), (1, 1))
    assert o.ledger.state((0, 1)) is Ownership.NOT_MINE
    assert o.on_ack(ack) is None  # a duplicate ack changes nothing
    assert owners(o, r).min() == 1 and owners(o, r).max() == 1


def test_late_offer_after_the_grant_wait_is_rejected_and_reclaimed() -> None:
    o, r = pair()
    r.open_round([0], 1, [(0, 1)], now=0.0)
    off = offer(o, ((0, 1),), nonce=1)
    _, expired = r.on_timer(5.0, neighbours=[0])
    assert expired == [(0, 1)] and not r.awaiting()
    d = r.decide(off)
    assert not d.accepted and d.reason == "closed_nonce"
    settled = o.on_ack(RegionAck(src=1, dst=0, tid=off.tid, accepted=False))
    assert settled is not None and settled.action is Action.RECLAIM
    assert o.ledger.state((0, 1)) is Ownership.MINE and r.ledger.state((0, 1)) is Ownership.NOT_MINE
    assert not r.decide(off).accepted  # and every later copy gets the same "no"


def test_offers_for_rounds_never_sent_or_cells_not_asked_are_rejected() -> None:
    o, r = pair()
    assert r.decide(offer(o, ((0, 0),), nonce=7)).reason == "closed_nonce"
    r.open_round([0], 8, [(0, 1)], now=0.0)
    assert r.decide(offer(o, ((1, 0),), nonce=8)).reason == "unrequested_cell"
    assert owners(o, r).max() <= 1


def test_reordered_offers_of_two_rounds_are_both_decided_by_their_own_round() -> None:
    o, r = pair()
    r.open_round([0], 1, [(0, 1)], now=0.0)
    r.open_round([0], 2, [(1, 1)], now=1.0)
    first, second = offer(o, ((0, 1),), nonce=1), offer(o, ((1, 1),), nonce=2)
    assert r.decide(second).accepted and r.decide(first).accepted  # delivered in reverse order
    assert owners(o, r).max() == 1


def test_lost_acks_are_recovered_by_retransmission_within_the_budget() -> None:
    o, r = pair()
    r.open_round([0], 1, [(0, 1)], now=0.0)
    off = offer(o, ((0, 1),), nonce=1)
    assert r.decide(off).accepted  # ... and its ack is lost
    assert o.next_deadline() == 1.0
    sent, now = 0, 0.0
    while (t := o.next_deadline()) is not None:
        now = t
        resend, _ = o.on_timer(now, neighbours=[1])
        sent += len(resend)
        assert all(m == off for m in resend)  # the same offer, the same tid
    assert sent == BACKOFF.budget and now == pytest.approx(1 + 2 + 4)  # doubling, capped, then parked
    assert o.ledger.state((0, 1)) is Ownership.OFFERED  # parked: the cell is the requester's meanwhile
    o.heard_from(1, now=20.0)  # a new contact: a fresh budget, at once
    assert o.next_deadline() == 20.0
    (copy,), _ = o.on_timer(20.0, neighbours=[1])
    d = r.decide(copy)
    assert d.accepted and not d.fresh
    o.on_ack(RegionAck(src=1, dst=0, tid=copy.tid, accepted=True))
    assert o.next_deadline() is None and o.ledger.state((0, 1)) is Ownership.NOT_MINE


def test_no_retransmission_while_the_requester_is_away() -> None:
    o, _ = pair()
    offer(o, ((0, 1),), nonce=1)
    resend, _ = o.on_timer(1.0, neighbours=[])
    assert resend == [] and o.next_deadline() is None  # parked until the peer comes back


def test_duplicate_and_stale_requests_get_no_second_offer() -> None:
    o, _ = pair()
    req = RegionRequest(src=1, dst=0, position=(0.0, 3.0), cells=((0, 1),), nonce=3)
    fresh, dropped = o.fresh_requests([req, req])
    assert fresh == [req] and dropped == 1
    assert o.fresh_requests([req]) == ([], 1)
    older = req.model_copy(update={"nonce": 2})
    assert o.fresh_requests([older]) == ([], 1)


def test_offered_back_before_the_ack_arrives_adopts_and_drops_the_old_transfer() -> None:
    """(OFFERED, adopt): 0 offers c to 1; 1 adopts (its ack is delayed) and offers c back."""
    o, r = pair()
    c = (0, 1)
    r.open_round([0], 1, [c], now=0.0)
    first = offer(o, (c,), nonce=1)
    assert r.decide(first).accepted
    o.open_round([1], 1, [c], now=1.0)
    back = offer(r, (c,), nonce=1, now=1.0)
    assert back.epochs == (2,)
    assert o.decide(back).accepted  # epoch 2 > 1: the first offer must have been accepted
    assert o.ledger.state(c) is Ownership.MINE and r.ledger.state(c) is Ownership.OFFERED
    assert first.tid not in o.transfers  # nothing left to retransmit
    assert o.on_ack(RegionAck(src=1, dst=0, tid=first.tid, accepted=True)) is None  # the late ack
    assert o.ledger.state(c) is Ownership.MINE
    stale = first.model_copy(update={"nonce": 2})  # a replayed first offer in a later round
    r.open_round([0], 2, [c], now=2.0)
    d = r.decide(stale)  # tid decided before: the same answer as then, and nothing moves
    assert d.accepted and not d.fresh and r.ledger.state(c) is Ownership.OFFERED
    assert o.on_ack(RegionAck(src=1, dst=0, tid=first.tid, accepted=True)) is None
    assert owners(o, r).max() <= 1


def test_stale_epochs_are_rejected() -> None:
    o, r = pair()
    c = (0, 1)
    r.ledger.epoch[c] = 5  # r knows a later transfer of c than this offer
    r.open_round([0], 1, [c], now=0.0)
    d = r.decide(offer(o, (c,), nonce=1))
    assert not d.accepted and d.reason == "stale_epoch"


# -- through the brain's Step API ----------------------------------------------------------------------
def brains(protocol: str, seed: int = 3) -> list[Brain]:
    params = SearchParams(protocol=protocol, eps_d=0.01, l_max=40.0)
    spec = generate_scene("A", seed, params).mission_spec(params)
    team = [Brain(k, spec, get_method("proposed")) for k in range(params.n_uavs)]
    for b in team:
        b.set_neighbours({j.uav: j.position for j in team if j is not b}, now=0.0)
    return team


def request_round(team: list[Brain], k: int, now: float) -> list[RegionRequest]:
    b = team[k]
    b.belief[b.region] = np.minimum(b.belief[b.region], 0.005)  # deplete: chi_dep opens
    msgs = b.request_regions(now).messages
    assert msgs, "the depleted UAV asks its neighbours"
    return [m for m in msgs if isinstance(m, RegionRequest)]


def test_brain_robust_round_trip_reports_events_and_never_double_owns() -> None:
    team = brains("robust")
    for b in team:
        assert b.on_timer(0.0).messages == ()  # the contacts' DSF syncs: nothing to tell yet
    reqs = request_round(team, 0, now=0.0)
    assert team[0].awaiting_grants() and team[0].next_deadline() == pytest.approx(4.0)
    events: list[object] = []
    acks: list[object] = []
    for req in reqs:
        st = team[req.dst].handle(req, 0.1)
        events += st.notices
        for g in st.messages:
            assert isinstance(g, RegionGrant)
            reply = team[0].handle(g, 0.2)
            events += reply.notices
            acks += reply.messages
    assert not team[0].awaiting_grants()
    causes = [e.cause for e in events if isinstance(e, RegionChanged)]
    assert "yield" in causes and "adopt" in causes
    assert np.sum([b.region.astype(int) for b in team], axis=0).max() <= 1
    for ack in acks:
        assert isinstance(ack, RegionAck) and ack.accepted
        st = team[ack.dst].handle(ack, 0.3)
        assert [e.cause for e in st.notices if isinstance(e, RegionChanged)] == ["release"]
    assert np.sum([b.region.astype(int) for b in team], axis=0).min() == 1  # every cell owned, once
    assert all(b.next_deadline() is None for b in team)


def test_brain_robust_lost_grant_times_out_and_the_owner_reclaims() -> None:
    team = brains("robust")
    reqs = request_round(team, 0, now=0.0)
    offers = [g for req in reqs for g in team[req.dst].handle(req, 0.1).messages]
    yielded = sum(len(g.yielded) for g in offers if isinstance(g, RegionGrant))
    assert yielded > 0
    st = team[0].on_timer(4.0)  # every grant lost: the round closes
    assert {e.peer for e in st.notices if isinstance(e, GrantTimedOut)} == {r.dst for r in reqs}
    reclaimed = 0
    for owner in sorted({r.dst for r in reqs}):
        while (t := team[owner].next_deadline()) is not None:
            for g in team[owner].on_timer(t).messages:  # the retransmitted offers, now refused
                (ack,) = team[0].handle(g, t).messages
                assert isinstance(ack, RegionAck) and not ack.accepted
                ev = team[owner].handle(ack, t).notices
                reclaimed += sum(
                    len(e.cells) for e in ev if isinstance(e, RegionChanged) and e.cause == "reclaim"
                )
    assert reclaimed == yielded
    count = np.sum([b.region.astype(int) for b in team], axis=0)
    assert count.min() == 1 and count.max() == 1


def test_a_request_handled_as_a_message_equals_it_answered_in_a_batch() -> None:
    """The lockstep cycle answers each owner's requests as a batch (`answer_requests`), the agent
    runtime one message at a time (`handle`): for one request they give the same grant and the same
    regions, and paper grants get no acknowledgement."""
    a, b = brains("paper"), brains("paper")
    new = request_round(b, 0, now=0.0)
    a[0].belief[a[0].region] = np.minimum(a[0].belief[a[0].region], 0.005)
    old = requested(a[0])
    assert old == new
    for ra, rb in zip(old, new, strict=True):
        ga = answered(a[ra.dst], [ra])
        st = b[rb.dst].handle(rb, 0.0)
        assert isinstance(st, Step) and list(st.messages) == ga
        for g in ga:
            a[0].handle(g, 0.0)
            assert b[0].handle(g, 0.0).messages == ()  # paper grants get no ack
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.region, y.region)
        assert x.stats == y.stats
    assert all(y.next_deadline() is None for y in b)


def test_new_kinds_round_trip_and_paper_wire_forms_are_unchanged() -> None:
    from uavsearch.protocols.messages import DsfAck, DsfMessage, Record

    rec = Record(origin=1, seq=2, cell=(3, 4), z=1, pd=0.9, pf=0.03)
    paper_grant = RegionGrant(src=0, dst=1, yielded=((1, 2),), records=(rec,), nonce=3)
    assert set(paper_grant.to_wire()) == {"y", "r", "n"}
    assert set(DsfMessage(src=0, dst=1, hop=2, records=(rec,)).to_wire()) == {"h", "r"}
    msgs = [
        paper_grant.model_copy(update={"tid": 4, "epochs": (7,)}),
        RegionAck(src=1, dst=0, tid=4, accepted=False),
        DsfMessage(src=0, dst=1, mid=9, records=(rec,), ids=((2, 5), (3, 0))),
        DsfAck(src=1, dst=0, mids=(9, 10), want=((2, 5),)),
    ]
    for m in msgs:
        assert BRAIN_MESSAGE_KINDS[m.kind].from_wire(m.src, m.dst, m.to_wire()) == m  # type: ignore[attr-defined]
    assert DsfAck(src=1, dst=0, mids=(9,)).payload_bytes() <= 5
    with pytest.raises(ValueError):
        RegionGrant(src=0, dst=1, yielded=((1, 2),), records=(), tid=1, epochs=())

"""Robust DSF (`uavsearch.protocols.robust_dsf`): every positive record reaches every connected node
under loss, duplicates and contacts, with bounded retransmissions; and its ideal-delivery payload stays within
1.5x Algorithm 2's, in a small synchronous graph and over whole missions (Step-API driver)."""

from __future__ import annotations

import collections
import math
import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavsearch.brain import Brain, FlyTo
from uavsearch.methods import get_method
from uavsearch.model.params import SearchParams
from uavsearch.protocols.dsf import DsfNode, coalesce_round
from uavsearch.protocols.messages import BrainMessage, DsfAck, DsfMessage, Record, RegionRequest
from uavsearch.protocols.retry import Backoff
from uavsearch.protocols.robust_dsf import ReliableDsfNode
from uavsearch.sim.lockstep import neighbour_sets
from uavsearch.sim.metrics import Evaluator
from uavsearch.sim.scenes import MatchedSensor, generate_scene

D_COM = 15.0
BACKOFF = Backoff(rto=1.0, rto_max=8.0, budget=6)
Pos = tuple[float, float]


def rec(origin: int, seq: int) -> Record:
    return Record(origin=origin, seq=seq, cell=(seq % 7, origin), z=1, pd=0.9, pf=0.03)


class Net:
    """Robust nodes at fixed positions; a link where within D_COM; seeded loss; a virtual clock."""

    def __init__(self, pos: list[Pos], loss: float = 0.0, seed: int = 0) -> None:
        self.pos = pos
        self.nodes = [ReliableDsfNode(k, BACKOFF, D_COM) for k in range(len(pos))]
        self.rng = random.Random(seed)
        self.loss = loss
        self.now = 0.0
        self.bytes = 0
        self.heard: collections.Counter[int] = collections.Counter()  # messages received per node
        self.contacts = 0
        for k in range(len(pos)):
            for j in self.nbrs(k):
                self.nodes[k].contact(j, 0.0)
                self.contacts += 1

    def nbrs(self, k: int) -> dict[int, Pos]:
        return {j: p for j, p in enumerate(self.pos) if j != k and math.dist(p, self.pos[k]) <= D_COM}

    def deliver(self, msgs: list[DsfMessage | DsfAck]) -> None:
        while msgs:
            m = msgs.pop(0)
            self.bytes += m.payload_bytes()
            if self.rng.random() < self.loss:
                continue
            self.heard[m.dst] += 1
            node = self.nodes[m.dst]
            if isinstance(m, DsfAck):
                msgs += node.receive_ack(m, self.now)
            else:
                msgs += node.receive(m, self.nbrs(m.dst), self.now)[1]

    def run(self, max_steps: int = 10_000) -> None:
        """Flush everyone, then fire timers in time order until nothing is pending."""
        self.deliver([m for k, nd in enumerate(self.nodes) for m in nd.flush(self.nbrs(k), self.now)])
        for _ in range(max_steps):
            times = [t for nd in self.nodes if (t := nd.next_deadline()) is not None]
            if not times:
                return
            self.now = max(self.now, min(times))
            for k, nd in enumerate(self.nodes):
                if (t := nd.next_deadline()) is not None and t <= self.now:
                    self.deliver(list(nd.on_timer(self.nbrs(k), self.now)))
        raise AssertionError("timers never quiesced")

    def fresh_contact(self) -> None:
        for k, nd in enumerate(self.nodes):
            for j in self.nbrs(k):
                nd.contact(j, self.now)
                self.contacts += 1


def connected_positions(rng: random.Random, n: int) -> list[Pos]:
    """A random geometric graph grown so each node is within D_COM of an earlier one."""
    pos = [(0.0, 0.0)]
    while len(pos) < n:
        a = pos[rng.randrange(len(pos))]
        ang, r = rng.uniform(0, 2 * math.pi), rng.uniform(3.0, D_COM)
        pos.append((a[0] + r * math.cos(ang), a[1] + r * math.sin(ang)))
    return pos


def seed_records(
    rng: random.Random, nodes: list[ReliableDsfNode] | list[DsfNode], k: int
) -> set[tuple[int, int]]:
    ids = set()
    for s in range(k):
        o = rng.randrange(len(nodes))
        r = rec(o, s)
        nodes[o].add_local(r)
        ids.add(r.id)
    return ids


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(2, 7),
    k=st.integers(1, 6),
    loss=st.sampled_from([0.0, 0.1, 0.3, 0.6]),
    seed=st.integers(0, 10**6),
)
def test_every_record_reaches_every_connected_node_with_bounded_retransmissions(
    n: int, k: int, loss: float, seed: int
) -> None:
    rng = random.Random(seed)
    net = Net(connected_positions(rng, n), loss=loss, seed=seed)
    ids = seed_records(rng, net.nodes, k)
    net.run()
    retx = sum(nd.retransmissions for nd in net.nodes)
    # each retransmission spends budget that a contact or a received message granted
    assert retx <= BACKOFF.budget * (net.contacts + sum(net.heard.values()))
    if loss == 0.0:
        assert retx == 0
    net.loss = 0.0  # the network is now connected long enough: one more contact
    net.fresh_contact()
    net.run()
    for nd in net.nodes:
        assert set(nd.records) == ids
        assert all(not link.pending() for link in nd.links.values())


def test_duplicates_are_acknowledged_again_and_merged_once() -> None:
    a, b = ReliableDsfNode(0, BACKOFF, D_COM), ReliableDsfNode(1, BACKOFF, D_COM)
    a.add_local(rec(0, 0))
    (m,) = a.flush({1: (0.0, 0.0)}, 0.0)
    new1, out1 = b.receive(m, {0: (0.0, 0.0)}, 0.0)
    new2, out2 = b.receive(m, {0: (0.0, 0.0)}, 0.1)
    assert [r.id for r in new1] == [(0, 0)] and new2 == []
    ack = DsfAck(src=1, dst=0, mids=(m.mid,))
    assert out1 == out2 == [ack]
    assert a.receive_ack(ack, 0.2) == [] and a.receive_ack(ack, 0.3) == []
    assert a.next_deadline() is None and a.flush({1: (0.0, 0.0)}, 0.4) == []  # known held: never again


def test_a_returning_neighbour_pulls_what_it_missed_by_ids() -> None:
    """B was away while A learnt C's record: on contact A advertises the id, B pulls it."""
    a, b = ReliableDsfNode(0, BACKOFF, D_COM), ReliableDsfNode(1, BACKOFF, D_COM)
    r = rec(2, 5)
    a.receive(DsfMessage(src=2, dst=0, mid=0, records=(r,)), {}, 0.0)
    a.contact(1, 1.0)
    assert a.next_deadline() == 1.0
    (adv,) = a.on_timer({1}, 1.0)
    assert adv.records == () and adv.ids == (r.id,)
    _, (ack,) = b.receive(adv, {0: (0.0, 0.0)}, 1.0)
    assert isinstance(ack, DsfAck) and ack.want == (r.id,)
    (push,) = a.receive_ack(ack, 1.1)
    assert push.records == (r,)
    new, (ack2,) = b.receive(push, {0: (0.0, 0.0)}, 1.1)
    assert new == [r] and isinstance(ack2, DsfAck) and ack2.want == ()
    a.receive_ack(ack2, 1.2)
    assert a.next_deadline() is None and not a.links[1].pending()


def test_retransmissions_back_off_park_while_away_and_resume_on_contact() -> None:
    a = ReliableDsfNode(0, BACKOFF, D_COM)
    a.add_local(rec(0, 0))
    a.flush({1: (0.0, 0.0)}, 0.0)  # lost
    times = []
    while (t := a.next_deadline()) is not None:
        assert len(a.on_timer({1}, t)) == 1
        times.append(t)
    assert times == [1.0, 3.0, 7.0, 15.0, 23.0, 31.0]  # doubling to the 8 s cap, budget 6
    a.heard_from(1, 40.0)  # any message from the peer: a fresh budget, at once
    assert a.next_deadline() == 40.0
    assert a.on_timer(set(), 40.0) == [] and a.next_deadline() is None  # peer gone: parked, silent
    a.contact(1, 50.0)
    (m,) = a.on_timer({1}, 50.0)
    assert m.records == (rec(0, 0),)


def test_negative_records_are_refused_but_acknowledged() -> None:
    b = ReliableDsfNode(1, BACKOFF, D_COM)
    neg = Record(origin=0, seq=0, cell=(1, 1), z=0, pd=0.9, pf=0.03)
    new, out = b.receive(DsfMessage(src=0, dst=1, mid=3, records=(neg,)), {}, 0.0)
    assert new == [] and b.refused_negative == 1 and out == [DsfAck(src=1, dst=0, mids=(3,))]


# -- payload against Algorithm 2 under ideal delivery -------------------------------------------------
def paper_session_bytes(pos: list[Pos], seed: int, k: int) -> tuple[int, list[DsfNode]]:
    adj = {
        i: {j for j, q in enumerate(pos) if j != i and math.dist(p, q) <= D_COM} for i, p in enumerate(pos)
    }
    nodes = [DsfNode(i, hop_budget=len(pos)) for i in range(len(pos))]
    seed_records(random.Random(seed), nodes, k)
    wave = [m for nd in nodes for m in nd.flush(adj[nd.uav])]
    total = 0
    while wave:
        total += sum(m.payload_bytes() for m in wave)
        nxt = [f for m in wave for f in nodes[m.dst].receive(m, adj[m.dst])[1]]
        wave = coalesce_round(nxt)
    return total, nodes


@pytest.mark.parametrize("seed", range(8))
def test_ideal_delivery_payload_within_1_5x_of_algorithm_2_in_a_small_synchronous_graph(seed: int) -> None:
    rng = random.Random(seed)
    pos = connected_positions(rng, 4 + seed % 3)
    paper, pnodes = paper_session_bytes(pos, seed, 8)
    net = Net(pos)
    ids = seed_records(random.Random(seed), net.nodes, 8)
    net.run()
    assert all(set(nd.records) == ids for nd in net.nodes)
    assert all(set(nd.records) == ids for nd in pnodes)  # N_r = n: Algorithm 2 reaches everyone too
    assert net.bytes <= 1.5 * paper, (net.bytes, paper)


class SyncMission:
    """The lockstep cycle on the Step API: ideal delivery, timers fired in time order."""

    def __init__(self, seed: int, protocol: str) -> None:
        self.p = p = SearchParams(protocol=protocol)  # type: ignore[arg-type]
        scene = generate_scene("A", seed, p)
        self.team = [Brain(k, scene.mission_spec(p), get_method("proposed")) for k in range(p.n_uavs)]
        self.sensor = MatchedSensor(scene, p)
        self.ev = Evaluator(scene.truth.targets, scene.grid_size, p.coverage_stop)
        self.sent: collections.Counter[str] = collections.Counter()
        self.now = 0.0

    def deliver(self, msgs: list[BrainMessage]) -> None:
        while msgs:
            for m in msgs:
                self.sent[m.kind] += m.payload_bytes()
            nxt = [r for m in msgs for r in self.team[m.dst].handle(m, self.now).messages]
            dsf = coalesce_round(m for m in nxt if isinstance(m, DsfMessage))  # as the lockstep rounds
            msgs = [*dsf, *(m for m in nxt if not isinstance(m, DsfMessage))]

    def timers(self) -> None:
        while due := [b for b in self.team if (t := b.next_deadline()) is not None and t <= self.now]:
            self.deliver([m for b in due for m in b.on_timer(self.now).messages])

    def detect(self) -> None:
        while not self.ev.ended:
            senses = [(b, s) for b in self.team if (s := b.next_sense()) is not None]
            if not senses:
                return
            for b, s in senses:
                if self.ev.ended:
                    return
                z = self.sensor.sense(b.uav, s.cell, b.position)
                b.observe(s.cell, z)
                self.now += self.p.tau_s
                self.ev.on_sense(b.uav, s.cell, z)

    def cycle(self) -> bool:
        """One Algorithm 3 cycle for the team; False when the mission is over."""
        self.detect()
        if self.ev.ended:
            return False
        team, now = self.team, self.now
        for b, nb in zip(team, neighbour_sets([b.position for b in team], self.p.d_com), strict=True):
            b.set_neighbours(nb, now)
        self.deliver([m for b in team for m in b.flush(now).messages])
        by_owner: dict[int, list[RegionRequest]] = collections.defaultdict(list)
        for r in (r for b in team for r in b.request_regions(now).messages):
            assert isinstance(r, RegionRequest)
            self.sent[r.kind] += r.payload_bytes()
            by_owner[r.dst].append(r)
        self.deliver(
            [g for o, rs in sorted(by_owner.items()) for g in team[o].answer_requests(rs, now).messages]
        )
        moves = [(b, a) for b in team if isinstance(a := b.plan(), FlyTo)]
        for b, a in moves:
            self.now += a.distance / self.p.v_max
            b.arrived(a.target, a.heading)
        self.timers()
        return bool(moves)

    def coverage(self) -> float:
        """Share of (UAV, positive record) pairs held, as the lockstep simulator reports it."""
        held = {rid for b in self.team for rid, r in b.flooded.items() if r.origin == b.uav}
        if not held:
            return 1.0
        return sum(len(held & b.flooded.keys()) for b in self.team) / (len(self.team) * len(held))


def mission(seed: int, protocol: str) -> tuple[collections.Counter[str], float, list[Brain]]:
    m = SyncMission(seed, protocol)
    for _ in range(500):
        if not m.cycle():
            break
    return m.sent, m.coverage(), m.team


def owners(team: list[Brain]) -> np.ndarray:
    return np.sum([b.region.astype(int) for b in team], axis=0)


def test_mission_payload_within_1_5x_of_the_paper_protocol_and_regions_stay_a_partition() -> None:
    tot = {"paper": collections.Counter[str](), "robust": collections.Counter[str]()}
    cov: dict[str, list[float]] = {"paper": [], "robust": []}
    for seed in (1, 2, 3):
        for proto in ("paper", "robust"):
            sent, c, team = mission(seed, proto)
            tot[proto].update(sent)
            cov[proto].append(c)
            count = owners(team)
            assert count.max() == 1 and (proto == "paper" or count.min() == 1)
    dsf = {k: v["dsf"] + v["dsf_ack"] for k, v in tot.items()}
    assert dsf["robust"] <= 1.5 * dsf["paper"], dsf
    assert sum(tot["robust"].values()) <= 1.5 * sum(tot["paper"].values())
    assert sum(cov["robust"]) >= sum(cov["paper"])  # and it spreads more of the records

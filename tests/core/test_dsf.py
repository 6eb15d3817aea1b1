"""DSF (Algorithm 2, Remark 2): finite-time event-set consensus within diameter-many rounds, and not
with a short round budget."""

from __future__ import annotations

import random

from hypothesis import given, settings
from hypothesis import strategies as st

from uavsearch.protocols.dsf import DsfNode, coalesce_round
from uavsearch.protocols.messages import DsfMessage, Record


def _random_connected_graph(rng: random.Random, n: int, extra: int) -> dict[int, set[int]]:
    adj: dict[int, set[int]] = {i: set() for i in range(n)}
    for i in range(1, n):  # random spanning tree
        j = rng.randrange(i)
        adj[i].add(j)
        adj[j].add(i)
    for _ in range(extra):
        a, b = rng.sample(range(n), 2)
        adj[a].add(b)
        adj[b].add(a)
    return adj


def _diameter(adj: dict[int, set[int]]) -> int:
    best = 0
    for s in adj:
        dist = {s: 0}
        frontier = [s]
        while frontier:
            nxt = []
            for u in frontier:
                for v in adj[u]:
                    if v not in dist:
                        dist[v] = dist[u] + 1
                        nxt.append(v)
            frontier = nxt
        best = max(best, max(dist.values()))
    return best


def _session(nodes: list[DsfNode], adj: dict[int, set[int]]) -> tuple[int, int]:
    """One synchronous session: wave r delivers round r's messages. Returns (rounds, messages)."""
    wave: list[DsfMessage] = [m for nd in nodes for m in nd.flush(adj[nd.uav])]
    rounds = msgs = 0
    crossed: set[tuple[int, int, tuple[int, int]]] = set()
    while wave:
        rounds += 1
        msgs += len(wave)
        nxt: list[DsfMessage] = []
        for m in wave:
            assert m.dst in adj[m.src], "DSF sent to a non-neighbour"
            for r in m.records:  # per-neighbour histories: a record crosses a directed link once
                assert (m.src, m.dst, r.id) not in crossed
                crossed.add((m.src, m.dst, r.id))
            _, fwd = nodes[m.dst].receive(m, adj[m.dst])
            nxt.extend(fwd)
        wave = coalesce_round(nxt)
    return rounds, msgs


def _seed_events(rng: random.Random, nodes: list[DsfNode], k: int) -> set[tuple[int, int]]:
    ids = set()
    for s in range(k):
        o = rng.randrange(len(nodes))
        rec = Record(origin=o, seq=s, cell=(rng.randrange(20), rng.randrange(20)), z=1, pd=0.9, pf=0.03)
        nodes[o].add_local(rec)
        ids.add(rec.id)
    return ids


@settings(max_examples=60, deadline=None)
@given(n=st.integers(2, 9), extra=st.integers(0, 6), k=st.integers(1, 6), seed=st.integers(0, 10**6))
def test_dsf_consensus_within_diameter_rounds(n, extra, k, seed) -> None:
    rng = random.Random(seed)
    adj = _random_connected_graph(rng, n, extra)
    diam = _diameter(adj)
    nodes = [DsfNode(i, hop_budget=diam) for i in range(n)]
    ids = _seed_events(rng, nodes, k)
    rounds, msgs = _session(nodes, adj)
    for nd in nodes:
        assert set(nd.records) == ids
    assert rounds <= diam
    edges = sum(len(v) for v in adj.values()) // 2
    assert msgs <= 2 * diam * edges  # Table 2: at most two directed messages per link and round


@settings(max_examples=40, deadline=None)
@given(n=st.integers(4, 10), budget_short=st.integers(1, 2), seed=st.integers(0, 10**6))
def test_dsf_short_budget_does_not_reach_the_far_end_in_one_session(n, budget_short, seed) -> None:
    adj = {i: {j for j in (i - 1, i + 1) if 0 <= j < n} for i in range(n)}  # a path, diameter n-1
    budget = min(budget_short, n - 2)
    nodes = [DsfNode(i, hop_budget=budget) for i in range(n)]
    rec = Record(origin=0, seq=0, cell=(1, 1), z=1, pd=0.9, pf=0.03)
    nodes[0].add_local(rec)
    _session(nodes, adj)
    assert rec.id in nodes[budget].records
    assert rec.id not in nodes[budget + 1].records
    # the record waits as an innovation at the last node it reached; later sessions carry it on
    assert rec.id in nodes[budget].innovations
    for _ in range(n):
        _session(nodes, adj)
    assert all(rec.id in nd.records for nd in nodes)


def test_dsf_no_neighbours_keeps_innovations() -> None:
    nd = DsfNode(0, hop_budget=2)
    rec = Record(origin=0, seq=0, cell=(1, 1), z=1, pd=0.9, pf=0.03)
    nd.add_local(rec)
    assert nd.flush([]) == [] and not nd.triggered([])
    assert nd.triggered([1])
    msgs = nd.flush([1])
    assert len(msgs) == 1 and msgs[0].records == (rec,) and msgs[0].hop == 1
    assert nd.flush([1]) == []  # nothing new: the trigger (28) is off

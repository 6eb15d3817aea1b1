"""Responsibility regions (section 5.2.2, Theorem 3): regions stay pairwise disjoint under random
negotiation sequences, with and without lost grants, and the tie-break (46)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from tests.helpers import answered, requested
from uavsearch.brain import Brain, MissionSpec
from uavsearch.methods import get_method
from uavsearch.model.params import SearchParams
from uavsearch.protocols.messages import RegionRequest
from uavsearch.protocols.region import Ownership, ProtocolError, resolve_requests, transition

GRID = (14, 12)


class Negotiation(RuleBasedStateMachine):
    @initialize(seed=st.integers(0, 10**6), k=st.integers(2, 5))
    def setup(self, seed: int, k: int) -> None:
        self.rng = np.random.default_rng(seed)
        params = SearchParams(grid_size=GRID, n_uavs=k, eps_d=0.3, l_max=30, d_com=100)
        starts = tuple(
            (float(self.rng.integers(GRID[0])), float(self.rng.integers(GRID[1]))) for _ in range(k)
        )
        prior = self.rng.uniform(0.0, 1.0, size=GRID)
        spec = MissionSpec(params=params, prior=prior, starts=starts, headings=(0.0,) * k)
        self.brains = [Brain(i, spec, get_method("proposed")) for i in range(k)]
        self.lost = 0
        self.moved = 0
        self.neigh = {i: {j: self.brains[j].position for j in range(k) if j != i} for i in range(k)}
        for b in self.brains:
            b.set_neighbours(self.neigh[b.uav])

    @rule(uav=st.integers(0, 4), frac=st.floats(0.0, 1.0))
    def inspect_some(self, uav: int, frac: float) -> None:
        b = self.brains[uav % len(self.brains)]
        ci, cj = np.nonzero(b.region & ~b.inspected)
        for i, j in zip(ci, cj, strict=True):
            if self.rng.uniform() < frac:
                b.inspected[i, j] = True

    @rule(uav=st.integers(0, 4))
    def deplete(self, uav: int) -> None:
        """Local high-value cells exhausted: chi_dep opens."""
        b = self.brains[uav % len(self.brains)]
        b.belief[b.region] = np.minimum(b.belief[b.region], 0.1)

    @rule(drop=st.floats(0.0, 1.0), links=st.integers(0, 2**20))
    def negotiate(self, drop: float, links: int) -> None:
        k = len(self.brains)
        for b in self.brains:  # a random communication graph this round
            b.set_neighbours({j: p for j, p in self.neigh[b.uav].items() if (links >> (b.uav * k + j)) & 1})
        reqs = [r for b in self.brains for r in requested(b)]
        by_owner: dict[int, list[RegionRequest]] = {}
        for r in reqs:
            by_owner.setdefault(r.dst, []).append(r)
        grants = [g for o, rs in sorted(by_owner.items()) for g in answered(self.brains[o], rs)]
        self.assert_disjoint()  # yields leave the owner before any grant arrives
        for g in grants:
            if self.rng.uniform() < drop:
                self.lost += len(g.yielded)
                continue
            self.brains[g.dst].handle(g, 0.0)
            self.moved += len(g.yielded)

    def assert_disjoint(self) -> None:
        owners = sum(b.region.astype(int) for b in self.brains)
        assert owners.max() <= 1

    @invariant()
    def disjoint_and_only_lost_cells_orphaned(self) -> None:
        if not hasattr(self, "brains"):
            return
        owners = sum(b.region.astype(int) for b in self.brains)
        assert owners.max() <= 1
        assert int((owners == 0).sum()) == self.lost  # with no loss, nothing is orphaned


TestNegotiation = Negotiation.TestCase
TestNegotiation.settings = settings(max_examples=40, stateful_step_count=15, deadline=None)


def test_tie_break_nearest_then_lowest_index() -> None:
    region = np.zeros((6, 6), dtype=bool)
    region[2:4, 2:4] = True
    inspected = np.zeros((6, 6), dtype=bool)
    reqs = [
        RegionRequest(src=3, dst=0, position=(0.0, 2.0), cells=((2, 2), (3, 3)), nonce=1),
        RegionRequest(src=1, dst=0, position=(4.0, 2.0), cells=((2, 2), (3, 3)), nonce=1),
        RegionRequest(src=2, dst=0, position=(2.0, 0.0), cells=((2, 2),), nonce=1),
    ]
    grants = {g.dst: g for g in resolve_requests(0, reqs, region, inspected, {})}
    # (2,2): UAVs 3, 1 and 2 are all at distance 2: the lowest index wins; (3,3): UAV 1 is nearest
    assert set(grants[1].yielded) == {(2, 2), (3, 3)}
    assert grants[2].yielded == () and grants[3].yielded == ()


def test_inspected_requested_cells_return_records_not_ownership() -> None:
    from uavsearch.protocols.messages import Record

    region = np.ones((3, 3), dtype=bool)
    inspected = np.zeros((3, 3), dtype=bool)
    inspected[1, 1] = True
    rec = Record(origin=0, seq=4, cell=(1, 1), z=0, pd=0.97, pf=0.03)
    (g,) = resolve_requests(
        0,
        [RegionRequest(src=1, dst=0, position=(0, 0), cells=((1, 1), (0, 1)))],
        region,
        inspected,
        {(1, 1): [rec]},
    )
    assert g.yielded == ((0, 1),) and g.records == (rec,)


def test_transition_table_refuses_illegal_moves() -> None:
    assert transition(Ownership.MINE, "yield") is Ownership.NOT_MINE
    with pytest.raises(ProtocolError):
        transition(Ownership.MINE, "adopt")
    with pytest.raises(ProtocolError):
        transition(Ownership.NOT_MINE, "yield")


def test_negotiation_machine_really_transfers_cells() -> None:
    """Guard against a vacuous Theorem 3 test: a fixed sequence of the machine's rules moves cells."""
    m = Negotiation()
    m.setup(seed=7, k=3)
    m.deplete(uav=0)
    m.negotiate(drop=0.0, links=2**20 - 1)
    assert m.moved > 0
    m.disjoint_and_only_lost_cells_orphaned()
    m.teardown()

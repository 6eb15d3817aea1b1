"""Several brains over a fake link that delivers, drops, duplicates and reorders messages
(hypothesis stateful, no network). Invariants after every step: no cell has two owners, every
UAV's record set only grows, beliefs stay in [0, 1], and no fault raises out of a brain."""

from __future__ import annotations

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from tests.helpers import answered, deliver, flushed, requested
from uavsearch.brain import Brain, FlyTo
from uavsearch.methods import get_method
from uavsearch.model.params import SearchParams
from uavsearch.protocols.messages import BrainMessage
from uavsearch.sim.scenes import MatchedSensor, generate_scene


class FaultyTeam(RuleBasedStateMachine):
    @initialize(seed=st.integers(0, 200), method=st.sampled_from(["proposed", "static-voronoi", "no-dsf"]))
    def setup(self, seed: int, method: str) -> None:
        self.params = SearchParams()
        self.scene = generate_scene("B", seed, self.params)
        spec = self.scene.mission_spec(self.params)
        self.brains = [Brain(k, spec, get_method(method)) for k in range(4)]
        self.sensor = MatchedSensor(self.scene, self.params)
        self.inflight: list[BrainMessage] = []
        self.seen = [0] * 4
        self.rng = np.random.default_rng(seed)
        self._neighbours()

    def _neighbours(self) -> None:
        pos = [b.position for b in self.brains]
        for b in self.brains:
            b.set_neighbours(
                {
                    j: p
                    for j, p in enumerate(pos)
                    if j != b.uav and np.hypot(*np.subtract(p, b.position)) <= self.params.d_com
                }
            )

    @rule(uav=st.integers(0, 3), steps=st.integers(1, 30))
    def sense(self, uav: int, steps: int) -> None:
        b = self.brains[uav]
        for _ in range(steps):
            s = b.next_sense()
            if s is None:
                break
            b.observe(s.cell, self.sensor.sense(uav, s.cell, b.position))

    @rule(uav=st.integers(0, 3))
    def communicate_and_move(self, uav: int) -> None:
        b = self.brains[uav]
        if b.next_sense() is not None:
            return
        self.inflight += flushed(b)
        self.inflight += requested(b)
        act = b.plan()
        if isinstance(act, FlyTo):
            b.arrived(act.target, act.heading)
            self._neighbours()

    @precondition(lambda self: bool(getattr(self, "inflight", None)))
    @rule(
        pick=st.integers(0, 10**6),
        fate=st.sampled_from(["deliver", "deliver", "drop", "duplicate"]),
    )
    def network(self, pick: int, fate: str) -> None:
        msg = self.inflight.pop(pick % len(self.inflight))  # any order: reordering
        if fate == "drop":
            return
        if fate == "duplicate":
            self.inflight.append(msg)
        self.inflight += deliver(self.brains[msg.dst], msg)

    @invariant()
    def safe(self) -> None:
        if not hasattr(self, "brains"):
            return
        owners = sum(b.region.astype(int) for b in self.brains)
        assert owners.max() <= 1
        for k, b in enumerate(self.brains):
            assert len(b.records) >= self.seen[k]
            self.seen[k] = len(b.records)
            assert np.all((b.belief >= 0) & (b.belief <= 1))
            # every sensed cell was in the UAV's own region when sensed, so rho_rev stays 0
        sensed_by: dict[tuple[int, int], set[int]] = {}
        for b in self.brains:
            for r in b.records.values():
                if r.origin == b.uav:
                    sensed_by.setdefault(r.cell, set()).add(b.uav)
        assert all(len(s) == 1 for s in sensed_by.values())


TestFaultyTeam = FaultyTeam.TestCase
TestFaultyTeam.settings = settings(max_examples=25, stateful_step_count=40, deadline=None)


def test_cell_under_the_sensor_is_never_yielded() -> None:
    """An asynchronous owner answers requests while sensing: the committed cell stays its own."""
    from uavsearch.protocols.messages import RegionRequest

    params = SearchParams()
    scene = generate_scene("A", 11, params)
    spec = scene.mission_spec(params)
    b = Brain(0, spec, get_method("proposed"))
    s = b.next_sense()
    assert s is not None and b.next_sense() == s  # committed until observed
    other = 1
    req = RegionRequest(
        src=other, dst=0, position=(float(s.cell[0]), float(s.cell[1])), cells=(s.cell,), nonce=1
    )
    (g,) = answered(b, [req])
    assert g.yielded == () and b.region[s.cell]
    b.observe(s.cell, 0)
    assert b.next_sense() != s


def test_bad_peer_messages_are_dropped_and_counted_not_raised() -> None:
    """A peer's cell off the grid (which would index outside the numba kernel), a negative record
    in a DSF message, or an unsolicited grant are refused, counted, and change nothing."""
    import pytest
    from pydantic import ValidationError

    from uavsearch.protocols.messages import DsfMessage, Record, RegionGrant, RegionRequest

    params = SearchParams()
    spec = generate_scene("A", 11, params).mission_spec(params)
    b = Brain(0, spec, get_method("proposed"))
    b.set_neighbours({1: (0.0, 0.0)})
    before = b.belief.copy()
    far = Record(origin=1, seq=0, cell=(100000, 100000), z=1, pd=0.9, pf=0.03)
    neg = Record(origin=1, seq=1, cell=(-1, -1), z=1, pd=0.9, pf=0.03)
    assert deliver(b, DsfMessage(src=1, dst=0, hop=1, records=(far,))) == []
    assert deliver(b, DsfMessage(src=1, dst=0, hop=1, records=(neg,))) == []
    assert deliver(b, RegionRequest(src=1, dst=0, position=(0.0, 0.0), cells=((40, 0),))) == []
    assert deliver(b, RegionGrant(src=1, dst=0, yielded=((39, 39),), records=())) == []
    assert b.stats.rejected == {"cell_outside_grid": 3, "unsolicited_grant": 1}
    z0 = Record(origin=1, seq=2, cell=(5, 5), z=0, pd=0.9, pf=0.03)
    assert deliver(b, DsfMessage(src=1, dst=0, hop=1, records=(z0,))) == []
    assert b.dsf.node.refused_negative == 1 and not b.records and not b.inspected.any()
    np.testing.assert_array_equal(b.belief, before)
    with pytest.raises(ValidationError, match="pf"):
        Record(origin=1, seq=3, cell=(5, 5), z=1, pd=0.0, pf=0.0)
    with pytest.raises(ValidationError):
        RegionRequest(src=1, dst=0, position=(float("nan"), 0.0), cells=())


def test_records_from_strangers_and_grants_not_asked_for_change_nothing() -> None:
    """A record whose origin is no UAV of the mission, a message from no UAV of the mission or from
    this UAV's own id, a grant that yields a cell not asked for or already owned: refused, counted,
    and the round stays open for the owner's real grant."""
    from uavsearch.protocols.messages import DsfMessage, Record, RegionGrant

    params = SearchParams()
    spec = generate_scene("A", 11, params).mission_spec(params)
    b = Brain(0, spec, get_method("proposed"))
    before = b.belief.copy()
    stranger = Record(origin=7, seq=0, cell=(5, 5), z=1, pd=0.9, pf=0.03)
    assert deliver(b, DsfMessage(src=1, dst=0, hop=1, records=(stranger,))) == []
    mine = Record(origin=1, seq=0, cell=(5, 5), z=1, pd=0.9, pf=0.03)
    assert deliver(b, DsfMessage(src=9, dst=0, hop=1, records=(mine,))) == []
    assert deliver(b, DsfMessage(src=0, dst=0, hop=1, records=(mine,))) == []
    np.testing.assert_array_equal(b.belief, before)
    # an open round with UAV 1, then a forged grant for it that yields what was not asked
    b.set_neighbours({1: spec.starts[1]})
    b.negotiation.open_rounds[(1, 5)] = ((10, 10),)
    owned = next(tuple(int(x) for x in c) for c in np.argwhere(b.region))
    assert deliver(b, RegionGrant(src=1, dst=0, nonce=5, yielded=((11, 11),), records=())) == []
    assert deliver(b, RegionGrant(src=1, dst=0, nonce=5, yielded=(owned,), records=())) == []
    b.negotiation.open_rounds[(1, 5)] = ((10, 10), owned)
    assert deliver(b, RegionGrant(src=1, dst=0, nonce=5, yielded=(owned,), records=())) == []
    assert (1, 5) in b.negotiation.open_rounds and not b.region[10, 10]
    assert b.stats.rejected == {
        "unknown_origin": 1, "unknown_sender": 2, "unrequested_cell": 2, "granted_owned_cell": 1,
    }  # fmt: skip
    owner_of = int(spec.initial_owner[10, 10])
    assert owner_of != 0
    assert deliver(b, RegionGrant(src=1, dst=0, nonce=5, yielded=((10, 10),), records=())) == []
    assert b.region[10, 10] and (1, 5) not in b.negotiation.open_rounds  # the real grant still lands

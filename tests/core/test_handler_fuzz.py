"""Fuzzing every brain handler (hypothesis): well-formed messages with arbitrary contents, from any
sender to any destination, to a brain of each method. Nothing is ever raised into the host, and a
message the brain refuses changes nothing of its state."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uavsearch.brain import Brain, make_brain
from uavsearch.model.params import SearchParams
from uavsearch.protocols.messages import (
    AuctionBids,
    BeliefShare,
    DsfMessage,
    Record,
    RegionGrant,
    RegionRequest,
)
from uavsearch.sim.scenes import generate_scene

PARAMS = SearchParams()
SPEC = generate_scene("A", 7, PARAMS).mission_spec(PARAMS)
ids = st.integers(0, 12)  # UAV ids, some beyond the team of 4
cells = st.tuples(st.integers(-3, 45), st.integers(-3, 45))
records = st.builds(
    Record, origin=ids, seq=st.integers(0, 10**6), cell=cells, z=st.sampled_from([0, 1]),
    pd=st.floats(0.01, 1.0), pf=st.floats(0.001, 0.5),
)  # fmt: skip
few_records = st.lists(records, max_size=4).map(tuple)
few_cells = st.lists(cells, max_size=4, unique=True).map(tuple)
points = st.tuples(st.floats(-5, 45), st.floats(-5, 45))
messages = st.one_of(
    st.builds(DsfMessage, src=ids, dst=ids, hop=st.integers(1, 5), records=few_records),
    st.builds(
        RegionRequest, src=ids, dst=ids, position=points, cells=few_cells, nonce=st.integers(0, 50),
    ),
    st.builds(
        RegionGrant, src=ids, dst=ids, nonce=st.integers(0, 50), yielded=few_cells, records=few_records,
    ),
    st.builds(
        AuctionBids, src=ids, dst=ids,
        claims=st.lists(st.tuples(st.integers(0, 40), ids, st.floats(0, 10)), max_size=4).map(tuple),
        done=st.lists(st.integers(0, 40), max_size=4).map(tuple),
    ),
    st.builds(
        BeliefShare, src=ids, dst=ids, step=st.integers(0, 100), shape=st.just((40, 40)),
        values=st.just(tuple([0.01] * 1600)), path=st.lists(points, max_size=3).map(tuple),
    ),
)  # fmt: skip


def _state(b: Brain) -> tuple:
    return (b.belief.copy(), b.inspected.copy(), b.region.copy(), len(b.records), dict(b.flooded))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    method=st.sampled_from(["proposed", "static-voronoi", "hollinger", "hou", "global-greedy"]),
    batch=st.lists(messages, min_size=1, max_size=6),
)
def test_no_message_raises_and_a_refused_one_changes_nothing(method: str, batch: list) -> None:
    b = make_brain(0, SPEC, method)
    b.set_neighbours({1: SPEC.starts[1], 2: SPEC.starts[2]})
    for msg in batch:
        before = _state(b)
        rejected = sum(b.stats.rejected.values())
        b.handle(msg, 1.0)  # never raises
        if sum(b.stats.rejected.values()) > rejected:
            after = _state(b)
            for x, y in zip(before[:3], after[:3], strict=True):
                np.testing.assert_array_equal(x, y)
            assert before[3:] == after[3:]

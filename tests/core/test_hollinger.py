"""Hollinger-TRO (`uavsearch.methods.hollinger`): the min-fused "not yet found" map, the map and path
exchange, implicit coordination, one lattice step per cycle, and a whole deterministic trial."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tests.helpers import deliver, flushed
from uavsearch.brain import Brain, FlyTo, Loiter, MissionSpec, make_brain
from uavsearch.methods import get_method
from uavsearch.methods.hollinger import HollingerPlanner, fuse_min, negative_update
from uavsearch.model.params import SearchParams
from uavsearch.protocols.messages import BeliefShare
from uavsearch.sim.lockstep import Trace, run_trial
from uavsearch.sim.scenes import generate_scene

G = (20, 20)
PARAMS = SearchParams(grid_size=G, n_uavs=2)
HOLLINGER = get_method("hollinger")


def _spec(
    prior: np.ndarray | None = None, starts=((5.0, 5.0), (8.0, 5.0)), headings=(0.0, 0.0)
) -> MissionSpec:
    prior = np.full(G, 0.02) if prior is None else prior
    return MissionSpec(params=PARAMS, prior=prior, starts=tuple(starts), headings=tuple(headings))


def _sense_all(b: Brain, z: int = 0) -> None:
    while (s := b.next_sense()) is not None:
        b.observe(s.cell, z)


def _share(src: int, dst: int, values: np.ndarray, path=(), step: int = 0) -> BeliefShare:
    return BeliefShare(
        src=src, dst=dst, step=step, shape=values.shape, values=tuple(values.ravel().tolist()), path=path
    )


maps = arrays(np.float64, G, elements=st.floats(0.0, 1.0))


@settings(max_examples=40, deadline=None)
@given(maps, maps)
def test_fused_map_is_never_above_either_input(a: np.ndarray, b: np.ndarray) -> None:
    f = fuse_min(a, b)
    assert np.all(f <= a) and np.all(f <= b)
    brain = make_brain(0, _spec(prior=a), HOLLINGER)
    assert deliver(brain, _share(1, 0, b)) == []
    assert np.array_equal(brain.belief, f)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(0.001, 0.5))
def test_a_negative_never_raises_the_map(u: float, pd: float, pf: float) -> None:
    v = negative_update(u, pd, pf)
    assert 0.0 <= v <= u


def test_a_positive_is_a_capture_without_a_repeat_and_sensing_ignores_regions() -> None:
    b = make_brain(0, _spec(), HOLLINGER)
    s = b.next_sense()
    assert s is not None
    b.observe(s.cell, 1)
    assert b.belief[s.cell] == 0.0
    nxt = b.next_sense()
    assert nxt is None or (nxt.attempt == 0 and nxt.cell != s.cell)  # no confirmation repeat
    _sense_all(b)
    fi, fj = b.detection.fov
    assert b.inspected[fi, fj].all()  # every visible cell, the other UAV's Voronoi cells included
    assert (~b.region[fi, fj]).any()


@pytest.mark.parametrize(
    ("msg", "reason"),
    [
        (_share(1, 0, np.full((4, 5), 0.1)), "belief_shape"),
        (_share(1, 0, np.full(G, 0.1), path=((3.0, 3.0), (25.0, 3.0))), "path_off_grid"),
        (_share(1, 0, np.full(G, 0.1), path=((-1.0, 3.0),)), "path_off_grid"),
        (_share(0, 0, np.full(G, 0.1)), "unknown_sender"),
    ],
)
def test_a_bad_belief_share_is_dropped_and_counted(msg: BeliefShare, reason: str) -> None:
    b = make_brain(0, _spec(), HOLLINGER)
    before = b.belief.copy()
    assert deliver(b, msg) == []
    assert b.stats.rejected == {reason: 1}
    assert np.array_equal(b.belief, before)
    assert b.planner.deferred_paths() == []


def test_two_uavs_in_range_exchange_maps_once_per_cycle() -> None:
    spec = _spec()
    brains = [make_brain(k, spec, HOLLINGER) for k in range(2)]
    assert all(isinstance(b.planner, HollingerPlanner) for b in brains)
    for cycle in range(3):
        for b in brains:
            _sense_all(b)
            b.set_neighbours({k: o.position for k, o in enumerate(brains) if k != b.uav})
        sent = [flushed(b) for b in brains]
        assert [flushed(b) for b in brains] == [[], []]  # at most once per detection phase
        for k, out in enumerate(sent):
            assert len(out) == 1
            (m,) = out
            assert isinstance(m, BeliefShare) and (m.src, m.dst, m.step) == (k, 1 - k, cycle)
            assert m.path[0] == brains[k].position
            assert m.payload_values() == G[0] * G[1] + 3 + 2 * len(m.path)
            assert deliver(brains[1 - k], m) == []
        assert np.array_equal(brains[0].belief, brains[1].belief)  # both hold the min of the two maps
        for b in brains:
            act = b.plan()
            assert isinstance(act, FlyTo)
            b.arrived(act.target, act.heading)
    last = sent[0][0]
    assert isinstance(last, BeliefShare) and len(last.path) == 4  # the position and 3 poses not yet flown


def test_no_neighbour_no_message() -> None:
    b = make_brain(0, _spec(), HOLLINGER)
    _sense_all(b)
    b.set_neighbours({})
    assert flushed(b) == []


def test_implicit_coordination_defers_to_a_lower_index_neighbours_path() -> None:
    prior = np.full(G, 0.01)
    prior[13:17, 4:7] = 0.6  # the best area, right ahead of both UAVs
    spec = _spec(prior=prior, starts=((9.0, 5.0), (5.0, 5.0)))
    alone = make_brain(1, spec, HOLLINGER)
    _sense_all(alone)
    alone.set_neighbours({0: (9.0, 5.0)})
    free = alone.planner.plan_cells()
    covering = ((9.0, 5.0), (10.0, 5.0), (11.0, 5.0), (12.0, 5.0))  # UAV 0 announces it sweeps the area
    deferring = make_brain(1, spec, HOLLINGER)
    _sense_all(deferring)
    deferring.set_neighbours({0: (9.0, 5.0)})
    deliver(deferring, _share(0, 1, prior, path=covering, step=0))
    assert deferring.planner.deferred_paths() == [covering]
    assert deferring.planner.plan_cells() != free
    assert deferring.planner.plan_value()[13:17, 4:7].max() < 0.1 * prior[13:17, 4:7].max()
    # UAV 0 does not defer to UAV 1 (sequential allocation by index: no symmetric dodging)
    first = make_brain(0, spec, HOLLINGER)
    first.set_neighbours({1: (5.0, 5.0)})
    deliver(first, _share(1, 0, prior, path=((5.0, 5.0), (6.0, 5.0), (7.0, 5.0))))
    assert first.planner.deferred_paths() == []


def test_paths_are_kept_newest_first_and_forgotten_out_of_range() -> None:
    b = make_brain(1, _spec(), HOLLINGER)
    b.set_neighbours({0: (5.0, 5.0)})
    new, old = ((5.0, 5.0), (6.0, 5.0)), ((5.0, 5.0), (5.0, 6.0))
    deliver(b, _share(0, 1, b.belief, path=new, step=4))
    deliver(b, _share(0, 1, b.belief, path=old, step=3))
    assert b.planner.deferred_paths() == [new]
    b.set_neighbours({})
    assert b.planner.deferred_paths() == []
    b.set_neighbours({0: (5.0, 5.0)})
    assert b.planner.deferred_paths() == []  # forgotten, not kept while out of range


def test_an_exhausted_neighbourhood_heads_for_remaining_value_then_loiters() -> None:
    prior = np.full(G, 0.02)
    b = make_brain(0, _spec(prior=prior), HOLLINGER)
    b.inspected[:, :] = True
    b.inspected[18, 18] = False  # the only cell left, far away
    act = b.plan()
    assert isinstance(act, FlyTo) and act.target == (6.0, 6.0)  # the diagonal step toward it
    assert act.heading == pytest.approx(math.pi / 4) and act.distance == pytest.approx(math.sqrt(2))
    b.inspected[18, 18] = True
    assert isinstance(b.plan(), Loiter)


def test_a_trial_steps_one_lattice_move_per_cycle_and_is_deterministic() -> None:
    scene = generate_scene("B", 2, SearchParams())
    trace = Trace(paths=[], initial_owner=np.zeros(1))
    first = run_trial(scene, "hollinger", trace=trace)
    again = run_trial(scene, "hollinger")
    assert first == again
    assert first.success and first.rho_rev > 0.0 and first.N_msg > 0
    assert first.messages_by_kind == {"belief_share": first.N_msg}  # type: ignore[attr-defined]
    assert first.payload_values >= first.N_msg * 1600
    for path in trace.paths:
        for a, b in zip(path, path[1:], strict=False):
            assert max(abs(a[0] - b[0]), abs(a[1] - b[1])) == 1.0
            assert all(float(x).is_integer() for x in (*a, *b))

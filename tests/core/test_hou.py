"""Hou CVT-Auction-RHPC (`uavsearch.methods.hou`): the CVT, bid and merge against their loop references,
the uncertainty update, bad auction messages, auction convergence, the 45 degree turn limit over a
whole trial, and a deterministic trial."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers import deliver, flushed
from uavsearch.brain import FlyTo, MissionSpec, make_brain
from uavsearch.methods import get_method
from uavsearch.methods.hou import (
    N_TASKS,
    HouPlanner,
    choose_task,
    choose_task_reference,
    cvt_subtasks,
    cvt_subtasks_reference,
    merge_auction,
    merge_auction_reference,
    shared_subtasks,
    task_bids,
    task_bids_reference,
)
from uavsearch.model.belief import detection_probability
from uavsearch.model.params import SearchParams
from uavsearch.model.paths import heading_angle, nearest_heading
from uavsearch.protocols.messages import AuctionBids
from uavsearch.sim.lockstep import neighbour_sets, run_trial
from uavsearch.sim.scenes import generate_scene

G = (20, 20)
HOU = get_method("hou")


def _bumps(shape: tuple[int, int], centres: list[tuple[int, int]], floor: float = 0.005) -> np.ndarray:
    i, j = np.indices(shape)
    g = np.zeros(shape)
    for a, b in centres:
        g += np.exp(-((i - a) ** 2 + (j - b) ** 2) / 8.0)
    return floor + 0.6 * g / g.max()


def _spec(starts=((5.0, 5.0), (8.0, 5.0)), headings=(0.0, 0.0), prior=None) -> MissionSpec:
    params = SearchParams(grid_size=G, n_uavs=len(starts))
    prior = _bumps(G, [(5, 14), (14, 6)]) if prior is None else prior
    return MissionSpec(params=params, prior=prior, starts=tuple(starts), headings=tuple(headings))


# -- CVT -----------------------------------------------------------------------------------------------
@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 9))
def test_cvt_vectorised_equals_the_loop_reference(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    shape = (int(rng.integers(6, 13)), int(rng.integers(6, 13)))
    prior = rng.uniform(0.01, 1.0, shape) if seed % 2 else _bumps(shape, [(2, 3), (shape[0] - 2, 4)])
    a = cvt_subtasks(prior, n, iterations=30)
    b = cvt_subtasks_reference(prior, n, iterations=30)
    assert np.array_equal(a.labels, b.labels)
    assert np.allclose(a.centroids, b.centroids, rtol=0, atol=1e-12)
    assert np.allclose(a.mass, b.mass, rtol=0, atol=1e-12)


def test_cvt_of_a_scene_prior_is_32_nonempty_subtasks_covering_the_grid_deterministically() -> None:
    params = SearchParams()
    prior = generate_scene("B", 3, params).prior(params)
    t = cvt_subtasks(prior)
    assert t.labels.shape == prior.shape and t.n == N_TASKS
    assert set(np.unique(t.labels).tolist()) == set(range(N_TASKS))  # every cell in one, none empty
    assert np.isclose(t.mass.sum(), prior.sum())
    again = cvt_subtasks(prior.copy())
    assert np.array_equal(t.labels, again.labels) and np.array_equal(t.centroids, again.centroids)
    # prior-weighted: the subtasks are smaller where the prior is high
    sizes = np.bincount(t.labels.ravel(), minlength=N_TASKS)
    peak = t.labels[np.unravel_index(np.argmax(prior), prior.shape)]
    assert sizes[peak] < np.median(sizes) < sizes.max()
    shared = shared_subtasks(prior)
    assert np.array_equal(shared.labels, t.labels) and not shared.labels.flags.writeable


def test_cvt_refuses_bad_weights() -> None:
    with pytest.raises(ValueError):
        cvt_subtasks(np.zeros((5, 5)), 3)
    with pytest.raises(ValueError):
        cvt_subtasks(np.ones((3, 3)), 10)


# -- bids and merge ------------------------------------------------------------------------------------
@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_bids_choice_and_merge_equal_their_references(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, uavs, uav = 8, 4, int(rng.integers(4))
    mass = rng.choice([0.0, 0.5, 1.0, 2.0], n)
    goals = rng.integers(0, 10, (n, 2)).astype(float)
    pos = (float(rng.integers(10)), float(rng.integers(10)))
    bids = task_bids(mass, goals, pos)
    assert np.array_equal(bids, task_bids_reference(mass, goals, pos))
    winner = rng.integers(-1, uavs, n)
    best = np.where(winner >= 0, rng.choice([0.1, 0.2, 0.5], n), -np.inf)
    done = rng.random(n) < 0.2
    best[done], winner[done] = -np.inf, -1
    if rng.random() < 0.5:  # equal bids, to exercise the ties
        bids = np.where(winner >= 0, best, bids)
    assert choose_task(bids, best, winner, done, uav) == choose_task_reference(bids, best, winner, done, uav)
    k = int(rng.integers(0, 10))
    claims = np.stack(
        [rng.integers(0, n, k), rng.integers(0, uavs, k), rng.choice([0.1, 0.2, 0.5, 0.7], k)], axis=1
    ).astype(float)
    done_in = rng.integers(0, n, int(rng.integers(0, 3))).tolist()
    got = merge_auction(best, winner, done, claims, done_in, uav)
    want = merge_auction_reference(best, winner, done, claims, done_in, uav)
    for a, b in zip(got, want, strict=True):
        assert np.array_equal(a, b)


def test_merge_is_max_consensus_with_ties_to_the_lower_uav_and_final_done() -> None:
    best = np.array([0.3, -np.inf, 0.5])
    winner = np.array([2, -1, 1])
    done = np.zeros(3, dtype=bool)
    claims = np.array([(0, 3, 0.3), (0, 1, 0.3), (1, 2, 0.1), (2, 0, 0.9)], dtype=float)
    b, w, d = merge_auction(best, winner, done, claims, [2], uav=3)
    assert w.tolist() == [1, 2, -1] and b[:2].tolist() == [0.3, 0.1] and d.tolist() == [False, False, True]
    # a claim naming the receiver is its own to make: ignored
    b2, w2, _ = merge_auction(b, w, d, np.array([(0, 0, 5.0)]), [], uav=0)
    assert w2[0] == 1 and b2[0] == 0.3


# -- the uncertainty map -----------------------------------------------------------------------------
def test_a_negative_scales_mu_by_one_minus_pd_and_a_positive_zeroes_without_a_repeat() -> None:
    b = make_brain(0, _spec(), HOU)
    s = b.next_sense()
    assert s is not None
    d = math.dist(s.cell, b.position)
    prior = b.planner.prior[s.cell]
    b.observe(s.cell, 0)
    pd = float(detection_probability(d, b.params))
    assert b.planner.uncertainty[s.cell] == pytest.approx(1 - pd)
    assert b.belief[s.cell] == pytest.approx(prior * (1 - pd))
    s2 = b.next_sense()
    assert s2 is not None and s2.cell != s.cell  # never re-sensed by the same UAV
    b.observe(s2.cell, 1)
    assert b.belief[s2.cell] == 0.0 and b.planner.found[s2.cell]
    nxt = b.next_sense()
    assert nxt is None or (nxt.attempt == 0 and nxt.cell != s2.cell)  # no confirmation repeat


# -- messages ----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("fields", "reason"),
    [
        ({"src": 1, "claims": ((N_TASKS, 1, 0.5),)}, "auction_task_outside"),
        ({"src": 1, "claims": (), "done": (N_TASKS + 3,)}, "auction_task_outside"),
        ({"src": 1, "claims": ((3, 7, 0.5),)}, "auction_unknown_winner"),
        ({"src": 1, "claims": ((3, 1, math.inf),)}, "auction_bad_bid"),
        ({"src": 1, "claims": ((3, 1, math.nan),)}, "auction_bad_bid"),
        ({"src": 1, "claims": ((3, 1, -1.0),)}, "auction_bad_bid"),
        ({"src": 0, "claims": ((3, 1, 0.5),)}, "unknown_sender"),
        ({"src": 9, "claims": ((3, 1, 0.5),)}, "unknown_sender"),
    ],
)
def test_a_bad_auction_message_is_dropped_and_counted(fields: dict, reason: str) -> None:
    b = make_brain(0, _spec(), HOU)
    b.plan()
    before = (b.planner.best_bid.copy(), b.planner.winner.copy(), b.planner.done.copy(), b.planner.task)
    msg = AuctionBids.model_construct(dst=0, **{"done": (), **fields})  # bypass validation: a peer's bytes
    assert deliver(b, msg) == []
    assert b.stats.rejected == {reason: 1}
    assert np.array_equal(b.planner.best_bid, before[0]) and np.array_equal(b.planner.winner, before[1])
    assert np.array_equal(b.planner.done, before[2]) and b.planner.task == before[3]


def test_a_task_lost_to_a_higher_bid_or_done_is_dropped_and_reclaimed() -> None:
    b = make_brain(0, _spec(), HOU)
    b.plan()
    t = b.planner.task
    assert t is not None and b.planner.winner[t] == 0
    deliver(b, AuctionBids(src=1, dst=0, claims=((t, 1, float(b.planner.best_bid[t]) + 1.0),)))
    assert b.planner.task is None and b.planner.winner[t] == 1
    b.plan()
    assert b.planner.task is not None and b.planner.task != t
    u = b.planner.task
    deliver(b, AuctionBids(src=1, dst=0, done=(u,)))
    assert b.planner.task is None and b.planner.done[u]
    b.plan()
    assert b.planner.task not in (t, u, None)


def test_bids_go_to_every_neighbour_once_per_detection_phase() -> None:
    b = make_brain(0, _spec(), HOU)
    b.set_neighbours({1: (8.0, 5.0)})
    act = b.plan()
    first = flushed(b)
    assert [m.dst for m in first] == [1] and isinstance(first[0], AuctionBids)
    assert flushed(b) == []  # a draining host flushes again: nothing more this phase
    assert isinstance(act, FlyTo)
    b.arrived(act.target, act.heading)
    (msg,) = flushed(b)
    assert isinstance(msg, AuctionBids) and (b.planner.task, 0) in [(c[0], c[1]) for c in msg.claims]


def test_uavs_in_range_never_hold_the_same_task_once_the_auction_converges() -> None:
    starts = ((6.0, 6.0), (9.0, 6.0), (6.0, 9.0), (12.0, 12.0))
    spec = _spec(starts=starts, headings=(0.0,) * 4, prior=_bumps(G, [(10, 10)]))
    team = [make_brain(k, spec, HOU) for k in range(4)]
    for b, nb in zip(team, neighbour_sets([b.position for b in team], 8.0), strict=True):
        b.set_neighbours(nb)  # 0 - {1, 2} - 3: two hops from 0 to 3
    first: list[int | None] = []
    for _ in range(6):
        for b in team:
            b.plan()
            b.arrived(b.position, b.heading)  # stay put: a new detection phase
        first = first or [b.planner.task for b in team]
        for m in [m for b in team for m in flushed(b)]:
            deliver(team[m.dst], m)
    assert len(set(first)) < 4  # the first claims collide: one bump, several UAVs
    tasks = [b.planner.task for b in team]
    assert None not in tasks and len(set(tasks)) == 4
    for b in team:  # every table says who holds what, and nothing else
        assert all(b.planner.winner[t] == k for k, t in enumerate(tasks) if t is not None)
        assert set(np.flatnonzero(b.planner.winner >= 0).tolist()) == set(tasks)


# -- motion ------------------------------------------------------------------------------------------
def test_a_uav_facing_out_of_a_corner_turns_in_place_by_45_degrees() -> None:
    b = make_brain(0, _spec(starts=((0.0, 0.0), (8.0, 5.0)), headings=(5 * math.pi / 4, 0.0)), HOU)
    act = b.plan()
    assert isinstance(act, FlyTo) and act.target == (0.0, 0.0) and act.distance == 0.0
    assert nearest_heading(act.heading) in (4, 6) and b.planner.turns_in_place == 1


def test_every_executed_heading_change_is_within_45_degrees_over_a_whole_trial(monkeypatch) -> None:
    seen: list[tuple[float, float]] = []
    plan = HouPlanner.plan

    def recording(self: HouPlanner):  # type: ignore[no-untyped-def]
        act = plan(self)
        if isinstance(act, FlyTo):
            seen.append((self.brain.heading, act.heading))
        return act

    monkeypatch.setattr(HouPlanner, "plan", recording)
    for seed in (4, 5, 6):  # starts whose headings lie off the lattice too
        seen.clear()
        t = run_trial(generate_scene("A", seed, SearchParams()), HOU)
        assert t.success and len(seen) > 100
        for before, after in seen:
            assert after == heading_angle(nearest_heading(after))  # moves along the lattice
            off = abs((after - before + math.pi) % (2 * math.pi) - math.pi)
            assert off <= math.pi / 4 + 1e-9, (seed, before, after)  # never more than 45 degrees


def test_a_trial_is_deterministic_and_ends_at_the_coverage_cutoff() -> None:
    scene = generate_scene("B", 2, SearchParams())
    first = run_trial(scene, "hou")
    again = run_trial(scene, "hou")
    assert first == again
    assert first.C_end > 0.8  # type: ignore[attr-defined]
    assert first.success and first.rho_rev > 0.1 and first.N_msg > 0
    assert first.messages_by_kind == {"auction": first.N_msg}  # type: ignore[attr-defined]

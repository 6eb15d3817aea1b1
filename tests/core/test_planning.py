"""Detection ordering (Theorem 2) against brute force, and waypoint selection (52)-(63)."""

from __future__ import annotations

import itertools
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from uavsearch.model.belief import detection_probability, field_of_view
from uavsearch.model.params import SearchParams
from uavsearch.model.planning import detection_order, expected_detection_time, select_waypoint


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 1.0), st.floats(0.03, 1.0)), min_size=1, max_size=6))
def test_theorem2_greedy_order_minimises_expected_time(cands) -> None:
    p = np.array([c[0] for c in cands])
    pd = np.array([c[1] for c in cands])
    greedy = expected_detection_time(detection_order(p, pd), p, pd)
    best = min(
        expected_detection_time(np.array(perm), p, pd) for perm in itertools.permutations(range(len(cands)))
    )
    assert greedy <= best + 1e-12


def test_an_inverted_order_is_strictly_worse() -> None:
    p = np.array([0.1, 0.6, 0.3])
    pd = np.array([0.95, 0.9, 0.99])
    order = detection_order(p, pd)
    assert order.tolist() == [1, 2, 0]
    assert expected_detection_time(np.array([0, 1, 2]), p, pd) > expected_detection_time(order, p, pd) + 0.1


def test_select_waypoint_prefers_high_gain_within_travel_cost() -> None:
    params = SearchParams(grid_size=(30, 30))
    belief = np.full((30, 30), 0.01)
    belief[20:23, 20:23] = 0.6
    active = np.ones((30, 30), dtype=bool)
    high = belief >= params.eps_d
    choice = select_waypoint(belief, active, high, (10.0, 10.0), params)
    assert choice is not None
    assert high[choice.cell]  # the base set is H_k when it is non-empty

    # the chosen heading is the best of the N_psi headings for that waypoint
    def p_no(psi: float) -> float:
        i, j, d = field_of_view(choice.cell, psi, params)
        sel = active[i, j]
        return float(np.prod(1 - belief[i[sel], j[sel]] * detection_probability(d[sel], params)))

    hs = [2 * math.pi * k / params.n_psi for k in range(params.n_psi)]
    assert math.isclose(choice.no_detection, min(p_no(h) for h in hs), rel_tol=1e-9)
    assert math.isclose(choice.no_detection, p_no(choice.heading), rel_tol=1e-9)
    dist = math.dist(choice.cell, (10, 10))
    assert math.isclose(choice.utility, params.lambda_g * choice.no_detection + params.lambda_c * dist)


def test_select_waypoint_none_when_region_exhausted() -> None:
    params = SearchParams(grid_size=(8, 8))
    empty = np.zeros((8, 8), dtype=bool)
    assert select_waypoint(np.full((8, 8), 0.5), empty, empty, (1.0, 1.0), params) is None

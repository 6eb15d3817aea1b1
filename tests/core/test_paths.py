"""The receding-horizon path search (numba) against its itertools reference, and its rules."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from uavsearch.model.params import SearchParams
from uavsearch.model.paths import MOVES, best_path, best_path_reference, heading_angle, nearest_heading

PARAMS = SearchParams(grid_size=(16, 16), n_uavs=1)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    start=st.tuples(st.integers(0, 15), st.integers(0, 15)),
    heading=st.integers(-1, 7),
    depth=st.integers(1, 3),
    max_turn=st.sampled_from([1, 2, 4]),
    discount=st.sampled_from([1.0, 0.8]),
    first=st.none() | st.sets(st.integers(0, 7), min_size=1, max_size=3).map(tuple),
)
def test_kernel_equals_reference(
    seed: int,
    start: tuple[int, int],
    heading: int,
    depth: int,
    max_turn: int,
    discount: float,
    first: tuple[int, ...] | None,
) -> None:
    rng = np.random.default_rng(seed)
    value = rng.random((16, 16)) * (rng.random((16, 16)) < 0.4)
    cost = rng.random((16, 16)) * 0.5
    kw = {"depth": depth, "max_turn": max_turn, "discount": discount, "end_cost": cost, "first_moves": first}
    a = best_path(value, start, heading, PARAMS, **kw)
    b = best_path_reference(value, start, heading, PARAMS, **kw)
    assert (a is None) == (b is None)
    if a is not None and b is not None:
        assert a.moves == b.moves and math.isclose(a.objective, b.objective, abs_tol=1e-12)


def test_the_four_step_search_equals_the_reference() -> None:
    """Hollinger's depth (8^4 paths), on two maps."""
    for seed in (1, 2):
        rng = np.random.default_rng(seed)
        value = rng.random((16, 16)) * (rng.random((16, 16)) < 0.5)
        a = best_path(value, (8, 7), -1, PARAMS, depth=4)
        b = best_path_reference(value, (8, 7), -1, PARAMS, depth=4)
        assert a is not None and b is not None and a.moves == b.moves
        assert math.isclose(a.objective, b.objective, abs_tol=1e-12)


def test_paths_respect_the_turn_limit_and_the_grid() -> None:
    value = np.ones((16, 16))
    choice = best_path(value, (1, 1), 4, PARAMS, depth=3, max_turn=1)  # facing -x near the corner
    assert choice is not None
    h = 4
    for move, cell in zip(choice.moves, choice.cells, strict=True):
        assert min((move - h) % 8, (h - move) % 8) <= 1
        assert 0 <= cell[0] < 16 and 0 <= cell[1] < 16
        h = move
    # at the edge facing out, every move within 45 degrees leaves the grid: no admissible path
    assert best_path(value, (0, 5), 4, PARAMS, depth=1, max_turn=1) is None
    assert best_path(value, (0, 5), 4, PARAMS, depth=1, max_turn=2) is not None  # a 90 degree turn


def test_the_gain_counts_each_cell_once_and_prefers_value() -> None:
    value = np.zeros((16, 16))
    value[12, 8] = 1.0
    choice = best_path(value, (8, 8), -1, PARAMS, depth=2)
    assert choice is not None and choice.objective > 0.9  # reaches the cell, counted once (<= P_D)
    assert choice.objective <= 1.0
    assert choice.moves[0] in (0, 1, 7)  # towards +x


def test_headings_round_trip() -> None:
    for h in range(8):
        assert nearest_heading(heading_angle(h)) == h
        assert tuple(MOVES[h]) == (round(math.cos(heading_angle(h))), round(math.sin(heading_angle(h))))
    assert nearest_heading(-0.1) == 0 and nearest_heading(math.pi / 4 + 0.3) == 1

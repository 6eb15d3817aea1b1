"""Receding-horizon path search on the 8-neighbour lattice, for the step-wise planners of
Hollinger-TRO (`uavsearch.methods.hollinger`: 8 moves, 4 steps, 8^4 = 4096 paths) and Hou's RHPC
(`uavsearch.methods.hou`: a 45 degree turn limit, 3 moves, 3 steps).

A pose is a cell and one of the 8 lattice headings (heading index h: angle h * 45 degrees, the
direction of move h is `MOVES[h]`). A path is `depth` moves of `step` cells; the UAV looks along
its move, so each pose after a move sees the FoV (6) of the common sector sensor at that heading.
The gain of a path is the sum, over the union of the cells its poses see, of `value[c] * P_D(d)`
with `d` the distance from the first pose that sees `c`, pose `t` (1-based) weighted by
`discount**(t - 1)`; a path whose pose leaves the grid is inadmissible. The objective is the gain
minus `end_cost` at the last cell. `best_path` (numba, depth-first with shared prefixes: 8 + 64 +
512 + 4096 poses for Hollinger's search) and `best_path_reference` (every path listed with
itertools, sets for the union) return the same path.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from uavsearch.model.params import SearchParams
from uavsearch.model.planning import FovTemplates, templates_for

# move h: (di, dj) of heading h * 45 degrees (the i axis is x, the j axis is y, as in the FoV (6))
MOVES = np.array([(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)], dtype=np.int64)
N_HEADINGS = 8


def heading_angle(h: int) -> float:
    return (h % N_HEADINGS) * math.pi / 4


def nearest_heading(angle: float) -> int:
    """The lattice heading index closest to `angle` (radians)."""
    return int(round((angle % (2 * math.pi)) / (math.pi / 4))) % N_HEADINGS


@lru_cache(maxsize=16)
def lattice_fov(params: SearchParams) -> FovTemplates:
    """The FoV (6) at a cell centre for each of the 8 lattice headings (`planning.templates_for`)."""
    return templates_for(np.array([heading_angle(h) for h in range(N_HEADINGS)]), params)


@dataclass(frozen=True)
class PathChoice:
    moves: tuple[int, ...]  # heading index of each move
    cells: tuple[tuple[int, int], ...]  # the cell after each move
    objective: float  # gain - end_cost


def _turns(h0: int, max_turn: int) -> list[int]:
    if h0 < 0 or max_turn >= N_HEADINGS // 2:
        return list(range(N_HEADINGS))
    return [(h0 + d) % N_HEADINGS for d in range(-max_turn, max_turn + 1)]


def best_path(
    value: np.ndarray,
    start: tuple[int, int],
    heading: int,
    params: SearchParams,
    *,
    depth: int,
    max_turn: int = 4,
    step: int = 1,
    discount: float = 1.0,
    end_cost: np.ndarray | None = None,
    first_moves: tuple[int, ...] | None = None,
) -> PathChoice | None:
    """The path of `depth` moves from `start` (a cell) maximising gain - end_cost; `heading` is the
    current lattice heading (-1: none), `max_turn` the largest heading change per move in 45 degree
    units (4 or more: any of the 8 moves), `first_moves` (given) the only moves allowed first. None
    when no admissible path exists. Ties go to the path listed first (moves in heading order,
    relative to the current heading minus max_turn)."""
    if depth < 1 or step < 1:
        raise ValueError(f"depth and step must be >= 1, got depth={depth}, step={step}")
    f = lattice_fov(params)
    cost = np.zeros(value.shape) if end_cost is None else np.ascontiguousarray(end_cost, dtype=float)
    from uavsearch.model.paths_jit import search  # numba: loaded by the first path planned

    moves, obj = search(
        np.ascontiguousarray(value, dtype=float),
        cost,
        int(start[0]),
        int(start[1]),
        int(heading),
        int(depth),
        int(max_turn),
        int(step),
        float(discount),
        MOVES,
        f.off_i,
        f.off_j,
        f.off_pd,
        f.starts,
        _first_mask(first_moves),
    )
    if moves[0] < 0:
        return None
    return _choice(tuple(int(h) for h in moves), start, step, float(obj))


def _first_mask(first_moves: tuple[int, ...] | None) -> np.ndarray:
    mask = np.ones(N_HEADINGS, dtype=np.bool_)
    if first_moves is not None:
        mask[:] = False
        mask[[h % N_HEADINGS for h in first_moves]] = True
    return mask


def _choice(moves: tuple[int, ...], start: tuple[int, int], step: int, obj: float) -> PathChoice:
    cells = []
    i, j = start
    for h in moves:
        i, j = i + step * int(MOVES[h, 0]), j + step * int(MOVES[h, 1])
        cells.append((i, j))
    return PathChoice(moves, tuple(cells), obj)


def best_path_reference(
    value: np.ndarray,
    start: tuple[int, int],
    heading: int,
    params: SearchParams,
    *,
    depth: int,
    max_turn: int = 4,
    step: int = 1,
    discount: float = 1.0,
    end_cost: np.ndarray | None = None,
    first_moves: tuple[int, ...] | None = None,
) -> PathChoice | None:
    """`best_path` by listing every path (itertools) and taking unions with sets: the reference."""
    f = lattice_fov(params)
    m, n = value.shape
    cost = np.zeros(value.shape) if end_cost is None else end_cost
    best: PathChoice | None = None
    for branches in itertools.product(range(N_HEADINGS), repeat=depth):
        h, i, j = heading, start[0], start[1]
        seen: set[tuple[int, int]] = set()
        gain, moves, ok = 0.0, [], True
        for t, b in enumerate(branches):
            allowed = _turns(h, max_turn)
            if b >= len(allowed):
                ok = False
                break
            h = allowed[b]
            i, j = i + step * int(MOVES[h, 0]), j + step * int(MOVES[h, 1])
            if not (0 <= i < m and 0 <= j < n) or (
                t == 0 and first_moves is not None and h not in first_moves
            ):
                ok = False
                break
            moves.append(h)
            look = 0.0
            for k in range(f.starts[h], f.starts[h + 1]):
                c = (i + int(f.off_i[k]), j + int(f.off_j[k]))
                if 0 <= c[0] < m and 0 <= c[1] < n and c not in seen:
                    seen.add(c)
                    look += float(value[c]) * float(f.off_pd[k])
            gain += discount**t * look
        if not ok:
            continue
        obj = gain - float(cost[i, j])
        if best is None or obj > best.objective:
            best = _choice(tuple(moves), start, step, obj)
    return best

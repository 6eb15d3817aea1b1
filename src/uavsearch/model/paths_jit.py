"""The numba kernels of `uavsearch.model.paths.best_path`: the depth-first path search with shared prefixes.

Apart from `paths` so that importing the path planners (Hollinger-TRO, Hou's RHPC) costs no numba:
only a process that plans a path loads numba (and these kernels, from numba's on-disk cache).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _look(
    value: np.ndarray,
    mark: np.ndarray,
    undo_i: np.ndarray,
    undo_j: np.ndarray,
    d: int,
    ni: int,
    nj: int,
    h: int,
    off_i: np.ndarray,
    off_j: np.ndarray,
    off_pd: np.ndarray,
    starts: np.ndarray,
) -> tuple[float, int]:
    """The pose at depth d sees its FoV: the value of the cells not yet seen on this branch (unit
    weight), which it marks (and lists in undo row d); returns (gain, cells marked)."""
    m, n = value.shape
    g = 0.0
    cnt = 0
    for k in range(starts[h], starts[h + 1]):
        a = ni + off_i[k]
        c = nj + off_j[k]
        if a < 0 or a >= m or c < 0 or c >= n or mark[a, c] != 0:
            continue
        mark[a, c] = d
        undo_i[d, cnt] = a
        undo_j[d, cnt] = c
        cnt += 1
        g += value[a, c] * off_pd[k]
    return g, cnt


@numba.njit(cache=True, nogil=True)
def _unmark(mark: np.ndarray, undo_i: np.ndarray, undo_j: np.ndarray, undo_n: np.ndarray, d: int) -> None:
    for k in range(undo_n[d]):
        mark[undo_i[d, k], undo_j[d, k]] = 0
    undo_n[d] = 0


@numba.njit(cache=True, nogil=True)
def search(
    value: np.ndarray,
    end_cost: np.ndarray,
    i0: int,
    j0: int,
    h0: int,
    depth: int,
    max_turn: int,
    step: int,
    discount: float,
    moves: np.ndarray,
    off_i: np.ndarray,
    off_j: np.ndarray,
    off_pd: np.ndarray,
    starts: np.ndarray,
    first_ok: np.ndarray,
) -> tuple[np.ndarray, float]:
    """Depth-first search over the paths; the best path's moves (-1 padded if none) and objective."""
    m, n = value.shape
    mark = np.zeros((m, n), dtype=np.int64)  # depth at which a cell was first seen on this branch
    max_fov = int(np.max(starts[1:] - starts[:-1]))
    undo_i = np.empty((depth + 1, max_fov), dtype=np.int64)
    undo_j = np.empty((depth + 1, max_fov), dtype=np.int64)
    undo_n = np.zeros(depth + 1, dtype=np.int64)
    narrow = 2 * max_turn + 1  # branches of a pose that has a heading, when turns are limited
    choice = np.zeros(depth + 1, dtype=np.int64)  # branch tried at each depth
    head = np.full(depth + 1, h0, dtype=np.int64)
    ci = np.full(depth + 1, i0, dtype=np.int64)
    cj = np.full(depth + 1, j0, dtype=np.int64)
    gain = np.zeros(depth + 1)
    best = np.full(depth, -1, dtype=np.int64)
    best_obj = -np.inf
    d = 1
    while d >= 1:
        free = head[d - 1] < 0 or max_turn >= 4
        if choice[d] >= (8 if free else narrow):  # every branch tried: back up one level
            d -= 1
            if d >= 1:
                _unmark(mark, undo_i, undo_j, undo_n, d)
                choice[d] += 1
            continue
        h = choice[d] if free else (head[d - 1] - max_turn + choice[d]) % 8
        ni, nj = ci[d - 1] + step * moves[h, 0], cj[d - 1] + step * moves[h, 1]
        if ni < 0 or ni >= m or nj < 0 or nj >= n or (d == 1 and not first_ok[h]):
            choice[d] += 1
            continue
        head[d], ci[d], cj[d] = h, ni, nj
        g, undo_n[d] = _look(value, mark, undo_i, undo_j, d, ni, nj, h, off_i, off_j, off_pd, starts)
        gain[d] = gain[d - 1] + discount ** (d - 1) * g
        if d < depth:
            d += 1
            choice[d] = 0
            continue
        if gain[d] - end_cost[ni, nj] > best_obj:
            best_obj = gain[d] - end_cost[ni, nj]
            best[:] = head[1:]
        _unmark(mark, undo_i, undo_j, undo_n, d)
        choice[d] += 1
    return best, best_obj

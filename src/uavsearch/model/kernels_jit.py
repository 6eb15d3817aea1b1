"""The numba kernels behind `uavsearch.model.kernels` (its default backend); `kernels` has their numpy twins.

The loops do their arithmetic in the same order as the twins, and numba is not allowed to contract
or reorder floating point (no fastmath), so both give the same bits (tests/core/test_model.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def belief_update(
    p: np.ndarray,
    n: int,
    m: int,
    z: int,
    pd: float,
    pf: float,
    l1: np.ndarray,
    l0: np.ndarray,
    lo: float,
    hi: float,
    i0: int = 0,
    i1: int = -1,
    j0: int = 0,
    j1: int = -1,
) -> None:
    """Algorithm 1 for one event at cell (n, m), in place on p; clipping to [lo, hi] (lo=0, hi=1: none).

    Only rows i0..i1-1 and columns j0..j1-1 are updated (i1 = -1 / j1 = -1: to the end), which is how
    the kappa-tolerance window of `uavsearch.model.belief.update_window` is applied.
    """
    rows, cols = p.shape
    if i1 < 0:
        i1 = rows
    if j1 < 0:
        j1 = cols
    for i in range(i0, i1):
        di = i - n + rows - 1
        for j in range(j0, j1):
            dj = j - m + cols - 1
            a1 = l1[di, dj]
            a0 = l0[di, dj]
            d1 = a1 * pd + (1.0 - a1) * pf
            d0 = a0 * pd + (1.0 - a0) * pf
            if z == 0:
                d1 = 1.0 - d1
                d0 = 1.0 - d0
            u = p[i, j]
            num = d1 * u
            v = num / (num + d0 * (1.0 - u))
            if v < lo:
                v = lo
            elif v > hi:
                v = hi
            p[i, j] = v


@njit(cache=True, nogil=True)
def no_detection(
    p: np.ndarray,
    active: np.ndarray,
    wx: np.ndarray,
    wy: np.ndarray,
    off_i: np.ndarray,
    off_j: np.ndarray,
    off_pd: np.ndarray,
    starts: np.ndarray,
) -> np.ndarray:
    """(59) for every candidate waypoint w and heading h: prod over visible active cells of (1 - p P_D).

    Heading h's FoV template is off_*[starts[h]:starts[h+1]] (offsets from w and P_D at that offset).
    Returns an array (len(wx), n_headings).
    """
    rows, cols = p.shape
    nh = starts.shape[0] - 1
    out = np.ones((wx.shape[0], nh))
    for w in range(wx.shape[0]):
        for h in range(nh):
            acc = 1.0
            for t in range(starts[h], starts[h + 1]):
                i = wx[w] + off_i[t]
                j = wy[w] + off_j[t]
                if 0 <= i < rows and 0 <= j < cols and active[i, j]:
                    acc *= 1.0 - p[i, j] * off_pd[t]
            out[w, h] = acc
    return out

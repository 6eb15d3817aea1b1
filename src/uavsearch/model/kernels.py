"""The hot loops, with two backends that give the same bits: numba (`uavsearch.model.kernels_jit`, the
default) and numpy (the twins below).

Kernels take plain arrays only. The pairwise conditionals (2)-(3) depend on the offset between two
cells alone, so they are tabulated once per grid and parameter set as arrays of shape (2M-1, 2N-1)
indexed by (i - n + M - 1, j - m + N - 1).

Why two backends: numba is many times faster per call, which the simulators' thousands of trials
need, but importing it costs about 60 MiB in every process. A UAV's agent process handles a few
events per wall second, for which the numpy twins are fast enough, so it selects numpy
(`set_backend`) and never imports numba. Each twin does its arithmetic in the kernel's order
(element-wise, and the product of (59) cell by cell in template order), and numba runs without
fastmath, so the two backends agree bit for bit: tests/core/test_model.py checks equality, not
closeness, and a trial flown on either backend is the same trial.

The backend is a process-wide choice made once at start-up, before any brain is built; it never
changes a result, only the time and the memory a result costs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

BACKENDS = ("numba", "numpy")
_backend = "numba"
_chosen: dict[str, Callable[..., Any]] = {}


def set_backend(name: str) -> None:
    """Use the numba kernels ("numba", the default) or their numpy twins ("numpy") from now on."""
    global _backend
    if name not in BACKENDS:
        raise ValueError(f"kernel backend {name!r}: choose one of {', '.join(BACKENDS)}")
    _backend = name
    _chosen.clear()


def backend() -> str:
    return _backend


def _kernel(name: str) -> Callable[..., Any]:
    fn = _chosen.get(name)
    if fn is None:
        if _backend == "numba":
            from uavsearch.model import kernels_jit  # loads numba (and the kernels from its disk cache)

            fn = getattr(kernels_jit, name)
        else:
            fn = _TWINS[name]
        _chosen[name] = fn
    return fn


def belief_update_kernel(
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
    the kappa-tolerance window of `uavsearch.model.belief.update_window` is applied. On the chosen backend.
    """
    _kernel("belief_update")(p, n, m, z, pd, pf, l1, l0, lo, hi, i0, i1, j0, j1)


def no_detection_kernel(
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
    Returns an array (len(wx), n_headings). On the chosen backend.
    """
    return _kernel("no_detection")(p, active, wx, wy, off_i, off_j, off_pd, starts)  # type: ignore[no-any-return]


def belief_update_reference(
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
    """The numpy twin of the belief-update kernel (same signature, in place, same bits)."""
    rows, cols = p.shape
    i1 = rows if i1 < 0 else i1
    j1 = cols if j1 < 0 else j1
    a1 = l1[rows - 1 - n + i0 : rows - 1 - n + i1, cols - 1 - m + j0 : cols - 1 - m + j1]
    a0 = l0[rows - 1 - n + i0 : rows - 1 - n + i1, cols - 1 - m + j0 : cols - 1 - m + j1]
    d1 = a1 * pd + (1.0 - a1) * pf
    d0 = a0 * pd + (1.0 - a0) * pf
    if z == 0:
        d1 = 1.0 - d1
        d0 = 1.0 - d0
    u = p[i0:i1, j0:j1]
    num = d1 * u
    np.clip(num / (num + d0 * (1.0 - u)), lo, hi, out=u)


def no_detection_reference(
    p: np.ndarray,
    active: np.ndarray,
    wx: np.ndarray,
    wy: np.ndarray,
    off_i: np.ndarray,
    off_j: np.ndarray,
    off_pd: np.ndarray,
    starts: np.ndarray,
) -> np.ndarray:
    """The numpy twin of the (59) kernel: vectorised over waypoints and headings, the product taken
    one template cell at a time in template order, as the kernel does (a cell that is off the grid
    or inactive multiplies by exactly 1.0), so the result has the same bits."""
    rows, cols = p.shape
    lengths = np.diff(starts)
    out = np.ones((wx.shape[0], lengths.shape[0]))
    for t in range(int(lengths.max(initial=0))):
        hs = np.nonzero(lengths > t)[0]
        k = starts[hs] + t
        i = wx[:, None] + off_i[k][None, :]
        j = wy[:, None] + off_j[k][None, :]
        ok = (i >= 0) & (i < rows) & (j >= 0) & (j < cols)
        ic, jc = np.where(ok, i, 0), np.where(ok, j, 0)
        ok &= active[ic, jc]
        out[:, hs] *= np.where(ok, 1.0 - p[ic, jc] * off_pd[k][None, :], 1.0)
    return out


_TWINS: dict[str, Callable[..., Any]] = {
    "belief_update": belief_update_reference,
    "no_detection": no_detection_reference,
}

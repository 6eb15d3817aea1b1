"""The paper's model (sections 2-3): grid, correlation kernel (1), pairwise conditionals (2)-(3),
Neyman-Pearson detector (14), sector field of view (6), Voronoi regions (5), belief update
(Algorithm 1) and its product form (23)-(24)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from functools import lru_cache
from typing import Literal, Protocol

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from uavsearch.model import kernels
from uavsearch.model.params import SearchParams, q_function

Cell = tuple[int, int]


class DetectionEvent(BaseModel):
    """A detection event e = (cell, z, P_D, P_F) of (17)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    cell: Cell
    z: Literal[0, 1]
    pd: float = Field(ge=0.0, le=1.0)
    pf: float = Field(gt=0.0, lt=1.0, description="0 < P_F < 1 keeps every update finite")


class EventLike(Protocol):
    @property
    def cell(self) -> Cell: ...
    @property
    def z(self) -> int: ...
    @property
    def pd(self) -> float: ...
    @property
    def pf(self) -> float: ...


# --- grid geometry -------------------------------------------------------------------------------


def cell_centres(grid_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Cell (i, j) is centred at (i, j): returns the x (= i) and y (= j) coordinate grids."""
    m, n = grid_size
    return np.meshgrid(np.arange(m, dtype=float), np.arange(n, dtype=float), indexing="ij")


def correlation_kernel(d: np.ndarray | float, params: SearchParams) -> np.ndarray | float:
    """(1): kappa(d) = eta exp(-(d - r)^2 / (2 sigma^2))."""
    return params.eta * np.exp(-((np.asarray(d) - params.r) ** 2) / (2.0 * params.sigma**2))


def pairwise_conditionals(d: np.ndarray, params: SearchParams) -> tuple[np.ndarray, np.ndarray]:
    """(2)-(3): P(X_c = 1 | X_c' = 1) and P(X_c = 1 | X_c' = 0) for cells at distance d (d = 0: same cell).

    The pairwise relation is symmetric, so these are also L_1 = P(X_c' = 1 | X_c = 1) and
    L_0 = P(X_c' = 1 | X_c = 0) as Algorithm 1 uses them.
    """
    d = np.asarray(d, dtype=float)
    kappa = correlation_kernel(d, params)
    pb = params.p_b
    l1 = np.where(d == 0.0, 1.0, (pb + kappa) / (1.0 + kappa))
    l0 = np.where(d == 0.0, 0.0, pb / (1.0 + kappa))
    return l1, l0


@lru_cache(maxsize=32)
def _conditional_tables(
    grid_size: tuple[int, int], eta: float, r: float, sigma: float, p_b: float
) -> tuple[np.ndarray, np.ndarray]:
    m, n = grid_size
    di = np.arange(-(m - 1), m, dtype=float)[:, None]
    dj = np.arange(-(n - 1), n, dtype=float)[None, :]
    d = np.hypot(di, dj)
    kappa = eta * np.exp(-((d - r) ** 2) / (2.0 * sigma**2))
    l1 = np.where(d == 0.0, 1.0, (p_b + kappa) / (1.0 + kappa))
    l0 = np.where(d == 0.0, 0.0, p_b / (1.0 + kappa))
    l1.setflags(write=False)
    l0.setflags(write=False)
    return np.ascontiguousarray(l1), np.ascontiguousarray(l0)


def conditional_tables(params: SearchParams) -> tuple[np.ndarray, np.ndarray]:
    """(L_1, L_0) tabulated over every cell offset of the grid, shape (2M-1, 2N-1)."""
    return _conditional_tables(tuple(params.grid_size), params.eta, params.r, params.sigma, params.p_b)


# --- detector --------------------------------------------------------------------------------------


def detection_probability(d: float | np.ndarray, params: SearchParams) -> float | np.ndarray:
    """(14): P_D(d) = Q(Q^-1(P_F) - A / max(d, d_min)^beta), A calibrated so P_D(R_max) = 0.95."""
    q_inv_pf = params.q_inv_pf
    amp = params.amplitude
    if np.ndim(d) == 0:
        dd = max(float(d), params.d_min)
        return q_function(q_inv_pf - amp / dd**params.beta)
    arr = np.maximum(np.asarray(d, dtype=float), params.d_min)
    x = q_inv_pf - amp / arr**params.beta
    return _q_vec(x)


_erfc = np.frompyfunc(math.erfc, 1, 1)


def _q_vec(x: np.ndarray) -> np.ndarray:
    return np.asarray(0.5 * _erfc(x / math.sqrt(2.0)), dtype=float)


# --- field of view ----------------------------------------------------------------------------------

_EPS = 1e-9


@lru_cache(maxsize=4096)
def _fov_template(
    heading: float, r_max: float, theta: float, frac: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Offsets (di, dj) from the UAV's nearest cell, and distances, of the FoV (6) at heading.

    frac is the UAV's position minus its nearest cell centre (0, 0 when at a centre).
    """
    rad = int(math.ceil(r_max)) + 1
    di, dj = np.meshgrid(np.arange(-rad, rad + 1), np.arange(-rad, rad + 1), indexing="ij")
    rx = di - frac[0]
    ry = dj - frac[1]
    dist = np.hypot(rx, ry)
    inner = rx * math.cos(heading) + ry * math.sin(heading)
    vis = (dist <= r_max + _EPS) & (inner >= dist * math.cos(theta / 2.0) - _EPS)
    vis |= (di == 0) & (dj == 0)  # the cell under the UAV is visible wherever in it the UAV is
    return di[vis].astype(np.int64), dj[vis].astype(np.int64), dist[vis]


def field_of_view(
    position: tuple[float, float], heading: float, params: SearchParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(6): the cells S(q, psi) visible from q with heading psi, as (i, j, distance) arrays.

    Cells within R_max of q and within theta/2 of the heading (inner-product form); the cell under
    the UAV (distance 0) is visible.
    """
    ci, cj = round(position[0]), round(position[1])
    frac = (round(position[0] - ci, 9), round(position[1] - cj, 9))
    di, dj, dist = _fov_template(round(heading % (2 * math.pi), 12), params.r_max, params.theta, frac)
    i = di + ci
    j = dj + cj
    m, n = params.grid_size
    ok = (i >= 0) & (i < m) & (j >= 0) & (j < n)
    return i[ok], j[ok], dist[ok]


def heading_grid(params: SearchParams) -> np.ndarray:
    """(57): the N_psi candidate headings 2 pi n / N_psi."""
    return 2.0 * math.pi * np.arange(params.n_psi) / params.n_psi


# --- regions ----------------------------------------------------------------------------------------


def voronoi_owner(starts: Iterable[tuple[float, float]], grid_size: tuple[int, int]) -> np.ndarray:
    """(5): owner[i, j] = index of the nearest start (ties to the lowest index, so regions are disjoint)."""
    x, y = cell_centres(grid_size)
    pts = np.asarray(list(starts), dtype=float)
    d2 = (x[None] - pts[:, 0, None, None]) ** 2 + (y[None] - pts[:, 1, None, None]) ** 2
    return np.argmin(d2, axis=0).astype(np.int64)


# --- belief update ------------------------------------------------------------------------------------


def kernel_radius(params: SearchParams) -> int | None:
    """Distance beyond which kappa(d) < params.kernel_tol (None: kernel_tol = 0, update everywhere).

    kappa(d) >= tol  <=>  |d - r| <= sigma sqrt(2 ln(eta / tol)).
    """
    tol = params.kernel_tol
    if tol <= 0.0:
        return None
    if tol >= params.eta:
        return 0
    return int(math.ceil(params.r + params.sigma * math.sqrt(2.0 * math.log(params.eta / tol))))


def update_window(cell: Cell, params: SearchParams) -> tuple[int, int, int, int]:
    """Rows i0..i1-1 and columns j0..j1-1 that an event at `cell` updates (the whole grid when
    kernel_tol = 0). Outside the window kappa < kernel_tol, and each skipped cell's posterior odds
    would have moved by a factor within 1 +- `window_error_bound`."""
    m, n = params.grid_size
    rad = kernel_radius(params)
    if rad is None:
        return 0, m, 0, n
    return (
        max(0, cell[0] - rad),
        min(m, cell[0] + rad + 1),
        max(0, cell[1] - rad),
        min(n, cell[1] + rad + 1),
    )


def window_error_bound(e: EventLike, params: SearchParams) -> float:
    """Largest relative change of a skipped cell's odds for an event e when kappa < kernel_tol.

    D_1 - D_0 = (L_1 - L_0)(P_D - P_F) and L_1 - L_0 = kappa / (1 + kappa) < kernel_tol. For z = 1
    the odds move by D_1 / D_0 with D_0 >= min(P_D, P_F); for z = 0 by (1 - D_1) / (1 - D_0) with
    1 - D_0 >= (1 - L_0)(1 - P_F) >= (1 - p_b)(1 - P_F).
    """
    gap = abs(e.pd - e.pf) * params.kernel_tol
    if e.z == 1:
        return gap / max(min(e.pd, e.pf), 1e-300)
    return gap / max((1.0 - params.p_b) * (1.0 - e.pf), 1e-300)


def belief_update(
    p: np.ndarray,
    events: Iterable[EventLike],
    params: SearchParams,
    *,
    clip: bool = True,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Algorithm 1: fuse events one after another into belief map p (M x N); returns the updated map.

    Each event updates every cell (or, with params.kernel_tol > 0, the cells of `update_window`)
    with the pairwise likelihoods D_1, D_0 of (16); with clip=True
    every update is clipped to [params.clip, 1 - params.clip] as the paper does. The result is a new
    array, or `out` (which may be p itself) updated in place.
    """
    p = np.asarray(p, dtype=float)
    if p.shape != tuple(params.grid_size):
        raise ValueError(f"belief map has shape {p.shape}, params.grid_size is {params.grid_size}")
    if out is None:
        out = np.array(p, dtype=float, order="C", copy=True)
    elif out is not p:
        if out.shape != p.shape or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise ValueError("out must be a C-contiguous float64 array of the belief map's shape")
        out[...] = p
    m, n = params.grid_size
    for e in events:
        if not (0 <= int(e.cell[0]) < m and 0 <= int(e.cell[1]) < n):
            raise ValueError(f"event cell {e.cell} is outside grid_size {params.grid_size}")
        fuse_event(out, e, params, clip=clip)
    return out


def fuse_event(
    belief: np.ndarray,
    e: EventLike,
    params: SearchParams,
    *,
    clip: bool = True,
    tables: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """Algorithm 1 for one event, in place: `belief` (a C-contiguous float64 map of the grid's shape)
    takes event e at a cell of the grid, over the cells of `update_window`. `tables`: the
    `conditional_tables(params)` a caller keeps. The checks are the caller's (`belief_update` makes
    them; a brain's records are validated when they arrive)."""
    l1, l0 = conditional_tables(params) if tables is None else tables
    lo, hi = (params.clip, 1.0 - params.clip) if clip else (0.0, 1.0)
    ci, cj = int(e.cell[0]), int(e.cell[1])
    i0, i1, j0, j1 = update_window((ci, cj), params)
    kernels.belief_update_kernel(
        belief, ci, cj, int(e.z), float(e.pd), float(e.pf), l1, l0, lo, hi, i0, i1, j0, j1
    )


def event_likelihoods(e: EventLike, params: SearchParams) -> tuple[np.ndarray, np.ndarray]:
    """(18)-(20): P(e | X_c = 1) and P(e | X_c = 0) for every cell c of the grid."""
    m, n = params.grid_size
    x, y = cell_centres(params.grid_size)
    d = np.hypot(x - e.cell[0], y - e.cell[1])
    l1, l0 = pairwise_conditionals(d, params)
    d1 = l1 * e.pd + (1 - l1) * e.pf
    d0 = l0 * e.pd + (1 - l0) * e.pf
    if e.z == 1:
        return d1, d0
    return 1 - d1, 1 - d0


def product_form_posterior(
    prior: np.ndarray, events: Iterable[EventLike], params: SearchParams
) -> np.ndarray:
    """(23)-(24): the unclipped posterior as a product over the event set (order-free), in log space."""
    prior = np.asarray(prior, dtype=float)
    log1 = np.zeros_like(prior)
    log0 = np.zeros_like(prior)
    for e in events:
        a, b = event_likelihoods(e, params)
        log1 += np.log(a)
        log0 += np.log(b)
    with np.errstate(divide="ignore"):
        num = np.log(prior) + log1
        alt = np.log1p(-prior) + log0
    top = np.maximum(num, alt)
    return np.exp(num - top) / (np.exp(num - top) + np.exp(alt - top))

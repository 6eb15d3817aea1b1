"""Decoupled detection-motion planning (section 5): detection ordering (Theorem 2) and waypoint and
heading selection (52)-(63)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from uavsearch.model import kernels
from uavsearch.model.belief import _fov_template, detection_probability, heading_grid
from uavsearch.model.params import SearchParams


def detection_order(belief_values: np.ndarray, pd_values: np.ndarray) -> np.ndarray:
    """Theorem 2: indices of the candidates in non-increasing p * P_D (ties by position, stable)."""
    score = np.asarray(belief_values) * np.asarray(pd_values)
    return np.argsort(-score, kind="stable")


def expected_detection_time(order: np.ndarray, belief_values: np.ndarray, pd_values: np.ndarray) -> float:
    """(30) in units of delta: sum_n n p_n prod_{l<n} (1 - p_l) for the sequence `order`."""
    s = np.asarray(belief_values)[order] * np.asarray(pd_values)[order]
    survive = np.concatenate(([1.0], np.cumprod(1.0 - s)[:-1]))
    return float(np.sum(np.arange(1, len(s) + 1) * s * survive))


@dataclass(frozen=True)
class FovTemplates:
    """FoV (6) of a UAV at a cell centre for each heading of (57), flattened for the kernel."""

    headings: np.ndarray
    off_i: np.ndarray
    off_j: np.ndarray
    off_pd: np.ndarray
    starts: np.ndarray


def templates_for(hs: np.ndarray, params: SearchParams) -> FovTemplates:
    """The FoV (6) at a cell centre for each heading of `hs` (radians), flattened for the kernels."""
    ii, jj, pp, starts = [], [], [], [0]
    for h in hs:
        di, dj, dist = _fov_template(
            round(float(h) % (2 * math.pi), 12), params.r_max, params.theta, (0.0, 0.0)
        )
        ii.append(di)
        jj.append(dj)
        pp.append(np.asarray(detection_probability(dist, params), dtype=float))
        starts.append(starts[-1] + len(di))
    return FovTemplates(
        headings=hs,
        off_i=np.concatenate(ii).astype(np.int64),
        off_j=np.concatenate(jj).astype(np.int64),
        off_pd=np.concatenate(pp),
        starts=np.asarray(starts, dtype=np.int64),
    )


@lru_cache(maxsize=16)
def _templates(params: SearchParams) -> FovTemplates:
    return templates_for(heading_grid(params), params)


def fov_templates(params: SearchParams) -> FovTemplates:
    return _templates(params)


@dataclass(frozen=True)
class WaypointChoice:
    cell: tuple[int, int]
    heading: float
    no_detection: float  # P^det(w) of (60)
    utility: float  # U(w) of (61)


def select_waypoint(
    belief: np.ndarray,
    active: np.ndarray,
    high: np.ndarray,
    position: tuple[float, float],
    params: SearchParams,
) -> WaypointChoice | None:
    """(52)-(63): base set U~ = H_k if nonempty else U_k (= active); the d nearest candidates W_k;
    for each w the heading minimising (59) over the N_psi headings; the waypoint minimising
    U(w) = lambda_G P^det(w) + lambda_C |q - w|. None when W_k is empty (loiter)."""
    base = high if high.any() else active
    ci, cj = np.nonzero(base)
    if ci.size == 0:
        return None
    dist = np.hypot(ci - position[0], cj - position[1])
    k = min(params.n_waypoints, ci.size)
    order = np.lexsort((cj, ci, dist))[:k]  # nearest first; ties by cell index (deterministic)
    wx, wy, wd = ci[order], cj[order], dist[order]
    t = fov_templates(params)
    no_det = kernels.no_detection_kernel(
        np.ascontiguousarray(belief),
        np.ascontiguousarray(active),
        wx,
        wy,
        t.off_i,
        t.off_j,
        t.off_pd,
        t.starts,
    )
    best_h = np.argmin(no_det, axis=1)  # first heading among ties
    p_hat = no_det[np.arange(k), best_h]
    utility = params.lambda_g * p_hat + params.lambda_c * wd
    w = int(np.argmin(utility))
    return WaypointChoice(
        cell=(int(wx[w]), int(wy[w])),
        heading=float(t.headings[best_h[w]]),
        no_detection=float(p_hat[w]),
        utility=float(utility[w]),
    )

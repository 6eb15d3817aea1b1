"""Responsibility-region negotiation (section 5.2.1-5.2.2) as pure functions and one transition table.

The request set (35), the triggers (36)-(41), the owner-side tie-break (45)-(46), the yields (47),
the returned records (48) and the updates (49)-(50). A cell changes hands only through the table
`TRANSITIONS`; anything else is a `ProtocolError`.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from uavsearch.messages import Cell, Record, RegionGrant, RegionRequest
from uavsearch.params import SearchParams


class ProtocolError(RuntimeError):
    """A region message that no legal transition accepts."""


class Ownership(enum.Enum):
    MINE = "mine"
    NOT_MINE = "not_mine"


# (state of a cell from one UAV's viewpoint, input) -> next state. The owner yields before the
# requester adopts, so between the two the cell has no owner, never two (Theorem 3).
TRANSITIONS: dict[tuple[Ownership, str], Ownership] = {
    (Ownership.MINE, "yield"): Ownership.NOT_MINE,
    (Ownership.NOT_MINE, "adopt"): Ownership.MINE,
}


def transition(state: Ownership, event: str) -> Ownership:
    try:
        return TRANSITIONS[(state, event)]
    except KeyError:
        raise ProtocolError(f"no transition from {state.value!r} on {event!r}") from None


def chebyshev_dilate(mask: np.ndarray, a: int) -> np.ndarray:
    """Cells within Chebyshev distance <= a of the True cells of mask."""
    m, n = mask.shape
    padded = np.zeros((m + 2 * a, n + 2 * a), dtype=bool)
    padded[a : a + m, a : a + n] = mask
    out = np.zeros_like(mask, dtype=bool)
    for di in range(2 * a + 1):
        for dj in range(2 * a + 1):
            out |= padded[di : di + m, dj : dj + n]
    return out


def high_value_set(
    belief: np.ndarray, inspected: np.ndarray, region: np.ndarray, params: SearchParams
) -> np.ndarray:
    """(37): H_k = {c in U_k : p_c >= eps_d}, U_k = R_k minus D_k (33)."""
    return region & ~inspected & (belief >= params.eps_d)


def request_set(
    belief: np.ndarray,
    inspected: np.ndarray,
    region: np.ndarray,
    position: tuple[float, float],
    owner_view: np.ndarray,
    neighbours: Iterable[int],
    params: SearchParams,
) -> np.ndarray:
    """(35) restricted to cells the UAV believes a current neighbour owns (Table 2's owner maps).

    Cells not yet inspected, belief >= eps_d, Chebyshev distance 1..a from R_k and Euclidean distance
    <= l_max from q_k.
    """
    nbrs = np.fromiter(neighbours, dtype=np.int64)
    if nbrs.size == 0:
        return np.zeros_like(region, dtype=bool)
    layer = chebyshev_dilate(region, params.a) & ~region
    m, n = region.shape
    x = np.arange(m)[:, None] - position[0]
    y = np.arange(n)[None, :] - position[1]
    near = x * x + y * y <= params.l_max**2
    return layer & near & ~inspected & (belief >= params.eps_d) & np.isin(owner_view, nbrs)


def adaptation_trigger(
    belief: np.ndarray,
    high: np.ndarray,
    requested: np.ndarray,
    has_neighbour: bool,
    params: SearchParams,
) -> bool:
    """(40)-(41): chi_adp. Default: the paper's product chi_nbr chi_dep chi_req chi_bal; with
    params.early_balance: chi_nbr AND chi_req AND (chi_dep OR chi_bal), the text's "early" reading
    (the README's "choices" section reports both)."""
    chi_req = bool(requested.any())
    if not (has_neighbour and chi_req):
        return False
    chi_dep = not bool(high.any())
    m_loc, w_loc = float(belief[high].sum()), int(high.sum())
    m_req, w_req = float(belief[requested].sum()), int(requested.sum())
    chi_bal = (m_loc <= params.alpha_m * m_req) or (w_loc <= params.alpha_w * w_req)
    if params.early_balance:
        return chi_dep or chi_bal
    return chi_dep and chi_bal


def resolve_requests(
    owner: int,
    requests: Sequence[RegionRequest],
    region: np.ndarray,
    inspected: np.ndarray,
    records_by_cell: Mapping[Cell, Sequence[Record]],
) -> list[RegionGrant]:
    """(44)-(48) at owner l: each requested cell of R_l goes to the nearest requester (UAV index breaks
    ties, (46)); undetected ones are yielded (47), detected ones have their records returned (48).
    Every request gets a grant, possibly empty, so the requester learns what was not granted."""
    claims: dict[Cell, list[tuple[float, int]]] = {}
    for req in requests:
        qx, qy = req.position
        for c in req.cells:
            if region[c]:
                claims.setdefault(c, []).append(((c[0] - qx) ** 2 + (c[1] - qy) ** 2, req.src))
    winner = {c: min(v)[1] for c, v in claims.items()}
    grants = []
    for req in requests:
        yielded: list[Cell] = []
        returned: list[Record] = []
        for c in req.cells:
            if winner.get(c) != req.src:
                continue
            if inspected[c]:
                returned.extend(records_by_cell.get(c, ()))
            else:
                yielded.append(c)
        grants.append(
            RegionGrant(
                src=owner,
                dst=req.src,
                yielded=tuple(yielded),
                records=tuple(returned),
                nonce=req.nonce,
            )
        )
    return grants

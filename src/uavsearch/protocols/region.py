"""Responsibility-region negotiation (section 5.2.1-5.2.2) as pure functions and one transition table.

The request set (35), the triggers (36)-(41), the owner-side tie-break (45)-(46), the yields (47),
the returned records (48) and the updates (49)-(50). A cell changes state only through the table
`TRANSITIONS` (applied by `CellLedger`, which owns the cell states and derives R_k from them);
anything else is a `ProtocolError`. The robust hand-off that adds the OFFERED state and its
acknowledgements is in `uavsearch.protocols.handoff`.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from uavsearch.model.params import SearchParams
from uavsearch.protocols.messages import Cell, Record, RegionGrant, RegionRequest


class ProtocolError(RuntimeError):
    """A cell transition, or a region message, that no legal transition accepts."""


class Ownership(enum.IntEnum):
    """The hand-off state of one cell from one UAV's viewpoint (stored as int8 in `CellLedger`)."""

    NOT_MINE = 0
    MINE = 1  # in R_k: searched, planned over, yieldable
    OFFERED = 2  # robust only: offered to a requester, awaiting its RegionAck; neither searched nor owned


class Input(enum.Enum):
    """What happens to a cell (the columns of `TRANSITIONS`)."""

    YIELD = "yield"  # paper owner: (47) yields, (50) removes at once; the grant is sent
    OFFER = "offer"  # robust owner: (47) yields into an offer that awaits the requester's RegionAck
    ADOPT = "adopt"  # requester: (50) adds a granted cell (paper grant or accepted robust offer)
    ACCEPTED = "accepted"  # robust owner: the requester acknowledged the offer: the cell is its now
    REJECTED = "rejected"  # robust owner: the requester refused the offer: the cell comes back
    TAKE = "take"  # robust survivor: an estate cell of a UAV gone for good (`uavsearch.protocols.succession`)
    SETTLE = "settle"  # robust survivor: an offered cell that a takeover round put in the estate
    VOID = "void"  # robust: a UAV declared dead gives its region up before it is re-admitted


class Action(enum.Enum):
    """The side effect of a transition, as a host sees it (`RegionChanged.cause`)."""

    YIELD = "yield"  # the cell left R_k for a requester
    ADOPT = "adopt"  # the cell entered R_k from its previous owner
    RELEASE = "release"  # an offered cell is confirmed gone (R_k unchanged)
    RECLAIM = "reclaim"  # an offered cell is back in R_k
    TAKE = "takeover"  # a dead UAV's cell entered R_k
    VOID = "void"  # the cell left R_k (or an offer) because this UAV was declared dead


# (state, input) -> (action, next state), the h2 way; anything else is a ProtocolError. The paper
# protocol uses the first and third rows only: MINE -yield-> NOT_MINE at the owner, NOT_MINE -adopt->
# MINE at the requester, so between the two the cell has no owner, never two (Theorem 3). The robust
# protocol replaces the first row by OFFER and settles the offer with the last two. (OFFERED, ADOPT)
# is a cell offered to a peer that, having adopted it (the epoch proves it), offers it back before
# its acknowledgement arrived. TAKE and VOID are the succession of a UAV gone for good
# (`uavsearch.protocols.succession`): survivors take the cells nobody held, and the dead UAV, if it
# comes back, gives up everything it held before it may own again. SETTLE ends an offer whose cell
# the round put in the estate: its receiver is dead, or accepted it and has passed it on since
# (swarm seed 2216), so the cell is the round's to give, not the offerer's to reclaim.
TRANSITIONS: dict[tuple[Ownership, Input], tuple[Action, Ownership]] = {
    (Ownership.MINE, Input.YIELD): (Action.YIELD, Ownership.NOT_MINE),
    (Ownership.MINE, Input.OFFER): (Action.YIELD, Ownership.OFFERED),
    (Ownership.NOT_MINE, Input.ADOPT): (Action.ADOPT, Ownership.MINE),
    (Ownership.OFFERED, Input.ADOPT): (Action.ADOPT, Ownership.MINE),
    (Ownership.OFFERED, Input.ACCEPTED): (Action.RELEASE, Ownership.NOT_MINE),
    (Ownership.OFFERED, Input.REJECTED): (Action.RECLAIM, Ownership.MINE),
    (Ownership.NOT_MINE, Input.TAKE): (Action.TAKE, Ownership.MINE),
    (Ownership.OFFERED, Input.SETTLE): (Action.RELEASE, Ownership.NOT_MINE),
    (Ownership.MINE, Input.VOID): (Action.VOID, Ownership.NOT_MINE),
    (Ownership.OFFERED, Input.VOID): (Action.VOID, Ownership.NOT_MINE),
}


def rule(state: Ownership, event: Input | str) -> tuple[Action, Ownership]:
    """One row of `TRANSITIONS`: (action, next state), or ProtocolError."""
    try:
        inp = event if isinstance(event, Input) else Input(event)
        return TRANSITIONS[(state, inp)]
    except (KeyError, ValueError):
        name = event.value if isinstance(event, Input) else event
        raise ProtocolError(f"no transition from {state.name.lower()!r} on {name!r}") from None


def transition(state: Ownership, event: Input | str) -> Ownership:
    """The next state of one cell (`rule` without its action)."""
    return rule(state, event)[1]


class CellLedger:
    """One UAV's cell states, the only writer of its responsibility region R_k.

    Every change goes through `apply`, which looks every cell up in `TRANSITIONS` before changing
    any (a batch is all or nothing). `region` is a read-only boolean view, True where MINE, kept in
    step by `apply`, so planning and hosts read R_k at no cost. `epoch` is the robust hand-off's
    per-cell version: the highest transfer of the cell this UAV has taken part in.
    """

    def __init__(self, mine: np.ndarray) -> None:
        self._state = np.where(mine, np.int8(Ownership.MINE), np.int8(Ownership.NOT_MINE)).astype(np.int8)
        self._mine = np.array(mine, dtype=bool, copy=True)
        self.region = self._mine.view()
        self.region.flags.writeable = False
        self.epoch = np.zeros(self._mine.shape, dtype=np.int64)

    def state(self, cell: Cell) -> Ownership:
        return Ownership(int(self._state[cell]))

    @classmethod
    def from_states(cls, states: np.ndarray, epoch: np.ndarray) -> CellLedger:
        """A ledger exactly as journalled (`state_array`, `epoch`): a restarted UAV's, nothing else."""
        ledger = cls(np.asarray(states) == Ownership.MINE)
        ledger._state[...] = np.asarray(states, dtype=np.int8)
        ledger.epoch[...] = np.asarray(epoch, dtype=np.int64)
        return ledger

    def state_array(self) -> np.ndarray:
        """Every cell's state (a copy, as int8 `Ownership` values)."""
        return self._state.copy()

    def count(self, state: Ownership) -> int:
        return int((self._state == state).sum())

    def can(self, cells: Iterable[Cell], event: Input) -> bool:
        return all((self.state(c), event) in TRANSITIONS for c in cells)

    def apply(self, cells: Sequence[Cell], event: Input) -> Action | None:
        """Move every cell of `cells` on `event`; returns the action (None for no cells)."""
        if len(set(cells)) != len(cells):
            raise ProtocolError(f"a cell appears twice in one {Input(event).value!r} batch")
        rows = [rule(self.state(c), event) for c in cells]  # raises before anything changes
        for c, (_, nxt) in zip(cells, rows, strict=True):
            self._state[c] = nxt
            self._mine[c] = nxt is Ownership.MINE
        return rows[0][0] if rows else None


class Regions:
    """One UAV's view of the responsibility regions: its own cell states (`ledger`, the only writer
    of R_k) and who it believes owns every other cell (`owner`, -1 unknown; Table 2's owner map)."""

    def __init__(self, uav: int, initial_owner: np.ndarray) -> None:
        self.uav = uav
        self.owner = np.array(initial_owner, copy=True)
        self.ledger = CellLedger(self.owner == uav)

    @property
    def region(self) -> np.ndarray:
        """R_k: a read-only view of the cells MINE in the ledger."""
        return self.ledger.region

    def assign(self, cells: Iterable[Cell], owner: int) -> None:
        """This UAV now believes `owner` holds `cells`."""
        for c in cells:
            self.owner[c] = owner

    def void(self) -> tuple[Cell, ...]:
        """This UAV was declared dead: every cell it holds (MINE or OFFERED) becomes NOT_MINE, and it
        knows of no owner of what it believed its own. Returns the cells given up."""
        held = self.ledger.state_array()
        ci, cj = ((held == Ownership.MINE) | (held == Ownership.OFFERED)).nonzero()
        cells = tuple((int(i), int(j)) for i, j in zip(ci, cj, strict=True))
        self.ledger.apply(cells, Input.VOID)
        self.owner[self.owner == self.uav] = -1
        return cells

    def restore(self, mine: np.ndarray, ledger: CellLedger | None = None) -> None:
        """A restarted UAV's region: `mine` is R_k (the ledger, if given, is its journalled one)."""
        self.owner[(self.owner == self.uav) & ~mine] = -1
        self.owner[mine] = self.uav
        self.ledger = CellLedger(mine) if ledger is None else ledger

    def state(self) -> dict[str, Any]:
        """The cell states and epochs, for a crash journal (robust)."""
        states = self.ledger.state_array()
        ei, ej = np.nonzero(self.ledger.epoch)
        return {
            "mine": pack_mask(states == Ownership.MINE).hex(),
            "offered": pack_mask(states == Ownership.OFFERED).hex(),
            "epochs": [[int(i), int(j), int(self.ledger.epoch[i, j])] for i, j in zip(ei, ej, strict=True)],
        }

    def load(self, state: Mapping[str, Any]) -> None:
        """Carry on from `state()`: the journalled cell states and epochs become the ledger."""
        shape = self.owner.shape
        mine = unpack_mask(bytes.fromhex(state["mine"]), shape)
        offered = unpack_mask(bytes.fromhex(state["offered"]), shape)
        states = np.where(mine, Ownership.MINE, np.where(offered, Ownership.OFFERED, Ownership.NOT_MINE))
        epoch = np.zeros(shape, dtype=np.int64)
        for i, j, e in state["epochs"]:
            epoch[int(i), int(j)] = int(e)
        self.restore(mine, CellLedger.from_states(states, epoch))


def pack_mask(mask: np.ndarray) -> bytes:
    """A boolean map as bits, row-major (the wire and journal form of a region)."""
    return np.packbits(np.asarray(mask, dtype=bool).ravel()).tobytes()


def unpack_mask(data: bytes, shape: tuple[int, int]) -> np.ndarray:
    n = shape[0] * shape[1]
    if len(data) != (n + 7) // 8:
        raise ValueError(f"a {shape} mask packs into {(n + 7) // 8} bytes, got {len(data)}")
    return np.unpackbits(np.frombuffer(data, dtype=np.uint8), count=n).astype(bool).reshape(shape)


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
    <= l_max from q_k. params.request_cells="layer": (35) as printed, without the owner restriction
    (still none without a neighbour, chi_nbr).
    """
    nbrs = np.fromiter(neighbours, dtype=np.int64)
    if nbrs.size == 0:
        return np.zeros_like(region, dtype=bool)
    layer = chebyshev_dilate(region, params.a) & ~region
    m, n = region.shape
    x = np.arange(m)[:, None] - position[0]
    y = np.arange(n)[None, :] - position[1]
    near = x * x + y * y <= params.l_max**2
    cells = layer & near & ~inspected & (belief >= params.eps_d)
    if params.request_cells == "layer":
        return cells
    return cells & np.isin(owner_view, nbrs)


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

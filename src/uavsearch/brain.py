"""The per-UAV brain (Algorithm 3): sensor outcomes, messages and arrivals in; sensing, messages and
flights out. No I/O, no clock, no randomness: both the lockstep simulator and the agent runtime
host it unchanged.

Inputs: `set_neighbours`, `observe`, `on_message` (DSF, region request, region grant), `arrived`.
Outputs: `next_sense` (Sense or None when the detection phase is over), `dsf_flush`,
`region_requests`, the returns of `on_message`, `plan` (FlyTo or Loiter).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from uavsearch import kernels
from uavsearch.dsf import DsfNode
from uavsearch.messages import BrainMessage, Cell, DsfMessage, Record, RegionGrant, RegionRequest
from uavsearch.methods import MethodSpec
from uavsearch.model import (
    conditional_tables,
    detection_probability,
    field_of_view,
    update_window,
    voronoi_owner,
)
from uavsearch.params import SearchParams
from uavsearch.planning import select_waypoint
from uavsearch.region import (
    Ownership,
    ProtocolError,
    adaptation_trigger,
    high_value_set,
    request_set,
    resolve_requests,
    transition,
)


@dataclass(frozen=True)
class MissionSpec:
    """What every UAV knows at the start: parameters, the visible prior, all start poses.

    Ground truth (targets, the generating hotspot) is not here; only the sensor and the
    evaluation layer hold it.
    """

    params: SearchParams
    prior: np.ndarray
    starts: tuple[tuple[float, float], ...]
    headings: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.prior.shape != tuple(self.params.grid_size):
            raise ValueError(f"prior shape {self.prior.shape} != grid_size {self.params.grid_size}")
        if len(self.starts) != len(self.headings):
            raise ValueError("starts and headings differ in length")

    @cached_property
    def initial_owner(self) -> np.ndarray:
        return voronoi_owner(self.starts, self.params.grid_size)


@dataclass(frozen=True)
class Sense:
    cell: Cell
    attempt: int  # 0: first inspection, 1: the confirmation repeat


@dataclass(frozen=True)
class FlyTo:
    target: tuple[float, float]
    heading: float
    distance: float


@dataclass(frozen=True)
class Loiter:
    reason: str


@dataclass
class BrainStats:
    sensed: int = 0
    positives: int = 0
    fused_remote: int = 0
    requests_sent: int = 0
    cells_yielded: int = 0
    cells_adopted: int = 0
    region_changes: int = 0
    rejected: dict[str, int] = field(default_factory=dict)


class Brain:
    def __init__(self, uav: int, spec: MissionSpec, method: MethodSpec) -> None:
        if not 0 <= uav < len(spec.starts):
            raise ValueError(f"uav {uav} is not one of the {len(spec.starts)} UAVs of the mission")
        self.uav = uav
        self.params = p = spec.params
        self.method = method
        self.belief = np.array(spec.prior, dtype=float, order="C", copy=True)
        self.position: tuple[float, float] = (
            float(spec.starts[uav][0]),
            float(spec.starts[uav][1]),
        )
        self.heading = float(spec.headings[uav])
        self.owner_view = np.array(spec.initial_owner, copy=True)  # who this UAV believes owns what
        self.region = self.owner_view == uav  # R_k
        self.inspected = np.zeros(p.grid_size, dtype=bool)  # D_k
        self.records: dict[tuple[int, int], Record] = {}  # I_k, every record fused into belief
        self.records_by_cell: dict[Cell, list[Record]] = {}
        self.dsf = DsfNode(uav, p.n_r)
        self.neighbours: dict[int, tuple[float, float]] = {}
        self.stats = BrainStats()
        self._l1, self._l0 = conditional_tables(p)
        self._seq = 0
        self._sensing: Sense | None = None  # committed sensing action awaiting its outcome
        self._confirm: list[Cell] = []
        self._confirmed: set[Cell] = set()
        self._nonce = 0
        self._open_requests: dict[tuple[int, int], tuple[Cell, ...]] = {}
        self._begin_detection()

    # -- neighbourhood -------------------------------------------------------------------------
    def set_neighbours(self, neighbours: Mapping[int, tuple[float, float]]) -> None:
        """N_k(t) (10): the UAVs currently within d_com, with their positions."""
        self.neighbours = {k: v for k, v in neighbours.items() if k != self.uav}

    # -- detection phase (section 5.1) -----------------------------------------------------------
    def _begin_detection(self) -> None:
        fi, fj, fd = field_of_view(self.position, self.heading, self.params)
        self._fov_i, self._fov_j = fi, fj
        self._fov_pd = np.asarray(detection_probability(fd, self.params), dtype=float)

    def next_sense(self) -> Sense | None:
        """The next cell of C_k = F_k cap R_k minus D_k in non-increasing p P_D (Theorem 2), the
        pending confirmation repeat first; None when the detection phase is over.

        The returned action is committed: until `observe` reports its outcome the same action is
        returned again, and the cell is never yielded to a requester (an asynchronous runtime may
        answer requests while the sensor is busy)."""
        if self._sensing is not None:
            return self._sensing
        if self._confirm:
            self._sensing = Sense(self._confirm.pop(0), attempt=1)
            return self._sensing
        fi, fj = self._fov_i, self._fov_j
        cand = self.region[fi, fj] & ~self.inspected[fi, fj]
        if not cand.any():
            return None
        score = np.where(cand, self.belief[fi, fj] * self._fov_pd, -1.0)
        k = int(np.argmax(score))
        self._sensing = Sense((int(fi[k]), int(fj[k])), attempt=0)
        return self._sensing

    def observe(self, cell: Cell, z: int) -> Record:
        """Fuse the outcome of sensing `cell` from the current pose (Algorithm 1); returns the record."""
        if self._sensing is not None and self._sensing.cell == cell:
            self._sensing = None
        d = math.hypot(cell[0] - self.position[0], cell[1] - self.position[1])
        rec = Record(
            origin=self.uav,
            seq=self._seq,
            cell=cell,
            z=1 if z else 0,
            pd=float(detection_probability(d, self.params)),
            pf=self.params.p_fa,
        )
        self._seq += 1
        self._fuse(rec)
        self.inspected[cell] = True
        self.stats.sensed += 1
        if rec.z == 1:
            self.stats.positives += 1
            if self.method.dsf:
                self.dsf.add_local(rec)
            if cell not in self._confirmed and self.belief[cell] >= self.params.eps_c:
                self._confirmed.add(cell)  # one repeat, never more
                self._confirm.append(cell)
        return rec

    def _fuse(self, rec: Record) -> bool:
        if rec.id in self.records:
            return False
        self.records[rec.id] = rec
        self.records_by_cell.setdefault(rec.cell, []).append(rec)
        lo = self.params.clip
        i0, i1, j0, j1 = update_window(rec.cell, self.params)
        kernels.belief_update_kernel(
            self.belief,
            rec.cell[0],
            rec.cell[1],
            rec.z,
            rec.pd,
            rec.pf,
            self._l1,
            self._l0,
            lo,
            1.0 - lo,
            i0,
            i1,
            j0,
            j1,
        )
        return True

    # -- communication (section 4) --------------------------------------------------------------
    def dsf_flush(self) -> list[DsfMessage]:
        """Algorithm 2 session start when chi_dsf (28) holds: innovations to every neighbour."""
        if not self.method.dsf:
            return []
        return self.dsf.flush(self.neighbours)

    def on_message(self, msg: BrainMessage) -> list[BrainMessage]:
        """Dispatch one received message; returns the messages to send in response."""
        if msg.dst != self.uav:
            self._reject("wrong_destination")
            return []
        if not self._cells_on_grid(msg):
            self._reject("cell_outside_grid")
            return []
        if isinstance(msg, DsfMessage):
            return list(self.on_dsf(msg))
        if isinstance(msg, RegionRequest):
            return list(self.on_region_requests([msg]))
        if isinstance(msg, RegionGrant):
            self.on_region_grant(msg)
            return []
        self._reject("unknown_kind")
        return []

    def _cells_on_grid(self, msg: BrainMessage) -> bool:
        """Every cell a message names lies on the grid (a peer's bad cell must not reach a kernel)."""
        m, n = self.params.grid_size
        if isinstance(msg, DsfMessage):
            cells = [r.cell for r in msg.records]
        elif isinstance(msg, RegionRequest):
            cells = list(msg.cells)
        else:
            cells = [*msg.yielded, *(r.cell for r in msg.records)]
        return all(0 <= i < m and 0 <= j < n for i, j in cells)

    def on_dsf(self, msg: DsfMessage) -> list[DsfMessage]:
        if not self.method.dsf:
            self._reject("dsf_disabled")
            return []
        new, forwards = self.dsf.receive(msg, self.neighbours)
        for rec in new:
            if self._fuse(rec):
                self.stats.fused_remote += 1
            self.inspected[rec.cell] = True  # a received positive record marks its cell inspected
        return forwards

    # -- region negotiation (section 5.2.2) -------------------------------------------------------
    def region_requests(self) -> list[RegionRequest]:
        """(35)-(41): when chi_adp holds, the request set and q_k to every current neighbour."""
        if not self.method.adapt or not self.neighbours:
            return []
        high = high_value_set(self.belief, self.inspected, self.region, self.params)
        req = request_set(
            self.belief,
            self.inspected,
            self.region,
            self.position,
            self.owner_view,
            self.neighbours.keys(),
            self.params,
        )
        if not adaptation_trigger(self.belief, high, req, bool(self.neighbours), self.params):
            return []
        ci, cj = np.nonzero(req)
        cells = tuple((int(i), int(j)) for i, j in zip(ci, cj, strict=True))
        self._nonce += 1
        out = []
        for nb in sorted(self.neighbours):
            self._open_requests[(nb, self._nonce)] = cells
            out.append(
                RegionRequest(src=self.uav, dst=nb, position=self.position, cells=cells, nonce=self._nonce)
            )
        self.stats.requests_sent += len(out)
        return out

    def on_region_requests(self, requests: Sequence[RegionRequest]) -> list[RegionGrant]:
        """Owner side: the tie-break (46), yields (47) and returned records (48); yields leave R_l
        at once (50), before the grant is sent."""
        if not self.method.adapt:
            self._reject("adaptation_disabled")
            return []
        busy = self.inspected
        if self._sensing is not None:  # the cell under the sensor is not given away
            busy = self.inspected.copy()
            busy[self._sensing.cell] = True
        grants = resolve_requests(self.uav, requests, self.region, busy, self.records_by_cell)
        changed = False
        for g in grants:
            for c in g.yielded:
                transition(Ownership.MINE if self.region[c] else Ownership.NOT_MINE, "yield")
                self.region[c] = False
                self.owner_view[c] = g.dst
                changed = True
            self.stats.cells_yielded += len(g.yielded)
        if changed:
            self.stats.region_changes += 1
        return grants

    def on_region_grant(self, grant: RegionGrant) -> None:
        """Requester side: adopt yielded cells (50), fuse returned records (49)."""
        asked = self._open_requests.pop((grant.src, grant.nonce), None)
        if asked is None:
            self._reject("unsolicited_grant")
            return
        asked_set = set(asked)
        for c in grant.yielded:
            if c not in asked_set:
                raise ProtocolError(f"UAV {grant.src} yielded cell {c} that UAV {self.uav} did not request")
            try:
                transition(Ownership.MINE if self.region[c] else Ownership.NOT_MINE, "adopt")
            except ProtocolError:
                raise ProtocolError(f"cell {c} granted to UAV {self.uav}, which already owns it") from None
        for c in grant.yielded:
            self.region[c] = True
            self.owner_view[c] = self.uav
        returned = set()
        for rec in grant.records:
            self._fuse(rec)
            self.inspected[rec.cell] = True
            returned.add(rec.cell)
        for c in asked_set.difference(grant.yielded, returned):
            if self.owner_view[c] == grant.src:
                self.owner_view[c] = -1  # not (or no longer) the asked neighbour's: stop asking it
        if grant.yielded:
            self.stats.cells_adopted += len(grant.yielded)
            self.stats.region_changes += 1

    # -- motion planning (section 5.2.3) ------------------------------------------------------------
    def plan(self) -> FlyTo | Loiter:
        active = self.region & ~self.inspected  # U_k
        high = active & (self.belief >= self.params.eps_d)  # H_k
        choice = select_waypoint(self.belief, active, high, self.position, self.params)
        if choice is None:
            return Loiter("responsibility region exhausted")
        target = (float(choice.cell[0]), float(choice.cell[1]))
        dist = math.hypot(target[0] - self.position[0], target[1] - self.position[1])
        return FlyTo(target=target, heading=choice.heading, distance=dist)

    def arrived(self, position: tuple[float, float], heading: float) -> None:
        """The UAV reached a waypoint: a new stationary detection phase begins there."""
        self.position = (float(position[0]), float(position[1]))
        self.heading = float(heading)
        self._begin_detection()

    def _reject(self, reason: str) -> None:
        self.stats.rejected[reason] = self.stats.rejected.get(reason, 0) + 1

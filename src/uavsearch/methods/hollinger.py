"""Hollinger-TRO: the distributed data-fusion search of Hollinger et al. [24], adapted as in the paper
(section 7.2, Table 1): "belief prediction, pointwise-minimum fusion, complete belief-map and
planned-path exchange, implicit coordination, and a four-step receding-horizon search. Identity
target dynamics are used for stationary targets, and the common sector sensor replaces the source
same-cell observation model"; independent cells (no correlation kernel), a capture-state Bayesian
update; "8^4 = 4096 candidate paths per step, full-map and planned-path exchange every step", "one
short step per cycle".

What the paper says is listed above; everything below it leaves open, and is our choice:

- The map is u, the probability that a cell holds a target not yet found (the source's "non-capture"
  map), started at the visible prior and kept in `Brain.belief`, so the common detection phase
  orders candidates by u * P_D. Cells are independent: no correlation kernel.
- Prediction with identity dynamics is the identity map: there is no prediction step to compute.
- A negative (z = 0) is the independent-cell Bayes update u <- u (1 - P_D) / (u (1 - P_D) +
  (1 - u)(1 - P_F)) (`negative_update`), in [0, 1] with no clipping. A positive (z = 1) is a capture:
  the target there counts as found and u <- 0, so the base brain schedules no confirmation repeat
  (a found target is not searched for again; a false alarm zeroes an empty cell, which costs
  nothing but that cell). u never increases.
- Fusion: a neighbour's map is fused by u <- min(u, received) cell by cell (`fuse_min`), the
  source's conservative rule for maps of unknown common information. Fusion and the update commute
  with "never increases"; an older map fused late changes nothing it should not.
- Sensing: the common sector sensor and the rule of every method without regions: every visible
  cell this UAV has not inspected itself (`~inspected`). No re-looks by the same UAV: re-sensing
  adds no coverage and the coverage-normalised metrics would not count its cost, so a re-look
  would be an advantage the matched comparison gives no other method (the same rule as Global
  Greedy). Cells inspected by others stay sensable: that is where rho_rev comes from.
- Messages: once per detection phase, a `BeliefShare` to every neighbour within d_com: the whole
  map (G values, row-major), the cycle counter `step`, and the announced path: the current position
  followed by the not yet executed poses of the current plan (3 after a 4-step plan: 4 positions,
  8 values; with the 3 header values 1611 per message on 40 x 40, the paper's Table 6 ratio).
- Planning: `uavsearch.model.paths.best_path` over 8 moves of one cell, 4 steps (4096 paths), no turn
  limit, no discount; value = u with the cells this UAV inspected set to 0 (it will not sense them
  again) and, for implicit coordination, every cell in the FoV of a pose announced by a
  lower-index neighbour multiplied by (1 - P_D) of that pose (the value left after the
  neighbour's planned looks, the source's joint capture objective on the union of FoVs). Only
  lower-index UAVs' paths are deferred to, in the order of the source's sequential allocation, so
  two UAVs never both dodge each other. A neighbour's path is forgotten when it leaves the
  neighbour set or after `PATH_TTL` cycles; a newer `step` replaces an older one.
- One step executed per cycle: FlyTo the centre of the first cell of the best path, heading the
  move's angle (diagonal moves are sqrt(2) long). The start is planned from its nearest cell.
- Exhausted neighbourhood: when the best path's gain is below `floor` = min(prior) * P_D(R_max)
  (less than one never-inspected cell of the prior floor seen at the FoV edge), the UAV heads,
  one lattice step per cycle, toward the cell maximising value / (1 + distance) (the same masked
  value), and announces up to 4 such steps; when no value is left anywhere it loiters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uavsearch.methods.spec import BrainView, FlyTo, Loiter, MethodSpec, Planner
from uavsearch.model.belief import detection_probability, field_of_view
from uavsearch.model.params import SearchParams
from uavsearch.model.paths import MOVES, N_HEADINGS, best_path, heading_angle, nearest_heading
from uavsearch.protocols.messages import BeliefShare, BrainMessage, Cell, Record

HORIZON = 4  # moves per planned path (8^4 = 4096 candidate paths)
PATH_TTL = 3  # cycles a neighbour's announced path is kept without a newer one


def fuse_min(u: np.ndarray, received: np.ndarray) -> np.ndarray:
    """Pointwise-minimum fusion of two "not yet found" maps: never above either input."""
    return np.minimum(u, received)


def negative_update(u: float, pd: float, pf: float) -> float:
    """Independent-cell Bayes update of u after a negative outcome (z = 0) with P_D = pd, P_F = pf."""
    miss = u * (1.0 - pd)
    den = miss + (1.0 - u) * (1.0 - pf)
    return 0.0 if den <= 0.0 else min(u, miss / den)


def pose_headings(path: tuple[tuple[float, float], ...]) -> list[tuple[tuple[float, float], float]]:
    """The announced poses after the first position, each with the heading of the move into it (a
    repeated position keeps the previous heading; it adds no new look)."""
    out: list[tuple[tuple[float, float], float]] = []
    for a, b in zip(path, path[1:], strict=False):
        if a == b:
            continue
        out.append((b, math.atan2(b[1] - a[1], b[0] - a[0])))
    return out


def defer_to_paths(
    value: np.ndarray, paths: list[tuple[tuple[float, float], ...]], params: SearchParams
) -> np.ndarray:
    """`value` after the planned looks of announced paths: each cell in the FoV of an announced pose
    is multiplied by (1 - P_D) at that pose's distance (a new array)."""
    out = np.array(value, dtype=float, copy=True)
    for path in paths:
        for pos, heading in pose_headings(path):
            fi, fj, fd = field_of_view(pos, heading, params)
            out[fi, fj] *= 1.0 - np.asarray(detection_probability(fd, params), dtype=float)
    return out


def step_toward(cell: Cell, target: Cell, grid: tuple[int, int], steps: int) -> tuple[Cell, ...]:
    """Up to `steps` lattice moves from `cell` toward `target`, each the move that brings the next cell
    closest to it (ties to the lower heading index); stops at the target."""
    m, n = grid
    out: list[Cell] = []
    i, j = cell
    for _ in range(steps):
        if (i, j) == target:
            break
        best: tuple[float, Cell] | None = None
        for h in range(N_HEADINGS):
            ni, nj = i + int(MOVES[h, 0]), j + int(MOVES[h, 1])
            if 0 <= ni < m and 0 <= nj < n:
                d = math.hypot(target[0] - ni, target[1] - nj)
                if best is None or d < best[0] - 1e-12:
                    best = (d, (ni, nj))
        if best is None:  # a 1 x 1 grid: no move at all
            break
        i, j = best[1]
        out.append(best[1])
    return tuple(out)


@dataclass(frozen=True)
class AnnouncedPath:
    step: int  # the sender's cycle counter
    heard: int  # this UAV's cycle counter when it arrived
    path: tuple[tuple[float, float], ...]


class HollingerPlanner(Planner):
    """The Hollinger-TRO adaptation (see the module docstring for every choice)."""

    kinds = (BeliefShare,)

    def __init__(self, brain: BrainView) -> None:
        super().__init__(brain)
        self._cycle = 0
        self._share_due = True  # the first detection phase is at the start pose
        self._rest: tuple[Cell, ...] = ()  # the planned poses not yet flown
        self._paths: dict[int, AnnouncedPath] = {}
        self.floor = float(np.min(brain.spec.prior)) * brain.params.pd_at_rmax

    # -- sensing and the map --------------------------------------------------------------------
    def update_belief(self, rec: Record) -> None:
        """Independent cells: a negative is `negative_update` of its own cell, a positive a capture."""
        belief = self.brain.belief
        if rec.z == 1:
            belief[rec.cell] = 0.0  # capture: this target is found
        else:
            belief[rec.cell] = negative_update(float(belief[rec.cell]), rec.pd, rec.pf)

    # -- messages ---------------------------------------------------------------------------------
    def share(self) -> list[BrainMessage]:
        if not self._share_due:
            return []
        self._share_due = False
        b = self.brain
        if not b.neighbours:
            return []
        shape = (int(b.belief.shape[0]), int(b.belief.shape[1]))
        values = tuple(b.belief.ravel().tolist())
        path = (b.position, *((float(i), float(j)) for i, j in self._rest))
        return [
            BeliefShare(src=b.uav, dst=peer, step=self._cycle, shape=shape, values=values, path=path)
            for peer in sorted(b.neighbours)
        ]

    def handle(self, msg: BrainMessage) -> list[BrainMessage]:
        assert isinstance(msg, BeliefShare)
        b = self.brain
        reason = self._bad_share(msg)
        if reason is not None:
            b.reject(reason, msg)
            return []
        received = np.asarray(msg.values, dtype=float).reshape(b.belief.shape)
        b.belief[...] = fuse_min(b.belief, received)
        old = self._paths.get(msg.src)
        if old is None or msg.step > old.step:
            self._paths[msg.src] = AnnouncedPath(msg.step, self._cycle, msg.path)
        return []

    def _bad_share(self, msg: BeliefShare) -> str | None:
        """Why a BeliefShare is refused, or None (the brain checked its sender)."""
        b = self.brain
        if tuple(msg.shape) != tuple(b.belief.shape):
            return "belief_shape"
        values = np.asarray(msg.values, dtype=float)
        if not (np.all(np.isfinite(values)) and np.all((values >= 0.0) & (values <= 1.0))):
            return "belief_values"
        m, n = b.params.grid_size
        for x, y in msg.path:
            if not (math.isfinite(x) and math.isfinite(y) and 0 <= round(x) < m and 0 <= round(y) < n):
                return "path_off_grid"
        return None

    # -- planning ---------------------------------------------------------------------------------
    def deferred_paths(self) -> list[tuple[tuple[float, float], ...]]:
        """The fresh announced paths of current lower-index neighbours (older ones are forgotten)."""
        b = self.brain
        self._paths = {
            k: a for k, a in self._paths.items() if k in b.neighbours and self._cycle - a.heard <= PATH_TTL
        }
        return [self._paths[k].path for k in sorted(self._paths) if k < b.uav]

    def plan_value(self) -> np.ndarray:
        """u, zero where this UAV already looked, after the looks lower-index neighbours announced."""
        b = self.brain
        value = np.where(b.inspected, 0.0, b.belief)
        paths = self.deferred_paths()
        return defer_to_paths(value, paths, b.params) if paths else value

    def _cell(self) -> Cell:
        b = self.brain
        m, n = b.params.grid_size
        return (min(max(round(b.position[0]), 0), m - 1), min(max(round(b.position[1]), 0), n - 1))

    def plan_cells(self) -> tuple[Cell, ...]:
        """The cells of the path to follow from the current cell (empty: nothing left anywhere)."""
        b = self.brain
        value = self.plan_value()
        cell = self._cell()
        choice = best_path(value, cell, nearest_heading(b.heading), b.params, depth=HORIZON)
        if choice is not None and choice.objective >= self.floor:
            return choice.cells
        if not value.any():
            return ()
        ii, jj = np.indices(value.shape)
        score = value / (1.0 + np.hypot(ii - b.position[0], jj - b.position[1]))
        k = int(np.argmax(score))
        target = (k // value.shape[1], k % value.shape[1])
        return step_toward(cell, target, b.params.grid_size, HORIZON)

    def plan(self) -> FlyTo | Loiter:
        cells = self.plan_cells()
        if not cells:
            self._rest = ()
            return Loiter("no value left to search")
        cell = self._cell()
        first = cells[0]
        h = next(k for k in range(N_HEADINGS) if tuple(MOVES[k]) == (first[0] - cell[0], first[1] - cell[1]))
        self._rest = cells
        target = (float(first[0]), float(first[1]))
        position = self.brain.position
        dist = math.hypot(target[0] - position[0], target[1] - position[1])
        return FlyTo(target=target, heading=heading_angle(h), distance=dist)

    def arrived(self) -> None:
        rest = self._rest
        at_first = bool(rest) and (float(rest[0][0]), float(rest[0][1])) == self.brain.position
        self._rest = rest[1:] if at_first else ()  # a flight cut short announces no stale plan
        self._cycle += 1
        self._share_due = True


HOLLINGER = MethodSpec(
    "hollinger",
    "Hollinger-TRO: min-fused maps and paths sent, 4-step horizon, implicit coordination",
    HollingerPlanner,
    paper_name="Hollinger-TRO",
    paper_rank=7,
)

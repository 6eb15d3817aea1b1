"""Hou CVT-Auction-RHPC: the distributed cooperative search of Hou et al. [25] (an importance map,
centroidal Voronoi tessellation, auction-based task assignment and receding-horizon predictive
control), adapted as in the paper (section 7.2): "prior-weighted centroidal Voronoi decomposition,
auction-based task assignment, the published uncertainty update, a three-step planning horizon, and
the 45 [degree] heading-change limit. The common obstacle-free sensing, motion, and timing conditions
replace the source environment"; section 7.3: "global task auction over 32 CVT subtasks followed by
three-step RHPC", "one short step per cycle"; Table 6: about 17 values per message.

What the paper says is listed above; everything below it leaves open, and is our choice:

- Subtasks: `cvt_subtasks`, Lloyd iterations on the cell centres weighted by the visible prior
  (weighted centroids, cells to their nearest generator, ties to the lower generator index), from a
  deterministic weighted farthest-point start (the prior's maximum first, then the cell maximising
  prior * squared distance to the chosen ones), until the labels stop changing or `CVT_ITERATIONS`;
  a generator left without cells is moved to the worst-served cell. Every UAV computes the same 32
  subtasks from the common prior: no message is needed for them.
- The uncertainty update (the paper gives no equation): an uncertainty mu per cell starts at 1 and
  every negative look multiplies it by (1 - P_D(d)), d the sensing distance; a positive look is a
  found target (or a false alarm) and zeroes the cell. The importance I = prior * mu is kept in
  the brain's belief, so the common detection phase orders candidates by I * P_D, and a positive leaves
  no confirmation repeat. Cells are independent (no correlation kernel); no map is exchanged.
- Sensing: the rule of every method without regions, every visible cell this UAV has not inspected
  itself (`~inspected`), so the same cell may be inspected by several UAVs (rho_rev).
- Remaining importance of a task = the sum of I over its cells this UAV has not inspected (the rest
  it will never sense again); the task's goal is the centroid of that remaining importance.
- Auction (consensus-based, over the network: neighbours within d_com, several hops by repetition
  over cycles): each UAV keeps per task the best known bid and its winner, and a done set. The bid of
  a UAV for a task is remaining importance / (1 + distance to the task's goal) (`task_bids`). A UAV
  without a task (never had one, was outbid, or its task is done) claims the task of highest bid
  among those not done and not held by a higher bid (`choose_task`; equal bids: the lower UAV index,
  then the lower task index); a holder only raises its own bid (max of its claim and its current
  bid), so a UAV closing in on its task is not outbid by a farther one. A task is done, in the view
  of any UAV, when its remaining importance falls below `DONE_FRACTION` of its prior mass (so when
  this UAV inspected all its cells). Once per detection phase a UAV sends `AuctionBids` to every
  neighbour: its whole table (every task with a known winner and not done, about one per UAV, 3
  values each) and its done set (which grows to most of the 32 tasks late in a trial: ~31 values
  per message on average, the paper's ~17 suggests a shorter done list). On receipt
  (`merge_auction`): max consensus (higher bid wins, ties to the lower UAV index), done is a union
  and final; claims naming the receiver are ignored (a UAV's own claims are its own to make). A UAV
  whose task went to another or is done re-claims at its next plan.
- RHPC: `uavsearch.model.paths.best_path`, 3 moves of one lattice cell per path, each turning -45, 0 or
  +45 degrees (27 paths), no discount. Value = remaining importance (cells this UAV inspected set to
  0: it will not sense them again), cells of the UAV's task at full weight, every other cell at
  `OTHER_WEIGHT` = 0: the RHPC plans over its own subtask, the division of labour that the CVT and
  the auction exist for (cells outside the task are still sensed when they are in view). A
  cross-task weight is not in the source: 0.25 gives C_all ~0.15 (A) / ~0.19 (B) with rho_rev
  ~0.75, and 1 gives C_all ~0.13-0.18 with rho_rev ~0.81 on the 50-scene panels, since unique-cell
  coverage does not count a look at a cell another UAV already saw (both measured before the
  first-move rule below); 0 gives the paper's rho_rev (~0.55) and C_all 0.185 (A) / 0.239 (B).
  End cost = `TRAVEL_WEIGHT` * (mean remaining importance per uninspected cell of the task) *
  distance from the path's last cell to the task's goal: in units of the task's own value, so it
  dominates in empty background and yields to the gain near the task. Without a task (all done or
  held by higher bids) the UAV searches the rest of the grid: weight 1 everywhere, goal the
  uninspected cell maximising I / (1 + distance), scale its I. When nothing is left to sense it
  loiters.
- One step executed per cycle: FlyTo the first cell of the best path, heading that move's angle
  (diagonal moves are sqrt(2) long). The initial heading (radians, toward the map centre) is
  not on the lattice: the first move is one of the lattice headings within 45 degrees of it
  (`within_limit`), so the limit holds from the first step on. When no 3-move path stays on
  the grid, 2 then 1 move are tried; when no move stays on the grid the UAV turns in place by 45
  degrees toward its goal (FlyTo its own cell, distance 0): the 45 degree limit is never broken.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from uavsearch.methods.spec import BrainView, FlyTo, Loiter, MethodSpec, Planner
from uavsearch.model.paths import N_HEADINGS, PathChoice, best_path, heading_angle, nearest_heading
from uavsearch.protocols.messages import AuctionBids, BrainMessage, Record

N_TASKS = 32  # CVT subtasks (section 7.3)
HORIZON = 3  # moves per RHPC path
MAX_TURN = 1  # 45 degree units per move
CVT_ITERATIONS = 200  # Lloyd iterations at most (it stops earlier once the labels are stable)
DONE_FRACTION = 0.1  # a task is done below this fraction of its prior mass
OTHER_WEIGHT = 0.0  # path value of the cells outside the UAV's task (see the docstring)
TRAVEL_WEIGHT = 1.0  # end cost per cell of distance, in mean remaining task importance


# -- the CVT decomposition ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Subtasks:
    """A prior-weighted CVT of the grid: the task of every cell, the generators, the prior masses."""

    labels: np.ndarray  # (M, N) int64: the task of each cell
    centroids: np.ndarray  # (n, 2) float: generator (x, y) = (i, j) of each task
    mass: np.ndarray  # (n,) float: prior mass of each task

    @property
    def n(self) -> int:
        return len(self.mass)


def _grid_xy(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    i, j = np.indices(shape)
    return i.ravel().astype(float), j.ravel().astype(float)


def _check_weights(w: np.ndarray, n: int) -> None:
    if w.ndim != 2 or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ValueError("the CVT weights must be a 2-D map of positive finite values")
    if not 1 <= n <= w.size:
        raise ValueError(f"n={n} subtasks for {w.size} cells")


def _seed(x: np.ndarray, y: np.ndarray, w: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Weighted farthest-point start: argmax w, then argmax w * (squared distance to the chosen)."""
    d2 = np.full(x.shape, np.inf)
    chosen: list[int] = []
    for k in range(n):
        c = int(np.argmax(w if k == 0 else w * d2))
        chosen.append(c)
        dx, dy = x - x[c], y - y[c]
        d2 = np.minimum(d2, dx * dx + dy * dy)
    return x[chosen].copy(), y[chosen].copy()


def _assign(x: np.ndarray, y: np.ndarray, gx: np.ndarray, gy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest generator of every cell (ties to the lower index) and the squared distance to it."""
    dx = x[:, None] - gx[None, :]
    dy = y[:, None] - gy[None, :]
    d2 = dx * dx + dy * dy
    lab = np.argmin(d2, axis=1)
    return lab, d2[np.arange(len(x)), lab]


def _fill_empty(
    x: np.ndarray, y: np.ndarray, w: np.ndarray, gx: np.ndarray, gy: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Labels; a generator without cells moves to the cell of largest w * d2 (lowest index first)."""
    n = len(gx)
    lab, d2 = _assign(x, y, gx, gy)
    for _ in range(n):
        empty = np.flatnonzero(np.bincount(lab, minlength=n) == 0)
        if not len(empty):
            break
        c = int(np.argmax(w * d2))
        gx[empty[0]], gy[empty[0]] = x[c], y[c]
        lab, d2 = _assign(x, y, gx, gy)
    return lab, gx, gy


def cvt_subtasks(prior: np.ndarray, n: int = N_TASKS, iterations: int = CVT_ITERATIONS) -> Subtasks:
    """Prior-weighted Lloyd iterations (vectorised numpy: cells x generators distances)."""
    w2 = np.asarray(prior, dtype=float)
    _check_weights(w2, n)
    w = w2.ravel()
    x, y = _grid_xy(w2.shape)
    gx, gy = _seed(x, y, w, n)
    lab, gx, gy = _fill_empty(x, y, w, gx, gy)
    for _ in range(iterations):
        mass = np.bincount(lab, weights=w, minlength=n)
        gx = np.bincount(lab, weights=w * x, minlength=n) / mass
        gy = np.bincount(lab, weights=w * y, minlength=n) / mass
        new, gx, gy = _fill_empty(x, y, w, gx, gy)
        if np.array_equal(new, lab):
            break
        lab = new
    mass = np.bincount(lab, weights=w, minlength=n)
    return Subtasks(lab.reshape(w2.shape).astype(np.int64), np.stack([gx, gy], axis=1), mass)


def cvt_subtasks_reference(prior: np.ndarray, n: int = N_TASKS, iterations: int = CVT_ITERATIONS) -> Subtasks:
    """`cvt_subtasks` with plain loops over cells and generators: the reference."""
    w2 = np.asarray(prior, dtype=float)
    _check_weights(w2, n)
    m, k = w2.shape
    pts = [(float(i), float(j), float(w2[i, j])) for i in range(m) for j in range(k)]
    gens = _seed_reference(pts, n)
    lab = _fill_empty_reference(pts, gens)
    for _ in range(iterations):
        sums = [[0.0, 0.0, 0.0] for _ in range(n)]
        for (px, py, pw), g in zip(pts, lab, strict=True):
            sums[g][0] += pw
            sums[g][1] += pw * px
            sums[g][2] += pw * py
        gens = [(s[1] / s[0], s[2] / s[0]) for s in sums]
        new = _fill_empty_reference(pts, gens)
        if new == lab:
            break
        lab = new
    mass = np.zeros(n)
    for (_, _, pw), g in zip(pts, lab, strict=True):
        mass[g] += pw
    return Subtasks(np.array(lab, dtype=np.int64).reshape(m, k), np.array(gens), mass)


def _seed_reference(pts: list[tuple[float, float, float]], n: int) -> list[tuple[float, float]]:
    d2 = [math.inf] * len(pts)
    gens: list[tuple[float, float]] = []
    for k in range(n):
        best, c = -1.0, 0
        for idx, (_, _, pw) in enumerate(pts):
            score = pw if k == 0 else pw * d2[idx]
            if score > best:
                best, c = score, idx
        gens.append((pts[c][0], pts[c][1]))
        for idx, (px, py, _) in enumerate(pts):
            dx, dy = px - pts[c][0], py - pts[c][1]
            d2[idx] = min(d2[idx], dx * dx + dy * dy)
    return gens


def _assign_reference(
    pts: list[tuple[float, float, float]], gens: list[tuple[float, float]]
) -> tuple[list[int], list[float]]:
    lab, dist = [], []
    for px, py, _ in pts:
        best, g = math.inf, 0
        for k, (gx, gy) in enumerate(gens):
            dx, dy = px - gx, py - gy
            d = dx * dx + dy * dy
            if d < best:
                best, g = d, k
        lab.append(g)
        dist.append(best)
    return lab, dist


def _fill_empty_reference(
    pts: list[tuple[float, float, float]], gens: list[tuple[float, float]]
) -> list[int]:
    lab, dist = _assign_reference(pts, gens)
    for _ in range(len(gens)):
        empty = [k for k in range(len(gens)) if k not in set(lab)]
        if not empty:
            break
        c = max(range(len(pts)), key=lambda idx: (pts[idx][2] * dist[idx], -idx))
        gens[empty[0]] = (pts[c][0], pts[c][1])
        lab, dist = _assign_reference(pts, gens)
    return lab


@lru_cache(maxsize=8)
def _cached_subtasks(key: bytes, shape: tuple[int, int], n: int) -> Subtasks:
    prior = np.frombuffer(key, dtype=float).reshape(shape)
    t = cvt_subtasks(prior, n)
    for a in (t.labels, t.centroids, t.mass):
        a.setflags(write=False)
    return t


def shared_subtasks(prior: np.ndarray, n: int = N_TASKS) -> Subtasks:
    """The decomposition of `prior`, computed once per prior (read-only arrays, shared by brains)."""
    p = np.ascontiguousarray(prior, dtype=float)
    return _cached_subtasks(p.tobytes(), (int(p.shape[0]), int(p.shape[1])), n)


# -- the auction -----------------------------------------------------------------------------------
def task_bids(mass: np.ndarray, goals: np.ndarray, position: tuple[float, float]) -> np.ndarray:
    """Bid for every task: remaining importance / (1 + distance from `position` to the task's goal)."""
    d = np.hypot(goals[:, 0] - position[0], goals[:, 1] - position[1])
    return np.asarray(mass, dtype=float) / (1.0 + d)


def task_bids_reference(mass: np.ndarray, goals: np.ndarray, position: tuple[float, float]) -> np.ndarray:
    out = np.zeros(len(mass))
    for t in range(len(mass)):
        d = math.hypot(float(goals[t, 0]) - position[0], float(goals[t, 1]) - position[1])
        out[t] = float(mass[t]) / (1.0 + d)
    return out


def _outbids(bid: float, uav: int, best: float, winner: int) -> bool:
    return winner < 0 or bid > best or (bid == best and uav < winner)


def choose_task(
    bids: np.ndarray, best: np.ndarray, winner: np.ndarray, done: np.ndarray, uav: int
) -> int | None:
    """The task of highest positive bid among those not done and not held by a higher bid (equal
    bids: the lower UAV index wins; equal best bids: the lower task index); None if there is none."""
    free = (winner < 0) | (winner == uav) | (bids > best) | ((bids == best) & (uav < winner))
    ok = ~done & (bids > 0) & free
    if not ok.any():
        return None
    return int(np.argmax(np.where(ok, bids, -np.inf)))


def choose_task_reference(
    bids: np.ndarray, best: np.ndarray, winner: np.ndarray, done: np.ndarray, uav: int
) -> int | None:
    pick: int | None = None
    for t in range(len(bids)):
        b = float(bids[t])
        if done[t] or b <= 0:
            continue
        if int(winner[t]) != uav and not _outbids(b, uav, float(best[t]), int(winner[t])):
            continue
        if pick is None or b > float(bids[pick]):
            pick = t
    return pick


def merge_auction(
    best: np.ndarray,
    winner: np.ndarray,
    done: np.ndarray,
    claims: np.ndarray,
    done_in: Sequence[int],
    uav: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Max consensus of a received table into (best, winner, done), new arrays: a claim (task,
    winner, bid) replaces the known one when its bid is higher (equal: the lower UAV index); done is a
    union and clears the claims of its tasks; claims naming `uav` (the receiver) are ignored."""
    best, winner, done = best.copy(), winner.copy(), done.copy()
    done[np.asarray(done_in, dtype=np.int64)] = True
    c = np.asarray(claims, dtype=float).reshape(-1, 3)
    t, w, b = c[:, 0].astype(np.int64), c[:, 1].astype(np.int64), c[:, 2]
    keep = (w != uav) & ~done[t]
    t, w, b = t[keep], w[keep], b[keep]
    order = np.lexsort((w, -b, t))  # per task: highest bid, then lowest winner first
    t, w, b = t[order], w[order], b[order]
    first = np.ones(len(t), dtype=bool)
    first[1:] = t[1:] != t[:-1]
    t, w, b = t[first], w[first], b[first]
    win = (winner[t] < 0) | (b > best[t]) | ((b == best[t]) & (w < winner[t]))
    best[t[win]] = b[win]
    winner[t[win]] = w[win]
    best[done] = -np.inf
    winner[done] = -1
    return best, winner, done


def merge_auction_reference(
    best: np.ndarray,
    winner: np.ndarray,
    done: np.ndarray,
    claims: np.ndarray,
    done_in: Sequence[int],
    uav: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    best, winner, done = best.copy(), winner.copy(), done.copy()
    for t in done_in:
        done[int(t)] = True
    for t, w, b in np.asarray(claims, dtype=float).reshape(-1, 3):
        ti, wi = int(t), int(w)
        if wi == uav or done[ti]:
            continue
        if _outbids(float(b), wi, float(best[ti]), int(winner[ti])):
            best[ti], winner[ti] = float(b), wi
    for t in range(len(done)):
        if done[t]:
            best[t], winner[t] = -np.inf, -1
    return best, winner, done


def _angle_off(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def within_limit(heading: float) -> tuple[int, ...]:
    """The lattice headings at most 45 degrees from `heading` (radians): the moves allowed next."""
    return tuple(k for k in range(N_HEADINGS) if _angle_off(heading_angle(k), heading) <= math.pi / 4 + 1e-9)


def _turn_toward(heading: float, position: tuple[float, float], goal: tuple[float, float]) -> int:
    """A lattice heading at most 45 degrees from `heading`, other than `heading` itself, closest to
    the direction of `goal` (ties to the higher index): a turn in place within the limit."""
    want = math.atan2(goal[1] - position[1], goal[0] - position[0])
    turns = [k for k in within_limit(heading) if _angle_off(heading_angle(k), heading) > 1e-9]
    return min(turns, key=lambda k: (_angle_off(heading_angle(k), want), -k))


# -- the brain ---------------------------------------------------------------------------------------
class HouPlanner(Planner):
    """Hou CVT-Auction-RHPC on the common sensor (see the module docstring)."""

    kinds = (AuctionBids,)

    def __init__(self, brain: BrainView) -> None:
        super().__init__(brain)
        self.uav = brain.uav
        self.params = brain.params
        self.n_uavs = brain.team_size
        self.prior = np.array(brain.spec.prior, dtype=float)
        self.uncertainty = np.ones(self.prior.shape)  # mu
        self.found = np.zeros(self.prior.shape, dtype=bool)
        self.tasks = shared_subtasks(self.prior)
        n = self.tasks.n
        self._labels = self.tasks.labels.ravel()
        self.best_bid = np.full(n, -np.inf)
        self.winner = np.full(n, -1, dtype=np.int64)
        self.done = np.zeros(n, dtype=bool)
        self.task: int | None = None
        self.turns_in_place = 0
        self._share_due = True
        self._gx, self._gy = (a.astype(float) for a in np.indices(self.prior.shape))

    # -- sensing and the uncertainty map ------------------------------------------------------------
    def update_belief(self, rec: Record) -> None:
        """mu <- mu (1 - P_D) on a negative; a positive is a found target: I <- 0."""
        c = rec.cell
        if rec.z:
            self.found[c] = True
        else:
            self.uncertainty[c] *= 1.0 - rec.pd
        self.brain.belief[c] = 0.0 if self.found[c] else self.prior[c] * self.uncertainty[c]

    # -- messages -----------------------------------------------------------------------------------
    def share(self) -> list[BrainMessage]:
        """Once per detection phase: the auction table and the done set to every neighbour."""
        if not self._share_due:
            return []
        self._share_due = False
        held = np.flatnonzero(self.winner >= 0)
        claims = tuple((int(t), int(self.winner[t]), float(self.best_bid[t])) for t in held)
        done = tuple(int(t) for t in np.flatnonzero(self.done))
        return [
            AuctionBids(src=self.uav, dst=peer, claims=claims, done=done)
            for peer in sorted(self.brain.neighbours)
        ]

    def handle(self, msg: BrainMessage) -> list[BrainMessage]:
        assert isinstance(msg, AuctionBids)
        reason = self._bad_bids(msg)
        if reason is not None:
            self.brain.reject(reason, msg)
            return []
        claims = np.array([(t, w, b) for t, w, b in msg.claims], dtype=float).reshape(-1, 3)
        self.best_bid, self.winner, self.done = merge_auction(
            self.best_bid, self.winner, self.done, claims, msg.done, self.uav
        )
        self._drop_lost_task()
        return []

    def _bad_bids(self, msg: AuctionBids) -> str | None:
        n = self.tasks.n  # (the brain checked the sender)
        try:
            claims = [(int(t), int(w), float(b)) for t, w, b in msg.claims]
            done = [int(t) for t in msg.done]
        except (TypeError, ValueError):
            return "auction_malformed"
        if any(not 0 <= t < n for t, _, _ in claims) or any(not 0 <= t < n for t in done):
            return "auction_task_outside"
        if any(not 0 <= w < self.n_uavs for _, w, _ in claims):
            return "auction_unknown_winner"
        if any(not (math.isfinite(b) and b >= 0.0) for _, _, b in claims):
            return "auction_bad_bid"
        return None

    def _drop_lost_task(self) -> None:
        t = self.task
        if t is not None and (self.done[t] or self.winner[t] != self.uav):
            self.task = None

    # -- planning -------------------------------------------------------------------------------------
    def remaining(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The value this UAV can still sense (I, 0 where it inspected), the remaining importance of
        every task, and every task's goal (the centroid of that importance; the generator if none)."""
        value = np.where(self.brain.inspected, 0.0, self.brain.belief)
        v = value.ravel()
        n = self.tasks.n
        mass = np.bincount(self._labels, weights=v, minlength=n)
        sx = np.bincount(self._labels, weights=v * self._gx.ravel(), minlength=n)
        sy = np.bincount(self._labels, weights=v * self._gy.ravel(), minlength=n)
        safe = np.where(mass > 0, mass, 1.0)
        goals = np.where((mass > 0)[:, None], np.stack([sx / safe, sy / safe], axis=1), self.tasks.centroids)
        return value, mass, goals

    def _auction(self, mass: np.ndarray, goals: np.ndarray) -> None:
        """Done tasks in this UAV's view, then keep (raising the bid) or claim a task."""
        newly = ~self.done & (mass < DONE_FRACTION * self.tasks.mass)
        if newly.any():
            self.done |= newly
            self.best_bid[self.done] = -np.inf
            self.winner[self.done] = -1
            self._drop_lost_task()
        bids = task_bids(mass, goals, self.brain.position)
        if self.task is not None:
            self.best_bid[self.task] = max(float(self.best_bid[self.task]), float(bids[self.task]))
            return
        t = choose_task(bids, self.best_bid, self.winner, self.done, self.uav)
        if t is not None:
            self.task = t
            self.best_bid[t] = float(bids[t])
            self.winner[t] = self.uav

    def objective(self) -> tuple[np.ndarray, np.ndarray, tuple[float, float]] | None:
        """Runs the auction step; the RHPC value map, end cost and goal, or None if nothing is left."""
        value, mass, goals = self.remaining()
        self._auction(mass, goals)
        if not value.any():
            return None
        if self.task is not None:
            in_task = self.tasks.labels == self.task
            plan_value = np.where(in_task, value, OTHER_WEIGHT * value)
            goal = (float(goals[self.task, 0]), float(goals[self.task, 1]))
            scale = float(mass[self.task]) / max(int(np.count_nonzero(in_task & ~self.brain.inspected)), 1)
        else:
            plan_value = value
            position = self.brain.position
            d = np.hypot(self._gx - position[0], self._gy - position[1])
            k = np.unravel_index(int(np.argmax(value / (1.0 + d))), value.shape)
            goal = (float(k[0]), float(k[1]))
            scale = float(value[k])
        dist = np.hypot(self._gx - goal[0], self._gy - goal[1])
        return plan_value, TRAVEL_WEIGHT * scale * dist, goal

    def rhpc(self, value: np.ndarray, end_cost: np.ndarray) -> PathChoice | None:
        """The best path of `HORIZON` moves (fewer near the edge) within the 45 degree turn limit."""
        position, heading = self.brain.position, self.brain.heading
        cell = (int(round(position[0])), int(round(position[1])))
        h = nearest_heading(heading)
        first = within_limit(heading)  # off the lattice (the start): within 45 degrees of it
        for depth in range(HORIZON, 0, -1):
            choice = best_path(
                value,
                cell,
                h,
                self.params,
                depth=depth,
                max_turn=MAX_TURN,
                end_cost=end_cost,
                first_moves=first,
            )
            if choice is not None:
                return choice
        return None

    def plan(self) -> FlyTo | Loiter:
        """One RHPC step: the first move of the best path, or a 45 degree turn in place."""
        obj = self.objective()
        if obj is None:
            return Loiter("nothing left to sense")
        value, end_cost, goal = obj
        choice = self.rhpc(value, end_cost)
        position = self.brain.position
        if choice is None:
            self.turns_in_place += 1
            h = _turn_toward(self.brain.heading, position, goal)
            return FlyTo(target=position, heading=heading_angle(h), distance=0.0)
        target = (float(choice.cells[0][0]), float(choice.cells[0][1]))
        dist = math.hypot(target[0] - position[0], target[1] - position[1])
        return FlyTo(target=target, heading=heading_angle(choice.moves[0]), distance=dist)

    def arrived(self) -> None:
        self._share_due = True


HOU = MethodSpec(
    "hou",
    "Hou: prior-weighted CVT subtasks, auction, 3-step RHPC with a 45 degree turn limit",
    HouPlanner,
    paper_name="Hou CVT–Auction–RHPC",
    paper_rank=8,
)

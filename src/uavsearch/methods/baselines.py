"""The three message-free baselines of section 7.2: Global Greedy, Lawnmower and Random Waypoint.

Each is the brain of `uavsearch.brain` (the same sector sensor, prior, belief update and detection
order, Theorem 2) with its own waypoint rule, no responsibility regions at sensing time and no
messages. What the paper leaves open, and what we chose (also in the README, "choices"):

- Sensing without regions: "only cells in the current region-FoV intersection are interrogated" is
  read as the region methods' rule. These three interrogate every visible cell they have not
  inspected themselves (F_k minus D_k), so where their FoVs overlap a cell is inspected by two UAVs:
  that is what their rho_rev counts.
- Each keeps the proposed method's one-repeat confirmation of a positive (the brain's detection
  phase, `uavsearch.brain.detection`): it belongs to the common sensor, not to a protocol.
- Global Greedy: the detection-gain waypoint selection (52)-(63), unchanged, over the whole grid:
  U_k = cells not inspected by this UAV, H_k = those with belief >= eps_d.
- Lawnmower: a boustrophedon over the bounding box of the UAV's initial Voronoi region (5): lanes
  along the j axis `LANE` cells apart, waypoints `SPACING` cells apart, heading along the lane, each
  lane starting `SPACING` cells before the region's edge in its direction; the sweep starts at the box
  corner nearest the UAV. A waypoint is skipped when its FoV shows no
  uninspected cell of the region. After the sweep, the UAV flies to each uninspected cell of its
  region left (nearest first), so the sweep covers the region completely if the trial lasts. The
  region is fixed: the sweep is "over the initial responsibility regions", and sensing is not
  confined to it (the paper counts Lawnmower among the methods without regions, rho_rev 0.41).
- Random Waypoint: "random admissible waypoints": a cell drawn uniformly among the cells this UAV
  has not inspected (arriving there inspects it: the cell under the UAV is visible, so every leg
  finds new ground), and a heading drawn uniformly among the N_psi headings (57), from a numpy
  PCG64 stream seeded by (scene seed, UAV), so the same scene gives the same trial.
"""

from __future__ import annotations

import math

import numpy as np

from uavsearch.methods.proposed import DetectionGainPlanner
from uavsearch.methods.spec import BrainView, FlyTo, Loiter, MethodSpec, Planner
from uavsearch.model.belief import field_of_view, heading_grid

LANE = 4  # lawnmower lane spacing (cells): a lane sees +-2 cells sideways within R_max = 6
SPACING = 2  # lawnmower waypoint spacing along a lane (cells)
_STREAM = 0x52_57  # tags the random-waypoint stream ("RW") among a scene's seeded streams


class GlobalGreedyPlanner(DetectionGainPlanner):
    """Detection-gain waypoint selection (52)-(63) over the full grid without responsibility
    regions: U_k = every cell this UAV has not inspected."""

    exhausted = "every cell inspected"


def sweep_route(region: np.ndarray, start: tuple[float, float]) -> list[tuple[float, float, float]]:
    """The boustrophedon over the bounding box of `region`: (x, y, heading) poses, lanes along the
    j axis LANE cells apart, waypoints SPACING cells apart, from the box corner nearest `start`."""
    ii, jj = np.nonzero(region)
    if ii.size == 0:
        return []
    m, n = region.shape
    i0, i1, j0, j1 = int(ii.min()), int(ii.max()), int(jj.min()), int(jj.max())
    lanes = list(range(min(i0 + LANE // 2, i1), i1 + 1, LANE))
    if i1 - lanes[-1] > LANE // 2:
        lanes.append(i1)
    if abs(start[0] - i1) < abs(start[0] - i0):
        lanes.reverse()
    forward = abs(start[1] - j0) <= abs(start[1] - j1)
    route: list[tuple[float, float, float]] = []
    for lane in lanes:
        rows = region[max(0, lane - LANE // 2) : min(m, lane + LANE // 2 + 1)]
        cols = np.flatnonzero(rows.any(axis=0))
        cmin, cmax = int(cols.min()), int(cols.max())
        # each lane starts SPACING cells before the region's edge in its direction, so the sector
        # (which looks ahead) sees the cells at that edge: the same in both directions
        if forward:
            js = list(range(max(0, cmin - SPACING), cmax + 1, SPACING))
        else:
            js = list(range(min(n - 1, cmax + SPACING), cmin - 1, -SPACING))
        heading = math.pi / 2 if forward else -math.pi / 2
        route.extend((float(lane), float(j), heading) for j in js)
        forward = not forward
    return route


class LawnmowerPlanner(Planner):
    """Deterministic sweeping over the initial responsibility region (see the module docstring)."""

    def __init__(self, brain: BrainView) -> None:
        super().__init__(brain)
        self.sweep_region = brain.spec.initial_owner == brain.uav
        self.route = sweep_route(self.sweep_region, brain.position)
        self._leg = 0

    def _useful(self, pose: tuple[float, float, float]) -> bool:
        fi, fj, _ = field_of_view((pose[0], pose[1]), pose[2], self.brain.params)
        return bool((self.sweep_region[fi, fj] & ~self.brain.inspected[fi, fj]).any())

    def plan(self) -> FlyTo | Loiter:
        while self._leg < len(self.route) and not self._useful(self.route[self._leg]):
            self._leg += 1
        if self._leg < len(self.route):
            x, y, heading = self.route[self._leg]
            return self.fly_to((x, y), heading)
        left = self.sweep_region & ~self.brain.inspected
        ci, cj = np.nonzero(left)
        if ci.size == 0:
            return Loiter("sweep complete")
        position = self.brain.position
        d = np.hypot(ci - position[0], cj - position[1])
        k = int(np.lexsort((cj, ci, d))[0])
        return self.fly_to((float(ci[k]), float(cj[k])))

    def arrived(self) -> None:
        if self._leg < len(self.route) and self.route[self._leg][:2] == self.brain.position:
            self._leg += 1


class RandomWaypointPlanner(Planner):
    """Random admissible waypoints from a seeded stream (see the module docstring). A drawn
    waypoint is kept until the UAV arrives, so planning twice before arriving draws nothing new."""

    def __init__(self, brain: BrainView) -> None:
        super().__init__(brain)
        seed = brain.spec.seed
        seq = np.random.SeedSequence([seed & 0xFFFFFFFF, seed >> 32 & 0xFFFFFFFF, brain.uav, _STREAM])
        self.rng = np.random.Generator(np.random.PCG64(seq))
        self._headings = heading_grid(brain.params)
        self._planned: FlyTo | None = None

    def plan(self) -> FlyTo | Loiter:
        if self._planned is not None:
            return self._planned
        cells = np.flatnonzero(~self.brain.inspected)
        if cells.size == 0:
            return Loiter("every cell inspected")
        c = int(cells[int(self.rng.integers(cells.size))])
        heading = float(self._headings[int(self.rng.integers(self._headings.size))])
        n = self.brain.params.grid_size[1]
        self._planned = self.fly_to((float(c // n), float(c % n)), heading)
        return self._planned

    def arrived(self) -> None:
        self._planned = None


GLOBAL_GREEDY = MethodSpec(
    "global-greedy",
    "detection-gain waypoints over the whole grid, no regions, no messages",
    GlobalGreedyPlanner,
    paper_name="Global Greedy",
    paper_rank=4,
)
LAWNMOWER = MethodSpec(
    "lawnmower",
    "boustrophedon sweep of the initial Voronoi region, no messages",
    LawnmowerPlanner,
    paper_name="Lawnmower",
    paper_rank=5,
)
RANDOM_WAYPOINT = MethodSpec(
    "random-waypoint",
    "random admissible waypoints from a seeded stream, no messages",
    RandomWaypointPlanner,
    paper_name="Random Waypoint",
    paper_rank=6,
)

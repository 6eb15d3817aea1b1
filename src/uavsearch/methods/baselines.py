"""The three message-free baselines of section 7.2: Global Greedy, Lawnmower and Random Waypoint.

Each is the brain of `uavsearch.brain` (the same sector sensor, prior, belief update and detection
order, Theorem 2) with its own waypoint rule, no responsibility regions at sensing time and no
messages. What the paper leaves open, and what we chose (also in the README, "choices"):

- Sensing without regions: "only cells in the current region-FoV intersection are interrogated" is
  read as the region methods' rule. These three interrogate every visible cell they have not
  inspected themselves (F_k minus D_k), so where their FoVs overlap a cell is inspected by two UAVs:
  that is what their rho_rev counts.
- Each keeps the proposed method's one-repeat confirmation of a positive (`Brain.observe`): it
  belongs to the common sensor, not to a protocol.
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

from uavsearch.brain import Brain, FlyTo, Loiter, MissionSpec, UnregionedBrain
from uavsearch.methods import MethodSpec
from uavsearch.model.belief import field_of_view, heading_grid

LANE = 4  # lawnmower lane spacing (cells): a lane sees +-2 cells sideways within R_max = 6
SPACING = 2  # lawnmower waypoint spacing along a lane (cells)
_STREAM = 0x52_57  # tags the random-waypoint stream ("RW") among a scene's seeded streams


class _Unregioned(UnregionedBrain):
    """Flies straight to its waypoints."""

    def _fly(self, target: tuple[float, float], heading: float | None = None) -> FlyTo:
        """A straight flight to `target`; heading along the flight unless given."""
        dx, dy = target[0] - self.position[0], target[1] - self.position[1]
        if heading is None:
            heading = math.atan2(dy, dx) if (dx or dy) else self.heading
        return FlyTo(target=target, heading=heading, distance=math.hypot(dx, dy))


class GlobalGreedyBrain(_Unregioned):
    """Detection-gain waypoint selection over the full grid without responsibility regions (the
    base `plan` over U_k = all cells this UAV has not inspected)."""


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


class LawnmowerBrain(_Unregioned):
    """Deterministic sweeping over the initial responsibility region (see the module docstring)."""

    def __init__(self, uav: int, spec: MissionSpec, method: MethodSpec) -> None:
        super().__init__(uav, spec, method)
        self.sweep_region = spec.initial_owner == uav
        self.route = sweep_route(self.sweep_region, self.position)
        self._leg = 0

    def _useful(self, pose: tuple[float, float, float]) -> bool:
        fi, fj, _ = field_of_view((pose[0], pose[1]), pose[2], self.params)
        return bool((self.sweep_region[fi, fj] & ~self.inspected[fi, fj]).any())

    def plan(self) -> FlyTo | Loiter:
        while self._leg < len(self.route) and not self._useful(self.route[self._leg]):
            self._leg += 1
        if self._leg < len(self.route):
            x, y, heading = self.route[self._leg]
            return self._fly((x, y), heading)
        left = self.sweep_region & ~self.inspected
        ci, cj = np.nonzero(left)
        if ci.size == 0:
            return Loiter("sweep complete")
        d = np.hypot(ci - self.position[0], cj - self.position[1])
        k = int(np.lexsort((cj, ci, d))[0])
        return self._fly((float(ci[k]), float(cj[k])))

    def arrived(self, position: tuple[float, float], heading: float) -> None:
        if self._leg < len(self.route) and self.route[self._leg][:2] == tuple(position):
            self._leg += 1
        super().arrived(position, heading)


class RandomWaypointBrain(_Unregioned):
    """Random admissible waypoints from a seeded stream (see the module docstring). A drawn
    waypoint is kept until the UAV arrives, so planning twice before arriving draws nothing new."""

    def __init__(self, uav: int, spec: MissionSpec, method: MethodSpec) -> None:
        super().__init__(uav, spec, method)
        seq = np.random.SeedSequence([spec.seed & 0xFFFFFFFF, spec.seed >> 32 & 0xFFFFFFFF, uav, _STREAM])
        self.rng = np.random.Generator(np.random.PCG64(seq))
        self._headings = heading_grid(self.params)
        self._planned: FlyTo | None = None

    def plan(self) -> FlyTo | Loiter:
        if self._planned is not None:
            return self._planned
        cells = np.flatnonzero(~self.inspected)
        if cells.size == 0:
            return Loiter("every cell inspected")
        c = int(cells[int(self.rng.integers(cells.size))])
        heading = float(self._headings[int(self.rng.integers(self._headings.size))])
        n = self.params.grid_size[1]
        self._planned = self._fly((float(c // n), float(c % n)), heading)
        return self._planned

    def arrived(self, position: tuple[float, float], heading: float) -> None:
        self._planned = None
        super().arrived(position, heading)


BASELINE_BRAINS: dict[str, type[Brain]] = {
    "global-greedy": GlobalGreedyBrain,
    "lawnmower": LawnmowerBrain,
    "random-waypoint": RandomWaypointBrain,
}

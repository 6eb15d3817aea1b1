"""`spiral`: a search method in a package of its own, written against the method API of uavsearch.

Each UAV flies an outward square spiral centred on its initial responsibility region (the Voronoi
cell of its start, (5)): legs along the grid axes in the order +j, +i, -j, -i, of lengths RING,
RING, 2 RING, 2 RING, 3 RING, ..., so consecutive turns of the spiral lie RING cells apart, with a
waypoint every STEP cells, each flown heading along its leg (the sector sensor looks ahead). A
waypoint off the grid, or whose field of view shows no cell of the region this UAV has not
inspected, is skipped. When the spiral has left the region's bounding box, the UAV flies to the
cells of its region still uninspected, nearest first (arriving over a cell inspects it), so the
region is covered completely if the mission lasts; then it loiters.

The protocols it composes, and why:

- `regions=True`: it senses only inside its responsibility region R_k, so no two UAVs inspect the
  same cell, and under the robust protocol the brain adds the succession of a UAV gone for good:
  the cells a lost UAV's successor adopts join R_k and are visited in the clean-up after the spiral.
- `adapt=False`: the spiral is planned once over the initial region; renegotiating regions would
  move cells out from under it mid-flight, so the regions stay the initial Voronoi cells.
- `dsf=True`: positive records flood (Algorithm 2), so every UAV's belief holds the team's
  detections and the confirmation repeat of a strong positive sees them; the waypoints themselves
  do not read the belief.
"""

from __future__ import annotations

import math

import numpy as np

from uavsearch.methods import BrainView, FlyTo, Loiter, MethodSpec, Planner
from uavsearch.model.belief import field_of_view

RING = 4  # cells between consecutive turns of the spiral: a leg sees +-2 cells sideways
STEP = 2  # cells between waypoints along a leg
_LEGS = ((0, 1), (1, 0), (0, -1), (-1, 0))  # (di, dj) of the legs, turning clockwise


def spiral_route(region: np.ndarray) -> list[tuple[float, float, float]]:
    """The (i, j, heading) poses of the square spiral around the centroid of `region`, out to where
    it has passed the region's bounding box; poses off the grid are left out."""
    ii, jj = np.nonzero(region)
    if ii.size == 0:
        return []
    m, n = region.shape
    ci, cj = round(float(ii.mean())), round(float(jj.mean()))
    reach = max(ci - int(ii.min()), int(ii.max()) - ci, cj - int(jj.min()), int(jj.max()) - cj)
    route: list[tuple[float, float, float]] = [(float(ci), float(cj), math.pi / 2)]
    i, j, leg = ci, cj, 0
    while leg // 4 * RING <= reach:  # legs 4q..4q+3 reach (q + 1) RING out, one in each direction
        di, dj = _LEGS[leg % 4]
        heading = math.atan2(dj, di)
        for _ in range((leg // 2 + 1) * RING // STEP):
            i, j = i + di * STEP, j + dj * STEP
            if 0 <= i < m and 0 <= j < n:
                route.append((float(i), float(j), heading))
        leg += 1
    return route


class SpiralPlanner(Planner):
    """The spiral over R_k, then the clean-up of R_k (see the module docstring)."""

    def __init__(self, brain: BrainView) -> None:
        super().__init__(brain)
        self.route = spiral_route(brain.spec.initial_owner == brain.uav)
        self._leg = 0  # the next pose of `route` to fly to

    def sense_mask(self, fi: np.ndarray, fj: np.ndarray) -> np.ndarray:
        """C_k = F_k cap R_k minus D_k: the visible cells of its region it has not inspected."""
        b = self.brain
        return b.region[fi, fj] & ~b.inspected[fi, fj]

    def _useful(self, pose: tuple[float, float, float]) -> bool:
        fi, fj, _ = field_of_view((pose[0], pose[1]), pose[2], self.brain.params)
        return bool(self.sense_mask(fi, fj).any())

    def plan(self) -> FlyTo | Loiter:
        while self._leg < len(self.route) and not self._useful(self.route[self._leg]):
            self._leg += 1
        if self._leg < len(self.route):
            i, j, heading = self.route[self._leg]
            return self.fly_to((i, j), heading)
        ci, cj = np.nonzero(self.brain.region & ~self.brain.inspected)
        if ci.size == 0:
            return Loiter("region covered")
        x, y = self.brain.position
        k = int(np.lexsort((cj, ci, np.hypot(ci - x, cj - y)))[0])  # nearest, ties by cell
        return self.fly_to((float(ci[k]), float(cj[k])))

    def arrived(self) -> None:
        if self._leg < len(self.route) and self.route[self._leg][:2] == self.brain.position:
            self._leg += 1


METHOD = MethodSpec(
    "spiral",
    "outward square spiral over the initial Voronoi region, DSF, static regions",
    SpiralPlanner,
    dsf=True,
    regions=True,
)

"""The paper's method and its two ablations (section 7.2): Proposed, Static Voronoi and No-DSF.

One planner, `RegionPlanner`: the detection phase senses C_k = F_k cap R_k minus D_k (section
5.1), and the waypoint is the detection-gain selection (52)-(63) over U_k = R_k minus D_k, H_k
first. The three methods differ only in the protocols the brain composes for them: Proposed floods
positive records (DSF) and renegotiates regions; Static Voronoi keeps the initial Voronoi regions;
No-DSF does not flood.
"""

from __future__ import annotations

import math

import numpy as np

from uavsearch.methods.spec import FlyTo, Loiter, MethodSpec, Planner
from uavsearch.model.planning import select_waypoint


class DetectionGainPlanner(Planner):
    """(52)-(63): the detection-gain waypoint over `unsearched()` (H_k, its high-belief part, first),
    flown in a straight line; Loiter when nothing is left there."""

    exhausted = "responsibility region exhausted"

    def unsearched(self) -> np.ndarray:
        """U_k, the cells the waypoint selection considers."""
        return ~self.brain.inspected

    def plan(self) -> FlyTo | Loiter:
        b = self.brain
        active = self.unsearched()
        high = active & (b.belief >= b.params.eps_d)  # H_k
        choice = select_waypoint(b.belief, active, high, b.position, b.params)
        if choice is None:
            return Loiter(self.exhausted)
        target = (float(choice.cell[0]), float(choice.cell[1]))
        dist = math.hypot(target[0] - b.position[0], target[1] - b.position[1])
        return FlyTo(target=target, heading=choice.heading, distance=dist)


class RegionPlanner(DetectionGainPlanner):
    """The paper's planner: sensing and waypoints confined to the responsibility region R_k."""

    def sense_mask(self, fi: np.ndarray, fj: np.ndarray) -> np.ndarray:
        """C_k = F_k cap R_k minus D_k (section 5.1)."""
        b = self.brain
        return b.region[fi, fj] & ~b.inspected[fi, fj]

    def unsearched(self) -> np.ndarray:
        """U_k = R_k minus D_k (33)."""
        return self.brain.region & ~self.brain.inspected


PROPOSED = MethodSpec(
    "proposed",
    "Bayesian update, DSF, dynamic regions, detection-gain waypoints",
    RegionPlanner,
    dsf=True,
    adapt=True,
    regions=True,
    paper_name="Proposed",
    paper_rank=1,
)
STATIC_VORONOI = MethodSpec(
    "static-voronoi",
    "as proposed, with the initial Voronoi regions fixed",
    RegionPlanner,
    dsf=True,
    regions=True,
    paper_name="Static Voronoi",
    paper_rank=2,
)
NO_DSF = MethodSpec(
    "no-dsf",
    "as proposed, without flooding positive records",
    RegionPlanner,
    adapt=True,
    regions=True,
    paper_name="No-DSF",
    paper_rank=3,
)

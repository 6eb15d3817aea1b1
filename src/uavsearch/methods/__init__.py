"""The eight compared methods (paper section 7.2) and the brain that runs each.

The three region methods (proposed, static-voronoi, no-dsf) are one brain (`uavsearch.brain`) with
protocols switched on or off. The five others have their own planners, subclasses of that brain
that keep its sensor interface, belief and hosting API and replace what the method replaces:
`uavsearch.methods.baselines` (global-greedy, lawnmower, random-waypoint), `uavsearch.methods.hollinger`
(Hollinger-TRO) and `uavsearch.methods.hou` (Hou CVT-Auction-RHPC). `make_brain` builds the right one, so
the lockstep simulator and the agent runtime host every method unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    from uavsearch.brain import Brain, MissionSpec

Family = Literal["region", "global-greedy", "lawnmower", "random-waypoint", "hollinger", "hou"]


@dataclass(frozen=True)
class MethodSpec:
    name: str
    dsf: bool  # flood positive records (Algorithm 2)
    adapt: bool  # renegotiate responsibility regions (section 5.2.2)
    summary: str
    family: Family = "region"
    paper_name: str = ""  # the row label of Tables 5 and 6

    @property
    def regions(self) -> bool:
        """Whether sensing is confined to the UAV's responsibility region R_k (the three region
        methods); the other five sense every visible cell they have not inspected themselves."""
        return self.family == "region"


METHODS: dict[str, MethodSpec] = {
    m.name: m
    for m in (
        MethodSpec(
            "proposed",
            dsf=True,
            adapt=True,
            summary="Bayesian update, DSF, dynamic regions, detection-gain waypoints",
            paper_name="Proposed",
        ),
        MethodSpec(
            "static-voronoi",
            dsf=True,
            adapt=False,
            summary="as proposed, with the initial Voronoi regions fixed",
            paper_name="Static Voronoi",
        ),
        MethodSpec(
            "no-dsf",
            dsf=False,
            adapt=True,
            summary="as proposed, without flooding positive records",
            paper_name="No-DSF",
        ),
        MethodSpec(
            "global-greedy",
            dsf=False,
            adapt=False,
            summary="detection-gain waypoints over the whole grid, no regions, no messages",
            family="global-greedy",
            paper_name="Global Greedy",
        ),
        MethodSpec(
            "lawnmower",
            dsf=False,
            adapt=False,
            summary="boustrophedon sweep of the initial Voronoi region, no messages",
            family="lawnmower",
            paper_name="Lawnmower",
        ),
        MethodSpec(
            "random-waypoint",
            dsf=False,
            adapt=False,
            summary="random admissible waypoints from a seeded stream, no messages",
            family="random-waypoint",
            paper_name="Random Waypoint",
        ),
        MethodSpec(
            "hollinger",
            dsf=False,
            adapt=False,
            summary="Hollinger-TRO: min-fused maps and paths sent, 4-step horizon, implicit coordination",
            family="hollinger",
            paper_name="Hollinger-TRO",
        ),
        MethodSpec(
            "hou",
            dsf=False,
            adapt=False,
            summary="Hou: prior-weighted CVT subtasks, auction, 3-step RHPC with a 45 degree turn limit",
            family="hou",
            paper_name="Hou CVT–Auction–RHPC",
        ),
    )
}

REGION_METHODS = tuple(m for m, s in METHODS.items() if s.regions)


def get_method(name: str) -> MethodSpec:
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; choose one of {', '.join(METHODS)}") from None


def make_brain(uav: int, spec: MissionSpec, method: MethodSpec | str) -> Brain:
    """The brain of UAV `uav` running `method` (a name or a MethodSpec)."""
    m = get_method(method) if isinstance(method, str) else method
    if m.family == "region":
        from uavsearch.brain import Brain

        return Brain(uav, spec, m)
    if m.family == "hollinger":
        from uavsearch.methods.hollinger import HollingerBrain

        return HollingerBrain(uav, spec, m)
    if m.family == "hou":
        from uavsearch.methods.hou import HouBrain

        return HouBrain(uav, spec, m)
    from uavsearch.methods.baselines import BASELINE_BRAINS

    return BASELINE_BRAINS[m.family](uav, spec, m)

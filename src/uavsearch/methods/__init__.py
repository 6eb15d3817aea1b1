"""Search methods: the method API (`spec`: `MethodSpec`, `Planner` and the actions a planner
returns), the registry that finds every installed method (`registry`, entry-point group
`uavsearch.methods`), and the eight methods of the paper's section 7.2: `proposed` (Proposed,
Static Voronoi, No-DSF), `baselines` (Global Greedy, Lawnmower, Random Waypoint), `hollinger`
(Hollinger-TRO) and `hou` (Hou CVT-Auction-RHPC).

A method author needs only this package's names: `MethodSpec`, `Planner`, `BrainView`, `FlyTo`,
`Loiter` (see `uavsearch.methods.spec` and docs/methods.md).
"""

from uavsearch.methods.registry import (
    ENTRY_POINT_GROUP,
    available,
    broken,
    get_method,
    method_names,
    paper_methods,
)
from uavsearch.methods.spec import BrainView, FlyTo, Loiter, MethodSpec, Planner, Sense

__all__ = [
    "ENTRY_POINT_GROUP",
    "BrainView",
    "FlyTo",
    "Loiter",
    "MethodSpec",
    "Planner",
    "Sense",
    "available",
    "broken",
    "get_method",
    "method_names",
    "paper_methods",
]

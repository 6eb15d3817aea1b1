"""The compared methods (paper section 7.2). Each is a set of capabilities of the one brain.

Later methods (Global Greedy, Lawnmower, Random Waypoint, Hollinger-TRO, Hou) plug in here with
their own planners; the three region methods differ only in which protocols run.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MethodSpec:
    name: str
    dsf: bool  # flood positive records (Algorithm 2)
    adapt: bool  # renegotiate responsibility regions (section 5.2.2)
    summary: str


METHODS: dict[str, MethodSpec] = {
    m.name: m
    for m in (
        MethodSpec(
            "proposed",
            dsf=True,
            adapt=True,
            summary="Bayesian update, DSF, dynamic regions, detection-gain waypoints",
        ),
        MethodSpec(
            "static-voronoi",
            dsf=True,
            adapt=False,
            summary="as proposed, with the initial Voronoi regions fixed",
        ),
        MethodSpec(
            "no-dsf",
            dsf=False,
            adapt=True,
            summary="as proposed, without flooding positive records",
        ),
    )
}


def get_method(name: str) -> MethodSpec:
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; choose one of {', '.join(METHODS)}") from None

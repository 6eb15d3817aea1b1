"""What every UAV of a mission knows at the start: the parameters, the visible prior, the start poses."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from uavsearch.model.belief import voronoi_owner
from uavsearch.model.params import SearchParams


@dataclass(frozen=True)
class MissionSpec:
    """The common knowledge of a mission: parameters, the visible prior, all start poses.

    Ground truth (targets, the generating hotspot) is not here; only the sensor and the
    evaluation layer hold it.
    """

    params: SearchParams
    prior: np.ndarray
    starts: tuple[tuple[float, float], ...]
    headings: tuple[float, ...]
    seed: int = 0  # the scene's seed: the root of any seeded stream a method draws (random-waypoint)

    def __post_init__(self) -> None:
        if self.prior.shape != tuple(self.params.grid_size):
            raise ValueError(f"prior shape {self.prior.shape} != grid_size {self.params.grid_size}")
        if len(self.starts) != len(self.headings):
            raise ValueError("starts and headings differ in length")

    @property
    def team_size(self) -> int:
        return len(self.starts)

    @cached_property
    def initial_owner(self) -> np.ndarray:
        """The initial responsibility regions (5): the Voronoi cells of the start positions."""
        return voronoi_owner(self.starts, self.params.grid_size)

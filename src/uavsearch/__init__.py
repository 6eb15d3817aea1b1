"""uavsearch: distributed event-driven Bayesian multi-UAV search (Niu, Yi, Hong, Sensors 2026).

The stable public API: `SearchParams` here; `uavsearch.model.belief` (DetectionEvent, belief_update,
detection_probability, ...); `uavsearch.brain.Brain`; `uavsearch.sim.scenes`; `uavsearch.sim`.
"""

from uavsearch.model.params import SearchParams

__all__ = ["SearchParams"]
__version__ = "0.1.0"

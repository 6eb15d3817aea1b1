"""The per-UAV brain: a method's planner composed with the protocols it runs with (sans-IO).

`Brain` (`uavsearch.brain.brain`) is what both runtimes host; `make_brain` builds the brain of one
UAV for a registered method. The notices a step returns and the actions are re-exported here, so a
host imports everything it handles from this one place.
"""

from __future__ import annotations

from uavsearch.brain.brain import Brain
from uavsearch.methods.registry import get_method
from uavsearch.methods.spec import FlyTo, Loiter, MethodSpec, Sense
from uavsearch.model.mission import MissionSpec
from uavsearch.protocols.notices import (
    BrainStats,
    GrantTimedOut,
    Notice,
    ProtocolState,
    RecordsFused,
    RegionChanged,
    Rejected,
    Resumed,
    Step,
    TeamStop,
)


def make_brain(uav: int, spec: MissionSpec, method: MethodSpec | str) -> Brain:
    """The brain of UAV `uav` running `method` (a registered name or a MethodSpec)."""
    m = get_method(method) if isinstance(method, str) else method
    return Brain(uav, spec, m)


__all__ = [
    "Brain",
    "BrainStats",
    "FlyTo",
    "GrantTimedOut",
    "Loiter",
    "MissionSpec",
    "Notice",
    "ProtocolState",
    "RecordsFused",
    "RegionChanged",
    "Rejected",
    "Resumed",
    "Sense",
    "Step",
    "TeamStop",
    "make_brain",
]

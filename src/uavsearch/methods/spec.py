"""The method API: what a search method decides (`Planner`) and which protocols it runs with
(`MethodSpec`).

A UAV's brain (`uavsearch.brain.Brain`) owns the belief, the sensor interface, the records and the
protocols. A method adds what the paper's section 5 and section 7.2 leave to each method:

- which visible cells may be sensed now (`Planner.sense_mask`); the brain senses them one at a
  time in non-increasing p P_D (Theorem 2), each outcome fused at once, with the one-repeat
  confirmation of a strong positive (Table 3 `eps_c`);
- how an observation enters the belief (`Planner.update_belief`; by default the correlated update
  of Algorithm 1);
- the next waypoint (`Planner.plan`: a `FlyTo` or a `Loiter`), told when the UAV arrived there
  (`Planner.arrived`);
- what it shares once per cycle (`Planner.share`) and how it takes its own message kinds
  (`Planner.kinds`, `Planner.handle`).

`MethodSpec` names the protocols the brain composes for the method, each chosen once: Distributed
Selective Flooding of positive records (`dsf`, Algorithm 2), responsibility-region negotiation
(`adapt`, section 5.2.2), and whether sensing and planning stay inside the UAV's responsibility
region R_k (`regions`). A method with regions and the robust protocol also gets the succession of
a UAV gone for good; a method without `adapt` composes no hand-off at all.

Methods register through the entry-point group `uavsearch.methods` (`uavsearch.methods.registry`):
the eight of the paper in this package's `pyproject.toml`, any other in its own package's.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from uavsearch.model.belief import conditional_tables, fuse_event
from uavsearch.model.mission import MissionSpec
from uavsearch.model.params import SearchParams
from uavsearch.protocols.messages import BrainMessage, Cell, Record, RecordId


@dataclass(frozen=True)
class Sense:
    """Sense `cell` from the current pose (a committed action: see `Brain.next_sense`)."""

    cell: Cell
    attempt: int  # 0: first inspection, 1: the confirmation repeat


@dataclass(frozen=True)
class FlyTo:
    """Fly in a straight line to `target`, arriving with `heading`."""

    target: tuple[float, float]
    heading: float
    distance: float


@dataclass(frozen=True)
class Loiter:
    """Stay where the UAV is until something changes (records, regions, neighbours)."""

    reason: str


class BrainView(Protocol):
    """What a planner sees of its UAV's brain. Arrays are the brain's own: read them; a method with a
    belief model of its own writes `belief` in `update_belief` or `handle`, nothing else."""

    uav: int
    team_size: int
    spec: MissionSpec
    params: SearchParams
    belief: np.ndarray  # the UAV's belief (or the method's own map), M x N float64
    inspected: np.ndarray  # D_k: cells inspected by this UAV or reported positive to it
    position: tuple[float, float]
    heading: float

    @property
    def neighbours(self) -> Mapping[int, tuple[float, float]]:
        """N_k, the UAVs within d_com, with their positions."""
        ...

    @property
    def records(self) -> Mapping[RecordId, Record]:
        """I_k: every record fused into the belief."""
        ...

    @property
    def region(self) -> np.ndarray:
        """R_k, read-only."""
        ...

    def reject(self, reason: str, msg: BrainMessage | None) -> None:
        """Refuse an input (counted in the brain's stats, reported to the host)."""
        ...


class Planner:
    """What a method decides (see the module docstring). The defaults are those of a method without
    responsibility regions: every visible cell this UAV has not inspected may be sensed, the belief
    takes the correlated update of Algorithm 1, nothing is shared. `plan` is the method's own."""

    kinds: ClassVar[tuple[type[BrainMessage], ...]] = ()  # the message kinds `handle` takes

    def __init__(self, brain: BrainView) -> None:
        self.brain = brain
        self._tables = conditional_tables(brain.params)

    def sense_mask(self, fi: np.ndarray, fj: np.ndarray) -> np.ndarray:
        """Which cells of the current field of view (index arrays) may be sensed now."""
        return ~self.brain.inspected[fi, fj]

    def update_belief(self, rec: Record) -> None:
        """Fuse a record that is new to this UAV into `brain.belief` (Algorithm 1)."""
        fuse_event(self.brain.belief, rec, self.brain.params, tables=self._tables)

    def plan(self) -> FlyTo | Loiter:
        """The next waypoint, or Loiter when there is nothing left to do for now."""
        raise NotImplementedError(f"{type(self).__name__} must implement plan()")

    def arrived(self) -> None:
        """The UAV reached its waypoint (`brain.position` and `brain.heading` are the new pose)."""

    def share(self) -> list[BrainMessage]:
        """The method's own messages of this cycle, sent with the DSF session start."""
        return []

    def handle(self, msg: BrainMessage) -> list[BrainMessage]:
        """A message of one of `kinds` (its sender and cells are already checked); the replies."""
        return []

    def fly_to(self, target: tuple[float, float], heading: float | None = None) -> FlyTo:
        """A straight flight from the current position to `target`, heading along it unless given."""
        b = self.brain
        dx, dy = target[0] - b.position[0], target[1] - b.position[1]
        if heading is None:
            heading = math.atan2(dy, dx) if (dx or dy) else b.heading
        return FlyTo(target=target, heading=heading, distance=math.hypot(dx, dy))


@dataclass(frozen=True)
class MethodSpec:
    """A search method: its name, the protocols the brain composes for it, and its planner."""

    name: str
    summary: str  # one line, shown by `uavsearch methods`
    planner: Callable[[BrainView], Planner]
    dsf: bool = False  # flood positive records (Algorithm 2)
    adapt: bool = False  # renegotiate responsibility regions (section 5.2.2)
    regions: bool = False  # sense and plan inside R_k only (the paper's three region methods)
    paper_name: str = ""  # the row label of Tables 5 and 6 ("" for a method outside the paper)
    paper_rank: int | None = None  # the row of Tables 5 and 6; methods outside the paper: None

    def __post_init__(self) -> None:
        if not self.name or any(c.isspace() or c == "," for c in self.name):
            raise ValueError(f"method name {self.name!r}: a non-empty word without spaces or commas")
        if self.adapt and not self.regions:
            raise ValueError(f"method {self.name!r}: region negotiation (adapt) needs regions")

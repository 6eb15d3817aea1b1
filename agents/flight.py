"""A UAV's flight between two waypoints: where it is and where it heads at a given time (sans-IO)."""

from __future__ import annotations

import math
from dataclasses import dataclass

Position = tuple[float, float]


@dataclass(frozen=True)
class Flight:
    """A straight-line flight from `frm` to `to`, begun at monotonic time `t0`, lasting `duration`
    monotonic seconds (`distance/(v_max*speed)`; 0: instant). Every time is handed in."""

    frm: Position
    to: Position
    t0: float
    duration: float

    @property
    def heading(self) -> float:
        """The direction of flight, in [0, 2 pi)."""
        return math.atan2(self.to[1] - self.frm[1], self.to[0] - self.frm[0]) % (2 * math.pi)

    def progress(self, now: float) -> float:
        """The share of the way flown at `now` (from `t0` on), in [0, 1]: 1 from the end on, and for
        an instant flight."""
        return min(1.0, (now - self.t0) / self.duration) if self.duration > 0 else 1.0

    def position(self, now: float) -> Position:
        """Where the UAV is at `now`, on the straight line."""
        a = self.progress(now)
        return (self.frm[0] + a * (self.to[0] - self.frm[0]), self.frm[1] + a * (self.to[1] - self.frm[1]))

    def left(self, now: float) -> float:
        """Monotonic seconds until the arrival (negative past it)."""
        return self.duration - (now - self.t0)

"""The neighbour set N_k of one UAV from the pose beacons it hears (sans-IO: times are handed in).

A neighbour is a peer heard within the horizon, alive (its liveliness token present) and within
d_com of this UAV. Its position is dead-reckoned from its latest beacon (heading and speed), capped
at two beacon periods ahead: beacons from beyond radio range never arrive, and a UAV flying away
must not stay a neighbour at the last position it was heard from.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from typing import NamedTuple

from uavsearch.transport.wire_kinds import PoseBeacon, new_tuple

Position = tuple[float, float]


class Neighbours(NamedTuple):
    """What the brain is told: N_k with the neighbours' positions (`near`), and every peer heard at
    all (`reachable`: recently and alive, within d_com or not)."""

    near: dict[int, Position]
    reachable: list[int]


class Neighbourhood:
    """The peers' latest beacons and when they came; `current` derives N_k from them.

    `d_com` in cells; `speed` mission seconds per monotonic second (a beacon's speed is in cells per
    mission second); `beacon_s` the monotonic seconds between a peer's beacons; `horizon_s` how long
    an unheard peer stays a neighbour (monotonic seconds)."""

    def __init__(self, d_com: float, speed: float, beacon_s: float, horizon_s: float) -> None:
        self.d_com = d_com
        self.speed = speed
        self.beacon_s = beacon_s
        self.horizon_s = horizon_s
        self.heard: dict[int, PoseBeacon] = {}  # uav -> its latest beacon
        self.heard_at: dict[int, float] = {}  # uav -> monotonic time of that beacon

    def beacon(self, src: int, beacon: PoseBeacon, now: float) -> None:
        """`src`'s pose beacon arrived at `now`."""
        self.heard[src] = beacon
        self.heard_at[src] = now

    def forget(self, uav: int) -> None:
        """`uav` vanished (its liveliness token is gone): its beacons no longer count."""
        self.heard.pop(uav, None)
        self.heard_at.pop(uav, None)

    def moves(
        self,
        src: int,
        beacon: PoseBeacon,
        me: Position,
        alive: Collection[int],
        neighbours: Collection[int],
        reachable: Collection[int],
    ) -> bool:
        """Whether `src`'s beacon can change N_k as the brain holds it (`neighbours`, `reachable`).
        Only the sender's standing can change with its beacon; when it stays as it was (in range and
        heard, or out of range), the caller's next full `current` takes up the newer position, which
        keeps the work O(K) per beacon period, not per beacon received."""
        near = math.dist(me, beacon.position) <= self.d_com
        return not (src in alive and src in reachable and (src in neighbours) == near)

    def current(self, now: float, me: Position, alive: Collection[int]) -> Neighbours:
        """N_k at `now` for a UAV at `me`, among the `alive` peers."""
        near: dict[int, Position] = {}
        reachable: list[int] = []
        for k, b in self.heard.items():
            age = now - self.heard_at[k]
            if age > self.horizon_s or k not in alive:
                continue
            reachable.append(k)
            step = b.speed * min(age, 2 * self.beacon_s) * self.speed
            pos = (b.position[0] + step * math.cos(b.heading), b.position[1] + step * math.sin(b.heading))
            if math.dist(me, pos) <= self.d_com:
                near[k] = pos
        return new_tuple(Neighbours, (near, reachable))  # (`Neighbours(...)` in one C call)

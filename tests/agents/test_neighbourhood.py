"""N_k from pose beacons at times handed in: horizon, liveliness, d_com, dead reckoning."""

from __future__ import annotations

import math

from uavsearch.agents.neighbourhood import Neighbourhood
from uavsearch.transport.wire_kinds import PoseBeacon


def beacon(src: int, x: float, y: float, heading: float = 0.0, speed: float = 0.0) -> PoseBeacon:
    return PoseBeacon(src=src, position=(x, y), heading=heading, speed=speed)


def hood() -> Neighbourhood:
    # d_com 10 cells; speed 2 mission s per monotonic s; a beacon every 0.5 s; the horizon 2 s
    return Neighbourhood(d_com=10.0, speed=2.0, beacon_s=0.5, horizon_s=2.0)


def test_a_neighbour_is_heard_recently_alive_and_within_d_com() -> None:
    h = hood()
    h.beacon(1, beacon(1, 5.0, 0.0), now=0.0)
    h.beacon(2, beacon(2, 30.0, 0.0), now=0.0)
    h.beacon(3, beacon(3, 1.0, 1.0), now=0.0)
    n = h.current(1.0, (0.0, 0.0), alive={1, 2})
    assert n.near == {1: (5.0, 0.0)}
    assert n.reachable == [1, 2]  # 2 is heard but beyond d_com; 3 has no liveliness token
    assert h.current(2.5, (0.0, 0.0), alive={1, 2}).reachable == []  # past the horizon
    h.beacon(1, beacon(1, 5.0, 0.0), now=2.4)
    assert set(h.current(2.5, (0.0, 0.0), alive={1, 2}).near) == {1}
    h.forget(1)
    assert h.current(2.5, (0.0, 0.0), alive={1, 2}).near == {}


def test_positions_are_dead_reckoned_for_at_most_two_beacon_periods() -> None:
    h = hood()
    h.beacon(1, beacon(1, 0.0, 0.0, heading=math.pi / 2, speed=1.0), now=0.0)  # 1 cell per mission s
    (x, y) = h.current(0.25, (0.0, 0.0), alive={1}).near[1]
    assert math.isclose(x, 0.0, abs_tol=1e-12) and math.isclose(y, 0.5)  # 0.25 s = 0.5 mission s
    (_, capped) = h.current(1.5, (0.0, 0.0), alive={1}).near[1]
    assert math.isclose(capped, 2.0)  # two beacon periods (1 s = 2 mission s), not 1.5 s
    h.beacon(2, beacon(2, 9.0, 0.0, heading=0.0, speed=1.0), now=0.0)
    assert 2 in h.current(0.0, (0.0, 0.0), alive={1, 2}).near
    assert 2 not in h.current(1.0, (0.0, 0.0), alive={1, 2}).near  # it flew out of range


def test_only_a_beacon_that_changes_its_senders_standing_moves_the_set() -> None:
    h = hood()
    near, far = beacon(1, 5.0, 0.0), beacon(1, 50.0, 0.0)
    me = (0.0, 0.0)
    assert not h.moves(1, near, me, alive={1}, neighbours={1}, reachable={1})  # in range, as held
    assert not h.moves(1, far, me, alive={1}, neighbours=set(), reachable={1})  # out of range, as held
    assert h.moves(1, far, me, alive={1}, neighbours={1}, reachable={1})  # it left the range
    assert h.moves(1, near, me, alive={1}, neighbours=set(), reachable={1})  # it entered it
    assert h.moves(1, near, me, alive={1}, neighbours={1}, reachable=set())  # not heard before
    assert h.moves(1, near, me, alive=set(), neighbours={1}, reachable={1})  # no token

"""A flight between two waypoints, at times handed in: no clock, no loop."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from uavsearch.agents.flight import Flight

coord = st.floats(-100, 100, allow_nan=False)


def test_a_flight_goes_from_its_start_to_its_waypoint_in_its_duration() -> None:
    f = Flight((0.0, 0.0), (4.0, 3.0), t0=10.0, duration=5.0)
    assert f.position(10.0) == (0.0, 0.0)
    assert f.position(12.5) == (2.0, 1.5)
    assert f.position(15.0) == (4.0, 3.0) and f.position(99.0) == (4.0, 3.0)  # it stays there
    assert f.left(11.0) == 4.0 and f.left(16.0) == -1.0
    assert math.isclose(f.heading, math.atan2(3.0, 4.0))


def test_an_instant_flight_is_there_at_once_and_headings_are_in_0_2pi() -> None:
    f = Flight((5.0, 5.0), (2.0, 5.0), t0=1.0, duration=0.0)
    assert f.progress(1.0) == 1.0 and f.position(1.0) == (2.0, 5.0)
    assert math.isclose(f.heading, math.pi)
    assert 0.0 <= Flight((0.0, 0.0), (1.0, -1.0), 0.0, 1.0).heading < 2 * math.pi


@given(coord, coord, coord, coord, st.floats(0.01, 50), st.floats(0, 100))
def test_the_uav_is_always_on_the_segment_no_farther_than_its_share(
    x0: float, y0: float, x1: float, y1: float, duration: float, at: float
) -> None:
    f = Flight((x0, y0), (x1, y1), t0=0.0, duration=duration)
    pos = f.position(at)
    length = math.dist((x0, y0), (x1, y1))
    flown = math.dist((x0, y0), pos)
    assert math.isclose(flown + math.dist(pos, (x1, y1)), length, rel_tol=1e-9, abs_tol=1e-9)
    assert flown <= length * min(1.0, at / duration) + 1e-9

"""Team assembly without a coordinator (`uavsearch.protocols.assembly`): every UAV that heard the
whole team, in any order, with repeats, relayed or direct, starts on the same origin, no earlier
than any member's proposal; a late UAV joins the running mission on its origin; a quorum may start
after the deadline, never before; a bad hello is refused whole."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavsearch.protocols.assembly import Assembly, default_quorum


def _team(proposals: list[float], deadline: float = 1e9) -> list[Assembly]:
    k = len(proposals)
    return [
        Assembly(team=k, me=u, proposal=p, deadline=deadline, quorum=default_quorum(k))
        for u, p in enumerate(proposals)
    ]


@settings(max_examples=200, deadline=None)
@given(
    proposals=st.lists(st.floats(0, 1000, allow_nan=False), min_size=2, max_size=8),
    data=st.data(),
)
def test_whoever_heard_the_whole_team_starts_on_the_latest_proposal(
    proposals: list[float], data: st.DataObject
) -> None:
    team = _team(proposals)
    k = len(team)
    # hellos in a random order over a random chain of relays: each delivery carries what its sender knew
    for _ in range(data.draw(st.integers(0, 6 * k * k))):
        src, dst = data.draw(st.integers(0, k - 1)), data.draw(st.integers(0, k - 1))
        if src != dst:
            team[dst].hear(src, list(team[src].proposals.items()), None)
    decided = [a.decide(now=0.0) for a in team]
    for a, origin in zip(team, decided, strict=True):
        if len(a.proposals) == k:
            assert origin == max(proposals)
        else:
            assert origin is None  # before the deadline, a partial view waits
    # the rest of the team heard everything in the end: every origin is the same
    for a in team:
        for src, b in enumerate(team):
            if b is not a:
                a.hear(src, list(b.proposals.items()), None)
    assert {a.decide(now=0.0) for a in team} == {max(proposals)}


def test_a_late_or_restarted_uav_joins_the_running_mission_on_its_origin() -> None:
    a, b, c = _team([10.0, 11.0, 12.0])
    for x in (a, b):
        for src, y in enumerate((a, b, c)):
            if y is not x:
                x.hear(src, list(y.proposals.items()), None)
    assert a.decide(0.0) == b.decide(0.0) == 12.0
    late = Assembly(team=3, me=2, proposal=500.0, deadline=1e9, quorum=2)  # c, back from a crash
    late.hear(0, [(0, 10.0), (1, 11.0), (2, 12.0)], 12.0)
    assert late.decide(0.0) == 12.0  # not its own later proposal: the mission's origin


def test_a_uav_that_waited_for_its_monitor_proposes_anew_until_it_decided() -> None:
    """`propose` (the agent waited for its monitor before it was ready): the new proposal is the
    one the team hears and starts on, and the deadline moves with it; after the decision it is
    refused, the decision being sticky."""
    a, b = _team([10.0, 11.0], deadline=20.0)
    a.propose(30.0, deadline=80.0)
    assert a.proposals[0] == a.proposal == 30.0 and a.deadline == 80.0
    b.hear(0, list(a.proposals.items()), None)
    a.hear(1, list(b.proposals.items()), None)
    assert a.decide(0.0) == b.decide(0.0) == 30.0
    with pytest.raises(ValueError, match="is decided"):
        a.propose(40.0, deadline=90.0)
    assert a.decide(0.0) == 30.0


def test_a_quorum_starts_only_after_the_deadline_and_not_before_now() -> None:
    a = Assembly(team=4, me=0, proposal=10.0, deadline=100.0, quorum=3)
    a.hear(1, [(1, 20.0)], None)
    assert a.decide(99.0) is None  # two of four, before the deadline
    assert a.decide(150.0) is None  # after it, but two is no quorum of three
    a.hear(2, [(2, 30.0), (1, 20.0)], None)
    assert a.decide(99.0) is None  # a quorum, but the deadline has not passed
    assert a.decide(150.0) == 150.0  # not in the past: the members start now
    assert a.decide(999.0) == 150.0  # sticky


def test_a_start_time_from_the_mission_file_wins() -> None:
    a = Assembly(team=2, me=0, proposal=10.0, deadline=100.0, quorum=1, fixed=42.0)
    a.hear(1, [(1, 20.0)], 20.0)
    assert a.decide(0.0) == 42.0


@pytest.mark.parametrize(
    "src, proposals, origin",
    [
        (5, [(5, 1.0)], None),  # not a member
        (1, [(9, 1.0)], None),  # relays a non-member
        (1, [(1, math.inf)], None),
        (1, [(1, 1.0)], math.nan),
        (0, [(0, 1.0)], None),  # claims to be this UAV
    ],
)
def test_a_bad_hello_is_refused_whole(
    src: int, proposals: list[tuple[int, float]], origin: float | None
) -> None:
    a = Assembly(team=2, me=0, proposal=10.0, deadline=100.0, quorum=2)
    a.hear(src, proposals, origin)
    assert a.refused == 1 and a.proposals == {0: 10.0} and not a.origins and a.decide(0.0) is None


def test_a_quorum_outside_the_team_is_refused() -> None:
    with pytest.raises(ValueError, match="quorum 5"):
        Assembly(team=4, me=0, proposal=0.0, deadline=0.0, quorum=5)

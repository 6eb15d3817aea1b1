"""The eight methods as brains: one registry, deterministic trials, the message-free baselines
silent, the lawnmower's complete sweep, random waypoints admissible and seeded."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavsearch.brain import Brain, FlyTo, make_brain
from uavsearch.methods import get_method, paper_methods
from uavsearch.methods.baselines import LawnmowerPlanner, RandomWaypointPlanner, sweep_route
from uavsearch.methods.proposed import RegionPlanner
from uavsearch.model.params import SearchParams
from uavsearch.sim.lockstep import Trace, run_trial
from uavsearch.sim.scenes import generate_scene

PARAMS = SearchParams()
METHODS = paper_methods()
REGION_METHODS = tuple(m for m in METHODS if get_method(m).regions)
MESSAGE_FREE = ("global-greedy", "lawnmower", "random-waypoint")


def test_registry_has_the_papers_eight_methods() -> None:
    assert list(METHODS) == [
        "proposed", "static-voronoi", "no-dsf", "global-greedy", "lawnmower", "random-waypoint",
        "hollinger", "hou",
    ]  # fmt: skip
    assert REGION_METHODS == ("proposed", "static-voronoi", "no-dsf")
    spec = generate_scene("A", 2, PARAMS).mission_spec(PARAMS)
    for name in METHODS:
        b = make_brain(0, spec, name)
        assert isinstance(b, Brain) and b.method.name == name
        assert isinstance(b.planner, RegionPlanner) == (name in REGION_METHODS)
    with pytest.raises(ValueError, match="'nope'"):
        get_method("nope")


@pytest.mark.parametrize("name", list(METHODS))
def test_the_same_seed_gives_the_same_trial(name: str) -> None:
    scene = generate_scene("B", 5, PARAMS)
    a = run_trial(scene, name, PARAMS).model_dump()
    b = run_trial(generate_scene("B", 5, PARAMS), name, PARAMS).model_dump()
    assert a == b
    assert a["C_end"] > PARAMS.coverage_stop  # the trial ran to T_end


@pytest.mark.parametrize("name", MESSAGE_FREE)
def test_message_free_baselines_send_nothing_and_revisit(name: str) -> None:
    t = run_trial(generate_scene("A", 3, PARAMS), name, PARAMS)
    assert t.N_msg == 0 and t.payload_values == 0 and t.payload_bytes == 0
    assert t.rho_rev > 0  # sensing is not confined to regions: FoVs overlap


def test_region_methods_never_revisit() -> None:
    for name in REGION_METHODS:
        assert run_trial(generate_scene("A", 3, PARAMS), name, PARAMS).rho_rev == 0.0


def test_lawnmower_inspects_every_cell_of_its_region() -> None:
    params = PARAMS.model_copy(update={"coverage_stop": 1.0})  # no T_end: every sweep completes
    scene = generate_scene("B", 4, params)
    trace = Trace(paths=[], initial_owner=np.zeros(0))
    run_trial(scene, "lawnmower", params, trace=trace)
    owner = trace.initial_owner
    for k in range(params.n_uavs):
        region = {(int(i), int(j)) for i, j in zip(*np.nonzero(owner == k), strict=True)}
        seen = {c for c, who in trace.inspectors.items() if k in who}
        assert region <= seen, (k, len(region - seen))


def test_sweep_route_is_a_boustrophedon_from_the_nearest_corner() -> None:
    region = np.zeros((40, 40), dtype=bool)
    region[0:20, 0:20] = True
    route = sweep_route(region, (0.0, 0.0))
    lanes = sorted({x for x, _, _ in route})
    assert lanes[0] == 2 and all(b - a == 4 for a, b in zip(lanes, lanes[1:], strict=False))
    assert route[0][:2] == (2.0, 0.0) and route[0][2] == pytest.approx(math.pi / 2)
    first = [p for p in route if p[0] == lanes[0]]
    second = [p for p in route if p[0] == lanes[1]]
    assert first[-1][1] > first[0][1] and second[-1][1] < second[0][1]  # alternating direction
    assert sweep_route(np.zeros((5, 5), dtype=bool), (0.0, 0.0)) == []


def test_lawnmower_skips_waypoints_that_show_nothing_new() -> None:
    spec = generate_scene("A", 1, PARAMS).mission_spec(PARAMS)
    b = make_brain(0, spec, "lawnmower")
    assert isinstance(b.planner, LawnmowerPlanner)
    b.inspected[:] = True
    b.inspected[spec.initial_owner == 0] = False
    b.inspected[np.nonzero(spec.initial_owner == 0)[0][:1], :] = True
    act = b.plan()
    assert isinstance(act, FlyTo)
    b.inspected[:] = True
    assert b.plan().__class__.__name__ == "Loiter"


def test_random_waypoints_are_admissible_seeded_and_kept_until_arrival() -> None:
    spec = generate_scene("B", 9, PARAMS).mission_spec(PARAMS)
    first, again, other = (make_brain(k, spec, "random-waypoint") for k in (0, 0, 1))
    assert isinstance(first.planner, RandomWaypointPlanner)
    drawn = []
    for _ in range(30):
        first.inspected[:20] = True  # half the grid is not admissible
        act = first.plan()
        assert isinstance(act, FlyTo) and first.plan() == act  # planning again draws nothing new
        assert not first.inspected[int(act.target[0]), int(act.target[1])]
        first.arrived(act.target, act.heading)
        first.inspected[int(act.target[0]), int(act.target[1])] = True
        drawn.append(act.target)
    assert len(set(drawn)) > 20  # the stream moves on
    again.inspected[:20] = True
    other.inspected[:20] = True
    replay, theirs = again.plan(), other.plan()
    assert isinstance(replay, FlyTo) and isinstance(theirs, FlyTo)
    assert replay.target == drawn[0]  # the same seed, the same stream
    assert theirs.target != replay.target  # another UAV draws from its own stream

"""The spiral method's tests, written as a user of uavsearch writes them: the lockstep simulator
through the library, the asynchronous runtime and real Zenoh processes through the fixtures of the
`uavsearch.testing` pytest plugin (installed with uavsearch), the invariants through its helpers."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from spiral_method import METHOD, RING, STEP, SpiralPlanner, spiral_route

from uavsearch.brain import make_brain
from uavsearch.methods import get_method
from uavsearch.model.params import SearchParams
from uavsearch.sim.lockstep import run_trial
from uavsearch.sim.scenes import generate_scene
from uavsearch.testing import MissionResult, assert_invariants

PARAMS = SearchParams()


def test_the_entry_point_registers_the_method() -> None:
    assert get_method("spiral") is METHOD
    assert METHOD.dsf and METHOD.regions and not METHOD.adapt and METHOD.paper_rank is None
    brain = make_brain(0, generate_scene("A", 1, PARAMS).mission_spec(PARAMS), "spiral")
    assert isinstance(brain.planner, SpiralPlanner)


def test_the_route_is_a_square_spiral_out_of_the_region() -> None:
    region = np.zeros((40, 40), dtype=bool)
    region[0:20, 0:20] = True
    route = spiral_route(region)
    assert route[0][:2] == (10.0, 10.0)  # the region's centroid
    steps = {(round(b[0] - a[0]), round(b[1] - a[1])) for a, b in zip(route, route[1:], strict=False)}
    assert steps <= {(0, STEP), (STEP, 0), (0, -STEP), (-STEP, 0)}  # no pose left out on the grid here
    # the turns lie RING apart, so every cell of the region is within RING / 2 of a waypoint
    poses = np.array([p[:2] for p in route])
    ci, cj = np.nonzero(region)
    gap = np.abs(poses[None, :, :] - np.stack([ci, cj], axis=1)[:, None, :]).max(axis=2).min(axis=1)
    assert gap.max() <= RING // 2
    assert all(0 <= p[0] < 40 and 0 <= p[1] < 40 for p in route)
    assert len({p[:2] for p in route}) == len(route)  # never the same waypoint twice
    assert RING % STEP == 0


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_lockstep_trials_reach_t_end_without_revisits(seed: int) -> None:
    t = run_trial(generate_scene("A", seed, PARAMS), "spiral", PARAMS)
    assert t.model_dump()["C_end"] > PARAMS.coverage_stop  # T_end reached
    assert t.rho_rev == 0.0  # sensing stays inside each UAV's region
    assert t == run_trial(generate_scene("A", seed, PARAMS), "spiral", PARAMS)


def test_async_simulation_under_loss_keeps_the_invariants(
    uavsearch_sim: Callable[..., MissionResult],
) -> None:
    result = uavsearch_sim("spiral", profile="lossy-30", protocol="robust", scene_seed=5, run_seed=7)
    assert_invariants(result)
    assert str(result["end_reason"]).startswith("T_end")
    again = result.replay()
    timing = {"cpu_s", "sim_wall_s"}
    assert {k: v for k, v in again.doc.items() if k not in timing} == {
        k: v for k, v in result.doc.items() if k not in timing
    }


def test_a_zenoh_mission_of_four_processes(uavsearch_zenoh_team: Callable[..., MissionResult]) -> None:
    result = uavsearch_zenoh_team("spiral", profile="ideal", protocol="robust", speed=50.0)
    assert_invariants(result)
    assert str(result["end_reason"]).startswith("T_end"), result["end_reason"]
    assert len(result["agents"]) == 4

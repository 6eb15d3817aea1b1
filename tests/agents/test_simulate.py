"""The deterministic simulation of the asynchronous runtime: the real agents and monitor on a virtual
clock and an in-memory network — repeatable bit for bit, far faster than the mission it simulates,
and faulted by the same shim."""

from __future__ import annotations

import gc
import time

import pytest

from uavsearch.agents import simulate
from uavsearch.agents.simulate import SimulatedMission, simulate_mission
from uavsearch.sim.scenes import generate_scene

TIMING = {"cpu_s", "sim_wall_s", "wall_s"}


def _strip(doc: dict) -> dict:
    return {k: v for k, v in doc.items() if k not in TIMING}


@pytest.fixture(scope="module")
def scene():
    return generate_scene("A", 3)


def test_one_seed_gives_one_mission(scene) -> None:
    run = SimulatedMission(scene=scene, profile="lossy-30", run_seed=11)
    a, b = simulate_mission(run), simulate_mission(run)
    assert _strip(a) == _strip(b)
    assert a["runtime"] == "async" and a["agent_exit_codes"] == [0, 0, 0, 0]
    assert a["bad_telemetry"] == {}  # every event the agents send is one the monitor's models take


def test_the_run_seed_moves_the_fault_draws(scene) -> None:
    a = simulate_mission(SimulatedMission(scene=scene, profile="lossy-30", run_seed=1))
    b = simulate_mission(SimulatedMission(scene=scene, profile="lossy-30", run_seed=2))
    assert a["messages"] != b["messages"]


def test_virtual_time_not_wall_time(scene) -> None:
    t0 = time.monotonic()
    doc = simulate_mission(SimulatedMission(scene=scene))
    wall = time.monotonic() - t0
    assert doc["end_reason"].startswith("T_end")
    assert doc["mission_time_s"] > 50 * wall  # a mission of ~100 s in well under 2 s
    assert doc["double_owned_max"] == 0 and doc["orphan_cells_end"] == 0
    assert doc["dsf_consistency"] == 1.0


def test_faults_reach_the_simulated_agents(scene) -> None:
    doc = simulate_mission(SimulatedMission(scene=scene, profile="lossy-30", run_seed=3))
    dropped = sum(sum(c["dropped_by"].values()) for c in doc["messages"].values())
    assert dropped > 0
    assert doc["messages"]["pose"]["dropped_by"].get("loss:bernoulli", 0) > 0


@pytest.mark.parametrize("method", ["global-greedy", "lawnmower", "random-waypoint", "hollinger", "hou"])
def test_the_other_methods_fly_the_async_runtime_under_loss(scene, method: str) -> None:
    doc = simulate_mission(SimulatedMission(scene=scene, method=method, profile="lossy-30", run_seed=3))
    assert doc["agent_exit_codes"] == [0, 0, 0, 0] and doc["bad_telemetry"] == {}
    assert doc["end_reason"].startswith("T_end"), doc["end_reason"]
    channel = {"hollinger": "fusion", "hou": "auction"}.get(method)
    if channel is None:
        assert doc["N_msg"] == 0
    else:
        sent = doc["messages"][channel]
        assert sent["sent"] > 0 and sent["dropped_by"].get("loss:bernoulli", 0) > 0, sent
        assert doc["N_msg"] > 0 and doc["payload_bytes"] > 0
    assert doc["rho_rev"] > 0  # none of them has regions


@pytest.mark.parametrize(
    ("key", "refusals"),
    [("ab" * 32, {"dsf": "unauthenticated", "region/grant": "unauthenticated", "pose": "unauthenticated"}),
     (None, {"dsf": "epoch_conflict", "region/grant": "epoch_conflict", "pose": "future_epoch"})],
)  # fmt: skip
def test_an_outsiders_forgeries_change_nothing_in_a_simulated_mission(
    key: str | None, refusals: dict[str, str]
) -> None:
    """Without --secure: an outsider forging DSF positives at a far cell, grants never asked for and
    far-future epochs under every UAV's key, all mission long, leaves the mission exactly as it was
    without the attack. With the mission key every forgery fails its tag; without one, the replay
    guard's epoch rules refuse them (a forger that knew a sender's epoch would get past those: the
    brains' own checks and the key are what remain, see docs/reliability.md)."""
    scene = generate_scene("A", 56)
    calm = simulate_mission(SimulatedMission(scene=scene, mission_key=key))
    hit = simulate_mission(SimulatedMission(scene=scene, mission_key=key, attack=("dsf", "grant", "epoch")))
    assert hit["attack"]["sent"]["dsf"] > 100 and hit["attack"]["sent"]["pose"] > 100
    for f in ("C_first", "C_all", "C_end", "success", "targets_found", "rho_rev", "N_msg", "mission_time_s"):
        assert hit[f] == calm[f], (f, hit[f], calm[f])
    assert hit["success"] and hit["dsf_consistency"] == 1.0 and not hit["protocol_errors"]
    for ch, reason in refusals.items():
        assert hit["messages"][ch]["rejected_by"].get(reason, 0) > 0, hit["messages"][ch]
        assert not calm["messages"][ch]["rejected_by"]
    assert hit["messages"]["pose"]["delivered"] == calm["messages"]["pose"]["delivered"]


def test_the_simulation_freezes_the_set_up_heap_once_per_process() -> None:
    """`freeze_heap_once`: the objects alive at the first mission go to the permanent generation
    (full collections during missions then skip them), and later missions freeze nothing more
    (what they allocate stays collectable)."""
    simulate.freeze_heap_once()
    frozen = gc.get_freeze_count()
    assert frozen > 0
    _junk = [[i] for i in range(1000)]  # new container objects, alive now
    simulate.freeze_heap_once()
    assert gc.get_freeze_count() == frozen

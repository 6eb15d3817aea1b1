"""Local termination in the agent runtime (`SearchParams.termination = "local"`): the team stops by
itself on its own gossiped coverage estimate, the monitor only measures the oracle T_end, and the
mission's document says how late each UAV stopped, and that none stopped early."""

from __future__ import annotations

import pytest

from uavsearch.agents.simulate import SimulatedMission, simulate_mission
from uavsearch.model.params import SearchParams
from uavsearch.sim.scenes import generate_scene


@pytest.mark.timeout(120)
@pytest.mark.parametrize("profile", ["ideal", "lossy-30"])
def test_the_team_stops_by_itself_and_never_before_the_oracle(profile: str) -> None:
    scene = generate_scene("A", 3, SearchParams())
    local = {"termination": "local", "protocol": "robust"}
    doc = simulate_mission(SimulatedMission(scene=scene, method="proposed", profile=profile, params=local))
    term = doc["termination"]
    assert doc["end_reason"].startswith("the team stopped by itself"), doc["end_reason"]
    assert term["rule"] == "local" and term["oracle_t_end_s"] is not None
    assert sorted(term["stops"]) == ["0", "1", "2", "3"] and term["never_stopped"] == []
    assert term["early_stops"] == 0
    assert all(s["t"] >= term["oracle_t_end_s"] for s in term["stops"].values())
    # the decisions too (telemetry rounds times to 0.1 ms)
    assert all(s["at"] >= term["oracle_t_end_s"] - 1e-3 for s in term["stops"].values())
    assert 0 <= term["termination_lag_s"]["max"] <= 10.0  # seconds of mission time, not minutes
    assert doc["messages"]["coverage"]["delivered"] > 0


@pytest.mark.timeout(120)
def test_the_paper_rule_documents_nothing_new() -> None:
    scene = generate_scene("A", 3, SearchParams())
    doc = simulate_mission(SimulatedMission(scene=scene, method="proposed", profile="ideal"))
    assert "termination" not in doc and doc["end_reason"].startswith("T_end")
    assert "coverage" not in doc["messages"]

"""The `uavsearch.testing` pytest plugin: registered through `pytest11` and light to load, its
assertion helpers fire on broken documents with messages that name the mission, the invariant and
the figures, its simulated team is the mission of a stress row, its Zenoh team stops every process
it started, and its marker and option select the slow tests."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from collections.abc import Callable
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import pytest

from tests.helpers import pid_alive, wait_until
from uavsearch.methods import MethodSpec
from uavsearch.methods.baselines import GlobalGreedyPlanner
from uavsearch.testing import (
    MissionResult,
    assert_completed,
    assert_dsf_consistent,
    assert_invariants,
    assert_no_double_ownership,
    assert_no_orphaned_cells,
    run_simulated,
)
from uavsearch.testing.plugin import TeamLauncher
from uavsearch.testing.team import fault_arguments

GOOD = {
    "method": "proposed",
    "profile": "lossy-30",
    "protocol": "robust",
    "scene_seed": 14,
    "run_seed": 99,
    "double_owned_max": 0,
    "orphan_cells_end": 0,
    "dsf_consistency": 1.0,
    "failure": None,
}


@pytest.mark.processes
def test_the_plugin_is_a_pytest11_entry_point_that_loads_no_runtime() -> None:
    found = {ep.name: ep.value for ep in entry_points(group="pytest11")}
    assert found.get("uavsearch") == "uavsearch.testing.plugin"
    code = "import json, sys\nimport uavsearch.testing.plugin\nprint(json.dumps(sorted(sys.modules)))\n"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    loaded = set(json.loads(out.stdout))
    assert "uavsearch.testing.plugin" in loaded
    assert not loaded & {"zenoh", "uavsearch.agents", "uavsearch.transport", "numba", "matplotlib"}


def test_a_sound_document_passes_every_helper() -> None:
    assert_invariants(GOOD)
    assert_dsf_consistent({**GOOD, "method": "lawnmower", "dsf_consistency": None})  # no DSF: n/a


@pytest.mark.parametrize(
    ("helper", "broken", "figures"),
    [
        (assert_no_double_ownership, {"double_owned_max": 3}, "double_owned_max=3"),
        (assert_no_orphaned_cells, {"orphan_cells_end": 5}, "orphan_cells_end=5"),
        (assert_dsf_consistent, {"dsf_consistency": 0.75}, "dsf_consistency=0.7500 < 1.0"),
        (assert_completed, {"failure": "agent 2 lost"}, "failure='agent 2 lost'"),
    ],
)
def test_each_helper_fires_on_a_broken_document(
    helper: Callable[[Any], None], broken: dict[str, Any], figures: str
) -> None:
    with pytest.raises(AssertionError) as exc:
        helper({**GOOD, **broken})
    message = str(exc.value)
    assert "method=proposed profile=lossy-30 protocol=robust scene_seed=14 run_seed=99" in message
    assert figures in message


def test_assert_invariants_names_every_invariant_broken() -> None:
    with pytest.raises(AssertionError) as exc:
        assert_invariants({**GOOD, "double_owned_max": 2, "dsf_consistency": 0.5})
    message = str(exc.value)
    assert "no double ownership violated: double_owned_max=2" in message
    assert "DSF consistency violated: dsf_consistency=0.5000" in message
    assert "orphan" not in message
    assert_invariants({**GOOD, "dsf_consistency": 0.5}, dsf_minimum=0.5)


def test_a_document_without_the_figures_fails_rather_than_passes() -> None:
    with pytest.raises(AssertionError, match="has no 'double_owned_max'"):
        assert_no_double_ownership({"method": "proposed"})
    with pytest.raises(AssertionError, match="dsf_consistency=None with DSF"):
        assert_dsf_consistent({**GOOD, "dsf_consistency": None})  # proposed floods: a report is missing


def test_the_simulated_team_flies_the_mission_of_a_stress_row(
    uavsearch_sim: Callable[..., MissionResult],
) -> None:
    from uavsearch.agents.stress import RowSpec, run_row, run_seed

    seed = run_seed(9, "lossy-30", 9)
    result = uavsearch_sim("proposed", profile="lossy-30", protocol="robust", scene_seed=9, run_seed=seed)
    assert result.seeds == {"scene_seed": 9, "run_seed": seed}
    row = run_row(RowSpec(profile="lossy-30", protocol="robust", scene_seed=9, run_seed=seed))
    for key in ("C_first", "C_all", "double_owned_max", "orphan_cells_end", "dsf_consistency", "N_msg"):
        assert result[key] == row[key], key
    assert_invariants(result)


def test_a_real_mission_that_orphans_cells_is_caught() -> None:
    """The paper's one-shot hand-off under 30 % loss: a lost grant leaves cells without an owner on
    this row (stress seed 9, scene 14), which the helper reports."""
    from uavsearch.agents.stress import run_seed

    result = run_simulated(
        "proposed", profile="lossy-30", protocol="paper", scene_seed=14, run_seed=run_seed(9, "lossy-30", 14)
    )
    assert result["orphan_cells_end"] > 0
    with pytest.raises(AssertionError, match=r"no orphaned cell violated: orphan_cells_end=\d+") as exc:
        assert_invariants(result)
    assert result.label in str(exc.value)


def test_the_simulation_refuses_process_faults_plainly() -> None:
    with pytest.raises(NotImplementedError, match="runs no process faults"):
        run_simulated("proposed", faults=["kill 1@20"])


def test_a_method_spec_must_be_the_registered_one() -> None:
    mine = MethodSpec("my-greedy", "a test's own method", GlobalGreedyPlanner)
    with pytest.raises(ValueError, match="not the MethodSpec registered"):
        run_simulated(mine)
    with pytest.raises(ValueError, match="unknown method 'nope'"):
        run_simulated("nope")


def test_faults_become_the_mission_commands_flags() -> None:
    assert fault_arguments(["kill 1@20", "freeze 2@10:15"], restart=True) == [
        "--kill", "1@20", "--freeze", "2@10:15", "--restart",
    ]  # fmt: skip
    with pytest.raises(ValueError, match="give 'kill WHO@SECONDS'"):
        fault_arguments(["pause 1@20"])
    with pytest.raises(ValueError, match="--kill"):
        fault_arguments(["kill one@20"])


@pytest.mark.processes
def test_the_zenoh_team_stops_every_process_it_started(uavsearch_zenoh_team: TeamLauncher) -> None:
    team = uavsearch_zenoh_team.start("proposed", speed=2.0)  # slow: still flying when stopped
    wanted = {"router", "monitor", *(f"agent {k}" for k in range(4))}

    def all_up() -> bool:
        pids = team.pids()
        return set(pids) >= wanted and all(pid_alive(p) for p in pids.values())

    wait_until(all_up, timeout=90.0, step=0.1, what="the mission's six processes")
    pids = team.pids()
    assert team.stop() == []
    assert not any(pid_alive(p) for p in pids.values()), pids
    assert team.proc is not None and team.proc.poll() is not None


@pytest.mark.processes
def test_the_marker_and_the_option_select_zenoh_tests(tmp_path: Path) -> None:
    (tmp_path / "test_user.py").write_text(
        textwrap.dedent(
            """
            def test_fast(uavsearch_sim):
                assert callable(uavsearch_sim)

            def test_slow(uavsearch_zenoh_team):
                raise AssertionError("deselected, never run")
            """
        )
    )

    def pytest_run(*args: str) -> str:
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *args]
        env = {k: v for k, v in os.environ.items() if k != "PYTEST_ADDOPTS"}  # (the outer run's -v)
        r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env)
        return r.stdout + r.stderr

    assert "1 passed, 1 deselected" in pytest_run("-m", "not uavsearch_zenoh", "test_user.py")
    chosen = pytest_run("--collect-only", "-m", "uavsearch_zenoh", "test_user.py")
    assert "test_user.py::test_slow" in chosen and "test_fast" not in chosen
    assert "--uavsearch-zenoh-timeout" in pytest_run("--help")

"""`uavsearch.testing`: run a team in your own tests, and assert the invariants of its mission.

For people who test their own methods and protocols. As a pytest plugin (entry point `pytest11`,
loaded wherever uavsearch is installed) it gives the fixtures `uavsearch_sim` (the deterministic
simulation of the asynchronous runtime) and `uavsearch_zenoh_team` (real Zenoh processes on
loopback), see `uavsearch.testing.plugin`. Without pytest: `run_simulated` and `launch_team`.
Both give a `MissionResult` (the monitor's metrics document, the seeds that replay it), which the
assertion helpers judge: `assert_invariants` and the finer `assert_no_double_ownership`,
`assert_no_orphaned_cells`, `assert_dsf_consistent` and `assert_completed`.

Process faults (kill, freeze, restart) are flown by the Zenoh team; the deterministic simulation
takes the same `faults=` argument and accepts only an empty schedule, as it has no process faults.
Importing this package loads neither Zenoh nor the agents; the missions import them when flown.
"""

from uavsearch.testing.invariants import (
    assert_completed,
    assert_dsf_consistent,
    assert_invariants,
    assert_no_double_ownership,
    assert_no_orphaned_cells,
)
from uavsearch.testing.results import MissionResult
from uavsearch.testing.simulated import run_simulated
from uavsearch.testing.team import ZenohTeam, launch_team

__all__ = [
    "MissionResult",
    "ZenohTeam",
    "assert_completed",
    "assert_dsf_consistent",
    "assert_invariants",
    "assert_no_double_ownership",
    "assert_no_orphaned_cells",
    "launch_team",
    "run_simulated",
]

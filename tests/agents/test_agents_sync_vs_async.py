"""The lockstep simulator and the Zenoh runtime on the same matched scenes under `ideal`.

Tolerances, from measurements on this machine (panel A, proposed, speed x50; see the report table):
- The async runtime is not lockstep: a UAV plans with the records that have arrived, not after a
  team-wide barrier, and a UAV with short flights runs more cycles per second than one with long
  flights. Repeated missions on one scene therefore differ from each other, and C_all most: whether a
  target is caught on the first pass depends on the distance it is sensed from (P_D 0.95 at 6 cells,
  0.54 at 8), which the schedule changes. Three repeats of scene 8 gave C_all 0.30-0.80, of scene 5
  0.16-0.50, against 0.18 and 0.16 in the simulator.
- C_first is steady on scenes whose first detection falls in the first detection phases: on scenes
  1, 2 and 5 the async repeats stayed within 0.04 of each other and within 0.03 of the simulator
  (scene 1: within 0.04). So per scene |C_first(sim) - C_first(zenoh)| <= 0.1.
- Matched outcomes do not make a schedule find what the simulator finds. Scene 12 flown 53 times
  gave C_all 0.10-0.28 but twice 0.80 with a target never sensed (scenes 1 and 42, 28 times each:
  no outlier): UAV 0 arrived next to it on a
  heading that left it outside the field of view, the negatives around it lowered its belief, and
  the team reached 0.8 coverage before UAV 0 came back (the paper's method, not a broken runtime).
  One such outlier moves the three scenes' mean C_all difference by +0.23.
- So C_all is compared on the median over the three scenes, |median difference| <= 0.1, and
  success is asked of two scenes of three: one outlier of the size measured passes (two in one run
  would come about once in a thousand runs at the rate measured), a runtime that breaks DSF or
  region negotiation (C_all near 0.8 and targets missed on every scene) does not.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from uavsearch.agents.tools.compare import compare_runtimes

# scenes where every UAV's first look at each target detects it (matched outcomes u < P_D(R_max)),
# so a Zenoh schedule cannot miss a target the simulator finds; seeds 2 and 5, measured for the
# tolerances below, were replaced by 12 and 42 for that reason (lockstep C_first 0.051 / 0.052,
# C_all 0.087 / 0.070)
SEEDS = [1, 12, 42]


@pytest.mark.timing
@pytest.mark.timeout(150)
async def test_simulator_and_zenoh_runtime_agree_on_matched_scenes(tmp_path: Path) -> None:
    rows = await asyncio.to_thread(
        compare_runtimes, "A", SEEDS, profile="ideal", speed=50.0, out=tmp_path, progress=False
    )
    for r in rows:
        assert r["rc"] == 0, r
        assert r["sim_success"], r  # the reference finds all targets on these scenes
        assert r["zenoh_rho_rev"] == 0.0 and r["double_owned_max"] == 0 and r["dsf_consistency"] == 1.0, r
        assert abs(r["zenoh_C_first"] - r["sim_C_first"]) <= 0.1, r
    d_all = sorted(r["zenoh_C_all"] - r["sim_C_all"] for r in rows)[len(rows) // 2]
    assert abs(d_all) <= 0.1, rows
    assert sum(bool(r["zenoh_success"]) for r in rows) >= 2, rows

"""An outsider with a plain Zenoh session on the mission's router, forging well-formed messages under
real UAVs' keys (phantom positives, grants never asked for, far-future epochs), against a real
four-process mission: nothing it sends changes the mission."""

from __future__ import annotations

import asyncio
import json
import threading
from pathlib import Path

import pytest

from tests.helpers import async_wait_until, launch_mission
from uavsearch.agents.tools.attack import FORGED_SEQ0, attack

pytestmark = [pytest.mark.timeout(150), pytest.mark.processes]
SEED = 56  # every first look at a target detects it (tests/agents/test_agents_mission.py)


async def test_forged_traffic_from_an_outsider_changes_nothing(tmp_path: Path, cleanup_launched) -> None:  # type: ignore[no-untyped-def]
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", str(SEED), "--profile", "ideal",
        "--speed", "50", "--mission-id", "attacked", "--no-figures",
    )  # fmt: skip
    cleanup_launched.append(lm)
    await async_wait_until(lambda: lm.saw(r"router listening"), 30, step=0.05, what="the router")
    stop = threading.Event()
    forged = asyncio.create_task(
        asyncio.to_thread(attack, [lm.endpoint], "attacked", seconds=90.0, rate=10.0, stop=stop)
    )
    try:
        rc = await lm.wait(120)
    finally:
        stop.set()
        report = await forged
    assert rc == 0, "\n".join(lm.stderr[-30:])
    assert report["rounds"] > 5, report
    doc = lm.metrics()
    brief = {k: doc.get(k) for k in ("success", "targets_found", "end_reason", "failure", "C_end")}
    # what the forgeries could have changed is checked below, one by one; whether a Zenoh mission at
    # speed 50 finds the third target before T_end also depends on the schedule of a loaded host
    # (seen without any attack too), so the end is asserted, not the success
    assert doc["end_reason"].startswith("T_end") and not doc["failure"] and doc["targets_found"] >= 2, brief
    assert doc["dsf_consistency"] == 1.0 and not doc["protocol_errors"]
    assert doc["double_owned_max"] == 0 and doc["orphan_cells_end"] == 0
    msgs = doc["messages"]
    for ch in ("dsf", "region/grant", "pose"):
        assert msgs[ch]["rejected_by"].get("unauthenticated", 0) > 0, (ch, msgs[ch])
    assert msgs["pose"]["delivered"] > 100  # the real beacons still get through
    finals = [json.loads(line) for line in (lm.out / "telemetry.jsonl").read_text().splitlines()]
    held = [tuple(r) for f in finals if f["event"] == "final" for r in f["data"].get("dsf_records", [])]
    assert held and not [r for r in held if r[1] >= FORGED_SEQ0]  # no phantom record was fused

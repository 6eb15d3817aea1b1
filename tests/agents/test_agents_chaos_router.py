"""The router's death where it is essential (a secure mission: every process is its client), and the
monitor's telemetry log replayed as it is left by a death (a torn last line)."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

from tests.helpers import launch_mission, no_process_left
from uavsearch.agents.monitor import MonitorConfig
from uavsearch.agents.monitor.replay import rebuild_from_telemetry

pytestmark = [pytest.mark.timeout(120), pytest.mark.processes]


async def test_a_killed_router_ends_a_secure_mission_with_what_was_flown(
    tmp_path: Path, cleanup_launched
) -> None:  # type: ignore[no-untyped-def]
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", "3", "--speed", "50", "--no-figures",
        "--secure", "--kill", "router@20", scheme="tls",
    )  # fmt: skip
    cleanup_launched.append(lm)
    rc = await lm.wait(90)
    assert rc == 1  # the exit-code table: an abnormal end
    doc = lm.metrics()
    assert "router" in doc["failure"] and doc["end_reason"] == doc["failure"]
    assert doc["router_exit"] == "killed by SIGKILL"
    assert doc["sensing_actions"] > 0 and doc["C_end"] > 0  # the monitor wrote what was flown
    assert [f["who"] for f in doc["chaos"]] == ["router"]
    await no_process_left(lm.processes())

    # its telemetry log, torn in its last line as a killed monitor leaves it, still replays
    log = tmp_path / "torn" / "telemetry.jsonl"
    log.parent.mkdir()
    shutil.copy(lm.out / "telemetry.jsonl", log)
    whole = _replay(lm.out, log)
    with open(log, "a", encoding="utf-8") as f:
        f.write('{"wall": 1.0, "src": 0, "event": "sense", "da')
    digest = hashlib.sha256(log.read_bytes()).hexdigest()
    torn = _replay(lm.out, log)
    assert hashlib.sha256(log.read_bytes()).hexdigest() == digest  # read, never rewritten
    assert torn["telemetry_lines_skipped"] == whole["telemetry_lines_skipped"] + 1
    same = ("sensing_actions", "C_end", "N_msg", "L_team", "targets_found", "double_owned_max")
    assert {k: torn[k] for k in same} == {k: whole[k] for k in same}
    assert whole["sensing_actions"] == doc["sensing_actions"]  # the monitor's own count
    assert (log.parent / "metrics.json").exists() and torn["end_reason"] == "replayed"


def _replay(mission_out: Path, log: Path) -> dict:  # type: ignore[type-arg]
    cfg = MonitorConfig(
        scene=mission_out / "scene.json", agents=4, out=log.parent, figures=False, progress=False,
        speed=50.0, params_json='{"protocol": "robust"}',
    )  # fmt: skip
    return rebuild_from_telemetry(cfg, log, "replayed")

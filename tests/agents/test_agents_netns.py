"""Agents on separate virtual hosts: deploy/netns/testbed.sh puts the router, the monitor and each
agent in its own Linux network namespace, linked by veth pairs. Runs only as root with `ip netns`;
otherwise it is skipped with the reason."""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

pytestmark = pytest.mark.processes  # every test here launches OS processes

TESTBED = Path(__file__).resolve().parents[2] / "deploy" / "netns" / "testbed.sh"


def _why_not() -> str | None:
    if not sys.platform.startswith("linux"):
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "the netns test bed needs root (ip netns add)"
    if shutil.which("ip") is None:
        return "iproute2 `ip` is not installed"
    probe = f"uavprobe{uuid.uuid4().hex[:6]}"
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if r.returncode != 0:
        return f"`ip netns add` is not permitted here: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


async def _testbed(args: list[str], env: dict[str, str]) -> tuple[int | None, str]:
    """Run `testbed.sh ARGS` (140 s at most, then `down` its prefix, the argument after OUT, either
    way): its exit code and its output."""
    proc = await asyncio.create_subprocess_exec(
        "bash",
        str(TESTBED),
        *args,
        env={**os.environ, "PYTHON": sys.executable, **env},
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.STDOUT,
    )
    try:
        text, _ = await asyncio.wait_for(proc.communicate(), 140)
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
        subprocess.run(["bash", str(TESTBED), "down", args[3]], capture_output=True)
    return proc.returncode, text.decode(errors="replace")


@pytest.mark.timeout(150)
async def test_agents_on_separate_network_namespaces(tmp_path: Path) -> None:
    reason = _why_not()
    if reason:
        pytest.skip(reason)
    prefix = f"uavt{uuid.uuid4().hex[:4]}"
    out = tmp_path / "netns"
    # seed 56: every first look at a target detects it (see test_agents_mission's docstring)
    rc, log = await _testbed(
        ["run", "4", str(out), prefix, "--", "--speed", "50", "--profile", "ideal"], {"SEED": "56"}
    )
    assert rc == 0, log + "".join(
        (out / f).read_text()[-2000:] for f in ("monitor.log",) if (out / f).exists()
    )
    doc = json.loads((out / "metrics.json").read_text())
    brief = {k: doc.get(k) for k in ("success", "targets_found", "rho_rev", "double_owned_max", "end_reason")}
    assert doc["rho_rev"] == 0.0 and doc["double_owned_max"] == 0, brief
    assert doc["targets_found"] >= 1, (
        brief
    )  # every target is not a property of the runtime (tests.helpers.detections_kept)
    assert doc["dsf_consistency"] == 1.0
    namespaces = {a["netns"] for a in doc["agents"]}
    assert len(namespaces) == 4 and os.stat("/proc/self/ns/net").st_ino not in namespaces
    leftover = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert prefix not in leftover


@pytest.mark.timeout(150)
async def test_a_team_with_no_monitor_on_separate_network_namespaces(tmp_path: Path) -> None:
    """`testbed.sh team`: a router and four agents from one mission file, each on its own virtual
    host, and no monitor process anywhere: the team starts, stops and leaves by itself, and
    `uavsearch collect` works its metrics out of the agents' summaries."""
    reason = _why_not()
    if reason:
        pytest.skip(reason)
    prefix = f"uavn{uuid.uuid4().hex[:4]}"
    out = tmp_path / "team"
    rc, log = await _testbed(
        ["team", "4", str(out), prefix], {"SEED": "3", "PROFILE": "lossy-30", "SPEED": "50"}
    )
    logs = "".join(
        (out / f"agent{i}.log").read_text()[-800:] for i in range(4) if (out / f"agent{i}.log").exists()
    )
    assert rc == 0, log + logs
    doc = json.loads((out / "metrics.json").read_text())
    term = doc["termination"]
    assert doc["collected_from"] == "summaries" and len(term["stops"]) == 4, term
    assert term["early_stops"] == 0 and term["never_stopped"] == []
    assert not (out / "telemetry.jsonl").exists()  # no monitor wrote anything
    leftover = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert prefix not in leftover

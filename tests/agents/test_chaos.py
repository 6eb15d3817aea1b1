"""The launcher's fault injector: real signals to real processes, at the times the faults name."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from uavsearch.agents.chaos import Chaos, parse_freeze


@pytest.mark.timeout(30)
def test_two_freezes_overlap_as_their_times_say(tmp_path: Path) -> None:
    """`--freeze 1@10:14 --freeze 2@12:14`: agent 2 is stopped while agent 1 still is (the injector
    once waited for the first freeze to end before it looked at the second)."""
    procs = {
        f"agent {k}": subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"]) for k in (1, 2)
    }
    try:
        (tmp_path / "started.json").write_text(json.dumps({"wall_time": time.time()}))
        said: list[str] = []
        faults = [parse_freeze("1@10:1.5"), parse_freeze("2@12:1.5")]
        chaos = Chaos(faults, procs, tmp_path, speed=50.0, say=said.append)  # mission 10 s: 0.2 wall s
        chaos.start()
        chaos.join(10.0)
        assert not chaos.is_alive(), said
        order = [" ".join(line.split()[1:5]).replace(" to", "") for line in said]
        assert order == ["SIGSTOP agent 1", "SIGSTOP agent 2", "SIGCONT agent 1", "SIGCONT agent 2"], said
        done = json.loads((tmp_path / "chaos.json").read_text())
        assert [d["who"] for d in done] == ["agent 1", "agent 2"]
        assert done[1]["wall_time"] - done[0]["wall_time"] < 1.0  # 2 s of mission apart at speed 50
        assert all(p.poll() is None for p in procs.values())  # resumed, still running
    finally:
        for p in procs.values():
            p.kill()
            p.wait(5)

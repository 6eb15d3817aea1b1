"""What an agent reports about its own cost (`agents[].rss_mb_max` in a mission's metrics)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from uavsearch.agents.agent import peak_rss_mb

pytestmark = pytest.mark.processes  # every test here launches OS processes


def test_peak_rss_is_the_agents_own_not_its_big_parents() -> None:
    """Linux carries `ru_maxrss` across exec from the forking parent: a child started by a 300 MiB
    process would report 300 MiB. The agent reads its own high-water mark instead."""
    ballast = bytearray(300 * 1024 * 1024)
    for i in range(0, len(ballast), 4096):
        ballast[i] = 1  # make it resident
    code = "from uavsearch.agents.agent import peak_rss_mb; print(peak_rss_mb())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    child = float(out.stdout)
    assert peak_rss_mb() > 300  # this process did hold the ballast
    assert 10 < child < 200, child  # the child's own interpreter, numpy and Zenoh bindings
    del ballast

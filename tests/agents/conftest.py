"""Fixtures of the agent tests."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest
import structlog

from tests.helpers import Launched, pid_alive


@pytest.fixture(autouse=True)
def _keep_logging() -> Iterator[None]:
    """Commands run in this process (the swarm's quiet mode, `stress`) configure structlog for the
    whole process: give the next tests the configuration they had."""
    saved = structlog.get_config()
    yield
    structlog.configure(**saved)


@pytest.fixture()
async def cleanup_launched():  # type: ignore[no-untyped-def]
    """Kill whatever a failed test left running (by the pids the launcher recorded)."""
    launched: list[Launched] = []
    yield launched
    for lm in launched:
        if lm.proc.returncode is None:
            lm.proc.kill()
            await lm.proc.wait()
        for pid in lm.processes().values():
            if pid_alive(pid):
                os.kill(pid, 9)

"""An agent's tasks belong to one task group: they end with it, and one that fails ends the agent.
On the virtual clock and the in-memory network: no Zenoh, no wall time."""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path
from typing import Any

import pytest

from uavsearch.agents.agent import Agent
from uavsearch.agents.config import AgentConfig, Host
from uavsearch.agents.waits import wait_for
from uavsearch.sim.scenes import generate_scene
from uavsearch.transport.clock import virtual_clock
from uavsearch.transport.memory import MemoryNetwork
from uavsearch.transport.vloop import run_virtual


async def _run_alone(**cfg: Any) -> tuple[int, set[str]]:
    """One agent with no monitor; its exit code and the tasks still there after it."""
    loop = asyncio.get_running_loop()
    net = MemoryNetwork(loop=loop)
    host = Host(clock=virtual_clock(loop), open_session=net.session, scene=generate_scene("A", 3), epoch=1)
    agent = Agent(AgentConfig(scene=Path("<simulated>"), uav=0, warm_up=False, mission="sim", **cfg), host)
    rc = await agent.run()
    await asyncio.sleep(0)
    left = {t.get_name() for t in asyncio.all_tasks() if t is not asyncio.current_task()}
    return rc, left


def test_an_agent_that_never_starts_ends_its_tasks() -> None:
    rc, left = run_virtual(_run_alone(start_timeout_s=5.0))
    assert rc == 3 and not left


def test_a_failing_task_ends_the_agent_and_every_other_task(monkeypatch: pytest.MonkeyPatch) -> None:
    async def broken_beacon(self: Agent) -> None:
        await asyncio.sleep(1.0)
        raise RuntimeError("beacon broke")

    monkeypatch.setattr(Agent, "beacon", broken_beacon)
    rc, left = run_virtual(_run_alone(start_timeout_s=60.0))
    assert rc == 1 and not left


async def _cancelled_as_it_wakes(wait: Any) -> bool:
    """A task waiting for an event is cancelled just as the event's waiter finished: whether it
    ended (Python 3.11's `asyncio.wait_for` returns then, and the task would go on)."""
    ev = asyncio.Event()

    async def worker() -> None:
        while True:
            await wait(ev.wait(), 10.0)
            ev.clear()
            await asyncio.sleep(0.01)

    task = asyncio.create_task(worker())
    await asyncio.sleep(0.1)
    ev.set()
    await asyncio.sleep(0)
    await asyncio.sleep(0)  # the inner wait is done, the worker not resumed yet
    task.cancel()
    await asyncio.sleep(0.1)
    ended = task.done()
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    return ended


def test_a_wait_keeps_a_cancellation_that_arrives_as_it_wakes() -> None:
    assert run_virtual(_cancelled_as_it_wakes(wait_for))
    if sys.version_info < (3, 12):  # the schedule that loses it with the standard library's wait
        assert not run_virtual(_cancelled_as_it_wakes(asyncio.wait_for))

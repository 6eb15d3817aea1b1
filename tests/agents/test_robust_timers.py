"""The robust timers run at the brain's deadlines: armed after every step, never polled. A stand-in
brain and host on the virtual clock: no network, no wall time."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

from uavsearch.agents.config import AgentConfig
from uavsearch.agents.peer_watch import PeerWatch
from uavsearch.agents.robust import RobustDriver
from uavsearch.brain import Step
from uavsearch.transport.clock import virtual_clock
from uavsearch.transport.vloop import run_virtual


class Brain:
    """Deadlines the test sets; `on_timer` runs (and clears) the due ones and notes when."""

    robust = True
    suspended = False
    gone: frozenset[int] = frozenset()

    def __init__(self) -> None:
        self.deadlines: list[float] = []
        self.looked = 0  # next_deadline calls
        self.ran: list[float] = []

    def next_deadline(self) -> float | None:
        self.looked += 1
        return min(self.deadlines, default=None)

    def on_timer(self, now: float) -> Step:
        self.ran.append(round(now, 6))
        self.deadlines = [t for t in self.deadlines if t > now]
        return Step()


class Host:
    def __init__(self, driver: list[RobustDriver]) -> None:
        self.driver = driver

    def apply(self, step: Step) -> None:
        self.driver[0].arm()  # as the agent does after every step

    def refresh_neighbours(self) -> None:
        pass

    def floored_span(self, mission_s: float) -> float:
        return mission_s

    def tele(self, event: str, **data: Any) -> None:
        pass

    def redeclare_alive(self) -> None:
        pass


async def _timeline() -> tuple[list[float], int]:
    loop = asyncio.get_running_loop()
    clock = virtual_clock(loop).at_speed(2.0)  # two mission seconds per (virtual) second
    clock.start()
    brain = Brain()
    brain.deadlines = [20.0]
    cfg = AgentConfig(scene=Path("<simulated>"), uav=0, speed=2.0)
    holder: list[RobustDriver] = []
    driver = RobustDriver(Host(holder), brain, cfg, clock, PeerWatch([1], 3.0, 5.0, 2.0))
    holder.append(driver)
    task = asyncio.create_task(driver.timers())
    await asyncio.sleep(1.0)  # mission 2: a step brings an earlier deadline
    brain.deadlines.append(6.0)
    driver.arm()
    await asyncio.sleep(1.0)  # mission 4: one later than the armed one changes nothing
    brain.deadlines.append(30.0)
    driver.arm()
    await asyncio.sleep(19.0)  # to mission 42
    task.cancel()
    looked = brain.looked
    return brain.ran, looked


def test_the_timers_run_at_the_deadlines_and_a_step_brings_an_earlier_one_forward() -> None:
    ran, looked = run_virtual(_timeline())
    assert ran == [6.0, 20.0, 30.0]
    assert looked < 20  # a few looks per deadline and per step; a 0.25 s poll would take 168

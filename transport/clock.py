"""The one clock of a mission process: mission time, a monotonic clock and the time of day.

The Bus, the agent, the monitor and the launcher read time through a `Clock` and nothing else
(`tests/core/test_architecture.py` checks that no other module of `agents/` or `transport/bus.py`
calls `time.`): a real process hands them `Clock()`, the deterministic simulation hands them
`virtual_clock(loop)`, which reads the virtual loop, so the same code runs on both.

- `monotonic()`: seconds of a clock that never goes back (timeouts, flight progress, gaps);
- `wall_ns()` / `wall()`: the time of day, the one clock every process of a mission shares (the
  start of a mission, the replay window of the wire, journal stamps);
- `mission()`: mission seconds since the mission's origin (`start`), `speed` mission seconds per
  monotonic second; 0 before the start;
- `span(mission_s)`: the monotonic seconds a span of mission time takes (`mission_s / speed`).

`Stopwatch` measures the tool itself (a simulation's CPU and wall seconds), never mission time.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable


class Clock:
    """Time for one mission process (see the module docstring)."""

    def __init__(
        self,
        monotonic: Callable[[], float] = time.monotonic,
        wall_ns: Callable[[], int] = time.time_ns,
        speed: float = 1.0,
        sleep: Callable[[float], None] = time.sleep,
        wall: Callable[[], float] = time.time,
    ) -> None:
        if not speed > 0:
            raise ValueError(f"speed must be positive, got {speed}")
        self._monotonic = monotonic
        self._wall_ns = wall_ns
        self._wall = wall
        self._sleep = sleep
        # the readings are the sources themselves: one call, not a method's call around it (a
        # simulated mission reads the clock some 50,000 times)
        self.monotonic: Callable[[], float] = monotonic  #: seconds that never go back
        self.wall_ns: Callable[[], int] = wall_ns  #: the time of day in ns
        #: the time of day in seconds (what `time.time()` gives on a real host)
        self.wall: Callable[[], float] = wall
        self.speed = float(speed)
        self._origin: float | None = None  # the monotonic reading at mission time 0

    def sleep(self, seconds: float) -> None:
        """Block this thread (supervisor threads only: the launcher's loops and fault injector)."""
        self._sleep(max(0.0, seconds))

    @property
    def started(self) -> bool:
        return self._origin is not None

    def start(self, mission_t: float = 0.0, lag_s: float = 0.0) -> None:
        """Mission time `mission_t` is now, the start having been decided `lag_s` monotonic seconds
        ago (a command that took that long to arrive)."""
        self._origin = self.monotonic() - mission_t / self.speed - lag_s

    def mission(self) -> float:
        """Mission seconds since the origin; 0 before `start`."""
        origin = self._origin
        if origin is None:
            return 0.0
        return (self._monotonic() - origin) * self.speed

    def span(self, mission_s: float) -> float:
        """Monotonic seconds that `mission_s` mission seconds take."""
        return mission_s / self.speed

    def at_speed(self, speed: float) -> Clock:
        """A clock on the same sources at another speed (not started)."""
        return Clock(self._monotonic, self._wall_ns, speed, self._sleep, self._wall)

    def from_now(self) -> Clock:
        """A clock on the same sources and speed whose mission time 0 is now."""
        clock = self.at_speed(self.speed)
        clock.start()
        return clock


def virtual_clock(loop: asyncio.AbstractEventLoop, speed: float = 1.0) -> Clock:
    """The clock of a simulated process: the loop's (virtual) time is both its monotonic clock and
    its time of day, so every process of one simulation reads the same clock."""

    def no_sleep(seconds: float) -> None:
        raise RuntimeError("a simulated process cannot block: await asyncio.sleep instead")

    return Clock(loop.time, lambda: round(loop.time() * 1e9), speed, no_sleep, loop.time)


def process_cpu_s() -> float:
    """This process's CPU seconds so far (user + system): what an agent reports it cost."""
    return time.process_time()


class Stopwatch:
    """Wall and CPU seconds this process spent since the stopwatch was made."""

    def __init__(self) -> None:
        self._wall = time.perf_counter()
        self._cpu = time.process_time()

    def wall_s(self) -> float:
        return time.perf_counter() - self._wall

    def cpu_s(self) -> float:
        return time.process_time() - self._cpu

"""Process plumbing for Zenoh programs: a Bus with its session, closed on every exit path; signal-aware
run; children that die with the launcher (`die_with_parent`).

`open_bus` opens the session, yields a started `Bus`, and on leaving — normally, by exception, by
task cancellation — closes the Bus and then the session. `run` executes a coroutine under
`asyncio.run` with SIGINT/SIGTERM turned into cancellation of the main task, so `finally` blocks
(and `open_bus`) run on signals too.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import os
import signal
import sys
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any, TypeVar

from uavsearch.transport.bus import Bus
from uavsearch.transport.session import SessionSpec, close_session, open_session

T = TypeVar("T")


@contextlib.asynccontextmanager
async def open_bus(spec: SessionSpec | None = None, **bus_kwargs: Any) -> AsyncIterator[Bus]:
    """`async with open_bus(spec, mission=..., me=..., profile=...) as bus:`."""
    session = open_session(spec)
    bus: Bus | None = None
    try:
        bus = Bus(session, **bus_kwargs)
        async with bus:
            yield bus
    finally:
        if bus is not None:
            bus.close()
        close_session(session)


def run(main: Callable[[], Awaitable[T]]) -> T:
    """`asyncio.run(main())` where SIGINT and SIGTERM cancel the main task instead of killing it."""

    async def wrapper() -> T:
        loop = asyncio.get_running_loop()
        task = asyncio.current_task()
        assert task is not None
        installed = []
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, task.cancel)
                installed.append(sig)
            except (NotImplementedError, RuntimeError, ValueError):  # not the main thread
                pass
        try:
            return await main()
        finally:
            for sig in installed:
                loop.remove_signal_handler(sig)

    return asyncio.run(wrapper())


PARENT_ENV = "UAVSEARCH_PARENT_PID"


def die_with_parent() -> None:
    """When started by the launcher, ask Linux to SIGTERM this process if the launcher dies
    (PR_SET_PDEATHSIG), so that even a SIGKILLed launcher leaves no agent behind."""
    parent = os.environ.get(PARENT_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except OSError:
        return
    if os.getppid() != int(parent):  # the launcher died before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)

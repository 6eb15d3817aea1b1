"""A bounded wait that keeps every cancellation: Python 3.11's `asyncio.wait_for` can lose one.

When a task waiting in 3.11's `wait_for` is cancelled just as what it waits for finishes, `wait_for`
returns the result and the cancellation is gone: the task goes on. A task cancelled to end it (the
search at `stop`, the members of an agent's task group at its exit) would then run on, and the
group that waits for it would wait forever. The task still counts the request (`Task.cancelling`),
which is how this wait tells.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable
from typing import TypeVar

T = TypeVar("T")


async def wait_for(aw: Awaitable[T], timeout: float | None) -> T:
    """`asyncio.wait_for(aw, timeout)` (the same steps on the loop), raising `CancelledError` when
    the calling task was cancelled meanwhile."""
    result = await asyncio.wait_for(aw, timeout)
    task = asyncio.current_task()
    if task is not None and task.cancelling():
        raise asyncio.CancelledError
    return result

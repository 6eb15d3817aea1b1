"""`Subscription.handle`: a plain call per message instead of a reading task.

On a simulated network that delivers on the loop, the handler must run the same calls in the same
order at the same turns of the loop as a task doing `async for msg in sub: handler(msg)`, or seeded
simulations would change. Over a network that hands samples over from a thread, it runs at once.
"""

from __future__ import annotations

import asyncio
from typing import Any

import pytest
from structlog.testing import capture_logs

from tests.helpers import async_wait_until
from uavsearch.transport import keys
from uavsearch.transport.bus import Bus, Subscription
from uavsearch.transport.memory import MemoryNetwork
from uavsearch.transport.vloop import run_virtual
from uavsearch.transport.wire_kinds import PoseBeacon

M = "m1"


def beacon(src: int, x: float) -> PoseBeacon:
    return PoseBeacon(src=src, position=(x, 0.0), heading=0.0)


class _Log:
    """What ran, in order, as (virtual time, what, ...)."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self.seen: list[Any] = []

    def take(self, msg: Any) -> None:
        self.seen.append((self.loop.time(), "msg", msg.src, msg.seq))
        if msg.seq % 3 == 0:  # work a message causes, as an agent's handling schedules some
            self.loop.call_soon(self.seen.append, (self.loop.time(), "after", msg.src, msg.seq))

    async def read(self, sub: Subscription) -> None:
        async for msg in sub:
            self.take(msg)

    async def ticker(self) -> None:
        for i in range(40):
            self.seen.append((self.loop.time(), "tick", i))
            await asyncio.sleep(0.01 if i % 2 else 0)


async def _schedule(reader: str) -> list[Any]:
    """Three senders, bursts and single puts, a ticker task and plain callbacks interleaved: the
    order in which everything ran."""
    loop = asyncio.get_running_loop()
    net = MemoryNetwork(loop=loop)
    log = _Log(loop)
    senders = [Bus(net.session(), mission=M, me=k) for k in (1, 2, 3)]
    rx = Bus(net.session(), mission=M, me=0)
    sub = rx.subscribe([keys.POSE])
    task = loop.create_task(log.read(sub)) if reader == "task" else None
    if reader == "handler":
        sub.handle(log.take)
    tick = loop.create_task(log.ticker())
    for step in range(12):
        for k, bus in enumerate(senders):
            for _ in range(1 + (step + k) % 3):  # bursts of 1 to 3 from one sender in one callback
                bus.send(keys.POSE, beacon(k + 1, float(step)))
            # a callback between two senders' deliveries that schedules one more: it runs after
            # both messages if they are taken in one drain, as by a woken task
            loop.call_soon(loop.call_soon, log.seen.append, (loop.time(), "between", step, k))
        await asyncio.sleep(0.005 * (step % 4))
    await tick
    await asyncio.sleep(0.1)
    if task is not None:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
    for bus in (*senders, rx):
        bus.close()
    return log.seen


def test_a_handler_keeps_the_schedule_of_a_reading_task() -> None:
    by_task = run_virtual(_schedule("task"))
    by_handler = run_virtual(_schedule("handler"))
    messages = [e for e in by_task if e[1] == "msg"]
    assert len(messages) == sum(1 + (s + k) % 3 for s in range(12) for k in range(3))
    # the scenario interleaves: messages are taken between other callbacks, not all at the end
    kinds = [e[1] for e in by_task]
    assert kinds.index("msg") < max(i for i, x in enumerate(kinds) if x in ("between", "tick"))
    assert by_handler == by_task


async def _thread_delivered() -> dict[str, Any]:
    net = MemoryNetwork()  # a delivery thread, as Zenoh's
    try:
        async with Bus(net.session(), mission=M, me=1) as tx, Bus(net.session(), mission=M, me=0) as rx:
            sub = rx.subscribe([keys.POSE])
            got: list[int] = []

            def take(msg: Any) -> None:
                if msg.seq == 2:
                    raise RuntimeError("a handler's bug")
                got.append(msg.seq)

            with capture_logs() as logs:
                sub.handle(take)
                for i in range(6):
                    tx.send(keys.POSE, beacon(1, float(i)))
                await async_wait_until(lambda: len(got) == 5, timeout=10)
                sub.stop_handling()
                tx.send(keys.POSE, beacon(1, 9.0))
                await async_wait_until(lambda: rx.counters()[keys.POSE]["delivered"] == 7, timeout=10)
            return {"got": got, "logs": logs, "queued": sub.qsize()}
    finally:
        net.stop()


def test_a_thread_delivered_handler_runs_at_once_survives_its_own_error_and_stops() -> None:
    out = asyncio.run(_thread_delivered())
    assert out["got"] == [0, 1, 3, 4, 5]  # in order; the raising message is skipped, not fatal
    assert any(e["event"] == "subscription_handler_failed" for e in out["logs"])
    assert out["queued"] == 1  # after stop_handling the message waits in the queue, unhandled


async def _second_reader() -> None:
    net = MemoryNetwork(loop=asyncio.get_running_loop())
    async with Bus(net.session(), mission=M, me=0) as rx:
        sub: Subscription = rx.subscribe([keys.POSE])
        sub.handle(lambda msg: None)
        with pytest.raises(RuntimeError, match="already has a reader"):
            sub.handle(lambda msg: None)


def test_a_subscription_has_one_handler() -> None:
    run_virtual(_second_reader())

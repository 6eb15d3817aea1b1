"""The virtual-time loop: sleeps and timeouts advance simulated time only, runs are repeatable, and a
loop with nothing scheduled stops instead of hanging."""

from __future__ import annotations

import asyncio
import time

import pytest

from uavsearch.transport.vloop import SimulationStalled, VirtualClockLoop, run_virtual


async def _tickers() -> list[tuple[float, str]]:
    loop = asyncio.get_running_loop()
    seen: list[tuple[float, str]] = []

    async def ticker(name: str, period: float, n: int) -> None:
        for _ in range(n):
            await asyncio.sleep(period)
            seen.append((round(loop.time(), 9), name))

    await asyncio.gather(ticker("a", 0.5, 8), ticker("b", 1.25, 3), ticker("c", 3600.0, 2))
    return seen


def test_sleeps_advance_virtual_time_not_wall_time() -> None:
    t0 = time.monotonic()
    seen = run_virtual(_tickers())
    assert time.monotonic() - t0 < 1.0  # two virtual hours
    assert seen[-1] == (7200.0, "c")
    assert [t for t, n in seen if n == "a"] == [0.5 * i for i in range(1, 9)]
    assert [t for t, n in seen if n == "b"] == [1.25, 2.5, 3.75]


def test_same_program_same_schedule() -> None:
    assert run_virtual(_tickers()) == run_virtual(_tickers())


def test_wait_for_times_out_in_virtual_time() -> None:
    async def main() -> float:
        loop = asyncio.get_running_loop()
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(asyncio.Event().wait(), 250.0)
        return loop.time()

    assert run_virtual(main(), start=10.0) == pytest.approx(260.0)


def test_threadsafe_callbacks_run_on_the_loop() -> None:
    async def main() -> list[str]:
        out: list[str] = []
        asyncio.get_running_loop().call_soon_threadsafe(out.append, "x")
        await asyncio.sleep(0)
        return out

    assert run_virtual(main()) == ["x"]


def test_nothing_scheduled_is_a_stall_not_a_hang() -> None:
    async def main() -> None:
        await asyncio.Event().wait()

    with pytest.raises(SimulationStalled, match="nothing scheduled"):
        run_virtual(main())


def test_time_cannot_go_back() -> None:
    loop = VirtualClockLoop()
    try:
        with pytest.raises(ValueError, match="cannot go back"):
            loop.advance(-1.0)
    finally:
        loop.close()

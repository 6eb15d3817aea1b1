"""The virtual-time loop: sleeps and timeouts advance simulated time only, runs are repeatable, and a
loop with nothing scheduled stops instead of hanging."""

from __future__ import annotations

import asyncio
import time

import pytest

from uavsearch.transport.vloop import SimulationStalled, VirtualClockLoop, in_process, run_virtual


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


# -- simulated processes -------------------------------------------------------------------------------
async def _two_processes(stop_at: float | None, cont_at: float | None, kill_at: float | None) -> list[str]:
    """Process "p" ticks every second, process "q" every 1.5 s; the root stops, continues or kills p."""
    loop = asyncio.get_running_loop()
    assert isinstance(loop, VirtualClockLoop)
    seen: list[str] = []

    async def ticker(name: str, period: float) -> None:
        while True:
            await asyncio.sleep(period)
            seen.append(f"{name}@{loop.time():g}")

    tasks = [in_process("p", ticker("p", 1.0)), in_process("q", ticker("q", 1.5))]
    for at, act in sorted((t, a) for t, a in ((stop_at, "stop"), (cont_at, "cont"), (kill_at, "kill")) if t):
        await asyncio.sleep(at - loop.time())
        {"stop": loop.stop_process, "cont": loop.continue_process, "kill": loop.kill_process}[act]("p")
        seen.append(f"{act}@{loop.time():g}")
    await asyncio.sleep(10.0 - loop.time())
    loop.reap_process("p", [tasks[0]])
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    return seen


def test_a_stopped_process_runs_nothing_until_it_continues_then_catches_up_in_order() -> None:
    seen = run_virtual(_two_processes(2.5, 6.2, None), processes=True)
    p = [s for s in seen if s.startswith("p@")]
    assert p[:2] == ["p@1", "p@2"]
    # nothing of p between the stop and the continue; its due tick runs late, then it goes on
    assert not [s for s in p if 2.5 < float(s[2:]) < 6.2]
    assert "p@6.2" in p and "p@7.2" in p and "p@9.2" in p
    q = [s for s in seen if s.startswith("q@")]
    assert q == [f"q@{1.5 * i:g}" for i in range(1, 7)]  # the other process is untouched


def test_a_killed_process_never_runs_again_and_is_reaped() -> None:
    seen = run_virtual(_two_processes(None, None, 3.5), processes=True)
    assert [s for s in seen if s.startswith("p@")] == ["p@1", "p@2", "p@3"]
    assert len([s for s in seen if s.startswith("q@")]) == 6


@pytest.mark.parametrize("frozen", [False, True], ids=["running", "frozen"])
def test_a_process_killed_as_its_timer_fires_is_still_reaped(frozen: bool) -> None:
    """The kill lands in the loop iteration in which a child task's sleep ended: the sleep's future is
    done, the task's wake-up comes one iteration later and is dropped (as every callback of a killed
    process). Reaping must still let the task take its cancellation, or the loop stalls for ever
    (swarm seed 446: a UAV killed at the very moment of one of its beacons). The same for a process
    frozen at that moment and killed while frozen (its held wake-up)."""

    async def main() -> str:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, VirtualClockLoop)

        async def agent() -> None:
            async with asyncio.TaskGroup() as g:
                g.create_task(asyncio.sleep(1.0))  # its timer is set before the killer's: it fires first
                await asyncio.sleep(100.0)

        root = in_process("p", agent())
        await asyncio.sleep(0.5)  # the agent set its timers: due at 1.0, they fire before ours
        if frozen:  # stopped in the iteration its sleep ended (the wake-up is held), killed later
            loop.call_at(1.0, loop.stop_process, "p")
            loop.call_at(1.5, loop.kill_process, "p")
        else:
            loop.call_at(1.0, loop.kill_process, "p")
        await asyncio.sleep(2.0)
        loop.reap_process("p", [root])
        await asyncio.wait_for(asyncio.gather(root, return_exceptions=True), 5.0)
        return "reaped"

    assert run_virtual(main(), processes=True) == "reaped"


def test_processes_are_off_unless_asked_for() -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, VirtualClockLoop)
        loop.stop_process("p")

    with pytest.raises(RuntimeError, match="processes=True"):
        run_virtual(main())


def test_timers_due_at_the_same_time_run_in_the_order_they_were_set() -> None:
    """asyncio's heap leaves equal-time timers in the order of its history, so that a timer set or
    cancelled anywhere could reorder two others; the virtual loop runs them first set, first run."""
    import random

    rng = random.Random(5)
    fired: list[tuple[float, int]] = []

    async def main() -> None:
        loop = asyncio.get_running_loop()
        handles = []
        for i in range(300):
            when = loop.time() + rng.choice((0.5, 1.0, 1.5))
            handles.append(loop.call_at(when, fired.append, (when, i)))
        for h in handles[::7]:
            h.cancel()  # gone from the order, the others keep theirs
        await asyncio.sleep(2.0)

    run_virtual(main())
    assert fired == sorted(fired)  # by due time, then by the order they were set
    assert len(fired) == 300 - len(range(0, 300, 7))

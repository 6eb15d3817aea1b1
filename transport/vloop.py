"""A virtual-time asyncio event loop: the real agent code on a simulated clock (FoundationDB's practice).

`VirtualClockLoop` is an ordinary `SelectorEventLoop` whose `time()` is a number it owns. When no
callback is ready, asyncio asks its selector to wait until the next timer; this loop does not wait,
it moves the clock forward to that timer instead (its `_run_once` is asyncio's, step for step, without
the selector: there is nothing to poll; its handles skip asyncio's debug-mode checks outside debug
mode, and its heap of timers compares tuples, not handles). So every `asyncio.sleep`, `wait_for`
timeout and `call_later` (the shim's delays included) advances simulated time and costs no wall time,
and a run is a pure function of its inputs: the same callbacks in the same order on every run.

There are no threads in a simulated run: `call_soon_threadsafe` is `call_soon` (no self-pipe write),
and a loop whose tasks all wait for something that nothing schedules stops with `SimulationStalled`
instead of hanging. `run_virtual(coro)` is `asyncio.run` on such a loop; `loop.time()` is the virtual
clock the hosts hand to their code (`uavsearch.transport.clock.virtual_clock(loop)`).
"""

from __future__ import annotations

import asyncio
import contextvars
import heapq
import itertools
import selectors
from asyncio import base_events
from collections import deque
from collections.abc import Callable, Coroutine, Hashable, Mapping
from typing import Any, TypeVar, TypeVarTuple, Unpack

T = TypeVar("T")
Ts = TypeVarTuple("Ts")

# the simulated process the running code belongs to (None: the loop's own, the network's)
PROCESS: contextvars.ContextVar[Hashable | None] = contextvars.ContextVar("uavsearch_process", default=None)


_NO_PROCESS = contextvars.Context()  # where the loop's own callbacks run


def in_process(name: Hashable, main: Coroutine[Any, Any, T]) -> asyncio.Task[T]:
    """Start `main` as the root task of the simulated process `name` (its tasks inherit the name)."""
    ctx = contextvars.copy_context()
    ctx.run(PROCESS.set, name)
    return asyncio.get_running_loop().create_task(main, name=str(name), context=ctx)


# asyncio's `base_events` constants of its `_run_once` (kept the same so the schedule is too)
_MIN_SCHEDULED = base_events._MIN_SCHEDULED_TIMER_HANDLES  # type: ignore[attr-defined]
_MIN_CANCELLED_FRACTION = base_events._MIN_CANCELLED_TIMER_HANDLES_FRACTION  # type: ignore[attr-defined]
_MAX_SELECT_TIMEOUT = base_events.MAXIMUM_SELECT_TIMEOUT  # type: ignore[attr-defined]


class SimulationStalled(RuntimeError):
    """Nothing is ready and no timer is pending: every task waits for an event nobody will set."""


class _ClockSelector(selectors.BaseSelector):
    """A selector that never waits: `select(timeout)` advances the loop's virtual clock by `timeout`."""

    def __init__(self) -> None:
        self.loop: VirtualClockLoop | None = None
        self._map: dict[Any, selectors.SelectorKey] = {}

    def register(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        key = selectors.SelectorKey(fileobj, _fd(fileobj), events, data)
        self._map[fileobj] = key
        return key

    def unregister(self, fileobj: Any) -> selectors.SelectorKey:
        return self._map.pop(fileobj)

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        loop = self.loop
        assert loop is not None
        if timeout is None:
            raise SimulationStalled(f"nothing scheduled at virtual time {loop.time():.6f} s")
        if timeout > 0:
            loop.advance(timeout)
        return []

    def get_map(self) -> Mapping[Any, selectors.SelectorKey]:
        return self._map

    def close(self) -> None:
        self._map.clear()


def _fd(fileobj: Any) -> int:
    return fileobj if isinstance(fileobj, int) else int(fileobj.fileno())


_new_object = object.__new__
_copy_context = contextvars.copy_context


def _bare_handle(
    handle: Any,
    callback: Callable[..., object],
    args: tuple[Any, ...],
    loop: VirtualClockLoop,
    context: contextvars.Context | None,
) -> Any:
    """asyncio's `Handle.__init__` outside debug mode: the same fields, without its debug checks;
    `handle` back (the loop's hot paths fill a bare `object.__new__` with it: one Python call per
    handle instead of the class's `__init__` and this)."""
    h: Any = handle
    h._context = _copy_context() if context is None else context
    h._loop = loop
    h._callback = callback
    h._args = args
    h._cancelled = False
    h._repr = None
    h._source_traceback = None
    return h


class _Timer(asyncio.TimerHandle):
    """A timer of the virtual loop, kept in its heap as `(due time, order it was set in, timer)`: two
    timers due at the same time run in the order they were set (asyncio's heap of timers leaves
    their order to the heap's history, so that a timer added or removed anywhere could reorder two
    others), and the heap compares tuples in C instead of calling a method per comparison."""

    __slots__ = ()

    def __init__(
        self,
        when: float,
        callback: Callable[..., object],
        args: tuple[Any, ...],
        loop: VirtualClockLoop,
        context: contextvars.Context | None,
    ) -> None:
        if loop._debug:  # type: ignore[attr-defined]
            super().__init__(when, callback, args, loop, context)
            return
        # asyncio's `TimerHandle.__init__` without its debug checks (a traceback only in debug mode)
        _bare_handle(self, callback, args, loop, context)
        self._when = when
        self._scheduled = False

    def cancel(self) -> None:
        """asyncio's (counted as cancelled while still in the heap), with one call instead of three."""
        if self._cancelled:
            return
        loop: Any = self._loop  # type: ignore[attr-defined]  # set by _bare_handle or asyncio
        if self._scheduled:
            loop._timer_cancelled_count += 1
        self._cancelled = True
        if loop._debug:
            self._repr = repr(self)  # type: ignore[assignment]
        self._callback = None  # type: ignore[assignment]
        self._args = None  # type: ignore[assignment]


class _Handle(asyncio.Handle):
    """A `call_soon` callback: asyncio's `Handle` without its debug checks outside debug mode."""

    __slots__ = ()

    def __init__(
        self,
        callback: Callable[..., object],
        args: tuple[Any, ...],
        loop: VirtualClockLoop,
        context: contextvars.Context | None,
    ) -> None:
        if loop._debug:  # type: ignore[attr-defined]
            super().__init__(callback, args, loop, context)
            return
        _bare_handle(self, callback, args, loop, context)


class VirtualClockLoop(asyncio.SelectorEventLoop):
    """An event loop on a virtual clock starting at `start` seconds (see the module docstring)."""

    def __init__(self, start: float = 0.0, processes: bool = False) -> None:
        selector = _ClockSelector()
        self._now = float(start)
        self._gating = processes  # only then are callbacks of processes wrapped (see the docstring)
        # a stopped process's callbacks, and a continued one's until it is through them
        self._held: dict[
            Hashable, deque[tuple[Callable[..., object], tuple[Any, ...], contextvars.Context]]
        ] = {}
        self._stopped: set[Hashable] = set()
        self._killed: set[Hashable] = set()
        # the task wake-ups a killed process missed (see `_keep_wakeup`)
        self._lost_wakeups: dict[
            Hashable, list[tuple[Callable[..., object], tuple[Any, ...], contextvars.Context]]
        ] = {}
        super().__init__(selector)
        selector.loop = self
        self._timer_seq = itertools.count()
        if not processes:  # no gating: no wrapper's call per callback
            self.call_soon = self._soon_plain  # type: ignore[method-assign,assignment]
            self.call_soon_threadsafe = self._soon_plain  # type: ignore[method-assign]

    def time(self) -> float:
        return self._now

    def advance(self, seconds: float) -> None:
        """Move the clock forward (the selector does this when the loop would otherwise wait)."""
        if seconds < 0:
            raise ValueError(f"time cannot go back ({seconds} s)")
        self._now += seconds

    def call_soon_threadsafe(  # type: ignore[override]
        self, callback: Callable[..., Any], *args: Any, context: Any = None
    ) -> asyncio.Handle:
        # a simulated run has one thread: no wake-up byte through the self-pipe is needed
        return self.call_soon(callback, *args, context=context)

    def _soon_plain(
        self, callback: Callable[..., object], *args: Any, context: contextvars.Context | None = None
    ) -> asyncio.Handle:
        """asyncio's `call_soon` (its own, checks and all, in debug mode), with a lean handle."""
        if self._closed:  # type: ignore[attr-defined]
            raise RuntimeError("Event loop is closed")
        if self._debug:  # type: ignore[attr-defined]
            return asyncio.SelectorEventLoop.call_soon(self, callback, *args, context=context)
        h = _bare_handle(_new_object(_Handle), callback, args, self, context)  # `_Handle(...)`
        self._ready.append(h)  # type: ignore[attr-defined]
        return h  # type: ignore[no-any-return]

    # -- simulated processes -----------------------------------------------------------------------
    def call_soon(
        self,
        callback: Callable[[Unpack[Ts]], object],
        *args: *Ts,
        context: contextvars.Context | None = None,
    ) -> asyncio.Handle:
        proc = self._owner(context)
        if proc is None:
            return self._soon_plain(callback, *args, context=context)
        return self._soon_plain(self._gated, proc, callback, args, context=context)

    def call_later(
        self,
        delay: float,
        callback: Callable[[Unpack[Ts]], object],
        *args: *Ts,
        context: contextvars.Context | None = None,
    ) -> asyncio.TimerHandle:
        if delay is None:
            raise TypeError("delay must not be None")
        timer = self.call_at(self._now + delay, callback, *args, context=context)
        if timer._source_traceback:  # type: ignore[attr-defined]
            del timer._source_traceback[-1]  # type: ignore[attr-defined]
        return timer

    def call_at(
        self,
        when: float,
        callback: Callable[[Unpack[Ts]], object],
        *args: *Ts,
        context: contextvars.Context | None = None,
    ) -> asyncio.TimerHandle:
        """As asyncio's, but timers due at the same time run in the order they were set (`_Timer`)."""
        if when is None:
            raise TypeError("when cannot be None")
        if self._closed:  # type: ignore[attr-defined]
            raise RuntimeError("Event loop is closed")
        proc = self._owner(context)
        if proc is not None:
            timer = _Timer(when, self._gated, (proc, callback, args), self, context)
        elif self._debug:  # type: ignore[attr-defined]
            timer = _Timer(when, callback, args, self, context)
        else:  # `_Timer(when, callback, args, self, context)`, with one Python call (every sleep sets one)
            timer = _bare_handle(_new_object(_Timer), callback, args, self, context)
            timer._when = when
        heapq.heappush(self._scheduled, (when, next(self._timer_seq), timer))  # type: ignore[attr-defined]
        timer._scheduled = True  # type: ignore[attr-defined]
        return timer

    def _run_once(self) -> None:
        """asyncio's `BaseEventLoop._run_once` step for step, on the heap of `(when, order, timer)`:
        drop cancelled timers, move the clock to the next timer when nothing is ready (no selector
        call: there is nothing to poll), make the timers now due ready, run what is ready."""
        scheduled: list[tuple[float, int, _Timer]] = self._scheduled  # type: ignore[has-type]
        n = len(scheduled)
        if n > _MIN_SCHEDULED and self._timer_cancelled_count / n > _MIN_CANCELLED_FRACTION:  # type: ignore[has-type]
            kept = []
            for entry in scheduled:
                if entry[2]._cancelled:  # type: ignore[attr-defined]
                    entry[2]._scheduled = False  # type: ignore[attr-defined]
                else:
                    kept.append(entry)
            heapq.heapify(kept)
            self._scheduled = scheduled = kept
            self._timer_cancelled_count = 0
        else:
            while scheduled and scheduled[0][2]._cancelled:  # type: ignore[attr-defined]
                self._timer_cancelled_count -= 1
                heapq.heappop(scheduled)[2]._scheduled = False  # type: ignore[attr-defined]
        ready: deque[asyncio.Handle] = self._ready  # type: ignore[attr-defined]
        if not ready and not self._stopping:  # type: ignore[attr-defined]
            if not scheduled:
                raise SimulationStalled(f"nothing scheduled at virtual time {self._now:.6f} s")
            timeout = min(max(0, scheduled[0][0] - self._now), _MAX_SELECT_TIMEOUT)
            if timeout > 0:
                self._now += timeout
        end_time = self._now + self._clock_resolution  # type: ignore[attr-defined]
        while scheduled and scheduled[0][0] < end_time:
            timer = heapq.heappop(scheduled)[2]
            timer._scheduled = False  # type: ignore[attr-defined]
            ready.append(timer)
        popleft = ready.popleft
        for _ in range(len(ready)):
            handle = popleft()
            if handle._cancelled:  # type: ignore[attr-defined]
                continue
            if self._debug:  # type: ignore[attr-defined]
                self._current_handle = handle
                try:
                    handle._run()  # type: ignore[attr-defined]
                finally:
                    self._current_handle = None  # type: ignore[assignment]
            else:
                handle._run()  # type: ignore[attr-defined]

    def _owner(self, context: contextvars.Context | None) -> Hashable | None:
        if not self._gating:
            return None
        return PROCESS.get() if context is None else context.get(PROCESS)

    def _gated(self, proc: Hashable, callback: Callable[..., object], args: tuple[Any, ...]) -> None:
        if proc in self._killed:
            self._keep_wakeup(proc, callback, args, contextvars.copy_context())
            return
        backlog = self._held.get(proc)
        if backlog is not None:  # stopped, or not yet through what it missed: keep the order
            backlog.append((callback, args, contextvars.copy_context()))
            return
        callback(*args)

    def stop_process(self, proc: Hashable) -> None:
        """SIGSTOP: hold every callback of `proc` from now on (see the module docstring)."""
        if not self._gating:
            raise RuntimeError("this loop was made without processes=True")
        self._stopped.add(proc)
        self._held.setdefault(proc, deque())

    def continue_process(self, proc: Hashable) -> None:
        """SIGCONT: what was held runs, one callback per loop iteration and in the order it was
        due, and anything of `proc` due meanwhile waits behind it."""
        self._stopped.discard(proc)
        if proc in self._held:
            super().call_soon(self._pump, proc, context=_NO_PROCESS)

    def _pump(self, proc: Hashable) -> None:
        if proc in self._stopped or proc in self._killed:
            return  # stopped again (the next SIGCONT pumps on) or killed
        backlog = self._held[proc]
        if backlog:
            callback, args, ctx = backlog.popleft()
            try:
                ctx.run(callback, *args)
            except (SystemExit, KeyboardInterrupt):
                raise
            except BaseException as exc:  # as the loop itself reports a failing callback
                self.call_exception_handler({"message": "held callback failed", "exception": exc})
        if backlog:
            super().call_soon(self._pump, proc, context=_NO_PROCESS)
        else:
            del self._held[proc]

    def process_stopped(self, proc: Hashable) -> bool:
        return proc in self._stopped

    def kill_process(self, proc: Hashable) -> None:
        """SIGKILL: no callback of `proc` runs again (its held ones are dropped)."""
        if not self._gating:
            raise RuntimeError("this loop was made without processes=True")
        self._killed.add(proc)
        self._stopped.discard(proc)
        for callback, args, ctx in self._held.pop(proc, ()):
            self._keep_wakeup(proc, callback, args, ctx)

    def _keep_wakeup(
        self, proc: Hashable, callback: Callable[..., object], args: tuple[Any, ...], ctx: contextvars.Context
    ) -> None:
        """A killed process's callback is dropped, but a task's wake-up is kept for `reap_process`:
        a task whose wake-up was lost can never take its cancellation, and the loop could not close."""
        if isinstance(getattr(callback, "__self__", None), asyncio.Task):
            self._lost_wakeups.setdefault(proc, []).append((callback, args, ctx))

    def reap_process(self, proc: Hashable, tasks: list[asyncio.Task[Any]]) -> None:
        """After the run: let a killed process's tasks be cancelled (their cleanup runs then, on a
        network that no longer carries them), so that the loop can close."""
        self._killed.discard(proc)
        for t in tasks:
            t.cancel()
        for callback, args, ctx in self._lost_wakeups.pop(proc, ()):
            task = getattr(callback, "__self__", None)
            if isinstance(task, asyncio.Task) and not task.done():  # it takes its cancellation now
                super().call_soon(callback, *args, context=ctx)


def run_virtual(main: Coroutine[Any, Any, T], *, start: float = 0.0, processes: bool = False) -> T:
    """Run `main` to completion on a fresh `VirtualClockLoop`, then close it."""
    with asyncio.Runner(loop_factory=lambda: VirtualClockLoop(start, processes)) as runner:
        return runner.run(main)

"""An in-memory stand-in for a Zenoh network: the subset of the session API the Bus uses, no sockets.

`MemoryNetwork().session()` returns objects with `declare_subscriber`, `declare_publisher`, `put`,
`liveliness()` (tokens and liveliness subscribers, with history), `zid`, `close`, `is_closed`.
Samples are delivered to callbacks on one network thread, as Zenoh delivers them on its own threads,
so the Bus's thread hand-off is exercised exactly as over Zenoh. Key expressions support `*` (one
chunk) and `**` (any number of chunks). Use it to run protocol tests on both backends (as anyio
runs one suite on several backends) and for quick in-process experiments.

Processes (the deterministic simulation, `processes=True`): a session belongs to the simulated
process that opened it (`uavsearch.transport.vloop.PROCESS`), and every delivery to one of its
callbacks runs in that process, so a stopped process receives nothing until it continues (its
network stack is stopped with it) and a killed one nothing ever. `cut` is what the peers do when a
stopped process outlives its session lease: its tokens vanish for them, everything sent to it is
lost, and it hears of every other token vanishing; `rejoin` reconnects it (its tokens come back for
the peers, and it hears of every token alive, as a Zenoh session that reconnects does). `sever`
closes every session of a killed process (its tokens vanish at once, as when its links drop).
"""

from __future__ import annotations

import asyncio
import contextvars
import itertools
import queue
import re
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from .vloop import PROCESS

_ids = itertools.count(1)


def selector_regex(sel: str) -> re.Pattern[str]:
    """A regex for a key expression with `*` / `**` chunks."""
    out = []
    for i, chunk in enumerate(sel.split("/")):
        sep = "/" if i else ""
        if chunk == "**":
            out.append(f"(?:{sep}[^/]+)*" if i else "(?:[^/]+(?:/[^/]+)*)?")
        elif chunk == "*":
            out.append(f"{sep}[^/]+")
        else:
            out.append(sep + re.escape(chunk))
    return re.compile("^" + "".join(out) + "$")


class SessionClosed(ConnectionError, RuntimeError):
    """A put or a declaration on a closed session. A ConnectionError, as the Bus's sends promise: a
    simulated process killed while one of its tasks was already due to send (its beacon) ends that
    task, as a real process's death ends it, instead of failing the agent with an error it never
    had (swarm campaigns logged `agent_failed` for such kills)."""


class _Payload:
    """A sample's payload (`to_bytes`, as Zenoh's); one is made per put, so a slotted class, not a
    frozen dataclass (whose `__init__` sets every field through `object.__setattr__`)."""

    __slots__ = ("data",)

    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class MemorySample:
    __slots__ = ("key_expr", "payload", "kind")

    def __init__(self, key_expr: str, payload: _Payload, kind: Any = zenoh.SampleKind.PUT) -> None:
        self.key_expr, self.payload, self.kind = key_expr, payload, kind


class MemoryNetwork:
    """One shared medium; every session of it sees every put (loss-free, ordered).

    Without `loop`, samples reach the callbacks on one network thread (as Zenoh's threads deliver
    them). With `loop` — the deterministic simulation — there is no thread: every delivery is a
    `loop.call_soon` callback, so the order of deliveries is part of the loop's one schedule."""

    def __init__(self, loop: asyncio.AbstractEventLoop | None = None, processes: bool = False) -> None:
        self._lock = threading.Lock()
        self._subs: dict[int, tuple[re.Pattern[str], Callable[[Any], Any], int]] = {}
        self._alive_subs: dict[int, tuple[re.Pattern[str], Callable[[Any], Any], int]] = {}
        self._tokens: dict[int, tuple[str, int]] = {}
        # matched subscribers per put, cleared when a subscriber comes or goes:
        # (key, alive, not_to) -> callbacks; in processes mode (key, alive) -> (callback, session id)
        self._routes: dict[tuple[str, bool, int | None], list[Callable[[Any], Any]]] = {}
        self._proc_routes: dict[tuple[str, bool], list[tuple[Callable[[Any], Any], int]]] = {}
        self._loop = loop
        self._processes = processes and loop is not None
        self._proc_of: dict[int, Any] = {}  # session id -> its simulated process (processes=True)
        self._sessions: dict[int, MemorySession] = {}
        self._contexts: dict[Any, contextvars.Context] = {}
        self._cut: set[Any] = set()  # processes whose sessions' lease expired
        self._q: queue.Queue[Any] = queue.Queue()
        self._thread: threading.Thread | None = None
        if loop is None:
            self._thread = threading.Thread(target=self._run, daemon=True, name="memory-network")
            self._thread.start()

    def session(self) -> MemorySession:
        s = MemorySession(self)
        if self._processes:
            self._proc_of[s.id] = PROCESS.get()
            self._sessions[s.id] = s
        return s

    def put(self, key: str, data: bytes) -> None:
        """A put from outside any session (tests inject crafted samples with it)."""
        self._put(key, data)

    def subscriber_count(self) -> int:
        with self._lock:
            return len(self._subs) + len(self._alive_subs)

    def drain(self, timeout: float | None = 5.0) -> None:
        """Block until every put so far has been handed to the callbacks (at most `timeout` s)."""
        if timeout is None:
            self._q.join()
            return
        deadline = time.monotonic() + timeout
        with self._q.all_tasks_done:
            while self._q.unfinished_tasks:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"memory network not drained within {timeout} s")
                self._q.all_tasks_done.wait(left)

    def stop(self) -> None:
        if self._thread is not None:
            self._q.put(None)
            self._thread.join(timeout=5)

    def _run(self) -> None:
        while True:
            item = self._q.get()
            try:
                if item is None:
                    return
                self._dispatch(item)
            finally:
                self._q.task_done()

    @staticmethod
    def _dispatch(item: tuple[list[Callable[[Any], Any]], MemorySample]) -> None:
        targets, sample = item
        for cb in targets:
            try:
                cb(sample)
            except Exception:  # a callback's error must not stop the medium
                pass

    def _enqueue(self, item: tuple[list[Callable[[Any], Any]], MemorySample]) -> None:
        if self._loop is None:
            self._q.put(item)
        else:
            self._loop.call_soon(self._dispatch, item)

    def _changed(self) -> None:
        """A subscriber came or went: forget the cached routes (caller holds the lock)."""
        self._routes.clear()
        self._proc_routes.clear()

    def _put(
        self,
        key: str,
        data: bytes,
        *,
        alive: bool = False,
        kind: Any = zenoh.SampleKind.PUT,
        not_to: int | None = None,
    ) -> None:
        """To every subscriber of `key` (but those of session `not_to`)."""
        if self._processes:
            self._put_to_processes(key, data, alive, kind, not_to=not_to)
            return
        with self._lock:
            targets = self._routes.get((key, alive, not_to))
            if targets is None:
                table = self._alive_subs if alive else self._subs
                targets = [cb for rx, cb, sid in table.values() if rx.match(key) and sid != not_to]
                self._routes[(key, alive, not_to)] = targets
        self._enqueue((targets, MemorySample(key, _Payload(bytes(data)), kind)))

    # -- simulated processes (processes=True; see the module docstring) ------------------------
    def _put_to_processes(
        self, key: str, data: bytes, alive: bool, kind: Any, only: Any = None, not_to: int | None = None
    ) -> None:
        """One delivery per target, in the target's process; none to a process that is cut off."""
        sample = MemorySample(key, _Payload(bytes(data)), kind)
        assert self._loop is not None
        targets = self._proc_routes.get((key, alive))
        if targets is None:  # the subscribers whose expression matches, in their declaration order
            table = self._alive_subs if alive else self._subs
            targets = [(cb, sid) for rx, cb, sid in table.values() if rx.match(key)]
            self._proc_routes[(key, alive)] = targets
        cut, proc_of = self._cut, self._proc_of
        for cb, sid in targets:
            proc = proc_of.get(sid)
            if proc in cut or (only is not None and proc != only) or sid == not_to:
                continue
            self._loop.call_soon(self._dispatch, ([cb], sample), context=self._context(proc))

    def _context(self, proc: Any) -> contextvars.Context:
        ctx = self._contexts.get(proc)
        if ctx is None:
            ctx = contextvars.copy_context()
            ctx.run(PROCESS.set, proc)
            self._contexts[proc] = ctx
        return ctx

    def _tokens_of(self, proc: Any, mine: bool) -> list[str]:
        return [k for k, sid in self._tokens.values() if (self._proc_of.get(sid) == proc) == mine]

    def cut(self, proc: Any) -> None:
        """`proc`'s session lease expired at its peers (see the module docstring)."""
        if proc in self._cut:
            return
        self._cut.add(proc)
        for k in self._tokens_of(proc, mine=True):  # its tokens vanish for everyone else
            self._put_to_processes(k, b"", True, zenoh.SampleKind.DELETE)
        for k in self._tokens_of(proc, mine=False):  # and it sees every other token vanish
            self._deliver_alive(proc, k, zenoh.SampleKind.DELETE)

    def rejoin(self, proc: Any) -> None:
        """`proc`'s sessions reconnect: its tokens are back for the others, it hears theirs."""
        if proc not in self._cut:
            return
        self._cut.discard(proc)
        for k in self._tokens_of(proc, mine=True):
            self._put_to_processes(k, b"", True, zenoh.SampleKind.PUT)
        for k in self._tokens_of(proc, mine=False):
            self._deliver_alive(proc, k, zenoh.SampleKind.PUT)

    def _deliver_alive(self, proc: Any, key: str, kind: Any) -> None:
        assert self._loop is not None
        sample = MemorySample(key, _Payload(b""), kind)
        for rx, cb, sid in list(self._alive_subs.values()):
            if self._proc_of.get(sid) == proc and rx.match(key):
                self._loop.call_soon(self._dispatch, ([cb], sample), context=self._context(proc))

    def sever(self, proc: Any) -> None:
        """`proc` was killed: every session it opened closes (its tokens vanish at once)."""
        self._cut.discard(proc)
        for sid, s in list(self._sessions.items()):
            if self._proc_of.get(sid) == proc:
                s.close()
                del self._sessions[sid]


class _Handle:
    def __init__(self, undeclare: Callable[[], None]) -> None:
        self._undeclare = undeclare

    def undeclare(self) -> None:
        self._undeclare()


class _Publisher:
    def __init__(self, session: MemorySession, key: str, remote_only: bool = False) -> None:
        self._session, self.key_expr = session, key
        self._remote_only = remote_only

    def put(self, data: bytes) -> None:
        self._session._send(self.key_expr, data, self._remote_only)

    def undeclare(self) -> None:
        pass


class MemoryLiveliness:
    def __init__(self, session: MemorySession) -> None:
        self._s = session

    def declare_token(self, key: str) -> _Handle:
        net, sid = self._s.net, self._s.id
        tid = next(_ids)
        with net._lock:
            net._tokens[tid] = (key, sid)
        net._put(key, b"", alive=True)

        def undeclare() -> None:
            with net._lock:
                gone = net._tokens.pop(tid, None)
            if gone is not None:
                net._put(key, b"", alive=True, kind=zenoh.SampleKind.DELETE)

        self._s._on_close.append(undeclare)
        return _Handle(undeclare)

    def declare_subscriber(self, sel: str, cb: Callable[[Any], Any], history: bool = False) -> _Handle:
        net = self._s.net
        rx = selector_regex(sel)
        hid = next(_ids)
        with net._lock:
            net._alive_subs[hid] = (rx, cb, self._s.id)
            net._changed()
            present = [k for k, _ in net._tokens.values() if rx.match(k)] if history else []
        for k in present:
            net._enqueue(([cb], MemorySample(k, _Payload(b""))))

        def undeclare() -> None:
            with net._lock:
                net._alive_subs.pop(hid, None)
                net._changed()

        self._s._on_close.append(undeclare)
        return _Handle(undeclare)


class MemorySession:
    """The part of `zenoh.Session` that the transport uses."""

    def __init__(self, net: MemoryNetwork) -> None:
        self.net = net
        self.id = next(_ids)
        self._closed = False
        self._on_close: list[Callable[[], None]] = []

    @property
    def delivers_on_loop(self) -> asyncio.AbstractEventLoop | None:
        """The loop this network hands samples to its callbacks on (loop-scheduled mode), or None
        (a delivery thread, as Zenoh's)."""
        return self.net._loop

    def zid(self) -> str:
        return f"memory-{self.id}"

    def declare_subscriber(self, sel: str, cb: Callable[[Any], Any], **_kw: Any) -> _Handle:
        self._check()
        hid = next(_ids)
        with self.net._lock:
            self.net._subs[hid] = (selector_regex(sel), cb, self.id)
            self.net._changed()

        def undeclare() -> None:
            with self.net._lock:
                self.net._subs.pop(hid, None)
                self.net._changed()

        self._on_close.append(undeclare)
        return _Handle(undeclare)

    def declare_publisher(self, key: str, allowed_destination: Any = None, **_kw: Any) -> _Publisher:
        self._check()
        return _Publisher(self, key, remote_only=allowed_destination == zenoh.Locality.REMOTE)

    def put(self, key: str, data: bytes, allowed_destination: Any = None, **_kw: Any) -> None:
        """As Zenoh's: to every matching subscriber, those of this session too unless
        `allowed_destination` is `Locality.REMOTE`."""
        self._send(key, data, allowed_destination == zenoh.Locality.REMOTE)

    def _send(self, key: str, data: bytes, remote_only: bool) -> None:
        self._check()
        net = self.net
        if net._processes and net._proc_of.get(self.id) in net._cut:
            return  # its lease expired: nothing it sends reaches anyone until it reconnects
        net._put(key, data, not_to=self.id if remote_only else None)

    def liveliness(self) -> MemoryLiveliness:
        return MemoryLiveliness(self)

    def is_closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for undeclare in reversed(self._on_close):
            undeclare()

    def _check(self) -> None:
        if self._closed:
            raise SessionClosed("session closed")

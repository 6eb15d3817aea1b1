"""An in-memory stand-in for a Zenoh network: the subset of the session API the Bus uses, no sockets.

`MemoryNetwork().session()` returns objects with `declare_subscriber`, `declare_publisher`, `put`,
`liveliness()` (tokens and liveliness subscribers, with history), `zid`, `close`, `is_closed`.
Samples are delivered to callbacks on one network thread, as Zenoh delivers them on its own threads,
so the Bus's thread hand-off is exercised exactly as over Zenoh. Key expressions support `*` (one
chunk) and `**` (any number of chunks). Use it to run protocol tests on both backends (as anyio
runs one suite on several backends) and for quick in-process experiments.
"""

from __future__ import annotations

import asyncio
import itertools
import queue
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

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


@dataclass(frozen=True)
class _Payload:
    data: bytes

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

    def __init__(self, loop: asyncio.AbstractEventLoop | None = None) -> None:
        self._lock = threading.Lock()
        self._subs: dict[int, tuple[re.Pattern[str], Callable[[Any], Any], int]] = {}
        self._alive_subs: dict[int, tuple[re.Pattern[str], Callable[[Any], Any], int]] = {}
        self._tokens: dict[int, tuple[str, int]] = {}
        self._routes: dict[tuple[str, bool], list[Callable[[Any], Any]]] = {}
        self._loop = loop
        self._q: queue.Queue[Any] = queue.Queue()
        self._thread: threading.Thread | None = None
        if loop is None:
            self._thread = threading.Thread(target=self._run, daemon=True, name="memory-network")
            self._thread.start()

    def session(self) -> MemorySession:
        return MemorySession(self)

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

    def _put(self, key: str, data: bytes, *, alive: bool = False, kind: Any = zenoh.SampleKind.PUT) -> None:
        with self._lock:
            targets = self._routes.get((key, alive))
            if targets is None:
                table = self._alive_subs if alive else self._subs
                targets = [cb for rx, cb, _ in table.values() if rx.match(key)]
                self._routes[(key, alive)] = targets
        self._enqueue((targets, MemorySample(key, _Payload(bytes(data)), kind)))


class _Handle:
    def __init__(self, undeclare: Callable[[], None]) -> None:
        self._undeclare = undeclare

    def undeclare(self) -> None:
        self._undeclare()


class _Publisher:
    def __init__(self, session: MemorySession, key: str) -> None:
        self._session, self.key_expr = session, key

    def put(self, data: bytes) -> None:
        self._session.put(self.key_expr, data)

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

    def declare_publisher(self, key: str, **_kw: Any) -> _Publisher:
        self._check()
        return _Publisher(self, key)

    def put(self, key: str, data: bytes, **_kw: Any) -> None:
        self._check()
        self.net._put(key, data)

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
            raise RuntimeError("session closed")

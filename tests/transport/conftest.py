"""An in-memory stand-in for Zenoh (trio-style fake network) so the Bus's bridge logic is tested without I/O.

Samples are delivered to subscriber callbacks on a separate thread, as Zenoh does.
"""

from __future__ import annotations

import queue
import re
import threading
from dataclasses import dataclass

import pytest


def _selector_regex(sel: str) -> re.Pattern[str]:
    parts = []
    for chunk in sel.split("/"):
        parts.append({"*": "[^/]+", "**": ".*"}.get(chunk, re.escape(chunk)))
    return re.compile("^" + "/".join(parts) + "$")


@dataclass
class _Payload:
    data: bytes

    def to_bytes(self) -> bytes:
        return self.data


@dataclass
class FakeSample:
    key_expr: str
    payload: _Payload


class FakeNet:
    def __init__(self) -> None:
        self.subs: list[tuple[re.Pattern[str], object]] = []
        self.lock = threading.Lock()
        self.q: queue.Queue = queue.Queue()
        self.thread = threading.Thread(target=self._run, daemon=True, name="fake-zenoh")
        self.thread.start()
        self.hold = threading.Event()  # set: the fake network stops delivering
        self.idle = threading.Event()

    def _run(self) -> None:
        while True:
            item = self.q.get()
            if item is None:
                return
            key, data = item
            with self.lock:
                targets = [cb for rx, cb in self.subs if rx.match(key)]
            for cb in targets:
                cb(FakeSample(key, _Payload(data)))
            self.q.task_done()

    def put(self, key: str, data: bytes) -> None:
        self.q.put((key, data))

    def drain(self) -> None:
        """Block until every put so far has been handed to the callbacks."""
        self.q.join()

    def session(self) -> FakeSession:
        return FakeSession(self)

    def stop(self) -> None:
        self.q.put(None)
        self.thread.join(timeout=5)


class FakeSub:
    def __init__(self, net: FakeNet, entry: tuple) -> None:
        self.net, self.entry = net, entry

    def undeclare(self) -> None:
        with self.net.lock:
            if self.entry in self.net.subs:
                self.net.subs.remove(self.entry)


class FakePub:
    def __init__(self, net: FakeNet, key: str) -> None:
        self.net, self.key = net, key

    def put(self, data: bytes) -> None:
        self.net.put(self.key, bytes(data))

    def undeclare(self) -> None:
        pass


class FakeSession:
    def __init__(self, net: FakeNet) -> None:
        self.net = net

    def declare_subscriber(self, sel: str, cb) -> FakeSub:
        entry = (_selector_regex(sel), cb)
        with self.net.lock:
            self.net.subs.append(entry)
        return FakeSub(self.net, entry)

    def declare_publisher(self, key: str, **_kw) -> FakePub:
        return FakePub(self.net, key)

    def put(self, key: str, data: bytes) -> None:
        self.net.put(key, bytes(data))


@pytest.fixture
def fake_net():
    net = FakeNet()
    yield net
    net.stop()

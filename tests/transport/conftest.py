"""Fixtures: the in-memory network (`uavsearch.transport.memory`) and a backend switch memory|zenoh."""

from __future__ import annotations

import pytest

from uavsearch.transport.memory import MemoryNetwork


@pytest.fixture
def fake_net():
    net = MemoryNetwork()
    yield net
    net.stop()


class ZenohBackend:
    """Real Zenoh peers on loopback: the first session listens, every other one connects to it."""

    def __init__(self) -> None:
        from uavsearch.transport.session import free_port

        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.sessions: list = []

    def session(self):
        from uavsearch.transport.session import SessionSpec, open_session

        if not self.sessions:
            spec = SessionSpec(listen=(self.endpoint,))
        else:
            spec = SessionSpec(connect=(self.endpoint,))
        s = open_session(spec)
        self.sessions.append(s)
        return s

    def stop(self) -> None:
        from uavsearch.transport.session import close_session

        for s in reversed(self.sessions):
            close_session(s)


class MemoryBackend:
    def __init__(self) -> None:
        self.net = MemoryNetwork()

    def session(self):
        return self.net.session()

    def stop(self) -> None:
        self.net.stop()


@pytest.fixture(params=["memory", "zenoh"])
def backend(request):
    b = MemoryBackend() if request.param == "memory" else ZenohBackend()
    yield b
    b.stop()

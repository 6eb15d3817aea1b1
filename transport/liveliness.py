"""A node's liveliness on the mission network: its own token `uavsearch/<mission>/alive/<me>`
(declared, re-declared after a freeze past the session lease) and the watch of everyone's.

Zenoh calls the watch's callback on its own thread: it only parses the key and hands the change to
the loop (`call_soon_threadsafe`); the queue is filled on the loop, and a full one counts instead
of blocking Zenoh.
"""

from __future__ import annotations

import asyncio
from collections import Counter
from collections.abc import Callable
from typing import Any

import zenoh

from uavsearch.transport import keys


class Liveliness:
    def __init__(self, session: zenoh.Session, mission: str, me: int) -> None:
        self.session = session
        self.mission = mission
        self.me = me
        self._token: Any = None

    def declare(self) -> None:
        """Declare this node's token (once: a second call changes nothing)."""
        if self._token is None:
            self._token = self.session.liveliness().declare_token(keys.alive_key(self.mission, self.me))

    def redeclare(self) -> None:
        """Declare the token again (after this process was frozen past its session lease, the peers
        may have seen it vanish)."""
        self.undeclare()
        self.declare()

    def undeclare(self) -> None:
        if self._token is not None:
            try:
                self._token.undeclare()
            except Exception:  # an already closed token must not stop what comes next
                pass
            self._token = None

    def watch(
        self,
        loop: asyncio.AbstractEventLoop,
        on_gone: Callable[[int], None],
        overflow: Counter[str],
        maxsize: int,
    ) -> tuple[asyncio.Queue[tuple[int, bool]], Any]:
        """A queue of (uav, alive) changes, starting with the tokens already present, and the Zenoh
        subscriber that fills it; `on_gone(uav)` runs on the loop when a token vanishes, before the
        change is queued; a full queue counts `overflow["alive"]`."""
        q: asyncio.Queue[tuple[int, bool]] = asyncio.Queue(maxsize)

        def offer(item: tuple[int, bool]) -> None:
            if not item[1]:
                on_gone(item[0])
            try:
                q.put_nowait(item)
            except asyncio.QueueFull:
                overflow["alive"] += 1

        def on_sample(sample: zenoh.Sample) -> None:  # Zenoh thread
            parsed = keys.parse_alive_key(str(sample.key_expr))
            if parsed is None or parsed[0] != self.mission:
                return
            item = (parsed[1], sample.kind == zenoh.SampleKind.PUT)
            try:
                loop.call_soon_threadsafe(offer, item)
            except RuntimeError:  # loop closed during shutdown
                pass

        zsub = self.session.liveliness().declare_subscriber(
            keys.alive_selector(self.mission), on_sample, history=True
        )
        return q, zsub

"""The monitor's intake: telemetry and liveliness as they arrive, put into its ledger in causal order.

Every telemetry event is appended to `telemetry.jsonl` as it arrives (its body as received), decoded
into its model (`uavsearch.agents.telemetry.decode`: a malformed one is counted and logged, never
raised), then queued per source and applied by the causal pump: a region adoption carries the
hand-off it completes (the owner and the request's nonce) and waits for the owner's matching yield,
so that a reordering of telemetry between two agents cannot fake a double ownership (a yield always
precedes its grant). It waits as long as the yield can still come: until the owner's own telemetry
has gone past the adoption's mission time (by `causal_margin_s`) without it, or the owner reported
its final state, or was lost. No wall-clock guess decides it, so a monitor that falls minutes behind
a big team still judges right; only an owner whose telemetry stops altogether is given up on, after
`causal_timeout_s` seconds of the host's clock (counted in `causal_timeouts`).

Only `telemetry` and `liveliness` are async (they read the Bus); `push` and `pump` are plain calls,
which is how the replay (`uavsearch.agents.monitor.replay`) feeds a log through the same intake.
"""

from __future__ import annotations

import asyncio
import math
from collections import deque
from dataclasses import dataclass
from typing import Any, TextIO

from uavsearch.cli.output import dumps
from uavsearch.transport.wire_kinds import Telemetry

from .. import telemetry as tm
from ..config import Host
from .base import MonitorConfig, log
from .ledger import Ledger


@dataclass
class _Queued:
    """An event waiting in its source's queue: the name it came under, when it arrived (host clock)."""

    name: str
    event: tm.TelemetryEvent
    since: float
    waited: bool = False  # counted once in `causal_waits`


class Intake:
    """Owns the ledger and feeds it: telemetry from the Bus in causal order, liveliness changes."""

    def __init__(self, cfg: MonitorConfig, host: Host, ledger: Ledger) -> None:
        self.cfg = cfg
        self.clock = host.clock.monotonic
        self.wall = host.clock.wall
        self.ledger = ledger
        self.queues: dict[int, deque[_Queued]] = {k: deque() for k in range(ledger.k)}
        self._queued = 0  # events in all the queues
        self.telemetry_file: TextIO | None = None
        self.recorder: Any = None  # a `MissionRecorder`, told every event after the ledger

    def push(self, src: int, event: str, data: dict[str, Any]) -> None:
        """One received telemetry body of UAV `src`: journaled, decoded, queued and pumped."""
        if self.telemetry_file is not None:
            line = {"wall": round(self.wall(), 4), "src": src, "event": event, "data": data}
            self.telemetry_file.write(dumps(line, indent=None) + "\n")
        if not 0 <= src < self.ledger.k:
            return
        q = self.queues[src]
        if event == tm.EV_BATCH:  # each of its events as if it had come alone, in order
            since = self.clock()
            batch = tm.decode_batch(data, self.ledger.bad_telemetry, src)
            q.extend(_Queued(name, ev, since) for name, ev in batch)
            self._queued += len(batch)
            if not batch:
                return
        else:
            decoded = tm.decode(event, data, self.ledger.bad_telemetry, src)
            if decoded is None:
                return
            q.append(_Queued(event, decoded, self.clock()))
            self._queued += 1
        if self._queued == len(q):
            # nothing of another UAV waits (each queue left is held up by its head's cause): only this
            # queue can move, and once it stops no other can, so `pump` would do just this
            self._move(src, q)
        else:
            self.pump()

    def _blocked(self, src: int, ev: tm.TelemetryEvent, since: float) -> bool:
        if not isinstance(ev, tm.Region) or ev.cause.type != "adopt":
            return False
        peer, nonce = ev.cause.peer, ev.cause.nonce
        if (peer, src, nonce) in self.ledger.yields_seen:
            return False
        if not self._may_still_yield(peer, ev.t):
            return False
        if self.clock() - since > self.cfg.causal_timeout_s:
            self.ledger.causal_timeouts += 1
            return False
        return True

    def _may_still_yield(self, peer: int | None, t_adopt: float) -> bool:
        """Whether the yield an adoption (at mission time `t_adopt`) depends on can still arrive: its
        owner is one of the team, has not been lost or crashed, and its telemetry (which arrives in
        the order it was sent) has not yet passed the adoption's time by `causal_margin_s`, nor
        reached its final report. The yield comes before the grant, so once the owner's stream is
        past that point without it, there was none."""
        led = self.ledger
        if peer is None or not 0 <= peer < led.k:
            return False
        if peer in led.finals or peer in led.lost or peer in led.crashed:
            return False
        return led.applied_t.get(peer, -math.inf) <= t_adopt + self.cfg.causal_margin_s

    def pump(self) -> None:
        """Apply every queued event whose cause has been applied (or has waited long enough)."""
        progress = True
        while progress:
            progress = False
            for src, q in self.queues.items():
                if self._move(src, q):
                    progress = True

    def _move(self, src: int, q: deque[_Queued]) -> bool:
        """Apply `src`'s queued events up to the first one still held up by its cause; whether any was."""
        moved = False
        while q:
            head = q[0]
            if self._blocked(src, head.event, head.since):
                if not head.waited:
                    head.waited = True
                    self.ledger.causal_waits += 1
                break
            q.popleft()
            self._queued -= 1
            self._apply_safely(src, head)
            moved = True
        return moved

    def _apply_safely(self, src: int, queued: _Queued) -> None:
        """`Ledger.apply`, but an event the ledger cannot take (a region bitmap of another grid, a
        message body that is not one) is counted and logged, never raised: one bad event must not
        stop the instrument."""
        try:
            self.ledger.apply(src, queued.event, self.clock())
        except Exception as exc:  # telemetry is decoded data of any shape
            self.ledger.bad_telemetry[queued.name] += 1
            log.warning(
                "bad_telemetry",
                src=src,
                telemetry_event=queued.name,
                error=f"{type(exc).__name__}: {exc}"[:200],
            )
        if self.recorder is not None:
            try:
                self.recorder.event(src, queued.event)
            except Exception as exc:  # the view must never stop the instrument: it stops instead
                log.warning("recording_stopped", error=f"{type(exc).__name__}: {exc}"[:200])
                self.close_recorder()

    def close_recorder(self) -> None:
        if self.recorder is not None:
            try:
                self.recorder.close()
            except Exception as exc:
                log.warning("recording_not_closed", error=f"{type(exc).__name__}: {exc}"[:200])
            self.recorder = None

    def take(self, msg: Any) -> None:
        """A telemetry body of the Bus subscription, pushed (its handler: `Subscription.handle`)."""
        body = msg.body
        if isinstance(body, Telemetry):
            self.push(msg.src, body.event, dict(body.data))

    async def liveliness(self, q: asyncio.Queue[tuple[int, bool]]) -> None:
        """Liveliness tokens appearing and vanishing, into the ledger."""
        while True:
            uav, alive = await q.get()
            self.ledger.on_alive(uav, alive, self.clock())

    def check_down(self) -> None:
        self.ledger.check_down(self.clock())

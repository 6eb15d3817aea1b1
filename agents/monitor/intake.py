"""The monitor's intake: telemetry and liveliness as they arrive, put into the ledger in causal order.

Every telemetry event is appended to `telemetry.jsonl` as it arrives, then queued per source and
applied by the causal pump: a region adoption carries the hand-off it completes (the owner and the
request's nonce) and waits for the owner's matching yield, so that a reordering of telemetry between
two agents cannot fake a double ownership (a yield always precedes its grant). It waits as long as
the yield can still come: until the owner's own telemetry has gone past the adoption's mission time
(by `causal_margin_s`) without it, or the owner reported its final state, or was lost. No wall-clock
guess decides it, so a monitor that falls minutes behind a big team still judges right; only an
owner whose telemetry stops altogether is given up on, after `causal_timeout_s` wall seconds
(counted in `causal_timeouts`). A malformed event is
counted and logged, never raised.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from typing import Any, TextIO

from uavsearch.cli.output import dumps
from uavsearch.transport.wire_kinds import Telemetry

from .. import telemetry as tm
from ..config import REAL_HOST, Host
from .base import MonitorConfig, log
from .ledger import Ledger


class Intake(Ledger):
    def __init__(self, cfg: MonitorConfig, host: Host = REAL_HOST) -> None:
        super().__init__(cfg, host)
        self.queues: dict[int, deque[tuple[str, dict[str, Any], float]]] = {k: deque() for k in range(self.k)}
        self.telemetry_file: TextIO | None = None

    def push(self, src: int, event: str, data: dict[str, Any]) -> None:
        if self.telemetry_file is not None:
            line = {"wall": round(time.time(), 4), "src": src, "event": event, "data": data}
            self.telemetry_file.write(dumps(line, indent=None) + "\n")
        if not 0 <= src < self.k:
            return
        self.queues[src].append((event, data, self.clock()))
        self.pump()

    def _blocked(self, src: int, event: str, data: dict[str, Any], since: float) -> bool:
        if event != tm.EV_REGION:
            return False
        cause = data.get("cause") or {}
        if not isinstance(cause, dict) or cause.get("type") != "adopt":
            return False
        if (cause.get("peer"), src, cause.get("nonce")) in self.yields_seen:
            return False
        if not self._may_still_yield(cause.get("peer"), float(data.get("t", 0.0))):
            return False
        if self.clock() - since > self.cfg.causal_timeout_s:
            self.causal_timeouts += 1
            return False
        return True

    def _may_still_yield(self, peer: Any, t_adopt: float) -> bool:
        """Whether the yield an adoption (at mission time `t_adopt`) depends on can still arrive: its
        owner is one of the team, has not been lost or crashed, and its telemetry (which arrives in
        the order it was sent) has not yet passed the adoption's time by `causal_margin_s`, nor
        reached its final report. The yield comes before the grant, so once the owner's stream is
        past that point without it, there was none."""
        if not isinstance(peer, int) or not 0 <= peer < self.k:
            return False
        if peer in self.finals or peer in self.lost or peer in self.crashed:
            return False
        return self.applied_t.get(peer, -math.inf) <= t_adopt + self.cfg.causal_margin_s

    def pump(self) -> None:
        """Apply every queued event whose cause has been applied (or has waited long enough)."""
        progress = True
        while progress:
            progress = False
            for src, q in self.queues.items():
                while q:
                    event, data, since = q[0]
                    if self._blocked(src, event, data, since):
                        if not data.get("_waited"):
                            data["_waited"] = True
                            self.causal_waits += 1
                        break
                    q.popleft()
                    self.apply_safely(src, event, data)
                    progress = True

    def apply_safely(self, src: int, event: str, data: dict[str, Any]) -> None:
        """`apply`, but a malformed telemetry event is counted and logged, never raised: one bad
        event must not stop the instrument."""
        try:
            self.apply(src, event, data)
        except Exception as exc:  # telemetry is decoded data of any shape
            self.bad_telemetry[event] += 1
            log.warning(
                "bad_telemetry",
                src=src,
                telemetry_event=event,
                error=f"{type(exc).__name__}: {exc}"[:200],
            )

    async def _telemetry(self, sub: Any) -> None:
        async for msg in sub:
            body = msg.body
            if isinstance(body, Telemetry):
                self.push(msg.src, body.event, dict(body.data))

    async def _liveliness(self, q: asyncio.Queue[tuple[int, bool]]) -> None:
        while True:
            uav, alive = await q.get()
            if not 0 <= uav < self.k:
                continue
            if alive:
                self.alive.add(uav)
                self.ever_alive.add(uav)
                self.down.pop(uav, None)  # back (woken from a freeze, or a new incarnation)
            else:
                self.alive.discard(uav)
                if uav in self.ready and uav not in self.finals and uav not in self.lost:
                    if uav in self.started and self.cfg.rejoin_s > 0:
                        self.down.setdefault(uav, self.clock())  # lost unless it comes back in time
                    else:
                        self.lost.append(uav)

    def check_down(self) -> None:
        """Agents gone longer than `rejoin_s` without a new incarnation are lost. (A process that
        comes back with the same pid, e.g. woken from SIGSTOP after its session lease expired, does
        not yet find out what changed while it slept: it is lost too.)"""
        for uav, since in list(self.down.items()):
            if uav in self.rejoining:
                continue
            if self.clock() - since > self.cfg.rejoin_s and uav not in self.lost:
                del self.down[uav]
                self.lost.append(uav)

"""An agent's telemetry on its way to the monitor (`Agent.tele`): stamped, noted in the agent's own
summary, and sent; a search cycle's sense, move and arrive events go as one `batch`.

A batch holds at most `AgentConfig.telemetry_batch` events. It goes when it is full, when the
detection phase ends (`flush`, from the search loop), and before any other event, so the monitor
gets every UAV's events in the order they happened, and a cycle (fly, arrive, sense) is one message
instead of a dozen: the telemetry plane carried three of every four messages of a simulated mission.
What a batch costs is lateness: the monitor hears of an event at most one cycle after it happened
(its mission time `t` is the event's own, and the monitor's figures are taken in mission-time order).
A UAV killed mid-cycle takes its unsent batch with it; its journal and its summary keep it.
"""

from __future__ import annotations

from typing import Any, Protocol

import structlog

from uavsearch.transport.bus import Bus
from uavsearch.transport.clock import Clock
from uavsearch.transport.wire_kinds import Telemetry

from . import telemetry as tm

log = structlog.get_logger("uavsearch.agent")


class _Summary(Protocol):
    def note(self, event: str, data: dict[str, Any]) -> None: ...


class Sender(Protocol):
    """What the outbox reads of its agent: its Bus (None before it has one), summary and clock."""

    bus: Bus | None
    summary: Any
    clock: Clock


class Outbox:
    """The telemetry of one agent (see the module docstring); `batch` events per message at most
    (1: every event alone)."""

    def __init__(self, agent: Sender, batch: int) -> None:
        if type(batch) is not int or batch < 1:
            raise ValueError(f"telemetry_batch must be an integer >= 1, got {batch!r}")
        self.agent = agent
        self.cap = batch
        self.pending: list[list[Any]] = []  # batched events not yet sent

    def stamp(self) -> float:
        """Mission time as telemetry stamps it (s, 4 decimals)."""
        return round(self.agent.clock.mission(), 4)

    def put(self, event: str, data: dict[str, Any]) -> None:
        """One event: stamped with `t` unless it has one, noted, then batched or sent."""
        data.setdefault("t", self.stamp())
        agent = self.agent
        if agent.summary is not None:
            agent.summary.note(event, data)
        bus = agent.bus
        if bus is None or bus.closed:
            return
        pending = self.pending
        if event in tm.BATCHED and self.cap > 1:
            pending.append(tm.batch_item(event, data))
            if len(pending) >= self.cap:
                self.flush()
            return
        if pending:
            self.flush()
        self._send(bus, event, data)

    def flush(self) -> None:
        """The batched events not yet sent, as one `batch` event (nothing when there are none)."""
        pending, bus = self.pending, self.agent.bus
        if pending and bus is not None and not bus.closed:
            self.pending = []
            self._send(bus, tm.EV_BATCH, {"t": self.stamp(), "e": pending})

    @staticmethod
    def _send(bus: Bus, event: str, data: dict[str, Any]) -> None:
        try:
            # not validated here: its data is this agent's own plain values (the monitor's Bus
            # validates every telemetry body it takes, and refuses and counts a bad one)
            bus.send_telemetry(Telemetry.outgoing(event, data))
        except Exception as exc:  # telemetry must never kill the UAV
            log.warning("telemetry_failed", telemetry_event=event, error=str(exc))

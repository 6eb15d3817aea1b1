"""The robust protocols' side of an agent: the brain's timers, the watchdog over this process's
clock and the judge of peers gone for good (`uavsearch.protocols.succession`).

- timers: the brain's retransmission, contact-sync and grant-wait deadlines run at the mission times
  it asks for: after every step the agent applies, `arm` wakes the timers when the step brought an
  earlier deadline than the one they sleep until (as aioquic arms its timer after every send), so
  nothing polls;
- the watchdog: a clock jump longer than `freeze_gap_s` between two looks means this process was
  frozen, perhaps past its session lease, and the team may have declared it dead meanwhile: it
  suspends itself and asks its peers what changed (as it does when restarted from its journal);
- the judge: a peer whose liveliness token vanished and that neither came back nor spoke for
  `takeover_after_s` wall seconds is declared dead (the team divides its cells).
What it knows of the peers is the agent's `PeerWatch` (`uavsearch.agents.peer_watch`).
"""

from __future__ import annotations

import asyncio
from typing import Any, Protocol

import structlog

from uavsearch.brain import Brain, Step
from uavsearch.transport.clock import Clock

from . import telemetry as tm
from .config import AgentConfig
from .peer_watch import PeerWatch
from .waits import wait_for

log = structlog.get_logger("uavsearch.agent")


class RobustHost(Protocol):
    """What the robust side needs of the agent that hosts it."""

    def apply(self, step: Step) -> None: ...

    def floored_span(self, mission_s: float) -> float: ...

    def refresh_neighbours(self) -> None: ...

    def tele(self, event: str, **data: Any) -> None: ...

    def redeclare_alive(self) -> None: ...


class RobustDriver:
    """Timers, watchdog and judge of one agent (see the module docstring); for a paper brain,
    which has none of them, every method does nothing."""

    def __init__(
        self, host: RobustHost, brain: Brain, cfg: AgentConfig, clock: Clock, watch: PeerWatch
    ) -> None:
        self.host = host
        self.brain = brain
        self.cfg = cfg
        self.clock = clock
        self.watch = watch
        self._running = False  # the timers run (from the mission's start on)
        self._armed_at: float | None = None  # the mission time the timers sleep until
        self._earlier = asyncio.Event()  # a step brought a deadline before `_armed_at`
        self.resumed = asyncio.Event()  # a suspended brain resumed (its peers said what changed)

    def tele(self, event: str, **data: Any) -> None:
        self.host.tele(event, **data)

    async def timers(self) -> None:
        """Run the brain's timers (retransmissions, contact syncs, grant waits) at the mission time
        of its next deadline, or earlier when `arm` says a step brought an earlier one; at least
        `timer_floor_s` apart, so that a deadline still due after `on_timer` cannot spin the loop."""
        brain = self.brain
        self._running = True
        while True:
            self._armed_at = at = brain.next_deadline()
            self._earlier.clear()
            delay = None if at is None else self.clock.span(at - self.clock.mission())
            try:
                async with asyncio.timeout(None if delay is None else max(self.cfg.timer_floor_s, delay)):
                    await self._earlier.wait()
                continue  # an earlier deadline: sleep until that one
            except TimeoutError:
                pass
            self.check_gap()  # woken from a freeze: suspend before retransmitting anything
            nxt = brain.next_deadline()
            if nxt is not None and nxt <= self.clock.mission():
                self.host.refresh_neighbours()
                self.host.apply(brain.on_timer(self.clock.mission()))

    def arm(self) -> None:
        """After a step of the brain: wake the timers if its next deadline is now earlier than the
        one they sleep until."""
        if not self._running:
            return
        nxt = self.brain.next_deadline()
        if nxt is not None and (self._armed_at is None or nxt < self._armed_at):
            self._earlier.set()

    def check_gap(self) -> None:
        """The watchdog's look: after a freeze (a clock jump over `freeze_gap_s`) this UAV suspends
        before it acts on anything it received."""
        if not self.brain.robust:
            return
        gap = self.watch.look(self.clock.monotonic())
        if gap is not None:
            log.warning("woke_after_gap", uav=self.cfg.uav, gap_s=round(gap, 3))
            self.tele(tm.EV_RESYNC, reason=f"clock jumped {gap:.1f}s (frozen)")
            self.host.redeclare_alive()
            self.suspend()

    def suspend(self) -> None:
        self.host.apply(self.brain.suspend(self.clock.mission(), self.watch.peers))

    async def succession(self, restored: bool) -> None:
        """The watchdog (freezes) and the judge of peers gone for good, from the mission's start;
        `restored`: carried on from a journal, so the team may have declared it dead meanwhile."""
        self.watch.watch(self.clock.monotonic())
        if restored:
            self.tele(tm.EV_RESYNC, reason="restarted from its journal")
            self.suspend()
        while True:
            # wake at the next peer's deadline, and at least every `watch_period_s` (the look that
            # finds this process's own freezes); never sooner than `timer_floor_s`: a deadline
            # met up to rounding would otherwise wake the loop without the clock moving, for ever
            wait = self.cfg.watch_period_s
            nxt = self.watch.next_due(self.brain.gone)
            if nxt is not None:
                wait = min(wait, max(self.cfg.timer_floor_s, nxt - self.clock.monotonic()))
            await asyncio.sleep(wait)
            self.check_gap()
            for due in self.watch.due(self.clock.monotonic()):
                if due.peer in self.brain.gone:
                    continue
                log.warning("declared_dead", uav=self.cfg.uav, peer=due.peer, after_s=round(due.after_s, 3))
                self.tele(tm.EV_DECLARED_DEAD, peer=due.peer)
                self.host.refresh_neighbours()
                self.host.apply(self.brain.declare_dead(due.peer, self.clock.mission()))

    async def settle(self) -> None:
        """A suspended UAV reports its region only once it knows whether it is still its own (or
        after `resync_settle_s` wall seconds, saying so)."""
        deadline = self.clock.monotonic() + self.cfg.resync_settle_s
        while self.brain.suspended and (left := deadline - self.clock.monotonic()) > 0:
            self.resumed.clear()
            try:  # the questions and their retransmissions run on the timers meanwhile
                await wait_for(self.resumed.wait(), left)
            except TimeoutError:
                break
        if self.brain.suspended:
            log.warning("report_while_suspended", uav=self.cfg.uav)

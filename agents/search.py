"""Algorithm 3 for one UAV, driven asynchronously: sense, share, negotiate, plan, fly; or loiter.

The search loop of an agent (`uavsearch.agents.agent`): detection phase (one cell per `tau_s/speed`
s; the cycle's telemetry goes as one batch at its end), DSF session start (`Brain.flush`), region
requests (then waits for their grants, bounded), plan, fly (`distance/(v_max*speed)` s, with a pose
beacon at its start and its end; a new record that changes the plan ends the flight early), arrive;
on Loiter it waits until the region or the neighbourhood changes or a record arrives, retrying the
requests at a bounded rate. What it learns from the network reaches it through its host, which hands
every brain step to `apply` and sets `wake` (region, neighbourhood or records changed: a loiter
ends), `learnt` (a record this UAV did not hold: the flight plans again) and `granted`.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any, Protocol

from uavsearch.brain import Brain, FlyTo, Step
from uavsearch.model.params import SearchParams
from uavsearch.protocols.messages import RegionRequest
from uavsearch.sim.scenes import MatchedSensor
from uavsearch.transport.clock import Clock

from . import telemetry as tm
from .config import AgentConfig
from .flight import Flight, Position
from .journal import Journal
from .waits import wait_for


class SearchHost(Protocol):
    """What the search loop needs of the agent that hosts it."""

    def apply(self, step: Step) -> None: ...

    def floored_span(self, mission_s: float) -> float: ...

    def refresh_neighbours(self) -> None: ...

    def check_gap(self) -> None: ...

    def tele(self, event: str, **data: Any) -> None: ...

    def flush_telemetry(self) -> None: ...

    def motion_changed(self) -> None: ...


class SearchCounters(Protocol):
    loiters: int
    grant_timeouts: int
    request_rounds: int
    replans: int


class SearchLoop:
    """The search of one UAV (see the module docstring); `run` never returns."""

    def __init__(
        self,
        host: SearchHost,
        brain: Brain,
        cfg: AgentConfig,
        params: SearchParams,
        clock: Clock,
        sensor: MatchedSensor,
        counters: SearchCounters,
    ) -> None:
        self.host = host
        self.brain = brain
        self.cfg = cfg
        self.params = params
        self.clock = clock
        self.sensor = sensor  # the only truth reader in the agent
        self.counters = counters
        self.journal: Journal | None = None
        self.flight: Flight | None = None
        self.wake = asyncio.Event()  # region / neighbourhood / records changed (ends a loiter)
        self.learnt = asyncio.Event()  # a record this UAV did not hold was fused (ends a flight)
        self.grants_answered = asyncio.Event()
        self.pending_requests: set[tuple[int, int]] = set()  # (owner, nonce) without a grant yet

    def tele(self, event: str, **data: Any) -> None:
        self.host.tele(event, **data)

    def position(self) -> Position:
        """Where the UAV is now: on its flight's line, or where the brain stands."""
        f = self.flight
        return self.brain.position if f is None else f.position(self.clock.monotonic())

    def granted(self, owner: int, nonce: int) -> None:
        """A grant from `owner` answered request `nonce` (the round ends when every one did)."""
        self.pending_requests.discard((owner, nonce))
        if not self.pending_requests:
            self.grants_answered.set()

    async def sense_phase(self) -> None:
        """Detection (section 5.1): candidates one at a time in non-increasing p P_D. `next_sense`
        commits the action (the brain will not yield that cell while it is under the sensor); the
        outcome arrives tau_s/speed wall seconds later and is fused at once."""
        brain = self.brain
        while (s := brain.next_sense()) is not None:
            await asyncio.sleep(self.params.tau_s / self.cfg.speed)
            self.host.check_gap()
            z = self.sensor.sense(self.cfg.uav, s.cell, brain.position)
            rec = brain.observe(s.cell, z, self.clock.mission())
            if self.journal is not None:
                self.journal.record(rec)
            self.host.tele(
                tm.EV_SENSE,
                cell=list(s.cell),
                z=int(z),
                attempt=s.attempt,
                seq=rec.seq,
                pos=list(brain.position),
            )
        self.host.flush_telemetry()  # the cycle so far (flight, sensing actions), before it plans

    async def negotiate(self) -> None:
        """Region requests of this cycle, then wait (bounded) for their grants, as the lockstep
        cycle adopts before planning."""
        step = self.brain.request_regions(self.clock.mission())
        reqs = [m for m in step.messages if isinstance(m, RegionRequest)]
        if not reqs:
            self.host.apply(step)
            return
        self.counters.request_rounds += 1
        self.pending_requests = {(r.dst, r.nonce) for r in reqs}
        self.grants_answered.clear()
        self.host.apply(step)
        # robust rounds close in the brain at grant_timeout_s (later offers are refused): wait as long
        wait_s = self.params.grant_timeout_s if self.brain.robust else self.cfg.grant_timeout_s
        timeout = max(self.cfg.grant_timeout_min_wall_s, self.host.floored_span(wait_s))
        try:
            await wait_for(self.grants_answered.wait(), timeout)
        except TimeoutError:
            self.counters.grant_timeouts += 1
        self.pending_requests.clear()

    async def run(self) -> None:
        brain = self.brain
        loitering = False
        while True:
            await self.sense_phase()
            self.host.refresh_neighbours()
            self.host.apply(brain.flush(self.clock.mission()))
            self.wake.clear()
            await self.negotiate()
            act = brain.plan()
            if isinstance(act, FlyTo):
                if loitering:
                    loitering = False
                    self.tele(tm.EV_LOITER, loiter=False, reason="")
                frm = brain.position
                self.tele(
                    tm.EV_MOVE,
                    frm=list(frm),
                    to=list(act.target),
                    heading=act.heading,
                    distance=act.distance,
                )
                await self.fly(act)
                continue
            if not loitering:
                loitering = True
                self.counters.loiters += 1
                self.tele(tm.EV_LOITER, loiter=True, reason=act.reason)
            await self.loiter()

    async def loiter(self) -> None:
        """Until something changed (or `loiter_retry_s`): the next cycle retries the requests."""
        try:
            await wait_for(self.wake.wait(), self.host.floored_span(self.cfg.loiter_retry_s))
            # debounce: a burst of wake-ups (records, beacons) retries once, so a loitering UAV
            # sends at most one request round per min_wall_s
            await asyncio.sleep(self.cfg.min_wall_s)
        except TimeoutError:
            pass

    async def fly(self, act: FlyTo) -> None:
        """Straight-line flight to the waypoint, `distance/(v_max*speed)` wall seconds. The search is
        event-driven: when a record that this UAV did not hold arrives during the flight (a
        neighbour's positive, records returned with a grant), the UAV plans again with the new
        belief; if the plan changed, the flight ends where the UAV is, and a new detection phase
        starts there (a plan that still leads to the same waypoint flies on)."""
        frm = self.brain.position
        duration = self.cfg.flight_time_scale * act.distance / (self.params.v_max * self.cfg.speed)
        flight = self.flight = Flight(frm, act.target, self.clock.monotonic(), duration)
        self.host.motion_changed()
        while True:
            self.learnt.clear()
            try:
                await wait_for(self.learnt.wait(), max(0.0, flight.left(self.clock.monotonic())))
            except TimeoutError:
                self.flight = None
                self._arrived(act.target, act.heading)
                self.tele(tm.EV_ARRIVE, pos=list(act.target))
                return
            again = self.brain.plan()  # from the flight's start, with what was just learnt
            if not (isinstance(again, FlyTo) and again.target == act.target):
                break
        pos = self.position()
        self.flight = None
        self._arrived(pos, flight.heading)
        self.counters.replans += 1
        short = math.dist(pos, act.target)
        self.tele(tm.EV_ARRIVE, pos=list(pos), aborted=True, short=round(short, 6))

    def _arrived(self, position: Position, heading: float) -> None:
        self.brain.arrived(position, heading)
        self.host.motion_changed()
        if self.journal is not None:
            self.journal.pose(position, heading)

    async def drain(self, report: asyncio.Event) -> None:
        """After `stop`: no more sensing or flying, but records keep flooding (DSF sessions at the
        current pose) until the monitor asks for the `report`."""
        while not report.is_set():
            self.host.refresh_neighbours()
            self.host.apply(self.brain.flush(self.clock.mission()))
            try:
                await wait_for(report.wait(), self.host.floored_span(self.cfg.drain_period_s))
            except TimeoutError:
                pass

    def land(self) -> None:
        """Stopped mid-flight: the quiescence is spent where the UAV is."""
        f = self.flight
        if f is not None:
            pos = self.position()
            self.flight = None
            self._arrived(pos, f.heading)  # (its beacon: the peers must not reckon it on)

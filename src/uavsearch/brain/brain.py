"""The per-UAV brain (Algorithm 3): sensor outcomes, messages and arrivals in; sensing, messages and
flights out. No I/O, no clock, no randomness: the lockstep simulator and the agent runtime host it
unchanged. Time enters only as an argument (`now`, mission seconds) given by the host.

The brain composes what a method decides (its `Planner`, `uavsearch.methods.spec`) with the
protocols it runs with, each chosen once here as the paper's or the robust implementation
(`uavsearch.protocols`): flooding (DSF), region negotiation, and the succession of a UAV gone for
good. Messages reach them through one table, kind -> handler.

Host API: `set_neighbours`, `heard`, `next_sense`/`observe`, `plan`/`arrived`; and, each returning a
`Step(messages, notices)`: `handle(msg, now)`, `flush(now)` (DSF session start, (28)),
`request_regions(now)` ((35)-(41)), `answer_requests(requests, now)` ((45)-(48), a batch),
`on_timer(now)` at `next_deadline()`, and the host's judgements `declare_dead`, `peer_back`,
`suspend`. A restarted UAV carries on with `restore`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from uavsearch.brain.detection import Detection
from uavsearch.brain.protocols import Protocols, compose
from uavsearch.brain.restart import carry_on
from uavsearch.methods.spec import FlyTo, Loiter, MethodSpec, Sense
from uavsearch.model.belief import detection_probability
from uavsearch.model.mission import MissionSpec
from uavsearch.protocols.messages import BrainMessage, Cell, Record, RecordId, RegionRequest
from uavsearch.protocols.notices import BrainStats, Notice, ProtocolState, Rejected, Step
from uavsearch.protocols.region import CellLedger, Regions

_NO_STEP = Step((), ())  # a step of nothing (its notices wait for the next step)


class Brain:
    """One UAV's brain (see the module docstring)."""

    def __init__(self, uav: int, spec: MissionSpec, method: MethodSpec) -> None:
        if not 0 <= uav < len(spec.starts):
            raise ValueError(f"uav {uav} is not one of the {len(spec.starts)} UAVs of the mission")
        self.uav = uav
        self.spec = spec
        self.team_size = len(spec.starts)
        self.params = p = spec.params
        self.method = method
        self.belief = np.array(spec.prior, dtype=float, order="C", copy=True)
        self.position: tuple[float, float] = (float(spec.starts[uav][0]), float(spec.starts[uav][1]))
        self.heading = float(spec.headings[uav])
        self.inspected = np.zeros(p.grid_size, dtype=bool)  # D_k
        self.records: dict[RecordId, Record] = {}  # I_k, every record fused into belief
        self.records_by_cell: dict[Cell, list[Record]] = {}
        self.neighbours: dict[int, tuple[float, float]] = {}
        self.reachable: set[int] = set()  # robust: peers heard at all (see set_neighbours)
        self.stats = BrainStats()
        self.regions = Regions(uav, spec.initial_owner)
        self.detection = Detection(p)
        self._seq = 0
        self._now = 0.0  # the latest mission time a host gave
        self._notices: list[Notice] = []
        self._renewed_at: dict[int, float] = {}  # robust: when `heard` last renewed a peer's budgets
        self.seeking = False  # local termination: searching beyond an exhausted region (`_seek`)
        self.planner = method.planner(self)
        self.protocols: Protocols = compose(self, method)
        self.dsf, self.negotiation, self.succession, self.termination = (
            self.protocols.flooding,
            self.protocols.negotiation,
            self.protocols.takeover,
            self.protocols.termination,
        )
        self._handlers: dict[type, Callable[[BrainMessage], list[BrainMessage]]] = self.protocols.handlers(
            self.planner
        )
        self.detection.begin(self.position, self.heading)

    # -- what the host and the protocols read -------------------------------------------------------
    @property
    def region(self) -> np.ndarray:
        """R_k: a read-only boolean view of the cells this UAV owns."""
        return self.regions.region

    @property
    def ledger(self) -> CellLedger:
        return self.regions.ledger

    @property
    def robust(self) -> bool:
        return self.params.protocol == "robust"

    @property
    def now(self) -> float:
        return self._now

    @property
    def sensing_cell(self) -> Cell | None:
        s = self.detection.sensing
        return None if s is None else s.cell

    @property
    def suspended(self) -> bool:
        """Robust succession: this UAV may have been declared dead and waits for its peers' word."""
        return self.succession is not None and self.succession.suspended

    @property
    def adoption_lock(self) -> str | None:
        if self.succession is None:
            return None
        return "succession_lock" if self.succession.locked else "suspended" if self.suspended else None

    @property
    def gone(self) -> frozenset[int]:
        """The peers this UAV's host judged gone for good (`declare_dead`) and not seen since."""
        return frozenset() if self.succession is None else self.succession.gone

    @property
    def flooded(self) -> Mapping[RecordId, Record]:
        """E_k: the positive records held by this UAV's DSF (empty for a method without DSF)."""
        return {} if self.dsf is None else self.dsf.records

    # -- neighbourhood -------------------------------------------------------------------------
    def set_neighbours(
        self,
        neighbours: Mapping[int, tuple[float, float]],
        now: float | None = None,
        reachable: Iterable[int] | None = None,
    ) -> None:
        """N_k(t) (10): the UAVs currently within d_com, with their positions. Robust: a peer that
        enters the set starts a contact (fresh retry budgets, a DSF sync at the next timer).

        `reachable` (robust): the peers the host can currently hear from at all (beacons heard),
        within d_com or not; default: the neighbours. Who is offered new records and cells stays
        the paper's d_com neighbourhood; what was already sent to a peer and awaits its
        acknowledgement is retransmitted while the peer is reachable, so a delivery or a hand-off
        begun in range completes when the link still carries it after the peers drifted apart. A
        peer that becomes reachable again renews the retry budgets towards it."""
        if now is not None:
            self._tick(now)
        entered = set(neighbours) - set(self.neighbours) - {self.uav}
        self.neighbours = {k: v for k, v in neighbours.items() if k != self.uav}
        heard = set(self.neighbours) if reachable is None else set(reachable) | set(self.neighbours)
        heard.discard(self.uav)
        returned = heard - self.reachable
        self.reachable = heard
        for peer in sorted(entered):
            self.protocols.contact(peer, True, self._now)
        for peer in sorted(returned - entered):
            self.protocols.contact(peer, False, self._now)

    def heard(self, peer: int, now: float) -> Step:
        """Robust: the host heard `peer` (a pose beacon). Once per `Backoff.bound_s()` mission
        seconds this renews the retry budgets towards it, so an item whose budget ran out while the
        peer stayed in contact is tried again: retransmissions stay bounded per such window (at
        most `retry_budget` per item), and never stop for good while the link works at all, which
        liveness under any loss rate below 1 needs. In the same window, a peer this UAV holds dead
        is told so (`Takeover.heard_dead`): it is alive, and acts on its old region until it knows."""
        self._tick(now)
        if not self.robust or peer == self.uav:
            return _NO_STEP
        last = self._renewed_at.get(peer)
        if last is None or self._now - last >= self.protocols.backoff.bound_s():
            self._renewed_at[peer] = self._now
            self.protocols.contact(peer, False, self._now)
            told = [] if self.succession is None else self.succession.heard_dead(peer)
            if told:
                return self._step(told)
        return _NO_STEP

    def _tick(self, now: float) -> None:
        if not math.isfinite(now):
            raise ValueError(f"now must be a finite mission time, got {now}")
        self._now = max(self._now, float(now))

    def _step(self, messages: Sequence[BrainMessage]) -> Step:
        if self.protocols.take_dirty():
            self._notices.append(ProtocolState(self.protocol_state()))
        notices, self._notices = tuple(self._notices), []
        return Step(tuple(messages), notices)

    # -- detection phase (section 5.1) -----------------------------------------------------------
    def next_sense(self) -> Sense | None:
        """The next cell the planner lets this UAV sense, in non-increasing p P_D (Theorem 2), the
        pending confirmation repeat first; None when the detection phase is over.

        The returned action is committed: until `observe` reports its outcome the same action is
        returned again, and the cell is never yielded to a requester (an asynchronous runtime may
        answer requests while the sensor is busy)."""
        if self.detection.sensing is not None:
            return self.detection.sensing
        if self.suspended:  # it may have been declared dead: its region is not yet its own
            return None
        return self.detection.next(self.belief, self._sense_mask)

    def observe(self, cell: Cell, z: int, now: float | None = None) -> Record:
        """Fuse the outcome of sensing `cell` from the current pose (Algorithm 1); returns the record.
        `now` (optional): the mission time of the outcome, which dates a local stop decision that
        this sensing brings (`termination="local"`); nothing else reads it."""
        d = math.hypot(cell[0] - self.position[0], cell[1] - self.position[1])
        pd = float(detection_probability(d, self.params))
        rec = Record(origin=self.uav, seq=self._seq, cell=cell, z=1 if z else 0, pd=pd, pf=self.params.p_fa)
        self._seq += 1
        before = float(self.belief[cell])
        self.fuse(rec)
        self.inspected[cell] = True
        self.stats.sensed += 1
        if self.termination is not None:
            self.termination.sensed(cell, now)
        if rec.z == 1:
            self.stats.positives += 1
            if self.dsf is not None:
                self.dsf.add_local(rec)
        self.detection.done(cell, rec.z == 1, float(self.belief[cell]), before)
        return rec

    def fuse(self, rec: Record) -> bool:
        """A record enters I_k and the belief (the planner's update); False if it was held already."""
        if rec.id in self.records:
            return False
        self.records[rec.id] = rec
        self.records_by_cell.setdefault(rec.cell, []).append(rec)
        self.planner.update_belief(rec)
        return True

    # -- messages and protocol steps ------------------------------------------------------------
    def handle(self, msg: BrainMessage, now: float) -> Step:
        """One received message at mission time `now`: the messages to send in response, and notices."""
        self._tick(now)
        return self._step(self._dispatch(msg))

    def _dispatch(self, msg: BrainMessage) -> list[BrainMessage]:
        problem = self.protocols.problem(msg)
        if problem is not None:
            self.reject(problem, msg)
            return []
        if self.robust:
            self.protocols.contact(msg.src, False, self._now)  # any message from a peer renews its budgets
        if self.succession is not None:
            gated = self.succession.gate(msg)
            if gated is not None:
                return gated
        handler = self._handlers.get(type(msg))
        if handler is None:
            self.reject(self.protocols.refusal(msg), msg)
            return []
        return handler(msg)

    def flush(self, now: float) -> Step:
        """Algorithm 2 session start when chi_dsf (28) holds, with the planner's messages of the cycle."""
        self._tick(now)
        out = [] if self.dsf is None else self.dsf.flush(self._now)
        return self._step(out + self.planner.share())

    def request_regions(self, now: float) -> Step:
        """(35)-(41): when chi_adp holds, the request set and q_k to every current neighbour."""
        self._tick(now)
        return self._step([] if self.negotiation is None else self.negotiation.request(self._now))

    def answer_requests(self, requests: Sequence[RegionRequest], now: float) -> Step:
        """The owner's answer to a batch of requests (45)-(48); yields leave R_l at once (50)."""
        self._tick(now)
        if self.negotiation is None:
            self.reject("adaptation_disabled", requests[0] if requests else None)
            return self._step(())
        return self._step(self.negotiation.answer(requests, self._now))

    def awaiting_grants(self) -> bool:
        """Whether some request round still waits for a grant. Paper rounds never close by themselves
        (a lost grant leaves them open), so a paper host bounds its wait; robust ones close at
        `grant_timeout_s` (`next_deadline` says when)."""
        return self.negotiation is not None and self.negotiation.awaiting()

    def next_deadline(self) -> float | None:
        """The earliest mission time at which `on_timer` has work, or None (always None for paper)."""
        return self.protocols.next_deadline()

    def on_timer(self, now: float) -> Step:
        """Robust: DSF contact syncs and retransmissions, offer retransmissions, grant waits that end,
        succession shares and questions asked again."""
        self._tick(now)
        before = self.protocols.retransmissions()
        out = self.protocols.on_timer(self._now)
        self.stats.retransmissions += self.protocols.retransmissions() - before
        return self._step(out)

    # -- the host's judgements (robust succession) ----------------------------------------------
    def declare_dead(self, peer: int, now: float) -> Step:
        """The host judged `peer` gone for good: a takeover round starts (robust only; a peer already
        declared dead, this UAV or an unknown index change nothing)."""
        self._tick(now)
        return self._step([] if self.succession is None else self.succession.declare_dead(peer))

    def peer_back(self, peer: int, now: float) -> Step:
        """The host sees a peer it had judged gone for good again (its liveliness token is back):
        a suspended UAV asks it too (robust only)."""
        self._tick(now)
        return self._step([] if self.succession is None else self.succession.peer_back(peer, self._now))

    def suspend(self, now: float, peers: Iterable[int]) -> Step:
        """The host suspects this UAV was declared dead (it was restarted from its journal, or frozen
        past its session lease): stop searching, yielding and adopting, and ask `peers` (robust
        only). `Resumed` among the notices says when it may search again."""
        self._tick(now)
        return self._step([] if self.succession is None else self.succession.suspend(list(peers), self._now))

    # -- motion planning (section 5.2.3) ------------------------------------------------------------
    def plan(self) -> FlyTo | Loiter:
        """The planner's next waypoint ((52)-(63) for the paper's method), flown in a straight line."""
        if self.suspended:
            return Loiter("resynchronising: this UAV may have been declared dead")
        act = self.planner.plan()
        self.seeking = False
        if isinstance(act, Loiter) and self.termination is not None and self.termination.decision is None:
            return self._seek(act)
        return act

    def _seek(self, idle: Loiter) -> FlyTo | Loiter:
        """Local termination: nothing is left in this UAV's region, yet its coverage estimate has not
        crossed and it heard no decision (it is cut off, or its peers left). Rather than loiter for
        ever, it flies to the nearest cell nobody it heard of inspected, and senses the unknown cells
        it sees there too, until its estimate crosses or it meets a peer that knows of a decision.
        Every seek senses at least its target, so it ends."""
        assert self.termination is not None
        cell = self.termination.nearest_unknown(self.position)
        if cell is None:
            return idle
        self.seeking = True
        target = (float(cell[0]), float(cell[1]))  # the cell under the UAV is in its field of view
        heading = math.atan2(target[1] - self.position[1], target[0] - self.position[0])
        return FlyTo(target=target, heading=heading, distance=math.dist(target, self.position))

    def _sense_mask(self, fi: np.ndarray, fj: np.ndarray) -> np.ndarray:
        """The planner's C_k, and while seeking (`_seek`) the unknown cells of the field of view."""
        mask = self.planner.sense_mask(fi, fj)
        if self.seeking and self.termination is not None:
            # unknown to the estimate, even if a peer's record marked it inspected (D_k): sensed
            # here, the cell counts; and the cell under the UAV, the seek's target, is always one
            mask = mask | self.termination.unknown()[fi, fj]
        return mask

    def arrived(self, position: tuple[float, float], heading: float) -> None:
        """The UAV reached a waypoint: a new stationary detection phase begins there."""
        self.position = (float(position[0]), float(position[1]))
        self.heading = float(heading)
        self.detection.begin(self.position, self.heading)
        self.planner.arrived()

    # -- a restarted UAV ------------------------------------------------------------------------------
    def restore(
        self,
        records: Sequence[Record],
        region: np.ndarray | None,
        position: tuple[float, float] | None,
        heading: float,
        protocol: dict[str, Any] | None = None,
    ) -> None:
        """A restarted UAV carries on from its journal (`uavsearch.brain.restart.carry_on`)."""
        carry_on(self, records, region, position, heading, protocol)

    def record_own(self, rec: Record) -> None:
        """A record of this UAV's own detector that it held before a restart: its sequence goes on."""
        self._seq = max(self._seq, rec.seq + 1)

    def protocol_state(self) -> dict[str, Any]:
        """Robust: everything of the regions and protocols a restarted UAV must carry on with."""
        return {**self.regions.state(), **self.protocols.state()}

    # -- the port's sinks -----------------------------------------------------------------------------
    def notify(self, notice: Notice) -> None:
        self._notices.append(notice)

    def reject(self, reason: str, msg: BrainMessage | None) -> None:
        self.stats.rejected[reason] = self.stats.rejected.get(reason, 0) + 1
        peer, kind = (None, None) if msg is None else (msg.src, msg.kind)
        self._notices.append(Rejected(reason, peer, kind))

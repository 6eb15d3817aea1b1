"""The monitor's ledger: what it measures, updated by one small handler per telemetry event.

Sans-IO: the ledger takes decoded telemetry events (`uavsearch.agents.telemetry`) and liveliness
changes, each with the monitor's clock reading `now` when it is applied, and holds the measuring
state; it reads no clock, opens no session and knows nothing of asyncio. The intake
(`uavsearch.agents.monitor.intake`) feeds it in causal order; the results
(`uavsearch.agents.monitor.results`) are functions of it.

The agents' sensing actions, flights and messages are replayed into the simulator's own
`Evaluator` (`uavsearch.sim.metrics`); beside it the ledger keeps the responsibility regions in
causal order (and the most cells ever owned twice), the DSF records offered to and held by each UAV,
the per-channel message counts, and who was ready, started, crashed or lost.

Two evaluators: the live one takes events as they arrive and only decides when to stop the mission;
the measurements come from `causal_evaluator`, which replays the same events in mission-time order
(every agent stamps each event with the shared mission clock). Telemetry from a loaded host arrives
seconds late and interleaved differently from how it happened, and coverage, C_first, C_all and
T_end depend on the order of sensing actions across UAVs: in arrival order a late sense can end the
mission after one that came later in fact. When the live evaluator ends, the events it has seen all
happened by the latest mission time among them, and they already pass the threshold, so the causal
T_end is no later than that: the mission always runs past it.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import InitVar, dataclass, field
from typing import Any

import numpy as np

from uavsearch.protocols.messages import BRAIN_MESSAGE_KINDS
from uavsearch.sim.metrics import Evaluator, message_size

from .. import telemetry as tm
from .base import MissionSetup

#: One telemetry event's handler: (ledger, source UAV, the event, the monitor's clock reading).
Handler = Callable[["Ledger", int, Any, float], None]


@dataclass(eq=False)
class Ledger:
    """The measuring state of one mission (see the module docstring). `now` is the monitor's clock
    reading when the ledger is made; `rejoin_s` how long (in that clock's seconds) a started agent
    whose liveliness token vanished has to come back before it is lost."""

    setup: MissionSetup
    now: InitVar[float]
    rejoin_s: float = 20.0
    # the monitor watches a team that starts by itself (`MonitorConfig.observe`): nobody resends
    # its `started`, so one that went out before the monitor listened is inferred (`apply`)
    observing: bool = False
    # the evaluation layer: the only place besides the sensors that reads the truth
    ev: Evaluator = field(init=False)
    # regions in causal order, the paths flown
    regions: dict[int, np.ndarray] = field(init=False)
    paths: dict[int, list[tuple[float, float]]] = field(init=False)
    yields_seen: set[tuple[int, int, int]] = field(default_factory=set)  # (owner, requester, nonce)
    double_owned_max: int = 0
    region_changes: int = 0
    # robust succession: whose region (of which life) the team took over, who gave one up
    taken: dict[int, int] = field(default_factory=dict)
    voided: dict[int, int] = field(default_factory=dict)
    takeovers: int = 0  # takeover rounds completed, summed over the agents
    stale_regions: int = 0  # region events of a life the team had taken over (ignored)
    # the evaluator's inputs as (mission time, arrival index, what, args), for `causal_evaluator`
    timeline: list[tuple[float, int, str, tuple[Any, ...]]] = field(default_factory=list)
    applied_t: dict[int, float] = field(default_factory=dict)  # the latest mission time applied per UAV
    mission_t: float = 0.0
    mission_t_stop: float | None = None  # the mission time when `stop` was commanded
    t_end_mission: float | None = None  # in arrival order (the live evaluator's)
    t_end_wall: float | None = None
    # who takes part
    ready: dict[int, tm.Ready] = field(default_factory=dict)
    started: set[int] = field(default_factory=set)
    alive: set[int] = field(default_factory=set)
    ever_alive: set[int] = field(default_factory=set)
    lost: list[int] = field(default_factory=list)
    down: dict[int, float] = field(default_factory=dict)  # started agents whose token vanished -> when
    suspended: set[int] = field(default_factory=set)  # robust: resynchronising (told by their telemetry)
    # tokens back, telemetry not yet past the return -> the mission time when the token came back
    returning: dict[int, float] = field(default_factory=dict)
    rejoining: dict[int, int] = field(default_factory=dict)  # restarted agents waiting for `start` -> pid
    restarts: int = 0
    settle_wall_s: float | None = None  # robust: wall seconds the team took to settle after the quiescence
    unsettled_at_report: str | None = None  # what it still did when the settling timed out
    crashed: dict[int, str] = field(default_factory=dict)
    protocol_errors: Counter[int] = field(default_factory=Counter)
    loiter: dict[int, bool] = field(init=False)
    last_activity: float = field(init=False)
    # DSF records: the positives sensed, (UAV, record id) pairs offered or sensed, final holdings
    positives: set[tuple[int, int]] = field(default_factory=set)
    offered: set[tuple[int, tuple[int, int]]] = field(default_factory=set)
    finals: dict[int, tm.Final] = field(default_factory=dict)
    last_stats: dict[int, tm.Stats] = field(default_factory=dict)
    # counters, the instrument's own among them
    sent_by_channel: Counter[str] = field(default_factory=Counter)
    recv_by_channel: Counter[str] = field(default_factory=Counter)
    after_t_end: Counter[str] = field(default_factory=Counter)
    causal_waits: int = 0  # adoptions held back for their yield
    causal_timeouts: int = 0  # adoptions applied without their yield
    bad_telemetry: Counter[str] = field(default_factory=Counter)  # malformed events per event name
    # local termination: each agent's stop on the team's decision (the oracle T_end is only measured)
    team_stops: dict[int, tm.TeamStopped] = field(default_factory=dict)
    origin_wall: float | None = None  # a team that started by itself: its time origin (time of day)
    # agents known to be in the mission by what they did, their `ready` and `started` having gone
    # out before this monitor listened (a team that starts by itself announces them once)
    starts_inferred: set[int] = field(default_factory=set)
    # each UAV's record seqs of the sensing actions this monitor heard of, while observing (they
    # count from 0 with every sensing, across restarts): the gaps are the ones it missed
    sense_seqs: dict[int, set[int]] = field(default_factory=dict)

    def __post_init__(self, now: float) -> None:
        s = self.setup
        self.ev = Evaluator(s.scene.truth.targets, s.grid, self.evaluator_stop)
        self.regions = {k: s.initial_owner == k for k in range(s.k)}
        self.paths = {k: [(float(s.starts[k][0]), float(s.starts[k][1]))] for k in range(s.k)}
        self.loiter = {k: False for k in range(s.k)}
        self.last_activity = now

    @property
    def k(self) -> int:
        return self.setup.k

    @property
    def local(self) -> bool:
        """The team ends its own mission (`termination="local"`): T_end is measured, not acted on."""
        return self.setup.params.termination == "local"

    @property
    def evaluator_stop(self) -> float:
        """The evaluators' threshold: the paper's (they end at T_end), or none under the local rule
        (the mission runs on until the team stops, and is measured up to then)."""
        return 1.0 if self.local else self.setup.params.coverage_stop

    def crossed(self, ev: Evaluator) -> bool:
        return ev.coverage > self.setup.params.coverage_stop

    def unseen_senses(self) -> dict[int, int]:
        """Per UAV, how many of its sensing actions before its last one heard of never reached this
        monitor (the gaps in its record seqs): a monitor that began listening after a team that
        starts by itself misses its first ones, and its coverage, T_end and stop verdicts with them."""
        return {k: max(s) + 1 - len(s) for k, s in sorted(self.sense_seqs.items()) if max(s) + 1 > len(s)}

    def team_stopped(self) -> bool:
        """Local termination: every agent still in the mission stopped on the team's decision, and
        there is one (a team whose every member is down at once, restarting or frozen, has not
        stopped: swarm seed 94 ended at coverage 0.19 while two UAVs restarted)."""
        if not self.local:  # (the monitor asks every 0.05 s: no sets made for the paper's rule)
            return False
        gone = set(self.lost) | set(self.crashed) | set(self.down)
        present = self.started - gone
        return bool(present) and all(k in self.team_stops for k in present)

    @property
    def grid(self) -> tuple[int, int]:
        return self.setup.grid

    def apply(self, src: int, event: tm.TelemetryEvent, now: float) -> None:
        """Account one telemetry event of UAV `src` (in causal order: see `Intake.pump`) at clock
        reading `now`; a kind without a handler only advances the mission clock."""
        t = event.t
        self.mission_t = max(self.mission_t, t)
        self.applied_t[src] = max(self.applied_t.get(src, -math.inf), t)
        if self.observing and src not in self.started and type(event) in _IN_MISSION:
            # its `started` went out before this monitor listened: only a started agent does this
            # (not so under the oracle rule, where an agent not yet started may yield a cell: there
            # the start barrier asks until each confirms). Without it the monitor would wait for
            # that agent's start, and its token vanishing would not make it gone
            self.started.add(src)
            self.starts_inferred.add(src)
        back = self.returning.get(src)
        if back is not None and t > back and isinstance(event, (tm.Sense, tm.Region)):
            del self.returning[src]  # back and acting without a resync (the paper protocol)
            self._recount()
        handler = _HANDLERS.get(type(event))
        if handler is not None:
            handler(self, src, event, now)

    # -- the handlers ------------------------------------------------------------------------------------
    def on_ready(self, src: int, ev: tm.Ready, now: float) -> None:
        before = self.ready.get(src)
        # (no `ready` before, yet started: this monitor missed the first incarnation's announcement)
        if src in self.started and (before is None or ev.pid != before.pid):
            # a new incarnation of an agent already in the mission: it carries on from its journal
            self.restarts += 1
            self.rejoining[src] = int(ev.pid or 0)
            self.down.pop(src, None)
        self.ready[src] = ev

    def on_started(self, src: int, ev: tm.Started, now: float) -> None:
        self.started.add(src)
        self.rejoining.pop(src, None)
        if ev.origin is not None:  # a team that started by itself: the earliest origin is the mission's
            self.origin_wall = ev.origin if self.origin_wall is None else min(self.origin_wall, ev.origin)

    def on_sense(self, src: int, ev: tm.Sense, now: float) -> None:
        if self.observing:  # (only a watcher of a self-started team can come up late)
            self.sense_seqs.setdefault(src, set()).add(ev.seq)
        if ev.z:
            rid = (src, ev.seq)
            self.positives.add(rid)
            self.offered.add((src, rid))
        self.last_activity = now
        self._record(ev.t, "sense", (src, ev.cell, ev.z))
        if self.ev.ended:
            self.after_t_end["sense"] += 1
            return
        self.ev.on_sense(src, ev.cell, ev.z)
        if self.t_end_mission is None and self.crossed(self.ev):
            self.t_end_mission = ev.t
            self.t_end_wall = now

    def on_team_stop(self, src: int, ev: tm.TeamStopped, now: float) -> None:
        self.team_stops.setdefault(src, ev)
        self.last_activity = now

    def on_move(self, src: int, ev: tm.Move, now: float) -> None:
        self.paths[src].append(ev.to)
        self.last_activity = now
        self._record(ev.t, "move", (ev.distance,))
        if self.ev.ended:
            self.after_t_end["move"] += 1
        else:
            self.ev.on_move(ev.distance)

    def on_arrive(self, src: int, ev: tm.Arrive, now: float) -> None:
        """A flight ended early (a new record arrived): it ends where the UAV stopped, and the part
        not flown is taken off L_team (the move counted the whole planned distance)."""
        if not ev.aborted:
            return
        self.paths[src][-1] = ev.pos
        self._record(ev.t, "short", (ev.short,))
        if not self.ev.ended:
            self.ev.travel -= ev.short

    def on_loiter(self, src: int, ev: tm.Loiter, now: float) -> None:
        self.loiter[src] = ev.loiter
        self.last_activity = now

    def on_succession(self, src: int, ev: tm.TelemetryEvent, now: float) -> None:
        """Robust succession's events (resync, resumed, declared_dead): the team is still at work. An
        agent that resynchronises does not act on its cells until it resumed."""
        self.last_activity = now
        if isinstance(ev, tm.Resync):
            self.suspended.add(src)
            self.returning.pop(src, None)
        elif isinstance(ev, tm.Resumed):
            self.suspended.discard(src)
            self.returning.pop(src, None)
            self._recount()

    def on_region(self, src: int, ev: tm.Region, now: float) -> None:
        cause = ev.cause
        if cause.type == "void":
            for u, life in cause.dead:
                if u == src:
                    self.voided[src] = max(self.voided.get(src, -1), life)
        elif src in self.taken and self.voided.get(src, -1) < self.taken[src]:
            self.stale_regions += 1  # sent in a life whose region is the team's now
            return
        if cause.type == "takeover":
            self.takeovers += 1
            for u, life in cause.dead:  # the dead UAV's claim ends with that life: first, so no false double
                if self.voided.get(u, -1) < life:
                    self.taken[u] = max(self.taken.get(u, -1), life)
                    self.regions[u] = np.zeros(self.grid, dtype=bool)
            self.last_activity = now
        self.set_region(src, tm.region_from_hex(ev.region, self.grid))
        if cause.type == "yield" and cause.peer is not None and cause.nonce is not None:
            self.yields_seen.add((src, cause.peer, cause.nonce))
        if cause.type in ("yield", "adopt", "reclaim"):
            self.region_changes += 1
            self.last_activity = now

    def on_msg_sent(self, src: int, ev: tm.MsgSent, now: float) -> None:
        self.sent_by_channel[ev.channel] += 1
        if ev.kind == "dsf":
            self._note_offer(ev.dst, ev.body)
        model = BRAIN_MESSAGE_KINDS.get(ev.kind)
        if model is None:
            return
        msg = model.from_wire(src, ev.dst, ev.body)  # type: ignore[attr-defined]
        sized = (msg.kind, *message_size(msg))  # counted here and again by `causal_evaluator`
        self._record(ev.t, "message", sized)
        if self.ev.ended:
            self.after_t_end[f"msg_{ev.kind}"] += 1
            return
        self.ev.on_sized(*sized)

    def _note_offer(self, dst: int, body: dict[str, Any]) -> None:
        """The records of one DSF message become pairs that `dst` could hold at the end."""
        if dst in self.finals:  # offered after the receiver reported: it cannot hold it
            self.after_t_end["dsf_offers_after_final"] += 1
            return
        for r in body.get("r", ()):
            self.offered.add((dst, (int(r[0]), int(r[1]))))
        ids = body.get("i", ())  # robust: advertised ids (flat origin, seq pairs) the peer must end up with
        for k in range(0, len(ids) - 1, 2):
            self.offered.add((dst, (int(ids[k]), int(ids[k + 1]))))

    def on_msg_recv(self, src: int, ev: tm.MsgRecv, now: float) -> None:
        self.recv_by_channel[ev.channel] += 1

    def on_error(self, src: int, ev: tm.Error, now: float) -> None:
        if ev.what == "protocol":
            self.protocol_errors[src] += 1
        else:
            self.crashed[src] = ev.detail

    def on_stats(self, src: int, ev: tm.Stats, now: float) -> None:
        self.last_stats[src] = ev

    def on_final(self, src: int, ev: tm.Final, now: float) -> None:
        self.finals[src] = ev
        self.set_region(src, tm.region_from_hex(ev.region, self.grid))

    # -- liveliness -------------------------------------------------------------------------------------
    def on_alive(self, uav: int, alive: bool, now: float) -> None:
        """UAV `uav`'s liveliness token appeared (`alive`) or vanished at clock reading `now`."""
        if not 0 <= uav < self.k:
            return
        if alive:
            self.alive.add(uav)
            self.ever_alive.add(uav)
            if self.down.pop(uav, None) is not None:  # back (woken from a freeze, or a new incarnation):
                self.returning[uav] = self.mission_t  # it acts once its later telemetry says so
            return
        self.alive.discard(uav)
        if (uav in self.ready or uav in self.started) and uav not in self.finals and uav not in self.lost:
            if uav in self.started and self.rejoin_s > 0:
                self.down.setdefault(uav, now)  # lost unless it comes back in time
            else:
                self.lost.append(uav)

    def check_down(self, now: float) -> None:
        """Agents gone longer than `rejoin_s` without a new incarnation are lost. (A process that
        comes back with the same pid, e.g. woken from SIGSTOP after its session lease expired, does
        not yet find out what changed while it slept: it is lost too.)"""
        for uav, since in list(self.down.items()):
            if uav in self.rejoining:
                continue
            if now - since > self.rejoin_s and uav not in self.lost:
                del self.down[uav]
                self.lost.append(uav)

    def stop(self) -> None:
        """`stop` was commanded: the mission's length is its time now, and agents still down are lost
        (no report will come from them)."""
        self.mission_t_stop = self.mission_t
        for uav in sorted(self.down):
            del self.down[uav]
            if uav not in self.lost:
                self.lost.append(uav)

    # -- the causal evaluation ---------------------------------------------------------------------
    def _record(self, t: float, what: str, args: tuple[Any, ...]) -> None:
        self.timeline.append((t, len(self.timeline), what, args))

    def causal_evaluator(self) -> tuple[Evaluator, float | None]:
        """The evaluator fed every recorded sense, move and message in mission-time order (ties in
        arrival order, which keeps each agent's own order), up to T_end (the paper's rule; the whole
        run under the local rule, where T_end is only measured); and T_end's mission time (None
        when the coverage threshold was never passed)."""
        s = self.setup
        ev = Evaluator(s.scene.truth.targets, s.grid, self.evaluator_stop)
        crossed: float | None = None
        # by (t, arrival): the arrival index is unique, so the rest of an entry is never compared
        for t, _, what, args in sorted(self.timeline):
            if what == "sense":
                ev.on_sense(*args)
                if crossed is None and self.crossed(ev):
                    crossed = t
                if ev.ended:
                    return ev, t
            elif what == "move":
                ev.on_move(*args)
            elif what == "short":
                ev.travel -= args[0]
            else:
                ev.on_sized(*args)
        return ev, crossed

    # -- regions and failures ------------------------------------------------------------------------
    def set_region(self, src: int, region: np.ndarray) -> None:
        self.regions[src] = region
        self._recount()

    def _recount(self) -> None:
        owners = self.owner_count()
        self.double_owned_max = max(self.double_owned_max, int((owners >= 2).sum()))

    def acting(self) -> list[int]:
        """The agents that act on their cells in the monitor's view: not down (token gone), lost or
        crashed, not resynchronising (robust: it may have been declared dead), and not back from
        being down before its telemetry said what it does (its region may be the team's now)."""
        out = set(self.down) | set(self.lost) | set(self.crashed) | self.suspended | set(self.returning)
        return [k for k in self.regions if k not in out]

    def unsettled(self) -> str | None:
        """Robust: what the team is still doing after a fault, or None when it settled: an agent
        gone and neither back nor lost yet, one resynchronising or back and not yet acting, or
        cells without an acting owner (a takeover round still running)."""
        if not self.survivable():
            return None
        if self.down:
            return f"agents {sorted(self.down)} gone, not back and not yet lost"
        if self.suspended or self.returning:
            return f"agents {sorted(self.suspended | set(self.returning))} resynchronising"
        orphans = int((self.owner_count() == 0).sum())
        return f"{orphans} cells without an acting owner" if orphans else None

    def survivable(self) -> bool:
        """Robust: the team goes on without a lost agent (its neighbours take its cells over)."""
        return self.setup.params.protocol == "robust"

    def takeover_pending(self) -> bool:
        """Robust: an agent that is down or lost still owns cells in the monitor's view: the team has
        not taken them over yet, so a team that only loiters is waiting for them, not done."""
        return self.survivable() and any(self.regions[k].any() for k in set(self.down) | set(self.lost))

    def owner_count(self) -> np.ndarray:
        """How many acting UAVs own each cell, in the monitor's causal view of the regions."""
        acting = self.acting()
        if not acting:
            return np.zeros(self.grid, dtype=np.int16)
        return np.sum(np.stack([self.regions[k].astype(np.int16) for k in acting]), axis=0)

    def failure(self) -> str | None:
        """Why the mission failed (an agent lost beyond what the protocol survives, or crashed), or None."""
        if self.lost and not self.survivable():
            return "agent " + ", ".join(map(str, self.lost)) + " lost (liveliness token gone)"
        if self.crashed:
            k, d = next(iter(self.crashed.items()))
            return f"agent {k} crashed: {d}"
        return None

    def expected(self) -> set[int]:
        """The agents whose final report can still come: neither lost nor crashed."""
        return set(range(self.k)) - set(self.lost) - set(self.crashed)


#: What only an agent in the mission sends (after its `started`): its sensing, flights, regions,
#: loitering, team stop and periodic stats.
_IN_MISSION: frozenset[type[tm.TelemetryEvent]] = frozenset(
    {tm.Sense, tm.Move, tm.Arrive, tm.Region, tm.Loiter, tm.TeamStopped, tm.Stats}
)

_HANDLERS: dict[type[tm.TelemetryEvent], Handler] = {
    tm.Ready: Ledger.on_ready,
    tm.Started: Ledger.on_started,
    tm.Sense: Ledger.on_sense,
    tm.Move: Ledger.on_move,
    tm.Arrive: Ledger.on_arrive,
    tm.Loiter: Ledger.on_loiter,
    tm.Resync: Ledger.on_succession,
    tm.Resumed: Ledger.on_succession,
    tm.TeamStopped: Ledger.on_team_stop,
    tm.DeclaredDead: Ledger.on_succession,
    tm.Region: Ledger.on_region,
    tm.MsgSent: Ledger.on_msg_sent,
    tm.MsgRecv: Ledger.on_msg_recv,
    tm.Error: Ledger.on_error,
    tm.Stats: Ledger.on_stats,
    tm.Final: Ledger.on_final,
}

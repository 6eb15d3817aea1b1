"""The invariants of a simulated mission, checked as it runs (an `Observer` of
`uavsearch.agents.processes`): safety on every event, liveness after the heal.

Safety, after every brain step any agent applies and every process fault:
- `double_ownership`: no cell is owned by two acting agents at any moment. An agent acts while it
  is alive and running, its brain is not suspended (robust succession) and it is not about to learn
  of its own freeze (its watchdog's last look is less than `freeze_gap_s` old: a woken process does
  nothing before it looks, `uavsearch.agents.robust`).
- `record_lost`: a restarted incarnation holds every record the killed one had fused.
- `forged`: no brain handles a message that no agent sent (with a mission key, an outsider's
  forgeries must be refused by the Bus).
- `replayed`: no brain handles the same envelope (sender, epoch, channel, sequence) twice.
- `early_stop` (local termination, `uavsearch swarm --termination local`): when a UAV first holds
  a stop decision, the team-wide union of what every agent sensed already exceeds `coverage_stop`.

Liveness, from the heal on (the network ideal, every frozen agent awake, every killed one restarted
or gone for good) until the final reports are asked for, at most `bound_s` later:
- `orphaned`: every cell has exactly one live acting owner;
- `suspended`: no live agent is still suspended;
- `dsf_incomplete`: every live agent holds every positive record that any live agent it is connected
  to holds (a DSF method; connected: a path of neighbours within d_com, the communication graph of
  the paper's section 4 on which DSF floods; after the stop nobody moves, so the graph is fixed).
Each is judged at the report time. The convergence time is when all three first held together from
the phase's start on; a team that searches on after the heal makes new records later, and each
leaves the team short of it until it has flooded: the longest such episode (`reconverged_max_s`)
is bounded too. Either one longer than `bound_s` is an `orphaned` finding with its `late_s`.
- `never_stopped` (local termination): every live agent has stopped on a decision. Under the local
  rule the team searches on after the heal, so the phase starts at the later of the heal and the
  last stop;
- `hung`: every agent process ends once the mission has (`exit`, or the monitor's token gone): one
  still running `EXIT_GRACE_S` after the monitor ended (`uavsearch.agents.processes`) is counted;
- `crashed`: the simulated mission runs to its end (an exception out of it, such as a loop with
  nothing left to run, `SimulationStalled`, is a finding of its seed, not the end of a campaign).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import msgpack
import numpy as np

from ..process_faults import ProcessFault

if TYPE_CHECKING:
    from uavsearch.protocols.messages import BrainMessage
    from uavsearch.transport.bus import Received

    from ..agent import Agent

SAFETY = ("double_ownership", "record_lost", "forged", "replayed", "early_stop")
LIVENESS = ("orphaned", "suspended", "dsf_incomplete", "hung", "crashed", "never_stopped")
INVARIANTS = SAFETY + LIVENESS
KEEP = 20  # violations kept in full per invariant (all are counted)


@dataclass
class Verdict:
    """What the checks found in one mission."""

    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(INVARIANTS, 0))
    examples: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    double_owned_max: int = 0
    converged_s: float | None = None  # mission seconds from the heal to convergence
    reconverged_max_s: float | None = None  # the longest later episode short of it (new records)
    judged_at_s: float | None = None

    @property
    def broken(self) -> list[str]:
        return [k for k in INVARIANTS if self.counts[k]]

    def add(self, invariant: str, **detail: Any) -> None:
        self.counts[invariant] += 1
        kept = self.examples.setdefault(invariant, [])
        if len(kept) < KEEP:
            kept.append(detail)

    def as_dict(self) -> dict[str, Any]:
        return {
            "broken": self.broken,
            "counts": dict(self.counts),
            "examples": self.examples,
            "double_owned_max": self.double_owned_max,
            "converged_s": self.converged_s,
            "reconverged_max_s": self.reconverged_max_s,
            "judged_at_s": self.judged_at_s,
        }


class Checks:
    """The observer that checks (see the module docstring)."""

    def __init__(
        self,
        k: int,
        grid: tuple[int, int],
        heal_s: float | None,
        bound_s: float,
        dsf: bool,
        coverage_stop: float | None = None,
    ) -> None:
        """`coverage_stop`, given: the team ends its own mission (local termination), and its stops
        are checked too (`early_stop`, `never_stopped`)."""
        self.k, self.grid, self.heal_s, self.bound_s, self.dsf = k, grid, heal_s, bound_s, dsf
        self.coverage_stop = coverage_stop
        self.stopped: dict[int, float] = {}  # local termination: uav -> mission time it stopped
        self.verdict = Verdict()
        self.agents: dict[int, Agent] = {}
        self.down: dict[int, str] = {}  # uav -> "killed" | "frozen" | "exited"
        self.counts = np.zeros(grid, dtype=np.int16)  # acting owners per cell
        self.held: dict[int, np.ndarray] = {}  # uav -> the region counted for it (acting ones)
        self.left: dict[int, np.ndarray] = {}  # uav -> the region it held when its run returned
        self._sent: set[tuple[int, int, str, bytes]] = set()
        self.handled: set[tuple[int, int, int, str, int]] = set()
        self.before_kill: dict[int, set[tuple[int, int]]] = {}
        # after the heal: (mission time, converged) at every change of the liveness conditions
        self._history: list[tuple[float, bool]] = []

    def ended(self, doc: dict[str, Any]) -> None:
        """The mission is over: the agents that did not exit (the monitor's document says which)."""
        for uav in doc.get("agents_not_exited") or ():
            self.verdict.add("hung", uav=uav)

    # -- the observer's events ----------------------------------------------------------------------
    def joined(self, uav: int, agent: Agent, restarted: bool) -> None:
        self.agents[uav] = agent
        self.down.pop(uav, None)
        if restarted:
            lost = self.before_kill.pop(uav, set()) - set(agent.brain.records)
            if lost:
                self.verdict.add("record_lost", uav=uav, records=sorted(lost)[:10], lost=len(lost))
        self._refresh(uav, agent)

    def stepped(self, agent: Agent) -> None:
        uav = agent.cfg.uav
        if self.agents.get(uav) is agent:
            self._refresh(uav, agent)
            if self.coverage_stop is not None:
                self._stop_step(uav, agent)
            self._liveness_step(agent)

    def handling(self, agent: Agent, msg: Received) -> None:
        uav = agent.cfg.uav
        body = msg.body
        to = body.dst if body.broadcast else uav  # a broadcast was sent once, to EVERYONE
        if (msg.src, to, body.kind, _wire(body)) not in self._sent:
            self.verdict.add(
                "forged", uav=uav, src=msg.src, kind=body.kind, t=round(agent.clock.mission(), 3)
            )
        key = (uav, msg.src, msg.epoch, msg.channel, msg.seq)
        if key in self.handled:
            self.verdict.add("replayed", uav=uav, src=msg.src, channel=msg.channel, seq=msg.seq)
        self.handled.add(key)

    def sent(self, agent: Agent, msg: BrainMessage) -> None:
        self._sent.add((msg.src, msg.dst, msg.kind, _wire(msg)))

    def faulted(self, fault: ProcessFault, what: str, now: float) -> None:
        uav = fault.uav
        agent = self.agents.get(uav)
        if what == "kill":
            self.down[uav] = "killed"
            if agent is not None:
                self.before_kill[uav] = set(agent.brain.records)
        elif what == "freeze":
            self.down[uav] = "frozen"
        elif what == "wake":
            self.down.pop(uav, None)
        if agent is not None:
            self._refresh(uav, agent)

    def exited(self, uav: int, agent: Agent) -> None:
        """`agent` returned from its run: it acts no more, so its region is no second owner of a
        cell a peer takes afterwards; the cells it held when it left still count as owned for
        liveness (a team that ends its own mission leaves one UAV after the other)."""
        if self.agents.get(uav) is agent:
            held = self.held.get(uav)
            if held is not None:
                self.left[uav] = held.copy()
            self.down[uav] = "exited"
            self._refresh(uav, agent)

    def reporting(self, now: float) -> None:
        """The final reports are asked for (at mission time `now`): judge liveness now."""
        v = self.verdict
        v.judged_at_s = round(now, 3)
        if self.heal_s is None:
            return
        problems = self._liveness_problems()
        for invariant, detail in problems.items():
            v.add(invariant, **detail)
        if problems:
            return
        # a team that ends its own mission searches on after the heal: its phase starts at the
        # later of the heal and its last stop
        start = max([self.heal_s, *self.stopped.values()])
        first, longest = convergence(self._history, start, now)
        if first is None:
            return
        v.converged_s = round(max(0.0, first - start), 3)
        v.reconverged_max_s = round(longest, 3)
        if v.converged_s > self.bound_s:
            v.add("orphaned", late_s=v.converged_s, bound_s=self.bound_s)
        if v.reconverged_max_s > self.bound_s:
            v.add("orphaned", late_s=v.reconverged_max_s, bound_s=self.bound_s, after="a new record")

    # -- safety: acting owners ------------------------------------------------------------------------
    def acting(self, uav: int, agent: Agent) -> bool:
        """Alive, running, not suspended, and not a woken process that has not looked at its clock."""
        if uav in self.down or agent.brain.suspended:
            return False
        watch = agent.watch
        if agent.brain.robust and watch.last_look is not None:
            return agent.clock.monotonic() - watch.last_look <= watch.freeze_gap_s
        return True

    def _refresh(self, uav: int, agent: Agent) -> None:
        old = self.held.get(uav)
        new = agent.brain.region if self.acting(uav, agent) else None
        if old is not None and new is not None and np.array_equal(old, new):
            return
        if old is not None:
            self.counts -= old
            del self.held[uav]
        if new is not None:
            self.held[uav] = np.array(new, dtype=np.int16)
            self.counts += self.held[uav]
            peak = int(self.counts.max())
            if peak > 1:
                self._double(uav, agent, peak)

    def _double(self, uav: int, agent: Agent, peak: int) -> None:
        v = self.verdict
        v.double_owned_max = max(v.double_owned_max, int((self.counts > 1).sum()))
        cells = [tuple(int(x) for x in c) for c in np.argwhere(self.counts > 1)[:5]]
        owners = sorted(u for u, r in self.held.items() if any(r[c] for c in cells))
        v.add(
            "double_ownership",
            t=round(agent.clock.mission(), 3),
            uav=uav,
            cells=cells,
            owners=owners,
            peak=peak,
        )

    # -- local termination -----------------------------------------------------------------------------
    def _stop_step(self, uav: int, agent: Agent) -> None:
        """`early_stop`: the first time a UAV holds a stop decision, the team-wide union of what every
        agent (every incarnation's brain, the dead ones' too) has sensed must already exceed
        `coverage_stop` (a decision reads only what was heard, so it can only lag the truth)."""
        term = agent.brain.termination
        if term is None or term.stop is None or uav in self.stopped:
            return
        now = agent.clock.mission()
        self.stopped[uav] = now
        union = np.zeros(self.grid, dtype=bool)
        for a in self.agents.values():
            union |= a.brain.inspected
        truth = float(union.mean())
        assert self.coverage_stop is not None
        if truth <= self.coverage_stop:
            self.verdict.add("early_stop", uav=uav, t=round(now, 3), truth=round(truth, 6), by=term.stop.by)

    # -- liveness ---------------------------------------------------------------------------------------
    def _live(self) -> list[tuple[int, Agent]]:
        return [(u, a) for u, a in sorted(self.agents.items()) if self.down.get(u) != "killed"]

    def owned(self) -> np.ndarray:
        """Owners per cell: the acting ones, and the UAVs that left the mission with what they held."""
        return sum(self.left.values(), self.counts)

    def _liveness_problems(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        live = self._live()
        owned = self.owned()
        if int((owned == 0).sum()) or int((self.counts > 1).sum()):
            out["orphaned"] = {
                "cells_unowned": int((owned == 0).sum()),
                "cells_doubled": int((self.counts > 1).sum()),
            }
        stuck = [u for u, a in live if a.brain.suspended]
        if stuck:
            out["suspended"] = {"uavs": stuck}
        searching = [u for u, a in live if self.coverage_stop is not None and u not in self.stopped]
        if searching:
            out["never_stopped"] = {"uavs": searching}
        if self.dsf:
            missing: dict[int, int] = {}
            for group in components(live):
                team = set().union(*(a.brain.flooded.keys() for _, a in group))
                missing.update({u: len(team - a.brain.flooded.keys()) for u, a in group})
            short = {u: n for u, n in missing.items() if n}
            if short:
                out["dsf_incomplete"] = {"missing": short}
        return out

    def _liveness_step(self, agent: Agent) -> None:
        now = agent.clock.mission()
        if self.heal_s is None or now < self.heal_s:
            return
        converged = not self._liveness_problems()
        if not self._history or self._history[-1][1] != converged:
            self._history.append((now, converged))


def convergence(history: list[tuple[float, bool]], start: float, end: float) -> tuple[float | None, float]:
    """From the changes of the liveness conditions (mission time, all hold), in the order they
    happened: when they first held from `start` on (None: never), and the longest time they then
    stopped holding before holding again (an episode still open at `end` lasts until `end`).

    Order, not time, says which change came after which: each change is stamped by the clock of
    the agent whose step made it, and two incarnations' mission clocks differ in their last bits
    (origins set at different moments), so a later change can carry a time 1e-14 s earlier."""
    n, held = 0, False  # the state at `start` (before the first step after the heal nothing was checked)
    while n < len(history) and history[n][0] <= start:
        held = history[n][1]
        n += 1
    later = history[n:]
    if held:
        first, rest = start, later
    else:
        j = next((j for j, (_, ok) in enumerate(later) if ok), None)
        if j is None:
            return None, 0.0
        first, rest = later[j][0], later[j + 1 :]
    longest, since = 0.0, None
    for t, ok in rest:
        if not ok and since is None:
            since = t
        elif ok and since is not None:
            longest, since = max(longest, t - since), None
    if since is not None:
        longest = max(longest, end - since)
    return first, longest


def _wire(msg: Any) -> bytes:
    return bytes(msgpack.packb(msg.to_wire(), use_bin_type=True))


def components(live: list[tuple[int, Agent]]) -> list[list[tuple[int, Agent]]]:
    """The connected components of the live agents' communication graph (an edge when either
    agent has the other among its neighbours)."""
    parent = {u: u for u, _ in live}

    def root(u: int) -> int:
        while parent[u] != u:
            parent[u] = parent[parent[u]]
            u = parent[u]
        return u

    for u, a in live:
        for v in a.brain.neighbours:
            if v in parent:
                parent[root(u)] = root(v)
    groups: dict[int, list[tuple[int, Agent]]] = {}
    for u, a in live:
        groups.setdefault(root(u), []).append((u, a))
    return list(groups.values())

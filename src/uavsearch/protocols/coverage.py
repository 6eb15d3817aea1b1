"""The team's coverage, estimated by each UAV from what it heard, and a stop decision the team
reaches by itself (`SearchParams.termination = "local"`; the paper's T_end, `"oracle"`, reads the
team-wide inspection union, which no UAV of a deployed team has).

The estimate: a state-based CRDT (Shapiro et al.). Every UAV j keeps its *inspection log*: the cells
it sensed, each once, in the order it first sensed them; only j appends to it. Every UAV holds a
copy of every log (its own included) that is a prefix of it, and a merge keeps the longer prefix: a
join (commutative, associative, idempotent), so copies converge under any loss, duplication,
reordering or partition once the network carries gossip again. A UAV's estimate is the share of
the grid in the union of the copies it holds. Every entry of every copy is a cell its UAV really
sensed, so **every estimate is at most the true team coverage**, at every moment, whatever the
network did: the stop predicate "estimate > coverage_stop" is monotone, and a UAV that decides on
its own estimate never stops before the team-wide union crossed (CALM: monotone predicates need
no coordination).

Gossip (Demers et al. anti-entropy, push with digests): every `gossip_s` mission seconds a UAV
sends each peer it hears (`Port.reachable`) a `CoverageGossip` with its digest (the length of
every copy it holds) and, for each log where that peer's last digest heard is shorter (0 before
any), the entries from there on (at most `max_entries` a message; the rest goes next time). A
suffix that would leave a gap is not merged (the next digest asks again). Entries are flat cell
indices (row * n + column).

The decision is sticky and spreads, like ROSBuzz's gossiped barrier: a UAV whose estimate crosses
decides (mission time, its index); a gossip carries the earliest decision its sender knows; a UAV
that learns of one takes it. The host stops the UAV at the first decision it holds (`TeamStop`,
once) and keeps gossiping while it drains, so a UAV cut off at the time learns it later, or crosses
on its own estimate. A decision learnt is as safe as one made: its maker's estimate had crossed.

A restarted UAV rebuilds its own log from the records its journal kept (its own, in sequence
order). If the journal lost the log's last entries after a peer had copied them, that peer's copy
and the new log disagree from there on: every entry is still a cell the UAV sensed, so no estimate
exceeds the truth; some cells are only counted later than they could be.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import ClassVar

import numpy as np

from uavsearch.protocols.messages import BrainMessage, Cell, CoverageGossip
from uavsearch.protocols.notices import TeamStop
from uavsearch.protocols.port import Composed, Port

Decision = tuple[float, int]  # (mission time, the UAV whose estimate crossed)


class CoverageLogs:
    """The CRDT: a copy of every UAV's inspection log, and their union (see the module docstring)."""

    def __init__(self, team_size: int, cells: int) -> None:
        self.logs: list[list[int]] = [[] for _ in range(team_size)]
        self.known = np.zeros(cells, dtype=bool)  # the union of every copy
        self.count = 0
        self._cells = [set[int]() for _ in range(team_size)]  # the cells of each copy

    @property
    def cells(self) -> int:
        return int(self.known.size)

    def lengths(self) -> tuple[int, ...]:
        return tuple(len(log) for log in self.logs)

    def estimate(self) -> float:
        return self.count / self.cells

    def append(self, uav: int, cell: int) -> bool:
        """UAV `uav` (this one) sensed `cell`: a new entry of its log if it is new there."""
        if cell in self._cells[uav]:
            return False
        self._add(uav, cell)
        return True

    def _add(self, uav: int, cell: int) -> None:
        self.logs[uav].append(cell)
        self._cells[uav].add(cell)
        if not self.known[cell]:
            self.known[cell] = True
            self.count += 1

    def merge(self, uav: int, start: int, entries: Iterable[int]) -> int:
        """A copy of `uav`'s log from entry `start` on; merged if it leaves no gap. Returns how many
        entries were new."""
        log = self.logs[uav]
        if start > len(log):
            return 0
        new = 0
        for i, cell in enumerate(entries, start):
            if i >= len(log):
                self._add(uav, int(cell))
                new += 1
        return new

    def suffixes(
        self, behind: tuple[int, ...], max_entries: int, logs: Iterable[int] | None = None
    ) -> list[tuple[int, int, tuple[int, ...]]]:
        """The entries of `logs` (default: every log) a holder of `behind` (its digest) lacks, at
        most `max_entries` in all."""
        out = []
        left = max_entries
        for uav in range(len(self.logs)) if logs is None else sorted(logs):
            log = self.logs[uav]
            have = behind[uav] if uav < len(behind) else 0
            if have < len(log) and left > 0:
                part = tuple(log[have : have + left])
                out.append((uav, have, part))
                left -= len(part)
        return out


class Termination(Composed):
    """One UAV's coverage estimate, gossip and stop decision (see the module docstring). Nothing of
    it is journalled (`Composed.state` stays empty): a restarted UAV rebuilds its own log from its
    records (`rebuild`) and hears the rest again."""

    kinds: ClassVar[tuple[type[BrainMessage], ...]] = (CoverageGossip,)

    def __init__(self, port: Port, gossip_s: float, max_entries: int = 2048) -> None:
        if gossip_s <= 0:
            raise ValueError(f"gossip_s must be > 0, got {gossip_s}")
        self.port = port
        self.gossip_s = gossip_s
        self.max_entries = max_entries
        m, n = port.params.grid_size
        self.n = n
        self.crdt = CoverageLogs(port.team_size, m * n)
        self.heard: dict[int, tuple[int, ...]] = {}  # peer -> its last digest
        self.before: dict[int, tuple[int, ...]] = {}  # peer -> the digest it sent before that
        self._told: dict[int, tuple[tuple[int, ...], Decision | None]] = {}  # peer -> what it was last sent
        self.decision: Decision | None = None
        self.stop: TeamStop | None = None
        self._next = gossip_s

    @property
    def estimate(self) -> float:
        return self.crdt.estimate()

    # -- inputs ---------------------------------------------------------------------------------
    def sensed(self, cell: Cell, now: float | None = None) -> None:
        """This UAV sensed `cell` at mission time `now` (default: the latest its host gave), every
        sensing action, as the oracle counts it."""
        if self.crdt.append(self.port.uav, cell[0] * self.n + cell[1]):
            self._check(now)

    def handle(self, msg: BrainMessage, now: float) -> list[BrainMessage]:
        assert isinstance(msg, CoverageGossip)
        if msg.src in self.heard:
            self.before[msg.src] = self.heard[msg.src]
        self.heard[msg.src] = msg.lengths
        for uav, start, entries in msg.suffixes:
            self.crdt.merge(uav, start, entries)
        if msg.stop is not None:
            self._learn(msg.stop)
        self._check()
        return []

    def _check(self, now: float | None = None) -> None:
        if self.decision is None and self.crdt.estimate() > self.port.params.coverage_stop:
            self._learn((self.port.now if now is None else max(now, self.port.now), self.port.uav))

    def _learn(self, decision: Decision) -> None:
        if self.decision is None or decision < self.decision:
            self.decision = decision
        if self.stop is None:
            self.stop = TeamStop(decision[1], decision[0], self.crdt.estimate())
            self.port.notify(self.stop)

    # -- gossip ---------------------------------------------------------------------------------
    def next_deadline(self) -> float | None:
        return self._next

    def on_timer(self, now: float) -> list[BrainMessage]:
        if now < self._next:
            return []
        self._next = now + self.gossip_s
        return self.gossip()

    def gossip(self) -> list[BrainMessage]:
        """One gossip to every peer this UAV hears at all (`Port.reachable`: beacons heard, within
        d_com or not): termination needs team-wide news, and the paper's d_com neighbourhood, which
        decides who coordinates cells and records, would leave UAVs that search far apart unaware
        of each other's coverage for good."""
        lengths = self.crdt.lengths()
        out: list[BrainMessage] = []
        for peer in sorted(self.port.reachable | set(self.port.neighbours)):
            news = self.crdt.suffixes(self.heard.get(peer, ()), self.max_entries, self._relayed(peer))
            told = (lengths, self.decision)
            if not news and self._told.get(peer) == told and self.heard.get(peer) == lengths:
                continue  # nothing it lacks, nothing new to say, and it holds all we hold
            self._told[peer] = told
            body = {"lengths": lengths, "suffixes": tuple(news), "stop": self.decision}
            out.append(CoverageGossip(src=self.port.uav, dst=peer, **body))
        return out

    def _relayed(self, peer: int) -> set[int]:
        """The logs whose missing entries go to `peer`: this UAV's own, and another UAV's only
        while `peer` is not learning it by itself (its last two digests show no growth of that
        log: it does not hear that UAV, or not yet). Without this rule every UAV would forward every
        log to every peer, a K-fold copy of the news under ideal delivery."""
        now, before = self.heard.get(peer), self.before.get(peer)
        logs = {self.port.uav}
        if now is None:
            return logs
        for uav in range(len(now)):
            if uav != peer and (before is None or now[uav] <= before[uav]):
                logs.add(uav)
        return logs

    # -- a UAV with nothing left in its region ---------------------------------------------------
    def unknown(self) -> np.ndarray:
        """The grid's cells nobody this UAV heard of has inspected (m x n booleans, a view)."""
        return ~self.crdt.known.reshape(-1, self.n)

    def nearest_unknown(self, position: tuple[float, float]) -> Cell | None:
        """The unknown cell nearest to `position` (ties: the first in row-major order), or None."""
        free = np.flatnonzero(~self.crdt.known)
        if free.size == 0:
            return None
        i, j = np.divmod(free, self.n)
        k = int(np.argmin((i - position[0]) ** 2 + (j - position[1]) ** 2))
        return (int(i[k]), int(j[k]))

    # -- a restarted UAV ------------------------------------------------------------------------
    def rebuild(self, own_cells: Iterable[Cell]) -> None:
        """Its own log from the cells of its journalled records, in sequence order."""
        for cell in own_cells:
            self.crdt.append(self.port.uav, cell[0] * self.n + cell[1])
        self._check()

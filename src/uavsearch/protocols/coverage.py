"""The team's coverage, estimated by each UAV from what it heard, and a stop decision the team
reaches by itself (`SearchParams.termination = "local"`; the paper's T_end, `"oracle"`, reads the
team-wide inspection union, which no UAV of a deployed team has).

The estimate: a state-based CRDT (Shapiro et al.), per-UAV inspected-cell bitsets merged by OR.
Every UAV j keeps its *log*, the cells it sensed; only j adds to it. Every UAV holds a copy of
every log (its own included), a subset of it; a merge is the union (commutative, associative,
idempotent), so copies converge under any loss, duplication, reordering or partition once the
network carries gossip again. A UAV's estimate is the share of the grid in the union of the copies
it holds. Every cell of every copy is a cell its UAV really sensed, so **every estimate is at most
the true team coverage**, at every moment, whatever the network did: the stop predicate
"estimate > coverage_stop" is monotone, and a UAV that decides on its own estimate never stops
before the team-wide union crossed (CALM: monotone predicates need no coordination).

Gossip: deltas (Almeida et al.'s delta-state CRDTs) broadcast once to every UAV that hears them, and
anti-entropy (Demers et al.) only where a UAV lacks something. Every `gossip_s` mission seconds a UAV
broadcasts one `CoverageGossip`, and only when it has something to say:

- its *batch*: the cells it sensed since its last batch, as a box and its bitmap (`CellBox`), with
  the batch's number (the gossip period it goes out in; a restarted UAV sends its first in the
  period after its first timer's, so no two incarnations send one number) and the number of the
  batch before it. A receiver holds an origin's log *up to* batch b when it holds every batch up
  to b; a batch whose predecessor it lacks is merged all the same (its cells are true) but leaves
  a *gap*;
- `want`, the UAVs whose log it holds with a gap, with its `digest` (up to which batch it holds
  every log). Any UAV that holds more of such a log answers at its next period with the whole
  copy it holds (`full`), unless it heard another UAV answer with as much first;
- its `digest` now and then (after `digest_every` periods in which some peer was not heard), so
  that a UAV that never hears an origin (out of its radio range) gets its log from those that do:
  a peer whose digest still lacks, a whole digest period later, what this UAV held when that
  peer's digest before came, gets the copy;
- the decision, while a peer it heard since its last telling did not show it.

Under ideal delivery every UAV hears every batch: no gap, no want, no answer, and the digests are
rare, so the gossip costs little more than each sensed cell's bit, once.

The decision is sticky and spreads, like ROSBuzz's gossiped barrier: a UAV whose estimate crosses
decides (mission time, its index); a gossip carries the earliest decision its sender knows; a UAV
that learns of one takes it, and says so at once. The host stops the UAV at the first decision it
holds (`TeamStop`, once) and keeps gossiping while it drains, so a UAV cut off at the time learns
it later, or crosses on its own estimate. A decision learnt is as safe as one made: its maker's
estimate had crossed.

A restarted UAV rebuilds its own log from the records its journal kept (its own) and broadcasts
that whole copy first. If the journal lost the last entries, the cells they named are counted only
when sensed again or heard from a peer's copy: no estimate exceeds the truth.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import ClassVar

import numpy as np

from uavsearch.protocols.messages import EVERYONE, BrainMessage, Cell, CellBox, CoverageGossip
from uavsearch.protocols.notices import TeamStop
from uavsearch.protocols.port import Composed, Port

Decision = tuple[float, int]  # (mission time, the UAV whose estimate crossed)


def encode_box(mask: np.ndarray) -> CellBox | None:
    """The cells of a boolean grid as the box that bounds them and its bitmap; None if none."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    r0, r1, c0, c1 = int(rows[0]), int(rows[-1]), int(cols[0]), int(cols[-1])
    sub = mask[r0 : r1 + 1, c0 : c1 + 1]
    bits = np.packbits(sub.ravel(), bitorder="little").tobytes()
    return (r0, c0, r1 - r0 + 1, c1 - c0 + 1, bits)


def box_cells(box: CellBox) -> np.ndarray:
    """The box's cells as a boolean array of its own shape."""
    _, _, h, w, bits = box
    flat = np.unpackbits(np.frombuffer(bits, dtype=np.uint8), count=h * w, bitorder="little")
    return flat.reshape(h, w).astype(bool)


def box_fits(box: CellBox, grid: tuple[int, int]) -> bool:
    r, c, h, w, _ = box
    return r + h <= grid[0] and c + w <= grid[1]


class CoverageLogs:
    """The CRDT: this UAV's copy of every UAV's log, and their union (see the module docstring)."""

    def __init__(self, team_size: int, grid: tuple[int, int]) -> None:
        self.logs = np.zeros((team_size, *grid), dtype=bool)
        self.known = np.zeros(grid, dtype=bool)  # the union of every copy
        self.count = 0

    @property
    def cells(self) -> int:
        return int(self.known.size)

    def estimate(self) -> float:
        return self.count / self.cells

    def add(self, uav: int, cell: Cell) -> bool:
        """`uav` sensed `cell`: True if it is new in that UAV's copy."""
        if self.logs[uav][cell]:
            return False
        self.logs[uav][cell] = True
        if not self.known[cell]:
            self.known[cell] = True
            self.count += 1
        return True

    def merge(self, uav: int, box: CellBox) -> None:
        """Cells of `uav`'s log, heard."""
        r, c, h, w, _ = box
        cells = box_cells(box)
        self.logs[uav][r : r + h, c : c + w] |= cells
        known = self.known[r : r + h, c : c + w]
        self.count += int((cells & ~known).sum())
        known |= cells


class Termination(Composed):
    """One UAV's coverage estimate, gossip and stop decision (see the module docstring). Nothing of
    it is journalled (`Composed.state` stays empty): a restarted UAV rebuilds its own log from its
    records (`rebuild`) and hears the rest again."""

    kinds: ClassVar[tuple[type[BrainMessage], ...]] = (CoverageGossip,)

    def __init__(
        self, port: Port, gossip_s: float, digest_every: int = 3, answer_bytes: int = 24_000
    ) -> None:
        if gossip_s <= 0:
            raise ValueError(f"gossip_s must be > 0, got {gossip_s}")
        self.port = port
        self.gossip_s = gossip_s
        self.digest_every = digest_every
        self.answer_bytes = answer_bytes  # the copies one gossip answers with, at most (one at least)
        team, me = port.team_size, port.uav
        self.me = me
        self.grid = port.params.grid_size
        self.crdt = CoverageLogs(team, self.grid)
        self.upto = [-1] * team  # per origin: every batch up to this one is held (own: the last sent)
        self.beyond: list[dict[int, int]] = [{} for _ in range(team)]  # per origin: batch -> prev, past a gap
        self.fresh = np.zeros(self.grid, dtype=bool)  # own cells sensed since the last batch
        self.restored = False  # rebuilt from the journal: the whole own copy goes out first
        self._renumbered = False  # (restored) its batch numbers start past its predecessors' (`_renumber`)
        self.heard_at: dict[int, float] = {}  # peer -> mission time of its last gossip heard
        self.held_then: dict[int, tuple[int, ...]] = {}  # peer -> `upto` when its last digest came
        self.answers: set[int] = set()  # origins whose copy goes out at the next period
        self.gap_opened = False  # a gap opened since the last digest
        self._turn = 0
        self.digest_at = -np.inf  # mission time of the last digest sent
        self.shown_stop: set[int] = set()  # peers whose gossip carried a decision
        self.told_at: float | None = None  # mission time of the last gossip with the decision
        self.decision: Decision | None = None
        self.stop: TeamStop | None = None
        self._next = gossip_s * (1.0 + me / max(team, 1))  # periods staggered across the team

    @property
    def estimate(self) -> float:
        return self.crdt.estimate()

    # -- inputs ---------------------------------------------------------------------------------
    def sensed(self, cell: Cell, now: float | None = None) -> None:
        """This UAV sensed `cell` at mission time `now` (default: the latest its host gave), every
        sensing action, as the oracle counts it."""
        if self.crdt.add(self.me, cell):
            self.fresh[cell] = True
            self._check(now)

    def handle(self, msg: BrainMessage, now: float) -> list[BrainMessage]:
        assert isinstance(msg, CoverageGossip)
        src = msg.src
        self.heard_at[src] = now
        if msg.batch is not None:
            seq, prev, box = msg.batch
            self.crdt.merge(src, box)
            if prev <= self.upto[src]:
                self._cover(src, seq)
            elif seq > self.upto[src]:
                self.beyond[src][seq] = prev
                self.gap_opened = True
        for origin, upto, box in msg.full:
            self.crdt.merge(origin, box)
            if origin != self.me:
                self._cover(origin, upto)
            if upto >= self.upto[origin]:
                self.answers.discard(origin)  # someone answered with as much as this UAV would
        if msg.stop is not None:
            self.shown_stop.add(src)
            self._learn(msg.stop)
        else:  # it does not know (a restarted UAV forgot it): it is told again
            self.shown_stop.discard(src)
            if msg.want or msg.digest is not None:
                self._asked(src, msg.want, msg.digest)
        self._check()
        return []

    def _cover(self, origin: int, upto: int) -> None:
        """Every batch of `origin` up to `upto` is held now; so are those past a gap it closes."""
        self.upto[origin] = max(self.upto[origin], upto)
        beyond = self.beyond[origin]
        moved = True
        while moved:
            moved = False
            for seq, prev in sorted(beyond.items()):
                if seq <= self.upto[origin] or prev <= self.upto[origin]:
                    self.upto[origin] = max(self.upto[origin], seq)
                    del beyond[seq]
                    moved = True

    def _asked(self, peer: int, want: tuple[int, ...], digest: tuple[int, ...] | None) -> None:
        """A peer's want and digest: the copies it lacks that this UAV holds go out next period."""
        if self.decision is not None:
            return
        team = len(self.upto)
        for origin in want:
            if origin < team and self.upto[origin] > (digest[origin] if digest else -1):
                self.answers.add(origin)
        if digest is None:
            return
        then = self.held_then.get(peer)
        if then is not None:  # still lacking, a digest period later, what this UAV held then
            self.answers.update(o for o in range(team) if o != peer and digest[o] < then[o])
        self.held_then[peer] = tuple(self.upto)

    def _check(self, now: float | None = None) -> None:
        if self.decision is None and self.crdt.estimate() > self.port.params.coverage_stop:
            self._learn((self.port.now if now is None else max(now, self.port.now), self.me))

    def _learn(self, decision: Decision) -> None:
        if self.decision is None or decision < self.decision:
            if self.decision is None:
                self._next = min(self._next, self.port.now)  # say so at once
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
        if self.restored and self.decision is None and not self._renumbered:
            self._renumber(now)
            return []
        self._next = now + self.gossip_s
        msg = self.gossip(now)
        return [] if msg is None else [msg]

    def gossip(self, now: float) -> CoverageGossip | None:
        """This period's broadcast (see the module docstring), or None when there is nothing to say."""
        if self.decision is not None:
            return self._tell(now)
        me, team = self.me, len(self.upto)
        seq = max(int(now // self.gossip_s), self.upto[me] + 1)
        batch = None
        full: list[tuple[int, int, CellBox]] = []
        if self.restored:  # the whole own copy, as the first batch of this incarnation
            self.restored = False
            box = encode_box(self.crdt.logs[me])
            if box is not None:
                full.append((me, seq, box))
                self.upto[me] = seq
            self.fresh[:] = False
        elif (box := encode_box(self.fresh)) is not None:
            batch = (seq, self.upto[me], box)
            self.upto[me] = seq
            self.fresh[:] = False
        budget = self.answer_bytes  # a gossip stays well inside the wire's frame limit
        for origin in sorted(self.answers, key=lambda o: (o - self._turn) % team):
            if (box := encode_box(self.crdt.logs[origin])) is None:
                self.answers.discard(origin)
                continue
            if full and len(box[4]) > budget:
                break  # the rest next period
            self.answers.discard(origin)
            full.append((origin, self.upto[origin], box))
            budget -= len(box[4])
        self._turn += 1  # whose copy goes first rotates, so no origin waits behind the others
        span = self.digest_every * self.gossip_s
        due = now - self.digest_at >= span
        quiet = any(now - self.heard_at.get(p, -np.inf) >= span for p in range(team) if p != me)
        want = tuple(o for o in range(team) if self.beyond[o]) if due or self.gap_opened else ()
        digest = None
        if want or (quiet and due):
            digest = tuple(self.upto)
            self.digest_at, self.gap_opened = now, False
        if batch is None and not full and digest is None:
            return None
        return CoverageGossip(src=me, dst=EVERYONE, batch=batch, full=tuple(full), digest=digest, want=want)

    def _tell(self, now: float) -> CoverageGossip | None:
        """After the decision: only the decision, when a peer heard since the last telling (or
        nobody yet) did not show it."""
        if self.told_at is not None and not any(
            t > self.told_at and p not in self.shown_stop for p, t in self.heard_at.items()
        ):
            return None
        self.told_at = now
        return CoverageGossip(src=self.me, dst=EVERYONE, stop=self.decision)

    # -- a UAV with nothing left in its region ---------------------------------------------------
    def unknown(self) -> np.ndarray:
        """The grid's cells nobody this UAV heard of has inspected (m x n booleans)."""
        return ~self.crdt.known

    def nearest_unknown(self, position: tuple[float, float]) -> Cell | None:
        """The unknown cell nearest to `position` (ties: the first in row-major order), or None."""
        free = np.flatnonzero(~self.crdt.known)
        if free.size == 0:
            return None
        i, j = np.divmod(free, self.grid[1])
        k = int(np.argmin((i - position[0]) ** 2 + (j - position[1]) ** 2))
        return (int(i[k]), int(j[k]))

    # -- a restarted UAV ------------------------------------------------------------------------
    def _renumber(self, now: float) -> None:
        """A restarted UAV's first timer (`now`, at or after its restart): its predecessors numbered
        their batches by the gossip periods they sent them in, none later than this one. Its own first
        batch goes out in the next period, numbered past them, and every later one in a period of
        its own: no two incarnations send one batch number. (The first batch went out at once, and in
        the restart's period it took the predecessor's last number, with other cells: a peer that
        held that number for the first copy never asked for the second, whose gossip a loss took.)"""
        period = int(now // self.gossip_s)
        self.upto[self.me] = max(self.upto[self.me], period)
        self._next = (period + 1 + self.me / max(len(self.upto), 1)) * self.gossip_s
        self._renumbered = True

    def rebuild(self, own_cells: Iterable[Cell]) -> None:
        """Its own log from the cells of its journalled records; the whole of it goes out first."""
        for cell in own_cells:
            self.crdt.add(self.me, (int(cell[0]), int(cell[1])))
        self.restored = True
        self._check()

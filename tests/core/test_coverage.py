"""Local termination (`uavsearch.protocols.coverage`): the inspection-log CRDT, its gossip and the
sticky stop decision. The property that matters: under any loss, duplication, reordering and
partition, no UAV's estimate exceeds the true team coverage, so no UAV stops before the team-wide
union crossed; after the network heals, every estimate reaches the truth and every UAV stops."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from uavsearch.brain import Brain
from uavsearch.brain.protocols import gossip_problem
from uavsearch.methods import get_method
from uavsearch.model.params import SearchParams
from uavsearch.protocols.coverage import CoverageLogs, Termination, box_cells, box_fits, encode_box
from uavsearch.protocols.messages import EVERYONE, CoverageGossip
from uavsearch.protocols.notices import TeamStop
from uavsearch.sim.scenes import generate_scene
from uavsearch.transport.wire import Rejection, decode, encode_message

GRID = (5, 6)


@dataclass
class FakePort:
    """What `Termination` reads of its brain."""

    uav: int
    team_size: int
    params: SearchParams
    neighbours: dict[int, tuple[float, float]] = field(default_factory=dict)
    reachable: set[int] = field(default_factory=set)
    now: float = 0.0
    notices: list[object] = field(default_factory=list)

    def notify(self, notice: object) -> None:
        self.notices.append(notice)


def test_a_box_holds_exactly_its_cells_and_merging_twice_changes_nothing() -> None:
    mask = np.zeros(GRID, dtype=bool)
    assert encode_box(mask) is None
    mask[1, 2] = mask[3, 4] = mask[3, 2] = True
    box = encode_box(mask)
    assert box is not None and box[:4] == (1, 2, 3, 3) and len(box[4]) == 2  # 9 bits
    back = np.zeros(GRID, dtype=bool)
    back[1:4, 2:5] = box_cells(box)
    assert (back == mask).all() and box_fits(box, GRID) and not box_fits(box, (3, 6))
    logs = CoverageLogs(2, GRID)
    logs.merge(1, box)
    logs.merge(1, box)
    assert logs.count == 3 and (logs.logs[1] == mask).all() and not logs.logs[0].any()
    assert logs.add(0, (1, 2)) and not logs.add(0, (1, 2))  # a cell enters a log once
    assert logs.count == 3  # (1, 2) was in the union already


def _box(*cells: tuple[int, int]) -> tuple[int, int, int, int, bytes]:
    mask = np.zeros(GRID, dtype=bool)
    for c in cells:
        mask[c] = True
    box = encode_box(mask)
    assert box is not None
    return box


@dataclass
class _Raw:
    """A body as a peer might send it: any wire form under the coverage kind."""

    wire: dict[str, object]
    kind: str = "coverage"

    def to_wire(self) -> dict[str, object]:
        return self.wire


def test_a_gossip_round_trips_the_wire_and_a_bad_one_is_named() -> None:
    msg = CoverageGossip(
        src=1, dst=EVERYONE, batch=(4, 1, _box((0, 3), (4, 5))), full=((0, 2, _box((1, 1))),),
        digest=(2, 4), want=(0,), stop=(12.5, 1),
    )  # fmt: skip
    data = encode_message(mission="m", channel="coverage", src=1, dst=None, seq=1, epoch=1, body=msg)
    out = decode(data)
    assert not isinstance(out, Rejection) and out.body == msg
    assert gossip_problem(msg, GRID, 2) is None
    assert gossip_problem(msg, GRID, 3) == "bad_coverage_gossip"  # a digest of another team
    far = msg.model_copy(update={"batch": (4, 1, (4, 5, 2, 1, b"\x03"))})
    assert gossip_problem(far, GRID, 2) == "bad_coverage_gossip"  # off the grid
    for bad_body in (
        {"b": [4, 3, 0, 0, 2, 2, b"\x0f\x00"]},  # two bytes for four bits
        {"b": [4, 6, 0, 0, 1, 1, b"\x01"]},  # a prev before -1
        {"f": [[0, 1, 0, 0, 1]]},  # a box without bits
    ):
        raw = _Raw(bad_body)  # type: ignore[arg-type]
        data = encode_message(mission="m", channel="coverage", src=1, dst=None, seq=1, epoch=1, body=raw)
        refused = decode(data)
        assert isinstance(refused, Rejection) and refused.reason == "bad_body", bad_body


class GossipTeam(RuleBasedStateMachine):
    """K UAVs sense cells and broadcast gossip over a network that loses, duplicates, reorders and
    partitions, and restarts UAVs from their journals; the truth is the union of what they sensed."""

    @initialize(k=st.integers(2, 4), stop=st.sampled_from([0.3, 0.5, 0.8]))
    def setup(self, k: int, stop: float) -> None:
        self.params = SearchParams(
            grid_size=GRID, n_targets=1, coverage_stop=stop, termination="local", gossip_s=1.0
        )
        self.ports = [FakePort(u, k, self.params) for u in range(k)]
        self.terms = [Termination(p, self.params.gossip_s) for p in self.ports]
        self.k, self.stop, self.now = k, stop, 0.0
        self.truth = np.zeros(GRID, dtype=bool)
        self.own = [set[tuple[int, int]]() for _ in range(k)]  # what each journal kept
        self.crossed_at: float | None = None
        self.inflight: list[tuple[CoverageGossip, int]] = []
        self.groups = [0] * k

    @rule(uav=st.integers(0, 3), i=st.integers(0, GRID[0] - 1), j=st.integers(0, GRID[1] - 1))
    def sense(self, uav: int, i: int, j: int) -> None:
        u = uav % self.k
        self.truth[i, j] = True
        self.own[u].add((i, j))
        if self.crossed_at is None and self.truth.mean() > self.stop:
            self.crossed_at = self.now
        self.terms[u].sensed((i, j))

    def _tick(self) -> None:
        for p, t in zip(self.ports, self.terms, strict=True):
            p.now = self.now
            deadline = t.next_deadline()
            if deadline is not None and deadline <= self.now:
                for m in t.on_timer(self.now):  # a broadcast: one copy to each UAV of its group
                    assert m.dst == EVERYONE
                    self.inflight += [
                        (m, q) for q in range(self.k) if q != p.uav and self.groups[q] == self.groups[p.uav]
                    ]

    @rule(dt=st.sampled_from([0.25, 1.0, 2.5]))
    def advance(self, dt: float) -> None:
        self.now += dt
        self._tick()

    @rule(pick=st.integers(0, 10_000), dup=st.booleans())
    def deliver(self, pick: int, dup: bool) -> None:
        if self.inflight:
            msg, dst = self.inflight[pick % len(self.inflight)]
            if not dup:
                self.inflight.remove((msg, dst))
            self.terms[dst].handle(msg, self.now)

    @rule(pick=st.integers(0, 10_000))
    def drop(self, pick: int) -> None:
        if self.inflight:
            self.inflight.pop(pick % len(self.inflight))

    @rule(groups=st.lists(st.integers(0, 1), min_size=4, max_size=4))
    def partition(self, groups: list[int]) -> None:
        self.groups = groups[: self.k]

    @rule(uav=st.integers(0, 3))
    def restart(self, uav: int) -> None:
        """Killed and restarted: it knows only its own cells (its journal's records) again."""
        u = uav % self.k
        port = self.ports[u]
        port.notices.clear()
        self.terms[u] = Termination(port, self.params.gossip_s)
        self.terms[u].rebuild(sorted(self.own[u]))

    @invariant()
    def no_estimate_exceeds_the_truth(self) -> None:
        for t in self.terms:
            assert t.estimate <= self.truth.mean() + 1e-12
            if t.decision is not None:  # nobody stops before the team-wide union crossed
                assert self.crossed_at is not None and t.decision[0] >= self.crossed_at
            stops = [n for n in t.port.notices if isinstance(n, TeamStop)]  # type: ignore[attr-defined]
            assert len(stops) <= 1

    def teardown(self) -> None:
        """The network heals: within 12 gossip periods of ideal delivery every UAV decides if the
        union crossed, and otherwise every estimate is the truth and nobody decided."""
        if not hasattr(self, "terms"):
            return
        self.groups = [0] * self.k
        self.inflight.clear()
        for _ in range(12):
            self.now += 1.0
            self._tick()
            while self.inflight:
                msg, dst = self.inflight.pop(0)
                self.terms[dst].handle(msg, self.now)
        crossed = self.truth.mean() > self.stop
        for t in self.terms:
            assert (t.decision is not None) == crossed
            assert crossed or t.estimate == self.truth.mean()


TestGossipTeam = GossipTeam.TestCase
TestGossipTeam.settings = settings(
    max_examples=150, stateful_step_count=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


def test_a_brain_with_local_termination_gossips_and_stops_by_itself() -> None:
    params = SearchParams(termination="local", coverage_stop=0.01)
    spec = generate_scene("A", 3, params).mission_spec(params)
    brains = [Brain(u, spec, get_method("proposed")) for u in range(len(spec.starts))]
    for b in brains:
        b.set_neighbours({o.uav: o.position for o in brains if o is not b}, now=0.0)
    stops: list[TeamStop] = []
    sense = brains[0].next_sense()
    while sense is not None and brains[0].termination.stop is None:  # type: ignore[union-attr]
        brains[0].observe(sense.cell, 0)
        sense = brains[0].next_sense()
    step = brains[0].on_timer(brains[0].params.gossip_s)
    stops += [n for n in step.notices if isinstance(n, TeamStop)]
    assert step.messages and all(isinstance(m, CoverageGossip) for m in step.messages)
    assert len(step.messages) == 1 and step.messages[0].dst == EVERYONE  # one broadcast for all
    for b in brains[1:]:
        stops += [n for n in b.handle(step.messages[0], 2.0).notices if isinstance(n, TeamStop)]
    assert {s.by for s in stops} == {0} and len(stops) == len(brains)  # made once, learnt once each


def test_the_paper_rule_sends_no_gossip() -> None:
    spec = generate_scene("A", 3, SearchParams()).mission_spec(SearchParams())
    b = Brain(0, spec, get_method("proposed"))
    assert b.termination is None and b.next_deadline() is None


def _fly_alone(brain: Brain, cycles: int) -> tuple[int, str]:
    """Sense and fly as the agent's loop does, hearing nobody; (sensing actions, how it ended)."""
    sensed = 0
    for _ in range(cycles):
        while (s := brain.next_sense()) is not None:
            brain.observe(s.cell, 0)
            sensed += 1
        if brain.termination is not None and brain.termination.stop is not None:
            return sensed, "stopped"
        act = brain.plan()
        if not hasattr(act, "target"):
            return sensed, "loiter"
        brain.arrived(act.target, act.heading)  # type: ignore[union-attr]
    return sensed, "cycles"


def test_a_uav_cut_off_with_its_region_exhausted_searches_on_until_its_estimate_crosses() -> None:
    """Its peers left or are out of range: under the paper's rule it would loiter with its region
    done; under the local rule it searches the cells nobody it heard of inspected, outside its region
    too, and stops on its own estimate. (Radio range left such UAVs loitering for good.)"""
    for stop_rule, ending in (("oracle", "loiter"), ("local", "stopped")):
        params = SearchParams(termination=stop_rule)
        spec = generate_scene("A", 5, params).mission_spec(params)
        brain = Brain(0, spec, get_method("proposed"))
        own = int(brain.region.sum())
        sensed, how = _fly_alone(brain, cycles=2000)
        assert how == ending, (stop_rule, how)
        if stop_rule == "local":
            assert brain.termination is not None and brain.termination.estimate > params.coverage_stop
            assert int(brain.inspected.sum()) > own  # it sensed beyond its region to get there
            assert int(brain.region.sum()) == own  # without taking any cell


def test_a_seek_ends_even_where_peers_records_marked_cells_inspected() -> None:
    """Cells a peer's records marked inspected (D_k) but whose sensing this UAV never heard of are
    still unknown to its estimate: the seek must sense them, or it flies to one and senses nothing,
    for ever (a stress mission under radio span without its virtual clock moving)."""
    params = SearchParams(termination="local")
    spec = generate_scene("A", 5, params).mission_spec(params)
    brain = Brain(0, spec, get_method("proposed"))
    brain.inspected[:, :] = ~brain.region  # every other cell reported by a peer's records
    sensed, how = _fly_alone(brain, cycles=3000)
    assert how == "stopped" and brain.termination is not None
    assert brain.termination.estimate > params.coverage_stop


def test_a_lost_batch_is_wanted_and_answered_with_the_whole_copy() -> None:
    """Under ideal delivery a UAV hears every batch and nobody answers; a batch lost leaves a gap
    its receiver names (`want`), and the origin answers with the whole copy it holds."""
    params = SearchParams(grid_size=GRID, n_targets=1, coverage_stop=0.9, termination="local", gossip_s=1.0)
    a, b = (Termination(FakePort(u, 2, params), 1.0) for u in (0, 1))

    def tick(t: Termination, now: float) -> CoverageGossip | None:
        t.port.now = now  # type: ignore[attr-defined]
        out = t.on_timer(now)
        assert len(out) <= 1
        return out[0] if out else None  # type: ignore[return-value]

    a.sensed((0, 0))
    lost = tick(a, 1.0)
    assert lost is not None and lost.batch is not None and lost.batch[:2] == (1, -1)
    a.sensed((2, 3))
    second = tick(a, 2.0)
    assert second is not None and second.batch is not None and second.batch[:2] == (2, 1)
    b.handle(second, 2.1)
    assert b.estimate == 1 / 30 and b.beyond[0] == {2: 1}  # merged, past a gap
    ask = tick(b, 2.5)
    assert ask is not None and ask.want == (0,) and ask.digest == (-1, -1) and ask.batch is None
    a.handle(ask, 2.6)
    answer = tick(a, 3.0)
    assert answer is not None and answer.batch is None and [f[:2] for f in answer.full] == [(0, 2)]
    b.handle(answer, 3.1)
    assert b.estimate == 2 / 30 and b.upto[0] == 2 and not b.beyond[0]
    assert tick(b, 3.5) is None and tick(a, 4.0) is None  # nothing left to say: silence


def test_a_uav_restarted_after_the_decision_is_told_it_again() -> None:
    """UAV 1 learnt the decision, then restarted from its journal, which keeps no decision: its next
    gossip carries none, so UAV 0 tells it again (found by review: it had been told once, for good)."""
    params = SearchParams(grid_size=GRID, n_targets=1, coverage_stop=0.5, termination="local", gossip_s=1.0)
    ports = [FakePort(u, 2, params) for u in range(2)]
    terms = [Termination(p, 1.0) for p in ports]
    own = [
        [(0, j) for j in range(6)] + [(1, j) for j in range(4)],
        [(3, j) for j in range(6)] + [(4, 0), (4, 1)],
    ]
    now = 0.0

    def periods(n: int) -> None:
        nonlocal now
        for _ in range(n):
            now += 1.0
            out = []
            for p, t in zip(ports, terms, strict=True):
                p.now = now
                out += [(m, 1 - p.uav) for m in t.on_timer(now)]
            for m, dst in out:
                terms[dst].handle(m, now)

    for u in range(2):
        for cell in own[u]:
            terms[u].sensed(cell)
    periods(5)
    assert all(t.decision is not None for t in terms)
    ports[1].notices.clear()
    terms[1] = Termination(ports[1], 1.0)
    terms[1].rebuild(own[1])
    periods(4)
    assert terms[1].decision == terms[0].decision
    assert [n for n in ports[1].notices if isinstance(n, TeamStop)]  # and it stops again


def test_two_incarnations_in_one_gossip_period_never_send_one_batch_number() -> None:
    """Found by `GossipTeam` on a fresh clone (no example database). UAV 0, restarted twice within
    one gossip period, sent its whole copy twice under batch number 16: first with cell (0, 0), then
    with (0, 0) and (0, 1). UAV 1 held "every batch of UAV 0 up to 16" from the first; the second was
    lost at the heal, and no digest showed UAV 1 lacking anything, so its estimate stayed 1/30."""
    team = GossipTeam()
    team.setup(k=2, stop=0.3)
    for _ in range(30):
        team.advance(dt=0.25)
    for dt in (2.5, 1.0, 2.5):
        team.advance(dt=dt)
    team.restart(uav=0)
    team.advance(dt=0.25)
    team.sense(uav=0, i=0, j=0)
    team.advance(dt=2.5)
    team.deliver(pick=214, dup=False)
    team.restart(uav=0)
    team.sense(uav=0, i=0, j=1)
    team.advance(dt=0.25)
    team.no_estimate_exceeds_the_truth()
    team.teardown()  # every estimate is the truth (2 of 30 cells) within 12 periods of the heal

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
from uavsearch.protocols.coverage import CoverageLogs, Termination
from uavsearch.protocols.messages import CoverageGossip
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


def test_a_copy_merges_only_without_a_gap_and_merging_twice_changes_nothing() -> None:
    logs = CoverageLogs(2, 30)
    assert logs.merge(1, 2, [7, 8]) == 0  # entries 0 and 1 are missing: not merged
    assert logs.merge(1, 0, [3, 4]) == 2
    assert logs.merge(1, 0, [3, 4, 5]) == 1 and logs.merge(1, 1, [4, 5]) == 0
    assert logs.lengths() == (0, 3) and logs.count == 3
    assert logs.append(0, 3) and not logs.append(0, 3)  # a cell enters its log once
    assert logs.count == 3  # cell 3 was in the union already
    assert logs.suffixes((0, 1), 10) == [(0, 0, (3,)), (1, 1, (4, 5))]
    assert logs.suffixes((0, 0), 2) == [(0, 0, (3,)), (1, 0, (3,))]  # at most 2 entries


@dataclass
class _Raw:
    """A body as a peer might send it: any wire form under the coverage kind."""

    wire: dict[str, object]
    kind: str = "coverage"

    def to_wire(self) -> dict[str, object]:
        return self.wire


def test_a_gossip_round_trips_the_wire_and_a_bad_one_is_named() -> None:
    msg = CoverageGossip(src=1, dst=0, lengths=(2, 1), suffixes=((0, 0, (3, 29)),), stop=(12.5, 1))
    data = encode_message(mission="m", channel="region", src=1, dst=0, seq=1, epoch=1, body=msg)
    out = decode(data)
    assert not isinstance(out, Rejection) and out.body == msg
    assert gossip_problem(msg, GRID, 2) is None
    assert gossip_problem(msg, GRID, 3) == "bad_coverage_gossip"  # a digest of another team
    far = msg.model_copy(update={"suffixes": ((0, 0, (30,)),)})
    assert gossip_problem(far, GRID, 2) == "bad_coverage_gossip"  # off the grid
    bad = encode_message(
        mission="m", channel="region", src=1, dst=0, seq=1, epoch=1, body=_Raw({"n": [1], "x": [[0, 0, 5]]})
    )
    refused = decode(bad)
    assert isinstance(refused, Rejection) and refused.reason == "bad_body"


class GossipTeam(RuleBasedStateMachine):
    """K UAVs sense cells and gossip over a network that loses, duplicates, reorders and partitions;
    the truth is the union of what they sensed."""

    @initialize(k=st.integers(2, 4), stop=st.sampled_from([0.3, 0.5, 0.8]))
    def setup(self, k: int, stop: float) -> None:
        params = SearchParams(
            grid_size=GRID, n_targets=1, coverage_stop=stop, termination="local", gossip_s=1.0
        )
        self.ports = [FakePort(u, k, params) for u in range(k)]
        self.terms = [Termination(p, params.gossip_s) for p in self.ports]
        self.k, self.stop, self.now = k, stop, 0.0
        self.truth = np.zeros(GRID, dtype=bool)
        self.crossed_at: float | None = None
        self.inflight: list[CoverageGossip] = []
        self.groups = [0] * k
        self._regroup()

    def _regroup(self) -> None:
        for p in self.ports:
            p.neighbours = {
                q.uav: (0.0, 0.0)
                for q in self.ports
                if q is not p and self.groups[q.uav] == self.groups[p.uav]
            }

    @rule(uav=st.integers(0, 3), i=st.integers(0, GRID[0] - 1), j=st.integers(0, GRID[1] - 1))
    def sense(self, uav: int, i: int, j: int) -> None:
        u = uav % self.k
        self.truth[i, j] = True
        if self.crossed_at is None and self.truth.mean() > self.stop:
            self.crossed_at = self.now
        self.terms[u].sensed((i, j))

    @rule(dt=st.sampled_from([0.25, 1.0, 2.5]))
    def advance(self, dt: float) -> None:
        self.now += dt
        for p, t in zip(self.ports, self.terms, strict=True):
            p.now = self.now
            deadline = t.next_deadline()
            if deadline is not None and deadline <= self.now:
                self.inflight += t.on_timer(self.now)

    @rule(pick=st.integers(0, 10_000), dup=st.booleans())
    def deliver(self, pick: int, dup: bool) -> None:
        if self.inflight:
            msg = self.inflight[pick % len(self.inflight)]
            if not dup:
                self.inflight.remove(msg)
            self.terms[msg.dst].handle(msg, self.now)

    @rule(pick=st.integers(0, 10_000))
    def drop(self, pick: int) -> None:
        if self.inflight:
            self.inflight.pop(pick % len(self.inflight))

    @rule(groups=st.lists(st.integers(0, 1), min_size=4, max_size=4))
    def partition(self, groups: list[int]) -> None:
        self.groups = groups[: self.k]
        self._regroup()

    @invariant()
    def no_estimate_exceeds_the_truth(self) -> None:
        for t in self.terms:
            assert t.estimate <= self.truth.mean() + 1e-12
            if t.decision is not None:  # nobody stops before the team-wide union crossed
                assert self.crossed_at is not None and t.decision[0] >= self.crossed_at
            stops = [n for n in t.port.notices if isinstance(n, TeamStop)]  # type: ignore[attr-defined]
            assert len(stops) <= 1

    def teardown(self) -> None:
        if not hasattr(self, "terms"):
            return
        self.groups = [0] * self.k
        self._regroup()
        for _ in range(8):  # heal: a few gossip periods of ideal delivery
            self.inflight.clear()
            self.now += 1.0
            for p, t in zip(self.ports, self.terms, strict=True):
                p.now = self.now
                self.inflight += t.on_timer(self.now)
            for msg in self.inflight:
                self.terms[msg.dst].handle(msg, self.now)
        for t in self.terms:
            assert t.estimate == self.truth.mean()
            assert (t.decision is not None) == (self.truth.mean() > self.stop)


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
    for m in step.messages:
        stops += [n for n in brains[m.dst].handle(m, 2.0).notices if isinstance(n, TeamStop)]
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

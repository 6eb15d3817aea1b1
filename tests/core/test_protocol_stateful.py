"""Three or four real brains over a fake network that delivers any in-flight message (reordering),
drops, duplicates, partitions, heals and advances a virtual clock (hypothesis stateful).

Invariants after every step, both protocols: no cell is owned by two brains, beliefs stay in [0, 1],
every brain's record set only grows. After a final reconnection and quiesce (everything delivered,
time advanced until no brain has a timer), for protocol "robust": no cell without an owner, and every
positive record held by every brain. The paper protocol fails that liveness check under loss (a
dropped grant orphans its cells), and a test shows it, so the check can fail.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    RuleBasedStateMachine,
    initialize,
    invariant,
    precondition,
    rule,
    run_state_machine_as_test,
)

from uavsearch.brain import Brain, RecordsFused, RegionChanged
from uavsearch.methods import get_method
from uavsearch.model.params import SearchParams
from uavsearch.protocols.messages import BrainMessage, RegionGrant
from uavsearch.sim.scenes import generate_scene

QUIESCE_STEPS = 3000


def make_team(protocol: str, seed: int, n: int) -> list[Brain]:
    # a low eps_d and a long l_max make requests frequent; the network, not d_com, decides who hears whom
    params = SearchParams(protocol=protocol, eps_d=0.02, l_max=40.0, grant_timeout_s=3.0)  # type: ignore[arg-type]
    spec = generate_scene("A", seed, params).mission_spec(params)
    spec = dataclasses.replace(spec, starts=spec.starts[:n], headings=spec.headings[:n])
    return [Brain(k, spec, get_method("proposed")) for k in range(n)]


class FakeNetwork:
    """In-flight messages between brains; a link is up when both ends are in the same group."""

    def __init__(self, brains: list[Brain]) -> None:
        self.brains = brains
        self.groups = [0] * len(brains)
        self.inflight: list[BrainMessage] = []
        self.now = 0.0
        self.regroup(self.groups)

    def regroup(self, groups: list[int]) -> None:
        self.groups = groups
        for b in self.brains:
            b.set_neighbours(
                {o.uav: o.position for o in self.brains if o is not b and groups[o.uav] == groups[b.uav]},
                now=self.now,
            )

    def deliver(self, msg: BrainMessage) -> None:
        if self.groups[msg.src] != self.groups[msg.dst]:
            return  # lost in the partition
        self.inflight += self.brains[msg.dst].handle(msg, self.now).messages

    def running(self) -> list[Brain]:
        """The brains whose timers run (all of them here)."""
        return self.brains

    def timers(self) -> None:
        for b in self.running():
            t = b.next_deadline()
            if t is not None and t <= self.now:
                self.inflight += b.on_timer(self.now).messages

    def quiesce(self, check: Callable[[], None] | None = None) -> None:
        """The network reconnects (every link a fresh contact) and stays up: deliver everything in
        order, jump the clock to the next timer when nothing is in flight, until all is quiet
        (`check` runs after every step)."""
        self.regroup(list(range(len(self.brains))))
        self.regroup([0] * len(self.brains))
        for _ in range(QUIESCE_STEPS):
            if self.inflight:
                self.deliver(self.inflight.pop(0))
            else:
                times = [t for b in self.running() if (t := b.next_deadline()) is not None]
                if not times:
                    return
                self.now = max(self.now, min(times))
                self.timers()
            if check is not None:
                check()
        raise AssertionError(f"not quiet after {QUIESCE_STEPS} steps")


def owners(brains: list[Brain]) -> np.ndarray:
    return sum((b.region.astype(int) for b in brains), np.zeros(brains[0].region.shape, dtype=int))


def assert_live(brains: list[Brain]) -> None:
    count = owners(brains)
    assert int((count == 0).sum()) == 0, f"{int((count == 0).sum())} cells without an owner"
    positives = {rid for b in brains for rid in b.flooded}
    for b in brains:
        assert positives <= b.flooded.keys(), f"UAV {b.uav} misses {len(positives - b.flooded.keys())}"
        assert positives <= b.records.keys()


class Team(RuleBasedStateMachine):
    protocol = "robust"
    check_liveness = True

    @initialize(seed=st.integers(0, 30), n=st.integers(3, 4))
    def setup(self, seed: int, n: int) -> None:
        self.brains = make_team(self.protocol, seed, n)
        self.net = FakeNetwork(self.brains)
        self.held = [set(b.records) for b in self.brains]
        self.k = n

    @rule(uav=st.integers(0, 3), zs=st.lists(st.integers(0, 1), min_size=1, max_size=6))
    def sense(self, uav: int, zs: list[int]) -> None:
        b = self.brains[uav % self.k]
        for z in zs:
            s = b.next_sense()
            if s is None:
                return
            b.observe(s.cell, z)

    @rule(uav=st.integers(0, 3))
    def deplete(self, uav: int) -> None:
        """Local high-value cells exhausted (chi_dep opens), as after a detection phase."""
        b = self.brains[uav % self.k]
        b.belief[b.region] = np.minimum(b.belief[b.region], 0.01)

    @rule(uav=st.integers(0, 3))
    def request(self, uav: int) -> None:
        self.net.inflight += self.brains[uav % self.k].request_regions(self.net.now).messages

    @rule(uav=st.integers(0, 3))
    def flush(self, uav: int) -> None:
        self.net.inflight += self.brains[uav % self.k].flush(self.net.now).messages

    @precondition(lambda self: bool(self.net.inflight))
    @rule(pick=st.integers(0, 10**6), fate=st.sampled_from(["deliver", "deliver", "drop", "duplicate"]))
    def network(self, pick: int, fate: str) -> None:
        msg = self.net.inflight.pop(pick % len(self.net.inflight))  # any in-flight message: reordering
        if fate == "drop":
            return
        if fate == "duplicate":
            self.net.inflight.append(msg)
        self.net.deliver(msg)

    @rule(groups=st.lists(st.integers(0, 2), min_size=4, max_size=4))
    def partition(self, groups: list[int]) -> None:
        self.net.regroup(groups[: self.k])

    @rule()
    def heal(self) -> None:
        self.net.regroup([0] * self.k)

    @rule(dt=st.floats(0.1, 12.0))
    def advance(self, dt: float) -> None:
        self.net.now += dt
        self.net.timers()

    @invariant()
    def safe(self) -> None:
        assert owners(self.brains).max() <= 1  # no cell owned by two UAVs, at any time
        for k, b in enumerate(self.brains):
            assert np.all((b.belief >= 0.0) & (b.belief <= 1.0))
            assert self.held[k] <= b.records.keys()  # I_k only grows
            self.held[k] = set(b.records)

    def teardown(self) -> None:
        if self.check_liveness and hasattr(self, "net"):
            self.net.quiesce()
            self.safe()
            assert_live(self.brains)
            assert all(b.next_deadline() is None and not b.awaiting_grants() for b in self.brains)


class PaperTeam(Team):
    """The paper protocol under the same faults: safety only (its liveness needs ideal delivery)."""

    protocol = "paper"
    check_liveness = False


STATEFUL = settings(
    max_examples=80,
    stateful_step_count=50,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
TestRobustTeam = Team.TestCase
TestRobustTeam.settings = STATEFUL
TestPaperTeam = PaperTeam.TestCase
TestPaperTeam.settings = STATEFUL


# -- fixed sequences: the machine is not vacuous, and the liveness check can fail ---------------------
def lost_grants_scenario(protocol: str, away: float) -> Team:
    """UAV 0 asks its neighbours for cells; every grant is dropped; UAV 0 is cut off for `away`
    seconds; then the network reconnects and quiesces."""
    m = Team() if protocol == "robust" else PaperTeam()
    m.setup(seed=3, n=4)
    m.deplete(0)
    m.request(0)
    assert m.net.inflight, "the depleted UAV asks"
    while m.net.inflight:  # requests delivered, grants dropped
        msg = m.net.inflight.pop(0)
        if not isinstance(msg, RegionGrant):
            m.net.deliver(msg)
    m.safe()
    m.partition([0, 1, 1, 1])
    m.advance(away)
    m.net.inflight.clear()
    m.net.quiesce()
    m.safe()
    return m


@pytest.mark.parametrize("away", [0.0, 10.0])
def test_paper_protocol_fails_liveness_when_a_grant_is_lost(away: float) -> None:
    m = lost_grants_scenario("paper", away)
    with pytest.raises(AssertionError, match="without an owner"):
        assert_live(m.brains)


def test_robust_protocol_recovers_lost_grants_by_retransmission() -> None:
    m = lost_grants_scenario("robust", away=0.0)  # back before the grant wait ends: offers accepted
    assert_live(m.brains)
    assert sum(b.stats.cells_adopted for b in m.brains) > 0
    assert sum(b.stats.cells_reclaimed for b in m.brains) == 0


def test_robust_protocol_reclaims_grants_that_come_too_late() -> None:
    m = lost_grants_scenario("robust", away=10.0)  # the requester's round closed meanwhile
    assert_live(m.brains)
    assert sum(b.stats.cells_reclaimed for b in m.brains) > 0
    assert sum(b.stats.cells_adopted for b in m.brains) == 0


def test_a_fixed_faulty_run_transfers_cells_and_floods_records() -> None:
    m = Team()
    m.setup(seed=5, n=4)
    events: list[object] = []
    for k in range(4):
        m.sense(k, [1, 0, 1, 1, 0, 0])
        m.flush(k)
    m.deplete(1)
    m.request(1)
    m.partition([0, 0, 1, 1])
    for i in range(60):
        if not m.net.inflight:
            break
        msg = m.net.inflight.pop((7 * i) % len(m.net.inflight))
        if i % 5 == 4:
            continue  # dropped
        st_ = m.brains[msg.dst].handle(msg, m.net.now)
        events += st_.notices
        m.net.inflight += st_.messages
        m.safe()
    m.heal()
    m.advance(0.6)  # the dropped offer's first retransmission, well inside the grant wait
    m.teardown()
    assert any(isinstance(e, RecordsFused) for e in events)
    assert any(isinstance(e, RegionChanged) and e.cause == "yield" for e in events)
    assert m.brains[1].stats.cells_adopted > 0


def test_the_paper_liveness_failure_is_found_by_the_state_machine() -> None:
    """With the liveness check on, hypothesis finds a run that orphans cells under the paper protocol."""

    class PaperLive(PaperTeam):
        check_liveness = True

    with pytest.raises(AssertionError):
        run_state_machine_as_test(
            PaperLive,
            settings=settings(
                max_examples=200,
                stateful_step_count=30,
                deadline=None,
                phases=[Phase.generate],
                database=None,
                suppress_health_check=list(HealthCheck),
            ),
        )

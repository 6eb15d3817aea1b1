"""The lockstep reference simulator: the synchronous setting with ideal delivery of the paper's
evaluation (section 7), deterministic by scene. Each cycle: all UAVs detect (one sensing action each
in turn), then DSF sessions (Algorithm 2; waves of messages, one per round), then region negotiation
(simultaneous requests), then all plan and move; the trial ends at T_end or when nothing progresses.
The brains are the same `uavsearch.brain.Brain` objects the agent runtime hosts, driven through the
same Step API at the trial's mission time; `_Lockstep` has one method per phase of the cycle."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from uavsearch.brain import Brain, FlyTo, RegionChanged, make_brain
from uavsearch.methods import MethodSpec, get_method
from uavsearch.model.params import SearchParams
from uavsearch.protocols.dsf import coalesce_round
from uavsearch.protocols.messages import BrainMessage, DsfMessage, RegionRequest
from uavsearch.sim.metrics import Evaluator, TrialMetrics
from uavsearch.sim.scenes import MatchedSensor, Scene, generate_scene

MAX_CYCLES = 20_000


@dataclass
class Trace:
    """What a figure needs: trajectories, initial and final regions, who inspected what."""

    paths: list[list[tuple[float, float]]]
    initial_owner: np.ndarray
    final_owner: np.ndarray | None = None
    inspectors: dict[tuple[int, int], set[int]] = field(default_factory=dict)
    # per UAV, the positive records it holds at the end, own and received, as (origin, seq, i, j)
    # (the support maps of Figs. 9-10, `uavsearch.sim.support`)
    held_positives: dict[int, list[tuple[int, int, int, int]]] = field(default_factory=dict)


def neighbour_sets(
    positions: list[tuple[float, float]], d_com: float
) -> list[dict[int, tuple[float, float]]]:
    """(9)-(10): N_k = UAVs within d_com of UAV k."""
    out = []
    for k, q in enumerate(positions):
        out.append({j: p for j, p in enumerate(positions) if j != k and math.dist(q, p) <= d_com})
    return out


def lockstep_refusal(params: SearchParams) -> str | None:
    """Why the lockstep reference cannot run `params`, or None (a command asks before it flies)."""
    if params.protocol != "paper":
        # the lockstep cycle is the paper's ideal-delivery setting: nothing is lost, so nothing is
        # retransmitted or acknowledged; the robust protocols run in the agent runtime
        return (
            f"protocol={params.protocol!r}: the lockstep reference runs the paper's protocol; "
            "use `simulate --runtime async` (or `stress`) for the robust one"
        )
    if params.termination != "oracle":
        # the paper's trials end at T_end, which the lockstep cycle reads from the team-wide union
        return (
            f"termination={params.termination!r}: the lockstep reference ends trials at the paper's "
            "T_end; use `simulate --runtime async`, `stress --termination local` or `mission "
            "--termination local` for a team that stops by itself"
        )
    return None


def run_trial(
    scene: Scene,
    method: MethodSpec | str,
    params: SearchParams | None = None,
    *,
    trace: Trace | None = None,
) -> TrialMetrics:
    """One matched trial of `method` on `scene`; fills `trace` when given."""
    params = params or SearchParams(grid_size=scene.grid_size, n_uavs=len(scene.starts))
    refusal = lockstep_refusal(params)
    if refusal is not None:
        raise ValueError(refusal)
    method = get_method(method) if isinstance(method, str) else method
    sim = _Lockstep(scene, method, params, trace)
    sim.run()
    return sim.result()


class _Lockstep:
    """The state of one trial: the brains, the matched sensor, the evaluator and the clocks."""

    def __init__(self, scene: Scene, method: MethodSpec, params: SearchParams, trace: Trace | None) -> None:
        self.scene = scene
        self.method = method
        self.params = params
        self.trace = trace
        spec = scene.mission_spec(params)
        self.brains = [make_brain(k, spec, method) for k in range(len(scene.starts))]
        self.sensor = MatchedSensor(scene, params)
        self.ev = Evaluator(
            scene.truth.targets,
            scene.grid_size,
            params.coverage_stop,
            discovery_check=params.discovery_check,
            t_end_test=params.t_end_test,
            t_end_check=params.t_end_check,
            record_values=params.payload_record_values,
        )
        if trace is not None:
            trace.paths = [[b.position] for b in self.brains]
            trace.initial_owner = spec.initial_owner.copy()
        self.mission_time = 0.0
        self.cycles = 0

    def run(self) -> None:
        """Cycles until T_end, MAX_CYCLES, or a cycle in which nothing progressed."""
        while not self.ev.ended and self.cycles < MAX_CYCLES:
            self.cycles += 1
            progressed = self.detect()
            self.ev.end_cycle()
            if self.ev.ended:
                break
            self.update_neighbours()
            self.dsf_sessions()
            if self.negotiate():
                progressed = True
            if self.plan_and_move():
                progressed = True
            if not progressed:
                break  # every UAV loiters with nothing left

    def detect(self) -> bool:
        """1. Detection: one sensing action per UAV in turn until every candidate set is empty (or
        T_end, checked after every action). True when any UAV sensed."""
        serial = self.params.sensing_schedule == "serial"
        progressed = False
        busy = True
        while busy and not self.ev.ended:
            busy = False
            for b in self.brains:
                while not self.ev.ended and self.sense_once(b):
                    busy = progressed = True
                    if not serial:
                        break
                if self.ev.ended:
                    break
        return progressed

    def sense_once(self, b: Brain) -> bool:
        """One sensing action of `b` (its outcome fused and evaluated); False when it has none."""
        s = b.next_sense()
        if s is None:
            return False
        z = self.sensor.sense(b.uav, s.cell, b.position)
        b.observe(s.cell, z)
        self.mission_time += self.params.tau_s
        self.ev.on_sense(b.uav, s.cell, z)
        return True

    def update_neighbours(self) -> None:
        """(9)-(10): every brain learns its neighbours at the current positions."""
        positions = [b.position for b in self.brains]
        for b, nb in zip(self.brains, neighbour_sets(positions, self.params.d_com), strict=True):
            b.set_neighbours(nb)

    def deliver(self, wave: Sequence[BrainMessage]) -> list[BrainMessage]:
        """Deliver a wave of messages (each counted once); the replies they cause."""
        nxt: list[BrainMessage] = []
        for msg in wave:
            self.ev.on_message(msg)
            nxt.extend(self.brains[msg.dst].handle(msg, self.mission_time).messages)
        return nxt

    def dsf_sessions(self) -> None:
        """2. DSF sessions: wave r carries round r's messages (DSF coalesced per destination), with
        the methods' own messages of the cycle (maps, auction bids) in the first wave."""
        now = self.mission_time
        wave: list[BrainMessage] = [m for b in self.brains for m in b.flush(now).messages]
        while wave:
            replies = self.deliver(wave)
            dsf = coalesce_round(m for m in replies if isinstance(m, DsfMessage))
            wave = [*dsf, *(m for m in replies if not isinstance(m, DsfMessage))]

    def negotiate(self) -> bool:
        """3. Region negotiation: all requests at once, each owner answers its batch. True when a
        region changed."""
        now = self.mission_time
        requests = [
            r for b in self.brains for r in b.request_regions(now).messages if isinstance(r, RegionRequest)
        ]
        if not requests:
            return False
        by_owner: dict[int, list[RegionRequest]] = {}
        for r in requests:
            self.ev.on_message(r)
            by_owner.setdefault(r.dst, []).append(r)
        changed = False
        grants: list[BrainMessage] = []
        for owner, reqs in sorted(by_owner.items()):
            step = self.brains[owner].answer_requests(reqs, now)
            changed |= any(isinstance(e, RegionChanged) for e in step.notices)
            grants.extend(step.messages)
        for g in grants:  # the brains say what changed: no counters to diff
            self.ev.on_message(g)
            step = self.brains[g.dst].handle(g, now)
            changed |= any(isinstance(e, RegionChanged) for e in step.notices)
        return changed

    def plan_and_move(self) -> bool:
        """4. Plan and move: every UAV plans; a FlyTo is flown at v_max. True when any UAV moved."""
        progressed = False
        for b in self.brains:
            act = b.plan()
            if isinstance(act, FlyTo):
                progressed = True
                self.ev.on_move(act.distance)
                self.mission_time += act.distance / self.params.v_max
                b.arrived(act.target, act.heading)
                if self.trace is not None:
                    self.trace.paths[b.uav].append(act.target)
        return progressed

    def result(self) -> TrialMetrics:
        """End of trial: the final regions into the trace, the metrics of the trial."""
        brains = self.brains
        if self.trace is not None:
            owner = np.full(self.params.grid_size, -1, dtype=np.int64)
            for b in brains:
                owner[b.region] = b.uav
            self.trace.final_owner = owner
            self.trace.inspectors = {c: set(s) for c, s in self.ev.inspectors.items()}
            self.trace.held_positives = {
                b.uav: sorted((r.origin, r.seq, *r.cell) for r in b.records.values() if r.z == 1)
                for b in brains
            }
        double = int(np.sum([b.region for b in brains], axis=0, dtype=np.int64).max())
        return self.ev.result(
            self.scene.seed,
            cycles=self.cycles,
            mission_time_s=self.mission_time,
            max_owners_per_cell=double,
            cells_transferred=sum(b.stats.cells_adopted for b in brains),
            dsf_coverage=self.dsf_coverage(),
        )

    def dsf_coverage(self) -> float | None:
        """Share of (UAV, positive record) pairs held at the end, as the monitor reports it (None
        without DSF)."""
        if not self.method.dsf:
            return None
        brains = self.brains
        positives = {rid for b in brains for rid, r in b.flooded.items() if r.origin == b.uav}
        if not positives:
            return 1.0
        return sum(len(positives.intersection(b.flooded)) for b in brains) / (len(brains) * len(positives))


def scene_seeds(seed: int, scenes: int) -> list[int]:
    """Trial i of a run with --seed S uses scene seed S + i (`uavsearch scene --seed S+i` reproduces it)."""
    return [seed + i for i in range(scenes)]


def run_experiment(
    method: str,
    panel: str,
    scenes: int,
    seed: int,
    params: SearchParams | None = None,
    progress: Callable[[int, int, TrialMetrics], None] | None = None,
) -> list[TrialMetrics]:
    if scenes < 1:
        raise ValueError(f"scenes must be >= 1, got {scenes}")
    params = params or SearchParams()
    spec = get_method(method)
    out = []
    for i, s in enumerate(scene_seeds(seed, scenes)):
        scene = generate_scene(panel, s, params)  # type: ignore[arg-type]
        t = run_trial(scene, spec, params)
        out.append(t)
        if progress is not None:
            progress(i + 1, scenes, t)
    return out

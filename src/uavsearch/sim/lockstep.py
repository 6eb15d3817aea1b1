"""The lockstep reference simulator (SPEC section 6): the paper's synchronous setting with ideal
delivery, deterministic by scene. Each cycle: all UAVs detect (one sensing action each in turn), then
DSF sessions (waves of messages, one per round), then region negotiation (simultaneous requests),
then all plan and move. The brains are the same objects the agent runtime hosts."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from uavsearch.brain import Brain, FlyTo
from uavsearch.dsf import coalesce_round
from uavsearch.messages import BrainMessage, DsfMessage, RegionRequest
from uavsearch.methods import MethodSpec, get_method
from uavsearch.params import SearchParams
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


def neighbour_sets(
    positions: list[tuple[float, float]], d_com: float
) -> list[dict[int, tuple[float, float]]]:
    """(9)-(10): N_k = UAVs within d_com of UAV k."""
    out = []
    for k, q in enumerate(positions):
        out.append({j: p for j, p in enumerate(positions) if j != k and math.dist(q, p) <= d_com})
    return out


def run_trial(
    scene: Scene,
    method: MethodSpec | str,
    params: SearchParams | None = None,
    *,
    trace: Trace | None = None,
) -> TrialMetrics:
    """One matched trial of `method` on `scene`; fills `trace` when given."""
    params = params or SearchParams(grid_size=scene.grid_size, n_uavs=len(scene.starts))
    method = get_method(method) if isinstance(method, str) else method
    spec = scene.mission_spec(params)
    brains = [Brain(k, spec, method) for k in range(len(scene.starts))]
    sensor = MatchedSensor(scene, params)
    ev = Evaluator(scene.truth.targets, scene.grid_size, params.coverage_stop)
    if trace is not None:
        trace.paths = [[b.position] for b in brains]
        trace.initial_owner = spec.initial_owner.copy()
    mission_time = 0.0
    cycles = 0

    def deliver(wave: Sequence[BrainMessage]) -> list[BrainMessage]:
        nxt: list[BrainMessage] = []
        for msg in wave:
            ev.on_message(msg)
            nxt.extend(brains[msg.dst].on_message(msg))
        return nxt

    while not ev.ended and cycles < MAX_CYCLES:
        cycles += 1
        progressed = False
        # 1. detection: one sensing action per UAV in turn until every candidate set is empty
        busy = True
        while busy and not ev.ended:
            busy = False
            for b in brains:
                s = b.next_sense()
                if s is None:
                    continue
                busy = progressed = True
                z = sensor.sense(b.uav, s.cell, b.position)
                b.observe(s.cell, z)
                mission_time += params.tau_s
                ev.on_sense(b.uav, s.cell, z)
                if ev.ended:
                    break
        if ev.ended:
            break
        for b, nb in zip(brains, neighbour_sets([b.position for b in brains], params.d_com), strict=True):
            b.set_neighbours(nb)
        # 2. DSF sessions: wave r carries round r's messages
        wave: list[BrainMessage] = [m for b in brains for m in b.dsf_flush()]
        while wave:
            forwards = deliver(wave)
            wave = list(coalesce_round(m for m in forwards if isinstance(m, DsfMessage)))
        # 3. region negotiation: all requests at once, each owner answers its batch
        requests = [r for b in brains for r in b.region_requests()]
        if requests:
            by_owner: dict[int, list[RegionRequest]] = {}
            for r in requests:
                ev.on_message(r)
                by_owner.setdefault(r.dst, []).append(r)
            grants = [
                g for owner, reqs in sorted(by_owner.items()) for g in brains[owner].on_region_requests(reqs)
            ]
            before = [b.stats.region_changes for b in brains]
            deliver(grants)
            if any(b.stats.region_changes != x for b, x in zip(brains, before, strict=True)):
                progressed = True
        # 4. plan and move
        for b in brains:
            act = b.plan()
            if isinstance(act, FlyTo):
                progressed = True
                ev.on_move(act.distance)
                mission_time += act.distance / params.v_max
                b.arrived(act.target, act.heading)
                if trace is not None:
                    trace.paths[b.uav].append(act.target)
        if not progressed:
            break  # every UAV loiters with nothing left
    if trace is not None:
        owner = np.full(params.grid_size, -1, dtype=np.int64)
        for b in brains:
            owner[b.region] = b.uav
        trace.final_owner = owner
        trace.inspectors = {c: set(s) for c, s in ev.inspectors.items()}
    double = int(sum(b.region.astype(int) for b in brains).max())
    dsf_coverage = None
    if method.dsf:  # share of (UAV, positive record) pairs held at the end, as the monitor reports it
        positives = {rid for b in brains for rid, r in b.dsf.records.items() if r.origin == b.uav}
        dsf_coverage = (
            sum(len(positives.intersection(b.dsf.records)) for b in brains) / (len(brains) * len(positives))
            if positives
            else 1.0
        )
    return ev.result(
        scene.seed,
        cycles=cycles,
        mission_time_s=mission_time,
        max_owners_per_cell=double,
        cells_transferred=sum(b.stats.cells_adopted for b in brains),
        dsf_coverage=dsf_coverage,
    )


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

"""One seed of a campaign: its world flown in the deterministic simulation with the checks watching,
and its result row (what broke, the phases' figures, what the world held)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from pathlib import Path
from typing import Any

import structlog

from uavsearch.methods import get_method
from uavsearch.transport.faults import Bernoulli

from ..simulate import SimulatedMission, simulate_mission
from .checks import INVARIANTS, Checks
from .world import World, draw_world, max_down

# what a row reports of the monitor's metrics document (the search's figures, beside the checks')
DOC_FIELDS = ("end_reason", "C_first", "C_all", "success", "N_msg", "payload_bytes", "double_owned_max",
              "orphan_cells_end", "dsf_consistency", "failed_agents", "losses_survived", "restarts",
              "agent_exit_codes")  # fmt: skip


def quiet() -> None:
    """A campaign flies thousands of missions: the agents' warnings (resumed, declared dead...) are
    the mission's business, not the console's."""
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.ERROR))


def mission_of(world: World) -> SimulatedMission:
    """The simulated mission of a world."""
    return SimulatedMission(
        scene=world.scene.build(),
        method=world.method,
        profile=world.profile.name,
        profile_model=world.profile,
        run_seed=world.run_seed,
        params={
            "protocol": world.protocol,
            **({"termination": "local"} if world.termination == "local" else {}),
        },
        mission_key=world.mission_key,
        attack=world.attack,
        faults=world.faults,
        heal_s=world.heal_s,
        hold_s=world.hold_s,
    )


def fly_world(world: World, record: Path | None = None) -> dict[str, Any]:
    """Fly one world; its row: the verdict of the checks, the monitor's figures, the world's kinds;
    `record`: a Rerun recording of the mission there (`uavsearch view`)."""
    run = mission_of(world)
    if record is not None:
        run = dataclasses.replace(run, record=record)
    scene = run.scene
    checks = Checks(
        len(scene.starts),
        scene.grid_size,
        world.heal_s,
        world.hold_s,
        get_method(world.method).dsf,
        coverage_stop=_coverage_stop(world, scene) if world.termination == "local" else None,
    )
    try:
        doc = simulate_mission(run, checks)
    except (
        Exception
    ) as exc:  # the simulation itself failed (a stall, a bug): a finding, not the campaign's end
        doc = {"crashed": f"{type(exc).__name__}: {exc}"[:300]}
        checks.verdict.add("crashed", error=doc["crashed"])
    checks.ended(doc)
    verdict = checks.verdict
    row: dict[str, Any] = {
        "seed": world.seed,
        "protocol": world.protocol,
        **({"termination": "local"} if world.termination == "local" else {}),
        "scene": world.scene.text(),
        "uavs": len(scene.starts),
        "kinds": world.kinds(),
        "faults": [f.text() for f in world.faults],
        "max_down": max_down(world.faults),
        "heal_s": world.heal_s,
        "bound_s": world.hold_s,
        "loss_max": max_loss(world),
        "partition_s": partition_seconds(world),
        "broken": verdict.broken,
        "counts": {k: v for k, v in verdict.counts.items() if v},
        "examples": verdict.examples,
        "converged_s": verdict.converged_s,
        "reconverged_max_s": verdict.reconverged_max_s,
        "safety_double_max": verdict.double_owned_max,
        "cpu_s": doc.get("cpu_s"),
        "digest": digest(doc),
    }
    row.update({f"doc_{k}": doc.get(k) for k in DOC_FIELDS})
    return row


def fly_seed(seed: int, protocol: str = "robust", termination: str = "oracle") -> dict[str, Any]:
    """Draw and fly seed `seed` (the campaign's unit of work: a module-level function of plain data)."""
    quiet()
    if protocol not in ("paper", "robust"):
        raise ValueError(f"protocol {protocol!r}: paper or robust")
    if termination not in ("oracle", "local"):
        raise ValueError(f"termination {termination!r}: oracle or local")
    world = draw_world(
        seed, "paper" if protocol == "paper" else "robust", "local" if termination == "local" else "oracle"
    )
    return fly_world(world)


def _coverage_stop(world: World, scene: Any) -> float:
    from uavsearch.model.params import SearchParams

    return SearchParams.model_validate({**scene.params_defaults(), "protocol": world.protocol}).coverage_stop


def digest(doc: dict[str, Any]) -> str:
    """A fingerprint of a mission's outcome (its metrics without the host's times): two runs of one
    world give the same one, bit for bit."""
    clean = {k: v for k, v in doc.items() if k not in ("cpu_s", "sim_wall_s", "wall_s")}
    data = json.dumps(clean, sort_keys=True, default=str).encode()
    return hashlib.blake2b(data, digest_size=8).hexdigest()


def max_loss(world: World) -> float:
    """The highest loss rate of any rule of the world's profile (0: none)."""
    out = 0.0
    for r in world.profile.rule:
        if r.loss is None:
            continue
        rate = r.loss.p if isinstance(r.loss, Bernoulli) else r.loss.loss_rate
        out = max(out, float(rate))
    return round(out, 4)


def partition_seconds(world: World) -> float:
    """How long, in all, the team was partitioned (the union of the partitions' windows)."""
    spans = sorted((p.start_s, min(p.end_s, world.heal_s)) for p in world.profile.partition)
    total, end = 0.0, -1.0
    for a, b in spans:
        if b <= end:
            continue
        total += b - max(a, end)
        end = b
    return round(total, 3)


__all__ = ["INVARIANTS", "fly_seed", "fly_world", "mission_of"]

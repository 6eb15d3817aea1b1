"""`uavsearch fidelity`: the three runtimes side by side on the same panel scenes, under `ideal`.

- `lockstep`: the paper's synchronous reference (`uavsearch.sim.lockstep`);
- `async`: the agent runtime's code on a virtual clock (`uavsearch.agents.simulate`);
- `async, instant flights`: the same with flights that take no time (`flight_time_scale=0`), as
  flights take no time in a lockstep cycle — the ablation that tells how much of the async-lockstep
  gap is the time UAVs spend flying while the others sense (asynchrony itself);
- `zenoh`: real agent processes over Zenoh (`uavsearch.agents.launcher`), on the first scenes only.

All four run the paper's protocol (the lockstep reference has no other).

Every runtime sees the same matched sensor outcomes. Differences are paired per scene against the
lockstep run, with normal-approximation 95% CIs (`uavsearch.sim.metrics.paired_difference`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from uavsearch.cli.output import format_table
from uavsearch.sim.metrics import mean_sd, paired_difference, wilson_interval
from uavsearch.transport.clock import Stopwatch

from ..stress import parallel_map

FIELDS = ("C_first", "C_all", "success")
RUNTIMES = ("lockstep", "async", "async, instant flights", "zenoh")


def _lockstep(panel: str, seed: int) -> dict[str, Any]:
    from uavsearch.methods import get_method
    from uavsearch.model.params import SearchParams
    from uavsearch.sim.lockstep import run_trial
    from uavsearch.sim.scenes import generate_scene

    t = run_trial(generate_scene(panel, seed), get_method("proposed"), SearchParams())  # type: ignore[arg-type]
    return {f: getattr(t, f) for f in FIELDS}


def _async(panel: str, seed: int, flight_time_scale: float) -> dict[str, Any]:
    from uavsearch.sim.scenes import generate_scene

    from ..simulate import SimulatedMission, simulate_mission

    run = SimulatedMission(scene=generate_scene(panel, seed), flight_time_scale=flight_time_scale)  # type: ignore[arg-type]
    doc = simulate_mission(run)
    return {f: doc[f] for f in FIELDS}


def _zenoh(panel: str, seed: int, speed: float) -> dict[str, Any]:
    from uavsearch.sim.scenes import generate_scene

    from ..stress import fly_zenoh_mission

    doc, _rc = fly_zenoh_mission(generate_scene(panel, seed), speed=speed)  # type: ignore[arg-type]
    return {f: doc.get(f) for f in FIELDS}


def _job(job: tuple[str, str, int, float]) -> dict[str, Any]:
    runtime, panel, seed, arg = job
    if runtime == "lockstep":
        return _lockstep(panel, seed)
    if runtime == "zenoh":
        return _zenoh(panel, seed, arg)
    return _async(panel, seed, arg)


def compare_three(
    panel: str,
    seed: int,
    scenes: int,
    zenoh_scenes: int,
    *,
    speed: float = 50.0,
    workers: int = 2,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Per-scene results of every runtime and their paired summaries (see the module docstring)."""
    watch = Stopwatch()
    seeds = [seed + i for i in range(scenes)]
    jobs = [("lockstep", panel, s, 0.0) for s in seeds]
    jobs += [("async", panel, s, 1.0) for s in seeds]
    jobs += [("async, instant flights", panel, s, 0.0) for s in seeds]
    results = parallel_map(_job, jobs, workers)
    per: dict[str, list[dict[str, Any]]] = {r: [] for r in RUNTIMES}
    for (runtime, _p, _s, _a), res in zip(jobs, results, strict=True):
        per[runtime].append(res)
    for i, s in enumerate(seeds[:zenoh_scenes]):  # one real mission at a time
        per["zenoh"].append(_zenoh(panel, s, speed))
        if progress is not None:
            progress(f"zenoh mission {i + 1}/{zenoh_scenes} (scene {s}) done")
    doc = {"panel": panel, "seed": seed, "scenes": seeds, "per_scene": per, "summary": _summary(per)}
    doc["wall_s"] = round(watch.wall_s(), 1)
    return doc


def _summary(per: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Mean ± sd per runtime, and differences paired per scene against lockstep (a Zenoh mission
    that failed to report is left out of its runtime's figures, and said so in `missing`)."""
    base = per["lockstep"]
    out = []
    for runtime, all_rows in per.items():
        pairs = [(r, b) for r, b in zip(all_rows, base, strict=False) if r.get("C_first") is not None]
        if not pairs:
            continue
        rows = [r for r, _ in pairs]
        row: dict[str, Any] = {"runtime": runtime, "scenes": len(rows), "missing": len(all_rows) - len(rows)}
        for f in ("C_first", "C_all"):
            row[f] = mean_sd([r[f] for r in rows])
            if runtime != "lockstep":
                row[f"d{f}"] = paired_difference([r[f] for r, _ in pairs], [b[f] for _, b in pairs])
        k = sum(1 for r in rows if r["success"])
        row["P_succ"] = {"value": k / len(rows), "ci95": list(wilson_interval(k, len(rows)))}
        out.append(row)
    return out


def summary_table(summary: Sequence[dict[str, Any]]) -> str:
    def ms(d: dict[str, float]) -> str:
        return f"{d['mean']:.3f} ± {d['sd']:.3f}"

    def diff(d: dict[str, Any] | None) -> str:
        return "" if d is None else f"{d['mean']:+.3f} [{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}]"

    rows = [
        (
            s["runtime"],
            s["scenes"],
            ms(s["C_first"]),
            ms(s["C_all"]),
            f"{s['P_succ']['value']:.2f}",
            diff(s.get("dC_first")),
            diff(s.get("dC_all")),
        )
        for s in summary
    ]
    header = ("runtime", "scenes", "C_first", "C_all", "P_succ", "dC_first vs lockstep", "dC_all vs lockstep")
    return format_table(header, rows)

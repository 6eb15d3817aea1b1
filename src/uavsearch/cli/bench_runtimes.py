"""The CPU a simulated asynchronous mission costs against a lockstep trial of the same scene, measured
in the same run (`uavsearch bench`, JSON key `runtimes`).

The same panel-A scenes (seeds 11, 12, ...) fly three ways, scene by scene, one after the other in
this process: the lockstep simulator (method Proposed, the paper's protocol, ideal delivery), then
the agent runtime on its virtual clock (`uavsearch.agents.simulate`) with the paper's protocol under
`ideal`, then with the robust protocols under `lossy-30`. Each is timed in CPU seconds of this
process (`time.process_time`), after one untimed run of each (numba's compilation, caches). The
figure is CPU per trial or per mission, and the ratio of each asynchronous configuration to the
lockstep trial. The goal (async at most `GOAL_RATIO` times a lockstep trial) is judged like for
like: the lockstep trial flies the paper's protocol under ideal delivery, so the judged mission
does too, and the only difference left is the runtime (processes, messages, the monitor). Robust
under `lossy-30`, which also pays for a fault shim, retransmissions and acknowledgements, is
reported beside it.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from typing import Any

from uavsearch.cli.output import Progress, format_table

FIRST_SEED = 11
#: (profile, protocol) of each asynchronous configuration; the first is the one the goal is judged on
CONFIGS = (("ideal", "paper"), ("lossy-30", "robust"))
GOAL_RATIO = 3.0


def _cpu(run: Callable[[], Any]) -> float:
    t0 = time.process_time()
    run()
    return time.process_time() - t0


def _runs(scene: Any) -> dict[str, Callable[[], Any]]:
    """The lockstep trial and each asynchronous mission of one scene, each a call."""
    from uavsearch.agents.simulate import SimulatedMission, simulate_mission
    from uavsearch.model.params import SearchParams
    from uavsearch.sim.lockstep import run_trial

    runs: dict[str, Callable[[], Any]] = {"lockstep": lambda: run_trial(scene, "proposed", SearchParams())}
    for profile, protocol in CONFIGS:
        params = {"protocol": protocol} if protocol != "paper" else {}
        mission = SimulatedMission(scene=scene, method="proposed", profile=profile, params=params)
        runs[f"{profile}/{protocol}"] = functools.partial(simulate_mission, mission)
    return runs


def bench_runtimes(scenes: int, say: Progress) -> dict[str, Any]:
    """CPU seconds per lockstep trial and per simulated mission on the same scenes, and their ratios."""
    from uavsearch.model.params import SearchParams
    from uavsearch.sim.scenes import generate_scene
    from uavsearch.transport.stats import ratio

    seeds = [FIRST_SEED + i for i in range(scenes)]
    for run in _runs(generate_scene("A", seeds[0], SearchParams())).values():
        run()  # untimed: compilation and caches
    spent: dict[str, float] = {}
    for i, seed in enumerate(seeds):
        for name, run in _runs(generate_scene("A", seed, SearchParams())).items():
            spent[name] = spent.get(name, 0.0) + _cpu(run)
        say(f"runtimes: scene {i + 1}/{scenes}")
    lockstep = round(spent.pop("lockstep") / scenes, 4)  # ratios of the figures as reported
    rows: list[dict[str, Any]] = []
    for profile, protocol in CONFIGS:
        per = round(spent[f"{profile}/{protocol}"] / scenes, 4)
        rows.append(
            {
                "runtime": "async",
                "profile": profile,
                "protocol": protocol,
                "cpu_s_per_mission": per,
                "ratio_to_lockstep": ratio(per, lockstep, 3),
            }
        )
    judged: float = rows[0]["ratio_to_lockstep"]
    return {
        "panel": "A",
        "method": "proposed",
        "scenes": scenes,
        "seeds": seeds,
        "lockstep_cpu_s_per_trial": lockstep,
        "rows": rows,
        "goal": {
            "judged_on": "/".join(CONFIGS[0]),
            "max_ratio": GOAL_RATIO,
            "met": bool(judged <= GOAL_RATIO),
        },
    }


def runtimes_table(r: dict[str, Any]) -> str:
    """The section as a table with its verdict."""
    head = (
        f"CPU per mission of the simulated agent runtime against a lockstep trial (panel A, {r['scenes']} "
        f"scenes, method {r['method']}, the same scenes for all): lockstep "
        f"{r['lockstep_cpu_s_per_trial']:.3f} s/trial"
    )
    rows = [
        (
            f"async {x['profile']}/{x['protocol']}",
            f"{x['cpu_s_per_mission']:.3f}",
            f"{x['ratio_to_lockstep']:.2f}x",
        )
        for x in r["rows"]
    ]
    goal = r["goal"]
    ratio = r["rows"][0]["ratio_to_lockstep"]
    verdict = (
        f"goal: async {goal['judged_on']} <= {goal['max_ratio']:g}x a lockstep trial: "
        f"{'met' if goal['met'] else 'NOT met'} ({ratio:.2f}x)"
    )
    return "\n".join((head, format_table(("runtime", "CPU s", "vs lockstep"), rows), verdict))

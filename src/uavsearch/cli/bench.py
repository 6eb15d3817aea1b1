"""Benchmarks (not tests): ratios measured in the same run."""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np

from uavsearch import kernels
from uavsearch.model import conditional_tables, update_window
from uavsearch.params import SearchParams


def _time_update(fn: Any, params: SearchParams, repeats: int, batches: int = 5) -> float:
    """Seconds per event, best of `batches` batches (the least disturbed by other load)."""
    m, n = params.grid_size
    l1, l0 = conditional_tables(params)
    rng = np.random.default_rng(0)
    p = np.full((m, n), 0.01)
    cells = rng.integers(0, [m, n], size=(repeats, 2))
    windows = [update_window((int(c[0]), int(c[1])), params) for c in cells]
    fn(p, int(cells[0, 0]), int(cells[0, 1]), 0, 0.97, 0.03, l1, l0, 1e-6, 1 - 1e-6, *windows[0])  # JIT
    best = math.inf
    for _ in range(batches):
        t0 = time.perf_counter()
        for k in range(repeats):
            fn(
                p,
                int(cells[k, 0]),
                int(cells[k, 1]),
                k % 2,
                0.97,
                0.03,
                l1,
                l0,
                1e-6,
                1 - 1e-6,
                *windows[k],
            )
        best = min(best, (time.perf_counter() - t0) / repeats)
    return best


def run_bench(json_dest: str | None = None, repeats: int = 200, trials: int = 10) -> dict[str, Any]:
    from uavsearch.cli.report import write_json
    from uavsearch.sim.lockstep import run_trial
    from uavsearch.sim.scenes import generate_scene

    out: dict[str, Any] = {"belief_update": []}
    for size in ((40, 40), (200, 200)):
        params = SearchParams(grid_size=size)
        t_np = _time_update(kernels.belief_update_reference, params, repeats)
        t_nb = _time_update(kernels.belief_update_kernel, params, repeats)
        t_win = _time_update(
            kernels.belief_update_kernel, params.model_copy(update={"kernel_tol": 1e-9}), repeats
        )
        out["belief_update"].append(
            {
                "grid": f"{size[0]}x{size[1]}",
                "numpy_us": t_np * 1e6,
                "numba_us": t_nb * 1e6,
                "numba_window_us": t_win * 1e6,
                "speedup": t_np / t_nb,
                "window_speedup": t_np / t_win,
            }
        )
    params = SearchParams()
    scenes = [generate_scene("A", 11 + i, params) for i in range(trials)]
    run_trial(scenes[0], "proposed", params)  # warm-up
    t0 = time.perf_counter()
    for s in scenes:
        run_trial(s, "proposed", params)
    out["proposed_trial_s"] = (time.perf_counter() - t0) / trials
    out["trials_timed"] = trials
    if json_dest:
        write_json(out, json_dest)
    if json_dest != "-":
        print("per-event belief update (Algorithm 1), best of 5 batches; window = kernel_tol 1e-9")
        print(f"{'grid':<9} {'numpy us':>9} {'numba us':>9} {'ratio':>7} {'window us':>10} {'ratio':>7}")
        for r in out["belief_update"]:
            print(
                f"{r['grid']:<9} {r['numpy_us']:>9.1f} {r['numba_us']:>9.1f} {r['speedup']:>6.1f}x"
                f" {r['numba_window_us']:>10.1f} {r['window_speedup']:>6.1f}x"
            )
        print(f"seconds per Proposed trial (panel A, {trials} scenes): {out['proposed_trial_s']:.3f}")
        sys.stdout.flush()
    return out

"""Benchmarks (not tests): ratios measured in the same run."""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np

from uavsearch import kernels
from uavsearch.cli.output import format_table, write_json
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
        _print_bench(out)
    return out


def _print_bench(out: dict[str, Any]) -> None:
    """The figures of `run_bench` as a table on stdout."""
    print("per-event belief update (Algorithm 1), best of 5 batches; window = kernel_tol 1e-9")
    rows = [
        (
            r["grid"],
            f"{r['numpy_us']:.1f}",
            f"{r['numba_us']:.1f}",
            f"{r['speedup']:.1f}x",
            f"{r['numba_window_us']:.1f}",
            f"{r['window_speedup']:.1f}x",
        )
        for r in out["belief_update"]
    ]
    header = ("grid", "numpy us", "numba us", "ratio", "window us", "ratio")
    print(format_table(header, rows, widths=(9, 9, 9, 7, 10, 7)))
    print(
        f"seconds per Proposed trial (panel A, {out['trials_timed']} scenes): {out['proposed_trial_s']:.3f}"
    )
    sys.stdout.flush()

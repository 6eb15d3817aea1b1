"""`uavsearch bench`: benchmarks (not tests), where every figure is a ratio to a baseline measured in
the same run, on the same machine, because an absolute time alone says nothing about another host.

- belief update (Algorithm 1) per event at grid sizes 40x40 to 200x200: the numba kernel (and its
  kappa-tolerance window) against the numpy reference;
- seconds per lockstep trial of every method on the same panel-A scenes, against Proposed;
- CPU per mission of the simulated agent runtime against a lockstep trial of the same scenes
  (`uavsearch.cli.bench_runtimes`, JSON key `runtimes`);
- pub/sub receive path (`uavsearch.transport.bench_peers`): our Bus against a bare zenoh-python subscriber
  and against asyncio-for-robotics' `zenoh.Sub`, same payloads, under the JSON key `peers`;
- optionally (`--agents-sweep`), real `uavsearch mission` runs on this host at several team sizes:
  wall time and resident memory against the smallest team.

The figures are printed as tables on stdout, written as JSON with `--json`, and drawn as PNGs in
`--out` (`uavsearch.cli.bench_plots`).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uavsearch.cli.options import positive_float, positive_int
from uavsearch.cli.output import Progress, format_table, one_line, write_json

GRID_SIDES = (40, 80, 120, 160, 200)
SWEEP_DESIGN: dict[str, Any] = {"grid": (80, 80), "targets": 6, "starts": "ring"}  # the agents sweep's scenes
SWEEP_SPEED = 20.0


@dataclass(frozen=True)
class BenchOptions:
    """What one bench run measures and where it writes; None = the default of the mode (`quick`)."""

    json: str | None = None
    out: Path = Path("out/bench")
    quick: bool = False
    repeats: int | None = None
    trials: int | None = None
    runtime_scenes: int | None = None
    peers_messages: int | None = None
    peers_rate: float | None = None
    peers_burst: int | None = None
    agents_sweep: tuple[int, ...] = field(default_factory=tuple)
    progress: bool = True

    def pick(self, name: str, full: Any, quick: Any) -> Any:
        v = getattr(self, name)
        return v if v is not None else (quick if self.quick else full)


# ------------------------------------------------------------------------------- belief update


def belief_functions() -> tuple[Callable[..., None], str, Callable[..., None]]:
    """(numba function, its name, numpy reference). The raw numba function of `kernels_jit` when it
    exists, so that no backend dispatch is timed; else the kernel `uavsearch.model.kernels` exports."""
    from uavsearch.model import kernels

    try:
        jit = importlib.import_module("uavsearch.model.kernels_jit")
        fn = getattr(jit, "belief_update", None)
    except ImportError:
        fn = None
    if fn is not None:
        return fn, "uavsearch.model.kernels_jit.belief_update", kernels.belief_update_reference
    return (
        kernels.belief_update_kernel,
        "uavsearch.model.kernels.belief_update_kernel",
        kernels.belief_update_reference,
    )


def time_update(fn: Callable[..., None], params: Any, repeats: int, batches: int) -> float:
    """Seconds per event, best of `batches` batches of `repeats` events (the least disturbed by
    other load); the same random cells and alternating outcomes for every function."""
    import numpy as np

    from uavsearch.model.belief import conditional_tables, update_window

    m, n = params.grid_size
    l1, l0 = conditional_tables(params)
    rng = np.random.default_rng(0)
    p = np.full((m, n), 0.01)
    cells = rng.integers(0, [m, n], size=(repeats, 2))
    windows = [update_window((int(c[0]), int(c[1])), params) for c in cells]
    args = [(int(c[0]), int(c[1]), k % 2) for k, c in enumerate(cells)]
    fn(p, *args[0], 0.97, 0.03, l1, l0, 1e-6, 1 - 1e-6, *windows[0])  # JIT
    best = math.inf
    for _ in range(batches):
        t0 = time.perf_counter()
        for k in range(repeats):
            fn(p, *args[k], 0.97, 0.03, l1, l0, 1e-6, 1 - 1e-6, *windows[k])
        best = min(best, (time.perf_counter() - t0) / repeats)
    return best


def bench_belief(repeats: int, batches: int, say: Progress) -> dict[str, Any]:
    """Per-event cost at each grid size: numba, numba with the kappa window, numpy; ratios to numpy."""
    from uavsearch.model.params import SearchParams

    numba_fn, name, reference = belief_functions()
    rows = []
    for side in GRID_SIDES:
        params = SearchParams(grid_size=(side, side))
        t_np = time_update(reference, params, repeats, batches)
        t_nb = time_update(numba_fn, params, repeats, batches)
        t_win = time_update(numba_fn, params.model_copy(update={"kernel_tol": 1e-9}), repeats, batches)
        row: dict[str, Any] = {
            "grid": f"{side}x{side}",
            "cells": side * side,
            "numpy_us": round(t_np * 1e6, 3),
            "numba_us": round(t_nb * 1e6, 3),
            "numba_window_us": round(t_win * 1e6, 3),
        }
        row["speedup"] = round(row["numpy_us"] / row["numba_us"], 3)
        row["window_speedup"] = round(row["numpy_us"] / row["numba_window_us"], 3)
        rows.append(row)
        say(f"belief update {row['grid']}: numpy/numba {row['speedup']:.1f}x")
    return {
        "numba_function": name,
        "reference_function": "uavsearch.model.kernels.belief_update_reference",
        "events_per_batch": repeats,
        "batches": batches,
        "window_kernel_tol": 1e-9,
        "rows": rows,
    }


# ------------------------------------------------------------------------------- methods


def bench_methods(trials: int, rounds: int, say: Progress) -> dict[str, Any]:
    """Seconds per lockstep trial of every method on the same panel-A scenes, and the ratio to
    Proposed. Each (method, scene) is timed `rounds` times and its best kept (the least disturbed
    by other load); scene by scene, the methods in a rotating order, so slow drifts of the machine
    fall on all of them alike; one untimed warm-up trial each first (numba compilation, caches)."""
    from uavsearch.methods import paper_methods
    from uavsearch.model.params import SearchParams
    from uavsearch.sim.lockstep import run_trial
    from uavsearch.sim.scenes import generate_scene

    params = SearchParams()
    names = paper_methods()
    scenes = [generate_scene("A", 11 + i, params) for i in range(trials)]
    for m in names:
        run_trial(scenes[0], m, params)
    spent = dict.fromkeys(names, 0.0)
    for i, scene in enumerate(scenes):
        best = dict.fromkeys(names, math.inf)
        for r in range(rounds):
            k = (i * rounds + r) % len(names)
            for m in names[k:] + names[:k]:
                t0 = time.perf_counter()
                run_trial(scene, m, params)
                best[m] = min(best[m], time.perf_counter() - t0)
        for m in names:
            spent[m] += best[m]
        say(f"methods: scene {i + 1}/{trials}")
    per = {m: round(spent[m] / trials, 5) for m in names}
    rows = [
        {"method": m, "trial_s": per[m], "ratio_to_proposed": round(per[m] / per["proposed"], 3)}
        for m in names
    ]
    seeds = [11 + i for i in range(trials)]
    return {"panel": "A", "scenes": trials, "seeds": seeds, "best_of": rounds, "rows": rows}


# ------------------------------------------------------------------------------- agents sweep


def sweep_rows(missions: Sequence[tuple[int, dict[str, Any]]]) -> list[dict[str, Any]]:
    """One row per team size from each mission's metrics document, with ratios to the smallest team."""
    from uavsearch.transport.stats import ratio

    rows = []
    for k, doc in sorted(missions, key=lambda x: x[0]):
        agents = doc.get("agents") or []
        rss = [a["rss_mb_max"] for a in agents if a.get("rss_mb_max") is not None]
        startup = [a["startup_s"] for a in agents if a.get("startup_s") is not None]
        rows.append(
            {
                "agents": k,
                "wall_s": doc.get("wall_s"),
                "mission_time_s": doc.get("mission_time_s"),
                "end_reason": doc.get("end_reason"),
                "failure": doc.get("failure"),
                "exit_code": doc.get("exit_code"),
                "startup_s_max": max(startup) if startup else math.nan,
                "startup_s_mean": round(sum(startup) / len(startup), 3) if startup else math.nan,
                "rss_mb_mean": round(sum(rss) / len(rss), 1) if rss else math.nan,
                "rss_mb_total": round(sum(rss), 1) if rss else math.nan,
                "rss_reported": len(rss),
            }
        )
    for r in rows:  # mission seconds flown per wall second (the launcher asks for `speed`)
        r["mission_s_per_wall_s"] = ratio(r["mission_time_s"], r["wall_s"], 3)
    if rows:
        base = rows[0]
        for r in rows:
            r["wall_ratio"] = ratio(r["wall_s"], base["wall_s"], 3)
            r["rss_total_ratio"] = ratio(r["rss_mb_total"], base["rss_mb_total"], 3)
            r["rss_mean_ratio"] = ratio(r["rss_mb_mean"], base["rss_mb_mean"], 3)
    return rows


def _sweep_design(k: int) -> Any:
    from uavsearch.sim.designs import SceneDesign

    return SceneDesign(agents=k, **SWEEP_DESIGN)


def check_sweep(sizes: Sequence[int]) -> None:
    """Generate every sweep scene now (as the launcher will), so that a team size whose scene cannot
    be made is refused in one line before any benchmark runs."""
    from uavsearch.model.params import SearchParams
    from uavsearch.sim.scenes import design_scene

    for k in sizes:
        d = _sweep_design(k)
        try:
            design_scene(d, 3, SearchParams(grid_size=d.grid, n_uavs=k, n_targets=d.targets))
        except ValueError as exc:
            raise ValueError(f"--agents-sweep {k}: {one_line(exc)}") from None


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """Point this process's fd 1 at stderr for a while: children started meanwhile inherit it, so
    whatever they print cannot corrupt a JSON document on stdout."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _mission(k: int, out: Path, say: Progress) -> tuple[int, dict[str, Any]]:
    """One real mission of `k` agents: its metrics document with the launcher's exit code."""
    from uavsearch.agents.launcher import MissionOptions, run_mission
    from uavsearch.transport.session import loopback_endpoint

    opts = MissionOptions(
        agents=k,
        design=_sweep_design(k),
        panel=None,
        seed=3,
        profile="ideal",
        speed=SWEEP_SPEED,
        endpoint=loopback_endpoint(),  # never another mission's router
        out=out / "missions" / f"agents-{k}",
        progress=False,
        figures=False,
        record=False,  # a measurement: no recording, no belief maps in the agents' reports
    )
    doc, rc = run_mission(opts)
    say(f"agents sweep: {k} agents, wall {doc.get('wall_s')} s, exit {rc}")
    return k, doc | {"exit_code": rc}


def bench_agents(sizes: Sequence[int], out: Path, say: Progress) -> dict[str, Any]:
    """Real missions (router, monitor, one process per agent) at each team size on this host; each
    mission's folder (metrics.json, logs) is kept under `out/missions/agents-K`."""
    missions = []
    with _stdout_to_stderr():  # mission children inherit fd 1: keep `--json -` clean of their lines
        for k in sorted(set(sizes)):
            missions.append(_mission(k, out, say))
    rows = sweep_rows(missions)
    design = SWEEP_DESIGN | {"grid": "x".join(map(str, SWEEP_DESIGN["grid"]))}
    return {"design": design, "profile": "ideal", "speed": SWEEP_SPEED, "seed": 3, "rows": rows}


# ------------------------------------------------------------------------------- the run


def _machine() -> dict[str, Any]:
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {
        "date": time.strftime("%Y-%m-%d"),
        "machine": platform.machine(),
        "system": platform.system(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "load_average_1min_start": round(load[0], 2) if load else None,
    }


def run_bench(opts: BenchOptions) -> dict[str, Any]:
    """Every benchmark of the module docstring; returns the JSON document (also written/printed)."""
    from uavsearch.cli import bench_plots
    from uavsearch.cli.bench_runtimes import bench_runtimes
    from uavsearch.transport import bench_peers

    say = Progress("bench", enabled=opts.progress)
    peers_args = (opts.pick("peers_messages", 2000, 200), opts.pick("peers_rate", 300.0, 500.0))
    peers_burst = opts.pick("peers_burst", 5000, 500)
    bench_peers.check_request(*peers_args, peers_burst)  # refuse a bad request before any work
    check_sweep(opts.agents_sweep)
    t0 = time.monotonic()
    doc: dict[str, Any] = {"quick": opts.quick, "machine": _machine()}
    doc["belief_update"] = bench_belief(opts.pick("repeats", 200, 20), 2 if opts.quick else 5, say)
    doc["methods"] = bench_methods(opts.pick("trials", 10, 1), 1 if opts.quick else 2, say)
    doc["runtimes"] = bench_runtimes(opts.pick("runtime_scenes", 5, 1), say)
    judged = doc["runtimes"]["rows"][0]["ratio_to_lockstep"]
    say(f"runtimes: async {doc['runtimes']['goal']['judged_on']} CPU / lockstep CPU = {judged}")
    say("peers: publisher and receiver processes on loopback Zenoh")
    doc["peers"] = bench_peers.run_peers(
        peers_args[0], rate=peers_args[1], burst=peers_burst, warmup=20 if opts.quick else 100
    )
    goal = doc["peers"]["ratios"]["bus_vs_afr"]["p50"]
    say(f"peers: Bus p50 / asyncio-for-robotics p50 = {goal}")
    doc["agents_sweep"] = bench_agents(opts.agents_sweep, opts.out, say) if opts.agents_sweep else None
    opts.out.mkdir(parents=True, exist_ok=True)
    figures = {
        "grid_cost": bench_plots.plot_grid_cost(doc["belief_update"]["rows"], opts.out / "grid_cost.png"),
        "runtime_cost": bench_plots.plot_runtime_cost(doc["runtimes"], opts.out / "runtime_cost.png"),
    }
    if doc["agents_sweep"]:
        figures["team_cost"] = bench_plots.plot_team_cost(
            doc["agents_sweep"]["rows"], opts.out / "team_cost.png"
        )
    doc["figures"] = {k: str(v) for k, v in figures.items()}
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    doc["machine"]["load_average_1min_end"] = round(load[0], 2) if load else None
    doc["elapsed_s"] = round(time.monotonic() - t0, 1)
    if opts.json:
        write_json(doc, opts.json)
    if opts.json != "-":
        print(format_bench(doc))
        sys.stdout.flush()
    return doc


# ------------------------------------------------------------------------------- tables


def format_bench(doc: dict[str, Any]) -> str:
    """The figures of `run_bench` as tables, each with its same-run baseline."""
    from uavsearch.cli.bench_runtimes import runtimes_table

    parts = [_belief_table(doc["belief_update"]), _methods_table(doc["methods"])]
    parts += [runtimes_table(doc["runtimes"]), _peers_table(doc["peers"])]
    if doc.get("agents_sweep"):
        parts.append(_sweep_table(doc["agents_sweep"]))
    return "\n\n".join(parts)


def _belief_table(b: dict[str, Any]) -> str:
    head = (
        f"per-event belief update (Algorithm 1), best of {b['batches']} batches of {b['events_per_batch']} "
        f"events; numba = {b['numba_function']}, window = kernel_tol {b['window_kernel_tol']:g}"
    )
    rows = [
        (
            r["grid"],
            f"{r['numpy_us']:.1f}",
            f"{r['numba_us']:.1f}",
            f"{r['speedup']:.1f}x",
            f"{r['numba_window_us']:.1f}",
            f"{r['window_speedup']:.1f}x",
        )
        for r in b["rows"]
    ]
    header = ("grid", "numpy us", "numba us", "numpy/numba", "window us", "numpy/window")
    return head + "\n" + format_table(header, rows)


def _methods_table(m: dict[str, Any]) -> str:
    head = (
        f"seconds per lockstep trial (panel A, {m['scenes']} scenes, the same for every method, "
        f"best of {m['best_of']} each)"
    )
    rows = [(r["method"], f"{r['trial_s']:.3f}", f"{r['ratio_to_proposed']:.2f}x") for r in m["rows"]]
    return head + "\n" + format_table(("method", "s/trial", "vs proposed"), rows)


def _peers_table(p: dict[str, Any]) -> str:
    head = (
        f"pub/sub receive path, {p['payload']['bytes']} B pose envelopes: {p['messages']} paced slots at "
        f"{p['rate_slots_per_s']:g}/s (latency), bursts of {p['burst']} (throughput)"
    )
    rec, rat = p["receivers"], p["ratios"]
    rows = [
        (
            name,
            f"{rec[name]['latency_ms']['p50']:.3f}",
            f"{rec[name]['latency_ms']['p99']:.3f}",
            f"{rec[name]['throughput_msgs_per_s']:.0f}",
        )
        for name in ("bare", "afr", "bus")
    ]
    ratios = [
        (f"{a} / {b}",) + tuple(f"{rat[f'{a}_vs_{b}'][q]:.2f}x" for q in ("p50", "p99", "throughput"))
        for a, b in (("bus", "afr"), ("bus", "bare"), ("afr", "bare"))
    ]
    goal = rat["goal"]
    verdict = (
        f"goal: Bus p50 <= {goal['bus_vs_afr_p50_max']}x asyncio-for-robotics' p50: "
        f"{'met' if goal['met'] else 'NOT met'} ({rat['bus_vs_afr']['p50']:.2f}x)"
    )
    return "\n".join(
        (
            head,
            format_table(("receiver", "p50 ms", "p99 ms", "msgs/s"), rows),
            format_table(("ratio", "p50", "p99", "msgs/s"), ratios),
            verdict,
        )
    )


def _sweep_table(s: dict[str, Any]) -> str:
    head = (
        f"missions on this host ({s['design']['grid']}, {s['design']['targets']} targets, profile "
        f"{s['profile']}, speed {s['speed']:g}), ratios to the smallest team"
    )
    rows = [
        (
            r["agents"],
            f"{r['mission_time_s']:.0f}",
            f"{r['wall_s']:.1f}",
            f"{r['wall_ratio']:.2f}x",
            f"{r['mission_s_per_wall_s']:.1f}",
            f"{r['startup_s_max']:.1f}",
            f"{r['rss_mb_mean']:.0f}",
            f"{r['rss_mb_total']:.0f}",
            f"{r['rss_total_ratio']:.2f}x",
            r["end_reason"] or "",
        )
        for r in s["rows"]
    ]
    header: tuple[str, ...] = ("agents", "mission s", "wall s", "ratio", "mission/wall", "startup s")
    header += ("RSS/agent", "RSS total", "ratio", "end")
    return head + "\n" + format_table(header, rows)


# ------------------------------------------------------------------------------- command line


def _team_sizes(text: str) -> tuple[int, ...]:
    """`4,8,16`: two team sizes or more, each >= 1 (else argparse's error, exit code 2)."""
    try:
        sizes = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give team sizes like 4,8,16") from None
    if not sizes or min(sizes) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: every team size must be >= 1")
    if len(set(sizes)) < 2:
        raise argparse.ArgumentTypeError(f"{text!r}: give two team sizes or more (ratios to the smallest)")
    return tuple(sorted(set(sizes)))


def register_bench(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "bench",
        help="benchmarks, each a ratio to a baseline of the same run",
        description="Per-event belief update at 40x40..200x200 (numba against numpy); seconds per "
        "lockstep trial of every method against Proposed; CPU per simulated async mission against a "
        "lockstep trial of the same scenes (JSON key 'runtimes'); the Bus's receive path against a bare "
        "zenoh-python subscriber and asyncio-for-robotics' zenoh.Sub (JSON key 'peers'); optionally "
        "missions at several team sizes. Tables on stdout, PNGs in --out.",
    )
    p.add_argument("--json", metavar="PATH", help="write the figures as JSON to PATH ('-': stdout, no table)")
    p.add_argument(
        "--out", metavar="DIR", type=Path, default=Path("out/bench"), help="PNG folder (out/bench)"
    )
    p.add_argument("--quick", action="store_true", help="a fast smoke run: few repeats, short peer phases")
    for flag, kind, text in (
        ("--repeats", positive_int, "events per timed batch (default 200; quick 20)"),
        ("--trials", positive_int, "scenes per method (default 10; quick 1)"),
        (
            "--runtime-scenes",
            positive_int,
            "scenes of the lockstep vs async CPU section (default 5; quick 1)",
        ),
        ("--peers-messages", positive_int, "paced slots (default 2000; quick 200)"),
        ("--peers-rate", positive_float, "paced slots per second (default 300; quick 500)"),
        ("--peers-burst", positive_int, "messages per burst (default 5000; quick 500)"),
    ):
        p.add_argument(flag, metavar="HZ" if flag == "--peers-rate" else "N", type=kind, help=text)
    p.add_argument(
        "--agents-sweep",
        type=_team_sizes,
        default=(),
        metavar="K,K,...",
        help="also run a mission at each team size (80x80, 6 targets, ideal, speed 20); off by default",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    opts = BenchOptions(
        json=args.json,
        out=args.out,
        quick=args.quick,
        repeats=args.repeats,
        trials=args.trials,
        runtime_scenes=args.runtime_scenes,
        peers_messages=args.peers_messages,
        peers_rate=args.peers_rate,
        peers_burst=args.peers_burst,
        agents_sweep=args.agents_sweep,
        progress=not args.quiet,
    )
    try:
        run_bench(opts)
    except ValueError as exc:
        print(f"uavsearch bench: {one_line(exc)}", file=sys.stderr)
        return 2
    except (RuntimeError, TimeoutError) as exc:
        print(f"uavsearch bench: {one_line(exc)}", file=sys.stderr)
        return 1
    return 0

"""`uavsearch study ablation`: every reading of the paper that the core leaves to a `SearchParams`
choice, paired against today's defaults (issue 23, docs/ablation.md). The plan, the paired tests
and the tables are `uavsearch.sim.ablation`'s; this shell runs the lockstep trials (every core,
`--workers`, or a Dask cluster), prints the two tables and writes `ablation.md` and
`ablation.json` under `--out`."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from uavsearch.cli.options import positive_int
from uavsearch.cli.output import Progress, check_writable, format_table, one_line, write_json
from uavsearch.sim.metrics import TrialMetrics

DEFAULT_REPS = 50
"""Scenes per panel when --reps is not given: Table 5's 50."""


def _fail(message: str, code: int = 2) -> int:
    print(f"uavsearch study ablation: {message}", file=sys.stderr)
    return code


def _refused(args: argparse.Namespace) -> str | None:
    """The `study` options that mean nothing here, as a one-line refusal naming the value."""
    if args.runtime != "lockstep":
        return f"--runtime {args.runtime}: the ablation runs the lockstep reference only"
    if args.repeat != "scenes":
        return f"--repeat {args.repeat}: the ablation pairs scenes (the panels' and Table 7's scene seeds)"
    if args.rows:
        return (
            f"--rows {' '.join(args.rows)}: the ablation has no Table 7/8 row selection; use --alternatives"
        )
    return None


def _run(plan: Any, args: argparse.Namespace, say: Progress) -> list[TrialMetrics]:
    from uavsearch.sim.sweep import map_ordered, run_job

    total = len(plan.jobs)
    step = max(1, total // 20)

    def report(done: int, n: int, _index: int, t: TrialMetrics) -> None:
        if done % step == 0 or done == n:
            eta = say.elapsed * (n - done) / done
            say(f"[{'#' * (20 * done // n):<20}] {done}/{n} trials, ~{eta:.0f}s left")

    return map_ordered(
        run_job, plan.jobs, workers=args.workers, cluster=args.cluster, progress=report, chunksize=10
    )


def _print_tables(doc: dict[str, Any]) -> None:
    from uavsearch.sim.ablation import (
        FIT_HEADER,
        OTHERS_HEADER,
        PROPOSED_HEADER,
        fit_rows,
        other_rows,
        proposed_rows,
    )

    print(f"Proposed, paired against today's defaults ({doc['reps']} scenes per panel, seed {doc['seed']})")
    print(format_table(PROPOSED_HEADER, proposed_rows(doc), align="<" + ">" * 6))
    print()
    print(f"Static Voronoi payload values (Δ) and C_all; Table 7 rows 5 and 8 ({doc['t7_reps']} repetitions)")
    print(format_table(OTHERS_HEADER, other_rows(doc), align="<" + ">" * 8))
    print()
    print("Against the paper: mean [95% CI]; ✓ where the paper's figure lies inside")
    print(format_table(FIT_HEADER, fit_rows(doc), align="<" + ">" * 6))


def cmd_ablation(args: argparse.Namespace) -> int:
    from uavsearch.sim.ablation import ablation_document, ablation_md, plan_ablation
    from uavsearch.sim.sweep import ClusterError

    refused = _refused(args)
    if refused:
        return _fail(refused)
    out = "out/studies/ablation" if args.out is None else args.out
    reps = DEFAULT_REPS if args.reps is None else args.reps
    try:
        plan = plan_ablation(reps, args.seed, args.t7_reps, args.alternatives)
        check_writable(out, args.json)
    except ValueError as exc:
        return _fail(one_line(exc))
    say = Progress("study ablation", enabled=not args.quiet)
    say(f"{len(plan.configs)} configurations, {len(plan.jobs)} lockstep trials")
    t0 = time.monotonic()
    try:
        results = _run(plan, args, say)
    except ClusterError as exc:
        return _fail(one_line(exc))
    doc = ablation_document(plan, results)
    doc["wall_s"] = round(time.monotonic() - t0, 1)
    doc["cluster" if args.cluster else "workers"] = args.cluster or args.workers or "every core"
    if out:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "ablation.md").write_text(ablation_md(doc), encoding="utf-8")
        write_json(doc, folder / "ablation.json")
    if args.json:
        write_json(doc, args.json)
    if args.json != "-":
        _print_tables(doc)
        where = f"; ablation.md, ablation.json in {out}" if out else ""
        print(
            f"{len(plan.alternatives)} alternatives, {len(plan.jobs)} trials in {doc['wall_s']:.1f}s{where}"
        )
    return 0


def add_ablation_arguments(p: argparse.ArgumentParser) -> None:
    """The options only `study ablation` takes (the other studies refuse them)."""
    p.add_argument(
        "--t7-reps",
        type=positive_int,
        default=20,
        help="ablation: repetitions of Table 7's rows 5 and 8 (default 20, the paper's)",
    )
    p.add_argument(
        "--alternatives",
        nargs="+",
        metavar="ALT",
        help="ablation: only these alternatives, FIELD=VALUE or FIELD (default every one)",
    )

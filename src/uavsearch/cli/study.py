"""`uavsearch study sensitivity|scalability`: the paper's secondary studies, Table 7 (one factor at a
time: eta, r, sigma, eps_d) and Table 8 (team size, target count, layout, the 60x60 map), Proposed
only, with the paper's figures beside ours.

The rows, the repetition design (the paper's "fixed-design repetitions" are undefined; the choice
is `uavsearch.sim.studies`'s docstring) and the aggregation live in `uavsearch.sim.studies`; this
shell runs the trials in the lockstep reference (every core, or a Dask cluster), in the simulated
agent runtime (`--runtime async`, ideal profile, the paper's protocol) or as real Zenoh missions
(`--runtime zenoh`, one at a time at `--speed`; slow, for small `--reps`), and writes to `--out`:
`table7.md` or `table8.md`, `trials.csv` (one line per row and repetition; shared trials keep one
`trial` id) and `study.json` (the document `--json` prints)."""

from __future__ import annotations

import argparse
import csv
import hashlib
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uavsearch.cli.ablation import add_ablation_arguments
from uavsearch.cli.options import add_sweep_arguments, non_negative_int, positive_float, positive_int
from uavsearch.cli.output import Progress, check_writable, format_table, one_line, write_json
from uavsearch.cli.report import TRIAL_FIELDS
from uavsearch.sim.metrics import TrialMetrics
from uavsearch.sim.studies import REPEAT_MODES, STUDIES, StudyJob, StudyPlan

RUNTIMES = ("lockstep", "async", "zenoh")
CSV_FIELDS = (
    "row",
    "key",
    "factor",
    "value",
    "rep",
    "trial",
    "design",
    "outcome_rep",
    *TRIAL_FIELDS,
    "C_end",
    "targets_found",
    "sensing_actions",
    "mission_time_s",
)


# ------------------------------------------------------------------------------------------ trials


def run_plan(
    plan: StudyPlan,
    runtime: str = "lockstep",
    *,
    workers: int | None = None,
    cluster: str | None = None,
    speed: float = 50.0,
    say: Progress | None = None,
) -> list[TrialMetrics]:
    """The plan's distinct trials in `runtime`, results in plan order (neither `workers` nor
    `cluster` changes one: each trial is a pure function of its job)."""
    from uavsearch.sim.studies import run_study_job
    from uavsearch.sim.sweep import map_ordered

    report = _progress(say, len(plan.jobs)) if say else None
    if runtime == "lockstep":
        return map_ordered(run_study_job, plan.jobs, workers=workers, cluster=cluster, progress=report)
    if runtime in ("async", "zenoh"):
        from uavsearch.transport.logs import configure_logging

        configure_logging("error")  # the shim's and the launcher's info lines would flood stderr
    if runtime == "async":
        return map_ordered(
            async_trial, plan.jobs, workers=workers, cluster=cluster, progress=report,
            initializer=_quiet_worker,
        )  # fmt: skip
    if runtime == "zenoh":
        out = []
        for i, job in enumerate(plan.jobs):
            out.append(zenoh_trial(job, speed))
            if report is not None:
                report(i + 1, len(plan.jobs), i, out[-1])
        return out
    raise ValueError(f"--runtime {runtime!r}: choose one of {', '.join(RUNTIMES)}")


def _overrides(job: StudyJob) -> dict[str, Any]:
    """The trial's SearchParams values that differ from Table 3 (the agents fit the rest to the scene)."""
    return job.params.model_dump(mode="json", exclude_defaults=True)


def _run_seed(job: StudyJob) -> int:
    h = hashlib.blake2b(repr(job.key()).encode(), digest_size=4)
    return int.from_bytes(h.digest(), "big")


def _metrics(doc: dict[str, Any], job: StudyJob) -> TrialMetrics:
    """A mission's metrics document as the trial's metrics; a mission that did not measure them fails."""
    missing = [f for f in TRIAL_FIELDS[1:] if doc.get(f) is None]
    if missing:
        raise RuntimeError(
            f"scene {job.scene_seed} of {job.design.name}: the mission measured no {missing[0]} "
            f"(end_reason {doc.get('end_reason')!r}, failure {doc.get('failure')!r})"
        )
    extra = ("C_end", "targets_found", "sensing_actions", "mission_time_s", "end_reason", "wall_s")
    values = {f: doc[f] for f in TRIAL_FIELDS[1:]} | {f: doc.get(f) for f in extra if f in doc}
    return TrialMetrics.model_validate({**values, "scene_seed": job.scene_seed})


def async_trial(job: StudyJob) -> TrialMetrics:
    """One trial in the simulated agent runtime (ideal profile, the paper's protocol)."""
    from uavsearch.agents.simulate import SimulatedMission, simulate_mission

    run = SimulatedMission(
        scene=job.scene(), method=job.method, profile="ideal", run_seed=_run_seed(job), params=_overrides(job)
    )
    return _metrics(simulate_mission(run), job)


def zenoh_trial(job: StudyJob, speed: float) -> TrialMetrics:
    """One real mission over Zenoh (router, monitor, one process per UAV, on loopback)."""
    from uavsearch.agents.stress import fly_zenoh_mission

    doc, _rc = fly_zenoh_mission(
        job.scene(), method=job.method, profile="ideal", speed=speed, params=_overrides(job)
    )
    return _metrics(doc, job)


def _quiet_worker() -> None:
    """Worker processes of the async runtime log errors only."""
    from uavsearch.transport.logs import configure_logging

    configure_logging("error", force=True)


def _progress(say: Progress, total: int) -> Callable[[int, int, int, TrialMetrics], None]:
    """A progress line at every 5% of the trials (and the last), with an estimate of the time left."""
    step = max(1, total // 20)

    def report(done: int, n: int, _index: int, t: TrialMetrics) -> None:
        if done % step and done != n:
            return
        eta = say.elapsed * (n - done) / done
        say(
            f"[{'#' * (20 * done // n):<20}] {done}/{n} trials, ~{eta:.0f}s left (last: scene {t.scene_seed})"
        )

    return report


# ----------------------------------------------------------------------------------------- outputs


def write_trials_csv(doc: dict[str, Any], path: Path) -> None:
    """One line per (row, repetition); the rows that share trials (Table 7's defaults) repeat the
    same `trial` id and figures."""
    trials = doc["trials"]
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in doc["rows"]:
            for rep, j in enumerate(r["trials"]):
                w.writerow(
                    {"row": r["index"], "key": r["key"], "factor": r["factor"], "value": r["value"],
                     "rep": rep, **trials[j]}
                )  # fmt: skip


def stdout_table(doc: dict[str, Any]) -> str:
    """The terminal's view of the table: ours and the paper's means, P_succ, what differs."""
    header = ("#", "factor", "value", "C_first", "paper", "C_all", "paper", "P_succ", "paper", "beyond CI")
    rows = [
        (
            r["index"], r["factor"], r["value"], f"{r['C_first']['mean']:.3f}",
            f"{r['paper']['C_first']['mean']:.3f}", f"{r['C_all']['mean']:.3f}",
            f"{r['paper']['C_all']['mean']:.3f}", f"{r['P_succ']:.2f}", f"{r['paper']['P_succ']:.2f}",
            ", ".join(r["beyond_ci"]) or "-",
        )
        for r in doc["rows"]
    ]  # fmt: skip
    return format_table(header, rows, align="><<>>>>>><")


def _fail(message: str, code: int = 2) -> int:
    print(f"uavsearch study: {message}", file=sys.stderr)
    return code


def cmd_study(args: argparse.Namespace) -> int:
    from uavsearch.sim.studies import check_plan, plan_study, study_document, study_table_md
    from uavsearch.sim.sweep import ClusterError

    if args.study == "ablation":
        from uavsearch.cli.ablation import cmd_ablation

        return cmd_ablation(args)
    if args.alternatives or args.t7_reps != 20:
        flag = "--alternatives" if args.alternatives else "--t7-reps"
        return _fail(f"{flag}: only `study ablation` takes it, not `study {args.study}`")
    args.reps = 20 if args.reps is None else args.reps
    out = f"out/studies/{args.study}" if args.out is None else args.out
    if args.runtime == "zenoh" and args.cluster:
        return _fail("--cluster: zenoh missions fly on this machine, one at a time; drop --cluster")
    try:
        plan = plan_study(args.study, args.reps, args.seed, args.repeat, args.rows)
        check_writable(out, args.json)
        check_plan(plan)  # a design that cannot be placed: refused before any trial
    except ValueError as exc:
        return _fail(one_line(exc))
    say = Progress(f"study {args.study}", enabled=not args.quiet)
    t0 = time.monotonic()
    try:
        results = run_plan(
            plan, args.runtime, workers=args.workers, cluster=args.cluster, speed=args.speed, say=say
        )  # fmt: skip
    except ClusterError as exc:
        return _fail(one_line(exc))
    except RuntimeError as exc:  # a mission that measured nothing
        return _fail(one_line(exc), code=1)
    doc = study_document(plan, results, args.runtime)
    doc["wall_s"] = round(time.monotonic() - t0, 1)
    doc["cluster" if args.cluster else "workers"] = args.cluster or (
        1 if args.runtime == "zenoh" else args.workers or os.cpu_count() or 1
    )
    if out:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / f"table{doc['table']}.md").write_text(study_table_md(doc), encoding="utf-8")
        write_trials_csv(doc, folder / "trials.csv")
        write_json(doc, folder / "study.json")
    if args.json:
        write_json(doc, args.json)
    if args.json != "-":
        print(stdout_table(doc))
        where = f"; table{doc['table']}.md, trials.csv, study.json in {out}" if out else ""
        print(f"{len(plan.rows)} rows x {plan.reps} repetitions ({len(plan.jobs)} distinct trials, "
              f"{args.runtime}) in {doc['wall_s']:.1f}s{where}")  # fmt: skip
    return 0


HELP = """`study ablation` runs every reading of the text that the core leaves to a SearchParams choice
against today's defaults, on panels A and B (Proposed and Static Voronoi, REPS scenes each, default
50) and Table 7's rows 5 and 8, and writes ablation.md and ablation.json under --out
(docs/ablation.md).

Otherwise, runs the paper's Table 7 (sensitivity: eta, r, sigma, eps_d one at a time, 16 rows) or
Table 8 (scalability: team size, target count, six-target layout, the 60x60 far map; 11 rows) for
the Proposed method, REPS repetitions per row, and writes tableN.md (ours with 95% CIs beside the
paper's figures), trials.csv and study.json under --out.

Repetition design (the paper's "fixed-design repetitions" are undefined; --repeat): `scenes`
(default): repetition i of a row is scene seed SEED+i of the row's scene design (Table 7: the
table8:NT=3 design, four corner-box UAVs and one three-target cluster on 40x40, for every row;
Table 8: each case's preset) with that scene's matched sensor outcomes. Table 7's rows fly the same
scenes and outcome streams, and its four default rows are the same trials, computed once (with the
same SEED, Table 8's N_T = 3 row too). `outcomes`: one fixed scene per row (seed SEED) and REPS
sensor-outcome streams. Deterministic: neither --workers nor --cluster changes a result."""


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "study",
        help="the paper's secondary studies: Table 7 (sensitivity), Table 8 (scalability); the ablation",
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example: uavsearch study sensitivity --reps 20 --seed 1 --out out/results/sensitivity",
    )
    p.add_argument(
        "study",
        choices=(*STUDIES, "ablation"),
        help="sensitivity (Table 7), scalability (Table 8), or ablation (the readings of the text where the "
        "paper is silent, paired against today's defaults: docs/ablation.md)",
    )
    p.add_argument(
        "--reps",
        type=positive_int,
        default=None,
        help="repetitions per row (default 20, the paper's); ablation: scenes per panel (default 50)",
    )
    add_ablation_arguments(p)
    p.add_argument("--seed", type=non_negative_int, default=1, help="first scene seed (default 1)")
    p.add_argument(
        "--runtime",
        choices=RUNTIMES,
        default="lockstep",
        help="lockstep: the paper's synchronous reference (default); async: the agent runtime's code on a "
        "virtual clock (ideal profile); zenoh: real agent processes over Zenoh on loopback, one mission "
        "at a time on this machine (slow; not with --cluster)",
    )
    p.add_argument(
        "--repeat",
        choices=REPEAT_MODES,
        default="scenes",
        help="repetition design (see above; default scenes)",
    )
    p.add_argument(
        "--rows",
        nargs="+",
        metavar="ROW",
        help="only these rows: 1-based numbers or keys, comma- or space-separated (Table 7: eta=0.5, "
        "r=3, sigma=2.2, eps_d=0.10, ...; Table 8: K=2, NT=6, compact, two-clusters, dispersed, 60x60)",
    )
    add_sweep_arguments(p)
    p.add_argument("--speed", type=positive_float, default=50.0, help="zenoh: mission speed-up (default 50)")
    p.add_argument(
        "--out",
        metavar="DIR",
        help="write tableN.md, trials.csv and study.json here (default out/studies/STUDY; '' for none)",
    )
    p.add_argument("--json", metavar="PATH", help="write the document as JSON to PATH ('-' for stdout)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_study)

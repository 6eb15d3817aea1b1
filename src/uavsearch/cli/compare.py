"""`uavsearch compare`: the paper's comparison (Tables 5 and 6) on matched scenes, every method on
the same scenes and sensor outcomes, trials on every core, with the paper's figures beside ours.

Writes to `--out DIR`: `table5.md`, `table6.md`, `paired.md` (every metric against the baseline:
mean difference, 95% CI and p of the paired t-test), `trials.csv` (one row per trial) and
`compare.json` (the document `--json` prints)."""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from uavsearch.cli.options import (
    add_set_argument,
    add_sweep_arguments,
    non_negative_int,
    params_from_args,
    positive_int,
)
from uavsearch.cli.output import Progress, format_table, refused_output, write_json
from uavsearch.cli.report import TRIAL_FIELDS
from uavsearch.methods import get_method, method_names, paper_methods
from uavsearch.model.params import SearchParams
from uavsearch.sim import paper
from uavsearch.sim.metrics import TrialMetrics, paired_test
from uavsearch.sim.sweep import ClusterError, default_workers

PAIRED_METRICS = TRIAL_FIELDS[1:]  # every per-trial metric (`success` is P_succ)
CSV_FIELDS = (
    "panel",
    "method",
    *TRIAL_FIELDS,
    "C_end",
    "targets_found",
    "sensing_actions",
    "cycles",
    "mission_time_s",
)
PANEL_TITLES = {"A": "boundary-crossing scenes", "B": "broader randomized scenes"}


def parse_methods(tokens: Sequence[str]) -> list[str]:
    """`all`, or method names separated by commas or spaces (in the order given, no repeats)."""
    names = [n for t in tokens for n in t.split(",") if n]
    if names == ["all"]:
        return paper_methods()
    if not names:
        raise ValueError("--methods: give 'all' or method names")
    if "all" in names:
        raise ValueError("--methods: 'all' stands alone; or list the methods")
    known = method_names()
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f"--methods: unknown method {bad[0]!r}; choose 'all' or from {', '.join(known)}")
    return list(dict.fromkeys(names))


def _row_name(method: str) -> str:
    """A method's row label: the paper's name for its methods, the registered name otherwise."""
    return get_method(method).paper_name or method


def baseline_of(methods: Sequence[str]) -> str:
    """The method every other is paired against: proposed when compared, else the first."""
    return "proposed" if "proposed" in methods else methods[0]


def run_comparison(
    panels: Sequence[str],
    scenes: int,
    seed: int,
    methods: Sequence[str],
    params: SearchParams,
    workers: int | None,
    say: Progress | None = None,
    cluster: str | None = None,
) -> dict[str, Any]:
    """Every (panel, method, scene) trial, on `workers` processes or the Dask scheduler at `cluster`
    (`uavsearch.sim.sweep.map_ordered`); the JSON document of the comparison."""
    from uavsearch.cli.report import experiment_document
    from uavsearch.sim.lockstep import scene_seeds
    from uavsearch.sim.sweep import TrialJob, run_jobs

    jobs = [TrialJob(m, p, s, params) for p in panels for m in methods for s in scene_seeds(seed, scenes)]
    results = run_jobs(jobs, workers, _progress_bar(say, len(jobs)) if say else None, cluster=cluster)
    base = baseline_of(methods)
    doc: dict[str, Any] = {"panels": {}, "baseline": base}
    for p in panels:
        by_method: dict[str, list[TrialMetrics]] = {m: [] for m in methods}
        for job, t in zip(jobs, results, strict=True):
            if job.panel == p:
                by_method[job.method].append(t)
        doc["panels"][p] = {
            "scenes": scenes,
            "seed": seed,
            "methods": {m: experiment_document(m, p, scenes, seed, ts) for m, ts in by_method.items()},
            "paired": {m: paired_metrics(ts, by_method[base]) for m, ts in by_method.items() if m != base},
        }
    return doc


def paired_metrics(trials: Sequence[TrialMetrics], base: Sequence[TrialMetrics]) -> dict[str, Any]:
    return {
        f: paired_test([float(getattr(t, f)) for t in trials], [float(getattr(b, f)) for b in base])
        for f in PAIRED_METRICS
    }


def _progress_bar(say: Progress, total: int) -> Any:
    """A progress line at every 5% of the trials (and the last), with an estimate of the time left."""
    step = max(1, total // 20)

    def report(done: int, n: int, job: Any, t: TrialMetrics) -> None:
        if done % step and done != n:
            return
        eta = say.elapsed * (n - done) / done
        bar = "#" * (20 * done // n)
        say(
            f"[{bar:<20}] {done}/{n} trials, ~{eta:.0f}s left "
            f"(last: {job.method} {job.panel} {job.scene_seed})"
        )

    return report


# ----------------------------------------------------------------------------------------- tables


def _ms(d: Any, digits: int = 3) -> str:
    mean, sd = (d["mean"], d["sd"]) if isinstance(d, dict) else d
    return f"{mean:,.{digits}f} ± {sd:,.{digits}f}"


def _ps(value: float, lo: float, hi: float) -> str:
    return f"{value:.3f} [{lo:.3f}, {hi:.3f}]"


def table5_md(doc: dict[str, Any]) -> str:
    """Table 5, one section per panel: each method's row, and the paper's row under it."""
    out = ["# Table 5: coverage-based comparison (ours, with the paper's row under each)", ""]
    for p, panel in doc["panels"].items():
        out += [
            f"## Panel {p}: {PANEL_TITLES.get(p, p)} ({panel['scenes']} scenes from seed {panel['seed']})",
            "",
        ]
        out += ["| Method | | C_first | C_all | P_succ [95% CI] | ρ_rev |", "|---|---|---|---|---|---|"]
        for m, d in panel["methods"].items():
            s = d["summary"]
            ps = s["P_succ"]
            out.append(
                f"| {_row_name(m)} | ours | {_ms(s['C_first'])} | {_ms(s['C_all'])} | "
                f"{_ps(ps['value'], *ps['ci95'])} | {_ms(s['rho_rev'])} |"
            )
            ref = paper.TABLE5.get(p, {}).get(m)
            if ref:
                out.append(
                    f"| | paper | {_ms(ref['C_first'])} | {_ms(ref['C_all'])} | {_ps(*ref['P_succ'])} | "
                    f"{_ms(ref['rho_rev'])} |"
                )
        out.append("")
    return "\n".join(out)


def table6_md(doc: dict[str, Any]) -> str:
    """Table 6 per panel: motion and application-layer communication, the payload ratio to the
    baseline, and the paper's rows (which exist for panel B only)."""
    base = doc["baseline"]
    out = ["# Table 6: team motion and application-layer communication", ""]
    out.append(
        "Payload values count scalars (the paper's unit); bytes are the msgpack bodies sent. "
        f"The paper gives Table 6 for panel {paper.TABLE6_PANEL} only."
    )
    for p, panel in doc["panels"].items():
        out += ["", f"## Panel {p}: {PANEL_TITLES.get(p, p)}", ""]
        out += [
            f"| Method | | L_team | N_msg | Payload values | B_payload (bytes) | bytes / {base} |",
            "|---|---|---|---|---|---|---|",
        ]
        ref_bytes = panel["methods"][base]["summary"]["payload_bytes"]["mean"]
        for m, d in panel["methods"].items():
            s = d["summary"]
            ratio = s["payload_bytes"]["mean"] / ref_bytes if ref_bytes else math.nan
            out.append(
                f"| {_row_name(m)} | ours | {_ms(s['L_team'], 1)} | {_ms(s['N_msg'], 1)} | "
                f"{_ms(s['payload_values'], 1)} | {_ms(s['payload_bytes'], 1)} | {ratio:.2f} |"
            )
            ref = paper.TABLE6.get(m) if p == paper.TABLE6_PANEL else None
            if ref:
                pb = paper.TABLE6[base]["payload_bytes"][0] if base in paper.TABLE6 else math.nan
                out.append(
                    f"| | paper | {_ms(ref['L_team'], 1)} | {_ms(ref['N_msg'], 1)} | "
                    f"{_ms(ref['payload_values'], 1)} | {_ms(ref['payload_bytes'], 1)} | "
                    f"{ref['payload_bytes'][0] / pb:.2f} |"
                )
    return "\n".join(out) + "\n"


def paired_md(doc: dict[str, Any]) -> str:
    """Every metric of every method against the baseline: difference, 95% CI, p."""
    base = doc["baseline"]
    out = [f"# Paired differences against {base} (method − {base}, matched scenes)", ""]
    out.append("Mean difference [two-sided 95% CI] (p, paired t-test). `success` is P_succ.")
    for p, panel in doc["panels"].items():
        out += ["", f"## Panel {p}", "", "| Method | " + " | ".join(PAIRED_METRICS) + " |"]
        out.append("|---" * (len(PAIRED_METRICS) + 1) + "|")
        for m, metrics in panel["paired"].items():
            cells = [_paired_cell(metrics[f], f) for f in PAIRED_METRICS]
            out.append(f"| {_row_name(m)} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def _paired_cell(d: dict[str, Any], field: str) -> str:
    digits = 3 if field in ("C_first", "C_all", "success", "rho_rev") else 1
    lo, hi = d["ci95"]
    p = d["p"]
    pt = f"{p:.2g}" if p >= 1e-4 else f"{p:.1e}"
    return f"{d['diff']:+,.{digits}f} [{lo:+,.{digits}f}, {hi:+,.{digits}f}] (p={pt})"


def beyond_ci(doc: dict[str, Any]) -> dict[str, list[str]]:
    """Per method, the figures where the paper's mean lies outside our 95% CI (t-interval of the
    mean over the scenes; Wilson for P_succ): Table 5 on both panels, Table 6 on the paper's panel."""
    from scipy import stats

    out: dict[str, list[str]] = {}
    for p, panel in doc["panels"].items():
        for m, d in panel["methods"].items():
            s, n = d["summary"], panel["scenes"]
            half_t = float(stats.t.ppf(0.975, n - 1)) / math.sqrt(n) if n > 1 else math.inf
            ref5 = paper.TABLE5.get(p, {}).get(m, {})
            ref6 = paper.TABLE6.get(m, {}) if p == paper.TABLE6_PANEL else {}
            notes = out.setdefault(m, [])
            for f, ref in [*ref5.items(), *ref6.items()]:
                if f == "P_succ":
                    lo, hi = s["P_succ"]["ci95"]
                    ours = s["P_succ"]["value"]
                else:
                    ours, half = s[f]["mean"], s[f]["sd"] * half_t
                    lo, hi = ours - half, ours + half
                if not lo <= ref[0] <= hi:
                    digits = 3 if f in ("C_first", "C_all", "P_succ", "rho_rev") else 1
                    notes.append(f"{p}: {f} {ours:,.{digits}f} [{lo:,.{digits}f}, {hi:,.{digits}f}] "
                                 f"(paper {ref[0]:,.{digits}f})")  # fmt: skip
    return out


def write_trials_csv(doc: dict[str, Any], path: Path) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for p, panel in doc["panels"].items():
            for m, d in panel["methods"].items():
                for t in d["trials"]:
                    w.writerow({"panel": p, "method": m, **t})


def stdout_summary(doc: dict[str, Any]) -> str:
    """What the terminal shows: Table 5/6 style rows per panel and the C paired differences."""
    from uavsearch.cli.report import summary_table

    lines = []
    base = doc["baseline"]
    for p, panel in doc["panels"].items():
        lines.append(
            f"panel {p} ({PANEL_TITLES.get(p, p)}), {panel['scenes']} scenes from seed {panel['seed']}"
        )
        lines.append(summary_table([(m, d["summary"]) for m, d in panel["methods"].items()]))
        rows = [
            [m, *(_paired_cell(panel["paired"][m][f], f) for f in ("C_first", "C_all"))]
            for m in panel["paired"]
        ]
        if rows:
            lines.append(f"\npaired differences against {base} (mean [95% CI] (p))")
            lines.append(format_table(("method", "dC_first", "dC_all"), rows, widths=(16, 36, 36)))
        lines.append("")
    return "\n".join(lines)


def cmd_compare(args: argparse.Namespace) -> int:
    try:
        methods = parse_methods(args.methods)
        params = params_from_args(args)
    except ValueError as exc:
        print(f"uavsearch compare: {exc}", file=sys.stderr)
        return 2
    if params.protocol != "paper":
        print("uavsearch compare: the lockstep reference runs the paper's protocol", file=sys.stderr)
        return 2
    if params.termination != "oracle":
        why = "the lockstep reference ends trials at the paper's T_end (termination=oracle)"
        print(f"uavsearch compare: {why}; a team that stops by itself flies in stress", file=sys.stderr)
        return 2
    if refused_output("compare", args.out, args.json):  # before the work, not after
        return 2
    panels = ["A", "B"] if args.panel == "both" else [args.panel]
    say = Progress("compare", enabled=not args.quiet)
    t0 = time.monotonic()
    try:
        doc = run_comparison(panels, args.scenes, args.seed, methods, params, args.workers, say, args.cluster)
    except ClusterError as exc:
        print(f"uavsearch compare: {exc}", file=sys.stderr)
        return 2
    doc["wall_s"] = round(time.monotonic() - t0, 1)
    if args.cluster:
        doc["cluster"] = args.cluster
    else:
        doc["workers"] = args.workers or default_workers()
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "table5.md").write_text(table5_md(doc))
        (out / "table6.md").write_text(table6_md(doc))
        (out / "paired.md").write_text(paired_md(doc))
        write_trials_csv(doc, out / "trials.csv")
        write_json(doc, str(out / "compare.json"))
    if args.json:
        write_json(doc, args.json)
    if args.json != "-":
        print(stdout_summary(doc))
        n = len(panels) * len(methods) * args.scenes
        where = f"; tables in {args.out}" if args.out else ""
        print(f"{n} trials in {doc['wall_s']:.1f}s{where}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "compare",
        help="the paper's comparison (Tables 5 and 6): methods on the same matched scenes",
        description="Every method on the same matched scenes (trial i of a panel uses scene seed SEED+i), "
        "trials on every core (--workers) or on a Dask cluster (--cluster); Tables 5 and 6 beside the "
        "paper's rows, paired differences against proposed (t-test), a CSV of every trial. "
        "Deterministic: neither --workers nor --cluster changes a result.",
    )
    p.add_argument("--panel", choices=("A", "B", "both"), default="A", help="A, B or both (default A)")
    p.add_argument("--scenes", type=positive_int, default=20, help="scenes per panel (default 20)")
    p.add_argument("--seed", type=non_negative_int, default=11, help="first scene seed (default 11)")
    p.add_argument(
        "--methods",
        nargs="+",
        default=["all"],
        metavar="M",
        help="'all' (default: the paper's eight) or method names, comma- or space-separated "
        "(`uavsearch methods` lists them)",
    )
    add_sweep_arguments(p)
    p.add_argument(
        "--out",
        metavar="DIR",
        default="out/compare",
        help="write table5.md, table6.md, paired.md, trials.csv, compare.json here (default out/compare; "
        "'' for none)",
    )
    add_set_argument(p)
    p.add_argument(
        "--early-balance", action="store_true", help="trigger (40) as chi_nbr & chi_req & (chi_dep | chi_bal)"
    )
    p.add_argument("--json", metavar="PATH", help="write the document as JSON to PATH ('-' for stdout)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_compare)

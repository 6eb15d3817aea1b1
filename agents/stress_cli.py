"""`uavsearch stress`: the shell over `uavsearch.agents.stress` (rows, summary, plots, replay)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from uavsearch.cli.options import add_sweep_arguments, non_negative_int, positive_float, positive_int
from uavsearch.cli.output import Progress, check_writable, write_json
from uavsearch.methods import method_names

PROTOCOLS = ("paper", "robust")


def _fail(message: str) -> SystemExit:
    """A bad argument: the message on stderr and exit code 2 (as argparse's own errors)."""
    print(f"uavsearch stress: {message}", file=sys.stderr)
    return SystemExit(2)


HELP = """Run many missions under fault profiles, one row per (profile, protocol, scene), and write the
rows, a summary per (profile, protocol) and plots of the invariants.

--runtime async (default) is the deterministic simulation of the agent runtime (the real agent and
monitor code on a virtual clock and an in-memory network, through the same fault shim): rows run on
every core (--workers) or on a Dask cluster (--cluster ADDRESS), with the same results either way,
and any row replays bit for bit with --replay ROW.json. --runtime zenoh flies real agent
processes over Zenoh through the shim, one mission at a time at --speed.

A row's seeds depend only on (--seed, profile, scene): scene_seed = SEED + i, run_seed (the fault
streams) a hash of (SEED, profile name, scene_seed). Both protocols of a scene meet the same fault
streams. JSON: {"runtime", "rows": [{"profile", "protocol", "scene_seed", "run_seed", "C_first",
"C_all", "success", "rho_rev", "double_owned_max", "orphan_cells_end", "dsf_consistency", "N_msg",
"payload_bytes", ...}], "summary": [...]}."""


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("stress", help="many faulty missions: rows, invariants, replay", description=HELP)
    p.add_argument("--runtime", choices=("async", "zenoh"), default="async")
    p.add_argument(
        "--profiles",
        default="lossy-30,bursty,partition,laggy",
        help="comma-separated profile names or TOML paths (default lossy-30,bursty,partition,laggy)",
    )
    p.add_argument("--protocols", default="paper,robust", help="comma-separated: paper, robust")
    p.add_argument(
        "--scenes", type=positive_int, default=10, help="scenes per (profile, protocol) (default 10)"
    )
    p.add_argument("--seed", type=non_negative_int, default=9, help="first scene seed (default 9)")
    p.add_argument("--panel", choices=("A", "B"), default="A")
    p.add_argument("--method", choices=method_names(), default="proposed")
    p.add_argument(
        "--termination",
        choices=("oracle", "local", "both"),
        default="oracle",
        help="oracle: the paper's T_end, the monitor stops the team when the team-wide union crosses "
        "coverage_stop (default); local: every UAV stops on the team's own gossiped decision, and the "
        "rows carry termination lag, early stops and UAVs that never stopped; both: every row under "
        "each rule (same scenes and fault streams), with the paired cost of the local rule "
        "(C_first, C_all, P_succ: local - oracle, 95%% CI)",
    )
    add_sweep_arguments(p, zenoh=True)
    p.add_argument(
        "--speed", type=positive_float, default=50.0, help="zenoh runtime: mission speed-up (default 50)"
    )
    p.add_argument(
        "--loss-sweep",
        metavar="START:STOP:STEP",
        help="instead of --profiles: Bernoulli loss from START to STOP (inclusive), e.g. 0:0.5:0.1",
    )
    p.add_argument("--out", type=Path, default=None, help="folder for rows.jsonl, summary.md and plots")
    p.add_argument("--json", metavar="PATH", help="write the rows and summary as JSON ('-' for stdout)")
    p.add_argument(
        "--replay",
        type=Path,
        metavar="ROW.json",
        help="re-run one async row and compare; the row names everything, so no other option but --quiet",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    # what --replay would ignore: every option but itself and --quiet, at its default
    ignored = {k: v for k, v in vars(p.parse_args([])).items() if k not in ("replay", "quiet")}
    p.set_defaults(func=cmd_stress, replay_ignores=ignored)


def cmd_stress(args: argparse.Namespace) -> int:
    from uavsearch.transport.clock import Stopwatch
    from uavsearch.transport.logs import configure_logging

    configure_logging("error")
    if args.replay is not None:
        return _replay(args.replay) if _alone_with_replay(args) else 2
    from . import stress

    rules = ("oracle", "local") if args.termination == "both" else (args.termination,)
    try:
        specs = [
            spec
            for rule in rules
            for spec in stress.plan_rows(
                runtime=args.runtime,
                profiles=_profiles(args),
                protocols=_protocols(args.protocols),
                scenes=args.scenes,
                seed=args.seed,
                panel=args.panel,
                method=args.method,
                speed=args.speed,
                params={"termination": "local"} if rule == "local" else None,
            )
        ]
        check_writable(args.out, args.json)  # before the missions fly, not after
    except ValueError as exc:  # bad profile, protocol, count or output path: say which
        print(f"uavsearch stress: {exc}", file=sys.stderr)
        return 2
    say = Progress("stress", enabled=not args.quiet)
    say(f"{len(specs)} missions, runtime {args.runtime}")
    watch = Stopwatch()

    def progress(i: int, n: int, row: dict[str, Any]) -> None:
        say(
            f"{i}/{n} {row['profile']}/{row['protocol']} scene {row['scene_seed']}: "
            f"orphans={row['orphan_cells_end']} double={row['double_owned_max']} "
            f"dsf={_short(row['dsf_consistency'])} C_all={_short(row['C_all'])}"
        )

    from uavsearch.sim.sweep import ClusterError

    try:
        rows = stress.run_rows(specs, workers=args.workers, cluster=args.cluster, progress=progress)
    except ClusterError as exc:
        print(f"uavsearch stress: {exc}", file=sys.stderr)
        return 2
    doc = {"runtime": args.runtime, "seed": args.seed, "wall_s": round(watch.wall_s(), 1)}
    _write(doc, args, _summarize(doc, rows, both=args.termination == "both"))
    failed = [r for r in rows if r.get("error")]
    for r in failed:
        print(f"uavsearch stress: {_what(r)} failed: {r['error']}", file=sys.stderr)
    unsafe = [r for r in rows if not r.get("error") and _unsafe(r)]
    for r in unsafe:
        print(f"uavsearch stress: {_what(r)} broke safety: {_unsafe(r)}", file=sys.stderr)
    return 1 if failed or unsafe else 0


def _summarize(doc: dict[str, Any], rows: list[dict[str, Any]], *, both: bool) -> str:
    """The rows and summary into `doc`; the table. `both`: a summary per termination rule and the
    paired cost of the local rule (`stress.rule_cost`)."""
    from . import stress

    if not both:
        summary = stress.summarize_rows(rows)
        doc |= {"rows": rows, "summary": summary}
        return stress.summary_table(summary)
    by_rule = {
        rule: [r for r in rows if ("termination" in r) == (rule == "local")] for rule in ("oracle", "local")
    }
    summaries = {rule: stress.summarize_rows(rs) for rule, rs in by_rule.items()}
    cost = stress.rule_cost(by_rule["oracle"], by_rule["local"])
    doc |= {"rows": rows, "summary": summaries["local"], "summary_oracle": summaries["oracle"]}
    doc["local_rule_cost"] = cost
    table = "\n\n".join(f"termination {r}\n" + stress.summary_table(s) for r, s in summaries.items())
    return table + "\n" + stress.rule_cost_table(cost)


def _what(row: dict[str, Any]) -> str:
    return f"{row['profile']}/{row['protocol']} scene {row['scene_seed']} run {row['run_seed']}"


def _unsafe(row: dict[str, Any]) -> str | None:
    """What safety invariant a row broke, or None: a cell owned twice at once is never a measure of
    how well the search went, it is a broken protocol (the run and the replay exit 1); nor is a UAV
    that stopped on the team's decision before the team-wide union crossed (local termination)."""
    double = int(row.get("double_owned_max") or 0)
    if double:
        return f"{double} cells owned by two acting UAVs at once (double_owned_max)"
    early = int((row.get("termination") or {}).get("early_stops") or 0)
    return f"{early} UAVs stopped before the oracle T_end (early_stops)" if early else None


def _protocols(text: str) -> list[str]:
    items = _list(text, "--protocols")
    bad = [p for p in items if p not in PROTOCOLS]
    if bad:
        raise _fail(f"--protocols {','.join(bad)}: choose from {', '.join(PROTOCOLS)}")
    return items


def _profiles(args: argparse.Namespace) -> list[str]:
    if not args.loss_sweep:
        return _list(args.profiles, "--profiles")
    if args.out is None:
        raise _fail("--loss-sweep writes its profiles under --out; give --out")
    return _sweep_profiles(args.loss_sweep, args.out / "profiles")


def _sweep_profiles(text: str, folder: Path) -> list[str]:
    try:
        start, stop, step = (float(x) for x in text.split(":"))
    except ValueError:
        raise _fail(f"--loss-sweep {text!r}: expected START:STOP:STEP") from None
    if not (0 <= start <= stop < 1 and step >= 0.01):  # profile names carry two decimals
        raise _fail(f"--loss-sweep {text!r}: need 0 <= START <= STOP < 1 and STEP >= 0.01")
    folder.mkdir(parents=True, exist_ok=True)
    out, k = [], 0
    while start + k * step <= stop + 1e-9:
        p = round(start + k * step, 6)
        path = folder / f"bernoulli-{p:.2f}.toml"
        path.write_text(
            f'name = "bernoulli-{p:.2f}"\ndescription = "Bernoulli loss {p:.0%} (loss sweep)"\n'
            f'[[rule]]\nchannels = ["*"]\nloss = {{ model = "bernoulli", p = {p} }}\n'
        )
        out.append(str(path))
        k += 1
    return out


def _list(text: str, flag: str) -> list[str]:
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise _fail(f"{flag} is empty")
    return items


def _short(v: Any) -> str:
    return "-" if v is None else f"{v:.3f}"


def _write(doc: dict[str, Any], args: argparse.Namespace, table: str) -> None:
    if args.json:
        write_json(doc, args.json)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        with open(args.out / "rows.jsonl", "w", encoding="utf-8") as f:
            from uavsearch.cli.output import dumps

            for row in doc["rows"]:
                f.write(dumps(row, indent=None) + "\n")
        write_json(doc, args.out / "stress.json")
        (args.out / "summary.md").write_text(f"```\n{table}\n```\n", encoding="utf-8")
        from .stress_plots import plot_invariants, plot_loss_sweep

        figs = [plot_invariants(doc["summary"], args.out / "invariants.png")]
        if args.loss_sweep:
            figs.append(plot_loss_sweep(doc["rows"], args.out / "c_all_vs_loss.png"))
        doc["figures"] = [str(p) for p in figs]
    if args.json != "-":
        print(table)
        print(
            f"\n{len(doc['rows'])} missions in {doc['wall_s']} s" + (f"; out: {args.out}" if args.out else "")
        )


def _alone_with_replay(args: argparse.Namespace) -> bool:
    """No option the replay would ignore was given beside --replay (an option counts as given when
    its value is not its default); otherwise the first one is named on stderr."""
    for name, default in args.replay_ignores.items():
        value = getattr(args, name)
        if value != default:
            given = f"--{name.replace('_', '-')}" + ("" if isinstance(value, bool) else f" {value}")
            print(
                f"uavsearch stress: {given} beside --replay {args.replay}: the row replays as it was "
                "recorded (its runtime, profile, protocol, scene and seeds) and prints the result; "
                "drop the option",
                file=sys.stderr,
            )
            return False
    return True


def _replay(path: Path) -> int:
    from . import stress

    try:
        row = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(row, dict):
            raise ValueError("expected one row (a JSON object, e.g. a line of rows.jsonl)")
        new, diff = stress.replay(row)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"uavsearch stress --replay {path}: {exc}", file=sys.stderr)
        return 2
    if diff:
        print(f"replay DIFFERS in {', '.join(diff)}", file=sys.stderr)
        write_json(new, "-")
        return 1
    print(f"replay identical: {_what(row)}")
    if _unsafe(new):
        print(f"uavsearch stress --replay: {_what(row)} broke safety: {_unsafe(new)}", file=sys.stderr)
        return 1
    return 0

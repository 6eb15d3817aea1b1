"""Core subcommands of `uavsearch`: simulate, compare, scene, params, methods, bench. Each is a thin
shell over a function of the library."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uavsearch.cli.options import (
    add_set_argument,
    add_sweep_arguments,
    non_negative_int,
    params_from_args,
    positive_int,
    set_values,
)
from uavsearch.cli.output import Progress, check_writable, format_table, one_line, write_json
from uavsearch.methods import method_names
from uavsearch.model.params import SearchParams

if TYPE_CHECKING:
    from uavsearch.sim.metrics import TrialMetrics


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--panel",
        choices=("A", "B"),
        default="A",
        help="A: boundary-crossing scenes; B: unfiltered (default A)",
    )
    p.add_argument(
        "--scenes",
        type=positive_int,
        default=20,
        help="number of scenes (trial i uses scene seed SEED+i; default 20)",
    )
    p.add_argument("--seed", type=non_negative_int, default=11, help="first scene seed (default 11)")
    add_set_argument(p)
    p.add_argument(
        "--early-balance",
        action="store_true",
        help="trigger (40) as chi_nbr & chi_req & (chi_dep | chi_bal)",
    )
    p.add_argument("--json", metavar="PATH", help="write results as JSON to PATH ('-' for stdout)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def _progress(enabled: bool, label: str) -> Callable[[int, int, TrialMetrics], None]:
    """One progress line per finished trial (on stderr, through `output.Progress`)."""
    say = Progress(label, enabled=enabled)

    def report(i: int, n: int, t: TrialMetrics) -> None:
        say(
            f"{i}/{n} scene {t.scene_seed}: C_first={t.C_first:.3f} C_all={t.C_all:.3f} "
            f"success={'yes' if t.success else 'no'}"
        )

    return report


def cmd_simulate(args: argparse.Namespace) -> int:
    if args.termination != "oracle":
        args.set = [*(args.set or []), f"termination={args.termination}"]
    try:
        design = scene_design_from_args(args)
        params = _simulate_params(args, design)
        refusal = _runtime_refusal(args, params)
        if refusal is None:
            check_writable(None, args.json)  # before the trials, not after (and after every refusal)
    except ValueError as exc:
        refusal = one_line(exc)
    if refusal is not None:
        print(f"uavsearch simulate: {refusal}", file=sys.stderr)
        return 2
    if args.runtime == "async":
        return _simulate_async(args, design)
    return _simulate_lockstep(args, params, design)


def _runtime_refusal(args: argparse.Namespace, params: SearchParams) -> str | None:
    """Why the chosen runtime cannot fly these options, or None (a bad --profile raises ValueError)."""
    if args.runtime == "async":
        if params.lockstep_only():
            return (
                f"--set {params.lockstep_only()[0]}: only the lockstep reference reads it (the agent "
                "runtime's monitor keeps the paper's evaluation); drop --runtime async"
            )
        if _set_protocol(args) not in (None, args.protocol):
            return "--set protocol disagrees with --protocol; give one"
        from uavsearch.transport.faults import load_profile

        load_profile(args.profile)  # its own ValueError names it
        return None
    if args.profile != "ideal":
        return f"the lockstep reference has ideal delivery; use --runtime async for --profile {args.profile}"
    if args.protocol != "paper" or params.protocol != "paper":
        return (
            "the lockstep reference runs the paper's protocol (ideal delivery); use --runtime async "
            "for --protocol robust"
        )
    from uavsearch.sim.lockstep import lockstep_refusal

    return lockstep_refusal(params)


def _set_protocol(args: argparse.Namespace) -> str | None:
    """The protocol --set names away from its default, if it does."""
    protocol: str | None = params_from_args(args).model_dump(exclude_defaults=True).get("protocol")
    return protocol


def _simulate_params(args: argparse.Namespace, design: Any) -> SearchParams:
    """The trials' parameters: --set on Table 3 for a panel scene; for a generated scene, on the
    design's own values, with the design's grid, team and targets (which --set may not change)."""
    if design is None:
        return params_from_args(args)
    from uavsearch.sim.scenes import design_scene
    from uavsearch.sim.sweep import design_params

    values = set_values(args)
    if getattr(args, "early_balance", False):
        values["early_balance"] = True
    fixed = {"grid_size": "--grid", "n_uavs": "--agents", "n_targets": "--targets"}
    for name, option in fixed.items():
        if name in values:
            raise ValueError(f"--set {name}: a generated scene takes it from the design (give {option})")
    params = design_params(design, values)
    design_scene(design, args.seed, params)  # a design that cannot be placed: refused before any trial
    return params


def _simulate_lockstep(args: argparse.Namespace, params: SearchParams, design: Any) -> int:
    """`simulate --runtime lockstep`: the sweep of `uavsearch.sim.sweep` (in this process, on every
    core or on a Dask cluster), the same trials and results as the serial `run_experiment`."""
    from uavsearch.cli.report import experiment_document, summary_table, trials_table
    from uavsearch.sim.lockstep import scene_seeds
    from uavsearch.sim.sweep import ClusterError, TrialJob, run_jobs

    jobs = [TrialJob(args.method, args.panel, s, params, design) for s in scene_seeds(args.seed, args.scenes)]
    report = _progress(not args.quiet, args.method)
    t0 = time.monotonic()
    try:
        trials = run_jobs(jobs, args.workers, lambda i, n, _job, t: report(i, n, t), cluster=args.cluster)
    except (ValueError, ClusterError) as exc:
        print(f"uavsearch simulate: {one_line(exc)}", file=sys.stderr)
        return 2
    what = f"panel {args.panel}" if design is None else (design.name or "generated")
    doc = experiment_document(
        args.method, args.panel if design is None else what, args.scenes, args.seed, trials
    )
    if design is not None:
        doc["design"] = design.model_dump(mode="json")
    doc["wall_s"] = time.monotonic() - t0
    if args.json:
        write_json(doc, args.json)
    if args.json != "-":
        print(trials_table(trials))
        print()
        print(summary_table([(args.method, doc["summary"])]))
        print(f"\n{args.scenes} {what} scenes from seed {args.seed} in {doc['wall_s']:.1f}s")
    return 0


def _simulate_async(args: argparse.Namespace, design: Any) -> int:
    """`simulate --runtime async`: the rows of `uavsearch.agents.stress` for one (profile, protocol),
    with today's trial JSON plus the invariants and per-channel counters."""
    from uavsearch.agents.stress import plan_rows, run_rows, summarize_rows, summary_table
    from uavsearch.cli.report import experiment_document
    from uavsearch.sim.metrics import TrialMetrics
    from uavsearch.sim.sweep import ClusterError
    from uavsearch.transport.logs import configure_logging

    configure_logging("error")
    overrides = params_from_args(args).model_dump(exclude_defaults=True)
    overrides.pop("protocol", None)  # (one that disagrees with --protocol was refused before)
    say = Progress(f"{args.method} async", enabled=not args.quiet)
    try:
        specs = plan_rows(
            runtime="async", profiles=[args.profile], protocols=[args.protocol], scenes=args.scenes,
            seed=args.seed, panel=args.panel, method=args.method, params=overrides, design=design,
        )  # fmt: skip
        rows = run_rows(
            specs, workers=args.workers, cluster=args.cluster,
            progress=lambda i, n, r: say(f"{i}/{n} scene {r['scene_seed']}"),
        )  # fmt: skip
    except (ValueError, ClusterError) as exc:
        print(f"uavsearch simulate: {one_line(exc)}", file=sys.stderr)
        return 2
    failed = [r for r in rows if r.get("error")]
    if failed:
        print(
            f"uavsearch simulate: scene {failed[0]['scene_seed']} failed: {failed[0]['error']}",
            file=sys.stderr,
        )
        return 1
    trials = [TrialMetrics.model_validate(r) for r in rows]
    label = args.panel if design is None else (design.name or "generated")
    doc = experiment_document(args.method, label, args.scenes, args.seed, trials)
    doc |= {"runtime": "async", "profile": args.profile, "protocol": args.protocol}
    if design is not None:
        doc["design"] = design.model_dump(mode="json")
    doc["invariants"] = summarize_rows(rows)
    if args.json:
        write_json(doc, args.json)
    if args.json != "-":
        print(summary_table(doc["invariants"]))
    return 0


def cmd_scene(args: argparse.Namespace) -> int:
    from uavsearch.sim.scenes import design_scene, generate_scene
    from uavsearch.sim.sweep import design_params

    try:
        design = scene_design_from_args(args)
        if design is None:
            scene = generate_scene(args.panel, args.seed, params_from_args(args))
        else:
            scene = design_scene(design, args.seed, design_params(design, set_values(args)))
    except ValueError as exc:  # a design that cannot be placed, or a bad case: one line, exit 2
        print(f"uavsearch scene: {one_line(exc)}", file=sys.stderr)
        return 2
    what = f"panel {args.panel}" if design is None else (design.name or "generated")
    if args.output == "-":
        sys.stdout.write(scene.model_dump_json(indent=1) + "\n")
    else:
        try:
            scene.save(args.output)
        except OSError as exc:
            why = exc.strerror or exc
            print(f"uavsearch scene: -o {args.output}: cannot write it ({why})", file=sys.stderr)
            return 2
        print(
            f"{what} scene {args.seed} written to {args.output}: {len(scene.starts)} UAVs on "
            f"{scene.grid_size[0]}x{scene.grid_size[1]}, {len(scene.truth.targets)} targets, "
            f"hotspots {list(scene.hotspots)}, UAV starts {list(scene.starts)}",
            file=sys.stderr,
        )
    return 0


def scene_design_from_args(args: argparse.Namespace, mission: bool = False) -> Any:
    """The `SceneDesign` that --case / --agents / --grid / --targets / --clusters / --layout /
    --starts ask for, or None for a panel scene."""
    from uavsearch.sim.designs import SceneDesign, preset

    given = {
        "agents": getattr(args, "agents", None),
        "grid": args.grid,
        "targets": args.targets,
        "clusters": args.clusters,
        "layout": args.layout,
        "starts": args.starts,
    }
    given = {k: v for k, v in given.items() if v is not None}
    if args.case:
        design = preset(args.case)
        # a mission's --agents has a default of its own (the case sets the team size there)
        clash = [k for k in given if not (mission and k == "agents")]
        if clash:
            raise ValueError(f"--case {args.case} fixes the scene: drop --{clash[0]} (or give no --case)")
        return design
    if given.get("agents", 1) < 1:
        raise ValueError(f"--agents {given['agents']}: a team has at least one UAV")
    if not given or set(given) == {"agents"} and given["agents"] == 4 and mission:
        return None  # a panel scene (a mission's --agents alone is not a design)
    if "starts" not in given and given.get("agents", 4) != 4:
        given["starts"] = "ring"  # the corner rule places four
    return SceneDesign(**given)


def _grid_arg(text: str) -> tuple[int, int]:
    try:
        m, n = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give MxN, e.g. 80x80") from None
    if m < 16 or n < 16:
        raise argparse.ArgumentTypeError(f"{text!r}: each side must be at least 16 cells")
    return m, n


def _starts_arg(text: str) -> Any:
    if text in ("corners", "ring", "midline"):
        return text
    try:
        pts = json.loads(Path(text).read_text())
        return tuple((int(p[0]), int(p[1])) for p in pts)
    except (OSError, ValueError, TypeError, IndexError):
        raise argparse.ArgumentTypeError(
            f"{text!r}: corners, ring, midline, or a JSON file of [x, y] start cells"
        ) from None


def add_design_arguments(p: argparse.ArgumentParser, agents: bool = True) -> None:
    """--case and the scene generator's options (`uavsearch.sim.designs`); `agents`: add --agents
    too (a mission has its own)."""
    g = p.add_argument_group("generated scenes (instead of a panel scene; see uavsearch.sim.designs)")
    g.add_argument(
        "--case",
        metavar="table8:CASE",
        help="a named case of the paper's Table 8, e.g. table8:K=6, table8:60x60",
    )
    if agents:
        g.add_argument("--agents", type=positive_int, help="team size K (default 4)")
    g.add_argument("--grid", type=_grid_arg, metavar="MxN", help="map size (default 40x40)")
    g.add_argument("--targets", type=positive_int, help="number of targets (default 3)")
    g.add_argument(
        "--clusters", type=positive_int, help="local clusters the targets are split among (default 1)"
    )
    g.add_argument("--layout", choices=("compact", "two-clusters", "dispersed"), help="target layout")
    g.add_argument(
        "--starts",
        type=_starts_arg,
        metavar="corners|ring|midline|FILE",
        help="UAV starts (default corners for 4 UAVs, ring otherwise)",
    )


def cmd_params(args: argparse.Namespace) -> int:
    p = SearchParams()
    rows = [
        (name, str(getattr(p, name)), f.description or "") for name, f in SearchParams.model_fields.items()
    ]
    print(format_table(None, rows, widths=(14, 22, 0), align="<<<"))
    return 0


EXIT_NO_METHOD = 1  # `uavsearch methods`: no registered method loads


def method_rows() -> list[dict[str, Any]]:
    """Every method that loads, one dict each: name, whether it is one of the paper's (its row
    label and rank), the protocols it composes (dsf, adapt, regions), its summary."""
    from uavsearch.methods import available

    return [
        {
            "name": m.name,
            "paper": m.paper_rank is not None,
            "paper_name": m.paper_name or None,
            "paper_rank": m.paper_rank,
            "protocols": [p for p in ("dsf", "adapt", "regions") if getattr(m, p)],
            "summary": m.summary,
        }
        for m in available().values()
    ]


def cmd_methods(args: argparse.Namespace) -> int:
    """`uavsearch methods`: one line per registered method; the entry points that do not load on
    stderr with the reason. Exit code 0 when some method loads, EXIT_NO_METHOD when none does."""
    from uavsearch.methods import broken

    for name, why in broken().items():
        print(f"uavsearch methods: entry point {name!r} left out: {why}", file=sys.stderr)
    try:
        rows = method_rows()
    except RuntimeError as exc:  # no method loads at all
        print(f"uavsearch methods: {exc}", file=sys.stderr)
        rows = []
    doc = {"methods": rows, "broken": [{"name": n, "reason": w} for n, w in broken().items()]}
    if args.json:
        write_json(doc, args.json)
    if args.json != "-" and rows:
        header = ("method", "paper's row", "protocols", "summary")
        table = [
            (r["name"], r["paper_name"] or "-", " ".join(r["protocols"]) or "-", r["summary"]) for r in rows
        ]
        lines = format_table(header, table, align="<<<<", sep="  ").splitlines()
        print("\n".join(line.rstrip() for line in lines))  # the summary column unpadded
    return 0 if rows else EXIT_NO_METHOD


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """The core subcommands: simulate, compare (`uavsearch.cli.compare`), scene, params, methods,
    bench."""
    from uavsearch.cli import compare, study

    _register_simulate(sub)
    compare.register(sub)
    study.register(sub)
    _register_others(sub)
    _register_methods(sub)


def _register_methods(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "methods",
        help="list the search methods: the paper's eight and every installed one",
        description="One line per method registered under the entry-point group uavsearch.methods "
        "(this package's eight and any installed package's): its name, its row in the paper's "
        "Tables 5 and 6 ('-' for a method outside the paper), the protocols it composes (dsf: "
        "flooding of positive records; adapt: region negotiation; regions: sensing inside the "
        "responsibility region) and its summary. Entry points that do not load are named on stderr "
        f"with the reason. Exit code 0, or {EXIT_NO_METHOD} when no method loads.",
    )
    p.add_argument(
        "--json", metavar="PATH", help="write the list as JSON to PATH ('-' for stdout, then no table)"
    )
    p.set_defaults(func=cmd_methods)


def _register_simulate(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "simulate",
        help="Monte Carlo of one method: the lockstep reference, or the async runtime simulated",
        description="Run METHOD on N scenes of a panel (or of a generated design: --case, --agents, "
        "--grid, ...; trial i flies scene seed SEED+i) in the lockstep simulator (ideal delivery) "
        "and print per-trial metrics and the Table 5/6 summary; with --runtime async, the agent "
        "runtime's code on a virtual clock under --profile with --protocol (JSON trials then carry "
        "double_owned_max, orphan_cells_end, dsf_consistency, dsf_coverage and per-channel messages, "
        "and the summary an 'invariants' section). Trials run on every core (--workers) or on a Dask "
        "cluster (--cluster); where a trial runs never changes its result.",
    )
    p.add_argument(
        "--method",
        choices=method_names(),
        default="proposed",
        help="method (default proposed; `uavsearch methods` lists them)",
    )
    p.add_argument(
        "--runtime",
        choices=("lockstep", "async"),
        default="lockstep",
        help="lockstep: the paper's synchronous reference (default); async: the agent runtime's code "
        "on a virtual clock and an in-memory network through the fault shim (deterministic)",
    )
    p.add_argument(
        "--profile", default="ideal", help="async: fault profile name or TOML path (default ideal)"
    )
    p.add_argument("--protocol", choices=("paper", "robust"), default="paper", help="async: protocols")
    p.add_argument(
        "--termination",
        choices=("oracle", "local"),
        default="oracle",
        help="oracle: the paper's T_end (default); async only, local: the team stops on its own gossiped "
        "decision (the same as --set termination=local; docs/termination.md)",
    )
    add_sweep_arguments(p, zenoh=False)
    _add_common(p)
    add_design_arguments(p)
    p.set_defaults(func=cmd_simulate)


def _register_others(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "scene",
        help="generate one scene and save it as JSON",
        description="Generate panel scene SEED (the scene of trial i of `simulate --seed S` is S+i).",
    )
    p.add_argument("--panel", choices=("A", "B"), default="A")
    p.add_argument("--seed", type=non_negative_int, required=True)
    p.add_argument("-o", "--output", required=True, help="output path ('-' for stdout)")
    add_set_argument(p, help="override a SearchParams field (repeatable)")
    add_design_arguments(p)
    p.set_defaults(func=cmd_scene)

    p = sub.add_parser("params", help="list the parameters (Table 3) with defaults")
    p.set_defaults(func=cmd_params)

    from uavsearch.cli.bench import register_bench  # its parser and command live with the benchmarks

    register_bench(sub)

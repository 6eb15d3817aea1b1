"""`uavsearch swarm`: the shell over `uavsearch.agents.swarm` (campaign, replay, minimize, world)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import IO, Any, TextIO

from pydantic import ValidationError

from uavsearch.cli.options import add_sweep_arguments, non_negative_int, positive_int
from uavsearch.cli.output import Progress, check_writable, write_json

HELP = """Seeded campaigns of whole worlds flown in the deterministic simulation of the agent runtime.

Every seed draws, from the seed alone, a scene (panel A or B, or a generated design of 2-8 UAVs), a
fault distribution (loss models up to 50% per channel and link, heavy-tailed delays, reordering,
duplication, corruption, rate limits, 0-3 partitions, sometimes radio range), a process-fault
schedule (kill, kill and restart from the journal, short and long freezes, clock jumps; sometimes
K-1 UAVs down at once), sometimes an outsider forging and replaying traffic, and a heal time after
which the network is ideal and every process is back or gone for good. The real agents run with
their journals on a virtual clock; the checks watch every event:

  safety (always):  double_ownership, record_lost, forged, replayed
  liveness (from the heal on, within the bound the protocols' constants give): orphaned,
                    suspended, dsf_incomplete, hung (an agent that never
                    exits), crashed (the simulation raised)

A failing seed prints the command that replays it bit for bit (--replay SEED). --minimize SEED
shrinks it to the smallest schedule that still fails and prints it as a profile TOML and a
process-fault list (--out keeps the world as JSON for --world FILE).

Outputs in --out: rows-PROTOCOL.jsonl (one row per seed), summary.json, summary.md,
convergence_vs_loss.png, convergence_vs_partition.png, and flown.jsonl (each row as its seed
finishes, so a campaign stopped part-way keeps what it flew). JSON (--json): {"seeds", "from",
"protocols", "wall_s", "summary": {PROTOCOL: {"seeds", "broken_seeds", "by_invariant", "by_kind",
"converged_s", "bound_s", "failing_seeds", ...}}}. Exit 1 when the robust protocol broke an
invariant (the paper's failures are expected: they show that the checks bite)."""


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "swarm", help="seeded campaigns of faulty worlds: safety and liveness", description=HELP
    )
    what = p.add_mutually_exclusive_group()
    what.add_argument("--seeds", type=positive_int, default=None, help="how many seeds (default 100)")
    what.add_argument(
        "--replay", type=non_negative_int, metavar="SEED", help="fly one seed again and say what broke"
    )
    what.add_argument(
        "--minimize", type=non_negative_int, metavar="SEED", help="shrink a failing seed's world"
    )
    what.add_argument("--world", type=Path, metavar="FILE", help="fly a world saved as JSON")
    p.add_argument(
        "--from", dest="start", type=non_negative_int, default=None, help="the first seed (default 0)"
    )
    p.add_argument(
        "--protocols",
        default=None,
        help="a campaign's protocols, comma-separated: robust, paper (default: --protocol; the same "
        "seeds for both)",
    )
    p.add_argument(
        "--protocol",
        choices=("robust", "paper"),
        default=None,
        help="the protocol of --replay, --minimize, or a campaign without --protocols (default robust; "
        "a --world FILE carries its own)",
    )
    p.add_argument(
        "--termination",
        choices=("oracle", "local"),
        default=None,
        help="oracle (default; a --world FILE carries its own): the monitor stops every mission at the "
        "heal; local: the team searches on and ends its own mission, and the checks add early_stop (a "
        "decision before the team-wide union crossed coverage_stop) and never_stopped (a live UAV "
        "still searching at the end)",
    )
    add_sweep_arguments(p)
    p.add_argument("--out", type=Path, default=None, help="folder for rows, summary and plots")
    p.add_argument("--json", metavar="PATH", help="write the JSON document to PATH ('-' for stdout)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_swarm)


def _fail(message: str) -> int:
    print(f"uavsearch swarm: {message}", file=sys.stderr)
    return 2


def cmd_swarm(args: argparse.Namespace) -> int:
    from .run import quiet

    quiet()
    try:
        if args.out is not None and args.out.exists() and not args.out.is_dir():
            raise ValueError(f"--out {args.out}: exists and is not a folder")
        _refuse_unused_options(args)
        args.protocol = args.protocol or "robust"
        args.termination = args.termination or "oracle"
        if args.replay is None and args.minimize is None and args.world is None:
            args.protocols = _protocols(args.protocols or args.protocol)
        check_writable(args.out, args.json)  # before the seeds fly, not after (and after every refusal)
        if args.replay is not None:
            return _replay(args)
        if args.minimize is not None:
            return _minimize(args)
        if args.world is not None:
            return _fly_file(args)
        return _campaign(args)
    except ValueError as exc:
        return _fail(str(exc))


def _protocols(text: str) -> list[str]:
    protocols = list(dict.fromkeys(p.strip() for p in text.split(",") if p.strip()))
    if not protocols or any(p not in ("robust", "paper") for p in protocols):
        raise ValueError(f"--protocols {text!r}: choose robust, paper or both")
    return protocols


def _refuse_unused_options(args: argparse.Namespace) -> None:
    """An option the chosen action would ignore is refused, naming it: a user who meant
    `--replay 1711 --protocols paper` is told to write `--protocol paper` instead of getting the
    robust replay. A campaign's options (--protocols, --from, --workers, --cluster) go with --seeds;
    a saved world names its own protocol and termination rule; --minimize writes no --json document,
    and --replay and --world keep nothing in --out (their row goes to --json)."""
    single = next(
        (f"--{name} {value}" for name, value in (("replay", args.replay), ("minimize", args.minimize),
                                                  ("world", args.world)) if value is not None),
        None,
    )  # fmt: skip
    if single is None:
        if args.protocols is not None and args.protocol is not None:
            raise ValueError(f"--protocol {args.protocol} beside --protocols {args.protocols!r}: give one")
        return
    if args.protocols is not None:
        how = "it names its own" if args.world is not None else "use --protocol robust or --protocol paper"
        raise ValueError(
            f"--protocols {args.protocols!r} is for a campaign; {single} flies one protocol: {how}"
        )
    campaign = (("from", args.start), ("workers", args.workers), ("cluster", args.cluster))
    for name, value in campaign:
        if value is not None:
            raise ValueError(f"--{name} {value} is for a campaign; {single} flies that seed or world alone")
    for name in ("protocol", "termination"):
        value = getattr(args, name)
        if args.world is not None and value is not None:
            raise ValueError(f"--{name} {value}: {single} flies the {name} the saved world names")
    if args.minimize is not None and args.json is not None:
        raise ValueError(f"--json {args.json}: {single} prints its result (--out keeps the world)")
    if args.minimize is None and args.out is not None:
        raise ValueError(f"--out {args.out}: {single} keeps nothing there (--json PATH writes its row)")


def _text_out(args: argparse.Namespace) -> TextIO:
    """Where the readable text goes: stderr when stdout carries the JSON document (`--json -`)."""
    return sys.stderr if args.json == "-" else sys.stdout


def _print_row(row: dict[str, Any], out: TextIO) -> None:
    verdict = "broke " + ", ".join(row["broken"]) if row["broken"] else "held every invariant"
    lines = [
        f"seed {row['seed']} ({row['protocol']}): {row['scene']}, heal at {row['heal_s']:g} s: {verdict}",
        f"  faults: {', '.join(row['faults']) or 'none'}; kinds: {', '.join(row['kinds'])}",
        f"  converged {row['converged_s']:g} s after the heal (bound {row['bound_s']:g} s)"
        if row["converged_s"] is not None
        else "  never converged",
        *(f"  {k}: {json.dumps(examples[:2])[:400]}" for k, examples in row.get("examples", {}).items()),
        f"  digest {row['digest']}, {row['cpu_s']} s CPU",
    ]
    print("\n".join(lines), file=out)


def _emit(args: argparse.Namespace, doc: dict[str, Any]) -> None:
    if args.json:
        write_json(doc, "-" if args.json == "-" else Path(args.json))


def _replay(args: argparse.Namespace) -> int:
    from .run import fly_seed

    row = fly_seed(args.replay, args.protocol, args.termination)
    _print_row(row, _text_out(args))
    _emit(args, row)
    return 1 if row["broken"] else 0


def _fly_file(args: argparse.Namespace) -> int:
    from .run import fly_world
    from .world import World

    try:
        world = World.model_validate_json(args.world.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"--world {args.world}: {exc.strerror}") from None
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(x) for x in first["loc"]) or "the document"
        raise ValueError(
            f"--world {args.world}: not a saved world ({exc.error_count()} errors; {where}: {first['msg']})"
        ) from None
    row = fly_world(world)
    _print_row(row, _text_out(args))
    _emit(args, row)
    return 1 if row["broken"] else 0


def _minimize(args: argparse.Namespace) -> int:
    from .minimize import minimize, profile_toml
    from .world import draw_world

    say = Progress("swarm", enabled=not args.quiet)
    world, removed = minimize(draw_world(args.minimize, args.protocol, args.termination), say=say)
    print(f"# seed {args.minimize} ({args.protocol}) shrunk: {len(removed)} faults taken away")
    print("# the profile (--profile PATH):")
    print(profile_toml(world.profile), end="")
    print("# process faults:", ", ".join(f.text() for f in world.faults) or "none")
    if world.attack:
        print("# outsider:", ", ".join(world.attack))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        path = args.out / f"minimal-{args.protocol}-{args.minimize}.json"
        path.write_text(world.model_dump_json(indent=1), encoding="utf-8")
        print(f"# world: {path} (uavsearch swarm --world {path})")
    return 0


def _flown_log(out: Path | None) -> IO[str] | None:
    """OUT/flown.jsonl: each row as its seed finishes (completion order), so a campaign stopped
    part-way keeps what it flew; the ordered rows-PROTOCOL.jsonl are written at the end."""
    if out is None:
        return None
    out.mkdir(parents=True, exist_ok=True)
    return open(out / "flown.jsonl", "w", encoding="utf-8")  # noqa: SIM115 (closed by the caller)


def _campaign(args: argparse.Namespace) -> int:
    from uavsearch.sim.sweep import ClusterError
    from uavsearch.transport.clock import Stopwatch

    from .campaign import ROW_KEEP, plan, run_campaign, summarize, write_outputs

    protocols: list[str] = args.protocols  # (checked by `cmd_swarm`)
    start = args.start or 0
    items = plan(args.seeds or 100, start, protocols, args.termination)
    say = Progress("swarm", enabled=not args.quiet)
    watch = Stopwatch()
    failures: dict[str, int] = {}
    flown = _flown_log(args.out)

    def progress(done: int, total: int, row: dict[str, Any]) -> None:
        if flown is not None:
            flown.write(json.dumps({k: row.get(k) for k in ROW_KEEP}) + "\n")
            flown.flush()
        if row["broken"]:
            failures[row["protocol"]] = failures.get(row["protocol"], 0) + 1
            say(f"seed {row['seed']} ({row['protocol']}) broke {', '.join(row['broken'])}: "
                f"uavsearch swarm --replay {row['seed']} --protocol {row['protocol']}"
                + (" --termination local" if row.get("termination") == "local" else ""))  # fmt: skip
        if done % 25 == 0 or done == total:
            rate = watch.wall_s() / done
            say(f"{done}/{total} seeds, failures {failures or 0}, ETA {rate * (total - done):.0f} s")

    try:
        rows = run_campaign(items, workers=args.workers, cluster=args.cluster, progress=progress)
    except ClusterError as exc:
        return _fail(str(exc))
    finally:
        if flown is not None:
            flown.close()
    doc: dict[str, Any] = {
        "seeds": args.seeds or 100,
        "from": start,
        "protocols": protocols,
        "wall_s": round(watch.wall_s(), 1),
        "summary": summarize(rows),
    }
    if args.out is not None:
        write_outputs(args.out, rows, doc)
    _emit(args, doc)
    from .campaign import summary_table

    out = _text_out(args)
    out.write(summary_table(doc["summary"]))
    where = f"; out: {args.out}" if args.out else ""
    out.write(f"{len(items)} missions in {doc['wall_s']} s{where}\n")
    robust = doc["summary"].get("robust")
    return 1 if robust and robust["broken_seeds"] else 0

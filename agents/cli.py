"""Subcommands `mission`, `agent` and `monitor` of `uavsearch` (registered through `register`), and
the internal `router` of `python -m uavsearch.agents` that the launcher starts.

Each is a thin shell over a function: `run_mission`, `run_agent`, `run_monitor`, `run_router`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uavsearch.cli.options import (
    SCENE_FIELDS,
    add_set_argument,
    non_negative_int,
    positive_float,
    positive_int,
    set_values,
    usage_error,
)
from uavsearch.cli.output import Progress, dumps, one_line, refused_output, write_json
from uavsearch.methods import method_names
from uavsearch.transport.logs import configure_logging
from uavsearch.transport.options import add_network_arguments, session_spec_from_args
from uavsearch.transport.secure import add_secure_arguments

from .collect import register_collect
from .config import DEFAULT_ENDPOINT, DEFAULT_MISSION, DEFAULT_SECURE_ENDPOINT, KEY_ENV
from .stress_cli import register as register_stress
from .swarm.cli import register as register_swarm
from .view.cli import register_view

if TYPE_CHECKING:
    from uavsearch.transport.session import SessionSpec

    from .launcher import MissionOptions

JSON_SCHEMA_NOTE = (
    "JSON: the simulator's trial fields (scene_seed, C_first, C_all, success, rho_rev, L_team, N_msg, "
    "payload_values, payload_bytes, C_end, sensing_actions, targets_found, messages_by_kind) plus "
    "runtime ('zenoh'), agents [{uav, pid, host, exit}], double_owned_max, orphan_cells_end, "
    "dsf_consistency, dsf_detail, messages {channel: {sent, arrived, delivered, dropped, duplicated, "
    "rejected, dropped_by, rejected_by}}, end_reason, failed_agents, failure, protocol_errors, "
    "mission_time_s, t_end_mission_s, wall_s, out."
)


def _params_json(args: argparse.Namespace) -> str | None:
    """The SearchParams overrides for the mission processes, as JSON: the launcher's --params-json
    with --set on top, validated together; grid and UAV count come from the scene, not from --set."""
    base = json.loads(args.params_json) if getattr(args, "params_json", None) else None
    values = set_values(args, forbidden=SCENE_FIELDS, base=base)
    # plain json: a Python-to-Python hand-over, where inf stays inf (not a result document)
    return json.dumps(values) if values else None


def _add_network(p: argparse.ArgumentParser) -> None:
    """The network options of a mission process (`uavsearch.transport.options`) and --mission-id."""
    g = add_network_arguments(p, connect=(DEFAULT_ENDPOINT,))
    add_secure_arguments(p)
    g.add_argument(
        "--mission-id",
        default=DEFAULT_MISSION,
        help=f"mission id in every key expression (default {DEFAULT_MISSION})",
    )
    g.add_argument(
        "--mission-key-file",
        type=Path,
        metavar="FILE",
        help=f"the mission key (64 hex digits) that tags and checks every message; default: ${KEY_ENV} "
        "(the launcher sets it), else none (README: threat model)",
    )


def _add_run(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--method",
        choices=method_names(),
        default="proposed",
        help="decision method (default proposed)",
    )
    p.add_argument(
        "--profile",
        default="ideal",
        help="fault profile name (ideal, lossy-30, radio, ...) or TOML path (default ideal)",
    )
    p.add_argument(
        "--speed",
        type=positive_float,
        default=1.0,
        help="time scale: sensing takes tau_s/speed, flight distance/(v_max*speed) wall seconds",
    )
    add_set_argument(
        p,
        forbidden=SCENE_FIELDS,
        help="override a SearchParams field (repeatable; not grid_size or n_uavs, the scene's)",
    )
    p.add_argument("--params-json", help=argparse.SUPPRESS)
    p.add_argument(
        "--log-level",
        default="warning",
        choices=("debug", "info", "warning", "error"),
        help="structlog level on stderr (default warning)",
    )


# -- handlers ------------------------------------------------------------------------------------------


def _session_spec(args: argparse.Namespace, command: str) -> SessionSpec:
    """`session_spec_from_args`, made secure with `--secure`; a bad endpoint or certificate directory
    is a usage error (exit code 2)."""
    from uavsearch.transport.secure import MONITOR_CN, ROUTER_CN, apply_secure, uav_cn
    from uavsearch.transport.session import SessionError

    try:
        spec = session_spec_from_args(args)
        if getattr(args, "secure", False):
            who = {"monitor": MONITOR_CN, "router": ROUTER_CN}.get(command) or uav_cn(args.uav)
            spec = apply_secure(spec, args, who, getattr(args, "agents", 1), args.mission_id)
        return spec
    except SessionError as exc:
        usage_error(str(exc), prog=f"uavsearch {command}")


def _check_files(args: argparse.Namespace) -> None:
    """The scene and the profile of an agent or monitor load, before any session opens (exit 2)."""
    from uavsearch.sim.scenes import Scene
    from uavsearch.transport.faults import ProfileError, load_profile

    prog = f"uavsearch {args.command}"
    try:
        load_profile(args.profile)
    except ProfileError as exc:
        usage_error(f"--profile: {exc}", prog=prog)
    try:
        Scene.load(args.scene)
    except (OSError, ValueError) as exc:
        usage_error(f"--scene {args.scene}: {one_line(exc)}", prog=prog)


def _mission_key(args: argparse.Namespace) -> str | None:
    """The mission key, hex: --mission-key-file, else $UAVSEARCH_MISSION_KEY, else None (exit 2 if bad)."""
    path = getattr(args, "mission_key_file", None)
    try:
        text = path.read_text().strip() if path is not None else os.environ.get(KEY_ENV, "").strip()
    except OSError as exc:
        usage_error(f"--mission-key-file {path}: {exc.strerror}", prog=f"uavsearch {args.command}")
    if not text:
        return None
    try:
        if len(bytes.fromhex(text)) < 16:
            raise ValueError
    except ValueError:
        where = f"--mission-key-file {path}" if path is not None else f"${KEY_ENV}"
        usage_error(f"{where}: a mission key is at least 32 hex digits", prog=f"uavsearch {args.command}")
    return text


def _process_config(args: argparse.Namespace) -> dict[str, Any]:
    """The `ProcessConfig` fields from the shared network and run options (files checked first)."""
    _check_files(args)
    spec = _session_spec(args, args.command)
    return dict(
        scene=args.scene,
        connect=spec.connect or (),
        listen=spec.listen or (),
        mode=spec.mode,
        zenoh_config=spec.config_file,
        zenoh_extra=json.dumps(spec.extra),
        mission=args.mission_id,
        method=args.method,
        profile=args.profile,
        speed=args.speed,
        params_json=_params_json(args),
        mission_key=_mission_key(args),
    )


def cmd_agent(args: argparse.Namespace) -> int:
    from .agent import AgentConfig, run_agent

    configure_logging(args.log_level)
    team: dict[str, Any] = {}
    if args.mission is not None:
        team = _apply_mission_file(args)
    elif args.scene is None:
        usage_error("give --mission FILE (a team that needs nobody) or --scene FILE", prog="uavsearch agent")
    if args.self_start:
        team["self_start"] = True
    if args.quorum is not None:
        team["quorum"] = args.quorum
    cfg = AgentConfig(
        uav=args.uav,
        state_dir=args.state_dir,
        summary=args.state_dir is not None,
        takeover_after_s=args.takeover_after,
        kernels=args.kernels,
        nice=args.nice,
        belief_telemetry=args.belief_telemetry,
        **team,
        **_process_config(args),
    )
    try:
        return run_agent(cfg)
    except ValueError as exc:  # --uav out of the scene's range, and the like: before any session
        usage_error(one_line(exc), prog="uavsearch agent")


def _apply_mission_file(args: argparse.Namespace) -> dict[str, Any]:
    """`--mission FILE`: the scene, method, profile, speed, parameters and mission id come from the
    file (--set still applies on top); the state folder defaults to `state/` beside it. Returns the
    agent's assembly settings (it starts by itself)."""
    from .mission_file import load_mission_file

    try:
        mf = load_mission_file(args.mission)
    except ValueError as exc:
        usage_error(f"--mission {one_line(exc)}", prog="uavsearch agent")
    args.scene = mf.scene_path(args.mission)
    args.mission_id, args.method, args.profile, args.speed = mf.mission, mf.method, mf.profile, mf.speed
    args.params_json = mf.params_json()
    if args.state_dir is None:
        args.state_dir = args.mission.parent / "state"
    return {
        "self_start": True,
        "start_at": mf.start_at,
        "quorum": mf.quorum,
        "assemble_deadline_s": mf.assemble_deadline_s,
        "await_monitor_s": mf.await_monitor_s,
    }


def cmd_monitor(args: argparse.Namespace) -> int:
    from .monitor import MonitorConfig, run_monitor

    configure_logging(args.log_level)
    cfg = MonitorConfig(
        agents=args.agents,
        **_process_config(args),
        out=args.out,
        figures=not args.no_figures,
        mission_timeout_s=args.mission_timeout,
        startup_timeout_s=args.startup_timeout,
        rejoin_s=args.rejoin_s,
        progress=not args.quiet,
        observe=args.observe or args.passive,
        passive=args.passive,
        record=args.record,
        view_url=args.view_url,
    )
    doc, rc = run_monitor(cfg)
    if args.json:
        write_json(doc, args.json)
    if args.table and args.json != "-":
        print(_format_table(doc))
    return rc


def cmd_mission(args: argparse.Namespace) -> int:
    from .launcher import run_mission

    opts = _mission_options(args)
    if opts is None:
        return 2
    from uavsearch.sim.exits import EXIT_SIGINT, EXIT_SIGTERM

    server = None
    if args.view:
        from .view.serve import start_view

        server = start_view("mission")
        if server is None:
            return 2
        opts.view_url = server.grpc_url
    try:
        try:
            doc, rc = run_mission(opts)
        except ValueError as exc:  # a bad argument or file, found before anything started
            print(f"uavsearch mission: {exc}", file=sys.stderr)
            return 2
        if args.json:
            write_json(doc, args.json)
        if args.json != "-":
            _print_mission(doc)
        if doc.get("failure"):
            print(f"uavsearch mission: FAILED: {doc['failure']}", file=sys.stderr)
        if server is not None and rc not in (EXIT_SIGINT, EXIT_SIGTERM):  # interrupted: no lingering
            from .view.serve import keep_up

            keep_up(server, args.view_for)
        return rc
    finally:
        if server is not None:
            server.stop()


def _mission_options(args: argparse.Namespace) -> MissionOptions | None:
    """The launcher's options from `uavsearch mission`'s arguments; None (the reason on stderr) for a
    request refused before anything starts."""
    from uavsearch.cli.commands import scene_design_from_args

    from .launcher import MissionOptions

    if args.protocol != "paper":
        args.set = [*(args.set or []), f"protocol={args.protocol}"]
    if args.termination != "oracle":
        args.set = [*(args.set or []), f"termination={args.termination}"]
    if args.scene is None and args.seed is None:
        args.seed = 3
    try:
        design = None if args.scene is not None else scene_design_from_args(args, mission=True)
    except ValueError as exc:
        print(f"uavsearch mission: {one_line(exc)}", file=sys.stderr)
        return None
    if design is not None and args.case:
        args.agents = design.agents
    opts = MissionOptions(
        design=design,
        agents=args.agents,
        panel=args.panel,
        seed=args.seed,
        scene=args.scene,
        method=args.method,
        profile=args.profile,
        speed=args.speed,
        endpoint=args.endpoint,
        mission_id=args.mission_id,
        out=args.out,
        params_json=_params_json(args),
        progress=not args.quiet,
        figures=not args.no_figures,
        mission_timeout_s=args.mission_timeout,
        rejoin_s=args.rejoin_s,
        log_level=args.log_level,
        secure=args.secure,
        certs=args.certs,
        faults=[*(replace(f, restart=args.restart) for f in args.kill or []), *(args.freeze or [])],
        monitor=not args.no_monitor,
        record=not args.no_record,
    )
    if args.view_for is not None and (not args.view or args.view_for < 0):
        print("uavsearch mission: --view-for SECONDS (>= 0) goes with --view", file=sys.stderr)
        return None
    if (refused := _refused(args, opts)) is not None:
        print(f"uavsearch mission: {refused}", file=sys.stderr)
        return None
    if args.secure and opts.endpoint == DEFAULT_ENDPOINT:
        opts.endpoint = DEFAULT_SECURE_ENDPOINT
    return opts


def _refused(args: argparse.Namespace, opts: MissionOptions) -> str | None:
    """Why these mission arguments are refused before anything starts, or None."""
    if args.restart and not any(f.who.startswith("agent ") for f in args.kill or []):
        return "--restart starts a killed agent again: give --kill UAV@SECONDS"
    if args.no_monitor and args.termination != "local":
        return "--no-monitor: under the oracle rule the monitor ends the mission; give --termination local"
    if args.no_monitor and any(f.who == "monitor" for f in opts.faults):
        return "--kill monitor@T: there is no monitor (--no-monitor)"
    return None


def _print_mission(doc: dict[str, Any]) -> None:
    """The metrics table, the figures and where the results are."""
    print(_format_table(doc))
    figs = doc.get("figures") or []
    if figs:
        print("\nfigures: " + ", ".join(figs))
    out = Path(str(doc.get("out")))
    wrote = [
        str(out / n) for n in ("metrics.json", "telemetry.jsonl", "collected.json") if (out / n).exists()
    ]
    print("results: " + ", ".join(wrote))


def cmd_router(args: argparse.Namespace) -> int:
    from uavsearch.transport.process import die_with_parent
    from uavsearch.transport.router import run_router

    die_with_parent()
    configure_logging("warning")  # to stderr: a mission's `--json -` on stdout stays clean
    return run_router(_session_spec(args, "router"), quiet=args.quiet)


def cmd_watch(args: argparse.Namespace) -> int:
    from .tools.watch import WatchError, watch

    spec = _session_spec(args, args.command)
    try:
        doc = watch(
            list(spec.connect or ()),
            args.seconds,
            key=args.key,
            until_pose_sources=args.until_pose_sources,
        )
    except WatchError as exc:
        print(f"mission-watch: {exc}", file=sys.stderr)
        return 1
    write_json(doc, args.json or "-")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from .tools.compare import compare_runtimes, format_rows, summary

    seeds = args.seeds  # (a list: `_seed_list` is the option's type)
    if refused_output("mission-compare", args.out, args.json):  # before the work, not after
        return 2
    rows = compare_runtimes(
        args.panel,
        seeds,
        method=args.method,
        profile=args.profile,
        speed=args.speed,
        out=args.out,
        progress=not args.quiet,
    )
    doc = {
        "panel": args.panel,
        "method": args.method,
        "profile": args.profile,
        "speed": args.speed,
        "rows": rows,
        "summary": summary(rows),
    }
    if args.json:
        write_json(doc, args.json)
    if args.json != "-":
        print(format_rows(rows))
        print(dumps(doc["summary"]))
    return 0 if all(r["rc"] == 0 for r in rows) else 1


def _seed_list(text: str) -> list[int]:
    """An argparse type: scene seeds as `0-9` or `1,4,7` (ranges inclusive), each >= 0."""
    out: list[int] = []
    for part in text.split(","):
        a, sep, b = part.strip().partition("-")
        try:
            lo, hi = int(a), int(b if sep else a)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: {part!r} is not a seed or a range A-B") from None
        if hi < lo:
            raise argparse.ArgumentTypeError(f"{text!r}: the range {part!r} is empty")
        out.extend(range(lo, hi + 1))
    return out


def _format_table(doc: dict[str, Any]) -> str:
    """The monitor's metrics table of a mission document."""
    from .monitor import format_table

    return format_table(doc)


# -- registration ---------------------------------------------------------------------------------------


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """The agent runtime's subcommands of `uavsearch`."""
    _register_mission(sub)
    _register_agent(sub)
    _register_monitor(sub)
    _register_mission_compare(sub)
    register_collect(sub)
    register_view(sub)
    register_watch(sub, "mission-watch")
    _register_figures(sub)
    register_stress(sub)
    register_swarm(sub)
    _register_fidelity(sub)


def _fault_type(parse: Any) -> Any:
    def convert(text: str) -> Any:
        try:
            return parse(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return convert


def _add_chaos(p: argparse.ArgumentParser) -> None:
    from .chaos import parse_freeze, parse_kill

    g = p.add_argument_group("fault injection (real signals; mission seconds from the start)")
    g.add_argument(
        "--kill",
        action="append",
        type=_fault_type(parse_kill),
        metavar="WHO@SECONDS",
        help="SIGKILL agent WHO (a UAV index), the router or the monitor at that mission time (repeatable)",
    )
    g.add_argument(
        "--freeze",
        action="append",
        type=_fault_type(parse_freeze),
        metavar="UAV@SECONDS:WALL",
        help="SIGSTOP that agent at that mission time, SIGCONT after WALL wall seconds (repeatable)",
    )
    g.add_argument(
        "--restart",
        action="store_true",
        help="start every agent killed by --kill again at once (it carries on from its crash journal)",
    )


def _register_mission(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "mission",
        help="run a mission on this host: a Zenoh router, K agent processes and the monitor",
        description="Start a Zenoh router at --endpoint, the monitor and K agent processes (one OS process "
        "per UAV), show progress on stderr, print the metrics table, write metrics.json, telemetry.jsonl "
        "and figures under --out. Exit code 0 on a clean mission, 1 when an agent failed (it is named), "
        "2 on bad arguments, 130 on Ctrl-C; no process is left behind in any case.",
        epilog=JSON_SCHEMA_NOTE + " Example: uavsearch mission --agents 4 --panel A --seed 3 --profile radio "
        "--speed 50 --out out/demo",
    )
    p.add_argument("--agents", type=int, default=4, help="number of agent processes K (panel scenes have 4)")
    p.add_argument("--panel", choices=("A", "B"), default="A", help="scene panel (default A)")
    p.add_argument("--seed", type=non_negative_int, help="scene seed (default 3)")
    p.add_argument("--scene", type=Path, metavar="FILE", help="scene JSON file instead of --panel/--seed")
    from uavsearch.cli.commands import add_design_arguments

    add_design_arguments(p, agents=False)
    _add_run(p)
    p.set_defaults(speed=50.0)
    _add_mission_network(p)
    _add_chaos(p)
    _add_mission_ending(p)
    p.set_defaults(func=cmd_mission)


def _add_mission_network(p: argparse.ArgumentParser) -> None:
    """Where the mission's router listens, its id and output folder, and its TLS."""
    p.add_argument(
        "--endpoint",
        default=DEFAULT_ENDPOINT,
        help=f"the router's endpoint, explicit address (default {DEFAULT_ENDPOINT})",
    )
    p.add_argument("--mission-id", help="mission id (default m<launcher pid>)")
    p.add_argument("--out", type=Path, help="output directory (default out/mission-<id>)")
    p.add_argument(
        "--secure",
        action="store_true",
        help="every link over TLS with mutual authentication, and an access policy under which agent k "
        "may put only keys whose src is k (default endpoint then tls/127.0.0.1:7447)",
    )
    p.add_argument(
        "--certs",
        type=Path,
        metavar="DIR",
        help="with --secure: the certificates (`uavsearch certs`); default: fresh ones in OUT/certs",
    )


def _add_mission_ending(p: argparse.ArgumentParser) -> None:
    """What the mission writes, how long it may run, its protocol and its progress lines."""
    p.add_argument(
        "--json",
        metavar="PATH",
        help="write the metrics document to PATH ('-' for stdout, then no table)",
    )
    p.add_argument(
        "--mission-timeout",
        type=positive_float,
        default=600.0,
        help="wall seconds before the monitor gives up (default 600)",
    )
    _add_rejoin(p)
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument(
        "--protocol",
        choices=("paper", "robust"),
        default="robust",
        help="region hand-off and DSF: robust (default; acknowledged, safe under faults) or the paper's "
        "one-shot protocols (ideal delivery assumed)",
    )
    p.add_argument(
        "--termination",
        choices=("oracle", "local"),
        default="local",
        help="who ends the mission: local (default: the team starts and ends by itself, each UAV stopping "
        "on the team's own gossiped coverage decision; the monitor only watches; docs/termination.md) "
        "or oracle (the paper's T_end: the monitor starts the team and stops it when the team-wide "
        "union crosses coverage_stop)",
    )
    p.add_argument(
        "--no-monitor",
        action="store_true",
        help="with --termination local: no monitor at all; the team starts, ends and measures itself "
        "(each agent writes OUT/state/uav-K.summary.json; the launcher merges them as `uavsearch "
        "collect OUT` does)",
    )
    _add_view(p)
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def _register_agent(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "agent",
        help="run one UAV agent process (for multi-host runs by hand)",
        description="One UAV: hosts the core brain, emulated kinematics and sensing clock, talks only "
        "through Zenoh (fault shim on every agent channel). With --mission FILE it needs no other "
        "process: it assembles with its team, stops on the team's decision and writes its summary; "
        "with --scene it waits for the monitor's start command.",
        epilog="Examples: uavsearch agent --mission out/m/mission.json --uav 2 --connect tcp/10.0.0.1:7447; "
        "uavsearch agent --uav 2 --scene scene.json --connect tcp/10.0.0.1:7447 --mode client --speed 50",
    )
    p.add_argument("--uav", type=int, required=True, help="this UAV's index in the scene")
    p.add_argument(
        "--scene",
        type=Path,
        metavar="FILE",
        help="scene JSON (`uavsearch scene` writes one); without --mission the agent waits for the "
        "monitor's start",
    )
    _add_team_start(p)
    p.add_argument(
        "--state-dir",
        type=Path,
        metavar="DIR",
        help="keep a crash journal in DIR/uav-K.jsonl; an agent started again with the same DIR and "
        "--uav carries on from it (records, region, pose) and rejoins the running mission",
    )
    p.add_argument(
        "--takeover-after",
        type=positive_float,
        default=3.0,
        metavar="SECONDS",
        help="robust protocol: wall seconds a peer whose liveliness token vanished has to come back "
        "or speak before this agent declares it gone for good and the team divides its cells "
        "(default 3)",
    )
    p.add_argument(
        "--nice",
        type=int,
        default=0,
        choices=range(20),
        metavar="N",
        help="add N (0-19) to this process's scheduling niceness (the mission launcher runs its agents "
        "at 5, so that the monitor and the router go first on a shared host; default 0)",
    )
    p.add_argument(
        "--kernels",
        choices=("numpy", "numba"),
        default="numpy",
        help="the belief and planning kernels' backend (the same results, bit for bit): numpy keeps "
        "numba's ~60 MiB out of the agent process (default numpy; Hollinger and Hou plan paths "
        "with numba either way)",
    )
    _add_belief_telemetry(p)
    _add_network(p)
    _add_run(p)
    p.set_defaults(func=cmd_agent)


def _add_belief_telemetry(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--belief-telemetry",
        action="store_true",
        help="send this UAV's belief map (at most 32 x 32, one byte a cell), and the region messages its "
        "shim dropped, with each stats report, for the mission's recording (uavsearch view; the "
        "launcher sets it when it records)",
    )


def _add_view(p: argparse.ArgumentParser) -> None:
    """`mission --view` and its recording (`uavsearch.agents.view`, docs/view.md)."""
    p.add_argument(
        "--view",
        action="store_true",
        help="watch the mission live in the browser: starts a Rerun server on 127.0.0.1 and prints the "
        "URL to open (needs uavsearch[view]; every mission writes OUT/mission.rrd when Rerun is "
        "installed; docs/view.md)",
    )
    p.add_argument(
        "--no-record",
        action="store_true",
        help="write no OUT/mission.rrd (by default a mission records itself when Rerun is installed, "
        "and its agents send their belief maps with their stats reports; with --no-monitor a passive "
        "observer, which the team cannot see, records it)",
    )
    p.add_argument(
        "--view-for",
        type=float,
        metavar="SECONDS",
        help="with --view: keep the view up this long after the mission (default: until Ctrl-C)",
    )


def _add_rejoin(p: argparse.ArgumentParser) -> None:
    """`--rejoin-s` of the monitor (and of `mission`, which hands it to its monitor)."""
    p.add_argument(
        "--rejoin-s",
        type=positive_float,
        default=20.0,
        metavar="S",
        help="wall seconds an agent whose liveliness token vanished has to come back (restarted from "
        "its journal) before the monitor counts it lost (default 20)",
    )


def _add_team_start(p: argparse.ArgumentParser) -> None:
    """An agent that starts with its team by itself (`uavsearch.agents.standalone`)."""
    p.add_argument(
        "--mission",
        type=Path,
        metavar="FILE",
        help="the mission file (`uavsearch mission` writes OUT/mission.json; docs/termination.md): scene, "
        "method, profile, speed and parameters; the agent starts with its team by itself, ends on the "
        "team's own decision and writes its summary under --state-dir (default: state/ beside FILE)",
    )
    p.add_argument(
        "--self-start",
        action="store_true",
        help="start with the team by itself (hellos on the `team` channel) instead of at the monitor's "
        "start (implied by --mission)",
    )
    p.add_argument(
        "--quorum",
        type=positive_int,
        metavar="N",
        help="with --self-start: members (this one counted) that may start without the rest after the "
        "assembly deadline (default: a majority)",
    )


def _register_monitor(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "monitor",
        help="run the monitor (evaluation observer) for a mission (for multi-host runs by hand)",
        description="Waits for K agents, starts the mission, computes the metrics from the unfaulted "
        "telemetry plane, announces T_end, stops the agents, writes metrics.json, telemetry.jsonl and "
        "figures.",
        epilog=JSON_SCHEMA_NOTE,
    )
    p.add_argument("--scene", type=Path, required=True, metavar="FILE", help="the mission's scene JSON")
    p.add_argument("--agents", type=int, default=4, help="number of agents K to wait for (default 4)")
    p.add_argument("--out", type=Path, help="directory for metrics.json, telemetry.jsonl and figures")
    p.add_argument("--json", metavar="PATH", help="write the metrics document to PATH ('-' for stdout)")
    p.add_argument("--table", action="store_true", help="print the metrics table on stdout")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument(
        "--mission-timeout",
        type=positive_float,
        default=600.0,
        help="wall seconds of mission before giving up",
    )
    p.add_argument(
        "--startup-timeout", type=positive_float, default=120.0, help="wall seconds to wait for every agent"
    )
    _add_rejoin(p)
    p.add_argument(
        "--observe",
        action="store_true",
        help="the team starts by itself (agents with --mission or --self-start): send no start, "
        "only watch and measure",
    )
    p.add_argument(
        "--passive",
        action="store_true",
        help="only listen, for a team with no monitor (mission --no-monitor): no liveliness token, no "
        "command; ends when every agent sent its final report. Its metrics are what it saw, not the "
        "mission's (those come from uavsearch collect). Implies --observe",
    )
    p.add_argument(
        "--record", type=Path, metavar="FILE.rrd", help="record the mission for Rerun (uavsearch[view])"
    )
    p.add_argument("--view-url", metavar="URL", help="stream the recording live to this Rerun server")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    _add_network(p)
    _add_run(p)
    p.set_defaults(func=cmd_monitor)


def _register_mission_compare(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "mission-compare",
        help="the same scenes through the lockstep simulator and through Zenoh missions, side by side",
        description="For each scene seed: run_trial (lockstep, ideal delivery) and a 4-agent Zenoh mission "
        "with --profile; prints C_first/C_all/success/N_msg of both and the mission's distributed facts.",
    )
    p.add_argument("--panel", choices=("A", "B"), default="A")
    p.add_argument(
        "--seeds", type=_seed_list, default="0-9", help="scene seeds, e.g. 0-9 or 1,4,7 (default 0-9)"
    )
    p.add_argument("--method", choices=method_names(), default="proposed")
    p.add_argument("--profile", default="ideal")
    p.add_argument("--speed", type=positive_float, default=50.0)
    p.add_argument("--out", type=Path, help="directory for the missions' outputs (default a temporary one)")
    p.add_argument("--json", metavar="PATH", help="write rows and summary as JSON ('-' for stdout)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_compare)


def _register_fidelity(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "fidelity",
        help="lockstep, async simulation and Zenoh side by side on the same scenes (ideal)",
        description="The three runtimes on the same panel scenes under the ideal profile, with paired "
        "95%% CIs against the lockstep reference, and the async runtime with instant flights (the "
        "ablation that measures how much of the gap is flight time). JSON: {panel, seed, scenes, "
        "per_scene {runtime: [{C_first, C_all, success}]}, summary [...]}.",
    )
    p.add_argument("--panel", choices=("A", "B"), default="A")
    p.add_argument("--seed", type=non_negative_int, default=1, help="first scene seed (default 1)")
    p.add_argument("--scenes", type=int, default=50, help="lockstep and async scenes (default 50)")
    p.add_argument(
        "--zenoh-scenes", type=int, default=10, help="Zenoh missions, the first scenes (default 10)"
    )
    p.add_argument("--speed", type=positive_float, default=50.0, help="Zenoh mission speed-up (default 50)")
    p.add_argument(
        "--workers", type=positive_int, default=2, help="worker processes for the simulations (default 2)"
    )
    p.add_argument("--json", metavar="PATH", help="write the results as JSON ('-' for stdout)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_fidelity)


def cmd_fidelity(args: argparse.Namespace) -> int:
    from .tools.fidelity import compare_three, summary_table

    if args.scenes < 1 or not 0 <= args.zenoh_scenes <= args.scenes:
        print("uavsearch fidelity: need --scenes >= 1 and 0 <= --zenoh-scenes <= --scenes", file=sys.stderr)
        return 2
    if refused_output("fidelity", None, args.json):  # before the work, not after
        return 2
    say = Progress("fidelity", enabled=not args.quiet)
    say(f"{args.scenes} scenes x 3 simulated runtimes, then {args.zenoh_scenes} Zenoh missions")
    doc = compare_three(
        args.panel, args.seed, args.scenes, args.zenoh_scenes, speed=args.speed, workers=args.workers,
        progress=say,
    )  # fmt: skip
    if args.json:
        write_json(doc, args.json)
    if args.json != "-":
        print(summary_table(doc["summary"]))
    return 0


def _register_figures(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "figures",
        help="the paper's figures: Fig. 7/8 for one scene per method; support maps (Figs. 9-10)",
        description="Runs each method on one scene in the lockstep simulator and draws its trajectories over "
        "the initial and final regions (Fig. 7) and its inspection-status map (Fig. 8) as PNG files "
        "METHOD-trajectories_regions.png and METHOD-inspection_status.png under --out. The positive-event "
        "support maps (section 7.4): `figures support DIR` (a Zenoh mission's --out folder or a lockstep "
        "trial folder), `figures fig9` and `figures fig10` (see `uavsearch figures fig9 --help`).",
        epilog="Example: uavsearch figures --panel A --seed 3 --methods proposed static-voronoi no-dsf "
        "--out out/fig",
    )
    p.add_argument("--panel", choices=("A", "B"), default="A")
    p.add_argument("--seed", type=non_negative_int, default=3, help="scene seed (default 3)")
    p.add_argument("--scene", type=Path, metavar="FILE", help="a scene JSON instead of --panel/--seed")
    p.add_argument(
        "--methods",
        nargs="+",
        choices=method_names(),
        default=["proposed", "static-voronoi", "no-dsf"],
    )
    p.add_argument(
        "--out", type=Path, default=Path("out/figures"), help="output folder (default out/figures)"
    )
    p.set_defaults(func=cmd_figures)
    _register_support_figures(p)


SUPPORT_CHOICES = (
    "Support maps (uavsearch.sim.support): each positive record a UAV holds at the end (own and received) "
    "adds an isotropic Gaussian exp(-d^2/(2 sigma_corr^2)) at its cell; the sum is multiplied by the "
    "visible initial prior; the team average is the mean of the per-UAV maps; all support panels of a "
    "figure are divided by their largest value (one colour scale, no ground truth used). sigma_corr is "
    "not given by the paper: 2.2 cells (Table 3's sigma) unless --sigma-corr."
)


def _register_support_figures(p: argparse.ArgumentParser) -> None:
    """`figures support|fig9|fig10`: optional sub-commands, so `figures --panel ...` stays as it was."""
    from uavsearch.cli.options import positive_float

    figs = p.add_subparsers(dest="figure", metavar="{support,fig9,fig10}", required=False)
    s = figs.add_parser(
        "support",
        help="per-UAV and team-average positive-event support maps of one trial or mission",
        description="Draws support.png: every UAV's prior-weighted positive-event support, the team average "
        "and the ground truth (targets as white stars), for DIR (a Zenoh mission's --out folder: "
        "scene.json + telemetry.jsonl; or a lockstep trial folder: scene.json + positives.json), or, "
        "without DIR, for a lockstep trial of --method on --panel/--seed (or --scene), whose trial folder "
        "is written to --out first. " + SUPPORT_CHOICES,
        epilog="Examples: uavsearch figures support out/demo; "
        "uavsearch figures support --panel A --seed 3 --method no-dsf --out out/figures/support",
    )
    s.add_argument("dir", nargs="?", type=Path, help="a mission's --out folder or a trial folder")
    s.add_argument("--panel", choices=("A", "B"), default="A", help="without DIR: the panel (default A)")
    s.add_argument("--seed", type=non_negative_int, default=3, help="without DIR: the scene seed (default 3)")
    s.add_argument("--scene", type=Path, metavar="FILE", help="without DIR: a scene JSON instead")
    s.add_argument(
        "--method", choices=method_names(), default="proposed", help="without DIR (default proposed)"
    )
    s.add_argument("--out", type=Path, help="output folder (default DIR, or out/figures/support)")
    s.add_argument(
        "--sigma-corr", type=positive_float, default=2.2, help="kernel width in cells (default 2.2)"
    )
    s.set_defaults(func=cmd_figures_support)
    for name, what in (
        ("fig9", "initial prior, team-average support of Proposed and of No-DSF, ground truth"),
        ("fig10", "the support held by each Proposed UAV, the team average, ground truth"),
    ):
        f = figs.add_parser(
            name,
            help=f"the paper's {name.replace('fig', 'Fig. ')}: {what}",
            description=f"The paper's {name.replace('fig', 'Fig. ')} on one boundary scene (panel A by "
            f"default) from lockstep trials: {what}. Writes {name}_support.png and the trial folders "
            "(re-drawable with `figures support DIR`) under --out. " + SUPPORT_CHOICES,
            epilog=f"Example: uavsearch figures {name} --seed 3 --out out/figures/{name}",
        )
        f.add_argument(
            "--panel", choices=("A", "B"), default="A", help="A: boundary-crossing scenes (default)"
        )
        f.add_argument("--seed", type=non_negative_int, default=3, help="scene seed (default 3)")
        f.add_argument(
            "--out", type=Path, default=Path(f"out/figures/{name}"), help=f"default out/figures/{name}"
        )
        f.add_argument(
            "--sigma-corr", type=positive_float, default=2.2, help="kernel width in cells (default 2.2)"
        )
        f.set_defaults(func=cmd_fig9 if name == "fig9" else cmd_fig10)


def _support_trial(scene: Any, method: str, folder: Path) -> tuple[Any, Any]:
    """A lockstep trial of `method` on `scene`, saved as a trial folder; (its metrics, its source)."""
    import numpy as np

    from uavsearch.model.params import SearchParams
    from uavsearch.sim.lockstep import Trace, run_trial

    from .tools.support_figures import load_source, save_trial

    params = SearchParams(**scene.params_defaults())
    trace = Trace(paths=[], initial_owner=np.zeros(1))
    t = run_trial(scene, method, params, trace=trace)
    save_trial(folder, scene, trace, method, t)
    return t, load_source(folder)


def _say_trial(method: str, t: Any, folder: Path) -> None:
    print(f"{method:<15} C_first={t.C_first:.3f} C_all={t.C_all:.3f} success={'yes' if t.success else 'no'} "
          f"-> trial folder {folder}")  # fmt: skip


def _figure_scene(args: argparse.Namespace) -> Any:
    from uavsearch.sim.scenes import Scene, generate_scene

    if getattr(args, "scene", None):
        return Scene.load(args.scene)
    return generate_scene(args.panel, args.seed)


def cmd_figures_support(args: argparse.Namespace) -> int:
    """`figures support`: the support maps of a mission or trial folder, or of a fresh lockstep trial."""
    from .tools.support_figures import draw_support, load_source

    try:
        if args.dir is not None:
            source = load_source(args.dir)
            out = args.out or args.dir
        else:
            out = args.out or Path("out/figures/support")
            t, source = _support_trial(_figure_scene(args), args.method, out)
            _say_trial(args.method, t, out)
        dest = draw_support(source, out / "support.png", args.sigma_corr)
    except (ValueError, OSError) as exc:
        print(f"uavsearch figures support: {one_line(exc)}", file=sys.stderr)
        return 2
    print(f"support maps of {source.label} -> {dest}")
    return 0


def cmd_fig9(args: argparse.Namespace) -> int:
    """Fig. 9: Proposed against No-DSF on one scene, team-average support beside the prior and truth."""
    from .tools.support_figures import draw_fig9

    try:
        scene = _figure_scene(args)
        sources = []
        for m in ("proposed", "no-dsf"):
            t, src = _support_trial(scene, m, args.out / m)
            _say_trial(m, t, args.out / m)
            sources.append(src)
        dest = draw_fig9(sources[0], sources[1], args.out / "fig9_support.png", args.sigma_corr)
    except (ValueError, OSError) as exc:
        print(f"uavsearch figures fig9: {one_line(exc)}", file=sys.stderr)
        return 2
    print(f"Fig. 9 -> {dest}")
    return 0


def cmd_fig10(args: argparse.Namespace) -> int:
    """Fig. 10: the support held by each Proposed UAV, their team average and the ground truth."""
    from .tools.support_figures import draw_support

    try:
        t, src = _support_trial(_figure_scene(args), "proposed", args.out / "proposed")
        _say_trial("proposed", t, args.out / "proposed")
        dest = draw_support(src, args.out / "fig10_support.png", args.sigma_corr, name="Fig. 10")
    except (ValueError, OSError) as exc:
        print(f"uavsearch figures fig10: {one_line(exc)}", file=sys.stderr)
        return 2
    print(f"Fig. 10 -> {dest}")
    return 0


def cmd_figures(args: argparse.Namespace) -> int:
    """Lockstep trials with a Trace, drawn by the same code as a mission's figures."""
    import numpy as np

    from uavsearch.model.params import SearchParams
    from uavsearch.sim.lockstep import Trace, run_trial
    from uavsearch.sim.scenes import Scene, generate_scene

    from .tools.figures import FigureData, draw_figures

    params = SearchParams()
    scene = Scene.load(args.scene) if args.scene else generate_scene(args.panel, args.seed, params)
    args.out.mkdir(parents=True, exist_ok=True)
    for m in args.methods:
        trace = Trace(paths=[], initial_owner=np.zeros(1))
        t = run_trial(scene, m, params, trace=trace)
        files = draw_figures(FigureData.from_trace(scene, trace, m), args.out, prefix=f"{m}-")
        print(
            f"{m:<15} C_first={t.C_first:.3f} C_all={t.C_all:.3f} success={'yes' if t.success else 'no'} "
            f"rho_rev={t.rho_rev:.3f} -> {', '.join(str(f) for f in files)}"
        )
    return 0


def register_watch(sub: argparse._SubParsersAction, name: str) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        name,
        help="a raw Zenoh session that counts a mission's messages per channel and source",
        description="Connects (client mode, no listener) to a mission's endpoint and counts the samples "
        "under uavsearch/** by channel and source key, bypassing the Bus, codec and shim. Prints JSON.",
        epilog="Example: uavsearch mission-watch --connect tcp/127.0.0.1:7447 --seconds 10",
    )
    add_network_arguments(p, modes=("client",), listen=None, connect=(DEFAULT_ENDPOINT,), config=False)
    p.add_argument("--seconds", type=float, default=10.0, help="how long to listen (default 10)")
    p.add_argument(
        "--key",
        default="uavsearch/**",
        help="key expression to subscribe to (default uavsearch/**)",
    )
    p.add_argument(
        "--until-pose-sources",
        type=int,
        default=0,
        help="return early once this many pose sources and a DSF message were seen",
    )
    p.add_argument("--json", metavar="PATH", help="write the counts to PATH (default stdout)")
    p.set_defaults(func=cmd_watch)


def register_internal(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """`router` and `watch` of `python -m uavsearch.agents` (not in the main CLI: the transport
    package may register its own `router`)."""
    p = sub.add_parser("router", help="a Zenoh router in this Python process")
    add_network_arguments(p, modes=("router",), listen=("tcp/127.0.0.1:7447",), connect=())
    add_secure_arguments(p, router=True)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_router)
    register_watch(sub, "watch")

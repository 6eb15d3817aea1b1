"""`uavsearch collect OUT`: a mission's metrics from its agents' own summaries, worked out offline.

Every agent of a team that needs nobody writes `OUT/state/uav-K.summary.json`
(`uavsearch.agents.standalone.Summary`). This merges them with the scene's truth (`OUT/scene.json`),
the one place that reads it, into the metrics a monitor would have measured:

- every sensing action of every UAV, in mission-time order (ties by UAV), is replayed into the
  simulator's own `Evaluator`, which gives C_first, C_all, success, rho_rev, C_end and the targets
  found; L_team is the distance the UAVs say they flew;
- the oracle T_end is the mission time at which that union first exceeded `coverage_stop`, and the
  `termination` section compares each UAV's decision with it, exactly as the monitor's does
  (`uavsearch.agents.monitor.results.termination`);
- `dsf_coverage` is the share of the team's positive records each UAV ended holding (the monitor's
  `dsf_consistency` needs the records offered to each UAV, which only its telemetry shows);
- `orphan_cells_end` and `double_owned_end` come from the regions the UAVs that finished ended with;
  under the robust protocol the UAVs that did not finish are `losses_survived` when those own every
  cell once (the team took their cells over), as the monitor says;
- `N_msg` counts the agent messages the UAVs sent on the brain's channels (their Bus counters), not
  the pose beacons and hellos; payload figures need the monitor and are not given.

The sensing actions, legs and decision come from each UAV's events log (`uav-K.events.jsonl`, one
line appended as each happens), so an agent killed and never restarted loses none of them; only its
records, region and message counts are those of its last summary (rewritten with every stats
report); `incomplete` names the summaries that are not final. With a monitor too, both sets of
figures agree within one sensing step (the test bed checks).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from uavsearch.cli.output import format_pairs, write_json
from uavsearch.sim.metrics import Evaluator
from uavsearch.sim.scenes import Scene

from .config import mission_params
from .mission_file import MissionFile, load_mission_file
from .monitor.results import stop_figures
from .standalone import read_summaries
from .telemetry import region_from_hex

NOT_BRAIN_CHANNELS = frozenset({"pose", "team", "telemetry", "control"})


class CollectError(ValueError):
    """The folder holds no mission that can be collected (the message says what is missing)."""


def collect(out: Path) -> dict[str, Any]:
    """The metrics document of the mission in `out` from its summaries (see the module docstring)."""
    scene_path = out / "scene.json"
    if not scene_path.exists():
        raise CollectError(f"{out}: no scene.json (is this a mission's output folder?)")
    scene = Scene.load(scene_path)
    mf = _mission_file(out)
    params = mission_params(scene, None if mf is None else mf.params_json())
    summaries = read_summaries(out / "state")
    if not summaries:
        raise CollectError(f"{out}/state: no agent summaries (uav-K.summary.json)")
    ev = Evaluator(scene.truth.targets, scene.grid_size, 1.0)  # measured to the team's own stop
    sensings = sorted((s[0], uav, (s[1], s[2]), s[3]) for uav, d in summaries.items() for s in d["sensings"])
    oracle_t: float | None = None
    for t, uav, cell, z in sensings:
        ev.on_sense(uav, cell, z)
        if oracle_t is None and ev.coverage > params.coverage_stop:
            oracle_t = t
    ev.travel = sum(float(d.get("travel", 0.0)) for d in summaries.values())
    ev.n_msg = sum(
        int(n)
        for d in summaries.values()
        for ch, n in d.get("messages_sent", {}).items()
        if ch not in NOT_BRAIN_CHANNELS
    )
    stops = {uav: d["decision"] for uav, d in summaries.items() if d.get("decision")}
    # in the mission at its end: a UAV that wrote its final summary (one killed for good did not)
    present = {uav for uav, d in summaries.items() if d.get("final")} | set(stops)
    trial = ev.result(
        scene.seed,
        panel=scene.panel,
        method=None if mf is None else mf.method,
        profile=None if mf is None else mf.profile,
        speed=None if mf is None else mf.speed,
        protocol=params.protocol,
        runtime="zenoh",
        collected_from="summaries",
        agents_summarised=sorted(summaries),
        incomplete=sorted(u for u, d in summaries.items() if not d.get("final")),
        mission_time_s=max((float(d.get("t", 0.0)) for d in summaries.values()), default=0.0),
        dsf_coverage=_dsf_coverage(summaries),
        **_ownership(summaries, scene.grid_size, params.protocol == "robust"),
        termination={
            "rule": params.termination,
            "oracle_t_end_s": oracle_t,
            **stop_figures(oracle_t, stops, present),
        },
    )
    return trial.model_dump(mode="json")


def _mission_file(out: Path) -> MissionFile | None:
    """The mission file a team that needs nobody started from (`OUT/mission.json`), or None (then the
    parameters' defaults)."""
    path = out / "mission.json"
    if not path.exists():
        return None
    try:
        return load_mission_file(path)
    except ValueError as exc:
        raise CollectError(str(exc)) from None


def _ownership(summaries: dict[int, dict[str, Any]], grid: tuple[int, int], robust: bool) -> dict[str, Any]:
    """The regions the UAVs that finished the mission ended with: `orphan_cells_end` (owned by none
    of them), `double_owned_end` (by two or more), and, robust, `losses_survived`: the UAVs that did
    not finish (killed for good) when the rest own every cell once (their cells were taken over)."""
    finished = {u: d for u, d in summaries.items() if d.get("final") and d.get("region")}
    owners = sum(
        (region_from_hex(d["region"], grid).astype(int) for d in finished.values()), np.zeros(grid, int)
    )
    orphans, doubled = int((owners == 0).sum()), int((owners > 1).sum())
    gone = sorted(set(summaries) - set(finished))
    return {
        "orphan_cells_end": orphans,
        "double_owned_end": doubled,
        "losses_survived": gone if robust and gone and not orphans and not doubled else [],
    }


def _dsf_coverage(summaries: dict[int, dict[str, Any]]) -> float | None:
    """The mean share of the team's positive records (every z = 1 any UAV sensed) each UAV holds."""
    positives = {
        (uav, s[4]) for uav, d in summaries.items() for s in d["sensings"] if s[3] == 1 and len(s) > 4
    }
    if not positives:
        return None
    shares = [
        len(positives & {tuple(r) for r in d.get("records", [])}) / len(positives) for d in summaries.values()
    ]
    return round(sum(shares) / len(shares), 6)


def format_collected(doc: dict[str, Any]) -> str:
    term = doc.get("termination") or {}
    lag = term.get("termination_lag_s") or {}
    return format_pairs(
        [
            ("scene", f"panel {doc.get('panel')} seed {doc.get('scene_seed')}"),
            (
                "from",
                f"summaries of UAVs {doc.get('agents_summarised')} (not final: {doc.get('incomplete')})",
            ),
            ("C_first", doc.get("C_first")),
            ("C_all", doc.get("C_all")),
            ("success", doc.get("success")),
            ("targets found", doc.get("targets_found")),
            ("C_end", doc.get("C_end")),
            ("L_team (cells)", round(float(doc.get("L_team") or 0.0), 3)),
            ("N_msg (agent messages sent)", doc.get("N_msg")),
            ("dsf_coverage", doc.get("dsf_coverage")),
            ("oracle T_end (s)", term.get("oracle_t_end_s")),
            (
                "termination lag p50 / p99 / max (s)",
                f"{lag.get('p50')} / {lag.get('p99')} / {lag.get('max')}",
            ),
            ("early_stops / never_stopped", f"{term.get('early_stops')} / {term.get('never_stopped')}"),
        ]
    )


def cmd_collect(args: argparse.Namespace) -> int:
    try:
        doc = collect(args.out)
    except (CollectError, OSError, ValueError) as exc:
        print(f"uavsearch collect: {exc}", file=sys.stderr)
        return 2
    path = args.out / "collected.json"
    write_json(doc, path)
    if args.json:
        write_json(doc, args.json)
    if args.json != "-":
        print(format_collected(doc))
        print(f"\nresults: {path}")
    term = doc["termination"]
    return 1 if term["early_stops"] or term["never_stopped"] else 0


def register_collect(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "collect",
        help="a mission's metrics from its agents' own summaries (a team flown without a monitor)",
        description="Merge OUT/state/uav-K.summary.json (every agent of a --mission team writes one) with "
        "the scene's truth in OUT/scene.json: C_first, C_all, success, rho_rev, L_team, dsf_consistency, "
        "the oracle T_end and each UAV's stop against it (termination lag, early_stops, never_stopped). "
        "Writes OUT/collected.json. Exit 0; 1 when a UAV stopped before the oracle T_end or never "
        "stopped; 2 when OUT holds no collectable mission.",
        epilog="Example: uavsearch mission --no-monitor --out out/m1 && uavsearch collect out/m1",
    )
    p.add_argument("out", type=Path, metavar="OUT", help="the mission's output folder")
    p.add_argument("--json", metavar="PATH", help="also write the document to PATH ('-': stdout, no table)")
    p.set_defaults(func=cmd_collect)

"""`uavsearch stress`: many faulty missions, one row each, replayable from the row alone.

A row is one mission of one (profile, protocol, scene). Its seeds depend only on (`--seed`, the
profile's name, the scene index), never on its position in the run or on what else the run holds:
`scene_seed = seed + i` (as `simulate` and `compare` number their scenes) and `run_seed`, which
seeds the fault shim's streams, is a BLAKE2b hash of (seed, profile, scene_seed). The protocol is
deliberately not in `run_seed`: the paper's protocol and the robust one meet the same fault streams
on the same scene, so their rows are paired. A subset run therefore reproduces the same rows.

Runtimes: `async` is the deterministic simulation (`uavsearch.agents.simulate`): a row replays bit
for bit (`--replay ROW.json`), and rows run in parallel on every core (`--workers`, spawned worker
processes) or on a Dask cluster (`--cluster`), through `uavsearch.sim.sweep.map_ordered`. `zenoh`
flies real agent processes through the shim (`uavsearch.agents.launcher`), one mission at a time at
`--speed`, on this machine; its rows are measurements, not replayable.

Invariants per row (measured by the monitor, the same code in both runtimes): `double_owned_max`
(over the whole run), `orphan_cells_end` and `dsf_consistency` (after the quiescence that follows
T_end).
"""

from __future__ import annotations

import hashlib
import json
import math
import tempfile
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from uavsearch.sim.designs import SceneDesign

ROW_FIELDS = (
    "profile",
    "protocol",
    "scene_seed",
    "run_seed",
    "C_first",
    "C_all",
    "success",
    "rho_rev",
    "double_owned_max",
    "orphan_cells_end",
    "dsf_consistency",
    "N_msg",
    "payload_bytes",
)
EXTRA_FIELDS = (
    "dsf_coverage",
    "L_team",
    "payload_values",
    "mission_time_s",
    "end_reason",
    "failure",
    "messages",
)
TIMING_FIELDS = ("cpu_s", "wall_s")
CHANNEL_COUNTERS = ("sent", "delivered", "dropped", "duplicated", "rejected")


class RowSpec(BaseModel):
    """Everything that decides one row's mission (a row's JSON holds all of it)."""

    model_config = ConfigDict(frozen=True, extra="ignore")

    runtime: Literal["async", "zenoh"] = "async"
    profile: str = Field(description="a shipped profile's name or a TOML path")
    protocol: Literal["paper", "robust"] = "paper"
    panel: Literal["A", "B"] = "A"
    method: str = "proposed"
    scene_seed: int
    run_seed: int
    speed: float = Field(50.0, gt=0, description="zenoh runtime only")
    params: dict[str, Any] = Field(default_factory=dict, description="SearchParams overrides")
    design: SceneDesign | None = Field(None, description="a generated scene's design (None: the panel's)")


def run_seed(seed: int, profile: str, scene_seed: int) -> int:
    """The fault streams' seed of a row: a stable function of (seed, profile, scene), nothing else."""
    h = hashlib.blake2b(f"stress|{seed}|{profile}|{scene_seed}".encode(), digest_size=4)
    return int.from_bytes(h.digest(), "big")


def profile_name(profile: str) -> str:
    """A row's `profile`: the shipped name, or the TOML file's profile name."""
    from uavsearch.transport.faults import load_profile

    return load_profile(profile).name


def plan_rows(
    *,
    runtime: str,
    profiles: Sequence[str],
    protocols: Sequence[str],
    scenes: int,
    seed: int,
    panel: str = "A",
    method: str = "proposed",
    speed: float = 50.0,
    params: dict[str, Any] | None = None,
    design: SceneDesign | None = None,
) -> list[RowSpec]:
    """The rows of one invocation, profile-major then protocol then scene."""
    if scenes < 1:
        raise ValueError(f"--scenes must be >= 1, got {scenes}")
    out = []
    for prof in profiles:
        name = profile_name(prof)
        for proto in protocols:
            for i in range(scenes):
                s = seed + i
                out.append(
                    RowSpec(
                        runtime=runtime,  # type: ignore[arg-type]
                        profile=prof,
                        protocol=proto,  # type: ignore[arg-type]
                        panel=panel,  # type: ignore[arg-type]
                        method=method,
                        scene_seed=s,
                        run_seed=run_seed(seed, name, s),
                        speed=speed,
                        params=dict(params or {}),
                        design=design,
                    )
                )
    return out


def _mission_params(spec: RowSpec) -> dict[str, Any]:
    values = dict(spec.params)
    if spec.protocol != "paper":
        values["protocol"] = spec.protocol
    return values


def run_row(spec: RowSpec, record: Path | None = None) -> dict[str, Any]:
    """Fly one row's mission and return the row; `record`: an async row's Rerun recording there."""
    from uavsearch.model.params import SearchParams
    from uavsearch.sim.scenes import design_scene, generate_scene
    from uavsearch.sim.sweep import design_params

    values = _mission_params(spec)
    known = {k: v for k, v in values.items() if k in SearchParams.model_fields}
    if spec.design is None:
        scene = generate_scene(spec.panel, spec.scene_seed, SearchParams(**known))
    else:
        scene = design_scene(spec.design, spec.scene_seed, design_params(spec.design, known))
    doc = (
        _run_async(spec, scene, values, record)
        if spec.runtime == "async"
        else _run_zenoh(spec, scene, values)
    )
    row = _spec_fields(spec)
    row["profile"] = profile_name(spec.profile)
    row["profile_source"] = spec.profile
    for f in ROW_FIELDS[4:] + EXTRA_FIELDS:
        row[f] = doc.get(f)
    if "termination" in doc:  # local termination (the paper's rule adds nothing to a row)
        row["termination"] = doc["termination"]
    row["cpu_s"] = doc.get("cpu_s")
    row["wall_s"] = doc.get("sim_wall_s", doc.get("wall_s"))
    return row


def _run_async(
    spec: RowSpec, scene: Any, values: dict[str, Any], record: Path | None = None
) -> dict[str, Any]:
    from .simulate import SimulatedMission, simulate_mission

    run = SimulatedMission(
        scene=scene, method=spec.method, profile=spec.profile, run_seed=spec.run_seed, params=values,
        record=record,
    )  # fmt: skip
    return simulate_mission(run)


def _run_zenoh(spec: RowSpec, scene: Any, values: dict[str, Any]) -> dict[str, Any]:
    doc, _rc = fly_zenoh_mission(
        scene, method=spec.method, profile=spec.profile, speed=spec.speed, params=values
    )  # fmt: skip
    return doc


def fly_zenoh_mission(
    scene: Any,
    *,
    method: str = "proposed",
    profile: str = "ideal",
    speed: float = 50.0,
    params: dict[str, Any] | None = None,
    out: Path | None = None,
    mission_id: str | None = None,
    log_level: str = "error",  # the shim's expected rejections would flood stderr
) -> tuple[dict[str, Any], int]:
    """One real mission over Zenoh (router, monitor, K agent processes) of `scene`, its router on a
    free loopback port, its files in `out` (default: a temporary folder, removed after);
    the monitor's metrics document and the launcher's exit code."""
    from uavsearch.transport.session import free_port

    from .launcher import MissionOptions, run_mission

    with tempfile.TemporaryDirectory(prefix="uavsearch-mission-") as tmp:
        folder = out if out is not None else Path(tmp) / "mission"
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / "scene.json"
        scene.save(path)
        opts = MissionOptions(
            agents=len(scene.starts),
            scene=path,
            panel=None,
            seed=None,
            method=method,
            profile=profile,
            speed=speed,
            endpoint=f"tcp/127.0.0.1:{free_port()}",  # never another mission's router
            mission_id=mission_id,
            out=folder,
            params_json=json.dumps(params) if params else None,
            progress=False,
            record=False,  # a measurement: no recording, no belief maps in the agents' reports
            figures=False,
            log_level=log_level,
        )
        return run_mission(opts)


def run_row_safely(spec: RowSpec) -> dict[str, Any]:
    """`run_row`, but a mission that raises gives a row that says so (`error`) instead of ending
    the run: the other rows are kept, and the failed one can be replayed from its seeds."""
    try:
        return run_row(spec)
    except Exception as exc:  # any failure of one mission: recorded in its row
        row = _spec_fields(spec)
        row["profile_source"] = spec.profile
        row |= {f: None for f in ROW_FIELDS[4:] + EXTRA_FIELDS + TIMING_FIELDS}
        row["error"] = f"{type(exc).__name__}: {exc}"[:500]
        return row


def _spec_fields(spec: RowSpec) -> dict[str, Any]:
    """The row's copy of its spec (a panel row has no `design` key, as before designs existed)."""
    exclude = {"runtime"} if spec.design is not None else {"runtime", "design"}
    return {"runtime": spec.runtime, **spec.model_dump(exclude=exclude)}


def parallel_map(
    fn: Callable[[Any], Any], items: Sequence[Any], workers: int, cluster: str | None = None
) -> list[Any]:
    """`fn` over `items` on `workers` spawned processes (1: in this process) or on the Dask
    scheduler at `cluster`, results in input order (`uavsearch.sim.sweep.map_ordered`); worker
    processes log errors only."""
    from uavsearch.sim.sweep import map_ordered

    return map_ordered(fn, items, workers=workers, cluster=cluster, initializer=_quiet_worker)


def run_rows(
    specs: Sequence[RowSpec],
    *,
    workers: int | None = None,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
    cluster: str | None = None,
) -> list[dict[str, Any]]:
    """Run rows, in input order: the async ones on `workers` spawned processes (default every core;
    1: in this process) or on the Dask scheduler at `cluster`; the zenoh ones here, one at a time
    (each is a set of real processes on this machine)."""
    from uavsearch.sim.sweep import map_ordered

    n = len(specs)
    rows: list[dict[str, Any] | None] = [None] * n
    done = 0

    def finished(i: int, row: dict[str, Any]) -> None:
        nonlocal done
        rows[i] = row
        done += 1
        if progress is not None:
            progress(done, n, row)

    sweep = [i for i, s in enumerate(specs) if s.runtime == "async"]
    if sweep:  # (a zenoh-only run asks nothing of a cluster)
        map_ordered(
            run_row_safely,
            [specs[i] for i in sweep],
            workers=workers,
            cluster=cluster,
            initializer=_quiet_worker,
            progress=lambda _d, _n, k, row: finished(sweep[k], row),
        )
    for i, spec in enumerate(specs):
        if rows[i] is None:
            finished(i, run_row_safely(spec))
    return [r for r in rows if r is not None]


def _quiet_worker() -> None:
    """Worker processes log errors only (the shim's expected rejections would flood stderr)."""
    from uavsearch.transport.logs import configure_logging

    configure_logging("error", force=True)


# --------------------------------------------------------------------------- summaries and replay


def mean_of(values: Iterable[Any]) -> float | None:
    """The mean of the values that are numbers (None and NaN skipped); None when there are none."""
    vals = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return sum(vals) / len(vals) if vals else None


def summarize_rows(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One summary per (profile, protocol), in the rows' order."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["profile"], r["protocol"]), []).append(r)
    out = []
    for (prof, proto), rs in groups.items():
        cons = [r["dsf_consistency"] for r in rs if r["dsf_consistency"] is not None]
        out.append(
            {
                "profile": prof,
                "protocol": proto,
                "runs": len(rs),
                "C_first": mean_of([r["C_first"] for r in rs]),
                "C_all": mean_of([r["C_all"] for r in rs]),
                "P_succ": mean_of([1.0 if r["success"] else 0.0 for r in rs]),
                "double_owned_max": max(int(r["double_owned_max"] or 0) for r in rs),
                "runs_double_owned": sum(1 for r in rs if (r["double_owned_max"] or 0) > 0),
                "orphan_cells_end_max": max(int(r["orphan_cells_end"] or 0) for r in rs),
                "orphan_cells_end_mean": mean_of([r["orphan_cells_end"] or 0 for r in rs]),
                "runs_orphaned": sum(1 for r in rs if (r["orphan_cells_end"] or 0) > 0),
                "dsf_consistency_min": min(cons) if cons else None,
                "dsf_consistency_mean": mean_of(cons),
                "dsf_coverage_mean": mean_of([r["dsf_coverage"] for r in rs]),
                "errors": sum(1 for r in rs if r.get("error")),
                "messages": _channel_totals(rs),
                "N_msg": mean_of([r["N_msg"] for r in rs]),
                "payload_bytes": mean_of([r["payload_bytes"] for r in rs]),
                "cpu_s": mean_of([r.get("cpu_s") for r in rs]),
            }
            | termination_summary(rs)
        )
    return out


def termination_summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Local termination over rows: every UAV's lag (stop - oracle T_end) pooled, p50/p99/max; the
    stops before the crossing and the UAVs that never stopped, summed (both must be 0). Nothing
    when no row ran the local rule."""
    terms = [r["termination"] for r in rows if r.get("termination")]
    if not terms:
        return {}
    lags = sorted(
        stop["t"] - t["oracle_t_end_s"]
        for t in terms
        if t["oracle_t_end_s"] is not None
        for stop in t["stops"].values()
    )
    return {
        "termination_lag_p50": _rank(lags, 0.5),
        "termination_lag_p99": _rank(lags, 0.99),
        "termination_lag_max": _rank(lags, 1.0),
        "early_stops": sum(int(t["early_stops"]) for t in terms),
        "never_stopped": sum(len(t["never_stopped"]) for t in terms),
    }


def _channel_totals(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, int]]:
    """Per-channel message counters summed over rows (sent, delivered, dropped, duplicated, rejected)."""
    total: dict[str, dict[str, int]] = {}
    for r in rows:
        for ch, c in (r.get("messages") or {}).items():
            t = total.setdefault(
                ch, dict.fromkeys(("sent", "delivered", "dropped", "duplicated", "rejected"), 0)
            )
            for f in t:
                t[f] += int(c.get(f, 0) or 0)
    return dict(sorted(total.items()))


def _rank(values: Sequence[float], q: float) -> float | None:
    """The q-quantile of sorted `values` by rank (None when empty)."""
    return round(values[min(len(values) - 1, int(q * len(values)))], 3) if values else None


def rule_cost(oracle: Sequence[dict[str, Any]], local: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The cost of the team's own rule: per (profile, protocol), the rows flown under both rules on
    the same scene and fault streams, paired; C_first, C_all and success (P_succ), local - oracle,
    with the paired t-test's 95% CI (`uavsearch.sim.metrics.paired_test`)."""
    from uavsearch.sim.metrics import paired_test

    def key(r: dict[str, Any]) -> tuple[Any, ...]:
        return (r["profile"], r["protocol"], r["scene_seed"], r["run_seed"])

    base = {key(r): r for r in oracle if not r.get("error")}
    pairs: dict[tuple[str, str], list[tuple[dict[str, Any], dict[str, Any]]]] = {}
    for r in local:
        if not r.get("error") and key(r) in base:
            pairs.setdefault((r["profile"], r["protocol"]), []).append((base[key(r)], r))
    out = []
    for (profile, protocol), ps in pairs.items():
        row: dict[str, Any] = {"profile": profile, "protocol": protocol, "pairs": len(ps)}
        for f in ("C_first", "C_all", "success"):
            o = [float(a[f]) for a, _ in ps]
            lo = [float(b[f]) for _, b in ps]
            row[f] = {"oracle": round(sum(o) / len(o), 4), "local": round(sum(lo) / len(lo), 4)}
            row[f] |= {k: v for k, v in paired_test(lo, o).items()}
        out.append(row)
    return out


def rule_cost_table(cost: Sequence[dict[str, Any]]) -> str:
    """`rule_cost` as a table: each metric's means under both rules and local - oracle [95% CI]."""
    from uavsearch.cli.output import format_table

    def cell(m: dict[str, Any]) -> str:
        lo, hi = m["ci95"]
        return f"{m['oracle']:.3f} {m['local']:.3f} {m['diff']:+.3f} [{lo:+.3f}, {hi:+.3f}]"

    header = ("profile", "protocol", "pairs", "C_first oracle local diff [CI]", "C_all ...", "P_succ ...")
    rows = [
        (c["profile"], c["protocol"], c["pairs"], *(cell(c[f]) for f in ("C_first", "C_all", "success")))
        for c in cost
    ]
    return "\nthe local rule against the oracle (same scenes and fault streams)\n" + format_table(
        header, rows, align="<<>" + "<" * 3
    )


def termination_table(summary: Sequence[dict[str, Any]]) -> str:
    """Local termination per (profile, protocol): lag p50 / p99 / max (mission s), early stops and
    UAVs that never stopped; empty when no row ran the local rule."""
    from uavsearch.cli.output import format_table

    rows = [
        (s["profile"], s["protocol"], _f(s["termination_lag_p50"], 2), _f(s["termination_lag_p99"], 2),
         _f(s["termination_lag_max"], 2), s["early_stops"], s["never_stopped"])
        for s in summary
        if "termination_lag_p50" in s
    ]  # fmt: skip
    if not rows:
        return ""
    header = ("profile", "protocol", "lag p50 s", "lag p99 s", "lag max s", "early_stops", "never_stopped")
    return "\ntermination (local rule)\n" + format_table(header, rows, align="<<" + ">" * 5)


def summary_table(summary: Sequence[dict[str, Any]]) -> str:
    from uavsearch.cli.output import format_table

    header = (
        "profile",
        "protocol",
        "runs",
        "C_first",
        "C_all",
        "P_succ",
        "double_owned max",
        "orphans max",
        "orphans mean",
        "runs orphaned",
        "dsf_cons min",
        "dsf_cons mean",
        "N_msg",
        "bytes",
    )
    rows = [
        (
            s["profile"],
            s["protocol"],
            s["runs"],
            _f(s["C_first"]),
            _f(s["C_all"]),
            _f(s["P_succ"], 2),
            s["double_owned_max"],
            s["orphan_cells_end_max"],
            _f(s["orphan_cells_end_mean"], 2),
            s["runs_orphaned"],
            _f(s["dsf_consistency_min"]),
            _f(s["dsf_consistency_mean"]),
            _f(s["N_msg"], 1),
            _f(s["payload_bytes"], 0),
        )
        for s in summary
    ]
    return format_table(header, rows, align="<<" + ">" * (len(header) - 2)) + termination_table(summary)


def _f(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def comparable(row: dict[str, Any]) -> dict[str, Any]:
    """A row without its wall-clock and CPU times: what a replay must reproduce exactly."""
    return {k: v for k, v in row.items() if k not in TIMING_FIELDS}


def replay(row: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """Re-run an async row from what it holds; returns (new row, the fields that differ)."""
    if row.get("runtime") != "async":
        raise ValueError("only rows of --runtime async replay bit for bit (zenoh rows are measurements)")
    spec = RowSpec.model_validate({**row, "profile": row.get("profile_source", row["profile"])})
    new = run_row(spec)
    a, b = json.loads(json.dumps(comparable(row))), json.loads(json.dumps(comparable(new)))
    return new, sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))

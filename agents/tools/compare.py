"""Sync versus async: the same scenes through the lockstep simulator (`run_trial`) and through a
Zenoh mission (`run_mission`), side by side, trial by trial (matched sensor outcomes)."""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path
from typing import Any

from uavsearch.cli.output import format_table
from uavsearch.model.params import SearchParams
from uavsearch.sim.lockstep import run_trial
from uavsearch.sim.scenes import generate_scene

from ..stress import fly_zenoh_mission

FIELDS = ("C_first", "C_all", "success", "rho_rev", "N_msg")


def compare_runtimes(
    panel: str,
    seeds: list[int],
    *,
    method: str = "proposed",
    profile: str = "ideal",
    speed: float = 50.0,
    out: Path | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    params = SearchParams()
    rows = []
    base = out or Path(tempfile.mkdtemp(prefix="uavsearch-compare-"))
    for s in seeds:
        scene = generate_scene(panel, s, params)  # type: ignore[arg-type]
        sim = run_trial(scene, method, params)
        doc, rc = fly_zenoh_mission(
            scene,
            method=method,
            profile=profile,
            speed=speed,
            out=base / f"{panel}{s}-{profile}",
            mission_id=f"cmp{s}",
            log_level="warning",
        )
        row: dict[str, Any] = {"scene_seed": s, "rc": rc}
        for f in FIELDS:
            row[f"sim_{f}"] = getattr(sim, f)
            row[f"zenoh_{f}"] = doc.get(f)
        for f in (
            "double_owned_max",
            "orphan_cells_end",
            "dsf_consistency",
            "dsf_coverage",
            "wall_s",
            "end_reason",
            "protocol_errors",
            "agent_counters",
            "messages",
            "targets_found",
        ):
            row[f] = doc.get(f)
        row["sim_dsf_coverage"] = getattr(sim, "dsf_coverage", None)
        rows.append(row)
        if progress:
            print(format_rows([row], header=not rows[:-1]), file=sys.stderr, flush=True)
    return rows


#: The columns of `format_rows`: (header, second header line, width).
_COLUMNS = (
    ("seed", "", 4),
    ("C_first", "sim / zenoh", 15),
    ("C_all", "sim / zenoh", 15),
    ("success", "sim/zen", 9),
    ("rho_rev", "zenoh", 7),
    ("N_msg", "sim/zen", 9),
    ("dbl", "", 4),
    ("orph", "", 5),
    ("dsf_c", "", 6),
    ("dsf_cov", "sim / zenoh", 13),
    ("wall", "", 6),
)


def format_rows(rows: list[dict[str, Any]], header: bool = True) -> str:
    """One line per scene, the lockstep simulator's value beside the Zenoh mission's."""
    table = format_table(
        [h for h, _, _ in _COLUMNS],
        [[sub for _, sub, _ in _COLUMNS], *(_row_cells(r) for r in rows)],
        widths=[w for _, _, w in _COLUMNS],
        align=">" * len(_COLUMNS),
    )
    lines = [line.rstrip() for line in table.split("\n")]
    return "\n".join(lines if header else lines[2:])


def _row_cells(r: dict[str, Any]) -> list[str]:
    def pair(sim: Any, zenoh: Any, w: int, sep: str) -> str:
        return f"{_cell(sim, w)}{sep}{_cell(zenoh, w)}"

    return [
        str(r["scene_seed"]),
        pair(r["sim_C_first"], r["zenoh_C_first"], 7, " /"),
        pair(r["sim_C_all"], r["zenoh_C_all"], 7, " /"),
        pair(r["sim_success"], r["zenoh_success"], 4, "/"),
        _cell(r["zenoh_rho_rev"]),
        pair(r["sim_N_msg"], r["zenoh_N_msg"], 4, "/"),
        _cell(r["double_owned_max"], 4),
        _cell(r["orphan_cells_end"], 5),
        _cell(r["dsf_consistency"], 6),
        pair(r.get("sim_dsf_coverage"), r["dsf_coverage"], 6, "/"),
        _cell(r["wall_s"], 6),
    ]


def _cell(v: Any, w: int = 7) -> str:
    """One value right-aligned in `w` characters: yes/no, floats with 3 decimals, `-` for None."""
    if isinstance(v, bool):
        return f"{'yes' if v else 'no':>{w}}"
    if isinstance(v, float):
        return f"{v:>{w}.3f}" if not math.isnan(v) else f"{'nan':>{w}}"
    return f"{'-' if v is None else v!s:>{w}}"


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in rows if r["zenoh_C_all"] is not None]
    if not ok:
        return {}
    d_first = [abs(r["zenoh_C_first"] - r["sim_C_first"]) for r in ok]
    d_all = [abs(r["zenoh_C_all"] - r["sim_C_all"]) for r in ok]
    return {
        "scenes": len(ok),
        "mean_abs_dC_first": sum(d_first) / len(ok),
        "max_abs_dC_first": max(d_first),
        "mean_abs_dC_all": sum(d_all) / len(ok),
        "max_abs_dC_all": max(d_all),
        "mean_C_first": {
            "sim": _mean(r["sim_C_first"] for r in ok),
            "zenoh": _mean(r["zenoh_C_first"] for r in ok),
        },
        "mean_C_all": {
            "sim": _mean(r["sim_C_all"] for r in ok),
            "zenoh": _mean(r["zenoh_C_all"] for r in ok),
        },
        "success": {
            "sim": sum(bool(r["sim_success"]) for r in ok),
            "zenoh": sum(bool(r["zenoh_success"]) for r in ok),
        },
        "double_owned_max": max(int(r["double_owned_max"] or 0) for r in ok),
        "orphan_cells_end_max": max(int(r["orphan_cells_end"] or 0) for r in ok),
        "mean_dsf_consistency": _mean(r["dsf_consistency"] for r in ok if r["dsf_consistency"] is not None),
        "mean_dsf_coverage": {
            "sim": _mean(r["sim_dsf_coverage"] for r in ok if r.get("sim_dsf_coverage") is not None),
            "zenoh": _mean(r["dsf_coverage"] for r in ok if r["dsf_coverage"] is not None),
        },
        "orphan_cells_end_mean": _mean(int(r["orphan_cells_end"] or 0) for r in ok),
        "protocol_errors": sum(sum((r.get("protocol_errors") or {}).values()) for r in ok),
        "grant_timeouts": sum(int((r.get("agent_counters") or {}).get("grant_timeouts", 0)) for r in ok),
    }


def _mean(xs: Any) -> float:
    v = list(xs)
    return sum(v) / len(v) if v else math.nan

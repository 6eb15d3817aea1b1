"""A campaign: many seeds of `uavsearch swarm` for one or both protocols, on every core or a Dask
cluster, summarised per invariant and per fault kind, with the failing seeds and the plots of
convergence time against loss rate and against partition length."""

from __future__ import annotations

import json
import math
import statistics
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from uavsearch.cli.output import write_json

from .checks import INVARIANTS, LIVENESS, SAFETY
from .run import fly_seed

ROW_KEEP = ("seed", "protocol", "scene", "uavs", "kinds", "faults", "max_down", "heal_s", "bound_s",
            "loss_max", "partition_s", "broken", "counts", "converged_s", "reconverged_max_s", "cpu_s",
            "digest")  # fmt: skip


def plan(
    seeds: int, start: int, protocols: Sequence[str], termination: str = "oracle"
) -> list[tuple[int, str, str]]:
    """The (seed, protocol, termination) items of a campaign, protocol-major (a protocol's seeds in
    order)."""
    if seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {seeds}")
    return [(s, p, termination) for p in protocols for s in range(start, start + seeds)]


def fly_item(item: tuple[int, str, str]) -> dict[str, Any]:
    """One (seed, protocol, termination) item (a module-level function of plain data, for the
    worker pools)."""
    seed, protocol, termination = item
    return fly_seed(seed, protocol, termination)


def run_campaign(
    items: list[tuple[int, str, str]],
    *,
    workers: int | None,
    cluster: str | None,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Fly every item; the rows in item order (the same wherever they ran)."""
    from uavsearch.sim.sweep import map_ordered

    def seen(done: int, total: int, index: int, row: dict[str, Any]) -> None:
        if progress is not None:
            progress(done, total, row)

    return map_ordered(fly_item, items, workers=workers, cluster=cluster, progress=seen)


def _quantiles(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"n": 0, "p50": None, "p99": None, "max": None, "mean": None}
    v = sorted(values)
    return {
        "n": len(v),
        "p50": _rank(v, 0.5),
        "p99": _rank(v, 0.99),
        "max": v[-1],
        "mean": round(statistics.fmean(v), 3),
    }


def _rank(v: list[float], q: float) -> float:
    """The nearest-rank q-quantile of sorted values."""
    return v[min(len(v) - 1, max(0, math.ceil(q * len(v)) - 1))]


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per protocol: seeds, failures per invariant and per fault kind, the phases' figures."""
    out: dict[str, Any] = {}
    for protocol in sorted({r["protocol"] for r in rows}):
        mine = [r for r in rows if r["protocol"] == protocol]
        out[protocol] = _summary(mine)
    return out


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    broken = [r for r in rows if r["broken"]]
    by_invariant = {k: sum(1 for r in rows if k in r["broken"]) for k in INVARIANTS}
    kinds: Counter[str] = Counter(k for r in rows for k in r["kinds"])
    kinds_broken: Counter[str] = Counter(k for r in broken for k in r["kinds"])
    converged = [float(r["converged_s"]) for r in rows if r["converged_s"] is not None]
    return {
        "seeds": len(rows),
        "broken_seeds": len(broken),
        "safety_broken_seeds": sum(1 for r in rows if set(r["broken"]) & set(SAFETY)),
        "liveness_broken_seeds": sum(1 for r in rows if set(r["broken"]) & set(LIVENESS)),
        "by_invariant": by_invariant,
        "by_kind": {k: {"seeds": n, "broken": kinds_broken.get(k, 0)} for k, n in sorted(kinds.items())},
        "process_fault_seeds": sum(1 for r in rows if r["faults"]),
        "concurrent_fault_seeds": sum(1 for r in rows if r["max_down"] > 1),
        "most_down_at_once": max((r["max_down"] for r in rows), default=0),
        "k_minus_one_down_seeds": sum(1 for r in rows if r["max_down"] >= r["uavs"] - 1 > 0),
        "converged_s": _quantiles(converged),
        "reconverged_max_s": _quantiles(
            [float(r["reconverged_max_s"]) for r in rows if r.get("reconverged_max_s") is not None]
        ),
        "bound_s": max((r["bound_s"] for r in rows), default=None),
        "cpu_s": _quantiles([float(r["cpu_s"]) for r in rows if r["cpu_s"] is not None]),
        "failing_seeds": [r["seed"] for r in broken],
    }


def _md(cells: Sequence[Any]) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def summary_table(summary: dict[str, Any]) -> str:
    """Readable tables: per protocol and invariant, per fault kind, and the phases' figures."""
    protocols = sorted(summary)
    lines = [_md(["invariant", "phase", *(f"{p} seeds broken" for p in protocols)])]
    lines.append(_md(["---"] * (2 + len(protocols))))
    for k in INVARIANTS:
        phase = "safety" if k in SAFETY else "liveness"
        lines.append(_md([k, phase, *(summary[p]["by_invariant"][k] for p in protocols)]))
    lines.append(
        _md(["any", "", *(f"{summary[p]['broken_seeds']} of {summary[p]['seeds']}" for p in protocols)])
    )
    lines += ["", _md(["fault kind", "seeds", *(f"{p} broken" for p in protocols)])]
    lines.append(_md(["---"] * (2 + len(protocols))))
    for kind in sorted({k for p in protocols for k in summary[p]["by_kind"]}):
        counts = [summary[p]["by_kind"].get(kind, {"seeds": 0, "broken": 0}) for p in protocols]
        lines.append(_md([kind, max(c["seeds"] for c in counts), *(c["broken"] for c in counts)]))
    lines += ["", _md(["figure", *protocols]), _md(["---"] * (1 + len(protocols)))]
    figures: list[tuple[str, Callable[[dict[str, Any]], Any]]] = [
        ("seeds with process faults", lambda s: s["process_fault_seeds"]),
        ("seeds with concurrent process faults", lambda s: s["concurrent_fault_seeds"]),
        ("seeds with K-1 UAVs down at once", lambda s: s["k_minus_one_down_seeds"]),
        ("convergence after the heal p50 / p99 / max (s)", lambda s: _qtext(s["converged_s"])),
        (
            "longest re-convergence after a new record p50 / p99 / max (s)",
            lambda s: _qtext(s.get("reconverged_max_s") or {"n": 0}),  # (absent in older summaries)
        ),
        ("liveness bound (s)", lambda s: s["bound_s"]),
        ("CPU per seed mean / max (s)", lambda s: f"{s['cpu_s']['mean']} / {s['cpu_s']['max']}"),
    ]
    for name, get in figures:
        lines.append(_md([name, *(get(summary[p]) for p in protocols)]))
    return "\n".join(lines) + "\n"


def _qtext(q: dict[str, Any]) -> str:
    return "-" if not q["n"] else f"{q['p50']:.2f} / {q['p99']:.2f} / {q['max']:.2f}"


def write_outputs(out: Path, rows: list[dict[str, Any]], doc: dict[str, Any]) -> None:
    """rows-PROTOCOL.jsonl, summary.json, summary.md and the two convergence plots."""
    out.mkdir(parents=True, exist_ok=True)
    for protocol in sorted({r["protocol"] for r in rows}):
        with open(out / f"rows-{protocol}.jsonl", "w", encoding="utf-8") as f:
            for r in rows:
                if r["protocol"] == protocol:
                    f.write(json.dumps({k: r.get(k) for k in ROW_KEEP}) + "\n")
    write_json(doc, out / "summary.json")
    (out / "summary.md").write_text(summary_table(doc["summary"]), encoding="utf-8")
    _plots(out, rows)


def _plots(out: Path, rows: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for key, label, name in (
        ("loss_max", "highest loss rate of the world's rules", "convergence_vs_loss.png"),
        ("partition_s", "seconds partitioned before the heal", "convergence_vs_partition.png"),
    ):
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        for protocol, marker in (("robust", "o"), ("paper", "x")):
            pts = [
                (r[key], r["converged_s"])
                for r in rows
                if r["protocol"] == protocol and r["converged_s"] is not None
            ]
            if pts:
                xs, ys = zip(*pts, strict=True)
                ax.scatter(xs, ys, s=8, marker=marker, alpha=0.5, label=f"{protocol} ({len(pts)} converged)")
        bound = max((r["bound_s"] for r in rows), default=None)
        if bound is not None:
            ax.axhline(bound, color="k", lw=0.8, ls="--", label=f"liveness bound {bound:g} s")
        ax.set_xlabel(label)
        ax.set_ylabel("mission s from the heal to convergence")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.legend(fontsize=8)
        ax.set_title("uavsearch swarm: convergence after the heal")
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)

"""Plots of a stress run (matplotlib, Agg): the invariants per (profile, protocol), C_all against loss."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .stress import mean_of

PROTOCOL_COLOURS = {"paper": "#c0392b", "robust": "#2471a3"}


def plot_invariants(summary: Sequence[dict[str, Any]], path: Path) -> Path:
    """Three panels: runs with a double-owned cell, mean orphaned cells at the end, mean DSF
    consistency; one bar per (profile, protocol)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    profiles = list(dict.fromkeys(s["profile"] for s in summary))
    protocols = list(dict.fromkeys(s["protocol"] for s in summary))
    panels = (
        ("runs_double_owned", "runs with a double-owned cell"),
        ("orphan_cells_end_mean", "orphaned cells at the end (mean)"),
        ("dsf_consistency_mean", "DSF consistency (mean)"),
    )
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    width = 0.8 / max(1, len(protocols))
    for ax, (key, title) in zip(axes, panels, strict=True):
        for j, proto in enumerate(protocols):
            vals = [_value(summary, prof, proto, key) for prof in profiles]
            xs = [i + (j - (len(protocols) - 1) / 2) * width for i in range(len(profiles))]
            ax.bar(xs, vals, width, label=proto, color=PROTOCOL_COLOURS.get(proto))
        ax.set_xticks(range(len(profiles)), profiles, rotation=20)
        ax.set_title(title, fontsize=10)
        ax.set_ylim(bottom=0, top=max(1.0, ax.get_ylim()[1]))  # an all-zero panel still reads as zero
    axes[0].legend()
    fig.suptitle("uavsearch stress: invariants per profile and protocol", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _value(summary: Sequence[dict[str, Any]], prof: str, proto: str, key: str) -> float:
    for s in summary:
        if s["profile"] == prof and s["protocol"] == proto:
            v = s.get(key)
            return float(v) if v is not None else float("nan")  # nothing measured: no bar
    return float("nan")


def plot_loss_sweep(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Mean C_all (lower is better) and mean orphaned cells against the Bernoulli loss rate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for proto in dict.fromkeys(r["protocol"] for r in rows):
        pts: dict[float, list[dict[str, Any]]] = {}
        for r in rows:
            if r["protocol"] == proto and str(r["profile"]).startswith("bernoulli-"):
                pts.setdefault(float(str(r["profile"]).split("-", 1)[1]), []).append(r)
        xs = sorted(pts)
        a1.plot(
            xs, [_mean(pts[x], "C_all") for x in xs], "o-", label=proto, color=PROTOCOL_COLOURS.get(proto)
        )
        a2.plot(xs, [_mean(pts[x], "orphan_cells_end") for x in xs], "o-", color=PROTOCOL_COLOURS.get(proto))
    a1.set(xlabel="Bernoulli loss", ylabel="C_all (mean)", title="coverage at complete discovery")
    a2.set(xlabel="Bernoulli loss", ylabel="orphaned cells (mean)", title="cells without an owner at the end")
    a1.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _mean(rows: Sequence[dict[str, Any]], key: str) -> float:
    m = mean_of(r.get(key) for r in rows)
    return float("nan") if m is None else m

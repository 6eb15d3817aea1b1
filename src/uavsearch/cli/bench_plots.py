"""Figures of `uavsearch bench` (matplotlib, Agg): belief-update cost against grid size, CPU per
simulated mission against a lockstep trial, and mission wall time and memory against team size. Each
plots the figures of one run, baseline beside them."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

BACKEND_STYLE = {
    "numpy_us": ("numpy reference", "#7f8c8d", "o"),
    "numba_us": ("numba kernel", "#c0392b", "s"),
    "numba_window_us": ("numba, kappa window 1e-9", "#2471a3", "^"),
}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt: Any, fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_grid_cost(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Microseconds per event (log scale) against grid side, one line per backend; the ratio
    numpy/numba written at each point, so the figure carries its baseline."""
    plt = _pyplot()
    sides = [int(r["grid"].split("x")[0]) for r in rows]
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for key, (label, colour, marker) in BACKEND_STYLE.items():
        ax.plot(sides, [r[key] for r in rows], marker=marker, color=colour, label=label)
    for side, r in zip(sides, rows, strict=True):
        ax.annotate(
            f"{r['speedup']:.1f}x",
            (side, r["numba_us"]),
            textcoords="offset points",
            xytext=(0, 7),
            ha="center",
            fontsize=8,
            color=BACKEND_STYLE["numba_us"][1],
        )
    ax.set_yscale("log")
    ax.set_xticks(sides, [r["grid"] for r in rows])
    ax.set_xlabel("grid (cells)")
    ax.set_ylabel("microseconds per event (best batch)")
    ax.set_title("Per-event belief update (Algorithm 1); labels: numpy / numba", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(plt, fig, path)


def plot_team_cost(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Two panels against team size: mission wall time, and resident memory (mean per agent and the
    whole team), each with its ratio to the smallest team written beside the point."""
    plt = _pyplot()
    ks = [r["agents"] for r in rows]
    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax_t.plot(ks, [r["wall_s"] for r in rows], marker="o", color="#c0392b", label="mission wall time")
    ax_t.plot(ks, [r["startup_s_max"] for r in rows], marker="s", color="#7f8c8d", label="slowest startup")
    for k, r in zip(ks, rows, strict=True):
        ax_t.annotate(f"{r['wall_ratio']:.2f}x", (k, r["wall_s"]), xytext=(4, 4), textcoords="offset points")
    ax_t.set_xlabel("agents (processes on this host)")
    ax_t.set_ylabel("seconds")
    ax_t.set_title("wall time to T_end (labels: ratio to the smallest team)", fontsize=10)
    ax_m.plot(ks, [r["rss_mb_total"] for r in rows], marker="o", color="#2471a3", label="team total")
    ax_m.plot(ks, [r["rss_mb_mean"] for r in rows], marker="s", color="#7f8c8d", label="mean per agent")
    for k, r in zip(ks, rows, strict=True):
        ax_m.annotate(
            f"{r['rss_total_ratio']:.2f}x", (k, r["rss_mb_total"]), xytext=(4, 4), textcoords="offset points"
        )
    ax_m.set_xlabel("agents (processes on this host)")
    ax_m.set_ylabel("peak RSS (MiB)")
    ax_m.set_title("memory (labels: ratio to the smallest team)", fontsize=10)
    for ax in (ax_t, ax_m):
        ax.set_xticks(ks)
        ax.margins(x=0.12)
        ax.set_ylim(bottom=0)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    return _save(plt, fig, path)


def plot_runtime_cost(section: dict[str, Any], path: Path) -> Path:
    """CPU seconds per lockstep trial and per simulated mission of each asynchronous configuration,
    as bars on the same scenes, each labelled with its ratio to the lockstep trial and the goal drawn
    as a line at `max_ratio` times the lockstep bar."""
    plt = _pyplot()
    names = ["lockstep"] + [f"async\n{r['profile']}/{r['protocol']}" for r in section["rows"]]
    base = section["lockstep_cpu_s_per_trial"]
    values = [base] + [r["cpu_s_per_mission"] for r in section["rows"]]
    labels = ["1.00x"] + [f"{r['ratio_to_lockstep']:.2f}x" for r in section["rows"]]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    bars = ax.bar(names, values, color=["#7f8c8d"] + ["#c0392b"] * len(section["rows"]))
    for bar, label in zip(bars, labels, strict=True):
        ax.annotate(label, (bar.get_x() + bar.get_width() / 2, bar.get_height()), xytext=(0, 3),
                    textcoords="offset points", ha="center", fontsize=8)  # fmt: skip
    goal = section["goal"]
    ax.axhline(goal["max_ratio"] * base, color="#2471a3", linestyle="--", linewidth=1,
               label=f"goal: {goal['max_ratio']:g}x lockstep ({goal['judged_on']})")  # fmt: skip
    ax.set_ylabel("CPU seconds per trial / mission")
    ax.set_title(
        f"Panel A, {section['scenes']} scenes, {section['method']}: same scenes, same run", fontsize=10
    )
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(plt, fig, path)

"""The monitor's figures (matplotlib, Agg): trajectories over the initial and final responsibility
regions (as the paper's Fig. 7) and the inspection-status map (as Fig. 8: black uninspected, blue
inspected by one UAV, red inspected by two or more)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .monitor import Monitor

UAV_COLOURS = ("tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")


def _owner_map(regions: dict[int, np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    """Owner index per cell; -1 nobody, -2 two or more."""
    owner = np.full(shape, -1, dtype=int)
    count = np.zeros(shape, dtype=int)
    for k, r in regions.items():
        owner[r] = k
        count += r
    owner[count >= 2] = -2
    return owner


def _regions_panel(ax, owner: np.ndarray, k: int, title: str) -> None:  # type: ignore[no-untyped-def]
    from matplotlib.colors import ListedColormap

    colours = ["white", "black"] + [UAV_COLOURS[i % len(UAV_COLOURS)] for i in range(k)]
    cmap = ListedColormap(colours)
    # cell (i, j) is centred at (i, j): x = i, y = j
    ax.imshow((owner + 2).T, origin="lower", cmap=cmap, vmin=0, vmax=k + 1, alpha=0.35,
              extent=(-0.5, owner.shape[0] - 0.5, -0.5, owner.shape[1] - 0.5), interpolation="nearest")
    ax.set_title(title, fontsize=10)
    ax.set_xlim(-0.5, owner.shape[0] - 0.5)
    ax.set_ylim(-0.5, owner.shape[1] - 0.5)
    ax.set_aspect("equal")


def draw_figures(mon: Monitor, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shape = mon.grid
    k = mon.k
    targets = list(mon.scene.truth.targets)
    label = f"panel {mon.scene.panel} seed {mon.scene.seed}, {mon.cfg.method}, profile {mon.cfg.profile}"
    paths_out: list[Path] = []

    fig, axes = plt.subplots(1, 2, figsize=(11, 5.4))
    initial = {i: mon.initial_owner == i for i in range(k)}
    _regions_panel(axes[0], _owner_map(initial, shape), k, "initial regions (Voronoi) and starts")
    _regions_panel(axes[1], _owner_map(mon.regions, shape), k, "final regions and trajectories")
    for i in range(k):
        c = UAV_COLOURS[i % len(UAV_COLOURS)]
        p = np.asarray(mon.paths[i])
        axes[0].plot(p[0, 0], p[0, 1], "o", color=c, ms=8, mec="black", label=f"UAV {i}")
        axes[1].plot(p[:, 0], p[:, 1], "-", color=c, lw=1.4)
        axes[1].plot(p[0, 0], p[0, 1], "o", color=c, ms=7, mec="black")
        axes[1].plot(p[-1, 0], p[-1, 1], "s", color=c, ms=6, mec="black")
    for ax in axes:
        tx = [t[0] for t in targets]
        ty = [t[1] for t in targets]
        ax.plot(tx, ty, "*", color="red", ms=13, mec="black", label="target")
        ax.set_xlabel("x (cells)")
        ax.set_ylabel("y (cells)")
    axes[0].legend(loc="upper right", fontsize=7)
    fig.suptitle(f"Trajectories and responsibility regions — {label}", fontsize=11)
    fig.tight_layout()
    p1 = out / "trajectories_regions.png"
    fig.savefig(p1, dpi=110)
    plt.close(fig)
    paths_out.append(p1)

    from matplotlib.colors import ListedColormap

    status = np.zeros(shape, dtype=int)
    for cell, who in mon.ev.inspectors.items():
        status[cell] = 1 if len(who) == 1 else 2
    fig, ax = plt.subplots(figsize=(5.6, 5.4))
    ax.imshow(status.T, origin="lower", cmap=ListedColormap(["black", "tab:blue", "red"]), vmin=0, vmax=2,
              extent=(-0.5, shape[0] - 0.5, -0.5, shape[1] - 0.5), interpolation="nearest")
    ax.plot([t[0] for t in targets], [t[1] for t in targets], "*", color="yellow", ms=12, mec="black")
    n1, n2 = int((status == 1).sum()), int((status == 2).sum())
    ax.set_title(f"inspection status at T_end: {n1} once (blue), {n2} by >=2 UAVs (red)\n{label}", fontsize=9)
    ax.set_xlabel("x (cells)")
    ax.set_ylabel("y (cells)")
    fig.tight_layout()
    p2 = out / "inspection_status.png"
    fig.savefig(p2, dpi=110)
    plt.close(fig)
    paths_out.append(p2)
    return paths_out

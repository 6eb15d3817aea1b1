"""Mission figures (matplotlib, Agg): trajectories over the initial and final responsibility
regions (as the paper's Fig. 7) and the inspection-status map (as Fig. 8: black uninspected, blue
inspected by one UAV, red inspected by two or more). Drawn from a `FigureData`, which the monitor
(Zenoh missions) and the lockstep simulator's `Trace` both provide."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

    from uavsearch.sim.lockstep import Trace
    from uavsearch.sim.metrics import Evaluator
    from uavsearch.sim.scenes import Scene

    from ..monitor.ledger import Ledger

UAV_COLOURS = (
    "tab:orange",
    "tab:green",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
)


def _owner_map(regions: dict[int, np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    """Owner index per cell; -1 nobody, -2 two or more."""
    owner = np.full(shape, -1, dtype=int)
    count = np.zeros(shape, dtype=int)
    for k, r in regions.items():
        owner[r] = k
        count += r
    owner[count >= 2] = -2
    return owner


def _regions_panel(ax: Axes, owner: np.ndarray, k: int, title: str) -> None:
    from matplotlib.colors import ListedColormap

    colours = ["white", "black"] + [UAV_COLOURS[i % len(UAV_COLOURS)] for i in range(k)]
    cmap = ListedColormap(colours)
    # cell (i, j) is centred at (i, j): x = i, y = j
    ax.imshow(
        (owner + 2).T,
        origin="lower",
        cmap=cmap,
        vmin=0,
        vmax=k + 1,
        alpha=0.35,
        extent=(-0.5, owner.shape[0] - 0.5, -0.5, owner.shape[1] - 0.5),
        interpolation="nearest",
    )
    ax.set_title(title, fontsize=10)
    ax.set_xlim(-0.5, owner.shape[0] - 0.5)
    ax.set_ylim(-0.5, owner.shape[1] - 0.5)
    ax.set_aspect("equal")


@dataclass(frozen=True)
class FigureData:
    """What the two figures show: evaluation-layer facts (targets are drawn, never planned with)."""

    grid: tuple[int, int]
    targets: Sequence[tuple[int, int]]
    initial_owner: np.ndarray
    regions: Mapping[int, np.ndarray]  # final region of each UAV
    paths: Mapping[int, Sequence[tuple[float, float]]]
    inspectors: Mapping[tuple[int, int], set[int]]
    label: str

    @classmethod
    def from_ledger(cls, ledger: Ledger, ev: Evaluator, method: str, profile: str) -> FigureData:
        """From the monitor's ledger of a Zenoh mission (the final regions, the paths flown) and the
        evaluator of its measurements (who inspected which cell)."""
        sc = ledger.setup.scene
        return cls(
            grid=ledger.grid,
            targets=list(sc.truth.targets),
            initial_owner=ledger.setup.initial_owner,
            regions=ledger.regions,
            paths=ledger.paths,
            inspectors=ev.inspectors,
            label=f"panel {sc.panel} seed {sc.seed}, {method}, profile {profile}",
        )

    @classmethod
    def from_trace(cls, scene: Scene, trace: Trace, method: str) -> FigureData:
        final = trace.final_owner if trace.final_owner is not None else trace.initial_owner
        return cls(
            grid=scene.grid_size,
            targets=list(scene.truth.targets),
            initial_owner=trace.initial_owner,
            regions={i: final == i for i in range(len(trace.paths))},
            paths=dict(enumerate(trace.paths)),
            inspectors=trace.inspectors,
            label=f"panel {scene.panel} seed {scene.seed}, {method}, lockstep simulator",
        )


def draw_figures(data: FigureData, out: Path, prefix: str = "") -> list[Path]:
    """Fig. 7 (trajectories over the regions) and Fig. 8 (inspection status) as PNG files in `out`."""
    import matplotlib

    matplotlib.use("Agg")
    return [
        _trajectories_figure(data, out / f"{prefix}trajectories_regions.png"),
        _inspection_figure(data, out / f"{prefix}inspection_status.png"),
    ]


def _trajectories_figure(data: FigureData, dest: Path) -> Path:
    import matplotlib.pyplot as plt

    shape = data.grid
    k = len(data.paths)
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.4))
    initial = {i: data.initial_owner == i for i in range(k)}
    _regions_panel(axes[0], _owner_map(initial, shape), k, "initial regions (Voronoi) and starts")
    _regions_panel(axes[1], _owner_map(dict(data.regions), shape), k, "final regions and trajectories")
    for i in range(k):
        c = UAV_COLOURS[i % len(UAV_COLOURS)]
        p = np.asarray(data.paths[i])
        axes[0].plot(p[0, 0], p[0, 1], "o", color=c, ms=8, mec="black", label=f"UAV {i}")
        axes[1].plot(p[:, 0], p[:, 1], "-", color=c, lw=1.4)
        axes[1].plot(p[0, 0], p[0, 1], "o", color=c, ms=7, mec="black")
        axes[1].plot(p[-1, 0], p[-1, 1], "s", color=c, ms=6, mec="black")
    for ax in axes:
        tx = [t[0] for t in data.targets]
        ty = [t[1] for t in data.targets]
        ax.plot(tx, ty, "*", color="red", ms=13, mec="black", label="target")
        ax.set_xlabel("x (cells)")
        ax.set_ylabel("y (cells)")
    axes[0].legend(loc="upper right", fontsize=7)
    fig.suptitle(f"Trajectories and responsibility regions — {data.label}", fontsize=11)
    fig.tight_layout()
    fig.savefig(dest, dpi=110)
    plt.close(fig)
    return dest


def _inspection_figure(data: FigureData, dest: Path) -> Path:
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    shape = data.grid
    targets = list(data.targets)
    status = np.zeros(shape, dtype=int)
    for cell, who in data.inspectors.items():
        status[cell] = 1 if len(who) == 1 else 2
    fig, ax = plt.subplots(figsize=(5.6, 5.4))
    ax.imshow(
        status.T,
        origin="lower",
        cmap=ListedColormap(["black", "tab:blue", "red"]),
        vmin=0,
        vmax=2,
        extent=(-0.5, shape[0] - 0.5, -0.5, shape[1] - 0.5),
        interpolation="nearest",
    )
    ax.plot([t[0] for t in targets], [t[1] for t in targets], "*", color="yellow", ms=12, mec="black")
    n1, n2 = int((status == 1).sum()), int((status == 2).sum())
    title = f"inspection status at T_end: {n1} once (blue), {n2} by >=2 UAVs (red)\n{data.label}"
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x (cells)")
    ax.set_ylabel("y (cells)")
    fig.tight_layout()
    fig.savefig(dest, dpi=110)
    plt.close(fig)
    return dest

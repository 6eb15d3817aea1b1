"""Positive-event support maps as PNG (matplotlib, Agg): the paper's Figs. 9 and 10 (section 7.4), for
a lockstep trial or a Zenoh mission. The maps are `uavsearch.sim.support`'s (its docstring has every
choice the paper leaves open: sigma_corr, the kernel, the events, the normalisation); every figure
says in its title which sigma_corr and normaliser it used.

Sources, by folder (`load_source`):
- a Zenoh mission's `--out` folder: `scene.json` and `telemetry.jsonl` (the positive `sense` events
  and each UAV's `final` report of the records it holds), `metrics.json` for the label;
- a lockstep trial folder (written by `save_trial`): `scene.json` and `positives.json` (the method,
  the trial's metrics and, per UAV, the positive records it held at the end, from the `Trace`).
"""

from __future__ import annotations

import json
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uavsearch.model.params import SearchParams
from uavsearch.sim.scenes import Scene
from uavsearch.sim.support import (
    NORMALISATION,
    SIGMA_CORR,
    Event,
    SupportMaps,
    held_from_telemetry,
    held_from_trace,
    normalise,
    support_maps,
)

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

    from uavsearch.sim.lockstep import Trace

POSITIVES = "positives.json"
POSITIVES_FORMAT = 1


@dataclass(frozen=True)
class SupportSource:
    """What a support figure needs: the scene (its visible prior; targets only drawn) and the
    positive events each UAV held."""

    scene: Scene
    held: Mapping[int, Sequence[Event]]
    method: str
    label: str

    def prior(self) -> np.ndarray:
        """The visible initial prior p0 (the hotspot prior every UAV starts from)."""
        return self.scene.prior(SearchParams(**self.scene.params_defaults()))  # type: ignore[arg-type]

    def maps(self, sigma_corr: float = SIGMA_CORR) -> SupportMaps:
        return support_maps(self.held, self.prior(), sigma_corr)


def save_trial(folder: Path, scene: Scene, trace: Trace, method: str, metrics: Any) -> Path:
    """A lockstep trial as a folder `load_source` reads: scene.json and positives.json."""
    folder.mkdir(parents=True, exist_ok=True)
    scene.save(folder / "scene.json")
    doc = {
        "format": POSITIVES_FORMAT,
        "runtime": "lockstep",
        "method": method,
        "metrics": metrics.model_dump(mode="json") if hasattr(metrics, "model_dump") else metrics,
        "held": {str(k): [list(e) for e in v] for k, v in trace.held_positives.items()},
    }
    (folder / POSITIVES).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    return folder


def load_source(folder: Path) -> SupportSource:
    """A Zenoh mission's out folder or a lockstep trial folder; a ValueError naming what is missing."""
    if not folder.is_dir():
        raise ValueError(f"{folder}: not a folder (give a mission's --out folder or a trial folder)")
    scene_path = folder / "scene.json"
    if not scene_path.is_file():
        raise ValueError(f"{folder}: no scene.json (give a mission's --out folder or a trial folder)")
    try:
        scene = Scene.load(scene_path)
    except ValueError as exc:
        raise ValueError(f"{scene_path}: not a scene ({str(exc).splitlines()[0]})") from None
    where = (
        f"panel {scene.panel} seed {scene.seed}" if scene.design is None else (scene.design.name or "custom")
    )
    if (folder / POSITIVES).is_file():
        doc = json.loads((folder / POSITIVES).read_text(encoding="utf-8"))
        method = str(doc.get("method", "?"))
        return SupportSource(scene, held_from_trace(doc["held"]), method, f"{where}, {method}, lockstep")
    tele = folder / "telemetry.jsonl"
    if tele.is_file():
        events = [json.loads(line) for line in tele.read_text(encoding="utf-8").splitlines() if line.strip()]
        metrics = folder / "metrics.json"
        meta = json.loads(metrics.read_text(encoding="utf-8")) if metrics.is_file() else {}
        method = str(meta.get("method") or _ready_method(events) or "?")
        label = f"{where}, {method}, Zenoh mission, profile {meta.get('profile', '?')}"
        return SupportSource(scene, held_from_telemetry(events, len(scene.starts)), method, label)
    raise ValueError(f"{folder}: neither telemetry.jsonl (a mission) nor {POSITIVES} (a trial)")


def _ready_method(events: Sequence[Mapping[str, Any]]) -> str | None:
    for ev in events:
        if ev.get("event") == "ready":
            return (ev.get("data") or {}).get("method")
    return None


# ------------------------------------------------------------------------------------------ drawing


def _caption(scale: float, sigma_corr: float) -> str:
    return (
        f"σ_corr = {sigma_corr:g} cells (chosen: Table 3's σ; the paper gives none); support = visible "
        f"prior × Σ Gaussian kernels of the positive events held; common normalisation: {NORMALISATION} "
        f"(= {scale:.3g})"
    )


def _panel(ax: Axes, values: np.ndarray, title: str, targets: Sequence[tuple[int, int]]) -> Any:
    """One map on the common 0-1 scale (viridis: dark violet low, yellow high), targets as white stars."""
    m, n = values.shape
    im = ax.imshow(
        values.T, origin="lower", cmap="viridis", vmin=0.0, vmax=1.0,
        extent=(-0.5, m - 0.5, -0.5, n - 0.5), interpolation="nearest",
    )  # fmt: skip
    ax.plot([t[0] for t in targets], [t[1] for t in targets], "*", color="white", mec="black", mew=1.0, ms=12)
    ax.set_title(title, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    return im


def _truth(scene: Scene) -> np.ndarray:
    truth = np.zeros(scene.grid_size)
    for t in scene.truth.targets:
        truth[t] = 1.0
    return truth


def _figure(panels: Sequence[tuple[str, np.ndarray]], scene: Scene, title: str, dest: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = len(panels) if len(panels) <= 4 else 3
    rows = -(-len(panels) // cols)
    lines = [textwrap.fill(line, width=int(24 * cols + 20)) for line in title.splitlines()]
    height = 3.3 * rows + 0.2 * sum(line.count("\n") + 1 for line in lines) + 0.3
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.3 * cols + 1.0, height), squeeze=False, layout="constrained"
    )
    targets = list(scene.truth.targets)
    im = None
    for ax, (name, values) in zip(axes.flat, panels, strict=False):
        im = _panel(ax, values, name, targets)
    for ax in list(axes.flat)[len(panels) :]:
        ax.axis("off")
    if im is not None:
        fig.colorbar(im, ax=list(axes.flat), shrink=0.8, label="normalised value (common scale)")
    fig.suptitle("\n".join(lines), fontsize=8)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(dest, dpi=110)
    plt.close(fig)
    return dest


def draw_support(
    source: SupportSource,
    dest: Path,
    sigma_corr: float = SIGMA_CORR,
    name: str = "Prior-weighted positive-event support",
) -> Path:
    """Every UAV's support, the team average and the ground truth (as the paper's Fig. 10)."""
    maps = source.maps(sigma_corr)
    shown = {f"UAV {k} ({maps.events[k]} events)": v for k, v in maps.per_uav.items()}
    shown["team average"] = maps.team
    scaled, scale = normalise(shown)
    panels = [*scaled.items(), ("ground truth", _truth(source.scene))]
    title = f"{name} — {source.label}\n{_caption(scale, sigma_corr)}"
    return _figure(panels, source.scene, title, dest)


def draw_fig9(
    proposed: SupportSource, other: SupportSource, dest: Path, sigma_corr: float = SIGMA_CORR
) -> Path:
    """The paper's Fig. 9: initial prior, the team-average support of Proposed and of the other
    method (No-DSF), and the ground truth, on one scene; the two support panels share the scale."""
    if proposed.scene != other.scene:
        raise ValueError("Fig. 9 compares two methods on one scene; the sources' scenes differ")
    prior = proposed.prior()
    scaled, scale = normalise(
        {
            f"team-average support, {proposed.method}": proposed.maps(sigma_corr).team,
            f"team-average support, {other.method}": other.maps(sigma_corr).team,
        }
    )
    panels = [("initial prior p0 / max p0", prior / prior.max()), *scaled.items()]
    panels.append(("ground truth", _truth(proposed.scene)))
    sc = proposed.scene
    where = f"panel {sc.panel} seed {sc.seed}" if sc.design is None else (sc.design.name or "custom")
    title = f"Fig. 9 — {where}, lockstep\n{_caption(scale, sigma_corr)}"
    return _figure(panels, sc, title, dest)

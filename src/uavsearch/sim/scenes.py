"""Scenes of the paper's section 7.1 (panels A and B), saved and loaded as JSON, and the
counter-based matched sensor outcomes every method and runtime shares. Scenes of any team size,
map and layout (and the paper's Table 8 cases) come from `design_scene` (`uavsearch.sim.designs`)
in the same format, `panel` "custom" with their `design`."""

from __future__ import annotations

import hashlib
import itertools
import math
import struct
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from uavsearch.model.belief import cell_centres, detection_probability, voronoi_owner
from uavsearch.model.mission import MissionSpec
from uavsearch.model.params import SearchParams
from uavsearch.sim.designs import (
    SceneDesign,
    cluster_centres,
    connected,
    design_rng,
    dispersed_targets,
    start_positions,
)

Panel = Literal["A", "B"]
_PANEL_CODE = {"A": 0xA, "B": 0xB}
SCENE_FORMAT = 1


class SceneTruth(BaseModel):
    """Ground truth: read only by the sensor model and the evaluation layer, never by a brain."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    targets: tuple[tuple[int, int], ...]
    source_hotspot: int = Field(ge=0, description="index of the hidden target-generating hotspot")


class Scene(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    format: int = SCENE_FORMAT
    panel: Literal["A", "B", "custom"]
    seed: int
    grid_size: tuple[int, int]
    hotspots: tuple[tuple[int, int], ...]
    starts: tuple[tuple[int, int], ...]
    headings: tuple[float, ...]
    outcome_key: int = Field(ge=0, description="key of the matched-outcome generator")
    truth: SceneTruth
    design: SceneDesign | None = None  # a generated scene's design (None: a panel scene)

    def params_defaults(self) -> dict[str, object]:
        """SearchParams values the scene needs (its grid and team; a design's own, e.g. d_com 45)."""
        values: dict[str, object] = {"grid_size": tuple(self.grid_size), "n_uavs": len(self.starts)}
        if self.design is not None:
            values["n_targets"] = self.design.targets
            values.update(self.design.params)
        return values

    def prior(self, params: SearchParams) -> np.ndarray:
        """p = p_min + (p_peak - p_min) g, g the unit-max sum of the hotspot Gaussians (width sigma_h)."""
        x, y = cell_centres(self.grid_size)
        g = np.zeros(self.grid_size)
        for hx, hy in self.hotspots:
            g += np.exp(-((x - hx) ** 2 + (y - hy) ** 2) / (2 * params.sigma_h**2))
        g /= g.max()
        return params.p_min + (params.p_peak - params.p_min) * g

    def mission_spec(self, params: SearchParams) -> MissionSpec:
        if tuple(params.grid_size) != tuple(self.grid_size):
            raise ValueError(f"scene grid {self.grid_size} != params.grid_size {params.grid_size}")
        if params.n_uavs != len(self.starts):
            raise ValueError(f"scene has {len(self.starts)} UAVs, params.n_uavs is {params.n_uavs}")
        return MissionSpec(
            params=params,
            prior=self.prior(params),
            starts=tuple((float(a), float(b)) for a, b in self.starts),
            headings=self.headings,
            seed=self.seed,
        )

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.model_dump_json(indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> Scene:
        try:
            return cls.model_validate_json(Path(path).read_text())
        except FileNotFoundError:
            raise ValueError(f"scene file {path} does not exist") from None


# --- generation -------------------------------------------------------------------------------------


def _rng(panel: Panel, seed: int) -> np.random.Generator:
    return np.random.default_rng(
        np.random.SeedSequence([int(seed) & 0xFFFFFFFF, seed >> 32, _PANEL_CODE[panel]])
    )


def _hotspots(
    rng: np.random.Generator, m: int, n: int, count: int = 3, spacing: float = 12.0
) -> list[tuple[int, int]]:
    lo = 7
    for _ in range(10_000):
        pts = [(int(rng.integers(lo, m - 5)), int(rng.integers(lo, n - 5))) for _ in range(count)]
        if all(math.dist(a, b) >= spacing for a, b in itertools.combinations(pts, 2)):
            return pts
    raise RuntimeError("could not place hotspots; grid too small")


def _targets(
    rng: np.random.Generator, centre: tuple[int, int], count: int, grid: tuple[int, int]
) -> list[tuple[int, int]]:
    cells, weights = [], []
    for i in range(centre[0] - 3, centre[0] + 4):
        for j in range(centre[1] - 3, centre[1] + 4):
            d2 = (i - centre[0]) ** 2 + (j - centre[1]) ** 2
            if d2 <= 9 and 0 <= i < grid[0] and 0 <= j < grid[1]:
                cells.append((i, j))
                weights.append(math.exp(-d2 / (2 * 1.5**2)))
    w = np.asarray(weights) / sum(weights)
    idx = rng.choice(len(cells), size=count, replace=False, p=w)
    return [cells[int(k)] for k in sorted(idx)]


def _graph_connected(pts: list[tuple[int, int]], d_com: float) -> tuple[bool, bool]:
    k = len(pts)
    adj = [[j for j in range(k) if j != i and math.dist(pts[i], pts[j]) <= d_com] for i in range(k)]
    seen, stack = {0}, [0]
    while stack:
        for j in adj[stack.pop()]:
            if j not in seen:
                seen.add(j)
                stack.append(j)
    complete = all(len(a) == k - 1 for a in adj)
    return len(seen) == k, complete


def _starts(
    rng: np.random.Generator, m: int, n: int, k: int, d_com: float
) -> tuple[list[tuple[int, int]], list[float]]:
    """One integer start in each of four side-5 boxes around the corners of a central square (side 13),
    relabelled at random, resampled until the d_com graph is connected but not complete."""
    if k != 4:
        raise ValueError(f"panel scenes place 4 UAVs (paper section 7.1), got n_uavs={k}")
    cx, cy = (m - 1) / 2, (n - 1) / 2
    boxes = [
        (round(cx - 6.5), round(cy - 6.5)),
        (round(cx + 6.5), round(cy - 6.5)),
        (round(cx - 6.5), round(cy + 6.5)),
        (round(cx + 6.5), round(cy + 6.5)),
    ]
    for _ in range(10_000):
        pts = [(bx + int(rng.integers(-2, 3)), by + int(rng.integers(-2, 3))) for bx, by in boxes]
        pts = [pts[int(i)] for i in rng.permutation(4)]
        connected, complete = _graph_connected(pts, d_com)
        if connected and not complete:
            heads = [math.atan2(cy - y, cx - x) % (2 * math.pi) for x, y in pts]
            return pts, heads
    raise RuntimeError("could not place UAV starts with a connected, non-complete graph")


def generate_scene(panel: Panel, seed: int, params: SearchParams | None = None) -> Scene:
    """Scene number `seed` of panel A (targets span >= 2 initial Voronoi regions) or B (unfiltered)."""
    if panel not in _PANEL_CODE:
        raise ValueError(f"panel must be 'A' or 'B', got {panel!r}")
    params = params or SearchParams()
    m, n = params.grid_size
    rng = _rng(panel, seed)
    for _ in range(100_000):
        hotspots = _hotspots(rng, m, n)
        source = int(rng.integers(len(hotspots)))
        targets = _targets(rng, hotspots[source], params.n_targets, (m, n))
        starts, headings = _starts(rng, m, n, params.n_uavs, params.d_com)
        if panel == "A":
            owner = voronoi_owner(starts, (m, n))
            if len({int(owner[t]) for t in targets}) < 2:
                continue
        key = int.from_bytes(hashlib.blake2b(f"{panel}:{seed}".encode(), digest_size=8).digest(), "little")
        return Scene(
            panel=panel,
            seed=seed,
            grid_size=(m, n),
            hotspots=tuple(hotspots),
            starts=tuple(starts),
            headings=tuple(headings),
            outcome_key=key,
            truth=SceneTruth(targets=tuple(targets), source_hotspot=source),
        )
    raise RuntimeError(f"no panel {panel} scene found for seed {seed}")


def design_scene(design: SceneDesign, seed: int, params: SearchParams | None = None) -> Scene:
    """Scene number `seed` of `design` (`uavsearch.sim.designs` has the placement rules); a design
    that cannot be placed, or whose starts are not connected at d_com, is refused with a ValueError."""
    m, n = design.grid
    p = params or SearchParams(
        grid_size=design.grid, n_uavs=design.agents, n_targets=design.targets, **design.params
    )
    rng, key = design_rng(design, seed)
    if design.layout == "dispersed":
        hotspots, targets = _hotspots(rng, m, n), dispersed_targets(rng, design)
    else:
        hotspots = cluster_centres(rng, design)
        c = len(hotspots)
        counts = [design.targets // c + (1 if i < design.targets % c else 0) for i in range(c)]
        if max(counts) > 29:
            raise ValueError(f"--targets {design.targets} in {c} clusters: at most 29 targets per cluster")
        targets = sorted(
            t for h, k in zip(hotspots, counts, strict=True) for t in _targets(rng, h, k, (m, n))
        )
        while len(hotspots) < 3:  # decoys: the visible prior has three hotspots, as the panels'
            cand = (int(rng.integers(6, m - 6)), int(rng.integers(6, n - 6)))
            if all(math.dist(cand, h) >= 12 for h in hotspots) or rng.random() < 0.01:
                hotspots.append(cand)
    starts = start_positions(rng, design)
    for _ in range(1000 if design.starts == "corners" else 0):  # the panels' rule: resample until connected
        if connected(starts, p.d_com):
            break
        starts = start_positions(rng, design)
    if len(set(starts)) != len(starts):
        raise ValueError(f"--starts {design.starts}: two UAVs start on one cell; use a larger ring or grid")
    if len(starts) > 1 and not connected(starts, p.d_com):
        raise ValueError(
            f"the starts {starts} are not connected at d_com={p.d_com:g}: the initial communication "
            "graph must be connected (raise d_com with --set d_com=..., or choose other --starts)"
        )
    cx, cy = (m - 1) / 2, (n - 1) / 2
    heads = [math.atan2(cy - y, cx - x) % (2 * math.pi) if (x, y) != (cx, cy) else 0.0 for x, y in starts]
    return Scene(
        panel="custom",
        seed=seed,
        grid_size=(m, n),
        hotspots=tuple(hotspots),
        starts=tuple(starts),
        headings=tuple(heads),
        outcome_key=key,
        truth=SceneTruth(targets=tuple(targets), source_hotspot=0),
        design=design,
    )


# --- matched outcomes -----------------------------------------------------------------------------------


def outcome_uniform(key: int, uav: int, cell: tuple[int, int], attempt: int) -> float:
    """Counter-based uniform in [0, 1) keyed by (scene key, UAV label, cell, attempt number)."""
    h = hashlib.blake2b(
        struct.pack("<QqqqQ", key & 0xFFFFFFFFFFFFFFFF, uav, cell[0], cell[1], attempt),
        digest_size=8,
    )
    return int.from_bytes(h.digest(), "little") / 2.0**64


class MatchedSensor:
    """The sensor model: the same potential outcome for each (UAV, cell, attempt) in every method and
    runtime. Positive when u < P_D(d) at a target cell, or u < P_F at an empty one."""

    def __init__(self, scene: Scene, params: SearchParams) -> None:
        self.scene = scene
        self.params = params
        self.targets = frozenset(scene.truth.targets)
        self.attempts: dict[tuple[int, tuple[int, int]], int] = {}

    def sense(self, uav: int, cell: tuple[int, int], position: tuple[float, float]) -> int:
        k = (uav, cell)
        attempt = self.attempts.get(k, 0)
        self.attempts[k] = attempt + 1
        u = outcome_uniform(self.scene.outcome_key, uav, cell, attempt)
        if cell in self.targets:
            d = math.hypot(cell[0] - position[0], cell[1] - position[1])
            return int(u < float(detection_probability(d, self.params)))
        return int(u < self.params.p_fa)

"""Scenes beyond the paper's two panels: any team size, map and target layout, and the named cases of
the paper's Table 8 (`../shared/paper/EXTRACT.md` section 2), as the same `Scene` JSON.

A `SceneDesign` says what to place; `design_scene(design, seed)` places it, deterministically per
(design, seed). What the paper leaves open is chosen here and written down:
- targets are split as evenly as possible among `clusters` local clusters (the panels' disc of
  radius 3 around a cluster centre, Gaussian-weighted); cluster centres keep 12 cells apart
  (two-clusters: at least 40% of the shorter side); the visible prior has a hotspot at every
  cluster centre, plus decoy hotspots up to three, as the panels have three;
- `dispersed` places the targets uniformly, at least 6 cells apart, under a prior of three random
  hotspots (so the prior does not point at them: that is what the layout stresses);
- starts: `corners` is the panels' rule (four UAVs in boxes around a central square of side 13),
  `ring` puts K UAVs evenly on a circle of `ring_radius` around the map centre (first at angle 0),
  `midline` puts them evenly on the horizontal midline, 13 cells apart for two; every UAV heads
  for the map centre;
- the initial communication graph must be connected at d_com, or the design is refused with an
  error that says so.

Table 8 presets (`table8:K=2`, `K=4`, `K=6`, `K=8`, `NT=3`, `NT=6`, `NT=9`, `compact`,
`two-clusters`, `dispersed`, `60x60`): team sizes on the 40x40 map with one three-target cluster
(K = 2 on the midline, K >= 4 on the radius-10 ring); target counts with N_T/3 clusters and the
corner starts; the six-target layouts with the corner starts; the 60x60 case with the paper's four
far starts, one central three-target cluster and d_com 45.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

Layout = Literal["compact", "two-clusters", "dispersed"]
StartRule = Literal["corners", "ring", "midline"]


class SceneDesign(BaseModel):
    """What a generated scene places (see the module docstring for the rules)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    agents: int = Field(4, ge=1, le=256)
    grid: tuple[int, int] = (40, 40)
    targets: int = Field(3, ge=1)
    clusters: int = Field(1, ge=1)
    layout: Layout | None = None  # overrides `clusters`
    starts: StartRule | tuple[tuple[int, int], ...] = "corners"
    ring_radius: float = Field(10.0, gt=0)
    params: dict[str, Any] = Field(default_factory=dict)  # SearchParams defaults the case needs
    name: str | None = None

    @field_validator("grid")
    @classmethod
    def _grid(cls, v: tuple[int, int]) -> tuple[int, int]:
        if min(v) < 16:
            raise ValueError(f"grid {v[0]}x{v[1]}: each side must be at least 16 cells")
        return v

    @model_validator(mode="after")
    def _clusters_hold_targets(self) -> SceneDesign:
        if self.layout is None and self.clusters > self.targets:
            raise ValueError(
                f"--clusters {self.clusters} for --targets {self.targets}: every cluster holds a target"
            )
        return self

    def n_clusters(self) -> int:
        return {"compact": 1, "two-clusters": 2}.get(self.layout or "", self.clusters)


def table8_cases() -> dict[str, SceneDesign]:
    """The 11 cases of Table 8, in the paper's order."""
    base = SceneDesign()
    cases = {
        "K=2": base.model_copy(update={"agents": 2, "starts": "midline"}),
        **{f"K={k}": base.model_copy(update={"agents": k, "starts": "ring"}) for k in (4, 6, 8)},
        **{f"NT={t}": base.model_copy(update={"targets": t, "clusters": t // 3}) for t in (3, 6, 9)},
        **{
            lay: base.model_copy(update={"targets": 6, "layout": lay})
            for lay in ("compact", "two-clusters", "dispersed")
        },
        "60x60": base.model_copy(
            update={
                "grid": (60, 60),
                "starts": ((10, 10), (50, 10), (10, 50), (50, 50)),
                "params": {"d_com": 45.0},
            }
        ),
    }  # fmt: skip
    return {k: v.model_copy(update={"name": f"table8:{k}"}) for k, v in cases.items()}


def preset(name: str) -> SceneDesign:
    """`table8:CASE` -> its design; a clear error naming the cases otherwise."""
    cases = table8_cases()
    case = name.removeprefix("table8:")
    if not name.startswith("table8:") or case not in cases:
        raise ValueError(f"--case {name!r}: choose table8:CASE with CASE one of {', '.join(cases)}")
    return cases[case]


# --- placement --------------------------------------------------------------------------------------
def design_rng(design: SceneDesign, seed: int) -> tuple[np.random.Generator, int]:
    """The design's generator for scene `seed`, and the scene's matched-outcome key."""
    digest = hashlib.blake2b(f"{design.model_dump_json()}:{seed}".encode(), digest_size=16).digest()
    rng = np.random.default_rng(np.random.SeedSequence(list(np.frombuffer(digest[:8], dtype=np.uint32))))
    return rng, int.from_bytes(digest[8:], "little")


def cluster_centres(rng: np.random.Generator, design: SceneDesign) -> list[tuple[int, int]]:
    m, n = design.grid
    c = design.n_clusters()
    spacing = 0.4 * min(m, n) if design.layout == "two-clusters" else 12.0
    for _ in range(10_000):
        pts = [(int(rng.integers(6, m - 6)), int(rng.integers(6, n - 6))) for _ in range(c)]
        if all(math.dist(a, b) >= spacing for a, b in itertools.combinations(pts, 2)):
            return pts
    raise ValueError(f"{c} clusters {spacing:.0f} cells apart do not fit on a {m}x{n} grid")


def dispersed_targets(rng: np.random.Generator, design: SceneDesign) -> list[tuple[int, int]]:
    m, n = design.grid
    for _ in range(10_000):
        pts = [(int(rng.integers(2, m - 2)), int(rng.integers(2, n - 2))) for _ in range(design.targets)]
        if all(math.dist(a, b) >= 6 for a, b in itertools.combinations(pts, 2)):
            return sorted(pts)
    raise ValueError(f"{design.targets} dispersed targets 6 cells apart do not fit on a {m}x{n} grid")


def start_positions(rng: np.random.Generator, design: SceneDesign) -> list[tuple[int, int]]:
    """The UAVs' start cells by the design's rule; a rule that would put a UAV off the grid (a ring
    wider than a small map, a corner box outside it) is refused, naming the rule and the grid."""
    pts = _start_rule(rng, design)
    m, n = design.grid
    off = [p for p in pts if not (0 <= p[0] < m and 0 <= p[1] < n)]
    if off:
        rule = design.starts if isinstance(design.starts, str) else "file"
        raise ValueError(
            f"--starts {rule} puts {len(off)} of {len(pts)} UAVs off the {m}x{n} grid (e.g. {off[0]}): "
            "give a bigger --grid or another --starts"
        )
    return pts


def _start_rule(rng: np.random.Generator, design: SceneDesign) -> list[tuple[int, int]]:
    m, n = design.grid
    k = design.agents
    cx, cy = (m - 1) / 2, (n - 1) / 2
    if not isinstance(design.starts, str):
        pts = [(int(p[0]), int(p[1])) for p in design.starts]
        if len(pts) != k:
            raise ValueError(f"--starts: {len(pts)} positions for --agents {k}")
        if not all(0 <= x < m and 0 <= y < n for x, y in pts):
            raise ValueError(f"--starts: a position lies off the {m}x{n} grid")
        return [(int(x), int(y)) for x, y in pts]
    if design.starts == "ring":
        return [
            (round(cx + design.ring_radius * math.cos(2 * math.pi * i / k)),
             round(cy + design.ring_radius * math.sin(2 * math.pi * i / k)))
            for i in range(k)
        ]  # fmt: skip
    if design.starts == "midline":
        half = 6.5 if k == 2 else (m - 1) / 3
        xs = [cx] if k == 1 else [cx - half + 2 * half * i / (k - 1) for i in range(k)]
        return [(round(x), round(cy)) for x in xs]
    if k != 4:
        raise ValueError(f"--starts corners places 4 UAVs, not {k}: use ring, midline or a file")
    boxes = [(cx - 6.5, cy - 6.5), (cx + 6.5, cy - 6.5), (cx - 6.5, cy + 6.5), (cx + 6.5, cy + 6.5)]
    pts = [(round(bx) + int(rng.integers(-2, 3)), round(by) + int(rng.integers(-2, 3))) for bx, by in boxes]
    return [pts[int(i)] for i in rng.permutation(4)]


def connected(pts: list[tuple[int, int]], d_com: float) -> bool:
    seen, stack = {0}, [0]
    while stack:
        i = stack.pop()
        for j in range(len(pts)):
            if j not in seen and math.dist(pts[i], pts[j]) <= d_com:
                seen.add(j)
                stack.append(j)
    return len(seen) == len(pts)

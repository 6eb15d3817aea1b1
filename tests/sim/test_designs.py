"""Generated scenes (`uavsearch.sim.designs`): any team size, map and layout, and the paper's Table 8
cases, as the same Scene JSON; a design that cannot be connected at d_com is refused."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from uavsearch.methods import get_method
from uavsearch.model.params import SearchParams
from uavsearch.sim.designs import SceneDesign, preset, table8_cases
from uavsearch.sim.lockstep import run_trial
from uavsearch.sim.scenes import Scene, design_scene, generate_scene


def test_table8_has_the_papers_eleven_cases_in_order() -> None:
    assert list(table8_cases()) == [
        "K=2", "K=4", "K=6", "K=8", "NT=3", "NT=6", "NT=9", "compact", "two-clusters", "dispersed", "60x60",
    ]  # fmt: skip


@pytest.mark.parametrize("case", list(table8_cases()))
def test_every_table8_case_places_what_the_paper_says(case: str) -> None:
    d = preset(f"table8:{case}")
    for seed in (0, 1, 2):
        sc = design_scene(d, seed)
        p = SearchParams(**sc.params_defaults())
        assert len(sc.starts) == d.agents and tuple(sc.grid_size) == d.grid
        assert len(set(sc.truth.targets)) == d.targets
        m, n = sc.grid_size
        assert all(0 <= i < m and 0 <= j < n for i, j in (*sc.starts, *sc.truth.targets))
        pts = list(sc.starts)
        reach = {0}
        for _ in pts:
            reach |= {j for j in range(len(pts)) for i in reach if math.dist(pts[i], pts[j]) <= p.d_com}
        assert reach == set(range(len(pts)))  # the initial communication graph is connected
        cx, cy = (m - 1) / 2, (n - 1) / 2
        for (x, y), h in zip(sc.starts, sc.headings, strict=True):  # every UAV heads for the centre
            assert math.isclose(h, math.atan2(cy - y, cx - x) % (2 * math.pi))
        if d.starts == "ring":
            assert all(abs(math.dist(s, (cx, cy)) - 10) <= 0.75 for s in sc.starts)
        if d.starts == "midline":
            assert {y for _, y in sc.starts} == {round(cy)}
    assert design_scene(d, 5) == design_scene(d, 5)  # one scene per (design, seed)


def test_the_60x60_case_has_the_papers_far_starts_and_d_com() -> None:
    sc = design_scene(preset("table8:60x60"), 0)
    assert sc.starts == ((10, 10), (50, 10), (10, 50), (50, 50))
    assert SearchParams(**sc.params_defaults()).d_com == 45.0
    assert all(math.dist(t, (29.5, 29.5)) <= 30 for t in sc.truth.targets)


def test_targets_split_among_clusters_and_dispersed_ones_keep_apart() -> None:
    sc = design_scene(preset("table8:NT=9"), 4)
    centres = sc.hotspots[:3]
    for c in centres:  # three per cluster, each within the cluster's disc
        assert sum(1 for t in sc.truth.targets if math.dist(t, c) <= 3) == 3
    far = design_scene(preset("table8:dispersed"), 4).truth.targets
    assert min(math.dist(a, b) for i, a in enumerate(far) for b in far[i + 1 :]) >= 6


def test_a_generated_scene_round_trips_through_json_and_flies(tmp_path: Path) -> None:
    d = SceneDesign(agents=16, grid=(80, 80), targets=6, clusters=2, starts="ring")
    sc = design_scene(d, 3)
    sc.save(tmp_path / "s.json")
    back = Scene.load(tmp_path / "s.json")
    assert back == sc and back.design == d and back.panel == "custom"
    t = run_trial(back, get_method("proposed"), SearchParams(**back.params_defaults()))
    assert t.success is not None and t.C_all > 0
    assert generate_scene("A", 3).design is None  # panel scenes are as they were


def test_a_design_whose_starts_cannot_talk_is_refused() -> None:
    with pytest.raises(ValueError, match="not connected at d_com=3"):
        design_scene(SceneDesign(agents=8, starts="ring"), 0, SearchParams(n_uavs=8, d_com=3.0))
    with pytest.raises(ValueError, match="corners places 4"):
        design_scene(SceneDesign(agents=6, starts="corners"), 0)


@pytest.mark.processes
@pytest.mark.parametrize(
    ("argv", "named"),
    [(["--case", "table8:K=5"], "table8:CASE"), (["--grid", "8x8"], "--grid"),
     (["--agents", "8", "--starts", "ring", "--set", "d_com=2"], "d_com=2")],
)  # fmt: skip
def test_the_scene_command_refuses_bad_designs_in_one_line(
    tmp_path: Path, argv: list[str], named: str
) -> None:
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "uavsearch.cli",
            "scene",
            "--seed",
            "1",
            "-o",
            str(tmp_path / "s.json"),
            *argv,
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and named in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "s.json").exists()


@pytest.mark.parametrize(("agents", "grid"), [(12, (20, 20)), (40, (16, 16)), (6, (16, 16))])
def test_a_start_rule_that_leaves_the_grid_is_refused(agents: int, grid: tuple[int, int]) -> None:
    """A radius-10 ring on a small map would put UAVs on cells that do not exist."""
    design = SceneDesign(agents=agents, grid=grid, starts="ring")
    params = SearchParams(grid_size=grid, n_uavs=agents)
    with pytest.raises(ValueError, match=rf"off the {grid[0]}x{grid[1]} grid"):
        design_scene(design, 1, params)


def test_more_clusters_than_targets_is_refused() -> None:
    with pytest.raises(ValueError, match="every cluster holds a target"):
        SceneDesign(targets=3, clusters=5)
    assert SceneDesign(targets=3, clusters=3).n_clusters() == 3

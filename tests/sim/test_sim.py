"""Scenes, matched outcomes and the lockstep simulator: determinism, panel filters, rho_rev = 0 for
the region methods, and the brain's isolation from ground truth."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

import uavsearch
from uavsearch.brain import MissionSpec
from uavsearch.model.belief import voronoi_owner
from uavsearch.model.params import SearchParams
from uavsearch.sim.lockstep import Trace, run_experiment, run_trial
from uavsearch.sim.metrics import Evaluator, summarize, wilson_interval
from uavsearch.sim.scenes import MatchedSensor, Scene, generate_scene, outcome_uniform


@pytest.mark.parametrize("panel", ["A", "B"])
def test_scene_generation_follows_section_7_1(panel: str) -> None:
    params = SearchParams()
    for seed in range(8):
        s = generate_scene(panel, seed, params)
        assert len(s.hotspots) == 3 and all(7 <= c <= 34 for h in s.hotspots for c in h)
        assert all(math.dist(a, b) >= 12 for i, a in enumerate(s.hotspots) for b in s.hotspots[i + 1 :])
        src = s.hotspots[s.truth.source_hotspot]
        assert len(set(s.truth.targets)) == 3 and all(math.dist(t, src) <= 3 for t in s.truth.targets)
        d = [[math.dist(a, b) for b in s.starts] for a in s.starts]
        links = [[0 < d[i][j] <= params.d_com for j in range(4)] for i in range(4)]
        assert not all(links[i][j] for i in range(4) for j in range(4) if i != j)  # not complete
        for (x, y), h in zip(s.starts, s.headings, strict=True):  # heading toward the centre
            assert math.isclose(h, math.atan2(19.5 - y, 19.5 - x) % (2 * math.pi))
        if panel == "A":
            owner = voronoi_owner(s.starts, s.grid_size)
            assert len({int(owner[t]) for t in s.truth.targets}) >= 2
        assert generate_scene(panel, seed, params) == s  # deterministic


def test_scene_json_round_trip(tmp_path: Path) -> None:
    s = generate_scene("A", 4)
    s.save(tmp_path / "s.json")
    assert Scene.load(tmp_path / "s.json") == s
    with pytest.raises(ValueError, match="does not exist"):
        Scene.load(tmp_path / "missing.json")


def test_matched_outcomes_are_counter_based() -> None:
    a = outcome_uniform(123, 2, (5, 6), 0)
    assert a == outcome_uniform(123, 2, (5, 6), 0)
    assert len({outcome_uniform(123, u, (5, 6), k) for u in range(4) for k in range(3)}) == 12
    us = np.array([outcome_uniform(7, 0, (i, j), 0) for i in range(40) for j in range(40)])
    assert abs(us.mean() - 0.5) < 4 * math.sqrt(1 / 12 / us.size)
    scene = generate_scene("B", 2)
    s1, s2 = MatchedSensor(scene, SearchParams()), MatchedSensor(scene, SearchParams())
    cells = [(i, j) for i in range(10) for j in range(10)]
    assert [s1.sense(1, c, (5.0, 5.0)) for c in cells] == [s2.sense(1, c, (5.0, 5.0)) for c in cells]
    t = scene.truth.targets[0]
    first = s1.sense(0, t, (float(t[0]), float(t[1])))
    assert first == int(outcome_uniform(scene.outcome_key, 0, t, 0) < 1.0)  # P_D(0) = 1 at the cell


def test_simulator_is_deterministic_and_region_methods_never_revisit() -> None:
    params = SearchParams()
    for method in ("proposed", "static-voronoi", "no-dsf"):
        a = run_experiment(method, "A", 4, 11, params)
        b = run_experiment(method, "A", 4, 11, params)
        assert [t.model_dump() for t in a] == [t.model_dump() for t in b]
        assert all(t.rho_rev == 0.0 for t in a)
        assert all(t.max_owners_per_cell <= 1 for t in a)
    stat = run_experiment("static-voronoi", "A", 3, 11, params)
    assert all(t.cells_transferred == 0 for t in stat)
    nodsf = run_experiment("no-dsf", "A", 3, 11, params)
    assert all(t.messages_by_kind.get("dsf", 0) == 0 for t in nodsf)


def test_trial_metrics_are_consistent_and_trace_is_filled() -> None:
    scene = generate_scene("A", 11)
    tr = Trace(paths=[], initial_owner=np.zeros(1))
    t = run_trial(scene, "proposed", SearchParams(), trace=tr)
    assert 0 < t.C_first <= t.C_all <= t.C_end <= 0.8 + 1 / 1600
    assert t.success == (t.targets_found == 3)
    assert math.isclose(t.L_team, sum(math.dist(p[i], p[i + 1]) for p in tr.paths for i in range(len(p) - 1)))
    assert t.N_msg == sum(t.messages_by_kind.values()) and t.payload_bytes > 0
    assert tr.final_owner is not None and (tr.final_owner >= 0).all()
    assert len(tr.inspectors) == round(t.C_end * 1600)


def test_evaluator_counts_revisits_and_stops_at_threshold() -> None:
    ev = Evaluator([(0, 0)], (2, 2), coverage_stop=0.5)
    ev.on_sense(0, (0, 1), 0)
    ev.on_sense(1, (0, 1), 0)
    assert ev.rho_rev() == 1.0 and not ev.ended
    ev.on_sense(0, (0, 0), 1)
    assert ev.c_first == ev.c_all == 0.5 and not ev.ended
    ev.on_sense(0, (1, 1), 0)
    assert ev.ended
    with pytest.raises(RuntimeError):
        ev.on_sense(0, (1, 0), 0)


def test_wilson_interval() -> None:
    lo, hi = wilson_interval(44, 50)
    assert lo == pytest.approx(0.762, abs=2e-3) and hi == pytest.approx(0.944, abs=2e-3)
    assert wilson_interval(50, 50)[1] == 1.0
    s = summarize(run_experiment("proposed", "B", 2, 5))
    assert set(s) >= {
        "C_first",
        "C_all",
        "P_succ",
        "rho_rev",
        "L_team",
        "N_msg",
        "payload_values",
        "payload_bytes",
    }


def test_brain_cannot_reach_ground_truth() -> None:
    """Only the sensor model and the evaluation layer may read truth: the brain and the planner
    modules never import the scene module, and a MissionSpec has no truth in it."""
    assert "truth" not in MissionSpec.__dataclass_fields__
    assert not any("target" in f for f in MissionSpec.__dataclass_fields__)
    root = Path(uavsearch.__file__).parent
    core = [f for pkg in ("model", "protocols", "methods", "brain") for f in (root / pkg).glob("*.py")]
    assert len(core) > 10
    for path in core:
        mod = path.name
        tree = ast.parse(path.read_text())
        imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | {
            a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
        }
        assert not {"uavsearch.sim.scenes", "uavsearch.sim.metrics", "uavsearch.sim"} & imported, mod
        assert not {"asyncio", "zenoh", "time", "random"} & imported, mod


def test_what_brains_are_built_from_does_not_depend_on_hidden_targets() -> None:
    """Two scenes that differ only in their targets give the brains the same mission specification
    (prior, starts, headings); with the import check above, a brain has no way to the targets."""
    scene = generate_scene("A", 3)
    moved = scene.model_copy(
        update={"truth": scene.truth.model_copy(update={"targets": ((0, 0), (0, 1), (1, 0))})}
    )
    spec = scene.mission_spec(SearchParams())
    spec2 = moved.mission_spec(SearchParams())
    np.testing.assert_array_equal(spec.prior, spec2.prior)
    assert spec.starts == spec2.starts and spec.headings == spec2.headings


@pytest.mark.processes
def test_trial_is_identical_with_numba_jit_disabled() -> None:
    """PySDM's habit: the kernels run as plain Python too (NUMBA_DISABLE_JIT=1) and give the same trial."""
    import json
    import os
    import subprocess
    import sys

    code = (
        "import json; from uavsearch.sim.scenes import generate_scene; "
        "from uavsearch.sim.lockstep import run_trial; "
        "print(json.dumps(run_trial(generate_scene('A', 12), 'proposed').model_dump()))"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr
    plain = json.loads(r.stdout)
    jit = json.loads(json.dumps(run_trial(generate_scene("A", 12), "proposed").model_dump()))
    assert plain == jit


def test_the_lockstep_reference_refuses_a_team_that_stops_by_itself() -> None:
    scene = generate_scene("A", 3, SearchParams())
    with pytest.raises(ValueError, match="termination='local'.*simulate --runtime async"):
        run_trial(scene, "proposed", SearchParams(termination="local"))


@pytest.mark.timeout(180)
def test_the_warm_up_fills_numbas_cache_with_every_kernel(tmp_path: Path) -> None:
    """`python -m uavsearch.sim.warm` (run by make after installing) leaves a cache entry for every
    numba kernel, so that no process of a first mission compiles one (a fresh clone's Hollinger
    mission test took 66 s against 21 s with the cache); a new kernel its trials do not reach
    fails here."""
    import importlib
    import os
    import subprocess
    import sys

    import numba.core.registry

    kernels = {
        f"{mod.rsplit('.', 1)[1]}.{name}"
        for mod in ("uavsearch.model.kernels_jit", "uavsearch.model.paths_jit")
        for name, obj in vars(importlib.import_module(mod)).items()
        if isinstance(obj, numba.core.registry.CPUDispatcher)
    }
    assert len(kernels) >= 5, kernels
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    r = subprocess.run(
        [sys.executable, "-m", "uavsearch.sim.warm"], env=env, capture_output=True, text=True, timeout=170
    )
    assert r.returncode == 0 and "numba kernels compiled" in r.stderr, r.stderr
    cached = {p.name.split("-")[0] for p in tmp_path.rglob("*.nbi")}
    assert kernels <= cached, f"not compiled by the warm-up: {sorted(kernels - cached)}"

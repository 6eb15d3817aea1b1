"""The root conftest.py keeps every test that flies real Zenoh on one pytest-xdist worker: a new
such module must be listed there, and a listed module must exist."""

from __future__ import annotations

import ast
import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
TEST_TREES = (ROOT / "tests", ROOT / "examples" / "spiral-method" / "tests")
# what a test module writes when it flies real Zenoh sessions or processes itself: a launched
# mission, a session, the bench's peers, the plugin's team, the runtimes compared, the netns test
# bed (the in-memory backend switch of tests/transport/conftest.py is judged per test, by its
# parameter). A heuristic: a new way of flying Zenoh in a test belongs here too.
REAL_ZENOH = re.compile(
    r"launch_mission\(|open_session\(|ZenohBackend|run_peers\(|uavsearch_zenoh_team|zenoh\.open\("
    r"|compare_runtimes\b|compare_three\b|testbed\.sh|main\(\[\"bench\""
)


def _test_modules() -> list[Path]:
    """Every test module of the suite but this one (whose own sources quote the patterns)."""
    me = Path(__file__).resolve()
    return [p for tree in TEST_TREES for p in sorted(tree.rglob("test_*.py")) if p != me]


def _layout() -> Any:
    spec = importlib.util.spec_from_file_location("suite_layout", ROOT / "conftest.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_module_that_flies_real_zenoh_is_on_the_wall_clock_worker() -> None:
    layout = _layout()
    flying = {
        p.relative_to(ROOT).as_posix()
        for p in _test_modules()
        if REAL_ZENOH.search(p.read_text(encoding="utf-8"))
    }
    assert flying, "the pattern finds no test module at all: it no longer matches how tests fly Zenoh"
    missing = sorted(flying - layout.WALL_CLOCK_MODULES)
    assert not missing, f"add to WALL_CLOCK_MODULES in conftest.py: {missing}"
    # and nothing else waits in the wall-clock worker's queue
    extra = sorted(layout.WALL_CLOCK_MODULES - flying)
    assert not extra, f"listed, but fly no Zenoh this test sees (drop them, or teach REAL_ZENOH): {extra}"


def test_every_listed_module_exists() -> None:
    stale = sorted(m for m in _layout().WALL_CLOCK_MODULES if not (ROOT / m).is_file())
    assert not stale, f"WALL_CLOCK_MODULES names modules that are gone: {stale}"


def test_the_rule_takes_listed_modules_zenoh_fixtures_and_the_zenoh_backend() -> None:
    wall_clock = _layout().wall_clock

    def item(nodeid: str, fixtures: tuple[str, ...] = (), **params: str) -> Any:
        callspec = SimpleNamespace(params=params) if params else None
        return SimpleNamespace(nodeid=nodeid, fixturenames=fixtures, callspec=callspec)

    assert wall_clock(item("tests/agents/test_agents_mission.py::test_x"))
    assert wall_clock(item("tests/core/test_x.py::test_y", ("tmp_path", "uavsearch_zenoh_team")))
    assert wall_clock(item("tests/transport/test_transport_bus.py::test_z[zenoh]", backend="zenoh"))
    assert not wall_clock(item("tests/transport/test_transport_bus.py::test_z[memory]", backend="memory"))
    assert not wall_clock(item("tests/core/test_model.py::test_w", ("tmp_path",)))


def _runs_a_pool(fn: ast.AST) -> bool:
    """Whether a test function starts a process pool of more than one worker itself, as tests
    here write it: a `workers=` argument other than 1 (None is every core, unless it goes to a
    `cluster=`, Dask's), or a `"--workers"` option whose value is not "1". A heuristic: a CLI
    command run in process with its default `--workers` is not seen (the README commands are
    marked by `test_readme_examples.POOLED`), nor a pool in a child script."""
    for node in ast.walk(fn):
        if isinstance(node, ast.Call):
            named = {kw.arg: kw.value for kw in node.keywords}
            w = named.get("workers")
            if w is not None and not (isinstance(w, ast.Constant) and w.value == 1):
                if not (isinstance(w, ast.Constant) and w.value is None and "cluster" in named):
                    return True
        if isinstance(node, ast.List):
            items = [e.value if isinstance(e, ast.Constant) else None for e in node.elts]
            for i, x in enumerate(items[:-1]):
                if x == "--workers" and items[i + 1] != "1":
                    return True
    return False


def _marks(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> set[str]:
    return {ast.unparse(d).split("(")[0].removeprefix("pytest.mark.") for d in fn.decorator_list}


# tests whose `--workers 2` is refused before any pool starts (what they check)
REFUSED_BEFORE_ANY_POOL = {
    "tests/agents/test_swarm.py::test_a_campaigns_options_on_one_seed_are_refused_not_ignored",
    "tests/sim/test_sweep.py::test_a_cluster_nobody_answers_is_one_line_and_exit_2",
}


def test_every_test_that_runs_a_pool_is_marked_all_cores() -> None:
    pooled, unmarked = 0, []
    for path in _test_modules():
        for fn in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef) or fn.name[:4] != "test":
                continue
            if _runs_a_pool(fn):
                pooled += 1
                name = f"{path.relative_to(ROOT)}::{fn.name}"
                if "all_cores" not in _marks(fn) and name not in REFUSED_BEFORE_ANY_POOL:
                    unmarked.append(name)
    assert pooled, "the rule finds no test that runs a pool: it no longer matches how tests run pools"
    assert not unmarked, f"these run a process pool but are not marked all_cores: {unmarked}"


def test_the_pool_rule_sees_the_usual_spellings() -> None:
    def runs(src: str) -> bool:
        return _runs_a_pool(ast.parse(src))

    assert runs("run_rows(specs, workers=2)") and runs("map_ordered(f, xs, workers=n)")
    assert runs('main(["compare", "--workers", "2"])') and runs('main(["x", "--workers", str(k)])')
    assert runs("run_jobs(jobs, workers=None)")
    assert not runs("run_jobs(jobs, workers=1)") and not runs('main(["stress", "--workers", "1"])')
    assert not runs("run_comparison(a, workers=None, cluster=address)")
    assert not runs("LocalCluster(n_workers=2)")


@pytest.mark.processes
@pytest.mark.timeout(120)
def test_a_timing_test_never_runs_beside_an_all_cores_one(tmp_path: Path) -> None:
    """Two workers, one module each: the `all_cores` test and the `timing` test would start together;
    the lock makes one wait for the other. Each records when it ran."""
    (tmp_path / "conftest.py").write_text((ROOT / "conftest.py").read_text())
    (tmp_path / "pytest.ini").write_text("[pytest]\nmarkers =\n    timing: t\n    all_cores: a\n")
    for name, mark in (("test_a.py", "all_cores"), ("test_b.py", "timing")):
        (tmp_path / name).write_text(
            "import json, os, time\nimport pytest\n\n"
            f"@pytest.mark.{mark}\ndef test_it(tmp_path_factory):\n"
            "    t0 = time.monotonic(); time.sleep(1.0)\n"
            f"    (tmp_path_factory.getbasetemp().parent.parent / '{mark}.json').write_text(\n"
            "        json.dumps([t0, time.monotonic(), os.environ['PYTEST_XDIST_WORKER']]))\n"
        )
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-n", "2", "--dist", "loadgroup", "-p", "no:randomly",
         "--basetemp", str(tmp_path / "bt"), "-p", "no:cacheprovider"],
        cwd=tmp_path, capture_output=True, text=True, timeout=100,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    (a0, a1, wa), (b0, b1, wb) = (
        json.loads((tmp_path / f"{m}.json").read_text()) for m in ("all_cores", "timing")
    )
    assert wa != wb, f"both ran on {wa}: this run tested nothing"  # (two modules, two idle workers)
    assert a1 <= b0 or b1 <= a0, f"they overlapped: all_cores {a0:.2f}-{a1:.2f}, timing {b0:.2f}-{b1:.2f}"
    # and the second waited for the first rather than starting a second later by chance
    assert abs(max(a0, b0) - min(a1, b1)) < 0.5, (a0, a1, b0, b1)

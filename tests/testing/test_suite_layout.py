"""The root conftest.py keeps every test that flies real Zenoh on one pytest-xdist worker: a new
such module must be listed there, and a listed module must exist."""

from __future__ import annotations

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
        for tree in TEST_TREES
        for p in tree.rglob("test_*.py")
        if p != Path(__file__).resolve() and REAL_ZENOH.search(p.read_text(encoding="utf-8"))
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


# what a test module writes when it runs a process pool of more than one worker itself
POOL = re.compile(r"workers=[2-9]|\"--workers\", \"[2-9]\"")


def test_every_module_that_runs_a_pool_marks_it_all_cores() -> None:
    pooled = {
        p.relative_to(ROOT).as_posix()
        for tree in TEST_TREES
        for p in tree.rglob("test_*.py")
        if p != Path(__file__).resolve() and POOL.search(p.read_text(encoding="utf-8"))
    }
    assert pooled, "the pattern finds no test module at all: it no longer matches how tests run pools"
    unmarked = sorted(m for m in pooled if "pytest.mark.all_cores" not in (ROOT / m).read_text())
    assert not unmarked, f"these run a process pool but mark no test all_cores: {unmarked}"


@pytest.mark.processes
@pytest.mark.timeout(120)
def test_a_timing_test_never_runs_beside_an_all_cores_one(tmp_path: Path) -> None:
    """Two workers, one module each: the `all_cores` test and the `timing` test would start together;
    the lock makes one wait for the other. Each records when it ran."""
    (tmp_path / "conftest.py").write_text((ROOT / "conftest.py").read_text())
    (tmp_path / "pytest.ini").write_text("[pytest]\nmarkers =\n    timing: t\n    all_cores: a\n")
    for name, mark in (("test_a.py", "all_cores"), ("test_b.py", "timing")):
        (tmp_path / name).write_text(
            "import json, time\nimport pytest\n\n"
            f"@pytest.mark.{mark}\ndef test_it(tmp_path_factory):\n"
            "    t0 = time.monotonic(); time.sleep(1.0)\n"
            f"    (tmp_path_factory.getbasetemp().parent.parent / '{mark}.json').write_text(\n"
            "        json.dumps([t0, time.monotonic()]))\n"
        )
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-n", "2", "--dist", "loadgroup", "-p", "no:randomly",
         "--basetemp", str(tmp_path / "bt"), "-p", "no:cacheprovider"],
        cwd=tmp_path, capture_output=True, text=True, timeout=100,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    (a0, a1), (b0, b1) = (json.loads((tmp_path / f"{m}.json").read_text()) for m in ("all_cores", "timing"))
    assert a1 <= b0 or b1 <= a0, f"they overlapped: all_cores {a0:.2f}-{a1:.2f}, timing {b0:.2f}-{b1:.2f}"

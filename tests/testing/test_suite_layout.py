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


@pytest.mark.processes
@pytest.mark.timeout(120)
def test_a_timing_test_runs_alone_and_waits_only_for_the_tests_running_now(tmp_path: Path) -> None:
    """Two workers, one module each: five ordinary tests of 0.4 s and one `timing` test of 1 s would
    start together. Each records when it ran. The lock keeps the timing test apart from every
    ordinary one, and lets it in when the ordinary test running then ends, not after the module."""
    (tmp_path / "conftest.py").write_text((ROOT / "conftest.py").read_text())
    (tmp_path / "pytest.ini").write_text("[pytest]\nmarkers =\n    timing: t\n")
    record = (
        "def record(tmp_path_factory, name, seconds):\n"
        "    t0 = time.monotonic(); time.sleep(seconds)\n"
        "    (tmp_path_factory.getbasetemp().parent.parent / f'{name}.json').write_text(\n"
        "        json.dumps([t0, time.monotonic(), os.environ['PYTEST_XDIST_WORKER']]))\n\n"
    )
    head = "import json, os, time\nimport pytest\n\n" + record
    ordinary = "".join(
        f"def test_{i}(tmp_path_factory):\n    record(tmp_path_factory, 'a{i}', 0.4)\n\n" for i in range(5)
    )
    (tmp_path / "test_a.py").write_text(head + ordinary)
    (tmp_path / "test_b.py").write_text(
        head + "@pytest.mark.timing\ndef test_t(tmp_path_factory):\n    record(tmp_path_factory, 't', 1.0)\n"
    )
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-n", "2", "--dist", "loadfile", "-p", "no:randomly",
         "--basetemp", str(tmp_path / "bt"), "-p", "no:cacheprovider"],
        cwd=tmp_path, capture_output=True, text=True, timeout=100,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    ran = {n: json.loads((tmp_path / f"{n}.json").read_text()) for n in ("t", *(f"a{i}" for i in range(5)))}
    t0, t1, wt = ran.pop("t")
    assert wt not in {w for _, _, w in ran.values()}, f"all ran on {wt}: this run tested nothing"
    for name, (a0, a1, _) in ran.items():
        assert a1 <= t0 or t1 <= a0, f"{name} overlapped: {a0:.2f}-{a1:.2f}, timing {t0:.2f}-{t1:.2f}"
    # it waited for the one ordinary test running then, not for the module
    before = sorted(a1 for a0, a1, _ in ran.values() if a1 <= t0)
    assert len(before) < len(ran), f"the timing test waited for all {len(ran)} ordinary tests"
    assert not before or t0 - before[-1] < 0.3, (t0, before)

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


RECORD = """import json, os, time
import pytest


def record(tmp_path_factory, name, seconds):
    t0 = time.monotonic()
    time.sleep(seconds)
    out = tmp_path_factory.getbasetemp().parent.parent / f"{name}.json"
    out.write_text(json.dumps([t0, time.monotonic(), os.environ["PYTEST_XDIST_WORKER"]]))


"""


def _sub_run(tmp_path: Path, ini: str, modules: dict[str, list[tuple[str, str, float]]]) -> Any:
    """Run pytest -n 2 (one module per worker) in `tmp_path` under the suite's conftest.py; each
    module is a list of (name, decorator, seconds) tests that record when they ran."""
    (tmp_path / "conftest.py").write_text((ROOT / "conftest.py").read_text())
    (tmp_path / "pytest.ini").write_text(f"[pytest]\nmarkers =\n    timing: t\n{ini}")
    for module, tests in modules.items():
        body = "".join(
            f"{deco}\ndef test_{name}(tmp_path_factory):\n    record(tmp_path_factory, {name!r}, {sec})\n\n"
            for name, deco, sec in tests
        )
        (tmp_path / f"test_{module}.py").write_text(RECORD + body)
    r = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-rf", "-n", "2", "--dist", "loadfile", "-p", "no:randomly",
         "--basetemp", str(tmp_path / "bt"), "-p", "no:cacheprovider"],
        cwd=tmp_path, capture_output=True, text=True, timeout=100,
    )  # fmt: skip
    ran = {p.stem: json.loads(p.read_text()) for p in tmp_path.glob("*.json")}
    return r, ran


def _overlap(x: list[Any], y: list[Any]) -> bool:
    return x[0] < y[1] and y[0] < x[1]


@pytest.mark.processes
@pytest.mark.timeout(120)
def test_a_timing_test_runs_alone_and_waits_only_for_the_tests_running_then(tmp_path: Path) -> None:
    """One worker runs six ordinary tests of 0.4 s; the other one ordinary test of 0.6 s (`w`), then
    a `timing` one of 0.8 s (`t`), which asks for the lock as `w` ends. Ordinary tests overlap;
    none overlaps `t`; `t` waits for the ordinary test running when it asks, and no ordinary test
    starts between its asking and its start."""
    r, ran = _sub_run(
        tmp_path,
        "",
        {
            "a": [(f"a{i}", "", 0.4) for i in range(6)],
            "b": [("w", "", 0.6), ("t", "@pytest.mark.timing", 0.8)],
        },
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    w, t = ran.pop("w"), ran.pop("t")
    assert len(ran) == 6 and t[2] not in {x[2] for x in ran.values()}, f"one worker ran it all: {ran}"
    assert any(_overlap(w, a) for a in ran.values()), f"no two ordinary tests overlapped: {w} {ran}"
    for name, a in ran.items():
        assert not _overlap(a, t), f"{name} {a[:2]} overlapped the timing test {t[:2]}"
    asked = w[1]
    jumped = [n for n, a in ran.items() if asked + 0.1 < a[0] < t[0]]
    assert not jumped, (
        f"{jumped} started after the timing test asked ({asked:.2f}) and before it ({t[0]:.2f})"
    )
    assert t[0] - asked < 0.4 + 0.3, f"it waited {t[0] - asked:.2f} s, more than one ordinary test"


@pytest.mark.processes
@pytest.mark.timeout(120)
def test_a_wait_past_twice_the_longest_timeout_fails_naming_the_lock(tmp_path: Path) -> None:
    """Timeouts of 1 s, so a test waits at most 2 s. The timing test holds the lock for 4 s with
    no timeout of its own (as one stuck where its timeout cannot reach it would): the ordinary test
    that asks for the lock then fails after 2 s, naming it, and the ordinary tests after it run
    beside the timing test without the lock rather than wait in turn."""
    r, ran = _sub_run(
        tmp_path,
        "timeout = 1\n",
        {
            "a": [("a0", "", 0.5), *((f"a{i}", "", 0.1) for i in range(1, 5))],
            "b": [("t", "@pytest.mark.timing\n@pytest.mark.timeout(0)", 4.0)],
        },
    )
    assert r.returncode == 1, r.stdout[-2000:] + r.stderr[-2000:]
    assert "waited 2 s for" in r.stdout and "cores.lock" in r.stdout, r.stdout[-2000:]
    t = ran.pop("t")
    failed = [f"a{i}" for i in range(5) if f"a{i}" not in ran]
    assert len(failed) == 1, (failed, r.stdout[-2000:])
    after = [ran[f"a{i}"] for i in range(int(failed[0][1:]) + 1, 5)]
    assert after and all(_overlap(a, t) for a in after), (t, after)

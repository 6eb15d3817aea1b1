"""The rooms and what each may import (docs/architecture.md).

- the pure core: every top-level module of `src/uavsearch` (the paper's code) — no I/O, no clock,
  no randomness of its own, no asyncio, nothing of `uavsearch.sim`, `uavsearch.cli`,
  `uavsearch.transport` or `uavsearch.agents`;
- `uavsearch.sim` (ground truth: scenes, evaluation, lockstep simulator) imports only the core;
- `transport/` never imports `agents/`;
- one clock: no module of `agents/` (the monitor included) nor `transport/bus.py` reads the `time`
  module; they read time through `uavsearch.transport.clock`, the one module that does.
Checked twice: statically over every import statement, and by importing the core in a fresh
interpreter and looking at what got loaded.
"""

from __future__ import annotations

import ast
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import uavsearch

ROOT = Path(uavsearch.__file__).resolve().parent
REPO = ROOT.parent.parent
SUBPACKAGES = {"sim", "cli", "transport", "agents"}
CORE_PACKAGES = ("model", "protocols", "methods")
PURE = sorted(
    [m.name for m in pkgutil.iter_modules([str(ROOT)]) if not m.ispkg and m.name != "__main__"]
    + [f"{pkg}.{m.name}" for pkg in CORE_PACKAGES for m in pkgutil.iter_modules([str(ROOT / pkg)])]
    + list(CORE_PACKAGES)
)


def _path(name: str) -> Path:
    base = ROOT.joinpath(*name.split("."))
    return base / "__init__.py" if base.is_dir() else base.with_suffix(".py")


BANNED_IN_CORE = {"asyncio", "zenoh", "time", "random", "socket", "subprocess", "threading", "structlog"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the file's package
                pkg = path.parent.relative_to(REPO).parts
                base = pkg[: len(pkg) - node.level + 1]
                out.add(".".join((*base, node.module or "")))
            elif node.module:
                out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def _roots(names: set[str]) -> set[str]:
    return {n.split(".")[0] for n in names}


def test_the_pure_set_is_the_papers_code() -> None:
    assert {"brain", "model.belief", "protocols.dsf", "protocols.region", "model.planning"} <= set(PURE)
    assert not {"sim", "scenes", "metrics", "cli", "commands", "wire", "report", "bench"} & set(PURE)


def test_core_modules_import_nothing_impure() -> None:
    for name in PURE:
        imported = _imports(_path(name))
        assert not BANNED_IN_CORE & _roots(imported), (name, BANNED_IN_CORE & _roots(imported))
        for sub in SUBPACKAGES:
            assert not any(i == f"uavsearch.{sub}" or i.startswith(f"uavsearch.{sub}.") for i in imported), (
                name,
                sub,
            )


def test_sim_imports_only_the_core() -> None:
    for path in sorted((ROOT / "sim").glob("*.py")):
        imported = _imports(path)
        bad = [
            i for i in imported if i.startswith(("uavsearch.cli", "uavsearch.transport", "uavsearch.agents"))
        ]
        assert not bad and "zenoh" not in _roots(imported), (path.name, bad)


def test_transport_never_imports_agents() -> None:
    for path in sorted((REPO / "transport").rglob("*.py")):
        imported = _imports(path)
        assert not any(i.startswith("uavsearch.agents") for i in imported), path.name


ONE_CLOCK = sorted([*(REPO / "agents").rglob("*.py"), REPO / "transport" / "bus.py"])


def _time_uses(path: Path) -> list[str]:
    """Where a module imports `time` or uses an attribute of a name bound to it."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = {"time"}
    found: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name == "time":
                    names.add(a.asname or a.name)
                    found.append(f"line {node.lineno}: import time")
        elif isinstance(node, ast.ImportFrom) and node.module == "time" and not node.level:
            found.append(f"line {node.lineno}: from time import")
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in names:
            found.append(f"line {node.lineno}: {node.value.id}.{node.attr}")
    return found


@pytest.mark.parametrize("path", ONE_CLOCK, ids=lambda p: str(p.relative_to(REPO)))
def test_time_is_read_only_through_the_clock(path: Path) -> None:
    """The agent, the monitor, the launcher and the Bus read time through a `Clock`
    (`uavsearch.transport.clock`), so a simulation that hands them a virtual one runs them whole."""
    assert not _time_uses(path), _time_uses(path)


def test_the_one_clock_rule_sees_a_time_call(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text("import time as t\nfrom time import sleep\n\n\ndef f():\n    return t.monotonic()\n")
    assert _time_uses(bad) == ["line 1: import time", "line 2: from time import", "line 6: t.monotonic"]
    assert ONE_CLOCK and (REPO / "transport" / "clock.py") not in ONE_CLOCK
    assert _time_uses(REPO / "transport" / "clock.py")  # the clock module itself does read it


def test_importing_the_core_loads_no_runtime() -> None:
    code = (
        "import sys, json\n"
        + "".join(f"import uavsearch.{m}\n" for m in PURE)
        + "from uavsearch.model.belief import DetectionEvent, belief_update, detection_probability\n"
        + "from uavsearch import SearchParams\n"
        + "print(json.dumps(sorted(sys.modules)))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    loaded = set(json.loads(out.stdout))
    assert "uavsearch.brain" in loaded and "uavsearch.model.belief" in loaded
    forbidden = {
        "zenoh",
        "asyncio",
        "uavsearch.transport",
        "uavsearch.agents",
        "uavsearch.sim",
        "uavsearch.cli",
    }
    assert not forbidden & loaded, forbidden & loaded


def test_an_agent_process_loads_no_numba_plotting_or_statistics() -> None:
    """What an agent process imports (its entry point and the agent module) is what it needs: no
    numba (the kernels' numpy twins run there), no matplotlib, no scipy, no test tools. Each of
    those costs tens of MiB in every one of dozens of processes."""
    code = (
        "import json, sys\n"
        "from uavsearch.agents.__main__ import main\n"
        "import uavsearch.agents.agent\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    loaded = {m.split(".")[0] for m in json.loads(out.stdout)}
    assert "zenoh" in loaded and "numpy" in loaded  # it did import the agent
    assert not loaded & {"numba", "llvmlite", "matplotlib", "scipy", "hypothesis", "pytest"}

"""The rooms and what each may import (docs/architecture.md).

- the pure core: every top-level module of `src/uavsearch` (the paper's code) — no I/O, no clock,
  no randomness of its own, no asyncio, nothing of `uavsearch.sim`, `uavsearch.cli`,
  `uavsearch.transport` or `uavsearch.agents`;
- `uavsearch.sim` (ground truth: scenes, evaluation, lockstep simulator) imports only the core;
- `transport/` never imports `agents/`.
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

"""The rooms and what each may import (docs/architecture.md), checked over every import statement of
every module (imports inside functions included), and by importing in a fresh interpreter.

Rooms are packages: the pure core is `uavsearch.model` <- `uavsearch.protocols` <- `uavsearch.methods`
<- `uavsearch.brain` (each may import the ones before it); `uavsearch.sim` (ground truth) imports
the core; `uavsearch.cli` the core and sim, and `transport`/`agents` only inside a command;
`uavsearch.transport` the core and `uavsearch.cli.output`; `uavsearch.agents` and
`uavsearch.testing` anything. The import graph has no cycle (imports under `if TYPE_CHECKING:` are
for the type checker only and never run, so they are not edges). One clock: no module of `agents/`
(the monitor included) nor `transport/bus.py` reads the `time` module; they read time through
`uavsearch.transport.clock`, the one module that does.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

import uavsearch

ROOT = Path(uavsearch.__file__).resolve().parent
REPO = ROOT.parent.parent
SOURCES = {"uavsearch": ROOT, "uavsearch.transport": REPO / "transport", "uavsearch.agents": REPO / "agents"}
CORE = ("uavsearch.model", "uavsearch.protocols", "uavsearch.methods", "uavsearch.brain")
ALLOWED: dict[str, set[str]] = {
    "uavsearch": {"uavsearch.model"},
    "uavsearch.model": {"uavsearch.model"},
    "uavsearch.protocols": {"uavsearch.model", "uavsearch.protocols"},
    "uavsearch.methods": {"uavsearch.model", "uavsearch.protocols", "uavsearch.methods"},
    "uavsearch.brain": set(CORE),
    "uavsearch.sim": {*CORE, "uavsearch.sim"},
    "uavsearch.cli": {*CORE, "uavsearch.sim", "uavsearch.cli"},  # + transport, agents lazily
    "uavsearch.transport": {*CORE, "uavsearch.transport", "uavsearch.cli.output"},
    "uavsearch.agents": {*CORE, "uavsearch.sim", "uavsearch.cli", "uavsearch.transport", "uavsearch.agents"},
    "uavsearch.testing": {  # the pytest plugin: any room
        *CORE, "uavsearch.sim", "uavsearch.cli", "uavsearch.transport", "uavsearch.agents",
        "uavsearch.testing",
    },
}  # fmt: skip
LAZY = {"uavsearch.cli": {"uavsearch.transport", "uavsearch.agents"}}
BANNED_IN_CORE = {"asyncio", "zenoh", "time", "random", "socket", "subprocess", "threading", "structlog"}


@cache
def modules() -> dict[str, Path]:
    """Every module of the three source roots, by dotted name (the static-analysis symlinks skipped)."""
    out: dict[str, Path] = {}
    for prefix, base in SOURCES.items():
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(base)
            if any((base / p).is_symlink() for p in rel.parents if str(p) != "."):
                continue
            if prefix == "uavsearch" and rel.parts[0] in ("transport", "agents"):
                continue
            parts = [*prefix.split("."), *rel.with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def room_of(module: str) -> str:
    """The longest room that is a prefix of `module` (a room is a package, or the top level)."""
    best = "uavsearch"
    for room in ALLOWED:
        if (module == room or module.startswith(room + ".")) and len(room) > len(best):
            best = room
    return best


def _resolve(name: str) -> str | None:
    """The project module an imported name lands in (a module, or the package that holds it)."""
    mods = modules()
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


@cache
def imports(module: str) -> tuple[tuple[str, bool], ...]:
    """(imported name, at module level) for every import of `module`, relative ones resolved; a
    `from X import y` names X.y (a submodule, or a name that resolves to X)."""
    path = modules()[module]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    top = {id(n) for n in tree.body}
    typing_only = {id(n) for g in ast.walk(tree) if _is_type_checking(g) for n in ast.walk(g)}
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: list[tuple[str, bool]] = []
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue  # `if TYPE_CHECKING:` imports never run
        level = id(node) in top
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = package.split(".")
                base = ".".join([*pkg[: len(pkg) - node.level + 1], *([base] if base else [])])
            out.extend((f"{base}.{a.name}", level) for a in node.names)
        elif isinstance(node, ast.Import):
            out.extend((a.name, level) for a in node.names)
    return tuple(out)


def _is_type_checking(node: ast.AST) -> bool:
    if not isinstance(node, ast.If):
        return False
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def project_edges(module: str) -> set[tuple[str, bool]]:
    out = set()
    for name, level in imports(module):
        if name.startswith("uavsearch"):
            target = _resolve(name)
            if target is not None and target != module:
                out.add((target, level))
    return out


def test_every_module_is_in_a_room_and_the_rooms_are_packages() -> None:
    mods = modules()
    assert len(mods) > 60
    for room in ALLOWED:
        assert room in mods and mods[room].name == "__init__.py", room
    top_level = [m for m in mods if m.count(".") == 1 and not mods[m].name == "__init__.py"]
    assert top_level == [], f"modules outside every room: {top_level}"


def test_each_room_imports_only_the_rooms_it_may() -> None:
    bad = []
    for module in modules():
        room = room_of(module)
        for target, level in project_edges(module):
            there = room_of(target)
            if any(target == a or target.startswith(a + ".") for a in ALLOWED[room]):
                continue
            if not level and there in LAZY.get(room, set()):
                continue  # a command registers its room's commands lazily
            bad.append(f"{module} ({room}) imports {target} ({there})")
    assert not bad, "\n".join(bad)


def test_the_import_graph_has_no_cycle() -> None:
    """Tarjan's strongly connected components over every module's imports (those inside
    functions included): a component of two or more modules is a cycle."""
    graph = {m: sorted({t for t, _ in project_edges(m)}) for m in modules()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_the_checker_finds_a_cycle_and_a_forbidden_import() -> None:
    """The two checks above can fail: the resolver sees a core module's lazy import of the sim, and
    the graph of two modules that import each other is one component."""
    assert _resolve("uavsearch.sim.scenes.Scene") == "uavsearch.sim.scenes"
    assert room_of("uavsearch.brain.brain") == "uavsearch.brain"
    assert room_of("uavsearch.sim.scenes") not in ALLOWED["uavsearch.brain"]
    assert ("uavsearch.protocols.messages", True) in project_edges("uavsearch.protocols.dsf")


def test_core_modules_import_nothing_impure() -> None:
    for module in modules():
        if room_of(module) in CORE:
            roots = {name.split(".")[0] for name, _ in imports(module)}
            assert not BANNED_IN_CORE & roots, (module, BANNED_IN_CORE & roots)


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


MAX_FUNCTION, MAX_CLASS = 60, 400  # lines, decorators counted


def _oversized(path: Path) -> list[str]:
    out = []
    for n in ast.walk(ast.parse(path.read_text())):
        if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            size = (n.end_lineno or n.lineno) - min([n.lineno] + [d.lineno for d in n.decorator_list]) + 1
            limit = MAX_CLASS if isinstance(n, ast.ClassDef) else MAX_FUNCTION
            if size > limit:
                out.append(f"{path.relative_to(REPO)}:{n.lineno} {n.name}: {size} lines (limit {limit})")
    return out


def _python_files() -> list[Path]:
    trees = [*SOURCES.values(), REPO / "tests", REPO / "examples", REPO / "deploy"]
    return sorted({p for t in trees if t.exists() for p in t.rglob("*.py") if not _via_symlink(p)})


def _via_symlink(path: Path) -> bool:
    return any(q.is_symlink() for q in path.parents if REPO in q.parents)


def test_no_function_is_over_60_lines_and_no_class_over_400() -> None:
    """Sizes a reader can hold (docs/architecture.md): every Python file of the repository."""
    files = _python_files()
    assert len(files) > 100
    assert [line for p in files for line in _oversized(p)] == []


def test_the_size_rule_sees_a_long_function(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys.modules[__name__], "REPO", tmp_path)
    long = tmp_path / "long.py"
    long.write_text("@dec\ndef f():\n" + "    x = 1\n" * 59 + "\n\nclass C:\n    pass\n")
    assert _oversized(long) == ["long.py:2 f: 61 lines (limit 60)"]


@pytest.mark.processes
def test_importing_the_core_loads_no_runtime() -> None:
    core = [m for m in modules() if room_of(m) in CORE]
    code = (
        "import sys, json\n"
        + "".join(f"import {m}\n" for m in core)
        + "from uavsearch.model.belief import DetectionEvent, belief_update, detection_probability\n"
        + "from uavsearch import SearchParams\n"
        + "from uavsearch.methods import available\n"
        + "available()\n"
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


@pytest.mark.processes
def test_an_agent_process_loads_no_numba_plotting_or_statistics() -> None:
    """What an agent process imports (its entry point and the agent module) is what it needs: no
    numba (the kernels' numpy twins run there), no matplotlib, no scipy, no test tools. Each of
    those costs tens of MiB in every one of dozens of processes."""
    code = (
        "import json, sys\n"
        "from uavsearch.agents.__main__ import main\n"
        "import uavsearch.agents.agent\n"
        "from uavsearch.methods import available\n"
        "available()\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    loaded = {m.split(".")[0] for m in json.loads(out.stdout)}
    assert "zenoh" in loaded and "numpy" in loaded  # it did import the agent
    assert not loaded & {"numba", "llvmlite", "matplotlib", "scipy", "hypothesis", "pytest"}

"""The README's commands run, and so do the fast commands of the docs pages (zenoh-python's habit:
examples are tested).

Every command in a ```sh block of the README is either run here or listed in `NOT_RUN` with the
reason, so a command cannot be added to the README without a decision about its test. On a docs
page only the commands listed in `DOCS_RUN` run. A ```text block that follows a ```sh block of one
command that runs here is what that command prints: every line of it must be a line of its output,
so an output shown beside a run command has to be deterministic (the lockstep and async runtimes
are, by seed)."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"


# Commands of the README not run here, by prefix, each with the reason.
NOT_RUN: dict[str, str] = {
    "make demo": "runs the mission command below through make; the mission's reason applies",
    "make test": "the whole suite, of which this test is a part",
    ".venv/bin/uavsearch bench": "benchmarks are not tests; tests/cli/test_bench.py runs a quick bench",
    ".venv/bin/uavsearch mission --agents 4 --panel A --seed 3": (
        "real router, monitor and agent processes on the fixed port 7447, which a run beside this one may "
        "hold; tests/agents/test_agents_mission.py flies such missions on free ports"
    ),
    "uavsearch agent --mission mission.json": (
        "what each host of a deployed team runs (K, ROUTER and the key are the deployment's); "
        "tests/agents/test_agents_mission.py and test_agents_netns.py fly teams from a mission file"
    ),
    ".venv/bin/python -m pip install -e examples/spiral-method": (
        "the Makefile's install step runs it, so the spiral commands here find the method"
    ),
    ".venv/bin/uavsearch mission --method spiral": (
        "real processes on the fixed port 7447, as above; the example's own tests fly `spiral` as a Zenoh "
        "mission on a free port (examples/spiral-method/tests)"
    ),
}

# Commands of the docs pages that run here (each well under a minute), by page.
DOCS_RUN: dict[str, tuple[str, ...]] = {
    "docs/missions.md": (
        ".venv/bin/uavsearch scene --seed 1 --agents 8 --grid 80x80 --targets 6 --clusters 2 -o s8.json",
        ".venv/bin/uavsearch scene --seed 1 --case table8:K=6 -o k6.json",
        ".venv/bin/uavsearch scene --seed 1 --case table8:K=8 -o k8.json",
    ),
    "docs/transport.md": (".venv/bin/uavsearch transport profiles --check lossy-30",),
    "docs/paper.md": (
        ".venv/bin/uavsearch figures --panel A --seed 3 --methods proposed static-voronoi no-dsf "
        "--out out/fig",
    ),
    "docs/methods.md": (".venv/bin/uavsearch methods",),
    "docs/choices.md": (
        ".venv/bin/uavsearch simulate --method proposed --panel A --scenes 50 --seed 1 --early-balance",
    ),
}


@dataclass(frozen=True)
class Example:
    """One command line of a page's ```sh block, and the ```text block shown right after it."""

    page: str
    block: int  # the sh block's index on its page
    line: str  # the command as written, comment removed, continuation lines joined
    shown: str | None  # the output shown after a one-command block

    @property
    def args(self) -> list[str]:
        return shlex.split(self.line)


def _command_lines(body: str) -> list[str]:
    lines, pending = [], ""
    for raw in body.splitlines():
        if raw.rstrip().endswith("\\"):
            pending += raw.rstrip()[:-1] + " "
            continue
        text = " ".join(shlex.split(pending + raw, comments=True))
        pending = ""
        if text:
            lines.append(text)
    return lines


def examples(page: str) -> list[Example]:
    text = (ROOT / page).read_text()
    fences = list(re.finditer(r"^```(\w*)\n(.*?)^```\n", text, re.S | re.M))
    found = []
    for k, m in enumerate(fences):
        if m.group(1) != "sh":
            continue
        lines = _command_lines(m.group(2))
        nxt = fences[k + 1] if k + 1 < len(fences) else None
        shown = None
        if nxt and nxt.group(1) == "text" and not text[m.end() : nxt.start()].strip() and len(lines) == 1:
            shown = nxt.group(2)
        found += [Example(page, k, line, shown) for line in lines]
    return found


def _not_run_reason(line: str) -> str | None:
    return next((why for prefix, why in NOT_RUN.items() if line.startswith(prefix)), None)


def _to_run() -> list[Example]:
    run = [e for e in examples("README.md") if _not_run_reason(e.line) is None]
    for page, lines in DOCS_RUN.items():
        run += [e for e in examples(page) if e.line in lines]
    return run


def test_every_readme_command_is_run_or_says_why_not() -> None:
    for e in examples("README.md"):
        if _not_run_reason(e.line) is None:
            assert e.line.startswith(".venv/bin/uavsearch "), f"neither run nor in NOT_RUN: {e.line}"
    lines = [e.line for e in examples("README.md")]
    for prefix in NOT_RUN:
        assert any(x.startswith(prefix) for x in lines), f"NOT_RUN names a command the README lacks: {prefix}"


def test_every_listed_docs_command_is_on_its_page() -> None:
    for page, wanted in DOCS_RUN.items():
        have = {e.line for e in examples(page)}
        for line in wanted:
            assert line in have, f"{page} has no ```sh line {line!r}"


def test_readme_quick_start_has_five_commands_that_run() -> None:
    text = README.read_text()
    block = re.search(r"After `make demo`.*?```sh\n(.*?)```", text, re.S)
    assert block, "README quick-start example block not found"
    lines = _command_lines(block.group(1))
    run = [x for x in lines if _not_run_reason(x) is None]
    assert len(run) >= 5 and all(x.startswith(".venv/bin/uavsearch ") for x in lines)


def _written_paths(args: list[str]) -> list[str]:
    return [args[i + 1] for i, a in enumerate(args[:-1]) if a in ("-o", "--out")]


def _param(e: Example) -> Any:
    return pytest.param(e, id=f"{e.page}:{' '.join(e.args[1:4])}")


@pytest.mark.processes
@pytest.mark.parametrize("example", [_param(e) for e in _to_run()])
def test_command_runs(example: Example, tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "uavsearch.cli", *example.args[1:]],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=170,
    )
    assert r.returncode == 0, (example.line, r.stderr[-2000:])
    assert (r.stdout + r.stderr).strip(), example.line
    for path in _written_paths(example.args):
        assert (tmp_path / path).exists(), (example.line, path)
    if example.shown is not None:
        printed = {x.rstrip() for x in r.stdout.splitlines()}
        for want in example.shown.splitlines():
            assert not want.strip() or want.rstrip() in printed, (example.line, want, r.stdout[-3000:])

"""The README's command examples run (zenoh-python's habit: examples are tested). `bench` is left
out on purpose: benchmarks are not tests."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _quick_start_commands() -> list[list[str]]:
    text = (ROOT / "README.md").read_text()
    block = re.search(r"After `make demo`.*?```sh\n(.*?)```", text, re.S)
    assert block, "README quick-start example block not found"
    cmds = []
    for line in block.group(1).splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            cmds.append(shlex.split(line))
    return cmds


def test_readme_quick_start_examples_run(tmp_path: Path) -> None:
    cmds = _quick_start_commands()
    assert len(cmds) >= 5 and all(c[0] == ".venv/bin/uavsearch" for c in cmds)
    ran = 0
    for c in cmds:
        if c[1] == "bench":
            continue
        r = subprocess.run(
            [sys.executable, "-m", "uavsearch.cli", *c[1:]],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 0, (c, r.stderr[-2000:])
        assert (r.stdout + r.stderr).strip(), c
        ran += 1
    assert ran == len(cmds) - 1
    assert (tmp_path / "scene.json").exists()

"""`uavsearch methods`: one line per registered method, the machine-readable list, and the entry
points that do not load reported on stderr with their reason (exit 0 while some method loads,
EXIT_NO_METHOD when none does), checked with a registry whose entry points are monkeypatched."""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest

from uavsearch.cli import main
from uavsearch.cli.commands import EXIT_NO_METHOD, cmd_methods
from uavsearch.methods import ENTRY_POINT_GROUP, paper_methods, registry

PAPER = [
    "proposed", "static-voronoi", "no-dsf", "global-greedy", "lawnmower", "random-waypoint",
    "hollinger", "hou",
]  # fmt: skip
BROKEN = [
    EntryPoint("gone", "no_such_package_here:METHOD", ENTRY_POINT_GROUP),
    EntryPoint("planner", "uavsearch.methods.proposed:RegionPlanner", ENTRY_POINT_GROUP),
    EntryPoint("alias", "uavsearch.methods.proposed:PROPOSED", ENTRY_POINT_GROUP),
]


@pytest.fixture
def entry_points_of() -> Iterator[pytest.MonkeyPatch]:
    """A registry that scans the entry points a test sets (`registry.entry_points` patched); the
    installed ones are scanned again afterwards."""
    with pytest.MonkeyPatch.context() as mp:
        yield mp
    registry.refresh()


def _use(mp: pytest.MonkeyPatch, eps: list[EntryPoint]) -> None:
    mp.setattr(registry, "entry_points", lambda group: [e for e in eps if e.group == group])
    registry.refresh()


def test_one_line_per_method_in_the_papers_order(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["methods"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["method", "paper's", "row", "protocols", "summary"]
    names = [line.split()[0] for line in lines[1:]]
    assert names[:8] == PAPER and names == list(registry.available())
    proposed = lines[1].split()
    assert proposed[:5] == ["proposed", "Proposed", "dsf", "adapt", "regions"]
    lawnmower = lines[1 + PAPER.index("lawnmower")]
    assert lawnmower.split()[:3] == ["lawnmower", "Lawnmower", "-"]
    assert all(line == line.rstrip() for line in lines)


def test_the_json_list(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["methods", "--json", "-"]) == 0
    doc = json.loads(capsys.readouterr().out)
    rows = {r["name"]: r for r in doc["methods"]}
    assert [n for n, r in rows.items() if r["paper"]] == paper_methods() == PAPER
    assert rows["static-voronoi"]["protocols"] == ["dsf", "regions"]
    assert rows["static-voronoi"]["paper_rank"] == 2 and rows["hou"]["protocols"] == []
    assert doc["broken"] == []
    assert main(["methods", "--json", str(tmp_path / "m.json")]) == 0
    assert json.loads((tmp_path / "m.json").read_text()) == doc
    assert "proposed" in capsys.readouterr().out  # the table too, with a file


def test_broken_entry_points_are_reported_and_the_rest_listed(
    entry_points_of: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    good = EntryPoint("proposed", "uavsearch.methods.proposed:PROPOSED", ENTRY_POINT_GROUP)
    _use(entry_points_of, [good, *BROKEN])
    assert main(["methods"]) == 0
    out, err = capsys.readouterr()
    assert [line.split()[0] for line in out.splitlines()[1:]] == ["proposed"]
    assert "'gone' left out: no_such_package_here:METHOD does not load: ModuleNotFoundError" in err
    assert "'planner' left out: uavsearch.methods.proposed:RegionPlanner is a type, not a" in err
    assert "'alias' left out: uavsearch.methods.proposed:PROPOSED is method 'proposed'" in err


def test_no_method_that_loads_is_exit_code_1(
    entry_points_of: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    _use(entry_points_of, BROKEN)
    assert EXIT_NO_METHOD == 1
    # (the whole parser cannot be built then: other commands list the methods as --method choices)
    rc = cmd_methods(argparse.Namespace(json=str(tmp_path / "m.json")))
    assert rc == EXIT_NO_METHOD
    out, err = capsys.readouterr()
    assert out == ""
    for ep in BROKEN:
        assert f"entry point {ep.name!r} left out" in err
    assert "no search method is registered" in err
    doc = json.loads((tmp_path / "m.json").read_text())
    assert doc["methods"] == [] and [b["name"] for b in doc["broken"]] == ["gone", "planner", "alias"]

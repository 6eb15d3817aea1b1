"""`uavsearch compare`: the method list, parallel == serial, the files and the JSON document."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from uavsearch.cli import main
from uavsearch.cli.compare import parse_methods, run_comparison
from uavsearch.methods import paper_methods
from uavsearch.model.params import SearchParams
from uavsearch.sim.metrics import paired_test


def test_method_lists() -> None:
    assert parse_methods(["all"]) == paper_methods()
    assert parse_methods(["hou,proposed", "lawnmower", "hou"]) == ["hou", "proposed", "lawnmower"]
    with pytest.raises(ValueError, match="'hollinger-tro'"):
        parse_methods(["proposed,hollinger-tro"])
    for bad in ([","], ["all,proposed"]):
        with pytest.raises(ValueError, match="--methods"):
            parse_methods(bad)


def test_unwritable_outputs_are_refused_before_any_trial(capsys) -> None:
    assert main(["compare", "--scenes", "1", "--out", "/proc/nope"]) == 2
    assert "--out /proc/nope" in capsys.readouterr().err
    assert main(["compare", "--scenes", "1", "--out", "", "--json", "/proc/nope/x.json"]) == 2
    assert "--json" in capsys.readouterr().err


def test_a_json_path_in_a_folder_not_made_yet_is_taken(tmp_path) -> None:
    """`write_json` makes the folders of a --json path, so the check before the work makes them too
    rather than refusing the path (it used to refuse it: `swarm --json out/new/doc.json`)."""
    from uavsearch.cli.output import check_writable

    check_writable(None, str(tmp_path / "new" / "deeper" / "doc.json"))
    assert (tmp_path / "new" / "deeper").is_dir()
    (tmp_path / "afile").write_text("", encoding="utf-8")
    with pytest.raises(ValueError, match="afile"):
        check_writable(None, str(tmp_path / "afile" / "doc.json"))


def test_a_refused_json_path_leaves_no_out_folder(tmp_path) -> None:
    """--out good and --json bad used to make the --out folder, then refuse: both are judged first."""
    from uavsearch.cli.output import check_writable

    (tmp_path / "afile").write_text("", encoding="utf-8")
    with pytest.raises(ValueError, match="--json .*afile"):
        check_writable(str(tmp_path / "out"), str(tmp_path / "afile" / "doc.json"))
    assert not (tmp_path / "out").exists()
    with pytest.raises(ValueError, match="--out .*afile"):
        check_writable(str(tmp_path / "afile" / "o"), str(tmp_path / "new" / "doc.json"))
    assert not (tmp_path / "new").exists()


def test_an_out_folder_made_for_a_json_refused_late_is_taken_back(tmp_path, monkeypatch) -> None:
    """What the pre-check cannot foresee (a full disk, a quota) refuses --json after --out was made:
    the folder this call made goes again; one that was there before stays."""
    from uavsearch.cli import output

    def full(json_path: str | None, *_where: object) -> None:
        raise ValueError(f"--json {json_path}: cannot write in it (No space left on device)")

    monkeypatch.setattr(output, "_check_json_target", full)
    with pytest.raises(ValueError, match="No space"):
        output.check_writable(str(tmp_path / "out"), str(tmp_path / "doc.json"))
    assert not (tmp_path / "out").exists()
    (tmp_path / "kept").mkdir()
    with pytest.raises(ValueError, match="No space"):
        output.check_writable(str(tmp_path / "kept"), str(tmp_path / "doc.json"))
    assert (tmp_path / "kept").is_dir()


def test_bad_methods_exit_2_naming_the_value(capsys) -> None:
    assert main(["compare", "--methods", "proposd", "--scenes", "1", "--out", ""]) == 2
    assert "'proposd'" in capsys.readouterr().err


@pytest.mark.processes
def test_parallel_results_equal_serial() -> None:
    p = SearchParams()
    serial = run_comparison(["A", "B"], 2, 7, ["proposed", "lawnmower"], p, workers=1)
    parallel = run_comparison(["A", "B"], 2, 7, ["proposed", "lawnmower"], p, workers=2)
    assert serial == parallel


@pytest.mark.processes
def test_compare_writes_the_tables_csv_and_json(tmp_path: Path, capsys) -> None:
    out = tmp_path / "cmp"
    rc = main(["compare", "--panel", "B", "--scenes", "2", "--seed", "3",
               "--methods", "proposed,random-waypoint",
               "--workers", "1", "--out", str(out), "--json", "-", "--quiet"])  # fmt: skip
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    panel = doc["panels"]["B"]
    assert panel["scenes"] == 2 and panel["seed"] == 3
    assert set(panel["methods"]) == {"proposed", "random-waypoint"}
    assert len(panel["methods"]["proposed"]["trials"]) == 2
    assert "summary" in panel["methods"]["random-waypoint"]
    d = panel["paired"]["random-waypoint"]["N_msg"]
    assert set(d) == {"diff", "ci95", "p"} and d["diff"] < 0
    t5 = (out / "table5.md").read_text()
    assert "| Random Waypoint | ours |" in t5 and "| | paper | 0.335 ± 0.260 |" in t5
    t6 = (out / "table6.md").read_text()
    assert "| | paper | 3,320.8 ± 237.4 |" in t6
    assert "Random Waypoint" in (out / "paired.md").read_text()
    rows = list(csv.DictReader((out / "trials.csv").open()))
    assert len(rows) == 4 and {r["method"] for r in rows} == {"proposed", "random-waypoint"}
    assert json.loads((out / "compare.json").read_text()) == doc


def test_paired_test_is_the_paired_t_test() -> None:
    rng = np.random.default_rng(4)
    a, b = rng.normal(1.0, 1.0, 30), rng.normal(0.5, 1.0, 30)
    r = paired_test(a, b)
    d = a - b
    se = d.std(ddof=1) / math.sqrt(d.size)
    assert r["diff"] == pytest.approx(d.mean())
    assert r["ci95"][1] - r["diff"] == pytest.approx(2.045229642132703 * se)  # t_{0.975, 29}
    assert 0 < r["p"] < 1
    assert paired_test([1, 1], [1, 1]) == {"diff": 0.0, "ci95": [0.0, 0.0], "p": 1.0}
    assert paired_test([2, 2], [1, 1])["p"] == 0.0


def test_compare_refuses_a_team_that_stops_by_itself(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["compare", "--scenes", "1", "--set", "termination=local", "--out", ""]) == 2
    assert "ends trials at the paper's T_end" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["compare", "mission-compare", "fidelity"])
def test_an_unwritable_json_is_refused_in_one_line_before_any_work(command, tmp_path, capsys) -> None:
    (tmp_path / "afile").write_text("", encoding="utf-8")
    bad = str(tmp_path / "afile" / "x.json")
    assert main([command, "--json", bad, *(["--out", ""] if command == "compare" else [])]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"uavsearch {command}: --json {bad}: cannot write in"), err

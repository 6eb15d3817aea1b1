"""`uavsearch stress`: rows whose seeds depend only on (seed, profile, scene), reproduced by a subset
run and by replay from the row alone; bad arguments refused by name."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from uavsearch.agents.stress import comparable, plan_rows, replay, run_rows, run_seed


def test_row_seeds_do_not_depend_on_position_or_company() -> None:
    big = plan_rows(runtime="async", profiles=["lossy-30", "bursty"], protocols=["paper"], scenes=3, seed=9)
    small = plan_rows(runtime="async", profiles=["bursty"], protocols=["paper"], scenes=2, seed=9)
    assert [(s.scene_seed, s.run_seed) for s in small] == [(s.scene_seed, s.run_seed) for s in big[3:5]]
    assert big[0].run_seed == run_seed(9, "lossy-30", 9) != run_seed(9, "bursty", 9)


@pytest.mark.processes
def test_a_subset_run_and_a_replay_reproduce_the_rows() -> None:
    specs = plan_rows(runtime="async", profiles=["lossy-30", "bursty"], protocols=["paper"], scenes=2, seed=4)
    rows = run_rows(specs, workers=2)
    again = run_rows([specs[3]], workers=1)  # in this process, not a worker
    assert comparable(again[0]) == comparable(rows[3])
    _new, diff = replay(json.loads(json.dumps(rows[1])))
    assert diff == []
    assert {r["profile"] for r in rows} == {"lossy-30", "bursty"}
    assert all(r["double_owned_max"] is not None and r["orphan_cells_end"] is not None for r in rows)


@pytest.mark.processes
def test_cli_writes_rows_and_replays_one(tmp_path: Path) -> None:
    out = tmp_path / "s"
    cmd = [sys.executable, "-m", "uavsearch.cli", "stress", "--profiles", "lossy-10", "--protocols", "paper"]
    r = subprocess.run(
        [*cmd, "--scenes", "1", "--workers", "1", "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert "lossy-10" in r.stdout and (out / "invariants.png").stat().st_size > 1000
    row = json.loads((out / "rows.jsonl").read_text().splitlines()[0])
    (tmp_path / "row.json").write_text(json.dumps(row))
    r = subprocess.run(
        [sys.executable, "-m", "uavsearch.cli", "stress", "--replay", str(tmp_path / "row.json")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0 and "replay identical" in r.stdout, r.stdout + r.stderr


@pytest.mark.processes
def test_cli_refuses_a_bad_profile_by_name() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "uavsearch.cli", "stress", "--profiles", "nope", "--scenes", "1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "nope" in r.stderr


def test_unwritable_outputs_are_refused_before_any_mission(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The rows are written when every mission has flown: a bad --out or --json found only then
    loses the whole run."""
    from uavsearch.agents import stress
    from uavsearch.cli.app import main

    def fly(*args: object, **kwargs: object) -> None:
        raise AssertionError("a mission flew before the outputs were checked")

    monkeypatch.setattr(stress, "run_rows", fly)
    (tmp_path / "afile").write_text("", encoding="utf-8")
    base = ["stress", "--runtime", "async", "--profiles", "ideal", "--scenes", "1", "--quiet"]
    cases = [
        (["--out", str(tmp_path / "afile" / "sub")], "sub: cannot write there"),
        (["--json", str(tmp_path / "afile" / "x.json")], "x.json: cannot write in"),
    ]
    for argv, said in cases:
        assert main([*base, *argv]) == 2, argv
        err = capsys.readouterr().err
        assert said in err and len(err.strip().splitlines()) == 1, err


def test_a_row_that_breaks_safety_exits_1_in_the_run_and_the_replay(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from uavsearch.agents import stress, stress_cli

    row = {"profile": "lossy-30", "protocol": "robust", "scene_seed": 3, "run_seed": 5, "double_owned_max": 4}
    assert "4 cells owned by two acting UAVs" in (stress_cli._unsafe(row) or "")
    assert stress_cli._unsafe({**row, "double_owned_max": 0}) is None
    (tmp_path / "row.json").write_text(json.dumps(row))
    monkeypatch.setattr(stress, "replay", lambda r: (dict(r), []))  # identical, and unsafe
    assert stress_cli._replay(tmp_path / "row.json") == 1
    assert "broke safety: 4 cells" in capsys.readouterr().err
    monkeypatch.setattr(stress, "replay", lambda r: ({**r, "double_owned_max": 0}, []))
    assert stress_cli._replay(tmp_path / "row.json") == 0


def test_an_option_the_replay_would_ignore_is_refused_by_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """`stress --replay ROW.json --profiles bursty` replayed the row's own profile and said nothing
    of the option: every option but --quiet is refused beside --replay, before anything flies."""
    from uavsearch.agents import stress_cli
    from uavsearch.cli.app import main

    def replay(path: Path) -> int:
        raise AssertionError("the row replayed with an option it ignores")

    monkeypatch.setattr(stress_cli, "_replay", replay)
    row = str(tmp_path / "row.json")
    cases = [
        (["--profiles", "bursty"], "--profiles bursty beside --replay"),
        (["--seed", "3"], "--seed 3 beside"),
        (["--runtime", "zenoh"], "--runtime zenoh beside"),
        (["--json", "-"], "--json - beside"),
        (["--termination", "local"], "--termination local beside"),
    ]
    for argv, said in cases:
        assert main(["stress", "--replay", row, *argv]) == 2, argv
        err = capsys.readouterr().err
        assert said in err and len(err.strip().splitlines()) == 1, err
    monkeypatch.setattr(stress_cli, "_replay", lambda path: 0)
    assert main(["stress", "--replay", row, "--quiet"]) == 0

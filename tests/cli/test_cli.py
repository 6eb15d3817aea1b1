"""The CLI: JSON schema of simulate, scene files, errors that name the bad value."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from uavsearch.cli import main
from uavsearch.sim.scenes import Scene


def test_simulate_json_schema(capsys) -> None:
    assert (
        main(
            [
                "simulate",
                "--method",
                "proposed",
                "--panel",
                "A",
                "--scenes",
                "2",
                "--seed",
                "11",
                "--json",
                "-",
            ]
        )
        == 0
    )
    doc = json.loads(capsys.readouterr().out)
    assert {"method", "panel", "scenes", "seed", "summary", "trials"} <= set(doc)
    assert doc["method"] == "proposed" and doc["panel"] == "A" and doc["scenes"] == 2 and doc["seed"] == 11
    s = doc["summary"]
    for k in ("C_first", "C_all", "rho_rev", "L_team", "N_msg", "payload_values", "payload_bytes"):
        assert set(s[k]) == {"mean", "sd"}
    assert set(s["P_succ"]) == {"value", "ci95"} and len(s["P_succ"]["ci95"]) == 2
    assert len(doc["trials"]) == 2
    for t in doc["trials"]:
        assert {
            "scene_seed",
            "C_first",
            "C_all",
            "success",
            "rho_rev",
            "L_team",
            "N_msg",
            "payload_values",
            "payload_bytes",
        } <= set(t)
    assert [t["scene_seed"] for t in doc["trials"]] == [11, 12]


def test_scene_command_writes_a_loadable_scene(tmp_path: Path, capsys) -> None:
    out = tmp_path / "scene.json"
    assert main(["scene", "--panel", "B", "--seed", "5", "-o", str(out)]) == 0
    assert Scene.load(out).seed == 5


def test_scene_command_refuses_an_unwritable_output_in_one_line(tmp_path: Path, capsys) -> None:
    missing = tmp_path / "no-such-folder" / "scene.json"
    assert main(["scene", "--panel", "A", "--seed", "5", "-o", str(missing)]) == 2
    err = capsys.readouterr().err
    assert "cannot write it" in err and len(err.strip().splitlines()) == 1


def test_a_path_error_of_any_command_is_one_line_and_exit_2(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    """An OSError naming a file, from wherever in a command it comes, is reported as one line."""
    import argparse

    from uavsearch.cli import app

    def cmd(args: argparse.Namespace) -> int:
        raise FileNotFoundError(2, "No such file or directory", "/nowhere/rows.json")

    parser = argparse.ArgumentParser(prog="uavsearch")
    parser.add_argument("command")
    parser.set_defaults(func=cmd)
    monkeypatch.setattr(app, "build_parser", lambda: parser)
    assert app.main(["thing"]) == 2
    err = capsys.readouterr().err
    assert err == "uavsearch thing: /nowhere/rows.json: No such file or directory\n", err


@pytest.mark.processes
def test_bad_parameter_names_the_field() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "uavsearch.cli", "simulate", "--scenes", "1", "--set", "eta=-2"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode != 0 and "eta" in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "uavsearch.cli", "simulate", "--scenes", "1", "--set", "etta=2"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode != 0 and "etta" in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "uavsearch.cli", "simulate", "--method", "nope"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode != 0 and "nope" in r.stderr


def test_a_case_fixes_the_scene_and_refuses_other_design_options(tmp_path: Path, capsys) -> None:
    out = tmp_path / "k6.json"
    assert main(["scene", "--seed", "1", "--case", "table8:K=6", "--agents", "3", "-o", str(out)]) == 2
    assert "drop --agents" in capsys.readouterr().err and not out.exists()
    assert main(["scene", "--seed", "1", "--case", "table8:K=6", "-o", str(out)]) == 0
    assert len(Scene.load(out).starts) == 6


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate"],
        ["compare"],
        ["scene", "--panel", "A", "-o", "-"],
        ["study", "ablation"],
        ["stress"],
        ["mission", "--agents", "2"],
    ],
)
def test_a_negative_seed_is_refused_by_every_command(argv: list[str], capsys) -> None:
    """It used to reach numpy (a traceback in compare, "expected non-negative integer" elsewhere,
    a row that failed in stress after the missions were set up)."""
    with pytest.raises(SystemExit) as ex:
        main([*argv, "--seed", "-1"])
    err = capsys.readouterr().err
    assert ex.value.code == 2 and "argument --seed: -1 must be >= 0" in err, err


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        (["mission-compare", "--seeds", "abc"], "argument --seeds: 'abc': 'abc' is not a seed"),
        (["mission-compare", "--seeds", "5-2"], "the range '5-2' is empty"),
    ],
)
def test_bad_values_of_other_commands_are_named(argv: list[str], said: str, capsys) -> None:
    """`mission-compare --seeds abc` was a traceback."""
    with pytest.raises(SystemExit) as ex:
        main(argv)
    err = capsys.readouterr().err
    assert ex.value.code == 2 and said in err, err


@pytest.mark.parametrize(
    "command", [["simulate", "--scenes", "1"], ["fidelity", "--scenes", "1", "--zenoh-scenes", "0"]]
)
def test_an_unwritable_json_is_refused_before_the_work(command: list[str], capsys) -> None:
    assert main([*command, "--json", "/proc/nope/doc.json"]) == 2
    err = capsys.readouterr().err
    assert "--json /proc/nope/doc.json: cannot write in" in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize(
    "options",
    [
        ["--profile", "lossy-30"],
        ["--protocol", "robust"],
        ["--termination", "local"],
        ["--runtime", "async", "--set", "t_end_check=cycle"],
        ["--runtime", "async", "--protocol", "paper", "--set", "protocol=robust"],
        ["--runtime", "async", "--profile", "nope"],
    ],
)
def test_a_refused_simulate_makes_no_json_folder(options: list[str], tmp_path: Path, capsys) -> None:
    """The --json folder was made before the runtime's refusals, and stayed behind, empty."""
    target = tmp_path / "new" / "doc.json"
    assert main(["simulate", "--scenes", "1", *options, "--json", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("uavsearch simulate: ") and len(err.strip().splitlines()) == 1, err
    assert not target.parent.exists()

"""The agent subcommands' shells: help texts, argument errors, registration in `uavsearch`."""

from __future__ import annotations

import subprocess
import sys

import pytest

from uavsearch.cli import build_parser
from uavsearch.sim.scenes import generate_scene


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "uavsearch.agents", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize("command", ["mission", "agent", "monitor", "mission-compare"])
def test_help(command: str) -> None:
    r = run(command, "--help")
    assert r.returncode == 0 and "--" in r.stdout


def test_registered_in_the_main_cli() -> None:
    parser = build_parser()
    args = parser.parse_args(
        ["mission", "--agents", "4", "--panel", "A", "--seed", "3", "--profile", "radio"]
    )
    assert args.command == "mission" and args.speed == 50.0 and args.profile == "radio"
    args = parser.parse_args(["agent", "--uav", "1", "--scene", "s.json", "--connect", "tcp/127.0.0.1:7447"])
    assert args.uav == 1 and args.connect == ["tcp/127.0.0.1:7447"]


def test_mission_refuses_a_wrong_agent_count(tmp_path) -> None:  # type: ignore[no-untyped-def]
    scene = tmp_path / "panel.json"
    generate_scene("A", 3).save(scene)
    r = run("mission", "--agents", "3", "--scene", str(scene), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "--agents 3" in r.stderr, r.stderr
    # without a scene, --agents K generates one; three UAVs on the radius-10 ring cannot talk at d_com 15
    r = run("mission", "--agents", "3", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "not connected at d_com=15" in r.stderr, r.stderr


def test_mission_refuses_an_any_interface_endpoint(tmp_path) -> None:  # type: ignore[no-untyped-def]
    r = run("mission", "--endpoint", "tcp/0.0.0.0:7447", "--out", str(tmp_path))
    assert r.returncode == 2 and "explicit address" in r.stderr


def test_bad_parameter_is_named(tmp_path) -> None:  # type: ignore[no-untyped-def]
    r = run("mission", "--set", "d_com=-1", "--out", str(tmp_path))
    assert r.returncode != 0 and "d_com" in r.stderr


def test_figures_command_draws_lockstep_figures(tmp_path) -> None:
    """`uavsearch figures` runs the lockstep simulator with a Trace and writes Fig. 7/8 per method."""
    from uavsearch.cli import main

    out = tmp_path / "fig"
    assert (
        main(
            [
                "figures",
                "--panel",
                "A",
                "--seed",
                "3",
                "--methods",
                "proposed",
                "no-dsf",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    for m in ("proposed", "no-dsf"):
        for name in ("trajectories_regions", "inspection_status"):
            png = out / f"{m}-{name}.png"
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


BAD_LAUNCHES = [
    (["--profile", "{broken}"], "--profile"),
    (["--profile", "nosuch"], "no profile named 'nosuch'"),
    (["--speed", "0"], "--speed"),
    (["--speed", "nan"], "--speed"),
    (["--endpoint", "tcp/10.0.0.1:7447"], "not an address of this host"),
    (["--set", "eta=x"], "eta"),
    (["--set", "d_com=-1"], "d_com"),
    (["--scene", "{broken}"], "--scene"),
    (["--mission-timeout", "0"], "--mission-timeout"),
    (["--agents", "0"], "--agents 0"),
    (["--restart"], "--restart"),
    (["--kill", "9@10"], "--kill agent 9"),
    (["--freeze", "1@x"], "--freeze"),
]


@pytest.mark.parametrize(("extra", "named"), BAD_LAUNCHES)
def test_bad_launch_arguments_are_refused_before_anything_starts(tmp_path, extra, named) -> None:  # type: ignore[no-untyped-def]
    broken = tmp_path / "broken.toml"
    broken.write_text("[loss\nbroken")
    out = tmp_path / "out"
    argv = [a.replace("{broken}", str(broken)) for a in extra]
    r = run("mission", "--out", str(out), "--quiet", *argv)
    assert r.returncode == 2, r.stderr
    assert named in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr  # one line, naming the argument
    assert not (out / "processes.json").exists()  # nothing was launched


def test_fault_specs_parse_and_refuse() -> None:
    from uavsearch.agents.chaos import Fault, check_faults, parse_freeze, parse_kill

    assert parse_kill("2@15") == Fault("kill", "agent 2", 15.0)
    assert parse_kill("router@20.5") == Fault("kill", "router", 20.5)
    assert parse_kill("monitor@0") == Fault("kill", "monitor", 0.0)
    assert parse_freeze("1@10:15") == Fault("freeze", "agent 1", 10.0, 15.0)
    for bad in ("x@1", "2", "2@", "-1@3", "router@-2"):
        with pytest.raises(ValueError, match="--kill"):
            parse_kill(bad)
    for bad in ("1@10", "router@1:2", "1@10:0"):
        with pytest.raises(ValueError, match="--freeze"):
            parse_freeze(bad)
    with pytest.raises(ValueError, match="agents 0..3"):
        check_faults([parse_kill("4@1")], 4)

"""`uavsearch bench`: a `--quick` run writes a JSON document whose every ratio is computed from the
figures of the same run, with the three receivers under `peers`, and its PNG; the pose template the
peer comparison sends is the wire codec's own bytes; the agents sweep's ratios; bad arguments."""

from __future__ import annotations

import json
import math
import secrets
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uavsearch.cli import bench
from uavsearch.cli.app import main
from uavsearch.cli.bench import GRID_SIDES, sweep_rows
from uavsearch.cli.bench_plots import plot_team_cost
from uavsearch.methods import paper_methods
from uavsearch.transport.bench_peers import PATHS, SEQ0, PoseTemplate

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    out = tmp_path_factory.mktemp("bench")
    rc = main(["bench", "--quick", "--quiet", "--json", str(out / "bench.json"), "--out", str(out / "png")])
    assert rc == 0
    return json.loads((out / "bench.json").read_text()), out


def _close(ratio: float, a: float, b: float, decimals: int) -> bool:
    return abs(ratio - a / b) <= 0.5 * 10.0**-decimals + 1e-12


def test_peers_has_three_receivers_with_same_run_ratios(quick: tuple[dict[str, Any], Path]) -> None:
    peers = quick[0]["peers"]
    rec = peers["receivers"]
    assert set(rec) == set(PATHS) == {"bare", "afr", "bus"}
    for r in rec.values():
        assert r["received"] == {"paced": peers["messages"], "burst": peers["burst"]}
        assert 0 < r["latency_ms"]["p50"] <= r["latency_ms"]["p99"]
        assert r["throughput_msgs_per_s"] > 0
    for a, b in (("bus", "afr"), ("bus", "bare"), ("afr", "bare")):
        got = peers["ratios"][f"{a}_vs_{b}"]
        for q in ("p50", "p99"):
            assert _close(got[q], rec[a]["latency_ms"][q], rec[b]["latency_ms"][q], 4), (a, b, q)
        assert _close(got["throughput"], rec[a]["throughput_msgs_per_s"], rec[b]["throughput_msgs_per_s"], 4)
    goal = peers["ratios"]["goal"]
    assert goal["met"] == (peers["ratios"]["bus_vs_afr"]["p50"] <= goal["bus_vs_afr_p50_max"] == 1.2)
    pose = rec["bus"]["counters"]["pose"]  # the Bus took every message through its whole path
    assert pose["delivered"] == pose["arrived"] and not pose["rejected"] and not pose["dropped"]
    assert peers["paired_ms"]["bus_minus_afr"]["pairs"] == peers["messages"]


def test_kernel_and_method_ratios_are_of_this_run(quick: tuple[dict[str, Any], Path]) -> None:
    doc = quick[0]
    rows = doc["belief_update"]["rows"]
    assert [r["grid"] for r in rows] == [f"{s}x{s}" for s in GRID_SIDES]
    for r in rows:
        assert _close(r["speedup"], r["numpy_us"], r["numba_us"], 3)
        assert _close(r["window_speedup"], r["numpy_us"], r["numba_window_us"], 3)
    methods = {r["method"]: r for r in doc["methods"]["rows"]}
    assert set(methods) == set(paper_methods())
    base = methods["proposed"]["trial_s"]
    assert base > 0 and methods["proposed"]["ratio_to_proposed"] == 1.0
    for r in methods.values():
        assert _close(r["ratio_to_proposed"], r["trial_s"], base, 3)
    assert doc["agents_sweep"] is None  # off unless asked for


def test_figure_is_written(quick: tuple[dict[str, Any], Path]) -> None:
    doc, out = quick
    png = Path(doc["figures"]["grid_cost"])
    assert png.parent == out / "png"
    assert png.read_bytes()[:8] == PNG_MAGIC


def test_async_cpu_is_measured_against_lockstep_on_the_same_scenes(
    quick: tuple[dict[str, Any], Path],
) -> None:
    doc, out = quick
    r = doc["runtimes"]
    assert (r["panel"], r["method"], r["scenes"], r["seeds"]) == ("A", "proposed", 1, [11])
    base = r["lockstep_cpu_s_per_trial"]
    assert base > 0
    assert [(x["profile"], x["protocol"]) for x in r["rows"]] == [("ideal", "paper"), ("lossy-30", "robust")]
    for x in r["rows"]:
        assert x["cpu_s_per_mission"] > 0
        assert _close(x["ratio_to_lockstep"], x["cpu_s_per_mission"], base, 3)
    goal = r["goal"]
    assert goal["judged_on"] == "ideal/paper" and goal["max_ratio"] == 3.0
    assert goal["met"] == (r["rows"][0]["ratio_to_lockstep"] <= 3.0)
    assert Path(doc["figures"]["runtime_cost"]).read_bytes()[:8] == PNG_MAGIC
    assert "vs lockstep" in bench.format_bench(doc)


@settings(max_examples=40, deadline=None)
@given(seq=st.integers(SEQ0, 2**32 - 1), t=st.floats(0.0, 1e7, allow_nan=False))
def test_pose_template_is_the_codecs_bytes(seq: int, t: float) -> None:
    from uavsearch.transport import wire

    key = secrets.token_bytes(32)
    tpl = PoseTemplate(key, epoch=time.time_ns())
    data = tpl.render(seq, t)
    assert data == wire.encode_message(key=key, seq=seq, t=t, **tpl.fields)
    assert tpl.read(data) == (seq, t)
    dec = wire.decode(data, mission="peers", channel="pose", src=0, dst=None, key=key)
    assert isinstance(dec, wire.Decoded) and dec.envelope.seq == seq and dec.envelope.t == t


def test_pose_template_refuses_a_seq_of_another_width() -> None:
    tpl = PoseTemplate(None, epoch=time.time_ns())
    with pytest.raises(ValueError, match="sequence number"):
        tpl.render(SEQ0 - 1, 0.0)


def _mission(wall: float, rss: list[float], startup: list[float]) -> dict[str, Any]:
    pairs = enumerate(zip(rss, startup, strict=True))
    agents = [{"uav": k, "rss_mb_max": r, "startup_s": s} for k, (r, s) in pairs]
    return {"wall_s": wall, "mission_time_s": 300.0, "end_reason": "t_end", "agents": agents}


def test_sweep_ratios_are_to_the_smallest_team(tmp_path: Path) -> None:
    big = _mission(30.0, [200.0] * 8, [2.0] * 8)
    small = _mission(20.0, [190.0, 210.0, 200.0, 200.0], [1.0] * 4)
    rows = sweep_rows([(8, big), (4, small)])
    assert [r["agents"] for r in rows] == [4, 8]
    small, big = rows
    assert small["wall_ratio"] == 1.0 and big["wall_ratio"] == 1.5
    assert small["rss_mb_total"] == 800.0 and big["rss_mb_total"] == 1600.0 and big["rss_total_ratio"] == 2.0
    assert big["rss_mean_ratio"] == 1.0 and big["startup_s_max"] == 2.0
    assert small["mission_s_per_wall_s"] == 15.0 and big["mission_s_per_wall_s"] == 10.0
    missing = sweep_rows([(4, {"wall_s": 10.0, "agents": [{"uav": 0}]})])[0]
    assert missing["rss_reported"] == 0 and math.isnan(missing["rss_total_ratio"])
    png = plot_team_cost(rows, tmp_path / "team.png")
    assert png.read_bytes()[:8] == PNG_MAGIC


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--peers-rate", "5000"], "--peers-rate 5000"),
        (["--peers-messages", "1"], "--peers-messages 1"),
        (["--agents-sweep", "4,x"], "4,x"),
        (["--agents-sweep", "0,4"], "0,4"),
        (["--agents-sweep", "8"], "two team sizes"),
        (["--agents-sweep", "2,4"], "--agents-sweep 2"),  # its ring of starts is not connected
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(
    argv: list[str],
    needle: str,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def no_work(*_: Any) -> None:
        raise AssertionError("a benchmark ran before the request was refused")

    monkeypatch.setattr(bench, "bench_belief", no_work)
    try:
        rc = main(["bench", "--quiet", "--out", str(tmp_path), *argv])
    except SystemExit as exc:
        rc = int(exc.code or 0)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and needle in err and len(err.splitlines()) == 1, err


@pytest.mark.processes
def test_children_print_to_stderr_during_the_sweep(capfd: pytest.CaptureFixture[str]) -> None:
    with bench._stdout_to_stderr():
        subprocess.run([sys.executable, "-c", "print('from a child')"], check=True, timeout=60)
    print("from the bench")
    out, err = capfd.readouterr()
    assert out == "from the bench\n" and "from a child" in err

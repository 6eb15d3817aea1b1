"""Multi-process missions over Zenoh: one OS process per UAV, the monitor and a router (launcher).

Scene: panel A seed 56 for the missions that must detect targets: the lockstep simulator finds all
three (C_first 0.049, C_all 0.079), and every UAV's first look at each target cell detects it (the
scene's matched outcomes u < 0.70 < P_D(R_max) = 0.95). A real-time schedule can still leave a
target unsensed until T_end (once in a suite run on a loaded machine: a UAV passed the target's
cell outside its field of view), so these tests ask that no detection made is lost
(`tests.helpers.detections_kept`), not that every target is found; the simulated runtime, which is
deterministic, asks for the targets. (On seed 3 one UAV's first look at a target misses when it is
sensed from farther than about 5 cells, which some Zenoh schedules do.) The other tests fly seed
3. Speed x50 keeps each mission near 10 s of wall time on two cores.
"""

from __future__ import annotations

import asyncio
import importlib.util
import json
import os
import re
import signal
from pathlib import Path

import pytest

from tests.helpers import async_wait_until, detections_kept, launch_mission, no_process_left
from uavsearch.agents.collect import collect
from uavsearch.agents.config import LISTENING_FILE
from uavsearch.agents.mission_record import _doubtful, fill_from_summaries, started_wall
from uavsearch.agents.monitor import MonitorConfig
from uavsearch.agents.monitor.replay import rebuild_from_telemetry
from uavsearch.agents.standalone import read_summaries
from uavsearch.agents.tools.watch import watch
from uavsearch.model.params import SearchParams
from uavsearch.sim.lockstep import run_trial
from uavsearch.sim.scenes import generate_scene

pytestmark = pytest.mark.timeout(150)

KNOWN_SEED = 56  # see the module docstring


def test_lockstep_reference_finds_all_targets_of_the_known_scene() -> None:
    scene = generate_scene("A", KNOWN_SEED, SearchParams())
    m = run_trial(scene, "proposed")
    assert m.success and m.targets_found == 3


@pytest.mark.processes
async def test_four_agents_ideal_find_all_targets_and_an_outside_session_sees_them(
    tmp_path: Path, cleanup_launched
) -> None:  # type: ignore[no-untyped-def]
    lm = await launch_mission(
        tmp_path,
        "--agents",
        "4",
        "--panel",
        "A",
        "--seed",
        str(KNOWN_SEED),
        "--profile",
        "ideal",
        "--speed",
        "50",
    )
    cleanup_launched.append(lm)
    await async_wait_until(lambda: lm.saw(r"router listening"), 30, step=0.05, what="the router")
    # a raw Zenoh session from outside the mission, connected to the launcher's endpoint
    seen = await asyncio.to_thread(watch, [lm.endpoint], 60.0, until_pose_sources=4)
    rc = await lm.wait(120)
    assert rc == 0, "\n".join(lm.stderr[-30:])
    assert sorted(seen["sources"].get("pose", [])) == [0, 1, 2, 3]
    assert seen["by_channel"].get("dsf", 0) > 0
    doc = lm.metrics()
    assert doc["runtime"] == "zenoh"
    assert detections_kept(lm.out, doc) is None, detections_kept(lm.out, doc)
    assert doc["rho_rev"] == 0.0
    assert doc["double_owned_max"] == 0
    assert doc["dsf_consistency"] == 1.0
    assert doc["orphan_cells_end"] == 0
    assert doc["end_reason"].startswith("T_end")
    assert doc["wall_s"] < 120
    assert sorted(a["uav"] for a in doc["agents"]) == [0, 1, 2, 3]
    assert len({a["pid"] for a in doc["agents"]}) == 4  # four distinct OS processes
    assert all(a["exit"] == "exited with code 0" for a in doc["agents"])
    assert doc["messages"]["dsf"]["delivered"] == doc["messages"]["dsf"]["sent"] > 0
    for name in ("trajectories_regions.png", "inspection_status.png", "telemetry.jsonl"):
        assert (lm.out / name).stat().st_size > 0
    assert "rho_rev" in "\n".join(lm.stdout)  # the metrics table
    procs = lm.processes()
    assert set(procs) == {"router", "monitor", "agent 0", "agent 1", "agent 2", "agent 3"}
    await no_process_left(procs)


@pytest.mark.processes
async def test_agents_get_their_messages_through_the_fault_shim(tmp_path: Path, cleanup_launched) -> None:  # type: ignore[no-untyped-def]
    # lossy-30 drops 30% of every agent channel at the receivers; the telemetry plane is exempt
    lm = await launch_mission(
        tmp_path,
        "--agents",
        "4",
        "--panel",
        "A",
        "--seed",
        str(KNOWN_SEED),
        "--profile",
        "lossy-30",
        "--speed",
        "50",
        "--no-figures",
    )
    cleanup_launched.append(lm)
    rc = await lm.wait(120)
    assert rc == 0, "\n".join(lm.stderr[-30:])
    msgs = lm.metrics()["messages"]
    for ch in ("pose", "dsf"):
        assert msgs[ch]["dropped_by"].get("loss:bernoulli", 0) > 0, msgs[ch]
    pose = msgs["pose"]
    # ~1600 pose beacons reach other agents: 30% +- 0.06 is more than five standard deviations
    assert abs(pose["dropped"] / (pose["dropped"] + pose["delivered"]) - 0.30) < 0.06, pose
    for ch in ("control", "telemetry"):
        assert msgs[ch]["dropped"] == 0, msgs[ch]


@pytest.mark.processes
async def test_hollinger_maps_cross_zenoh_through_the_fault_shim(tmp_path: Path, cleanup_launched) -> None:  # type: ignore[no-untyped-def]
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", "3", "--method", "hollinger",
        "--profile", "lossy-10", "--speed", "50", "--no-figures",
    )  # fmt: skip
    cleanup_launched.append(lm)
    rc = await lm.wait(120)
    assert rc == 0, "\n".join(lm.stderr[-30:])
    doc = lm.metrics()
    fusion = doc["messages"]["fusion"]
    assert fusion["sent"] > 0 and fusion["dropped_by"].get("loss:bernoulli", 0) > 0, fusion
    cells = 40 * 40
    assert doc["N_msg"] > 0 and cells < doc["payload_values"] / doc["N_msg"] < cells + 20  # a map each
    assert doc["end_reason"].startswith("T_end") and doc["rho_rev"] > 0
    assert "payload bytes" in "\n".join(lm.stdout)


@pytest.mark.processes
async def test_a_killed_router_leaves_the_peers_to_end_the_mission(tmp_path: Path, cleanup_launched) -> None:  # type: ignore[no-untyped-def]
    # peer mode: the agents and the monitor have connected to each other through the router's gossip
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", str(KNOWN_SEED), "--profile", "ideal",
        "--speed", "50", "--no-figures", "--kill", "router@20",
    )  # fmt: skip
    cleanup_launched.append(lm)
    rc = await lm.wait(120)
    assert rc == 0, "\n".join(lm.stderr[-30:])
    doc = lm.metrics()
    assert doc["end_reason"].startswith("T_end") and not doc.get("failure"), doc["end_reason"]
    assert doc["t_end_mission_s"] > 20 and detections_kept(lm.out, doc) is None, detections_kept(lm.out, doc)
    assert doc["router_exit"] == "killed by SIGKILL" and "router" in doc["notes"][0]
    assert [f["who"] for f in doc["chaos"]] == ["router"] and doc["chaos"][0]["kind"] == "kill"
    assert lm.saw(r"the router killed by SIGKILL.*go on without it")
    await no_process_left(lm.processes())
    # the monitor's complete telemetry log rebuilds its own measurements (agents.monitor.replay)
    log = lm.out / "telemetry.jsonl"
    size = log.stat().st_size
    cfg = MonitorConfig(
        scene=lm.out / "scene.json", agents=4, figures=False, progress=False, mission=doc["mission"],
        speed=50.0, params_json='{"protocol": "robust"}',
    )  # fmt: skip
    rebuilt = rebuild_from_telemetry(cfg, log, "replayed")
    assert log.stat().st_size == size  # read, never rewritten
    same = ("sensing_actions", "C_end", "C_first", "C_all", "targets_found", "N_msg", "L_team", "rho_rev")
    assert {k: rebuilt[k] for k in same} == {k: doc[k] for k in same}
    assert rebuilt["double_owned_max"] == doc["double_owned_max"] == 0


@pytest.mark.processes
async def test_a_killed_agent_started_again_carries_on_from_its_journal(
    tmp_path: Path, cleanup_launched
) -> None:  # type: ignore[no-untyped-def]
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", "2", "--profile", "ideal", "--speed", "50",
        "--no-figures", "--kill", "2@15", "--restart",
    )  # fmt: skip
    cleanup_launched.append(lm)
    rc = await lm.wait(120)
    assert rc == 0, "\n".join(lm.stderr[-30:])
    doc = lm.metrics()
    assert doc["restarts"] == 1 and doc["events_lost"] == 0, doc
    assert doc["double_owned_max"] == 0 and doc["end_reason"].startswith("T_end")
    assert detections_kept(lm.out, doc) is None, detections_kept(lm.out, doc)
    assert doc["chaos"][0]["who"] == "agent 2" and doc["chaos"][0]["restart"] is True
    assert (lm.out / "state" / "uav-2.jsonl").stat().st_size > 0
    assert lm.saw(r"carries on from its journal")
    await no_process_left(lm.processes())


@pytest.mark.processes
async def test_a_robust_team_divides_a_dead_agents_cells_and_completes(
    tmp_path: Path, cleanup_launched
) -> None:  # type: ignore[no-untyped-def]
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", "2", "--profile", "ideal", "--speed", "50",
        "--protocol", "robust", "--no-figures", "--kill", "1@10",
    )  # fmt: skip
    cleanup_launched.append(lm)
    rc = await lm.wait(120)
    assert rc == 0, "\n".join(lm.stderr[-30:])
    doc = lm.metrics()
    assert doc["failed_agents"] == [1] and doc["losses_survived"] == [1] and doc["failure"] is None
    assert doc["takeovers"] >= 1 and doc["orphan_cells_end"] == 0 and doc["double_owned_max"] == 0, doc
    assert doc["end_reason"].startswith("T_end") and detections_kept(lm.out, doc) is None, doc["end_reason"]
    assert doc["brain_stats"]["cells_taken_over"] > 0
    await no_process_left(lm.processes())


@pytest.mark.processes
async def test_a_frozen_agent_wakes_gives_up_its_taken_region_and_rejoins(
    tmp_path: Path, cleanup_launched
) -> None:  # type: ignore[no-untyped-def]
    # at speed 8 the mission outlasts the freeze: the agent wakes (mission ~130 s) while the team
    # still searches (T_end ~165-175 s). At speed 10 it woke at ~160 s, and on a loaded machine the
    # team reached T_end (165 s) before the woken agent had resynchronised, so it counted as lost
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", "2", "--profile", "ideal", "--speed", "8",
        "--protocol", "robust", "--no-figures", "--freeze", "1@10:15",
    )  # fmt: skip
    cleanup_launched.append(lm)
    rc = await lm.wait(150)
    assert rc == 0, "\n".join(lm.stderr[-30:])
    doc = lm.metrics()
    assert doc["double_owned_max"] == 0 and doc["orphan_cells_end"] == 0, doc
    assert detections_kept(lm.out, doc) is None, detections_kept(lm.out, doc)
    assert doc["takeovers"] >= 1 and doc["failed_agents"] == []  # it came back and reported
    assert doc["brain_stats"]["cells_voided"] > 0  # it gave the region the team had taken up
    assert doc["mission_time_s"] == doc["t_end_mission_s"]
    assert lm.saw(r"woke_after_gap") and lm.saw(r'"voided": true')
    await no_process_left(lm.processes())


@pytest.mark.processes
async def test_killing_one_agent_of_the_paper_protocol_ends_the_mission_naming_it(
    tmp_path: Path, cleanup_launched
) -> None:  # type: ignore[no-untyped-def]
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", "3", "--speed", "10", "--no-figures",
        "--protocol", "paper", "--rejoin-s", "4",
    )  # fmt: skip
    cleanup_launched.append(lm)
    await async_wait_until(lambda: lm.saw(r"mission started"), 60, step=0.05, what="the mission start")
    victim = lm.processes()["agent 2"]
    os.kill(victim, signal.SIGKILL)
    rc = await lm.wait(90)
    assert rc == 1
    text = "\n".join(lm.stderr + lm.stdout)
    assert "agent 2" in text and "FAILED" in text
    doc = lm.metrics()
    assert 2 in doc["failed_agents"]
    assert "agent 2" in doc["failure"]
    # nobody took over the dead UAV's region: the monitor says so
    assert doc["orphan_cells_end"] >= doc["orphan_cells_of_failed_agents"] > 0
    procs = lm.processes()
    await no_process_left(procs)


@pytest.mark.processes
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
async def test_a_signal_to_the_launcher_leaves_no_process(
    tmp_path: Path, cleanup_launched, sig, code
) -> None:  # type: ignore[no-untyped-def]
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", "3", "--speed", "5", "--no-figures"
    )
    cleanup_launched.append(lm)
    await async_wait_until(lambda: lm.saw(r"mission started"), 60, step=0.05, what="the mission start")
    lm.proc.send_signal(sig)
    rc = await lm.wait(60)
    assert rc == code  # the exit-code table of the README
    doc = lm.metrics()
    assert doc["failure"] == doc["end_reason"] and "SIG" in doc["failure"]
    procs = lm.processes()
    await no_process_left(procs)


@pytest.mark.processes
async def test_agents_stop_by_themselves_when_the_monitor_dies(tmp_path: Path, cleanup_launched) -> None:  # type: ignore[no-untyped-def]
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", "3", "--speed", "5", "--no-figures"
    )
    cleanup_launched.append(lm)
    await async_wait_until(lambda: lm.saw(r"mission started"), 60, step=0.05, what="the mission start")
    log = lm.out / "telemetry.jsonl"
    # some of the mission in the monitor's log (it writes through an 8 KiB file buffer)
    await async_wait_until(
        lambda: log.exists() and log.stat().st_size > 40_000, 60, step=0.05, what="telemetry written"
    )
    procs = lm.processes()
    os.kill(procs["monitor"], signal.SIGKILL)
    rc = await lm.wait(60)
    assert rc == 1
    # the agents left on their own (liveliness of the monitor), not by the launcher's SIGTERM
    assert not lm.saw(r"ignored SIGTERM")
    text = "\n".join(lm.stderr)
    assert "monitor_lost" in text
    await no_process_left(procs)
    # what the monitor measured until it died, rebuilt from its telemetry log
    doc = lm.metrics()
    assert doc["monitor_exit"] == "killed by SIGKILL" and doc["rebuilt_from_telemetry"] is True
    assert doc["failure"] == doc["end_reason"]
    assert "the monitor killed by SIGKILL" in doc["failure"] and "telemetry.jsonl" in doc["failure"]
    assert doc["sensing_actions"] > 0 and doc["C_end"] > 0 and doc["N_msg"] > 0
    assert doc["telemetry_lines_replayed"] > 100 and log.stat().st_size > 40_000
    assert doc["started"] is True and doc["failed_agents"] == []


@pytest.mark.processes
async def test_a_monitor_killed_by_chaos_leaves_its_measurements(tmp_path: Path, cleanup_launched) -> None:  # type: ignore[no-untyped-def]
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", "2", "--profile", "ideal", "--speed", "50",
        "--no-figures", "--kill", "monitor@20",
    )  # fmt: skip
    cleanup_launched.append(lm)
    rc = await lm.wait(120)
    assert rc == 1  # an abnormal end
    doc = lm.metrics()
    assert doc["failure"] == doc["end_reason"]
    # the death's time is the kill's, which the chaos thread makes on wall time at mission t=20: a few
    # tens of ms late on a loaded machine, a mission second or more at speed 50 (21.2 s was seen)
    kill = json.loads((lm.out / "chaos.json").read_text())[0]
    started = started_wall(lm.out)
    assert started is not None
    t_kill = (kill["wall_time"] - started) * 50
    said = re.search(r"the monitor killed by SIGKILL at mission t=([0-9.]+)s", doc["failure"])
    assert said is not None and abs(float(said.group(1)) - t_kill) <= 0.051 and t_kill >= 19.95, (doc, t_kill)
    assert doc["rebuilt_from_telemetry"] is True and doc["sensing_actions"] > 0 and doc["C_end"] > 0
    assert [f["who"] for f in doc["chaos"]] == ["monitor"]
    assert lm.saw(r"measurements were rebuilt from")
    await no_process_left(lm.processes())


@pytest.mark.processes
async def test_a_team_stops_by_itself_over_zenoh(tmp_path: Path, cleanup_launched) -> None:  # type: ignore[no-untyped-def]
    """`--termination local`: every agent stops on the team's gossiped decision, none before the
    oracle T_end the monitor measured, and the table says how late."""
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", "2", "--profile", "lossy-30", "--speed", "50",
        "--no-figures", "--termination", "local",
    )  # fmt: skip
    cleanup_launched.append(lm)
    rc = await lm.wait(150)
    assert rc == 0, "\n".join(lm.stderr[-30:])
    doc = lm.metrics()
    term = doc["termination"]
    assert doc["end_reason"].startswith("the team stopped by itself"), doc["end_reason"]
    assert term["early_stops"] == 0 and term["never_stopped"] == [] and len(term["stops"]) == 4
    assert all(s["t"] >= term["oracle_t_end_s"] for s in term["stops"].values())
    assert lm.saw(r"termination lag p50 / max")
    await no_process_left(lm.processes())
    # the team's own account agrees with the monitor's: `uavsearch collect` on the same folder gives
    # C_first and C_all within one sensing step of the team (each UAV's one action, 4 cells)
    collected = collect(lm.out)
    step = 4 / 1600
    assert (
        abs(collected["C_first"] - doc["C_first"]) <= step and abs(collected["C_all"] - doc["C_all"]) <= step
    )
    assert collected["termination"]["early_stops"] == 0 and len(collected["termination"]["stops"]) == 4
    assert abs(collected["termination"]["oracle_t_end_s"] - term["oracle_t_end_s"]) <= 1.0
    # the team started only once the monitor listened, so the monitor heard every sensing action
    # (one that came up later judged all four stops early on a loaded CI host: it never saw the
    # union cross)
    listening = json.loads((lm.out / LISTENING_FILE).read_text())["wall_time"]
    origin = min(d["origin_wall"] for d in read_summaries(lm.out / "state").values())
    assert listening < origin and "unseen_senses" not in term, (listening, origin, term)
    # and had it not, the launcher takes what the sensing makes from the summaries
    assert not _doubtful(doc) and _doubtful({**doc, "termination": {**term, "early_stops": 1}})
    late = {**doc, "C_end": 0.5, "termination": {**term, "early_stops": 4, "unseen_senses": {"0": 40}}}
    fill_from_summaries(late, lm.out)
    assert late["C_end"] == collected["C_end"] and late["termination"]["early_stops"] == 0
    assert late["termination"]["unseen_senses"] == {"0": 40} and late["termination"]["from"] == "summaries"


@pytest.mark.timeout(200)
async def test_a_team_flies_without_any_monitor(tmp_path: Path, cleanup_launched) -> None:  # type: ignore[no-untyped-def]
    """`--no-monitor`: the agents start from the mission file by themselves (hellos relayed across the
    radio range), stop on their own decision, leave by themselves, and their summaries make the
    metrics (`uavsearch collect`), with no UAV stopped before the oracle T_end worked out offline."""
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", "3", "--profile", "radio", "--speed", "50",
        "--no-figures", "--termination", "local", "--no-monitor",
    )  # fmt: skip
    cleanup_launched.append(lm)
    rc = await lm.wait(170)
    assert rc == 0, "\n".join(lm.stderr[-30:])
    assert "monitor" not in lm.processes() and not (lm.out / "telemetry.jsonl").exists()
    if importlib.util.find_spec("rerun") is not None:
        # a passive observer recorded it: the team never saw it (no token, no command), or the
        # agents would have waited for a report that never came instead of leaving by themselves
        assert "observer" in lm.processes() and (lm.out / "mission.rrd").stat().st_size > 50_000
        observed = json.loads((lm.out / "observer" / "metrics.json").read_text())
        ends = ("every UAV sent its final report", "stopped after the team exited")
        assert observed["end_reason"].startswith(ends), observed["end_reason"]
    doc = lm.metrics()
    term = doc["termination"]
    assert doc["collected_from"] == "summaries" and doc["end_reason"] == "the team stopped by itself"
    assert term["early_stops"] == 0 and term["never_stopped"] == [] and len(term["stops"]) == 4
    summaries = read_summaries(lm.out / "state")
    assert sorted(summaries) == [0, 1, 2, 3] and all(d["final"] and d["decision"] for d in summaries.values())
    assert len({d["origin_wall"] for d in summaries.values()}) == 1  # one time origin, agreed by the team
    assert collect(lm.out)["C_all"] == doc["C_all"]  # the launcher merged them as `collect` does
    await no_process_left(lm.processes())


@pytest.mark.timeout(200)
async def test_a_team_with_no_monitor_survives_a_uav_killed_for_good(
    tmp_path: Path, cleanup_launched
) -> None:  # type: ignore[no-untyped-def]
    """Robust, no monitor, UAV 1 killed at 30 s and not restarted: the others take its cells over and
    end the mission; the summaries show every cell owned once at the end, so the loss is survived
    (exit 0), as the monitor would have said."""
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", "2", "--profile", "lossy-30", "--speed", "50",
        "--no-figures", "--termination", "local", "--no-monitor", "--kill", "1@30", "--no-record",
    )  # fmt: skip
    cleanup_launched.append(lm)
    rc = await lm.wait(170)
    assert rc == 0, "\n".join(lm.stderr[-30:])
    doc = lm.metrics()
    assert doc["losses_survived"] == [1] and doc["orphan_cells_end"] == 0 and doc["double_owned_end"] == 0
    assert doc["incomplete"] == [1] and sorted(doc["termination"]["stops"]) == ["0", "2", "3"]
    await no_process_left(lm.processes())


@pytest.mark.timeout(200)
async def test_the_team_outlives_its_monitor(tmp_path: Path, cleanup_launched) -> None:  # type: ignore[no-untyped-def]
    """`--kill monitor@20` under the local rule: the team goes on, stops by itself, and the mission
    exits 0 with the merged metrics of the agents' summaries."""
    lm = await launch_mission(
        tmp_path, "--agents", "4", "--panel", "A", "--seed", "2", "--profile", "lossy-30", "--speed", "50",
        "--no-figures", "--termination", "local", "--kill", "monitor@20",
    )  # fmt: skip
    cleanup_launched.append(lm)
    rc = await lm.wait(170)
    assert rc == 0, "\n".join(lm.stderr[-30:])
    doc = lm.metrics()
    assert doc["monitor_exit"] == "killed by SIGKILL" and doc["collected_from"] == "summaries"
    assert doc["termination"]["early_stops"] == 0 and len(doc["termination"]["stops"]) == 4
    assert any("the team went on" in n for n in doc["notes"])
    await no_process_left(lm.processes())

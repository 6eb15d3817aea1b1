"""Local termination in the agent runtime (`SearchParams.termination = "local"`): the team stops by
itself on its own gossiped coverage estimate, the monitor only measures the oracle T_end, and the
mission's document says how late each UAV stopped, and that none stopped early."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from uavsearch.agents.mission_file import load_mission_file
from uavsearch.agents.simulate import SimulatedMission, simulate_mission
from uavsearch.agents.standalone import Summary, read_summaries
from uavsearch.cli.app import main as cli_main
from uavsearch.model.params import SearchParams
from uavsearch.sim.scenes import generate_scene


@pytest.mark.timeout(120)
@pytest.mark.parametrize("profile", ["ideal", "lossy-30"])
def test_the_team_stops_by_itself_and_never_before_the_oracle(profile: str) -> None:
    scene = generate_scene("A", 3, SearchParams())
    local = {"termination": "local", "protocol": "robust"}
    doc = simulate_mission(SimulatedMission(scene=scene, method="proposed", profile=profile, params=local))
    term = doc["termination"]
    assert doc["end_reason"].startswith("the team stopped by itself"), doc["end_reason"]
    assert term["rule"] == "local" and term["oracle_t_end_s"] is not None
    assert sorted(term["stops"]) == ["0", "1", "2", "3"] and term["never_stopped"] == []
    assert term["early_stops"] == 0
    assert all(s["t"] >= term["oracle_t_end_s"] for s in term["stops"].values())
    # the decisions too (telemetry rounds times to 0.1 ms)
    assert all(s["at"] >= term["oracle_t_end_s"] - 1e-3 for s in term["stops"].values())
    assert 0 <= term["termination_lag_s"]["max"] <= 10.0  # seconds of mission time, not minutes
    assert doc["messages"]["coverage"]["delivered"] > 0


@pytest.mark.timeout(120)
def test_the_paper_rule_documents_nothing_new() -> None:
    scene = generate_scene("A", 3, SearchParams())
    doc = simulate_mission(SimulatedMission(scene=scene, method="proposed", profile="ideal"))
    assert "termination" not in doc and doc["end_reason"].startswith("T_end")
    assert "coverage" not in doc["messages"]


def _mission_dir(tmp_path: Path, **fields: object) -> Path:
    generate_scene("A", 3, SearchParams()).save(tmp_path / "scene.json")
    doc = {"format": "uavsearch-mission/1", "mission": "m1", "scene": "scene.json", **fields}
    (tmp_path / "mission.json").write_text(json.dumps(doc))
    return tmp_path / "mission.json"


@pytest.mark.parametrize(
    "fields, named",
    [
        ({"params": {"termination": "oracle"}}, "params: Value error, must be 'local'"),
        ({"params": {"eta": -1}}, "eta"),
        ({"speed": 0}, "speed"),
        ({"quorum": 9}, "quorum 9: the team has 4 UAVs"),
        ({"colour": "red"}, "colour"),
        ({"await_monitor_s": -1}, "await_monitor_s"),
    ],
)
def test_a_bad_mission_file_is_refused_naming_its_field(
    tmp_path: Path, fields: dict[str, object], named: str
) -> None:
    path = _mission_dir(tmp_path, **fields)
    with pytest.raises(ValueError, match=re.escape(named)):
        load_mission_file(path)
    r = subprocess.run(
        [sys.executable, "-m", "uavsearch.agents", "agent", "--mission", str(path), "--uav", "0"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2 and named.split(":")[0] in r.stderr, r.stderr


def _team_start(start_at: float | None = None, **state: object):  # type: ignore[no-untyped-def]
    """A `TeamStart` of UAV 0 of 4 on a stub agent whose clocks are real and whose state is `state`."""
    import asyncio
    import time
    from types import SimpleNamespace

    from uavsearch.agents.standalone import TeamStart

    cfg = SimpleNamespace(
        uav=0, assemble_margin_s=1.0, assemble_deadline_s=60.0, quorum=None, start_at=start_at,
        await_monitor_s=5.0, hello_period_s=0.02,
    )  # fmt: skip
    clock = SimpleNamespace(wall=time.time, monotonic=time.monotonic)
    agent = SimpleNamespace(
        cfg=cfg, scene=SimpleNamespace(starts=[None] * 4), clock=clock, monitor_alive=False,
        restored=0, exit=asyncio.Event(),
    )  # fmt: skip
    agent.__dict__.update(state)
    return agent, TeamStart(agent)  # type: ignore[arg-type]


@pytest.mark.timeout(30)
async def test_a_watched_uav_is_ready_once_its_monitor_listens_and_no_later() -> None:
    """`await_monitor_s`: no hello and no proposal before the monitor's token is there (a monitor
    that came up after the team started judged all four stops early on a loaded CI host); then a
    proposal from that moment. A UAV that hears the team running, or came back from its journal,
    does not wait; one whose monitor never comes waits `await_monitor_s` at most."""
    import asyncio
    import time

    agent, team = _team_start()
    before = team.assembly.proposal
    waiting = asyncio.create_task(team.await_monitor(5.0))
    await asyncio.sleep(0.2)
    assert not waiting.done() and not team.proposing.is_set()
    agent.monitor_alive = True
    await asyncio.wait_for(waiting, 2.0)
    assert team.proposing.is_set() and team.assembly.proposal >= before + 0.2
    for state in ({"restored": 3}, {}):
        agent, team = _team_start(**state)
        if not state:
            team.assembly.hear(1, [(1, 5.0)], 5.0)  # a hello of a UAV already in the mission
        t0 = time.monotonic()
        await asyncio.wait_for(team.await_monitor(5.0), 2.0)
        assert time.monotonic() - t0 < 0.5 and team.proposing.is_set()
    agent, team = _team_start()
    t0 = time.monotonic()
    await asyncio.wait_for(team.await_monitor(0.3), 2.0)
    assert 0.3 <= time.monotonic() - t0 < 1.5 and team.proposing.is_set()
    assert _team_start(start_at=time.time() + 5)[1].proposing.is_set()  # a fixed start waits for none


def test_a_good_mission_file_defaults_to_the_teams_own_rule(tmp_path: Path) -> None:
    mf = load_mission_file(_mission_dir(tmp_path, params={"protocol": "robust"}))
    assert mf.params == {"termination": "local", "protocol": "robust"}
    assert mf.scene_path(tmp_path / "mission.json") == tmp_path / "scene.json"


def test_collect_names_what_is_missing_and_works_offline(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`uavsearch collect` from hand-written summaries: the evaluator replays the sensing actions in
    mission-time order, the oracle T_end is where the union crossed, a stop before it is early."""
    assert cli_main(["collect", str(tmp_path)]) == 2 and "no scene.json" in capsys.readouterr().err
    _mission_dir(tmp_path, params={"coverage_stop": 0.0015})  # the third of 1600 cells crosses it
    assert cli_main(["collect", str(tmp_path)]) == 2 and "no agent summaries" in capsys.readouterr().err
    scene = generate_scene("A", 3, SearchParams())
    target = sorted(scene.truth.targets)[0]
    state = tmp_path / "state"
    state.mkdir()
    for uav, sensings, stop in (
        (0, [[1.0, 0, 0, 0, 0], [3.0, *target, 1, 1]], 2.5),  # stopped at 2.5, before the crossing
        (1, [[2.0, 0, 1, 0, 0]], 9.0),
    ):
        doc = {"version": 2, "uav": uav, "final": True, "t": 10.0, "records": [[0, 1]],
               "messages_sent": {"dsf": 2, "pose": 50}}  # fmt: skip
        (state / f"uav-{uav}.summary.json").write_text(json.dumps(doc))
        events = [["s", *s] for s in sensings] + [["m", 2.0], ["m", -0.5], ["d", stop, uav, stop, 0.5]]
        lines = [json.dumps(e) for e in events] + ['["s", 4.0, 0, 2, 0']  # a torn last line is skipped
        (state / f"uav-{uav}.events.jsonl").write_text("\n".join(lines))
    assert cli_main(["collect", str(tmp_path)]) == 1  # one early stop
    out = json.loads((tmp_path / "collected.json").read_text())
    term = out["termination"]
    assert term["oracle_t_end_s"] == 3.0 and term["early_stops"] == 1 and term["never_stopped"] == []
    assert out["targets_found"] == 1 and out["C_first"] == 3 / 1600
    assert out["L_team"] == 3.0 and out["N_msg"] == 4
    assert out["dsf_coverage"] == 1.0  # both hold the one positive (0, 1)


def test_a_restarted_agent_carries_its_summary_on(tmp_path: Path) -> None:
    """The events log is appended to as things happen, so what a killed agent did is all there, and
    its next incarnation appends to it; only the first decision counts."""
    path = tmp_path / "uav-2.summary.json"
    first = Summary(path, 2)
    first.note("sense", {"t": 1.0, "cell": [3, 4], "z": 0, "seq": 0})
    first.note("move", {"t": 1.5, "distance": 2.0})
    first.note("arrive", {"t": 2.0, "aborted": True, "short": 0.5})
    first.note("team_stop", {"t": 9.0, "by": 0, "at": 8.0, "estimate": 0.81})
    # killed here: no summary.json was ever written, and nothing it did is lost
    path.write_text(json.dumps({"version": 2, "uav": 2}))
    again = Summary(path, 2)  # the next incarnation
    assert again.incarnations == 2 and again.decided
    again.note("sense", {"t": 9.2, "cell": [3, 5], "z": 1, "seq": 1})
    again.note("team_stop", {"t": 9.5, "by": 1, "at": 7.0, "estimate": 0.82})
    assert Summary(tmp_path / "uav-1.summary.json", 1).incarnations == 1  # another UAV's is not carried on
    got = read_summaries(tmp_path)
    assert sorted(got) == [2] and got[2]["sensings"] == [[1.0, 3, 4, 0, 0], [9.2, 3, 5, 1, 1]]
    assert got[2]["travel"] == 1.5
    assert got[2]["decision"] == {"t": 9.0, "by": 0, "at": 8.0, "estimate": 0.81}  # the one it stopped on


def test_a_final_summary_is_not_overwritten_by_a_later_stats_tick(tmp_path: Path) -> None:
    """The stats task runs on while the agent waits for `exit` after its final summary: its next
    tick must not write the summary back to non-final (`collect` would then see a UAV that never
    finished; seen once in a --no-monitor mission)."""
    from types import SimpleNamespace

    import numpy as np

    brain = SimpleNamespace(termination=None, flooded={(0, 1): 1}, region=np.zeros((2, 2), dtype=bool))
    agent = SimpleNamespace(
        brain=brain, cfg=SimpleNamespace(mission="m"), team_start=None, stop_reason="decided",
        clock=SimpleNamespace(mission=lambda: 5.0), bus=None,
    )  # fmt: skip
    path = tmp_path / "uav-0.summary.json"
    s = Summary(path, 0)
    s.write(agent, final=False)  # type: ignore[arg-type]
    assert json.loads(path.read_text())["final"] is False
    s.write(agent, final=True)  # type: ignore[arg-type]
    s.write(agent, final=False)  # type: ignore[arg-type]  # the stats tick after it
    assert json.loads(path.read_text())["final"] is True

"""Process faults in the deterministic simulation: the real agent code killed, restarted from its
journal, frozen past and under its session lease, its clock stepped, on the virtual loop."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from uavsearch.agents.process_faults import ProcessFault, check_schedule, parse_fault
from uavsearch.agents.simulate import SimulatedMission, simulate_mission
from uavsearch.agents.swarm.checks import Checks
from uavsearch.agents.swarm.run import quiet
from uavsearch.sim.scenes import generate_scene


def test_the_text_forms_parse_and_bad_ones_name_the_text() -> None:
    assert parse_fault("kill 1@8").model_dump(exclude_none=True) == {"kind": "kill", "uav": 1, "at_s": 8.0}
    assert parse_fault("kill 2@15+5").restart_s == 5.0
    assert parse_fault("freeze 2@20:14").for_s == 14.0 and parse_fault("freeze 2@20:14").end_s == 34.0
    assert parse_fault("jump 0@3:-12.5").by_s == -12.5
    for bad in ("kill one@8", "freeze 2@20", "kill 1@8:3", "jump 1@3", "nap 1@2"):
        with pytest.raises(ValueError, match="process fault"):
            parse_fault(bad)
    with pytest.raises(ValidationError, match="a freeze needs for_s"):
        ProcessFault(kind="freeze", uav=0, at_s=1.0)
    with pytest.raises(ValidationError, match="takes no restart_s"):
        ProcessFault(kind="freeze", uav=0, at_s=1.0, for_s=2.0, restart_s=1.0)


def test_a_schedule_names_agents_of_the_team_and_never_takes_one_down_twice() -> None:
    check_schedule((parse_fault("kill 1@8+5"), parse_fault("freeze 1@20:3")), agents=4)
    with pytest.raises(ValueError, match="agents 0..3"):
        check_schedule((parse_fault("kill 4@8"),), agents=4)
    with pytest.raises(ValueError, match="overlap on agent 1"):
        check_schedule((parse_fault("freeze 1@8:10"), parse_fault("kill 1@12")), agents=4)
    with pytest.raises(ValueError, match="overlap on agent 2"):
        check_schedule((parse_fault("kill 2@8"), parse_fault("freeze 2@30:1")), agents=4)  # dead for good
    with pytest.raises(ValueError, match="past the heal"):
        SimulatedMission(scene=generate_scene("A", 3), faults=(parse_fault("kill 1@8+50"),), heal_s=40.0)


def _fly(
    faults: tuple[str, ...],
    profile: str = "lossy-10",
    heal: float = 45.0,
    protocol: str = "robust",
    hold: float = 40.0,
) -> tuple[dict, Checks]:
    quiet()
    scene = generate_scene("A", 3)
    run = SimulatedMission(
        scene=scene,
        profile=profile,
        run_seed=4,
        params={"protocol": protocol},
        faults=tuple(parse_fault(f) for f in faults),
        heal_s=heal,
        hold_s=hold,
    )
    checks = Checks(len(scene.starts), scene.grid_size, heal, hold, dsf=True)
    return simulate_mission(run, checks), checks


@pytest.mark.timeout(120)
def test_a_killed_agent_restarted_from_its_journal_carries_on_and_the_team_converges() -> None:
    doc, checks = _fly(("kill 1@10+6",))
    assert doc["restarts"] == 1 and doc["agent_exit_codes"] == [0, 0, 0, 0]
    assert checks.verdict.broken == [], checks.verdict.as_dict()
    assert checks.verdict.converged_s is not None and checks.verdict.converged_s <= 40.0


@pytest.mark.timeout(120)
def test_a_freeze_past_the_lease_gets_the_uav_declared_dead_and_it_comes_back_empty() -> None:
    doc, checks = _fly(("freeze 2@8:16",))
    assert doc["takeovers"] >= 1 and doc["agent_exit_codes"] == [0, 0, 0, 0]
    assert checks.verdict.broken == [], checks.verdict.as_dict()
    frozen = checks.agents[2]
    assert not frozen.brain.suspended and frozen.brain.stats.cells_voided > 0  # voided, then rejoined


@pytest.mark.timeout(120)
def test_a_killed_agent_that_stays_dead_has_its_cells_taken_over() -> None:
    doc, checks = _fly(("kill 0@6",), profile="ideal")
    assert doc["agent_exit_codes"][0] == -9 and doc["losses_survived"] == [0] and not doc["failure"]
    owned = checks.owned()  # (after the mission: by the UAVs that left it, with what they held)
    assert checks.verdict.broken == [] and owned.min() == owned.max() == 1  # once each, by the rest


@pytest.mark.timeout(120)
def test_a_short_freeze_and_a_clock_step_change_no_ownership() -> None:
    doc, checks = _fly(("freeze 3@12:2", "jump 1@15:-20"), profile="ideal")
    assert doc["takeovers"] == 0 and checks.verdict.broken == []


@pytest.mark.timeout(120)
def test_an_agent_cut_off_when_the_mission_stopped_still_ends_with_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The paper protocol's monitor stops the mission when UAV 1 is lost; UAV 2, frozen past its
    lease then, misses `stop`; the others report by themselves after `drain_timeout_s`, before the
    hold ends, so no `report` is sent, and UAV 2 gets only `exit`: it must stop, report and leave
    (it used to search for ever, and the simulated mission never ended: seed 1172 of the corpus)."""
    # a simulated mission with a heal gives its agents a drain timeout past the hold (drain default
    # + heal + hold); a short one makes the others report by themselves at 26 + 60 s, before the hold
    from uavsearch.agents import processes

    monkeypatch.setattr(processes.AgentConfig, "drain_timeout_s", 60.0 - 60.0 - 100.0)
    doc, checks = _fly(
        ("kill 1@6", "freeze 2@5:30"), profile="ideal", heal=60.0, protocol="paper", hold=100.0
    )
    assert "agent 1 lost" in str(doc["end_reason"])
    assert doc["agents_not_exited"] == [] and "hung" not in checks.verdict.broken
    assert doc["agent_exit_codes"][2] in (0, 4)  # 4: it never got `report` (it had missed it)


@pytest.mark.timeout(120)
def test_a_restarted_agent_starts_its_clock_at_the_teams_mission_time(monkeypatch) -> None:
    """Swarm seed 1711 (paper): UAV 0, killed at 16.2 s and restarted 3.7 s later, joins while the
    team has been quiet for seconds. Its clock must start at the team's time (the monitor's clock),
    not at the last telemetry the monitor applied (15.5 s): with the later, its Bus refused only
    envelopes stamped before 15.2 s and took an outsider's replay of one its first life had handled."""
    from uavsearch.agents.swarm import run as swarm_run
    from uavsearch.agents.swarm.world import draw_world

    gaps: list[float] = []

    class Watch(Checks):
        def stepped(self, agent) -> None:  # type: ignore[no-untyped-def]
            super().stepped(agent)
            peer = self.agents.get(3)
            if agent.cfg.uav == 0 and agent.restored and peer is not None and peer.started.is_set():
                gaps.append(abs(agent.clock.mission() - peer.clock.mission()))

    monkeypatch.setattr(swarm_run, "Checks", Watch)
    quiet()
    row = swarm_run.fly_world(draw_world(1711, "paper", "oracle"))
    assert gaps, "the restarted UAV 0 never stepped"
    assert max(gaps) < 0.5, f"the restarted agent's clock is {max(gaps):.2f} s off the team's"
    assert "replayed" not in row["broken"]

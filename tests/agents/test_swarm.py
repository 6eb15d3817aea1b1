"""`uavsearch swarm`: worlds drawn from a seed alone, checks that bite, the corpus of failing seeds
replayed bit for bit, a fresh campaign of 100 seeds with nothing broken, and the minimizer."""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from uavsearch.agents.process_faults import parse_fault
from uavsearch.agents.swarm import corpus
from uavsearch.agents.swarm.campaign import plan, run_campaign, summarize, summary_table
from uavsearch.agents.swarm.checks import Checks
from uavsearch.agents.swarm.minimize import candidates, minimize, profile_toml
from uavsearch.agents.swarm.world import draw_world, max_down
from uavsearch.cli import main
from uavsearch.transport.faults import parse_profile

CORPUS = Path(__file__).parent / "swarm_corpus"
FRESH = 100  # fresh seeds per `make test` run


# -- worlds --------------------------------------------------------------------------------------------
def test_a_world_is_drawn_from_its_seed_alone() -> None:
    a, b = draw_world(1234), draw_world(1234)
    assert a.model_dump_json() == b.model_dump_json()
    assert draw_world(1235).model_dump_json() != a.model_dump_json()
    paper = draw_world(1234, "paper")
    assert paper.model_copy(update={"protocol": "robust"}) == a  # the same world for both protocols


def test_the_worlds_hold_every_fault_kind_and_keep_one_uav_up() -> None:
    worlds = [draw_world(s) for s in range(120)]
    kinds = {k for w in worlds for k in w.kinds()}
    assert {"kill", "kill_restart", "short_freeze", "long_freeze", "clock_jump", "outsider", "partition",
            "loss", "loss_bursts", "heavy_tail_delay", "reorder", "duplicate", "corrupt", "rate_limit",
            "radio", "concurrent_faults"} <= kinds  # fmt: skip
    assert sum(bool(w.faults) for w in worlds) >= len(worlds) // 3
    for w in worlds:
        assert max_down(w.faults) < len(w.scene.build().starts)
        assert all(f.end_s <= w.heal_s for f in w.faults)
        assert not w.attack or w.mission_key  # an outsider meets a keyed mission


# -- the checks bite ----------------------------------------------------------------------------------
def _fake(uav: int, region: np.ndarray, suspended: bool = False) -> Any:
    brain = SimpleNamespace(
        region=region, suspended=suspended, robust=True, records={}, flooded={}, neighbours={}
    )
    watch = SimpleNamespace(last_look=None, freeze_gap_s=5.0)
    clock = SimpleNamespace(monotonic=lambda: 0.0, mission=lambda: 1.0)
    return SimpleNamespace(cfg=SimpleNamespace(uav=uav), brain=brain, watch=watch, clock=clock)


def test_two_acting_owners_of_a_cell_break_safety_and_a_suspended_one_does_not() -> None:
    region = np.zeros((4, 4), dtype=bool)
    region[0, :2] = True
    checks = Checks(2, (4, 4), heal_s=None, bound_s=10.0, dsf=True)
    a, b = _fake(0, region), _fake(1, region.copy(), suspended=True)
    checks.joined(0, a, restarted=False)
    checks.joined(1, b, restarted=False)
    assert checks.verdict.broken == []  # b resynchronises: it does not act on its cells
    b.brain.suspended = False
    checks.stepped(b)
    assert checks.verdict.broken == ["double_ownership"] and checks.verdict.double_owned_max == 2


def test_a_uav_that_left_the_mission_owns_nothing_any_more() -> None:
    # swarm seed 21981: a peer took the cells of a UAV whose run had returned (it exited at the
    # end); the checks counted the one that had left as the cells' second owner
    region = np.ones((4, 4), dtype=bool)
    checks = Checks(2, (4, 4), heal_s=None, bound_s=10.0, dsf=True)
    a, b = _fake(0, region.copy()), _fake(1, np.zeros((4, 4), dtype=bool))
    checks.joined(0, a, restarted=False)
    checks.joined(1, b, restarted=False)
    checks.exited(0, a)
    b.brain.region = region.copy()
    checks.stepped(b)
    assert checks.verdict.broken == []
    checks.exited(1, _fake(1, region))  # an incarnation that is not the one watched changes nothing
    assert checks.held.keys() == {1}
    # and for liveness what it held when it left stays owned (a team that ends its own mission
    # leaves one UAV after the other)
    alone = Checks(2, (4, 4), heal_s=0.0, bound_s=10.0, dsf=False)
    c, d = _fake(0, region.copy()), _fake(1, np.zeros((4, 4), dtype=bool))
    alone.joined(0, c, restarted=False)
    alone.joined(1, d, restarted=False)
    alone.exited(0, c)
    assert "orphaned" not in alone._liveness_problems()


def test_forged_replayed_and_lost_records_are_caught() -> None:
    checks = Checks(2, (4, 4), heal_s=None, bound_s=10.0, dsf=True)
    a = _fake(0, np.zeros((4, 4), dtype=bool))
    checks.joined(0, a, restarted=False)
    body = SimpleNamespace(kind="dsf", dst=0, src=1, broadcast=False, to_wire=lambda: {"h": 1, "r": []})
    msg = SimpleNamespace(src=1, body=body, epoch=1, channel="dsf", seq=7)
    checks.handling(a, msg)
    assert checks.verdict.broken == ["forged"]  # nobody sent it
    checks.sent(a, body)
    checks.handling(a, msg)
    assert checks.verdict.counts["forged"] == 1 and checks.verdict.counts["replayed"] == 1
    a.brain.records = {(0, 1): object(), (0, 2): object()}
    checks.faulted(parse_fault("kill 0@5+3"), "kill", 5.0)
    checks.joined(0, _fake(0, np.zeros((4, 4), dtype=bool)), restarted=True)
    assert "record_lost" in checks.verdict.broken


def test_a_stop_before_the_union_crossed_and_a_uav_that_never_stopped_are_caught() -> None:
    """Local termination (`swarm --termination local`): a UAV that holds a stop decision while the
    team-wide union of what every agent sensed is at or under coverage_stop stopped early; a live
    UAV with no decision when the final reports are asked for never stopped."""
    checks = Checks(2, (4, 4), heal_s=0.0, bound_s=10.0, dsf=False, coverage_stop=0.5)
    top = np.zeros((4, 4), dtype=bool)
    top[:2] = True
    a, b = _fake(0, top), _fake(1, ~top)  # every cell owned once: only the stops are judged
    for agent in (a, b):
        agent.brain.inspected = np.zeros((4, 4), dtype=bool)
        agent.brain.termination = SimpleNamespace(stop=None)
        checks.joined(agent.cfg.uav, agent, restarted=False)
    a.brain.inspected[:2, :] = True  # 8 of 16 cells: not over 0.5
    a.brain.termination.stop = SimpleNamespace(by=0)
    checks.stepped(a)
    assert checks.verdict.broken == ["early_stop"]
    b.brain.inspected[2, 0] = True  # 9 of 16: over it, so b's stop is in time
    b.brain.termination.stop = SimpleNamespace(by=0)
    checks.stepped(b)
    assert checks.verdict.counts["early_stop"] == 1
    late = Checks(2, (4, 4), heal_s=0.0, bound_s=10.0, dsf=False, coverage_stop=0.5)
    for agent in (a, b):
        late.joined(agent.cfg.uav, agent, restarted=False)
    late.stepped(b)
    late.reporting(20.0)
    assert late.verdict.broken == ["never_stopped"] and late.verdict.examples["never_stopped"][0]["uavs"] == [
        0
    ]


@pytest.mark.timeout(200)
def test_the_team_that_ends_its_own_missions_holds_every_invariant() -> None:
    """`--termination local` on a few seeds with kills, freezes, partitions and an outsider: no
    early stop, every live UAV stopped, and the robust protocol's invariants still hold."""
    rows = run_campaign(plan(6, 20, ["robust"], "local"), workers=1, cluster=None)
    assert [r["broken"] for r in rows] == [[]] * 6, [
        (r["seed"], r["broken"], r.get("examples")) for r in rows
    ]
    assert all(r["termination"] == "local" for r in rows)


# -- the corpus ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("path", sorted(CORPUS.glob("*.json")), ids=lambda p: p.stem)
def test_the_corpus_replays(path: Path) -> None:
    """Robust seeds the swarm found failing hold every invariant now; the paper protocol's still
    break what they broke, bit for bit."""
    ((_, e),) = [(p, x) for p, x in corpus.load(CORPUS) if p == path]
    row, problems = corpus.replay(e)
    assert not problems, f"{path.name}: {problems}; replay: uavsearch swarm --world {path}"


def test_the_corpus_holds_found_failures_of_both_protocols() -> None:
    entries = [e for _, e in corpus.load(CORPUS)]
    assert {e["protocol"] for e in entries} == {"robust", "paper"}
    assert all(e["broke_when_found"] and e["found"] for e in entries)
    assert {"double_ownership", "replayed"} <= {k for e in entries for k in e["broke_when_found"]}


# -- fresh seeds --------------------------------------------------------------------------------------
@pytest.mark.processes
@pytest.mark.timeout(400)
def test_a_fresh_campaign_breaks_nothing() -> None:
    """100 seeds not seen before (a new start each run; UAVSEARCH_SWARM_FROM fixes it), on two
    worker processes: the robust protocol holds every invariant."""
    start = int(os.environ.get("UAVSEARCH_SWARM_FROM") or 10_000 + secrets.randbelow(10**9))
    print(f"fresh swarm seeds {start}..{start + FRESH - 1} (UAVSEARCH_SWARM_FROM={start} replays them)")
    rows = run_campaign(plan(FRESH, start, ["robust"]), workers=2, cluster=None)
    broken = [r for r in rows if r["broken"]]
    replays = "; ".join(f"uavsearch swarm --replay {r['seed']}  # {r['broken']}" for r in broken)
    assert not broken, replays
    summary = summarize(rows)
    assert summary["robust"]["seeds"] == FRESH and "double_ownership" in summary_table(summary)


# -- the command and the minimizer -------------------------------------------------------------------
def test_a_campaign_keeps_each_row_as_its_seed_finishes(tmp_path: Path) -> None:
    out = tmp_path / "camp"
    assert main(["swarm", "--seeds", "2", "--from", "3", "--workers", "1", "--out", str(out), "--quiet"]) == 0
    flown = [json.loads(line) for line in (out / "flown.jsonl").read_text().splitlines()]
    ordered = [json.loads(line) for line in (out / "rows-robust.jsonl").read_text().splitlines()]
    assert sorted(r["seed"] for r in flown) == [3, 4] and sorted(flown, key=lambda r: r["seed"]) == ordered


def test_the_command_refuses_bad_arguments_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["swarm", "--seeds", "2", "--protocols", "sturdy"]) == 2
    assert "--protocols 'sturdy'" in capsys.readouterr().err
    assert main(["swarm", "--world", "/nonexistent.json"]) == 2
    capsys.readouterr()


def test_bad_files_and_seeds_are_named_before_anything_flies(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "bad.json").write_text('{"seed":', encoding="utf-8")
    (tmp_path / "afile").write_text("", encoding="utf-8")
    cases = [
        (["--world", str(tmp_path / "bad.json")], "bad.json: not a saved world"),
        (["--seeds", "3", "--out", str(tmp_path / "afile")], "afile: exists and is not a folder"),
        (["--seeds", "3", "--out", str(tmp_path / "afile" / "sub")], "sub: cannot write there"),
        (["--seeds", "3", "--json", str(tmp_path / "afile" / "x.json")], "x.json: cannot write in"),
        (["--seeds", "2", "--protocols", "sturdy", "--out", str(tmp_path / "made")], "'sturdy'"),
    ]
    for argv, said in cases:
        assert main(["swarm", *argv]) == 2
        err = capsys.readouterr().err
        assert said in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "made").exists()  # a refused campaign makes no folder
    for argv in (["--replay", "-1"], ["--seeds", "1", "--from", "-1"]):
        with pytest.raises(SystemExit) as ex:
            main(["swarm", *argv])
        assert ex.value.code == 2 and "must be >= 0" in capsys.readouterr().err


def test_a_campaigns_options_on_one_seed_are_refused_not_ignored(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`--replay 1711 --protocols paper` used to fly the robust replay without a word."""
    cases = [
        (["--replay", "1711", "--protocols", "paper"], "use --protocol robust or --protocol paper"),
        (["--minimize", "3", "--protocols", "robust,paper"], "--minimize 3 flies one protocol"),
        (["--replay", "3", "--from", "5"], "--from 5 is for a campaign"),
        (["--world", "w.json", "--protocol", "paper"], "flies the protocol the saved world names"),
        (["--world", "w.json", "--termination", "local"], "flies the termination the saved world names"),
        (["--world", "w.json", "--protocols", "paper"], "flies one protocol: it names its own"),
        (["--replay", "3", "--workers", "2"], "--workers 2 is for a campaign"),
        (["--minimize", "3", "--json", "x.json"], "--minimize 3 prints its result"),
        (["--replay", "3", "--out", str(tmp_path / "somewhere")], "--replay 3 keeps nothing there"),
        (["--seeds", "2", "--protocol", "paper", "--protocols", "robust"], "give one"),
    ]
    for argv, said in cases:
        assert main(["swarm", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert said in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "somewhere").exists()  # refused before any folder was made


def test_json_on_stdout_is_the_document_alone(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    assert main(["swarm", "--replay", "407", "--protocol", "paper", "--json", "-"]) == 1
    captured = capsys.readouterr()
    assert json.loads(captured.out)["broken"] == ["orphaned"] and "digest" in captured.err


def test_replay_reproduces_a_paper_failure_bit_for_bit(capsys: pytest.CaptureFixture[str]) -> None:
    e = next(e for _, e in corpus.load(CORPUS) if e["protocol"] == "paper" and e["seed"] == 407)
    assert main(["swarm", "--replay", "407", "--protocol", "paper"]) == 1  # a broken invariant exits 1
    out = capsys.readouterr().out
    assert f"digest {e['digest']}" in out and "broke orphaned" in out


def test_the_minimizer_keeps_only_what_the_failure_needs() -> None:
    world = draw_world(7)
    culprit = world.faults[0]
    assert len(world.faults) >= 2 and world.profile.rule

    def trial(w: Any) -> dict[str, Any]:  # breaks exactly when the culprit is there
        return {"broken": ["double_ownership"] if culprit in w.faults else []}

    small, removed = minimize(world, trial=trial)
    assert small.faults == (culprit,) and not small.profile.rule and not small.profile.partition
    assert removed and all(w != world for _, w in candidates(world))  # each one takes something away
    n_faults = sum(what.startswith("process fault") for what, _ in candidates(world))
    assert n_faults == len(world.faults)
    again = parse_profile(profile_toml(world.profile), origin="minimized")
    assert again.model_dump() == world.profile.model_dump()  # the printed TOML loads back the same


def test_a_mission_that_raises_is_its_seeds_finding_not_the_campaigns_end(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from uavsearch.agents.swarm import run
    from uavsearch.transport.vloop import SimulationStalled

    def stalls(*_: Any) -> dict[str, Any]:
        raise SimulationStalled("nothing scheduled at virtual time 168.840000 s")

    monkeypatch.setattr(run, "simulate_mission", stalls)
    row = run.fly_world(draw_world(446))
    assert row["broken"] == ["crashed"] and "SimulationStalled" in row["examples"]["crashed"][0]["error"]
    assert summarize([row])["robust"]["by_invariant"]["crashed"] == 1


def test_convergence_is_the_first_time_liveness_held_and_later_floods_are_bounded_apart() -> None:
    """Seed 51629 (network faults only) converged at the heal, then at heal + 57.47 s two new records
    left two UAVs short of them for 0.08 s: its convergence was reported as 57.55 s (the last time
    it converged), 91% of the bound, and a mission searching longer after its heal would have been
    called late. Convergence is the first time; the later episodes are measured on their own."""
    from uavsearch.agents.swarm.checks import convergence

    heal = 74.449
    history = [(74.5, True), (131.92, False), (132.0, True)]
    first, longest = convergence(history, heal, 140.0)
    assert first == 74.5 and abs(longest - 0.08) < 1e-9
    assert convergence([(10.0, False), (12.0, True)], 5.0, 20.0) == (12.0, 0.0)
    # held already at the phase's start (a team's last stop after the heal): 0 s from the start
    assert convergence([(10.0, True), (30.0, False), (31.0, True)], 20.0, 40.0) == (20.0, 1.0)
    # an episode still open when the reports are asked for lasts until then
    assert convergence([(10.0, True), (15.0, False)], 5.0, 25.0) == (10.0, 10.0)
    assert convergence([(10.0, False)], 5.0, 25.0) == (None, 0.0)
    assert convergence([], 5.0, 25.0) == (None, 0.0)


def test_convergence_follows_the_order_of_the_changes_not_their_last_bits() -> None:
    """Seeds 1546, 1482, 1570, 2512, 2533, 5026, 5524 and 8482 of the 10,000-seed robust campaign of
    2026-12-25 reported a re-convergence of 63.4 s, at the bound, with nothing wrong: the step after
    the heal left a record one hop short and the next step (another UAV's, a restarted one's clock)
    had it, stamped 1e-14 s earlier. Comparing times, the check skipped that change as not after
    the first convergence, and the episode it had opened stayed open until the reports. Seed 5524's
    history as the checks kept it:"""
    from uavsearch.agents.swarm.checks import convergence

    heal, report = 34.741, 98.241
    history = [(34.79999999999982, False), (34.79999999999981, True)]
    first, longest = convergence(history, heal, report)
    assert first == 34.79999999999981 and longest == 0.0
    # a real episode still counts, whatever the last bits of its stamps
    history += [(50.00000000000002, False), (50.0, False), (52.5, True)]
    assert convergence(history, heal, report)[1] == 52.5 - 50.00000000000002


def test_seed_51629_converges_at_its_heal() -> None:
    from uavsearch.agents.swarm.run import fly_seed

    row = fly_seed(51629)
    assert not row["broken"], row["broken"]
    assert row["converged_s"] is not None and row["converged_s"] < 1.0, row["converged_s"]
    assert row["reconverged_max_s"] is not None and row["reconverged_max_s"] < 1.0

"""`uavsearch study ablation` (issue 23): every new reading at its default gives today's trial field
for field; every alternative changes some trial; the command's plan, tables, files and refusals."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from uavsearch.cli import main
from uavsearch.model.params import SearchParams
from uavsearch.protocols.dsf import DsfNode
from uavsearch.protocols.messages import DsfMessage, Record
from uavsearch.sim.ablation import ALTERNATIVES, plan_ablation, select_alternatives, split_results
from uavsearch.sim.lockstep import run_trial
from uavsearch.sim.scenes import generate_scene

NEW_FIELDS = sorted({a.field for a in ALTERNATIVES})
# scene seeds on which every alternative below moves some trial (checked by the test that follows)
SCENES = (("A", 1), ("A", 2), ("B", 3))
METHODS = ("proposed", "static-voronoi")


def _trials(params: SearchParams, scenes: tuple[tuple[str, int], ...] = SCENES) -> list[dict[str, object]]:
    out = []
    for panel, seed in scenes:
        scene = generate_scene(panel, seed, SearchParams())
        for m in METHODS:
            out.append(run_trial(scene, m, params).model_dump())
    return out


@pytest.fixture(scope="module")
def today() -> list[dict[str, object]]:
    return _trials(SearchParams())


@pytest.mark.timeout(120)
def test_every_new_field_at_its_default_is_todays_trial(today) -> None:
    explicit = {f: SearchParams.model_fields[f].default for f in NEW_FIELDS}
    assert _trials(SearchParams(**explicit)) == today  # every field, every metric, every count
    for f, v in explicit.items():  # and one at a time
        assert _trials(SearchParams(**{f: v}), SCENES[:1]) == today[: len(METHODS)], f


@pytest.mark.timeout(240)
@pytest.mark.parametrize("alt", ALTERNATIVES, ids=lambda a: a.key)
def test_each_alternative_changes_some_trial(alt, today) -> None:
    assert alt.value != alt.default
    changed = _trials(SearchParams(**{alt.field: alt.value}))
    assert changed != today, f"{alt.key} changed nothing on {SCENES}"


def test_record_values_change_the_count_only(today) -> None:
    """payload_record_values is a counting convention: the trials are today's but for the values."""
    for n in (6, 5):
        got = _trials(SearchParams(payload_record_values=n))
        for a, b in zip(got, today, strict=True):
            assert {k: v for k, v in a.items() if k != "payload_values"} == {
                k: v for k, v in b.items() if k != "payload_values"
            }
            assert a["payload_values"] <= b["payload_values"]  # type: ignore[operator]
        assert got != today


def _rec(origin: int, seq: int) -> Record:
    return Record(origin=origin, seq=seq, cell=(seq, 0), z=1, pd=0.9, pf=0.03)


def test_dsf_innovation_rules_at_the_node() -> None:
    """What a session offers under each rule, on a 3-node line 0 - 1 - 2 with a hop budget of 1."""
    with pytest.raises(ValueError, match="'sometimes'"):
        DsfNode(0, 1, "sometimes")
    offered = {}
    for rule in ("offered_once", "own_only", "since_session", "per_neighbour"):
        n = DsfNode(1, 1, rule)
        n.add_local(_rec(1, 0))
        first = n.flush([0])  # only 0 in range: 2 is not offered this record then
        assert [r.id for m in first for r in m.records] == [(1, 0)]
        n.receive(DsfMessage(src=0, dst=1, hop=1, records=(_rec(0, 0),)), [0])  # last hop (budget 1)
        later = n.flush([0, 2])  # 2 comes into range
        offered[rule] = sorted((m.dst, r.id) for m in later for r in m.records)
    assert offered["offered_once"] == [(2, (0, 0))]  # the last-hop arrival, once
    assert offered["own_only"] == []
    assert offered["since_session"] == [(2, (0, 0))]
    assert offered["per_neighbour"] == [(2, (0, 0)), (2, (1, 0))]  # the past too, to the newcomer


def test_plan_pairs_the_same_scenes_and_names_bad_alternatives() -> None:
    plan = plan_ablation(reps=3, seed=7, t7_reps=2, names=["dsf_innovation", "t_end_test=ge"])
    assert [k for k, _ in plan.configs] == [
        "default",
        "dsf_innovation=own_only",
        "dsf_innovation=since_session",
        "dsf_innovation=per_neighbour",
        "dsf_innovation=per_neighbour+payload_record_values=6",
        "t_end_test=ge",
    ]
    seeds = {k: [[j.scene_seed for j in g.jobs] for g in groups] for k, groups in plan.configs}
    assert all(s == seeds["default"] for s in seeds.values())
    assert seeds["default"][0] == [7, 8, 9] and seeds["default"][-1] == [7, 8]
    assert len(plan.jobs) == 6 * (4 * 3 + 2 * 2)
    assert [a.key for a in select_alternatives(["combinations"])] == [a.key for a in ALTERNATIVES if a.also]
    with pytest.raises(ValueError, match="'t_end=ge'"):
        select_alternatives(["t_end=ge"])
    with pytest.raises(ValueError, match="--reps 1"):
        plan_ablation(reps=1, seed=1)
    with pytest.raises(ValueError, match="3 results"):
        split_results(plan, [None] * 3)  # type: ignore[list-item]


@pytest.mark.timeout(120)
def test_the_command_writes_its_tables(tmp_path: Path, capsys) -> None:
    out = tmp_path / "abl"
    args = ["study", "ablation", "--reps", "2", "--t7-reps", "2", "--seed", "1", "--workers", "1"]
    rc = main([*args, "--alternatives", "discovery_check=cycle", "--out", str(out), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "discovery_check=cycle" in text and "default (today)" in text and "paper" in text
    doc = json.loads((out / "ablation.json").read_text())
    assert doc["reps"] == 2 and len(doc["alternatives"]) == 1
    row = doc["alternatives"][0]
    assert set(row["paired"]) == {
        "A/proposed",
        "A/static-voronoi",
        "B/proposed",
        "B/static-voronoi",
        "T7#5",
        "T7#8",
    }
    assert row["paired"]["A/proposed"]["dC_all"]["diff"] >= 0  # read later in the cycle, never earlier
    md = (out / "ablation.md").read_text()
    assert md.count("| `discovery_check=cycle` |") == 1 and "Ground truth is checked" in md
    assert md.count("| discovery_check=cycle |") == 3  # the two tables of differences and the fit


@pytest.mark.parametrize(
    ("extra", "named"),
    [
        (["--alternatives", "nonsense"], "'nonsense'"),
        (["--runtime", "async"], "--runtime async"),
        (["--rows", "r=2"], "--rows r=2"),
        (["--reps", "1"], "--reps 1"),
    ],
)
def test_bad_arguments_are_one_line_naming_the_value(extra, named, capsys) -> None:
    assert main(["study", "ablation", "--out", "", "--quiet", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert named in err and "\n" not in err


def test_ablation_options_are_refused_by_the_other_studies(capsys) -> None:
    assert main(["study", "sensitivity", "--alternatives", "t_end_test", "--out", ""]) == 2
    assert "--alternatives" in capsys.readouterr().err


def test_the_agent_runtime_refuses_the_lockstep_only_readings(capsys) -> None:
    args = ["simulate", "--runtime", "async", "--scenes", "1", "--quiet", "--set", "discovery_check=cycle"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "discovery_check=cycle" in err and "\n" not in err
    assert SearchParams(discovery_check="cycle", t_end_test="ge").lockstep_only() == [
        "discovery_check=cycle",
        "t_end_test=ge",
    ]
    assert SearchParams(detection_order="sorted").lockstep_only() == []  # the brain reads it everywhere

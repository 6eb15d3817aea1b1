"""`uavsearch study`: the paper's rows in order, the repetition design (Table 7's default rows are
the same trials), the aggregation, serial == parallel, the files and the JSON, bad arguments."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from uavsearch.cli import main
from uavsearch.sim import paper
from uavsearch.sim.designs import table8_cases
from uavsearch.sim.metrics import TrialMetrics, wilson_interval
from uavsearch.sim.studies import (
    StudyRow,
    difference_sentences,
    plan_study,
    row_jobs,
    run_study_job,
    select_rows,
    study_document,
    study_rows,
)


def test_the_rows_are_the_papers_16_and_11_in_order() -> None:
    t7 = study_rows("sensitivity")
    assert [(r.factor, r.value) for r in t7] == [(f[0], f[1]) for f in paper.TABLE7]
    assert [r.index for r in t7 if r.default] == [2, 6, 11, 16]
    assert all(r.overrides == () for r in t7 if r.default)
    assert t7[3].overrides == (("eta", 3.0),) and t7[12].overrides == (("eps_d", 0.01),)
    assert {r.design.name for r in t7} == {"table8:NT=3"}
    t8 = study_rows("scalability")
    assert len(t8) == 11 and [r.key for r in t8] == list(table8_cases())
    assert [(r.factor, r.value) for r in t8] == [(f[0], f[1]) for f in paper.TABLE8]
    assert t8[10].params().d_com == 45.0 and t8[10].params().grid_size == (60, 60)
    with pytest.raises(ValueError, match="'table9'"):
        study_rows("table9")


def test_rows_are_selected_by_number_or_key_in_the_papers_order() -> None:
    assert [r.key for r in select_rows("sensitivity", ["sigma=1.0,2", "eta=0.5"])] == [
        "eta=0.5",
        "eta=0.8",
        "sigma=1.0",
    ]
    with pytest.raises(ValueError, match="'eta=9'"):
        select_rows("sensitivity", ["eta=9"])


def test_the_default_rows_of_table7_are_the_same_trials() -> None:
    plan = plan_study("sensitivity", reps=3, seed=5)
    defaults = [ids for r, ids in zip(plan.rows, plan.cells, strict=True) if r.default]
    assert len(defaults) == 4 and len(set(defaults)) == 1
    assert len(plan.jobs) == 13 * 3  # 13 distinct settings, each trial once
    assert all(len(ids) == 3 for ids in plan.cells)  # every row still has its 3 repetitions
    # rows differ only in their parameter: repetition i is the same scene in every row
    assert {plan.jobs[ids[1]].scene_seed for ids in plan.cells} == {6}
    # the same scene seeds and parameters give the same trials, and Table 8's N_T = 3 row is them too
    rows = [r for r in plan.rows if r.default]
    a, b = row_jobs(rows[0], 1, 5)[0], row_jobs(rows[3], 1, 5)[0]
    nt3 = row_jobs(select_rows("scalability", ["NT=3"])[0], 1, 5)[0]
    assert a.key() == b.key() == nt3.key()
    assert run_study_job(a) == run_study_job(b)


def test_outcomes_mode_fixes_the_scene_and_varies_the_outcomes() -> None:
    plan = plan_study("scalability", reps=3, seed=2, repeat="outcomes", rows=["K=4"])
    scenes = [j.scene() for j in plan.jobs]
    assert len({s.model_dump_json(exclude={"outcome_key"}) for s in scenes}) == 1
    assert len({s.outcome_key for s in scenes}) == 3


def _trial(seed: int, cf: float, ca: float, ok: bool) -> TrialMetrics:
    return TrialMetrics(
        scene_seed=seed, C_first=cf, C_all=ca, success=ok, rho_rev=0.0, L_team=1.0, N_msg=1,
        payload_values=1, payload_bytes=1,
    )  # fmt: skip


def test_the_aggregation_and_the_rows_beyond_ci() -> None:
    plan = plan_study("scalability", reps=4, seed=0, rows=["K=2", "K=4"])
    results = [_trial(i, 0.1 * (i % 4 + 1), 0.9, i % 4 != 0) for i in range(8)]
    doc = study_document(plan, results)
    assert set(doc) >= {"study", "reps", "seed", "rows", "trials", "design_choice"}
    r = doc["rows"][0]
    assert set(r) >= {"factor", "value", "C_first", "C_all", "P_succ", "ci95", "paper"}
    assert r["C_first"]["mean"] == pytest.approx(0.25)
    assert r["C_first"]["sd"] == pytest.approx(
        math.sqrt(sum((x - 0.25) ** 2 for x in (0.1, 0.2, 0.3, 0.4)) / 3)
    )
    half = 3.182446305284263 * r["C_first"]["sd"] / 2  # t_{0.975, 3} sd / sqrt(4)
    assert r["ci95"]["C_first"] == pytest.approx([0.25 - half, 0.25 + half])
    assert r["P_succ"] == 0.75 and r["ci95"]["P_succ"] == pytest.approx(list(wilson_interval(3, 4)))
    assert r["paper"]["C_all"] == {"mean": 0.521, "sd": 0.280} and r["paper"]["P_succ"] == 0.75
    # C_all 0.9 with sd 0: its interval is [0.9, 0.9], beyond the paper's 0.521 and 0.260
    assert "C_all" in r["beyond_ci"] and "P_succ" not in r["beyond_ci"]
    sentences = difference_sentences(doc)
    assert len(sentences) == 2 and sentences[0].startswith("Row 1 (Team size: K = 2): ")
    assert "C_all 0.900 [0.900, 0.900] is higher than the paper's 0.521" in sentences[0]
    assert "sd of 0.000" in sentences[0]  # the paper's fixed-geometry hint is named, not a cause


@pytest.mark.processes
def test_serial_equals_parallel() -> None:
    from uavsearch.cli.study import run_plan

    plan = plan_study("scalability", reps=2, seed=4, rows=["dispersed"])
    assert run_plan(plan, workers=1) == run_plan(plan, workers=2)


@pytest.mark.processes
def test_a_tiny_study_writes_its_files(tmp_path: Path, capsys) -> None:
    out = tmp_path / "t7"
    rc = main(["study", "sensitivity", "--reps", "2", "--seed", "3", "--rows", "eta=0.5,eta=0.8", "r=3",
               "--workers", "1", "--out", str(out), "--json", "-", "--quiet"])  # fmt: skip
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["study"] == "sensitivity" and doc["reps"] == 2 and doc["seed"] == 3
    assert [r["key"] for r in doc["rows"]] == ["eta=0.5", "eta=0.8", "r=3"]
    assert doc["distinct_trials"] == 4 and len(doc["trials"]) == 4
    assert doc["rows"][1]["trials"] == doc["rows"][2]["trials"]  # two default rows, one set of trials
    assert all(r["n"] == 2 for r in doc["rows"])
    assert doc["rows"][0]["paper"]["C_first"] == {"mean": 0.202, "sd": 0.159}
    assert json.loads((out / "study.json").read_text()) == doc
    lines = list(csv.DictReader((out / "trials.csv").open()))
    assert len(lines) == 6 and [x["trial"] for x in lines[2:]] == [x["trial"] for x in lines[2:4]] * 2
    md = (out / "table7.md").read_text()
    assert "| 1 | η | 0.5 |" in md and "| 0.202 ± 0.159 |" in md and "0.950 [0.764, 0.991]" in md


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["study", "bogus"], "'bogus'"),
        (["study", "sensitivity", "--reps", "0"], "--reps"),
        (["study", "scalability", "--reps", "1", "--out", "/proc/nope"], "--out /proc/nope"),
        (["study", "scalability", "--reps", "1", "--rows", "K=3"], "'K=3'"),
        (["study", "scalability", "--runtime", "zenoh", "--cluster", "tcp://127.0.0.1:1"], "--cluster"),
    ],
)
def test_bad_arguments_exit_2_before_any_trial(args, needle, capsys, monkeypatch) -> None:
    import uavsearch.cli.study as study

    def no_trials(*_a, **_k):  # pragma: no cover - reached only when the check failed
        raise AssertionError("a trial ran")

    monkeypatch.setattr(study, "run_plan", no_trials)
    try:
        rc = main(args)
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1


def test_rows_carry_the_papers_figures() -> None:
    row: StudyRow = study_rows("scalability")[7]
    assert row.key == "compact" and row.paper[4] == (1.0, 0.839, 1.0)


def test_the_results_page_gets_both_tables_and_a_sentence_per_differing_row(tmp_path: Path) -> None:
    from uavsearch.agents.tools.results_page import write_page

    for study, rows in (("sensitivity", ["eta=0.5"]), ("scalability", ["K=2"])):
        plan = plan_study(study, reps=2, seed=0, rows=rows)
        doc = study_document(plan, [_trial(i, 0.5, 0.9, True) for i in range(2)]) | {
            "wall_s": 1.5,
            "workers": 2,
        }
        (tmp_path / study).mkdir()
        (tmp_path / study / "study.json").write_text(json.dumps(doc))
    page = write_page(tmp_path, tmp_path / "docs" / "results.md").read_text()
    assert "## The paper's Table 7 (sensitivity" in page and "## The paper's Table 8 (scalability" in page
    assert "in 1.5 s on 2 worker processes" in page
    assert "| 1 | η | 0.5 | 0.500 ± 0.000 [0.500, 0.500] | 0.202 ± 0.159 |" in page
    assert "- Row 1 (η = 0.5): C_first 0.500 [0.500, 0.500] is higher than the paper's 0.202" in page
    assert "- Row 1 (Team size: K = 2): " in page

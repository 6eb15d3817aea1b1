"""The paper's secondary studies (sections 7.5 and 7.6, `../shared/paper/EXTRACT.md` section 2): the
one-factor-at-a-time sensitivity of Table 7 (eta, r, sigma, eps_d; 16 rows) and the scalability and
layout stress tests of Table 8 (11 cases), Proposed only, 20 repetitions per row. This module is the
pure part: the rows in the paper's order with the paper's figures, the list of trials, and the
aggregation into the tables; `uavsearch study` (`uavsearch.cli.study`) runs the trials.

The paper calls its repetitions "fixed-design" and never says what that means. Chosen here:

- **The scene design.** Table 7 varies one parameter of "the four-UAV, three-target baseline" and
  keeps every other at Table 3's value. Its default row equals Table 8's N_T = 3 row figure for
  figure (and matches neither panel of Table 5), so both use one generated design: the Table 8
  preset `table8:NT=3` (40x40, four UAVs in the corner boxes, one three-target cluster, a visible
  prior of three hotspots, one of them at the cluster; `uavsearch.sim.designs`). Table 8's rows are
  its 11 presets (`table8:K=2` ... `table8:60x60`).
- **The repetitions** (`repeat="scenes"`, the default): repetition i of a row is scene seed SEED+i
  of the row's design, with that scene's own matched sensor outcomes. A design fixes what the paper
  fixes (team size, map, starts rule, target count and layout rule); the placement of clusters,
  targets, decoy hotspots and corner starts, and the sensor outcomes, change from one repetition to
  the next. Every Table 7 row flies the same 20 scenes with the same outcome streams, so two rows
  differ only in their parameter (paired), and the four default rows (eta 0.8, r 3, sigma 2.2,
  eps_d 0.15) are literally the same 20 trials: they are computed once and shared, as the paper
  says of its default rows. With the same SEED, Table 8's N_T = 3 row is the same 20 trials again.
- The alternative reading, `repeat="outcomes"`: one fixed scene per row (scene seed SEED of the
  row's design) and 20 different sensor-outcome streams (repetition i keys the matched outcomes
  with a BLAKE2b hash of the scene's key and i). Several Table 8 rows have a C_first sd of 0.000,
  which fits a fixed geometry; this mode makes that reading testable.

Summaries: C_first and C_all as mean and sample sd with a 95% t-interval of the mean, P_succ with its
Wilson 95% interval; a row "differs beyond CI" when a figure of the paper lies outside our interval.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from uavsearch.model.params import SearchParams
from uavsearch.sim import paper
from uavsearch.sim.designs import SceneDesign, preset, table8_cases
from uavsearch.sim.lockstep import run_trial
from uavsearch.sim.metrics import TrialMetrics, mean_sd, wilson_interval
from uavsearch.sim.scenes import Scene, design_scene
from uavsearch.sim.sweep import design_params

STUDIES = {"sensitivity": 7, "scalability": 8}
"""Study name -> the paper's table number."""
REPEAT_MODES = ("scenes", "outcomes")
BASE_CASE = "table8:NT=3"
"""The scene design of every Table 7 row (see the module docstring)."""
METHOD = "proposed"
METRICS = ("C_first", "C_all", "P_succ")

# Table 7: (symbol, SearchParams field, values as the paper prints them), in the paper's order
TABLE7_FACTORS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("η", "eta", ("0.5", "0.8", "1.5", "3.0")),
    ("r", "r", ("2", "3", "5", "8")),
    ("σ", "sigma", ("0.5", "1.0", "2.2", "3.0")),
    ("ε_d", "eps_d", ("0.01", "0.05", "0.10", "0.15")),
)

DESIGN_CHOICE = {
    "scenes": "Repetition i of a row is scene seed SEED+i of the row's scene design (Table 7: the "
    f"{BASE_CASE} design for every row; Table 8: each case's preset) with that scene's own matched "
    "sensor outcomes: team, map, starts rule, target count and layout rule are fixed by the design; "
    "cluster, target, decoy and corner-start placement and the sensor outcomes vary across "
    "repetitions. Table 7's rows share the same scenes and outcome streams (paired), and its four "
    "default rows are the same trials, computed once.",
    "outcomes": "One fixed scene per row (scene seed SEED of the row's design); repetition i keys the "
    "matched sensor outcomes with BLAKE2b(scene key, i), so only the sensor outcomes vary across "
    "repetitions. Table 7's rows share the fixed scene and the outcome streams, and its four "
    "default rows are the same trials, computed once.",
}


@dataclass(frozen=True)
class StudyRow:
    """One row of Table 7 or 8: what it sets, and the paper's figures for it."""

    index: int  # 1-based, the paper's order
    key: str  # what `--rows` names it by: eta=0.5, sigma=2.2, K=2, 60x60, ...
    factor: str
    value: str
    design: SceneDesign
    overrides: tuple[tuple[str, float], ...]  # SearchParams values (none for a default row)
    default: bool
    paper: paper.StudyFigures

    def params(self) -> SearchParams:
        """Table 3, the design's own values (the 60x60 case's d_com) and this row's overrides."""
        return design_params(self.design, dict(self.overrides))


def study_rows(study: str) -> list[StudyRow]:
    """The paper's rows of `study` (sensitivity: Table 7's 16, scalability: Table 8's 11), in order."""
    if study == "sensitivity":
        return _table7_rows()
    if study == "scalability":
        cases = table8_cases()
        return [
            StudyRow(i + 1, key, fig[0], fig[1], design, (), False, fig)
            for i, ((key, design), fig) in enumerate(zip(cases.items(), paper.TABLE8, strict=True))
        ]
    raise ValueError(f"study {study!r}: choose one of {', '.join(STUDIES)}")


def _table7_rows() -> list[StudyRow]:
    design = preset(BASE_CASE)
    defaults = SearchParams()
    rows: list[StudyRow] = []
    for symbol, name, values in TABLE7_FACTORS:
        for text in values:
            fig = paper.TABLE7[len(rows)]
            is_default = float(text) == float(getattr(defaults, name))
            if fig[0] != symbol or not fig[1].startswith(text) or is_default != fig[1].endswith("(default)"):
                raise AssertionError(f"Table 7 row {len(rows) + 1} ({symbol} = {text}) does not match {fig}")
            overrides = () if is_default else ((name, float(text)),)
            rows.append(
                StudyRow(len(rows) + 1, f"{name}={text}", symbol, fig[1], design, overrides, is_default, fig)
            )
    return rows


def select_rows(study: str, tokens: Sequence[str] | None) -> list[StudyRow]:
    """Every row of `study`, or those named (1-based indices or keys, comma- or space-separated), in
    the paper's order; an unknown name is a ValueError that lists the keys."""
    rows = study_rows(study)
    names = [n.strip() for t in tokens or () for n in t.split(",") if n.strip()]
    if not names:
        return rows
    by_key = {r.key: r for r in rows} | {str(r.index): r for r in rows}
    bad = [n for n in names if n not in by_key]
    if bad:
        keys = ", ".join(r.key for r in rows)
        raise ValueError(f"--rows: unknown row {bad[0]!r} of {study}; give 1-{len(rows)} or keys: {keys}")
    chosen = {by_key[n].index for n in names}
    return [r for r in rows if r.index in chosen]


# ------------------------------------------------------------------------------------------ trials


@dataclass(frozen=True)
class StudyJob:
    """One Proposed trial of a study: scene `scene_seed` of `design` under `params`; with
    `outcome_rep` set, the scene's matched outcomes are re-keyed for that repetition."""

    design: SceneDesign
    scene_seed: int
    params: SearchParams
    outcome_rep: int | None = None
    method: str = METHOD

    def scene(self) -> Scene:
        scene = design_scene(self.design, self.scene_seed, self.params)
        if self.outcome_rep is None:
            return scene
        return scene.model_copy(update={"outcome_key": outcome_key(scene.outcome_key, self.outcome_rep)})

    def key(self) -> tuple[str, int, str, int | None, str]:
        """Equal keys, equal trials (the job is a pure function of these)."""
        return (
            self.design.model_dump_json(),
            self.scene_seed,
            self.params.model_dump_json(),
            self.outcome_rep,
            self.method,
        )


def outcome_key(scene_key: int, rep: int) -> int:
    """The matched-outcome key of repetition `rep` of a fixed scene (`repeat="outcomes"`)."""
    h = hashlib.blake2b(f"study-outcomes|{scene_key}|{rep}".encode(), digest_size=8)
    return int.from_bytes(h.digest(), "little")


def run_study_job(job: StudyJob) -> TrialMetrics:
    """One lockstep trial (module level, so that worker processes and Dask can run it)."""
    return run_trial(job.scene(), job.method, job.params)


@dataclass(frozen=True)
class StudyPlan:
    """The rows of one invocation and the distinct trials they need: `cells[r][i]` is the index in
    `jobs` of repetition i of row r (rows with equal settings share their trials)."""

    study: str
    reps: int
    seed: int
    repeat: str
    rows: tuple[StudyRow, ...]
    jobs: tuple[StudyJob, ...]
    cells: tuple[tuple[int, ...], ...]


def row_jobs(row: StudyRow, reps: int, seed: int, repeat: str = "scenes") -> list[StudyJob]:
    """The `reps` trials of one row."""
    params = row.params()
    if repeat == "scenes":
        return [StudyJob(row.design, seed + i, params) for i in range(reps)]
    if repeat == "outcomes":
        return [StudyJob(row.design, seed, params, outcome_rep=i) for i in range(reps)]
    raise ValueError(f"--repeat {repeat!r}: choose one of {', '.join(REPEAT_MODES)}")


def plan_study(
    study: str, reps: int, seed: int, repeat: str = "scenes", rows: Sequence[str] | None = None
) -> StudyPlan:
    """The trials of `study` (its rows, or those `rows` names), each distinct trial once."""
    if reps < 1:
        raise ValueError(f"--reps must be >= 1, got {reps}")
    chosen = select_rows(study, rows)
    jobs: list[StudyJob] = []
    index: dict[tuple[Any, ...], int] = {}
    cells = []
    for row in chosen:
        ids = []
        for job in row_jobs(row, reps, seed, repeat):
            ids.append(index.setdefault(job.key(), len(jobs)))
            if ids[-1] == len(jobs):
                jobs.append(job)
        cells.append(tuple(ids))
    return StudyPlan(study, reps, seed, repeat, tuple(chosen), tuple(jobs), tuple(cells))


def check_plan(plan: StudyPlan) -> None:
    """Every design can be placed for every scene seed (before any trial: a ValueError naming it)."""
    seen: set[tuple[str, int]] = set()
    for job in plan.jobs:
        k = (job.design.model_dump_json(), job.scene_seed)
        if k not in seen:
            seen.add(k)
            job.scene()


# ------------------------------------------------------------------------------------- aggregation


def t_interval(values: Sequence[float]) -> tuple[float, float]:
    """Two-sided 95% t-interval of the mean (NaN bounds for fewer than two values)."""
    from scipy import stats

    n = len(values)
    ms = mean_sd(values)
    if n < 2:
        return (math.nan, math.nan)
    half = float(stats.t.ppf(0.975, n - 1)) * ms["sd"] / math.sqrt(n)
    return (ms["mean"] - half, ms["mean"] + half)


def row_summary(row: StudyRow, trials: Sequence[TrialMetrics], trial_ids: Sequence[int]) -> dict[str, Any]:
    """One row of the study document: ours with 95% CIs, the paper's, and where they disagree."""
    k = sum(1 for t in trials if t.success)
    out: dict[str, Any] = {
        "index": row.index,
        "key": row.key,
        "factor": row.factor,
        "value": row.value,
        "default": row.default,
        "design": row.design.name,
        "params": dict(row.overrides),
        "n": len(trials),
        "C_first": mean_sd([t.C_first for t in trials]),
        "C_all": mean_sd([t.C_all for t in trials]),
        "P_succ": k / len(trials),
        "ci95": {
            "C_first": list(t_interval([t.C_first for t in trials])),
            "C_all": list(t_interval([t.C_all for t in trials])),
            "P_succ": list(wilson_interval(k, len(trials))),
        },
        "trials": list(trial_ids),
    }
    _, _, cf, ca, ps = row.paper
    out["paper"] = {
        "C_first": {"mean": cf[0], "sd": cf[1]},
        "C_all": {"mean": ca[0], "sd": ca[1]},
        "P_succ": ps[0],
        "ci95": {"P_succ": [ps[1], ps[2]]},
        "n": paper.STUDY_REPS,
    }
    out["beyond_ci"] = beyond_ci(out)
    return out


def _value(d: Mapping[str, Any], metric: str) -> float:
    v = d[metric]
    return float(v["mean"] if isinstance(v, Mapping) else v)


def beyond_ci(row: Mapping[str, Any]) -> list[str]:
    """The metrics whose paper figure lies outside our 95% interval."""
    out = []
    for m in METRICS:
        lo, hi = row["ci95"][m]
        ref = _value(row["paper"], m)
        if (
            lo is not None
            and hi is not None
            and not (math.isnan(lo) or math.isnan(hi))
            and not lo <= ref <= hi
        ):
            out.append(m)
    return out


def study_document(
    plan: StudyPlan, results: Sequence[TrialMetrics], runtime: str = "lockstep"
) -> dict[str, Any]:
    """The JSON document of a study: `{"study", "reps", "seed", "rows": [...]}` and the distinct
    trials (each row lists the indices of its own in `trials`)."""
    if len(results) != len(plan.jobs):
        raise ValueError(f"{len(results)} results for {len(plan.jobs)} trials")
    rows = [
        row_summary(row, [results[j] for j in ids], ids)
        for row, ids in zip(plan.rows, plan.cells, strict=True)
    ]
    trials = []
    for j, (job, t) in enumerate(zip(plan.jobs, results, strict=True)):
        trials.append(
            {"trial": j, "design": job.design.name, "scene_seed": job.scene_seed,
             "outcome_rep": job.outcome_rep,
             "params": job.params.model_dump(mode="json", exclude_defaults=True),
             **t.model_dump(mode="json")}
        )  # fmt: skip
    return {
        "study": plan.study,
        "table": STUDIES[plan.study],
        "method": METHOD,
        "reps": plan.reps,
        "seed": plan.seed,
        "runtime": runtime,
        "repeat": plan.repeat,
        "design_choice": DESIGN_CHOICE[plan.repeat],
        "distinct_trials": len(plan.jobs),
        "rows": rows,
        "trials": trials,
    }


# ------------------------------------------------------------------------------------------ tables

TITLES = {
    7: "Table 7: one-factor-at-a-time parameter sensitivity (Proposed)",
    8: "Table 8: scalability and spatial-pattern stress tests (Proposed)",
}


def _ours(d: Mapping[str, Any], lo: float | None, hi: float | None) -> str:
    ci = "" if lo is None or hi is None or math.isnan(lo) else f" [{lo:.3f}, {hi:.3f}]"
    return f"{d['mean']:.3f} ± {d['sd']:.3f}{ci}"


def study_table_md(doc: Mapping[str, Any], heading: str = "#") -> str:
    """The table of a study document: per row, ours (mean ± sd [95% CI]; P_succ [Wilson 95% CI])
    beside the paper's, and the metrics where the paper's figure lies outside our interval."""
    table = doc["table"]
    col = "Parameter" if table == 7 else "Factor"
    val = "Value" if table == 7 else "Case"
    out = [
        f"{heading} {TITLES[table]}: ours beside the paper's",
        "",
        f"{doc['reps']} repetitions per row from seed {doc['seed']}, {doc['runtime']} runtime, "
        f"{doc['distinct_trials']} distinct trials; repetition design `{doc['repeat']}`: "
        f"{doc['design_choice']} Ours: mean ± sd [95% t-interval of the mean]; P_succ [Wilson 95% CI]. "
        "'beyond CI': the paper's figure lies outside our interval.",
        "",
        f"| # | {col} | {val} | C_first (ours) | C_first (paper) | C_all (ours) | C_all (paper) "
        "| P_succ (ours) | P_succ (paper) | beyond CI |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in doc["rows"]:
        ci, ref = r["ci95"], r["paper"]
        ps_lo, ps_hi = ci["P_succ"]
        ref_lo, ref_hi = ref["ci95"]["P_succ"]
        out.append(
            f"| {r['index']} | {r['factor']} | {r['value']} | {_ours(r['C_first'], *ci['C_first'])} | "
            f"{_ours(ref['C_first'], None, None)} | {_ours(r['C_all'], *ci['C_all'])} | "
            f"{_ours(ref['C_all'], None, None)} | {r['P_succ']:.3f} [{ps_lo:.3f}, {ps_hi:.3f}] | "
            f"{ref['P_succ']:.3f} [{ref_lo:.3f}, {ref_hi:.3f}] | {', '.join(r['beyond_ci']) or '—'} |"
        )
    return "\n".join(out) + "\n"


def difference_sentences(doc: Mapping[str, Any]) -> list[str]:
    """One sentence per row whose figures differ from the paper's beyond our CI, generated from the
    data (which figure, by how much, in which direction), with what the data themselves suggest
    about why; no cause that the data do not show is claimed."""
    out = []
    for r in doc["rows"]:
        if not r["beyond_ci"]:
            continue
        parts = []
        for m in r["beyond_ci"]:
            ours, ref = _value(r, m), _value(r["paper"], m)
            lo, hi = r["ci95"][m]
            word = "lower" if ours < ref else "higher"
            parts.append(f"{m} {ours:.3f} [{lo:.3f}, {hi:.3f}] is {word} than the paper's {ref:.3f}")
        why = _suggested_cause(doc, r)
        what = f"{r['factor']} = {r['value']}" if doc["table"] == 7 else f"{r['factor']}: {r['value']}"
        out.append(f"Row {r['index']} ({what}): {'; '.join(parts)}. {why}")
    return out


ABLATED_ROWS = ("r=2", "r=8")  # Table 7's rows 5 and 8, which `uavsearch study ablation` flies


def _suggested_cause(doc: Mapping[str, Any], r: Mapping[str, Any]) -> str:
    ref = r["paper"]
    fixed = [m for m in ("C_first", "C_all") if ref[m]["sd"] <= 0.001]
    if fixed and doc["repeat"] == "scenes":
        return (
            f"The paper's {' and '.join(fixed)} sd of {ref[fixed[0]]['sd']:.3f} over its 20 repetitions "
            "suggests that its scene geometry is fixed within the row, while ours varies the scene "
            "(repetition design `scenes`; `--repeat outcomes` tests the other reading); the cause has "
            "not been established beyond that."
        )
    if doc["table"] == 7 and r.get("key") in ABLATED_ROWS:
        return (
            "No reading of the text that `uavsearch study ablation` tests on this row accounts for it "
            "(docs/ablation.md); which scene the paper's undefined fixed-design repetition holds moves it "
            "far more."
        )
    return "The cause has not been established (not yet investigated)."
